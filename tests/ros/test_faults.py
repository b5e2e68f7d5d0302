"""Fault injection for ``glamr run`` (issue 20): hostile bags made here and signals, each case
checked for its exit status, a one-line message without a traceback, a bounded wall time, no
process left behind, a finalised outputs bag and the loss reported.

Bags are made from a small synthetic observation-level bag (stages II-IV, no detector: quick to
start) or tiny image bags (tests/bag_helpers.py). Leftover processes are found by their command
line, which holds the run's output folder (each node runs ``node_runner <out>/logs/...``).

The fault matrix (issue 20): every case records one row from its real run (case, exit status,
the last ``glamr`` line of its output, wall time against its bound, processes left, traceback,
outputs bag finalised, the loss the summary reports). With ``GLAMR_FAULT_MATRIX=PREFIX`` set,
the rows of the cases that ran are written to ``PREFIX.md`` / ``.json`` when the module ends
(glamr_core.bench.report), e.g.::

    GLAMR_FAULT_MATRIX=docs/results/fault_matrix python -m pytest tests/ros/test_faults.py

(the slow cases run too unless deselected with ``-m "not slow"``, as scripts/test.sh does).
"""

from __future__ import annotations

import json
import os
import signal
import struct
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from glamr_core import bagio
from glamr_core.synth.bags import write_sequence_bag
from glamr_core.synth.scene import SequenceSpec, generate_sequence
from tests.bag_helpers import image_msg
from tests.core.synth.helpers import joints_fn, pool

ROOT = Path(__file__).resolve().parents[2]
OBS = "/glamr/observations"
MATRIX_ENV = "GLAMR_FAULT_MATRIX"
"""Report prefix the fault matrix of this module's run is written to (unset: not written)."""
_MATRIX: list[dict[str, Any]] = []


@pytest.fixture(scope="module", autouse=True)
def fault_matrix() -> Iterator[list[dict[str, Any]]]:
    """The rows recorded by this module's cases; written at the end where MATRIX_ENV is set."""
    yield _MATRIX
    prefix = os.environ.get(MATRIX_ENV)
    if prefix and _MATRIX:
        write_fault_matrix(Path(prefix), _MATRIX)


def _synth_bag(path: Path, seconds: float = 2.0, people: int = 2) -> Path:
    spec = SequenceSpec(name="t", seed=3, duration_s=seconds, num_people=people)
    return write_sequence_bag(generate_sequence(spec, pool(), joints_fn, "test"), path)


def _restamp(data: bytes, stamp_ns: int) -> bytes:
    """CDR bytes of a message whose first field is a Header, with another header stamp."""
    endian = "<" if data[1] == 1 else ">"
    sec, nsec = divmod(stamp_ns, 1_000_000_000)
    return data[:4] + struct.pack(f"{endian}iI", sec, nsec) + data[12:]


def _rewrite(src: Path, dst: Path, change: object) -> Path:
    """A copy of ``src`` where ``change(index, data) -> bytes | None`` rewrites (or, with
    None, drops) each message of /glamr/observations; other topics are copied."""
    with bagio.BagReader(src) as r, bagio.BagWriter(dst) as w:
        for t, info in r.topics.items():
            w.add_topic(t, info.msgtype)
        i = 0
        for m in r.messages():
            data = bytes(m.data)
            if m.topic == OBS:
                new = change(i, data)  # type: ignore[operator]
                i += 1
                if new is None:
                    continue
                data = new
            w.write(m.topic, m.stamp_ns, data)
    return dst


