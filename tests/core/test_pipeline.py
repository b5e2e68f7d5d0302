"""The one streaming algorithm (StreamingChain) and the one batch algorithm (run_batch) of
stages II-IV on a small generated sequence, with the node configuration."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from glamr_core.bench.pipeline import OracleTrajectorySource
from glamr_core.config import GlamrConfig, TrajectoryStageConfig, apply_overrides
from glamr_core.stages import StreamingChain, run_batch
from glamr_core.synth.bodyfns import joints_fn
from glamr_core.synth.camera import CameraPathConfig
from glamr_core.synth.scene import SequenceSpec, SynthSequence, generate_sequence
from glamr_core.types import FrameWorldPoses
from tests.core.synth.helpers import pool


@pytest.fixture(scope="module")
def seq() -> SynthSequence:
    spec = SequenceSpec(name="t", seed=5, duration_s=3.0, num_people=2,
                        camera=CameraPathConfig("pan", pan_amplitude_deg=10.0))  # fmt: skip
    return generate_sequence(spec, pool(), joints_fn(), "test")


def check_outputs(seq: SynthSequence, out: list[FrameWorldPoses]) -> None:
    assert [f.frame_index for f in out] == [f.frame_index for f in seq.observations]
    assert [f.stamp_ns for f in out] == [f.stamp_ns for f in seq.observations]
    seen: set[str] = set()
    for f, ob in zip(out, seq.observations, strict=True):
        assert f.committed and f.T_world_cam.shape == (4, 4)
        seen |= {p.track_id for p in ob.people if p.visible}
        assert sorted(h.track_id for h in f.humans) == sorted(
            p.track_id for p in ob.people if p.track_id in seen
        )
        for h in f.humans:
            assert h.joints.shape == (24, 3) and np.isfinite(h.joints).all()
            np.testing.assert_allclose(h.joints[0], h.root_position, atol=1e-9)


def test_streaming_and_batch_run_with_the_node_defaults_and_agree_on_types(
    seq: SynthSequence,
) -> None:
    """GlamrConfig() (what the nodes run: the trained stage II / III networks)."""
    stream = StreamingChain(GlamrConfig())
    assert stream.stage2.method == "cvae" and stream.stage3.method == "cvae"
    out = stream.run(seq.observations)
    check_outputs(seq, out)
    batch = run_batch(seq.observations, GlamrConfig()).frames
    check_outputs(seq, batch)
    assert type(out[0]) is type(batch[0])
    # the same output semantics in both: observed = seen and not infilled
    obs = {(f.frame_index, o.track_id): o.visible for f in seq.observations for o in f.people}
    for frames in (out, batch):
        for f in frames:
            for h in f.humans:
                assert h.observed == obs[(f.frame_index, h.track_id)]


def test_the_camera_frame_ablation_is_a_stage3_method(seq: SynthSequence) -> None:
    cfg = GlamrConfig(traj_pred=TrajectoryStageConfig(method="camera_frame"))
    chain = StreamingChain(cfg)
    assert chain.stage3.method == "camera_frame"
    check_outputs(seq, chain.run(seq.observations))
    check_outputs(seq, run_batch(seq.observations, cfg).frames)


def test_batch_honours_the_configuration(seq: SynthSequence) -> None:
    """A changed parameter changes the batch result (glamr run --batch --param ... relies on it)."""
    base = run_batch(seq.observations, GlamrConfig())
    one = run_batch(seq.observations,
                    apply_overrides(GlamrConfig(), ["optimizer.batch_solver.max_iters:=1",
                                                    "optimizer.batch_init:=paper"]))  # fmt: skip
    assert one.stats.iterations <= 1 < base.stats.iterations
    d = max(np.abs(a.T_world_cam - b.T_world_cam).max()
            for a, b in zip(base.frames, one.frames, strict=True))  # fmt: skip
    assert d > 1e-3


def test_streaming_deterministic_and_stepwise_equals_run(seq: SynthSequence) -> None:
    gt = seq.ground_truth_frames()
    a = StreamingChain(trajectory_source=OracleTrajectorySource(gt)).run(seq.observations)
    p = StreamingChain(trajectory_source=OracleTrajectorySource(gt))
    b: list[FrameWorldPoses] = []
    for f in seq.observations:
        got = p.step(f)
        assert all(g.frame_index <= f.frame_index - 10 for g in got)  # lag of stages II-IV
        b += got
    b += p.flush()
    for fa, fb in zip(a, b, strict=True):
        np.testing.assert_array_equal(fa.T_world_cam, fb.T_world_cam)
        for ha, hb in zip(fa.humans, fb.humans, strict=True):
            np.testing.assert_array_equal(ha.joints, hb.joints)
    assert p.cpu_s["stage4"] > 0 and p.cpu_s["stage2"] > 0


def test_batch_recovers_the_camera_motion_given_a_good_trajectory(seq: SynthSequence) -> None:
    gt = seq.ground_truth_frames()
    out = run_batch(seq.observations, trajectory_source=OracleTrajectorySource(gt)).frames
    # the per-frame camera motion (independent of the world gauge) against the truth; stage I's
    # depth noise (10 % AR) would make a camera initialised from it jump by decimetres
    cam = np.stack([f.T_world_cam[:3, 3] for f in out])
    cam_gt = np.stack([f.T_world_cam[:3, 3] for f in gt])
    d = np.linalg.norm(np.diff(cam, axis=0) - np.diff(cam_gt, axis=0), axis=-1)
    assert d.mean() < 0.02, d.mean()


def test_benchmark_runs_the_node_defaults_unless_told_otherwise() -> None:
    import argparse

    from glamr_core.bench import pipeline as bench

    p = argparse.ArgumentParser()
    bench.add_arguments(p)
    assert bench.bench_config(p.parse_args([])) == GlamrConfig()
    got = bench.bench_config(p.parse_args(["--param", "infiller.method:=linear"]))
    assert got.infiller.method == "linear" and got.optimizer == GlamrConfig().optimizer


def test_benchmark_weights_dir_selects_the_three_weight_files(tmp_path: Path) -> None:
    import argparse
    import hashlib

    from glamr_core.bench import pipeline as bench

    p = argparse.ArgumentParser()
    bench.add_arguments(p)
    (tmp_path / "infiller.pt").write_bytes(b"abc")
    got = bench.bench_config(p.parse_args(["--weights-dir", str(tmp_path)]))
    assert got.infiller.weights == str((tmp_path / "infiller.pt").resolve())
    assert got.traj_pred.weights == str((tmp_path / "traj_causal.pt").resolve())
    assert got.traj_pred.batch_weights == str((tmp_path / "trajectory.pt").resolve())
    assert got.optimizer == GlamrConfig().optimizer
    files = bench.weight_files(got)
    assert files["infiller"]["sha256"] == hashlib.sha256(b"abc").hexdigest()
    assert files["trajectory"]["sha256"] == "missing"
    # a --param after it still wins; without it the product weights are named and hashed
    got = bench.bench_config(p.parse_args(["--weights-dir", str(tmp_path),
                                           "--param", "infiller.weights:=x.pt"]))  # fmt: skip
    assert got.infiller.weights == "x.pt"
    prod = bench.weight_files(GlamrConfig())
    assert Path(prod["traj_causal"]["path"]).name == "traj_causal.pt"
    assert prod["traj_causal"]["sha256"] == hashlib.sha256(
        Path(prod["traj_causal"]["path"]).read_bytes()).hexdigest()  # fmt: skip


def test_streaming_chain_runs_the_node_stage_classes(seq: SynthSequence) -> None:
    """The chain composes the glamr_core.stages classes the ROS nodes wrap: an injected
    stage III source's ego reaches stage IV unchanged (not recomputed from its root pose)."""
    from glamr_core import stages
    from glamr_core.trajectory import CommittedTrajectory as TrajectoryFrame
    from glamr_core.types import BodyMotion

    ego = np.arange(11, dtype=np.float64) * 0.01

    class FixedStream:
        def __init__(self) -> None:
            self.n = 0

        def step(self, motion: BodyMotion) -> list[TrajectoryFrame]:
            self.n += 1
            return [TrajectoryFrame(self.n - 1, ego + self.n, np.zeros(3), np.eye(3))]

        def flush(self) -> list[TrajectoryFrame]:
            return []

    class FixedSource:
        name = "fixed"
        lag = 0

        def new_stream(self, track_id: str, start: int) -> FixedStream:
            return FixedStream()

        def batch(self, track_id: str, start: int, motions: list[BodyMotion]) -> np.ndarray:
            return np.stack([ego] * len(motions))

    p = StreamingChain(trajectory_source=FixedSource())
    assert isinstance(p.stage2, stages.InfillerStage)
    assert isinstance(p.stage3, stages.TrajectoryStage) and p.stage3.method == "fixed"
    assert isinstance(p.stage4, stages.OptimizerStage)
    got = []
    for f in seq.observations[:20]:
        for b in p.stage2.step(f):
            got += p.stage3.step(b)
    assert [f.frame_index for f in got] == list(range(20 - p.stage2.lag))
    for f in got:
        for pt in f.people:  # frame k of a person who starts at 0 is the stream's step k + 1
            np.testing.assert_allclose(pt.ego_trajectory, ego + f.frame_index + 1, atol=1e-12)


