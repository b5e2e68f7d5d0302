"""E_abs (a camera pose from TF, AbsolutePose): whitened values, analytic Jacobian against
central differences, and the smoother / batch solver working in the fixed frame."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from glamr_core.errors import InputDataError
from glamr_core.geometry import axis_angle_to_matrix
from glamr_core.odometry import OdometryDrift, robot_tf
from glamr_core.optimizer.batch import SequenceInput, frame_inputs, solve_batch
from glamr_core.optimizer.causal import CausalOptimizer
from glamr_core.optimizer.config import CausalConfig, EnergyWeights
from glamr_core.optimizer.energy import (
    ANALYTIC,
    block_linearise,
    build_blocks,
    res_abs_pose,
)
from glamr_core.optimizer.evidence import AbsolutePose
from glamr_core.optimizer.init import pose
from tests.core.optimizer.synthetic import GroundTruth, make_scene
from tests.core.optimizer.test_energy import only
from tests.core.optimizer.test_energy_vo import camera_window, energy


def abs_only(**kw: float) -> EnergyWeights:
    return EnergyWeights(**{**only(EnergyWeights(), lambda_abs=3.0).__dict__, **kw})


def test_abs_energy_is_the_whitened_pose_error() -> None:
    w = camera_window(T=2)
    T1 = pose(w.cam_R[1].numpy(), w.cam_t[1].numpy())
    ev = AbsolutePose.from_sigmas(T1, 0.05, math.radians(0.5), 0.01)
    w.camera_evidence[1] = (ev,)
    assert energy(w, abs_only()) == pytest.approx(0.0, abs=1e-18)
    off = T1.copy()
    off[0, 3] -= 0.1  # two sigmas in x
    w.camera_evidence[1] = (AbsolutePose(off, ev.covariance),)
    assert energy(w, abs_only()) == pytest.approx(3.0 * 4.0, rel=1e-9)
    yawed = T1.copy()  # the measured camera turned 0.02 rad about the *fixed* z: two sigmas
    yawed[:3, :3] = axis_angle_to_matrix(np.array([0.0, 0.0, 0.02])) @ T1[:3, :3]
    w.camera_evidence[1] = (AbsolutePose(yawed, ev.covariance),)
    assert energy(w, abs_only()) == pytest.approx(3.0 * 4.0, rel=1e-6)
    assert not [b for b in build_blocks(w, abs_only(lambda_abs=0.0)) if b.term == "abs"]


def test_abs_pose_rejects_bad_input() -> None:
    with pytest.raises(InputDataError, match="positive definite"):
        AbsolutePose(np.eye(4), np.zeros((6, 6)))
    with pytest.raises(InputDataError, match=r"\(4, 4\)"):
        AbsolutePose(np.eye(3), np.eye(6))


def test_abs_jacobian_matches_central_differences() -> None:
    w = camera_window(T=4, seed=5)
    g = np.random.default_rng(6)
    M = g.normal(size=(6, 6))
    cov = M @ M.T * 1e-3 + np.eye(6) * 1e-4  # correlated
    evs = []
    for t in range(4):
        T = pose(w.cam_R[t].numpy(), w.cam_t[t].numpy())
        T[:3, :3] = axis_angle_to_matrix(g.normal(0, 0.3, 3)) @ T[:3, :3]  # up to ~30 deg off
        T[:3, 3] += g.normal(0, 0.2, 3)
        evs.append((AbsolutePose(T, cov),))
    w.camera_evidence = evs
    w.n_fixed = 1
    (b,) = [b for b in build_blocks(w, EnergyWeights()) if b.fn is res_abs_pose]
    assert res_abs_pose in ANALYTIC and b.n == 3  # the frozen frame has no block
    Rs, ts = b.gather(w.cam_R, w.cam_t, w.root_R, w.root_p)
    ra, Ja = block_linearise(b, Rs, ts, analytic=True)
    rf, Jf = block_linearise(b, Rs, ts, analytic=False)
    assert torch.allclose(ra, rf, atol=1e-12)
    assert torch.allclose(Ja, Jf, rtol=1e-5, atol=1e-4 * float(Ja.abs().max()))


def tf_evidence(gt: GroundTruth, drift: OdometryDrift, fps: float = 30.0
                ) -> list[tuple[AbsolutePose, ...]]:  # fmt: skip
    """The TF camera (odometry with drift, composed with the static mount) per frame."""
    stamps = (np.arange(len(gt.T_world_cam)) * 1e9 / fps).astype(np.int64)
    T_ob, T_bc = robot_tf(gt.T_world_cam, stamps, drift)
    return [(AbsolutePose.from_sigmas(T @ T_bc, 0.1, math.radians(1), math.radians(2)),)
            for T in T_ob]  # fmt: skip


def _root_and_camera_errors(cams: np.ndarray, roots: list[np.ndarray], gt: GroundTruth
                            ) -> tuple[float, float]:  # fmt: skip
    """Median root position error (m) in the truth's world, median camera centre error (m)."""
    pairs = zip(roots, gt.roots, strict=True)
    e = np.concatenate([np.linalg.norm(r - g[1], axis=-1) for r, g in pairs])
    c = np.linalg.norm(cams[:, :3, 3] - gt.T_world_cam[:, :3, 3], axis=-1)
    return float(np.median(e)), float(np.median(c))