def _leftovers(out: Path) -> list[str]:
    """Processes still alive whose command line names ``out`` (the run's nodes)."""
    found = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit() or int(d.name) == os.getpid():
            continue
        try:
            cmd = (d / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
            state = next(
                (ln for ln in (d / "status").read_text().splitlines() if ln.startswith("State")),
                "",
            )
        except OSError:
            continue
        if str(out) in cmd and "zombie" not in state:
            found.append(f"{d.name}: {cmd[:160]}")
    return found


def _wait_no_leftovers(out: Path, within: float = 15.0) -> list[str]:
    deadline = time.monotonic() + within
    while (left := _leftovers(out)) and time.monotonic() < deadline:
        time.sleep(0.2)
    return left


def _start(bag: Path, out: str, *extra: str, cwd: Path = ROOT) -> subprocess.Popen[str]:
    cmd = [sys.executable, "-m", "glamr_ros.tools.cli", "run", str(bag), "--out", out,
           "--quiet", "--no-video", *extra]  # fmt: skip
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.Popen(cmd, cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True, start_new_session=True, env=env)  # fmt: skip


def _run(bag: Path, out: Path | str, *extra: str, cwd: Path = ROOT, bound: float = 240.0,
         case: str | None = None) -> tuple[int, str, float]:  # fmt: skip
    """Run ``glamr run`` to its end (a hang past ``bound`` s fails the test); with ``case``,
    record its fault-matrix row."""
    t0 = time.monotonic()
    proc = _start(bag, str(out), *extra, cwd=cwd)
    try:
        text, _ = proc.communicate(timeout=bound)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        text, _ = proc.communicate()
        if case:
            _record(case, None, text, time.monotonic() - t0, cwd / out, bound)
        pytest.fail(f"glamr run still running after {bound} s (a hang):\n{text[-3000:]}")
    wall = time.monotonic() - t0
    if case:
        _record(case, proc.returncode, text, wall, cwd / out, bound)
    return proc.returncode, text, wall


# -- the fault matrix --------------------------------------------------------------------------


def _message(text: str, out: Path) -> str:
    """The last line ``glamr`` printed about the run (its verdict), else the last line."""
    lines = [ln.strip() for ln in text.splitlines() if ln.strip()]
    mine = [ln for ln in lines if ln.startswith("glamr")]
    line = (mine or lines or [""])[-1]
    if "pytest-" in str(out.parent):
        line = line.replace(str(out.parent), "TMP")
    return line[:200]


def _loss_reported(out: Path) -> str:
    """What summary.json says was lost (and what the outputs bag misses)."""
    path = out / "summary.json"
    if not path.exists():
        return "no summary.json"
    s = json.loads(path.read_text())
    lost = s["lost"]
    text = f"{lost['frames']} of {lost['of']} lost"
    if lost["frames"]:
        text += f" ({lost['why'][:120]})"
    if s["timings"].get("interrupted"):
        text += f", interrupted by {s['timings'].get('signal')}"
    if s["timings"].get("recording_losses"):
        text += f", outputs bag short: {s['timings']['recording_losses']}"
    return text + f"; {s['frames_out']} frames committed"


def _record(case: str, rc: int | None, text: str, wall: float, out: Path, bound: float,
            within: float = 15.0) -> list[str]:  # fmt: skip
    """Add one fault-matrix row from a real run; returns the processes left after waiting
    up to ``within`` s (the orphans)."""
    left = _wait_no_leftovers(out, within)
    finalised = "-"
    if (out / "outputs").exists():
        try:
            finalised = f"yes ({sum(_readable(out / 'outputs').values())} messages)"
        except Exception as err:  # reported in the matrix; the test asserts it
            finalised = f"no: {err}"[:120]
    _MATRIX.append({
        "case": case, "exit_status": rc, "message": _message(text, out),
        "time_s": round(wall, 1), "bound_s": bound, "hang": rc is None,
        "orphans": len(left), "traceback": "Traceback" in text or "terminate called" in text,
        "outputs_finalised": finalised, "loss_reported": _loss_reported(out),
    })  # fmt: skip
    return left


def write_fault_matrix(prefix: Path, rows: list[dict[str, Any]]) -> None:
    """The fault matrix as ``prefix``.md / .json (glamr_core.bench.report)."""
    from glamr_core.bench.report import write_report

    def cell(v: object) -> str:
        return str(v).replace("|", "\\|")

    lines = [
        "Every case is a real `glamr run` (or a node graph) started by "
        "tests/ros/test_faults.py; the rows are what those runs did.",
        "",
        "| case | exit status | message | time s (bound) | orphans | traceback | outputs bag "
        "finalised | loss reported (summary.json) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {cell(r['case'])} | {'hang' if r['hang'] else r['exit_status']} | "
            f"`{cell(r['message'])}` | {r['time_s']} ({r['bound_s']:g}) | {r['orphans']} | "
            f"{'yes' if r['traceback'] else 'no'} | {cell(r['outputs_finalised'])} | "
            f"{cell(r['loss_reported'])} |"
        )
    totals = {
        "cases": len(rows), "hangs": sum(r["hang"] for r in rows),
        "orphans": sum(r["orphans"] for r in rows),
        "tracebacks": sum(r["traceback"] for r in rows),
    }  # fmt: skip
    lines += ["", ", ".join(f"{k}: {v}" for k, v in totals.items()) + "."]
    write_report(prefix, "Fault matrix: glamr run under hostile input and signals (issue 20)",
                 "\n".join(lines), {"rows": rows, "totals": totals},
                 command=f"{MATRIX_ENV}={prefix} python -m pytest "
                 "tests/ros/test_faults.py")  # fmt: skip


def _no_traceback(text: str) -> None:
    assert "Traceback" not in text and "terminate called" not in text, text[-4000:]


def _wait_playing(proc: subprocess.Popen[str], out: Path, timeout: float = 150.0) -> None:
    log = out / "logs" / "player" / "bag_player.log"
    deadline = time.monotonic() + timeout
    while not (log.exists() and "matched" in log.read_text()):
        assert proc.poll() is None, proc.stdout.read() if proc.stdout else ""
        assert time.monotonic() < deadline, "the player never started playing"
        time.sleep(0.1)


def _playing_run(tmp_path: Path, *extra: str) -> tuple[subprocess.Popen[str], Path]:
    """``glamr run`` of an 8 s, 240-frame one-person observation bag at rate 1, returned
    once the player is playing."""
    bag = _synth_bag(tmp_path / "seq", seconds=8.0, people=1)
    out = tmp_path / "run"
    proc = _start(bag, str(out), *extra, "--param", "bag_player.rate:=1.0")
    _wait_playing(proc, out)
    return proc, out


def _readable(bag: Path) -> dict[str, int]:
    with bagio.BagReader(bag) as r:
        return {t: sum(1 for _ in r.messages([t])) for t in r.topics}


# -- hostile bags ------------------------------------------------------------------------------


def test_every_frame_rejected_ends_at_once_with_the_loss_and_exit_1(tmp_path: Path) -> None:
    """Every observation undecodable (the pre-flight check does not decode observations): the
    stages announce empty ends instead of waiting, the run ends (no 3600 s hang), exits 1 naming
    the rejection, and the summary and the outputs bag are written."""
    bag = _rewrite(_synth_bag(tmp_path / "seq"), tmp_path / "bad", lambda i, d: d[:40])
    out = tmp_path / "run"
    rc, text, wall = _run(bag, out, "--timeout", "200", bound=230,
                          case="every frame rejected in the graph (undecodable observations)")
    _no_traceback(text)
    assert rc == 1, text
    assert "60 of 60 frames lost" in text and "rejected by infiller" in text, text
    assert wall < 200
    s = json.loads((out / "summary.json").read_text())
    assert s["frames_out"] == 0 and s["lost"]["share"] == 1.0
    assert int(s["timings"]["stages"]["infiller"]["rejected"]) == 60
    _readable(out / "outputs")
    assert _wait_no_leftovers(out) == []


def _image_bag(path: Path, n: int, **kw: object) -> Path:
    """``n`` tiny rgb8 frames; ``kw`` changes fields of every message (encoding, width, ...)."""
    with bagio.BagWriter(path) as bag:
        bag.add_topic("/camera/image_raw", "sensor_msgs/msg/Image")
        for i in range(n):
            stamp = 1_700_000_000_000_000_000 + i * 33_333_333
            msg = image_msg(i, stamp, 48, 64)
            for k, v in kw.items():
                setattr(msg, k, v)
            bag.write_msg("/camera/image_raw", stamp, msg)
    return path


@pytest.mark.parametrize(
    ("fields", "message"),
    [
        ({"encoding": "mono8"}, "stage I needs a colour image"),
        ({"encoding": "yuv422_weird"}, "is usable"),
        ({"width": 0, "height": 0, "step": 0}, "has no pixels"),
        ({"width": 640}, "bytes (step >="),
    ],
    ids=["mono", "unknown_encoding", "0x0", "size_mismatch"],
)
def test_a_bag_with_no_usable_frame_is_refused_before_anything_starts(
    tmp_path: Path, fields: dict[str, object], message: str
) -> None:
    bag = _image_bag(tmp_path / "bag", 5, **fields)
    out = tmp_path / "run"
    rc, text, wall = _run(bag, out, bound=60, case=f"no usable frame: {fields}")
    _no_traceback(text)
    assert rc == 1 and "none of the 5 frames checked" in text and message in text, text
    assert wall < 30 and not out.exists()


def test_garbage_metadata_is_blamed_on_metadata_not_on_the_mcap(tmp_path: Path) -> None:
    bag = _synth_bag(tmp_path / "seq", seconds=0.5, people=1)
    for i, garbage in enumerate(["hello world\n", "rosbag2_bagfile_information: [unclosed\n",
                                 "rosbag2_bagfile_information: {version: 9}\n"]):  # fmt: skip
        (bag / "metadata.yaml").write_text(garbage)
        rc, text, _ = _run(bag, tmp_path / f"run{i}", bound=60,
                           case=f"garbage metadata.yaml: {garbage.strip()!r}")
        _no_traceback(text)
        assert rc == 1 and "metadata.yaml" in text and "MCAP" not in text, text


@pytest.mark.parametrize("where", ["a_file", "under_a_file", "proc"])
def test_an_unwritable_out_is_one_line_and_exit_1(tmp_path: Path, where: str) -> None:
    bag = _synth_bag(tmp_path / "seq", seconds=0.5, people=1)
    (tmp_path / "f").write_text("x")
    out = {"a_file": tmp_path / "f", "under_a_file": tmp_path / "f" / "run",
           "proc": Path("/proc/glamr_run")}[where]  # fmt: skip
    rc, text, _ = _run(bag, out, bound=60, case=f"unwritable --out: {where.replace('_', ' ')}")
    _no_traceback(text)
    lines = [ln for ln in text.splitlines() if "error" in ln]
    assert rc == 1 and len(lines) == 1 and str(out) in lines[0], text


def test_stamp_faults_are_counted_dropped_and_cut(tmp_path: Path) -> None:
    """A 1-hour stamp jump (a discontinuity: the infiller cuts its streams, the real-time
    factor ignores it), a duplicate stamp (dropped once, counted) in one run; exit 0."""
    hour = 3600 * 1_000_000_000
    stamps: list[int] = []

    def change(i: int, d: bytes) -> bytes:
        stamps.append(bagio.header_stamp_ns(d))
        if i == 10:  # the same stamp as frame 9
            return _restamp(d, stamps[9])
        return _restamp(d, stamps[i] + hour) if i >= 30 else d

    bag = _rewrite(_synth_bag(tmp_path / "seq", people=1), tmp_path / "stamps", change)
    out = tmp_path / "run"
    rc, text, _ = _run(bag, out, case="1-hour stamp jump + a duplicate stamp")
    _no_traceback(text)
    assert rc == 0, text
    s = json.loads((out / "summary.json").read_text())
    check = s["input_check"]
    assert check["duplicate_stamps"] == 1 and len(check["stamp_gaps"]) == 1, check
    assert check["stamp_gaps"][0]["frame"] == 30
    assert s["bag_duration_s"] < 5.0  # not an hour
    assert s["frames_out"] == 59 and s["missing_frames"] == [], s["frames_out"]
    stages = s["timings"]["stages"]
    assert stages["infiller"]["discontinuities"] == "1", stages["infiller"]
    assert int(stages["infiller"]["rejected"]) == 1  # the duplicate, dropped
    assert "duplicate stamp" in text and "stamp gap of 3600.0 s" in text, text


def test_relative_out_from_another_folder_and_every_per_person_message_recorded(
    tmp_path: Path,
) -> None:
    """``--out`` and the bag relative to a folder that is not the repository root; the
    per-person REP-155 topics are in the outputs bag from their first message (as many as the
    optimizer published), and the summary reports no recording loss."""
    _synth_bag(tmp_path / "seq", people=2)
    rc, text, _ = _run(Path("seq"), "rel/run", cwd=tmp_path,
                       case="relative --out and bag from another folder; per-person topics")
    _no_traceback(text)
    assert rc == 0, text
    out = tmp_path / "rel" / "run"
    s = json.loads((out / "summary.json").read_text())
    assert s["timings"]["recording_losses"] == {}
    ends = s["timings"]["stage_ends"]
    counts = _readable(out / "outputs")
    person = [t for t in ends if t.startswith("/humans/bodies/") and "#" not in t]
    assert len(person) >= 4, ends
    for t in person:
        assert counts.get(t) == ends[t], (t, counts.get(t), ends[t])
    # every consumer declared ready (glamr run's own subscriptions too) took the player's done
    # message: no 30 s wait for one that never subscribes to it
    player_log = (out / "logs" / "player" / "bag_player.log").read_text()
    assert "WARN" not in player_log, player_log
    assert s["timings"]["player_done"]["/glamr/observations"] == 60, s["timings"]["player_done"]


# -- signals -----------------------------------------------------------------------------------


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT], ids=["sigterm", "sigint_twice"])
def test_a_signal_stops_every_node_and_finalises_the_outputs(
    tmp_path: Path, sig: signal.Signals
) -> None:
    """SIGTERM (kill, timeout, CI) stops the run like Ctrl-C: exit 143, no node left, the
    outputs bag finalised. A second Ctrl-C mid-run hurries the stop and does not claim the
    run was interrupted during start-up."""
    proc, out = _playing_run(tmp_path)
    time.sleep(2.0)
    t0 = time.monotonic()
    os.kill(proc.pid, sig)
    if sig == signal.SIGINT:
        time.sleep(0.3)
        os.kill(proc.pid, sig)
    text, _ = proc.communicate(timeout=60)
    wall = time.monotonic() - t0
    name = "SIGTERM" if sig == signal.SIGTERM else "Ctrl-C twice"
    left = _record(f"{name} to glamr run mid-run", proc.returncode, text, wall, out, 30, 5.0)
    assert wall < 30
    _no_traceback(text)
    assert proc.returncode == 128 + sig, text
    assert "during start-up" not in text, text
    assert left == []
    assert (out / "summary.json").exists()
    _readable(out / "outputs")


