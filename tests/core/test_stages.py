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