def _causal(seq: SequenceInput, ev: list[tuple[AbsolutePose, ...]] | None
            ) -> tuple[np.ndarray, list[np.ndarray]]:  # fmt: skip
    opt = CausalOptimizer(seq.intrinsics, CausalConfig(lag=5, stride=5, window=20))
    out = []
    for t in range(seq.num_frames):
        out += opt.step(t, t, frame_inputs(seq, t), ev[t] if ev else ())
    out += opt.finish()
    cams = np.stack([f.T_world_cam for f in out])
    roots = [np.stack([q.root_p for f in out for q in f.people if q.track_id == s.track_id])
             for s in seq.persons]  # fmt: skip
    return cams, roots


def test_with_tf_the_smoother_and_the_batch_solver_work_in_the_fixed_frame() -> None:
    """Without TF the world is the first person's own frame (far from the truth's); with a
    drifting TF camera (1 % scale, 3 deg/min) the outputs are in the fixed frame, near the
    truth, and the people refine but do not undo the TF camera."""
    seq, gt0 = make_scene(T=60, n_people=2, kp_noise=2.0, rot_noise=0.1, depth_noise=0.1,
                          ego_noise=0.01, seed=2)  # fmt: skip
    # the robot's odom frame is not the first person's own frame (the scene's world)
    W = pose(axis_angle_to_matrix(np.array([0.0, 0.0, 0.7])), np.array([3.0, -2.0, 0.0]))
    gt = GroundTruth(W @ gt0.T_world_cam,
                     [(W[:3, :3] @ R, p @ W[:3, :3].T + W[:3, 3]) for R, p in gt0.roots])
    ev = tf_evidence(gt, OdometryDrift(0.01, 3.0))
    no_tf = _root_and_camera_errors(*_causal(seq, None), gt)
    with_tf = _root_and_camera_errors(*_causal(seq, ev), gt)
    assert no_tf[0] > 1.0 and no_tf[1] > 1.0, no_tf  # another world frame
    assert with_tf[0] < 0.05 and with_tf[1] < 0.03, with_tf
    seq_tf = SequenceInput(seq.intrinsics, seq.num_frames, seq.persons, ev)
    sol = solve_batch(seq_tf, init="paper")
    batch = _root_and_camera_errors(sol.T_world_cam, [p.root_p for p in sol.persons], gt)
    assert batch[0] < 0.05 and batch[1] < 0.03, batch