def test_nodes_die_with_a_killed_glamr_run_and_the_bag_is_finalised(tmp_path: Path) -> None:
    """SIGKILL of ``glamr run`` (no chance to stop anything): every node gets SIGTERM from the
    kernel (PR_SET_PDEATHSIG) and ends; the recorder finalises its bag."""
    proc, out = _playing_run(tmp_path)
    assert _leftovers(out), "no node found by its command line"
    time.sleep(1.0)
    t0 = time.monotonic()
    os.kill(proc.pid, signal.SIGKILL)
    text, _ = proc.communicate(timeout=30)
    left = _record("SIGKILL to glamr run mid-run", proc.returncode, text,
                   time.monotonic() - t0, out, 30, 20.0)  # fmt: skip
    assert left == []
    counts = _readable(out / "outputs")
    assert counts.get("/glamr/observations", 0) > 0


def test_a_0x0_image_is_rejected_and_tracker_hmr_keeps_running(ros_graph: Any) -> None:
    """docs/graph.md promises rejection: a 0x0 Image (which made cv2 assert in stage I) is
    counted as rejected on /diagnostics with the reason; the node keeps running."""
    from diagnostic_msgs.msg import DiagnosticArray
    from sensor_msgs.msg import Image

    params = {"lockstep": False, "camera_motion": False}
    g = ros_graph({"nodes": [{"name": "tracker_hmr", "node": "tracker_hmr",
                              "parameters": params}]})  # fmt: skip
    g.wait_for_subscribers("/camera/image_raw", timeout=120)
    diag = g.subscribe("/diagnostics", DiagnosticArray)
    pub = g.publisher("/camera/image_raw", Image)
    g.wait_until(lambda: pub.get_subscription_count() > 0, 10, "match")
    msg = Image(height=0, width=0, encoding="rgb8", step=0)
    msg.header.stamp.sec = 5
    pub.publish(msg)

    def rejected() -> list[str]:
        return [s.message for d in diag.messages for s in d.status
                if s.name == "/tracker_hmr" and s.level == b"\x02"]  # fmt: skip

    t0 = time.monotonic()
    g.wait_until(lambda: bool(rejected()), 60, "an ERROR diagnostic from tracker_hmr")
    _MATRIX.append({
        "case": "a 0x0 image to tracker_hmr (node graph, not glamr run)",
        "exit_status": "node keeps running", "message": f"/diagnostics ERROR: {rejected()[0]}",
        "time_s": round(time.monotonic() - t0, 1), "bound_s": 60, "hang": False,
        "orphans": 0, "traceback": False, "outputs_finalised": "-",
        "loss_reported": "counted as rejected on /diagnostics",
    })  # fmt: skip
    assert "has no pixels" in rejected()[0], rejected()
    time.sleep(1.0)
    g.check_alive()


