"""A bag with a robot's TF through the node graph (``glamr run``): the camera from TF is stage IV
evidence by default, every output is in the fixed frame, the camera's TF is not republished;
``--param optimizer.use_tf:=false`` gives the old behaviour."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch

from glamr_core import bagio
from glamr_core.odometry import OdometryDrift, tf_camera_evidence
from glamr_core.stages import StreamingChain
from glamr_core.synth.bags import read_result_bag, read_sequence_bag, write_sequence_bag
from glamr_core.synth.scene import SequenceSpec, generate_sequence
from glamr_ros.tools import run_offline
from tests.core.synth.helpers import joints_fn, pool
from tests.ros.test_graph import _run_args


def _tf_bag(path: Path, seconds: float = 2.0) -> Path:
    spec = SequenceSpec(name="t", seed=3, duration_s=seconds, num_people=2)
    seq = generate_sequence(spec, pool(), joints_fn, "test")
    write_sequence_bag(seq, path, OdometryDrift(0.01, 3.0))
    return path


def _frames_and_tf(out: Path) -> tuple[set[str], set[str], set[tuple[str, str]]]:
    with bagio.BagReader(out / "outputs") as r:
        humans = [r.deserialize(m) for m in r.messages(["/humans/global_poses"])]
        cams = [r.deserialize(m) for m in r.messages(["/glamr/camera_pose"])]
        tf = [r.deserialize(m) for m in r.messages(["/tf"])]
    pairs = {(t.header.frame_id, t.child_frame_id) for m in tf for t in m.transforms}
    return {h.header.frame_id for h in humans}, {c.header.frame_id for c in cams}, pairs


def test_glamr_run_uses_the_bags_tf_by_default(tmp_path: Path) -> None:
    bag = _tf_bag(tmp_path / "seq")
    out = tmp_path / "run"
    assert run_offline.run(_run_args(bag, out, no_video=True)) == 0
    summary = json.loads((out / "summary.json").read_text())
    seq = read_sequence_bag(bag)
    assert summary["frames_out"] == len(seq.observations)
    humans_ids, cam_ids, tf_pairs = _frames_and_tf(out)
    assert humans_ids == cam_ids == {"odom"}
    ours = {p for p in tf_pairs if p[1].startswith("body_") or p[0] == "odom"}
    assert ours and all(parent == "odom" for parent, child in ours if child.startswith("body_"))
    assert not any(child == "camera" and parent != "base_link" for parent, child in tf_pairs)
    # the graph equals the in-process chain given the same TF evidence
    graph = read_result_bag(out / "outputs")
    with bagio.BagReader(bag) as r:
        ev = tf_camera_evidence(r, [f.stamp_ns for f in seq.observations], "camera")
    assert len(ev) == len(seq.observations)
    torch.set_num_threads(1)
    ref = StreamingChain(message_precision=True, camera_evidence=ev).run(seq.observations)
    for g, f in zip(graph, ref, strict=True):
        np.testing.assert_allclose(g.T_world_cam, f.T_world_cam, atol=1e-9)
        # the planner fields (glamr_msgs 0.2.0) over DDS equal the in-process chain's
        for gh, fh in zip(g.humans, f.humans, strict=True):
            assert gh.position_covariance is not None and fh.position_covariance is not None
            np.testing.assert_allclose(gh.position_covariance, fh.position_covariance,
                                       rtol=1e-6, atol=1e-12)  # fmt: skip
            assert gh.velocity is not None and fh.velocity is not None
            np.testing.assert_allclose(gh.velocity, fh.velocity, atol=1e-5)
            assert (gh.time_since_seen is None) == (fh.time_since_seen is None)
            if gh.time_since_seen is not None:  # float32 on the wire
                assert abs(gh.time_since_seen - fh.time_since_seen) < 1e-6
    # the committed camera is near the truth (odom = the true world at the first frame)
    gt = {f.stamp_ns: f.T_world_cam for f in seq.ground_truth}
    err = [np.linalg.norm(g.T_world_cam[:3, 3] - gt[g.stamp_ns][:3, 3]) for g in graph]
    assert float(np.median(err)) < 0.05, np.median(err)
    with bagio.BagReader(out / "outputs") as r:
        diag = [r.deserialize(m) for m in r.messages(["/diagnostics"])]
    tf_frames = [int(v.value) for d in diag for s in d.status if s.name == "/optimizer"
                 for v in s.values if v.key == "tf_frames"]  # fmt: skip
    assert tf_frames and tf_frames[-1] == len(seq.observations)


def _short_run(tmp_path: Path, param: str) -> tuple[set[str], set[str], set[tuple[str, str]]]:
    """glamr run on a 1 s TF bag with one --param: the output frame ids and TF pairs."""
    bag = _tf_bag(tmp_path / "seq", seconds=1.0)
    out = tmp_path / "run"
    assert run_offline.run(_run_args(bag, out, no_video=True, param=[param])) == 0
    return _frames_and_tf(out)


def test_use_tf_false_ignores_it(tmp_path: Path) -> None:
    humans_ids, cam_ids, tf_pairs = _short_run(tmp_path, "optimizer.use_tf:=false")
    assert humans_ids == cam_ids == {"world"}
    assert ("world", "camera") in tf_pairs


def test_body_tf_under_the_sensor_frame(tmp_path: Path) -> None:
    """REP-155's parent: body_<id> under the images' frame, no body under odom."""
    humans_ids, _, tf_pairs = _short_run(tmp_path, "optimizer.body_tf_parent:=sensor")
    assert humans_ids == {"odom"}
    bodies = {p for p in tf_pairs if p[1].startswith("body_")}
    assert bodies and {parent for parent, _ in bodies} == {"camera"}