def test_stage4_keypoint_confidence_carries_the_reliability_weights(seq: SynthSequence) -> None:
    from glamr_core.keypoints import keypoint_weights
    from glamr_core.stages import OptimizerStage, OptimizerStageConfig
    from glamr_core.types import BodyMotion, PersonTrajectory

    ob = next(o for f in seq.observations for o in f.people if o.visible)
    pt = PersonTrajectory(BodyMotion(ob, False, ob.body_pose, ob.betas), np.zeros(11),
                          np.zeros(3), np.zeros(3))  # fmt: skip
    raw = np.asarray(ob.keypoints_2d)[:, 2]
    w = keypoint_weights(ob.keypoint_format)
    assert not np.allclose(w, 1.0)
    on = OptimizerStage(OptimizerStageConfig())._person(pt)
    off = OptimizerStage(OptimizerStageConfig(keypoint_weights=False))._person(pt)
    np.testing.assert_allclose(on.kp_conf, raw * w)
    np.testing.assert_allclose(off.kp_conf, raw)


def test_stage3_single_frame_input_equals_the_body_model_fk(seq: SynthSequence) -> None:
    import torch

    from glamr_core.stages import TrajectoryStage, TrajectoryStageConfig
    from glamr_core.trajectory import trajectory_input

    st = TrajectoryStage(TrajectoryStageConfig(method="static"))
    for ob in [o for f in seq.observations[::20] for o in f.people]:
        j = np.asarray(st.body_model.joints(torch.as_tensor(ob.body_pose[None])))
        np.testing.assert_allclose(st._joints(ob.body_pose), trajectory_input(j)[0].reshape(-1),
                                   atol=1e-12)  # fmt: skip