def test_a_looped_bag_runs_on_as_one_stream_and_ctrl_c_stops_it(tmp_path: Path) -> None:
    """``--param bag_player.loop:=true``: every pass continues the stamps (loop_restamp), so
    the graph commits frames of several passes instead of rejecting the repeats; Ctrl-C stops
    it within seconds, no node left."""
    bag = _synth_bag(tmp_path / "seq", seconds=1.0, people=1)
    out = tmp_path / "run"
    proc = _start(bag, str(out), "--param", "bag_player.loop:=true", "--max-loss", "1",
                  "--interrupt-summary-frames", "10")  # fmt: skip
    _wait_playing(proc, out)
    time.sleep(20.0)
    t0 = time.monotonic()
    os.kill(proc.pid, signal.SIGINT)
    text, _ = proc.communicate(timeout=60)
    wall = time.monotonic() - t0
    left = _record("looped bag (bag_player.loop), Ctrl-C after 20 s", proc.returncode, text,
                   wall, out, 20, 5.0)  # fmt: skip
    assert wall < 20, text
    _no_traceback(text)
    assert proc.returncode == 130, text
    assert left == []
    s = json.loads((out / "summary.json").read_text())
    assert s["frames_out"] > s["frames_in"] == 30, s["frames_out"]
    assert s["duplicate_frames"] == 0
    # the counts cover every committed frame, the per-frame figures the last 10 (a long run
    # interrupted must not spend minutes summarising)
    # (glamr run's own count; the recorder is stopped last, so it has every one of them: CI
    # once saw 1045 against 1040 when all nodes got SIGINT at once)
    recorded = _readable(out / "outputs")["/humans/global_poses"]
    assert s["frames_out"] == recorded, (s["frames_out"], recorded)
    w = s["figures_over"]
    assert w["of"] == s["frames_out"] and w["frames"] == 10, w
    assert max(p["frames"] for p in s["people"].values()) <= w["frames"], s["people"]
    assert s["world"]["reprojection_px"]["median"] is not None, s["world"]


