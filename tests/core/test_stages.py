"""glamr_core.stages: frame-level stages II-IV and the in-process chain."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from glamr_core.config import GlamrConfig
from glamr_core.errors import ConfigError, InputDataError, ModelError
from glamr_core.stages import (
    InfillerStage,
    InfillerStageConfig,
    StreamingChain,
    TrajectoryStage,
    TrajectoryStageConfig,
    run_batch,
)
from glamr_core.types import (
    CameraIntrinsics,
    FrameObservations,
    KeypointFormat,
    PersonObservation,
)

INTR = CameraIntrinsics.default_for(640, 480)


def _obs(pid: str, visible: bool, t: int) -> PersonObservation:
    pose = np.full((23, 3), 0.01 * t)
    return PersonObservation(
        track_id=pid, visible=visible, confidence=0.9 if visible else 0.0,
        bbox=np.array([100.0, 100.0, 200.0, 400.0]), keypoint_format=KeypointFormat.COCO17,
        keypoints_2d=np.full((17, 3), 0.5), body_pose=pose, root_orient=np.array([3.0, 0, 0]),
        root_position=np.array([0.0, 0.0, 5.0]), betas=np.zeros(10), joints_3d=np.zeros((24, 3)),
    )  # fmt: skip


def _frames(n: int, people: dict[str, range], hidden: dict[str, range] | None = None
            ) -> list[FrameObservations]:  # fmt: skip
    hidden = hidden or {}
    out = []
    for t in range(n):
        ps = [_obs(p, t not in hidden.get(p, range(0)), t) for p, r in people.items() if t in r]
        out.append(FrameObservations(1_000_000_000 + t * 33_333_333, t, INTR, ps))
    return out


def test_infiller_stage_one_output_per_frame_with_lag_and_gap_filled() -> None:
    st = InfillerStage(InfillerStageConfig(method="linear", lag=3))
    frames = _frames(12, {"a": range(12), "b": range(2, 7)}, {"a": range(4, 8)})
    out: list = []
    committed_at = []
    for f in frames:
        got = st.step(f)
        committed_at += [(f.frame_index, g.frame_index) for g in got]
        out += got
    out += st.flush()
    assert [f.frame_index for f in out] == list(range(12))
    assert all(seen - idx == 3 for seen, idx in committed_at)  # fixed lag L = 3
    for f, src in zip(out, frames, strict=True):
        assert [m.observation.track_id for m in f.people] == [o.track_id for o in src.people]
    a = {f.frame_index: m for f in out for m in f.people if m.observation.track_id == "a"}
    assert [t for t in a if a[t].infilled] == [4, 5, 6, 7]
    # causal: frame 4 is committed when frame 7 is seen (no visible frame ahead yet: hold the
    # last pose); from frame 5 on, frame 8 is in the look-ahead: interpolate from the last
    # committed pose (0.03 at frame 4) towards frame 8 (0.08)
    np.testing.assert_allclose(a[4].body_pose, np.full((23, 3), 0.03), atol=1e-12)
    np.testing.assert_allclose(a[5].body_pose, np.full((23, 3), 0.0425), atol=1e-12)
    assert st.state_size() == 0


def test_infiller_stage_gap_in_indices_flushes_and_records_it() -> None:
    st = InfillerStage(InfillerStageConfig(method="linear", lag=3))
    frames = _frames(10, {"a": range(10)})
    out: list = []
    for f in frames[:4] + frames[7:]:
        out += st.step(f)
    out += st.flush()
    assert [f.frame_index for f in out] == [0, 1, 2, 3, 7, 8, 9]
    assert st.gaps == [(3, 7)]
    with pytest.raises(InputDataError, match="increasing order"):
        st.step(frames[5])


def test_static_trajectory_and_bad_configs() -> None:
    st = TrajectoryStage(TrajectoryStageConfig(method="static"))
    assert st.lag == 0 and 0.8 < st.pelvis_height < 1.1
    with pytest.raises(ConfigError):
        InfillerStageConfig(method="nope")  # type: ignore[arg-type]
    with pytest.raises(ModelError, match="not found"):
        InfillerStage(InfillerStageConfig(method="cvae", weights="/nonexistent/infiller.pt"))
    with pytest.raises(ModelError, match="not found"):
        TrajectoryStage(TrajectoryStageConfig(method="cvae", weights="/nonexistent/t.pt"))


def test_chain_commits_each_frame_once_and_batch_covers_all() -> None:
    torch.set_num_threads(1)
    frames = _frames(30, {"a": range(30), "b": range(5, 20)}, {"a": range(10, 14)})
    cfg = GlamrConfig(infiller=InfillerStageConfig(method="linear"),
                      traj_pred=TrajectoryStageConfig(method="static"))
    out = StreamingChain(cfg).run(frames)
    assert [f.frame_index for f in out] == list(range(30))
    assert all(f.committed for f in out)
    for f, src in zip(out, frames, strict=True):
        assert sorted(h.track_id for h in f.humans) == sorted(o.track_id for o in src.people)
        assert all(np.isfinite(h.joints).all() for h in f.humans)
        assert np.isfinite(f.T_world_cam).all()
    b = run_batch(frames, cfg).frames
    assert [f.frame_index for f in b] == list(range(30))
    assert [len(f.humans) for f in b] == [len(f.people) for f in frames]


def test_stage4_root_frame_joints_and_rotations_equal_the_reference_paths() -> None:
    """The numpy fast paths of stage IV's per-frame input (root-frame FK with betas, one-rotation
    Rodrigues) equal the body model and glamr_core.geometry to float rounding."""
    from glamr_core import geometry as geo
    from glamr_core.stages import OptimizerStage, axis_angle_to_rotation, rotation_to_axis_angle

    st = OptimizerStage()
    g = np.random.default_rng(3)
    for _ in range(10):
        pose, betas = g.normal(0, 0.5, (23, 3)), g.normal(0, 1.5, 10)
        ref = np.asarray(st.body_model.joints(pose[None], None, np.zeros((1, 3)), betas[None]))
        got = st.joints_local(pose, betas)
        assert np.abs(got - ref[0]).max() < 1e-13
        assert abs(got[0]).max() == 0.0  # pelvis at the root-frame origin
        aa = g.normal(0, 1.0, 3)
        R = axis_angle_to_rotation(aa)
        assert np.abs(R - geo.axis_angle_to_matrix(aa)).max() < 1e-14
        assert np.abs(rotation_to_axis_angle(R) - geo.matrix_to_axis_angle(R)).max() < 1e-12
    with pytest.raises(InputDataError, match="shape directions"):
        st.joints_local(np.zeros((23, 3)), np.ones(12))


def test_a_body_the_image_contradicts_is_published_with_its_confidence_cut() -> None:
    """optimizer.confidence_fit: an observed person-frame whose committed body sits more than
    (0.25..0.5) x its box height from its own keypoints gets its confidence scaled down
    linearly to 0, and the person's hidden frames after it carry the same factor."""
    from types import SimpleNamespace

    from glamr_core.config import OptimizerStageConfig
    from glamr_core.stages import OptimizerStage

    rng = np.random.default_rng(0)
    local = rng.normal(0.0, 0.3, (24, 3))
    local[0] = 0.0
    p = np.array([0.5, 0.2, 10.0])  # world = camera frame (T_world_cam = identity)
    J = local + p
    uv = np.c_[INTR.fx * J[:, 0] / J[:, 2] + INTR.cx, INTR.fy * J[:, 1] / J[:, 2] + INTR.cy]
    box = np.r_[uv.min(0), uv.max(0)]
    height = box[3] - box[1]

    def obs(shift: float) -> PersonObservation:
        kp = np.c_[uv + np.array([shift * height, 0.0]), np.full(24, 0.9)]
        return PersonObservation("a", True, 0.9, box, KeypointFormat.SMPL24, kp,
                                 np.zeros((23, 3)), np.zeros(3), p, np.zeros(10), J)  # fmt: skip

    def pay(o: PersonObservation) -> SimpleNamespace:
        return SimpleNamespace(motion=SimpleNamespace(observation=o, body_pose=np.zeros((23, 3)),
                                                      betas=np.zeros(10)),
                               since_visible=0, joints_local=local)  # fmt: skip

    stage = OptimizerStage(OptimizerStageConfig())
    T, R = np.eye(4), np.eye(3)
    out = [stage.human("a", vis, R, p, pay(obs(shift)), T_world_cam=T,  # type: ignore[arg-type]
                       intrinsics=INTR).confidence
           for vis, shift in ((True, 0.0), (True, 0.375), (True, 2.0), (False, 0.0),
                              (True, 0.0))]  # fmt: skip
    np.testing.assert_allclose(out, [0.9, 0.45, 0.0, 0.0, 0.9], atol=1e-9)
    assert stage.off_evidence == 1
    # without the camera (old callers) the confidence is stage I's
    plain = OptimizerStage(OptimizerStageConfig())
    assert plain.human("a", True, R, p, pay(obs(2.0))).confidence == 0.9  # type: ignore[arg-type]


