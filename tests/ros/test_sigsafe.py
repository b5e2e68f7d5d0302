"""Ctrl-C of the recorder while it subscribes to a topic that just appeared: exit 0, bag whole.

Before glamr_ros.graph.sigsafe the recorder died with SIGSEGV (exit -11, rclpy 7.1's deferred signal
thread triggering a freed guard condition) in 8 of 50 such runs and with exit -2 (CPython's
unhandled-KeyboardInterrupt flag, set by an interrupted exec()) in 11 of 30 runs interrupted
within 0.5 s.
"""

from __future__ import annotations

import contextlib
import os
import random
import signal
import subprocess
import time
from pathlib import Path

import pytest

from glamr_ros.graph.rosenv import PYTHON, RosEnv, lease_domain
from glamr_ros.graph.sigsafe import StopSignals

ROOT = Path(__file__).resolve().parents[2]


def test_stop_signals_turn_sigint_into_a_flag_and_a_second_one_into_keyboardinterrupt() -> None:
    old = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    stop = StopSignals()
    try:
        stop.install()
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(0.01)  # the handler runs in the main thread at the next bytecode
        assert stop.requested and stop.signum == signal.SIGTERM
        with pytest.raises(KeyboardInterrupt):
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.01)
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)


@pytest.mark.ros
@pytest.mark.slow  # 20 recorder processes, about 60 s on the 2-core machine
def test_recorder_survives_sigint_while_a_new_topic_is_being_subscribed(tmp_path: Path) -> None:
    import rclpy
    from rclpy.context import Context
    from std_msgs.msg import String

    rng = random.Random(0)
    codes: list[tuple[float, int, str]] = []
    with lease_domain() as lease:
        env = RosEnv(lease.domain_id).child_env()
        env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")])
        context = Context()
        rclpy.init(context=context, domain_id=lease.domain_id)
        node = rclpy.create_node("sigint_driver", context=context)
        try:
            for i in range(20):
                out = tmp_path / f"out{i}"
                rec = subprocess.Popen(
                    [PYTHON, "-m", "glamr_ros.tools.recorder", "--ros-args", "-p", f"out:={out}",
                     "-p", "stop_on_done:=false", "-r", f"__node:=rec{i}"],
                    env=env, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                )  # fmt: skip
                deadline = time.monotonic() + 30
                while f"rec{i}" not in node.get_node_names() and time.monotonic() < deadline:
                    time.sleep(0.02)
                pub = node.create_publisher(String, f"/chatter{i}", 10)
                delay = rng.uniform(0.0, 1.5)  # before, during or after the subscription
                t0 = time.monotonic()
                while time.monotonic() - t0 < delay:
                    pub.publish(String(data="x"))
                    time.sleep(0.005)
                rec.send_signal(signal.SIGINT)
                out_text, err = rec.communicate(timeout=30)
                node.destroy_publisher(pub)
                codes.append((round(delay, 3), rec.returncode, err[-2000:]))
                # finalised: metadata.yaml written and the MCAP file ends with its magic
                assert (out / "metadata.yaml").is_file(), (delay, rec.returncode, out_text, err)
                (mcap,) = out.glob("*.mcap")
                assert mcap.read_bytes().endswith(b"\x89MCAP0\r\n"), (delay, rec.returncode)
        finally:
            node.destroy_node()  # type: ignore[no-untyped-call]
            rclpy.shutdown(context=context)
    bad = [(d, c, e) for d, c, e in codes if c != 0]
    assert not bad, bad


_ORPHAN = """
import os, sys, time
from glamr_ros.graph.sigsafe import install_interrupt_handlers
install_interrupt_handlers()
try:
    print("ready", flush=True)
    while True:
        time.sleep(0.05)
except KeyboardInterrupt:
    print("cleaning up after SIGTERM", flush=True)  # EPIPE here, were the pipe still stdout
    open(sys.argv[1], "w").write("finalised")
"""


def test_a_node_whose_launcher_died_logs_its_clean_up_instead_of_failing_on_the_pipe(
    tmp_path: Path,
) -> None:
    """A node whose launcher was SIGKILLed writes into the launcher's dead pipe: its clean-up's
    ``print`` raised BrokenPipeError half-way (a recorder's bag left unfinalised). The stop
    handler reroutes stdout / stderr to the node's log file first: the clean-up completes,
    exit 0, and its messages are in the log."""
    from glamr_ros.graph.sigsafe import LOG_FILE_ENV, PARENT_PID_ENV

    log, marker = tmp_path / "node.log", tmp_path / "done"
    env = dict(os.environ, PYTHONPATH=str(ROOT), **{LOG_FILE_ENV: str(log),
               PARENT_PID_ENV: str(os.getpid() + 4_000_000)})  # not this child's parent: gone
    script = tmp_path / "node.py"  # a file: code run by ``-c`` sets CPython's flag (sigsafe)
    script.write_text(_ORPHAN)
    child = subprocess.Popen([PYTHON, str(script), str(marker)], stdout=subprocess.PIPE,
                             stderr=subprocess.STDOUT, env=env)  # fmt: skip
    assert child.stdout is not None
    assert child.stdout.readline().strip() == b"ready"
    child.stdout.close()  # the launcher is gone: the read end of the node's pipe closes
    child.send_signal(signal.SIGTERM)
    assert child.wait(timeout=20) == 0
    assert marker.read_text() == "finalised"
    text = log.read_text()
    assert "the launcher is gone" in text and "cleaning up after SIGTERM" in text, text


_CHILD = r"""
import signal, sys, time
signal.signal(signal.SIGTERM, signal.SIG_IGN)  # outlive PR_SET_PDEATHSIG: only the watch reroutes
from glamr_ros.graph import sigsafe
sigsafe.die_with_parent()
print("ready", flush=True)
time.sleep(3.0)
print("written after the launcher died", flush=True)
"""

_PARENT = r"""
import os, subprocess, sys
env = dict(os.environ, GLAMR_PARENT_PID=str(os.getpid()), GLAMR_NODE_LOG=sys.argv[1])
child = subprocess.Popen([sys.executable, "-c", sys.argv[2]], env=env, stdout=subprocess.PIPE,
                         stderr=subprocess.STDOUT, text=True)
print(child.pid, flush=True)
assert child.stdout.readline().strip() == "ready"
os._exit(0)  # a launcher killed mid-run: the child's pipe has no reader any more
"""


def test_a_node_writes_to_its_log_once_the_launcher_is_gone_even_without_a_signal(
    tmp_path: Path,
) -> None:
    """sigsafe.die_with_parent watches the launcher: once it is gone the node's stdout / stderr
    go to its log file (GLAMR_NODE_LOG) without waiting for a stop signal's handler (here the
    child ignores SIGTERM, so only the watch can do it)."""
    log = tmp_path / "node.log"
    path = os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])
    env = dict(os.environ, PYTHONPATH=path)
    parent = subprocess.run([PYTHON, "-c", _PARENT, str(log), _CHILD], env=env, text=True,
                            capture_output=True, timeout=60)  # fmt: skip
    assert parent.returncode == 0, parent.stderr
    child_pid = int(parent.stdout.split()[0])
    deadline = time.monotonic() + 20
    while time.monotonic() < deadline and "written after" not in (
            log.read_text() if log.exists() else ""):  # fmt: skip
        time.sleep(0.2)
    text = log.read_text() if log.exists() else ""
    with contextlib.suppress(ProcessLookupError):
        os.kill(child_pid, signal.SIGKILL)
    assert "the launcher is gone" in text and "written after the launcher died" in text, text
