"""The GLAMR node graph over real DDS: stages II-IV vs the in-process chain, faults, outputs.

Every graph runs in its own ROS domain (glamr_ros.graph.session). Observation-level bags are made
here from the synthetic benchmark's generator (test skeleton, procedural motions).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch

from glamr_core import bagio, msgconv
from glamr_core.evaluation import score_sequence
from glamr_core.stages import InfillerStage, StreamingChain, TrajectoryStage
from glamr_core.synth.bags import read_result_bag, read_sequence_bag, write_sequence_bag
from glamr_core.synth.scene import SequenceSpec, generate_sequence
from glamr_ros.tools import run_offline
from tests.core.synth.helpers import joints_fn, pool

ROOT = Path(__file__).resolve().parents[2]


def _synth_bag(path: Path, seconds: float = 2.0, people: int = 2, seed: int = 3) -> Path:
    spec = SequenceSpec(name="t", seed=seed, duration_s=seconds, num_people=people)
    write_sequence_bag(generate_sequence(spec, pool(), joints_fn, "test"), path)
    return path


def _run_args(bag: Path, out: Path, **kw: Any) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    run_offline.add_arguments(parser)
    argv = [str(bag), "--out", str(out), "--quiet"]
    for k, v in kw.items():
        if v is True:
            argv.append(f"--{k.replace('_', '-')}")
        elif isinstance(v, list):
            for item in v:
                argv += [f"--{k}", item]
        else:
            argv += [f"--{k.replace('_', '-')}", str(v)]
    return parser.parse_args(argv)


def test_observation_bag_through_nodes_equals_in_process_chain(tmp_path: Path) -> None:
    bag = _synth_bag(tmp_path / "seq")
    out = tmp_path / "run"
    assert run_offline.run(_run_args(bag, out, no_video=True)) == 0
    summary = json.loads((out / "summary.json").read_text())
    seq = read_sequence_bag(bag)
    n = len(seq.observations)
    assert summary["frames_in"] == summary["frames_out"] == summary["committed"] == n
    assert summary["missing_frames"] == [] and summary["duplicate_frames"] == 0
    graph = read_result_bag(out / "outputs")
    torch.set_num_threads(1)
    ref = StreamingChain(message_precision=True).run(seq.observations)
    assert [f.stamp_ns for f in graph] == [f.stamp_ns for f in ref]
    for g, r in zip(graph, ref, strict=True):
        np.testing.assert_array_equal(g.T_world_cam, r.T_world_cam)
        assert [h.track_id for h in g.humans] == [h.track_id for h in r.humans]
        for a, b in zip(g.humans, r.humans, strict=True):
            np.testing.assert_array_equal(a.joints, b.joints)
            assert a.observed == b.observed
    m_graph = score_sequence("t", [graph], seq.ground_truth, 30.0).total.values
    m_ref = score_sequence("t", [ref], seq.ground_truth, 30.0).total.values
    for k, v in m_ref.items():
        assert (math.isnan(v) and math.isnan(m_graph[k])) or m_graph[k] == v, k
    # the other outputs, one per committed frame
    with bagio.BagReader(out / "outputs") as r:
        topics = r.topics
        counts = {t: sum(1 for _ in r.messages([t])) for t in topics}
        tf = [r.deserialize(m) for m in r.messages(["/tf"])]
        tracked = [r.deserialize(m) for m in r.messages(["/humans/bodies/tracked"])]
        diag = [r.deserialize(m) for m in r.messages(["/diagnostics"])]
    for t in ("/glamr/camera_pose", "/glamr/camera_path", "/glamr/markers", "/tf",
              "/humans/bodies/tracked"):  # fmt: skip
        assert counts[t] == n, t
    assert topics["/humans/bodies/p0/skeleton2d"].msgtype == "hri_msgs/msg/Skeleton2D"
    assert topics["/humans/bodies/p0/roi"].msgtype == "hri_msgs/msg/NormalizedRegionOfInterest2D"
    assert topics["/humans/bodies/p0/joint_states"].msgtype == "sensor_msgs/msg/JointState"
    assert {t.child_frame_id for t in tf[-1].transforms} == {"camera"} | {
        f"body_{h.track_id}" for h in graph[-1].humans
    }
    assert sorted(tracked[-1].ids) == sorted(
        msgconv.rep155_id(h.track_id) for h in graph[-1].humans
    )
    names = {s.name for d in diag for s in d.status}
    assert {"/infiller", "/traj_pred", "/optimizer"} <= names
    keys = {v.key for d in diag for s in d.status for v in s.values}
    assert {"rate_hz", "latency_ms_median", "queue_depth", "drops", "rejected"} <= keys
    assert (out / "top_down.png").stat().st_size > 1000
    # a clean end: no node logged a traceback or a FATAL while the run stopped it (the events
    # executor logged the stop signal's KeyboardInterrupt inside a timer callback so)
    for log in sorted((out / "logs").rglob("*.log")):
        text = log.read_text(errors="replace")
        for bad in ("Traceback", "FATAL", "raise KeyboardInterrupt"):
            assert bad not in text, f"{log.name}: {bad}"


def _traj_messages(seconds: float = 3.0) -> list[Any]:
    """rclpy TrajectoryArray messages of a synthetic sequence (stages II, III in process)."""
    spec = SequenceSpec(name="t", seed=5, duration_s=seconds, num_people=2)
    seq = generate_sequence(spec, pool(), joints_fn, "test")
    s2, s3 = InfillerStage(), TrajectoryStage()
    frames = []
    for f in seq.observations:
        for m in s2.step(f):
            frames += s3.step(m)
    for m in s2.flush():
        frames += s3.step(m)
    frames += s3.flush()
    make = msgconv.rclpy_factory()
    return [msgconv.trajectories_to_msg(f, make=make) for f in frames]


def _obs_msg(frame_index: int, **change: Any) -> Any:
    from glamr_core.types import CameraIntrinsics, FrameObservations, KeypointFormat
    from glamr_core.types import PersonObservation as P

    p = P("a", True, 0.9, np.array([10.0, 10.0, 100.0, 300.0]), KeypointFormat.COCO17,
          np.full((17, 3), 50.0), np.zeros((23, 3)), np.array([3.0, 0, 0]),
          np.array([0, 0, 5.0]), np.zeros(10), np.zeros((24, 3)))  # fmt: skip
    f = FrameObservations(1_000_000_000 + frame_index * 33_000_000, frame_index,
                          CameraIntrinsics.default_for(640, 480), [p])  # fmt: skip
    msg = msgconv.observations_to_msg(f, make=msgconv.rclpy_factory())
    for k, v in change.items():
        setattr(msg.people[0], k, v)
    return msg


def test_malformed_input_is_rejected_with_a_diagnostic_not_a_crash(ros_graph: Any) -> None:
    from diagnostic_msgs.msg import DiagnosticArray
    from glamr_msgs.msg import BodyMotionArray, PersonObservationArray

    params = {"lag": 0, "lockstep": False, "method": "linear"}
    g = ros_graph({"nodes": [{"name": "infiller", "node": "infiller", "parameters": params}]})
    g.wait_for_subscribers("/glamr/observations")
    out = g.subscribe("/glamr/body_motion", BodyMotionArray)
    diag = g.subscribe("/diagnostics", DiagnosticArray)
    pub = g.publisher("/glamr/observations", PersonObservationArray)
    g.wait_until(lambda: pub.get_subscription_count() > 0, 10, "match")
    bad_pose = np.zeros(69, np.float32)
    bad_pose[5] = np.nan
    msgs = [
        _obs_msg(0),
        _obs_msg(1, keypoints_2d=np.zeros(17 * 3 + 1, np.float32)),  # not K x 3
        _obs_msg(2, body_pose=bad_pose),  # NaN on a visible observation
        _obs_msg(3, keypoint_format=9),  # unknown keypoint set
        _obs_msg(1),  # fine: the rejected frames never reached the stage
    ]
    dup = _obs_msg(4)
    dup.people = [dup.people[0], dup.people[0]]  # duplicate ids
    msgs.append(dup)
    msgs.append(_obs_msg(0))  # backwards: 0 after 1
    msgs.append(_obs_msg(5))
    for m in msgs:
        pub.publish(m)
    got = out.wait_for(3, timeout=30)
    assert [m.frame_index for m in got[:3]] == [0, 1, 5]
    g.wait_until(
        lambda: any(s.level == b"\x02" and "rejected" in s.message and s.name == "/infiller"
                    for d in diag.messages for s in d.status),
        10, "an ERROR diagnostic",
    )  # fmt: skip

    def rejected() -> int:
        vals = [int(v.value) for d in diag.messages for s in d.status for v in s.values
                if v.key == "rejected"]  # fmt: skip
        return max(vals, default=0)

    g.wait_until(lambda: rejected() >= 5, 10, "5 rejected frames (got {n})", rejected)
    g.check_alive()  # still running


def test_live_slow_consumer_drops_are_counted_and_the_queue_stays_bounded(ros_graph: Any) -> None:
    from diagnostic_msgs.msg import DiagnosticArray
    from glamr_msgs.msg import HumanPoseArray, TrajectoryArray
    from rclpy.qos import qos_profile_sensor_data

    msgs = _traj_messages(4.0)
    g = ros_graph({"nodes": [{"name": "optimizer", "node": "optimizer", "parameters": {
        "mode": "live", "queue_size": 3, "diagnostics_period": 0.2}}]})  # fmt: skip
    g.wait_for_subscribers("/glamr/trajectories")
    diag = g.subscribe("/diagnostics", DiagnosticArray)
    out = g.subscribe("/humans/global_poses", HumanPoseArray)
    pub = g.publisher("/glamr/trajectories", TrajectoryArray, qos_profile_sensor_data)
    g.wait_until(lambda: pub.get_subscription_count() > 0, 10, "match")
    # the publisher sees the match before the node's best-effort reader takes samples: a burst
    # sent at once was lost whole once (frames_in stayed 0, the drain wait timed out; a fresh
    # clone's full run, 2026-12-25); give the reader a moment
    time.sleep(0.5)
    # 600 Hz into a stage that takes milliseconds per frame (tens of ms on a solve's frame): at
    # 60 Hz an AVX-512 machine nearly kept up with the 3-frame queue (3 of 120 dropped in one
    # run, none in another, and the test failed); at 600 Hz 74 of 120
    for m in msgs:
        pub.publish(m)
        time.sleep(1 / 600)

    def last(key: str) -> int:
        vals = [int(v.value) for d in diag.messages for s in d.status if s.name == "/optimizer"
                for v in s.values if v.key == key]  # fmt: skip
        return vals[-1] if vals else -1

    g.wait_until(lambda: last("queue_depth") == 0 and last("frames_in") > 0, 30, "drained")
    drops, frames_in = last("drops"), last("frames_in")
    assert drops > 0
    assert frames_in + drops <= len(msgs)
    depths = [int(v.value) for d in diag.messages for s in d.status for v in s.values
              if v.key == "queue_depth"]  # fmt: skip
    assert max(depths) <= 3
    assert any(
        s.level == b"\x01" and "dropped" in s.message for d in diag.messages for s in d.status
    )
    g.check_alive()  # still running: drops are counted, not a failure
    del out


def _start_run_playing(
    tmp_path: Path, out: Path, *extra: str, start_new_session: bool = False
) -> subprocess.Popen[str]:
    """``glamr run`` of an 8 s, 240-frame one-person synthetic bag at rate 1 in a subprocess,
    returned once the player has matched its subscribers (frames are flowing)."""
    bag = _synth_bag(tmp_path / "seq", seconds=8.0, people=1)
    cmd = [sys.executable, "-m", "glamr_ros.tools.cli", "run", str(bag), "--out", str(out),
           "--quiet", "--no-video", "--max-loss", "1", *extra,
           "--param", "bag_player.rate:=1.0"]  # fmt: skip
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True, start_new_session=start_new_session)  # fmt: skip
    player_log = out / "logs" / "player" / "bag_player.log"
    deadline = time.monotonic() + 120
    while not (player_log.exists() and "matched" in player_log.read_text()):
        assert proc.poll() is None, proc.stdout.read() if proc.stdout else ""
        assert time.monotonic() < deadline
        time.sleep(0.1)
    return proc


@pytest.mark.slow
def test_stage_node_killed_mid_run_rejoins_and_the_gap_is_reported(tmp_path: Path) -> None:
    out = tmp_path / "run"
    proc = _start_run_playing(tmp_path, out, "--respawn")
    marker = out / "run_state" / "infiller.started"
    time.sleep(3.0)  # about 90 of 240 frames played
    os.kill(int(marker.read_text()), signal.SIGKILL)
    text, _ = proc.communicate(timeout=240)
    assert proc.returncode == 0, text
    s = json.loads((out / "summary.json").read_text())
    assert s["frames_in"] == 240
    assert 0 < len(s["missing_frames"]) < 120, s["missing_frames"]
    assert s["frames_out"] == 240 - len(s["missing_frames"])
    assert s["duplicate_frames"] == 0
    log = (out / "logs" / "graph" / "infiller.log").read_text()
    assert "rejoining" in log


@pytest.mark.slow
def test_ctrl_c_stops_the_graph_and_keeps_the_committed_frames(tmp_path: Path) -> None:
    """SIGINT to the whole process group (what a terminal's Ctrl-C does) mid-run: exit 130
    within seconds, no node left behind, and the frames committed so far are summarised."""
    out = tmp_path / "run"
    proc = _start_run_playing(tmp_path, out, start_new_session=True)
    time.sleep(4.0)  # about 120 of 240 frames played at rate 1
    os.killpg(proc.pid, signal.SIGINT)
    text, _ = proc.communicate(timeout=60)
    assert proc.returncode == 130, text
    assert "interrupted" in text
    s = json.loads((out / "summary.json").read_text())
    assert s["timings"]["interrupted"] is True
    assert 0 < s["frames_out"] < s["frames_in"] == 240, s
    assert s["duplicate_frames"] == 0
    time.sleep(1.0)
    with pytest.raises(ProcessLookupError):  # the whole group is gone: no orphaned node
        os.killpg(proc.pid, 0)


DEMO_BAG = ROOT / "bags" / "demo"


@pytest.fixture(scope="module")
def demo_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("demo") / "run"
    assert run_offline.run(_run_args(DEMO_BAG, out)) == 0
    return out


@pytest.mark.skipif(not (DEMO_BAG / "metadata.yaml").exists(), reason="no demo bag (bags/)")
def test_demo_bag_through_all_four_nodes_one_committed_output_per_frame(demo_run: Path) -> None:
    """Real video (bags/demo) through stages I-IV: exactly one committed /humans/global_poses
    per input frame, in order, plus the plot and the overlay video."""
    s = json.loads((demo_run / "summary.json").read_text())
    with bagio.BagReader(demo_run / "outputs") as r:
        msgs = [r.deserialize(m) for m in r.messages(["/humans/global_poses"])]
    info = run_offline.BagInfo(DEMO_BAG)
    assert [msgconv.stamp_ns_of(m) for m in msgs] == info.stamps
    assert all(m.committed for m in msgs)
    assert s["frames_in"] == s["frames_out"] == len(info.stamps)
    assert s["missing_frames"] == [] and s["duplicate_frames"] == 0
    assert (demo_run / "top_down.png").exists() and s["video"] is not None
    # the player starts beside the stages; processing_s counts from the first frame it played
    t = s["timings"]
    assert t["startup_s"] > t["player_start_s"] > 0 and t["processing_s"] > t["first_output_s"] > 0
    # ... and its first frame waits until the recorder records every stage output (the stages
    # declare ready with their publishers, the recorder with lockstep.ALL_TOPICS), so none of
    # their first messages is lost
    def stamps(log: Path, needle: str) -> dict[str, float]:
        out = {}
        for line in log.read_text().splitlines():
            if needle in line:
                out[line.split(needle)[1].split()[0]] = float(line.split("[")[2].split("]")[0])
        return out

    rec = stamps(demo_run / "logs" / "graph" / "recorder.log", "recording ")
    ready = min(stamps(demo_run / "logs" / "player" / "bag_player.log", "ready:").values(),
                default=0.0)
    stage_topics = ["/glamr/observations", "/glamr/camera_motion", "/glamr/body_motion",
                    "/glamr/trajectories", "/humans/global_poses", "/glamr/camera_pose"]
    assert ready > 0 and all(rec[tp] < ready for tp in stage_topics), (rec, ready)


@pytest.mark.skipif(not (DEMO_BAG / "metadata.yaml").exists(), reason="no demo bag (bags/)")
def test_demo_bag_camera_motion_reaches_stage_iv(demo_run: Path) -> None:
    """tracker_hmr publishes one /glamr/camera_motion per image (the first without an estimate)
    and the optimizer uses every valid one (E_vo), none missing or rejected."""
    last: dict[str, str] = {}
    with bagio.BagReader(demo_run / "outputs") as r:
        cms = [r.deserialize(m) for m in r.messages(["/glamr/camera_motion"])]
        for m in r.messages(["/diagnostics"]):
            for st in r.deserialize(m).status:
                if st.name.endswith("optimizer"):
                    last = {kv.key: kv.value for kv in st.values}
    info = run_offline.BagInfo(DEMO_BAG)
    assert [msgconv.stamp_ns_of(m) for m in cms] == info.stamps
    valid = [bool(m.valid) for m in cms]
    assert not valid[0] and sum(valid) >= 0.95 * len(valid)
    assert all(m.prev_stamp_ns == info.stamps[i] for i, m in enumerate(cms[1:]) if m.valid)
    assert int(last["camera_motion_frames"]) == sum(valid[1:]), last
    assert last["camera_motion_missing"] == "0" and last["camera_motion_rejected"] == "0"


@pytest.mark.skipif(not (DEMO_BAG / "metadata.yaml").exists(), reason="no demo bag (bags/)")
def test_demo_bag_camera_rotation_follows_the_recorded_virtual_rotation(demo_run: Path) -> None:
    """The estimated camera rotation relative to the first frame follows /gt/camera_pose with a
    median error of at most 3 degrees."""
    s = json.loads((demo_run / "summary.json").read_text())
    assert s["camera_rotation_error_deg"]["median"] <= 3.0, s["camera_rotation_error_deg"]


def test_batch_run_honours_param_and_a_typo_stops_before_anything_runs(tmp_path: Path) -> None:
    """`glamr run --batch` runs the node configuration with the --param overrides (it ignored
    them before), writes the configuration it ran into summary.json, and a misspelt parameter
    is an error naming the right one, before any output folder is made."""
    bag = _synth_bag(tmp_path / "seq", seconds=2.0, people=1)

    def batch(out: Path, *params: str) -> subprocess.CompletedProcess[str]:
        cmd = [sys.executable, "-m", "glamr_ros.tools.cli", "run", str(bag), "--out", str(out),
               "--batch", "--quiet", "--no-video"]  # fmt: skip
        for p in params:
            cmd += ["--param", p]
        return subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=300)

    a = batch(tmp_path / "a")
    b = batch(tmp_path / "b", "optimizer.batch_solver.max_iters:=1", "optimizer.batch_init:=paper")
    assert a.returncode == 0 and b.returncode == 0, a.stderr + b.stderr
    fa = read_result_bag(tmp_path / "a" / "outputs")
    fb = read_result_bag(tmp_path / "b" / "outputs")
    d = max(float(np.abs(x.T_world_cam - y.T_world_cam).max()) for x, y in zip(fa, fb, strict=True))
    assert d > 1e-3, d
    conf = json.loads((tmp_path / "b" / "summary.json").read_text())["configuration"]
    assert "optimizer.batch_solver.max_iters:=1" in conf
    assert json.loads((tmp_path / "a" / "summary.json").read_text())["configuration"] == (
        "node defaults"
    )
    bad = batch(tmp_path / "c", "optimizer.batch_solver.max_iter:=1")
    assert bad.returncode != 0 and "did you mean batch_solver.max_iters" in bad.stderr, bad.stderr
    assert not (tmp_path / "c").exists()


@pytest.mark.skipif(not (DEMO_BAG / "metadata.yaml").exists(), reason="no demo bag (bags/)")
def test_demo_bag_camera_centre_holds_and_the_summary_reports_the_world_figures(
    demo_run: Path,
) -> None:
    """The demo's camera only rotates: stage I says 'still' at (nearly) every frame, stage IV
    holds the centre with default parameters (within 1 m over the 200 frames), and summary.json
    carries the figures without ground truth; tracker_hmr counts frames without a rotation."""
    s = json.loads((demo_run / "summary.json").read_text())
    w = s["world"]
    assert w["camera_centre"]["max_from_start_m"] < 1.0, w["camera_centre"]
    cm = w["camera_motion"]
    assert cm["centre_still"] >= 0.95 * (cm["frames"] - 1) and cm["centre_moved"] == 0, cm
    assert w["reprojection_px"]["median"] is not None and w["reprojection_px"]["keypoints"] > 1000
    assert w["person_distance_m"]["max"] < 60.0, w["person_distance_m"]
    assert w["ground"]["lowest_foot_distance_m"]["p95"] is not None
    tracker: dict[str, str] = {}
    with bagio.BagReader(demo_run / "outputs") as r:
        for m in r.messages(["/diagnostics"]):
            for st in r.deserialize(m).status:
                if st.name.endswith("tracker_hmr"):
                    tracker = {kv.key: kv.value for kv in st.values}
    assert int(tracker["camera_motion_missing"]) == cm["frames_without_measurement"], tracker