def _jittered_track(n: int, fps: float, hidden: range, seed: int = 0
                    ) -> tuple[list[FrameObservations], np.ndarray]:  # fmt: skip
    """One person whose body pose is a 1 Hz swing plus white per-frame noise (0.05 rad per
    component, as a per-image fit jitters): the frames and the true poses (n, 23, 3)."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) / fps
    truth = 0.3 * np.sin(2 * np.pi * t)[:, None, None] * np.ones((n, 23, 3))
    frames = []
    for k in range(n):
        o = _obs("a", k not in hidden, k)
        o.body_pose = truth[k] + 0.05 * rng.standard_normal((23, 3))
        frames.append(FrameObservations(1_000_000_000 + round(k * 1e9 / fps), k, INTR, [o]))
    return frames, truth


def _stream(cfg: InfillerStageConfig, frames: list[FrameObservations]) -> dict[int, np.ndarray]:
    st = InfillerStage(cfg)
    out = [g for f in frames for g in st.step(f)] + st.flush()
    return {f.frame_index: f.people[0].body_pose for f in out}


def test_observed_poses_are_smoothed_within_the_lag_alike_streaming_and_batch() -> None:
    frames, truth = _jittered_track(60, 30.0, range(20, 26))
    raw = np.stack([f.people[0].body_pose for f in frames])
    vis = np.array([f.people[0].visible for f in frames])
    cfg = InfillerStageConfig(method="linear", lag=3)  # pose_smoothing_s: its default
    assert cfg.pose_smoothing_s == pytest.approx(1 / 30)
    got = _stream(cfg, frames)
    off = _stream(InfillerStageConfig(method="linear", lag=3, pose_smoothing_s=0.0), frames)
    stream = np.stack([got[k] for k in range(60)])
    # off: stage I's observed poses as they are; hidden frames the same either way
    np.testing.assert_array_equal(np.stack([off[k] for k in range(60)])[vis], raw[vis])
    np.testing.assert_allclose(stream[~vis], np.stack([off[k] for k in range(60)])[~vis])
    # the jitter is reduced (a white part std x 0.53 in theory), the motion kept
    err_raw = np.abs(raw[vis] - truth[vis]).mean()
    err = np.abs(stream[vis] - truth[vis]).mean()
    assert err < 0.7 * err_raw, (err, err_raw)
    # the batch reference gives the same observed poses (its hidden ones see the gap's end)
    batch = InfillerStage(cfg).infill_track([f.people[0] for f in frames],
                                            [f.stamp_ns for f in frames])  # fmt: skip
    np.testing.assert_allclose(np.stack([m.body_pose for m in batch])[vis], stream[vis],
                               atol=1e-12)  # fmt: skip
    # causal: a committed pose does not depend on frames after it + lag
    later = [FrameObservations(f.stamp_ns, f.frame_index, f.intrinsics, [
        _obs("a", True, f.frame_index)]) if f.frame_index >= 40 else f for f in frames]
    moved = _stream(cfg, later)
    for k in range(40 - 3):
        np.testing.assert_array_equal(moved[k], got[k])
    assert not np.allclose(moved[38], got[38])


def test_pose_smoothing_leaves_10_fps_alone_and_refuses_negative_widths() -> None:
    """At 10 fps the neighbours are 0.1 s away, beyond the default's reach (2.5 x 1/30 s): the
    demo bag's poses are stage I's as they are; at 15 fps they are smoothed."""
    for fps, changed in ((10.0, False), (15.0, True)):
        frames, _ = _jittered_track(30, fps, range(0))
        raw = np.stack([f.people[0].body_pose for f in frames])
        got = _stream(InfillerStageConfig(method="linear", lag=3), frames)
        assert (not np.array_equal(np.stack([got[k] for k in range(30)]), raw)) == changed
    with pytest.raises(ConfigError, match="pose_smoothing_s"):
        InfillerStageConfig(pose_smoothing_s=-0.1)