def _drop_person_after(frame: int, keep: int = 1) -> Any:
    """A ``_rewrite`` change: from observation ``frame`` on, only the first ``keep`` people."""
    store = bagio.typestore()

    def change(i: int, data: bytes) -> bytes:
        if i < frame:
            return data
        msg = store.deserialize_cdr(data, "glamr_msgs/msg/PersonObservationArray")
        msg.people = msg.people[:keep]
        return bytes(store.serialize_cdr(msg, "glamr_msgs/msg/PersonObservationArray"))

    return change


def test_a_person_who_left_has_their_topics_retired_and_nothing_is_lost(tmp_path: Path) -> None:
    """A long run must not keep every person ever seen: once a person has been gone for
    ``optimizer.person_topic_retire_s`` of image time, stage IV destroys their
    /humans/bodies/<id>/ publishers and the recorder, ``recorder.person_topic_idle_s`` later,
    its subscriptions; every message they published is still in the outputs bag."""
    src = _synth_bag(tmp_path / "seq", seconds=6.0, people=2)
    bag = _rewrite(src, tmp_path / "leaves", _drop_person_after(30))
    out = tmp_path / "run"
    # played in real time (rate 1): a quiet machine ran the bag at 87 frames/s, so the 5 s after
    # the person left lasted less than the 2 s of wall time a retirement also waits for
    rc, text, _ = _run(bag, out, "--param", "optimizer.person_topic_retire_s:=0.5",
                       "--param", "recorder.person_topic_idle_s:=0.5",
                       "--param", "bag_player.rate:=1.0", bound=240,
                       case="a person leaves mid-run (topics retired)")  # fmt: skip
    _no_traceback(text)
    assert rc == 0, text
    s = json.loads((out / "summary.json").read_text())
    assert s["timings"]["recording_losses"] == {}, s["timings"]["recording_losses"]
    with bagio.BagReader(out / "outputs") as r:
        diag = [r.deserialize(m) for m in r.messages(["/diagnostics"])]
    vals = [{kv.key: kv.value for kv in st.values} for d in diag for st in d.status
            if st.name.lstrip("/") == "optimizer"]  # fmt: skip
    assert int(vals[-1]["person_topics_retired"]) == 1, vals[-1]
    assert int(vals[-1]["person_topics_open"]) == 1, vals[-1]
    log = (out / "logs" / "graph" / "recorder.log").read_text()
    gone = [ln.split("stopped recording /humans/bodies/")[1].split(":")[0]
            for ln in log.splitlines() if "stopped recording /humans/bodies/" in ln]  # fmt: skip
    # first roi, skeleton2d, joint_states of the one who left; then maybe the other person's,
    # once the stages have stopped (the recorder is stopped last and sees their publishers go)
    left = {g.split("/")[0] for g in gone[:3]}
    assert len(left) == 1 and {g.split("/")[1] for g in gone[:3]} == {
        "roi", "skeleton2d", "joint_states"}, gone  # fmt: skip
    assert all(not g.startswith(f"{next(iter(left))}/") for g in gone[3:]), gone


