"""The launcher: launch-file parsing, and real graphs (processes and composed) over real DDS."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import time
from pathlib import Path

import pytest
from std_msgs.msg import String

from glamr_core.errors import ConfigError, GraphError
from glamr_ros.graph.launcher import load_launch_file, parse_launch
from glamr_ros.graph.rosenv import PYTHON
from tests.ros.conftest import ROOT, GraphFactory

REPORTER = "tests.ros.graph_nodes:ParamReporter"
FAILER = "tests.ros.graph_nodes:Failer"


# -- parsing (no ROS) ---------------------------------------------------------------------------


def test_arguments_substitute_with_yaml_types_and_defaults() -> None:
    spec = parse_launch(
        {
            "arguments": {"rate": {"default": 2.5}, "who": {"default": "x"}},
            "parameters": {"use_sim_time": True},
            "nodes": [
                {
                    "name": "t",
                    "node": "talker",
                    "parameters": {"rate_hz": "$(arg rate)", "message": "hi $(arg who)"},
                }
            ],
        },
        {"who": "bob"},
    )
    (node,) = spec.nodes
    assert node.target == "glamr_ros.nodes.demo:Talker"
    assert node.parameters == {"use_sim_time": True, "rate_hz": 2.5, "message": "hi bob"}


@pytest.mark.parametrize(
    ("data", "message"),
    [
        ({"nodes": [{"name": "a", "node": "talker", "colour": 1}]}, "unknown keys"),
        ({"nodes": [{"name": "a", "node": "talker"}, {"name": "a", "node": "listener"}]}, "unique"),
        ({"nodes": [{"name": "a"}]}, "exactly one of"),
        ({"nodes": [{"name": "a", "node": "no_such_node"}]}, "unknown node class"),
        (
            {"nodes": [{"name": "a", "node": "talker", "parameters": {"x": "$(arg y)"}}]},
            "not declared",
        ),
        ({"arguments": {"y": {}}, "nodes": [{"name": "a", "node": "talker"}]}, "no default"),
        ({"nodes": []}, "non-empty"),
        ({"nodes": [{"name": "1bad", "node": "talker"}]}, "ROS name"),
    ],
)
def test_invalid_descriptions_are_refused_with_a_clear_message(data: dict, message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        parse_launch(data)


def test_undeclared_cli_argument_is_refused() -> None:
    with pytest.raises(ConfigError, match="not declared"):
        parse_launch({"nodes": [{"name": "a", "node": "talker"}]}, {"typo": "1"})


def test_composed_mode_puts_node_classes_in_one_container() -> None:
    spec = parse_launch(
        {
            "mode": "composed",
            "nodes": [
                {"name": "a", "node": "talker"},
                {"name": "b", "entry": "glamr_ros.nodes.demo:listener_main"},
            ],
        }
    )
    assert [n.container for n in spec.nodes] == ["container", None]


def test_shipped_example_launch_files_parse() -> None:
    files = sorted((ROOT / "glamr_ros" / "launch").glob("*.yaml"))
    assert files
    for path in files:
        assert load_launch_file(path).nodes


# -- real graphs --------------------------------------------------------------------------------


def _reporter(name: str, **extra: object) -> dict[str, object]:
    return {"name": name, "node": REPORTER, **extra}


@pytest.mark.ros
def test_parameters_namespace_and_remappings_reach_the_node(ros_graph: GraphFactory) -> None:
    params = {
        "an_int": 7,
        "a_float": 0.25,
        "a_string": "$(arg word)",
        "a_bool": True,
        "a_list": [1, 2, 3],
        "nested": {"leaf": "deep"},
    }
    graph = ros_graph(
        {
            "arguments": {"word": {"default": "unused"}},
            "nodes": [
                _reporter("rep", namespace="/ns", parameters=params, remappings={"report": "/out"}),
                # an entry point (console main) gets the same treatment through --ros-args
                {
                    "name": "talk",
                    "entry": "glamr_ros.nodes.demo:talker_main",
                    "namespace": "/ns2",
                    "parameters": {"message": "via entry", "rate_hz": 20.0},
                },
            ],
        },
        {"word": "hello world"},
    )
    (msg,) = graph.collect("/out", String, count=1, timeout=30)
    report = json.loads(msg.data)
    assert report["params"] == {
        "an_int": 7,
        "a_float": 0.25,
        "a_string": "hello world",
        "a_bool": True,
        "a_list": [1, 2, 3],
        "nested.leaf": "deep",
    }
    assert (report["name"], report["namespace"]) == ("rep", "/ns")
    chat = graph.collect("/ns2/chatter", String, count=2, timeout=30)
    assert all(m.data.startswith("via entry ") for m in chat)
    graph.wait_for_node("talk", "/ns2")
    assert graph.stop() == 0


@pytest.mark.ros
def test_composed_mode_runs_all_nodes_in_one_process(ros_graph: GraphFactory) -> None:
    graph = ros_graph(
        {
            "mode": "composed",
            "nodes": [
                _reporter("rep_a", remappings={"report": "/a"}),
                _reporter("rep_b", remappings={"report": "/b"}, parameters={"an_int": 2}),
                {"name": "talker", "node": "talker", "parameters": {"rate_hz": 50.0}},
                {"name": "listener", "node": "listener", "parameters": {"count": 5}},
            ],
        }
    )
    assert graph.launch is not None
    assert [p.name for p in graph.launch.processes] == ["container"]
    (a,) = graph.collect("/a", String, 1)
    (b,) = graph.collect("/b", String, 1)
    ra, rb = json.loads(a.data), json.loads(b.data)
    container_pid = graph.launch.processes[0].popen.pid  # type: ignore[union-attr]
    assert ra["pid"] == rb["pid"] == container_pid
    assert (ra["name"], rb["name"], rb["params"]["an_int"]) == ("rep_a", "rep_b", 2)
    graph.wait_until(
        lambda: sum("heard" in line for line in graph.lines("container")) >= 5, 30, "5 heard"
    )
    assert graph.stop() == 0


@pytest.mark.ros
def test_a_composed_container_ends_cleanly_when_its_shutdown_node_finishes(
    ros_graph: GraphFactory,
) -> None:
    graph = ros_graph(
        {
            "mode": "composed",
            "nodes": [
                {"name": "talker", "node": "talker", "parameters": {"rate_hz": 50.0}},
                {
                    "name": "listener",
                    "node": "listener",
                    "parameters": {"count": 5},
                    "on_exit": "shutdown",
                },
            ],
        }
    )
    assert graph.wait(timeout=30) == 0
    lines = graph.lines("container")
    assert sum("heard" in line for line in lines) >= 5
    noise = [x for x in lines if "Traceback" in x or "never retrieved" in x]
    assert noise == []  # the multi-threaded executor shuts down without stray errors


@pytest.mark.ros
def test_processes_mode_gives_each_node_its_own_process(ros_graph: GraphFactory) -> None:
    graph = ros_graph(
        {"nodes": [_reporter("rep_a", remappings={"report": "/a"}), _reporter("rep_b")]}
    )
    (a,) = graph.collect("/a", String, 1)
    (b,) = graph.collect("/report", String, 1)
    assert json.loads(a.data)["pid"] != json.loads(b.data)["pid"]
    assert graph.stop() == 0


@pytest.mark.ros
@pytest.mark.parametrize("how", ["exit_code", "raise"])
def test_a_failing_node_stops_the_others_and_the_launch_fails(
    ros_graph: GraphFactory, how: str
) -> None:
    graph = ros_graph(
        {
            "nodes": [
                {"name": "talker", "node": "talker", "parameters": {"rate_hz": 20.0}},
                {
                    "name": "failer",
                    "node": FAILER,
                    "parameters": {"delay": 1.0, "code": 3, "raise_error": how == "raise"},
                },
            ]
        }
    )
    assert graph.wait(timeout=60) == 1
    assert graph.launch is not None
    procs = {p.name: p for p in graph.launch.processes}
    assert procs["failer"].returncode == (3 if how == "exit_code" else 1)
    assert procs["talker"].returncode == 0  # stopped cleanly by SIGINT
    assert graph.launch.failures == [f"failer exited with status {procs['failer'].returncode}"]
    if how == "raise":
        assert any("deliberate error in a callback" in line for line in graph.lines("failer"))


@pytest.mark.ros
def test_harness_raises_when_a_node_dies_while_waiting(ros_graph: GraphFactory) -> None:
    graph = ros_graph({"nodes": [{"name": "failer", "node": FAILER, "parameters": {"delay": 0.2}}]})
    with pytest.raises(GraphError, match="failer exited with status 3"):
        graph.wait_for_topic("/never", timeout=30)


@pytest.mark.ros
def test_respawn_restarts_a_failing_node_up_to_the_limit(ros_graph: GraphFactory) -> None:
    graph = ros_graph(
        {
            "nodes": [
                {
                    "name": "failer",
                    "node": FAILER,
                    "parameters": {"delay": 0.1},
                    "respawn": True,
                    "respawn_delay": 0.1,
                    "max_respawns": 2,
                }
            ]
        }
    )
    assert graph.wait(timeout=60) == 1
    assert graph.launch is not None
    assert graph.launch.processes[0].restarts == 2


@pytest.mark.ros
def test_a_node_ignoring_sigint_is_terminated_and_reported(ros_graph: GraphFactory) -> None:
    ignore = "import signal, time; signal.signal(signal.SIGINT, signal.SIG_IGN); time.sleep(60)"
    graph = ros_graph(
        {
            "shutdown_timeout": 1.0,
            "nodes": [{"name": "stubborn", "command": [PYTHON, "-c", ignore]}],
        }
    )
    time.sleep(0.5)
    t0 = time.monotonic()
    assert graph.stop() == 1
    assert time.monotonic() - t0 < 10
    assert graph.launch is not None
    assert graph.launch.unclean == ["stubborn needed SIGTERM"]


@pytest.mark.ros
def test_a_stop_last_node_is_stopped_after_the_others_have_exited(
    ros_graph: GraphFactory, tmp_path: Path
) -> None:
    """A recorder (``stop_last``) must still run while the stages stop: they may publish a
    last result. A node taking 1 s to stop has exited before the stop_last one gets SIGINT."""
    slow = (
        "import signal, sys, time\n"
        "def stop(*_):\n"
        "    time.sleep(1.0)\n"
        f"    open({str(tmp_path / 'slow_exit')!r}, 'w').write(repr(time.time()))\n"
        "    sys.exit(0)\n"
        "signal.signal(signal.SIGINT, stop)\n"
        "while True: time.sleep(0.05)\n"
    )
    sink = (
        "import signal, sys, time\n"
        "def stop(*_):\n"
        f"    open({str(tmp_path / 'sink_sigint')!r}, 'w').write(repr(time.time()))\n"
        "    sys.exit(0)\n"
        "signal.signal(signal.SIGINT, stop)\n"
        "while True: time.sleep(0.05)\n"
    )
    graph = ros_graph({"nodes": [
        {"name": "sink", "command": [PYTHON, "-c", sink], "stop_last": True},
        {"name": "slow", "command": [PYTHON, "-c", slow]},
    ]})  # fmt: skip
    time.sleep(1.0)
    assert graph.stop() == 0
    slow_exit = float((tmp_path / "slow_exit").read_text())
    sink_sigint = float((tmp_path / "sink_sigint").read_text())
    assert sink_sigint > slow_exit, (sink_sigint, slow_exit)


def test_stop_last_must_be_a_boolean() -> None:
    with pytest.raises(ConfigError, match="'stop_last' must be true or false"):
        parse_launch({"version": 1, "nodes": [
            {"name": "a", "command": ["true"], "stop_last": "yes"}]})  # fmt: skip


@pytest.mark.ros
def test_a_node_hung_while_stopping_leaves_its_tracebacks_in_its_log(
    ros_graph: GraphFactory,
) -> None:
    """Before SIGKILL the launcher asks a hung node for its threads' tracebacks: CI once saw a
    node ignore SIGINT and SIGTERM with nothing in its log, so nobody could tell where it hung."""
    hanger = {"name": "hanger", "node": "tests.ros.graph_nodes:Hanger"}
    graph = ros_graph({"shutdown_timeout": 1.0, "kill_timeout": 1.0, "nodes": [hanger]})
    graph.collect("/report", String, 1)
    assert graph.stop() == 1
    assert graph.launch is not None
    assert graph.launch.unclean[0] == "hanger needed SIGTERM", graph.launch.unclean
    log = "\n".join(graph.lines("hanger"))
    assert "hang_in_a_callback" in log, log


@pytest.mark.ros
def test_an_unknown_node_class_fails_at_start_with_the_reason(ros_graph: GraphFactory) -> None:
    graph = ros_graph({"nodes": [{"name": "ghost", "node": "tests.ros.graph_nodes:NoSuchNode"}]})
    assert graph.wait(timeout=30) == 1
    assert any("has no 'NoSuchNode'" in line for line in graph.lines("ghost"))


@pytest.mark.ros
def test_ctrl_c_on_glamr_launch_stops_every_node_cleanly(tmp_path: Path) -> None:
    """The real CLI: SIGINT (what Ctrl-C sends) -> every node stopped, exit status 0."""
    launch_file = ROOT / "glamr_ros" / "launch" / "talker_listener.yaml"
    proc = subprocess.Popen(
        [PYTHON, "-m", "glamr_ros.tools.cli", "launch", str(launch_file), "count:=0",
         "--log-dir", str(tmp_path / "logs")],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )  # fmt: skip
    assert proc.stdout is not None
    pids: list[int] = []
    lines: list[str] = []
    deadline = time.monotonic() + 60
    for line in proc.stdout:
        lines.append(line)
        if "started" in line and "(pid " in line:
            pids.append(int(line.split("(pid ")[1].split(")")[0]))
        if "heard 'hello from the launcher 2'" in line:
            break
        if time.monotonic() > deadline:
            break
    else:
        pytest.fail("launcher ended early:\n" + "".join(lines))
    assert len(pids) == 2
    proc.send_signal(signal.SIGINT)
    rest, _ = proc.communicate(timeout=30)
    assert proc.returncode == 0, "".join(lines) + rest
    assert "stopping (SIGINT received)" in rest
    for pid in pids:  # children are reaped by the launcher: gone
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)
    # The node's own log file got its output (the listener may miss the first messages, sent
    # before discovery matched it, so only the one the test waited for is certain).
    assert "heard 'hello from the launcher 2'" in (tmp_path / "logs" / "listener.log").read_text()


@pytest.mark.ros
def test_a_second_ctrl_c_escalates_at_once(tmp_path: Path) -> None:
    ignore = "import signal, time; signal.signal(signal.SIGINT, signal.SIG_IGN); time.sleep(60)"
    launch_file = tmp_path / "stubborn.yaml"
    launch_file.write_text(
        json.dumps(  # JSON is YAML
            {
                "shutdown_timeout": 30,
                "nodes": [{"name": "stubborn", "command": [PYTHON, "-c", ignore]}],
            }
        )
    )
    proc = subprocess.Popen(
        [PYTHON, "-m", "glamr_ros.tools.cli", "launch", str(launch_file)],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )  # fmt: skip
    assert proc.stdout is not None
    for line in proc.stdout:
        if "started stubborn" in line:
            break
    time.sleep(0.5)
    t0 = time.monotonic()
    proc.send_signal(signal.SIGINT)
    time.sleep(1.0)
    proc.send_signal(signal.SIGINT)  # the node ignores SIGINT: without this, 30 s until SIGTERM
    rest, _ = proc.communicate(timeout=20)
    assert time.monotonic() - t0 < 10, rest
    assert proc.returncode == 1 and "stubborn needed SIGTERM" in rest