def test_image_rotation_gives_each_frame_the_true_rotation_with_its_noise(
    seq: SynthSequence,
) -> None:
    """bench.pipeline.with_image_rotation: what stage I measures from a real image's background,
    on the observation-level suites (they carry no camera_delta)."""
    from glamr_core.bench.pipeline import with_image_rotation
    from glamr_core.synth.bags import SequenceBag

    gt = [FrameWorldPoses(int(st), i, True, seq.T_world_cam[i].copy(), [])
          for i, st in enumerate(seq.stamps_ns)]  # fmt: skip
    bag = SequenceBag({}, seq.intrinsics, list(seq.observations), gt)
    assert all(f.camera_delta is None for f in bag.observations)
    R = seq.T_world_cam[:, :3, :3]
    for noise in (0.0, 0.5):
        got = with_image_rotation(bag, noise).observations
        assert got[0].camera_delta is None
        for t in range(1, len(got)):
            d = got[t].camera_delta
            assert d is not None and d.prev_stamp_ns == got[t - 1].stamp_ns
            E = (R[t - 1].T @ R[t]).T @ d.rotation
            angle = np.degrees(np.arccos(np.clip((np.trace(E) - 1) / 2, -1.0, 1.0)))
            assert angle == pytest.approx(noise, abs=1e-5)
    assert bag.observations[1].camera_delta is None  # the input is left as it was