# -- more cases (issue 20's list and a few of our own) ------------------------------------------


@pytest.mark.parametrize(
    ("param", "message"),
    [
        ("optimizer.weights.lamda_vo:=0", "did you mean weights.lambda_vo"),
        ("optimzer.causal.lag:=5", "did you mean optimizer"),
        ("optimizer.causal.lag:=five", "optimizer.causal.lag"),
        ("infiller.lag:=", "empty value"),
        ("bag_player.rate:=fast", "bag_player.rate"),
    ],
    ids=["typo_name", "unknown_node", "wrong_type", "empty", "player_wrong_type"],
)
def test_a_bad_param_is_refused_before_anything_starts(
    tmp_path: Path, param: str, message: str
) -> None:
    bag = _synth_bag(tmp_path / "seq", seconds=0.5, people=1)
    out = tmp_path / "run"
    rc, text, wall = _run(bag, out, "--param", param, bound=90, case=f"--param {param}")
    _no_traceback(text)
    assert rc == 1 and message in text, text
    assert "optimizer, optimizer" not in text  # each node named once
    assert wall < 60 and not out.exists()  # the Python start-up alone took 30 s under load 25


def test_a_truncated_mcap_is_one_line_and_exit_1(tmp_path: Path) -> None:
    """The bag's MCAP file cut in half (a copy interrupted): refused before anything
    starts, the message names the file."""
    bag = _synth_bag(tmp_path / "seq", seconds=1.0, people=1)
    mcap = next(bag.glob("*.mcap"))
    mcap.write_bytes(mcap.read_bytes()[: mcap.stat().st_size // 2])
    out = tmp_path / "run"
    rc, text, wall = _run(bag, out, bound=90, case="MCAP file truncated to half")
    _no_traceback(text)
    assert rc == 1 and "the MCAP file is truncated" in text and str(bag) in text, text
    assert wall < 60 and not out.exists()


def test_two_thirds_of_the_frames_lost_exits_1_with_the_summary(tmp_path: Path) -> None:
    """Two of every three observations undecodable: the run ends, the summary is written,
    and the exit status is 1 (more than --max-loss lost), naming the loss."""
    bag = _rewrite(_synth_bag(tmp_path / "seq"), tmp_path / "bad",
                   lambda i, d: d if i % 3 == 0 else d[:40])  # fmt: skip
    out = tmp_path / "run"
    rc, text, _ = _run(bag, out, bound=240, case="two thirds of the frames undecodable")
    _no_traceback(text)
    assert rc == 1, text
    assert "40 of 60 frames lost" in text and "rejected by infiller" in text, text
    s = json.loads((out / "summary.json").read_text())
    assert s["lost"]["frames"] == 40 and s["frames_out"] == 20
    _readable(out / "outputs")


def test_a_stage_node_that_dies_without_respawn_fails_the_run_and_leaves_nothing(
    tmp_path: Path,
) -> None:
    """A crash (SIGKILL of the optimizer, no --respawn): glamr run stops the other nodes,
    exits 1 naming the node, the outputs bag is finalised, no process is left, and the
    summary of the frames committed before the crash is written, naming the failure."""
    proc, out = _playing_run(tmp_path)
    time.sleep(2.0)
    t0 = time.monotonic()
    os.kill(int((out / "run_state" / "optimizer.started").read_text()), signal.SIGKILL)
    text, _ = proc.communicate(timeout=90)
    wall = time.monotonic() - t0
    left = _record("optimizer killed (SIGKILL) mid-run, no --respawn", proc.returncode, text,
                   wall, out, 60)  # fmt: skip
    _no_traceback(text)
    assert proc.returncode == 1 and "optimizer" in text, text
    assert wall < 60 and left == []
    counts = _readable(out / "outputs")
    s = json.loads((out / "summary.json").read_text())
    assert "optimizer" in s["timings"]["error"], s["timings"]
    assert s["frames_out"] == counts.get("/humans/global_poses", 0) < s["frames_in"]
    assert s["lost"]["share"] > 0 and "the run failed" in s["lost"]["why"], s["lost"]


@pytest.mark.slow
@pytest.mark.parametrize(
    ("node", "delay", "restart_s"),
    [("infiller", 0.3, 1.0), ("infiller", 3.0, 1.0), ("infiller", 7.0, 1.0),
     ("traj_pred", 3.0, 1.0), ("infiller", 3.0, 25.0), ("traj_pred", 3.0, 25.0)],
    ids=["first_stage_early", "first_stage_mid", "first_stage_late", "middle_stage_mid",
         "first_stage_slow_restart", "middle_stage_slow_restart"],
)  # fmt: skip
def test_a_respawned_stage_node_receives_input_again(
    tmp_path: Path, node: str, delay: float, restart_s: float
) -> None:
    """Issue 20: "a respawned infiller received nothing after its restart". ``--respawn`` and
    the node SIGKILLed ``delay`` s into an 8 s, 240-frame stream at rate 1: as the first
    (acking) stage just after the start, mid-run and near the end, and as a middle stage.
    The restarted process (a new pid in its start marker) takes frames in again (its own
    /diagnostics count), the run ends with exit 0 and only the frames lost with the killed
    process are missing (a middle stage: what its upstream published while it was down; the
    stream still reaches its end). The cause seen: a restart slower than the downstream's 20 s
    "upstream gone" fallback (a torch node's start-up on a loaded machine) ended the
    downstream's stream first, so the restarted node's outputs reached only the recorder;
    ``restart_s`` 25 (--respawn-delay) makes every restart that slow."""
    proc, out = _playing_run(tmp_path, "--respawn", "--respawn-delay", str(restart_s),
                             "--max-loss", "1")  # fmt: skip
    marker = out / "run_state" / f"{node}.started"
    time.sleep(delay)
    killed = int(marker.read_text())
    t0 = time.monotonic()
    os.kill(killed, signal.SIGKILL)
    try:
        text, _ = proc.communicate(timeout=300)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGINT)
        text, _ = proc.communicate(timeout=60)
    left = _record(f"{node} killed (SIGKILL) {delay:g} s into the stream, --respawn "
                   f"(restart after {restart_s:g} s)",
                   proc.returncode, text, time.monotonic() - t0, out, 300)  # fmt: skip
    _no_traceback(text)
    assert proc.returncode == 0, text
    assert left == []
    assert int(marker.read_text()) != killed  # it was restarted
    s = json.loads((out / "summary.json").read_text())
    assert int(s["timings"]["stages"][node]["frames_in"]) > 0, s["timings"]["stages"][node]
    missing = s["missing_frames"]
    if node == "infiller":  # the first stage: the player waits for its rejoin
        assert 0 < len(missing) < 60, missing
    else:  # a middle stage misses what its upstream sent while it was down, not the rest
        assert 0 < len(missing) < 240 and 239 not in missing, missing
    assert s["frames_out"] == 240 - len(missing) and s["duplicate_frames"] == 0
