"""E_vo (image-based camera rotation, an extension) and the rotation-only camera prior:
hand-computed cases, analytic Jacobians against central differences, off without measurements,
and the causal smoother following measured rotations."""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest
import torch

from glamr_core.geometry import axis_angle_to_matrix
from glamr_core.optimizer.batch import SequenceInput, frame_inputs
from glamr_core.optimizer.causal import CausalOptimizer
from glamr_core.optimizer.config import CausalConfig, EnergyWeights
from glamr_core.optimizer.energy import (
    ANALYTIC,
    block_linearise,
    build_blocks,
    res_cam_step,
    res_vo,
    window_energy,
)
from glamr_core.optimizer.evidence import CentreHold, RelativeRotation
from glamr_core.optimizer.init import pose
from glamr_core.optimizer.problem import Window, empty_window
from glamr_core.report import camera_rotation_errors
from tests.core.optimizer.synthetic import GroundTruth, make_scene
from tests.core.optimizer.test_energy import INTR, LEVEL, only


def rot(aa: list[float]) -> torch.Tensor:
    return torch.from_numpy(axis_angle_to_matrix(np.array(aa, dtype=np.float64)))


def camera_window(T: int = 4, seed: int = 0) -> Window:
    """Nobody present; random camera rotations and centres."""
    g = np.random.default_rng(seed)
    w = empty_window(1, T, 1)
    w.intr = INTR.clone()
    w.cam_R = LEVEL @ torch.from_numpy(axis_angle_to_matrix(g.normal(0, 0.3, (T, 3))))
    w.cam_t = torch.from_numpy(g.normal(0, 0.5, (T, 3)))
    return w


def vo_only(**kw: object) -> EnergyWeights:
    base = only(EnergyWeights(), lambda_vo=2.0)
    return EnergyWeights(**{**base.__dict__, "vo_sigma": None, **kw})


def energy(w: Window, cfg: EnergyWeights) -> float:
    return window_energy(build_blocks(w, cfg), w)[0]


def test_vo_energy_is_zero_on_the_measurement_and_a_6d_distance_off_it() -> None:
    w = camera_window(T=2)
    D = w.cam_R[0].T @ w.cam_R[1]
    w.camera_evidence[1] = (RelativeRotation(D.numpy()),)
    assert energy(w, vo_only()) == pytest.approx(0.0, abs=1e-20)
    th = 0.1  # the measured rotation off by th about the optical axis
    w.camera_evidence[1] = (RelativeRotation((D @ rot([0.0, 0.0, th])).numpy()),)
    # |6D(D) - 6D(D Rz)|^2 = |(I - Rz) e_x|^2 + |(I - Rz) e_y|^2 = 4 (1 - cos th)
    assert energy(w, vo_only()) == pytest.approx(2.0 * 4 * (1 - math.cos(th)), rel=1e-9)
    # the robust kernel bounds a wrong measurement's pull
    robust = vo_only(vo_sigma=0.01)
    w.camera_evidence[1] = (RelativeRotation((D @ rot([0.0, 0.0, 1.0])).numpy()),)
    assert energy(w, robust) < 2.0 * 6 * 0.01**2


def test_vo_term_absent_without_measurements_or_weight() -> None:
    w = camera_window(T=3)
    assert not [b for b in build_blocks(w, EnergyWeights()) if b.term == "vo"]
    w.camera_evidence[2] = (RelativeRotation(np.eye(3)),)
    assert [b.n for b in build_blocks(w, EnergyWeights()) if b.term == "vo"] == [1]
    off = EnergyWeights(lambda_vo=0.0)
    assert not [b for b in build_blocks(w, off) if b.term == "vo"]
    # a measurement at the window's first frame has no previous frame
    w.camera_evidence[0] = (RelativeRotation(np.eye(3)),)
    assert [b.n for b in build_blocks(w, EnergyWeights()) if b.term == "vo"] == [1]


def test_rotation_only_prior_penalises_camera_centre_steps() -> None:
    w = camera_window(T=3)
    w.cam_t[:] = 0.0
    cfg = only(EnergyWeights(), lambda_cam=10.0)
    cfg = EnergyWeights(**{**cfg.__dict__, "cam_w_up": 0.0, "cam_w_rot_acc": 0.0,
                           "cam_w_trans_acc": 0.0})  # fmt: skip
    fixed = EnergyWeights(**{**cfg.__dict__, "cam_w_fixed_centre": 2.0})
    held = copy.copy(w)
    held.camera_evidence = [(CentreHold(),)] * 3
    assert energy(held, fixed) == pytest.approx(0.0, abs=1e-20)
    w.cam_t[2, 1] = 0.1
    assert energy(w, fixed) == pytest.approx(0.0, abs=1e-20)  # no CentreHold: no such term
    assert energy(held, fixed) == pytest.approx(10.0 * 2.0 * (30 * 0.1) ** 2, rel=1e-9)
    half = copy.copy(w)
    half.camera_evidence = [(), (), (CentreHold(weight=0.5),)]
    assert energy(half, fixed) == pytest.approx(0.5 * 10.0 * 2.0 * (30 * 0.1) ** 2, rel=1e-9)


def test_evidence_without_a_registered_term_is_an_error() -> None:
    from dataclasses import dataclass

    from glamr_core.errors import ConfigError
    from glamr_core.optimizer.evidence import CameraEvidence

    @dataclass(frozen=True)
    class Unknown(CameraEvidence):
        pass

    w = camera_window(T=2)
    w.camera_evidence[1] = (Unknown(),)
    with pytest.raises(ConfigError, match="Unknown"):
        build_blocks(w, EnergyWeights())


def test_vo_and_centre_step_jacobians_match_central_differences() -> None:
    w = camera_window(T=5, seed=3)
    g = np.random.default_rng(4)
    D = axis_angle_to_matrix(g.normal(0, 0.05, (5, 3)))
    w.camera_evidence = [(RelativeRotation(D[t]), CentreHold()) for t in range(5)]
    w.n_fixed = 1  # a frozen first frame: its block still couples to frame 1
    cfg = EnergyWeights(vo_sigma=0.05)
    blocks = [b for b in build_blocks(w, cfg) if b.fn in (res_vo, res_cam_step)]
    assert {b.fn for b in blocks} == {res_vo, res_cam_step}
    assert res_vo in ANALYTIC and res_cam_step in ANALYTIC
    for b in blocks:
        assert b.n == 4 and bool((b.var_ids[:, 0] == -1).any())
        Rs, ts = b.gather(w.cam_R, w.cam_t, w.root_R, w.root_p)
        ra, Ja = block_linearise(b, Rs, ts, analytic=True)
        rf, Jf = block_linearise(b, Rs, ts, analytic=False)
        assert torch.allclose(ra, rf, atol=1e-12)
        assert torch.allclose(Ja, Jf, rtol=1e-5, atol=1e-5), b.fn.__name__


def _causal_rotation_error(seq: SequenceInput, gt: GroundTruth, use_vo: bool) -> float:
    """Median camera rotation error (deg, relative to frame 0) of the causal smoother."""
    opt = CausalOptimizer(seq.intrinsics, CausalConfig(lag=5, stride=5, window=20))
    R_gt = gt.T_world_cam[:, :3, :3]
    out = []
    for t in range(seq.num_frames):
        people = frame_inputs(seq, t)
        ev = (RelativeRotation(R_gt[t - 1].T @ R_gt[t]),) if use_vo and t > 0 else ()
        out += opt.step(t, t, people, ev)
    out += opt.finish()
    assert [f.index for f in out] == list(range(seq.num_frames))
    R = np.stack([f.T_world_cam[:3, :3] for f in out])
    err = camera_rotation_errors(list(pose(R, np.zeros((len(R), 3)))), list(R_gt))
    return float(np.median(err))


def test_causal_smoother_follows_measured_rotations_over_noisy_people() -> None:
    """Stage I orientations with 0.3 rad noise and noisy stage III steps make the people-only
    camera drift; exact measured rotations pin it (the relative rotation composes them)."""
    seq, gt = make_scene(T=40, n_people=2, kp_noise=3.0, rot_noise=0.3, depth_noise=0.2,
                         ego_noise=0.01, seed=1)  # fmt: skip
    without = _causal_rotation_error(seq, gt, use_vo=False)
    with_vo = _causal_rotation_error(seq, gt, use_vo=True)
    assert with_vo < 0.1, (with_vo, without)
    assert without > 5 * with_vo, (with_vo, without)



def _committed_rotation_error(seq: SequenceInput, gt: GroundTruth, causal: CausalConfig,
                              noise_deg: float = 0.0, weights: EnergyWeights | None = None
                              ) -> float:  # fmt: skip
    """Median rotation error (deg, relative to frame 0) of the committed cameras of the causal
    smoother (``causal``) given the true rotations as measurements, each turned by a random
    ``noise_deg`` (about a random axis)."""
    opt = CausalOptimizer(seq.intrinsics, causal, weights or EnergyWeights())
    R_gt = gt.T_world_cam[:, :3, :3]
    rng = np.random.default_rng(3)
    out = []
    for t in range(seq.num_frames):
        ev: tuple[RelativeRotation, ...] = ()
        if t > 0:
            axis = rng.normal(size=3)
            noise = axis_angle_to_matrix(axis / np.linalg.norm(axis) * np.radians(noise_deg))
            ev = (RelativeRotation(R_gt[t - 1].T @ R_gt[t] @ noise),)
        out += opt.step(t, t, frame_inputs(seq, t), ev)
    out += opt.finish()
    R = np.stack([f.T_world_cam[:3, :3] for f in out])
    err = camera_rotation_errors(list(pose(R, np.zeros((len(R), 3)))), list(R_gt))
    return float(np.median(err))


def test_committed_cameras_take_the_measured_rotation_not_the_peoples_pull() -> None:
    """The noisy people pull every new frame's camera off the measured rotation (E_vo is soft)
    and the hold of committed cameras integrates that bias: 0.65 deg median on the demo bag
    before (docs/results/rotation_fastpan.md). Committed with the measured rotation after the
    previous committed camera (CausalConfig.commit_measured_rotation, the default), the chain
    is the measurements' own: exact measurements give an exact camera; with 0.003 deg of noise
    per frame (the demo's) it drifts as the noise does, not as the people pull."""
    torch.set_num_threads(1)
    seq, gt = make_scene(T=90, n_people=2, kp_noise=3.0, rot_noise=0.3, depth_noise=0.2,
                         ego_noise=0.01, seed=1)  # fmt: skip
    assert CausalConfig().commit_measured_rotation
    off = CausalConfig(commit_measured_rotation=False)
    before = _committed_rotation_error(seq, gt, off)
    # the people's pull, integrated: 0.0016 deg (0.013 with E_traj's rotation weight at 1, the
    # default before session 16), 16x the exact chain's bound below
    assert before > 1e-3, before
    assert _committed_rotation_error(seq, gt, CausalConfig()) < 1e-4  # arccos round-off
    noisy = _committed_rotation_error(seq, gt, CausalConfig(), noise_deg=0.003)
    assert noisy < 0.003 * np.sqrt(90), noisy
    # where the solve keeps the relative rotation more than vo_sigma off the measurement (the
    # robust kernel rejecting it) the solve's rotation is committed: with a vo_sigma every
    # solve exceeds, the committed stream is the one without the option
    tight = EnergyWeights(vo_sigma=1e-12)
    a = _committed_rotation_error(seq, gt, CausalConfig(), weights=tight)
    b = _committed_rotation_error(seq, gt, off, weights=tight)
    assert a == b and a > 1e-4, (a, b)


@pytest.mark.parametrize("first_seen", [0, 6, 15])
def test_frames_before_the_first_person_are_chained_back_from_the_world_they_define(
    first_seen: int,
) -> None:
    """Nobody is seen on the first frames (a vtest bag whose first person appears on frame 6):
    once the first person defines the world, the uncommitted frames before are chained back
    from its camera through their measured rotations, solved with the rest, and committed when
    the world's first frame is, instead of keeping the default pose, from which the committed
    path jumped (78 deg here before; 54 deg and 9 m on that bag). Frames handed out before
    anyone was seen (lag 10, so frames 0-4 when the first person comes on frame 15) keep their
    pose, and do not pull the world's camera afterwards."""
    torch.set_num_threads(1)
    T = 40
    seq, gt = make_scene(T=T, n_people=2, kp_noise=1.0, seed=1,
                         spans=[(first_seen, T), (first_seen + 2, T)])  # fmt: skip
    R_gt = gt.T_world_cam[:, :3, :3]
    cfg = CausalConfig()
    opt = CausalOptimizer(seq.intrinsics, cfg, EnergyWeights())
    out = []
    due: dict[int, int] = {}  # frame -> the step that committed it
    for t in range(T):
        ev = (RelativeRotation(R_gt[t - 1].T @ R_gt[t]),) if t > 0 else ()
        got = opt.step(t, t, frame_inputs(seq, t), ev)
        due.update((f.index, t) for f in got)
        out += got
    out += opt.finish()
    assert [f.index for f in out] == list(range(T))
    # committed at the lag, but for the frames waiting for the world's first one
    assert all(due[f] == f + cfg.lag + (-(f + cfg.lag + 1)) % cfg.stride
               for f in due if f >= first_seen), due
    if 0 < first_seen <= cfg.lag:
        assert {due[f] for f in range(first_seen + 1)} == {due[first_seen]}
    # the first frame not yet handed out when the first person came
    s = 0 if first_seen <= cfg.lag else first_seen - cfg.lag - (first_seen - cfg.lag) % cfg.stride
    R = np.stack([f.T_world_cam[:3, :3] for f in out])[s:]
    err = camera_rotation_errors(list(pose(R, np.zeros((len(R), 3)))), list(R_gt[s:]))
    # the frames before wait for the world's first frame to be due, so no later refinement of
    # the world comes between them (0.09 deg was left when they were committed at their own
    # lag, first_seen 6)
    assert max(err) < 0.01, err
    # and the world's tilt is the people's, not the default camera's (level): the optical
    # axis's elevation as the truth's (the world shares its up direction with the truth)
    def elevation(T_wc: np.ndarray) -> np.ndarray:
        return np.degrees(np.arcsin(np.clip(T_wc[:, 2, 2], -1.0, 1.0)))

    tilt = elevation(np.stack([f.T_world_cam for f in out])) - elevation(gt.T_world_cam)
    assert np.abs(tilt[s:]).max() < 0.5, tilt
    # the centre of those frames: solved with the rest (the camera smoothness carries the
    # true camera's 2 cm per frame back), not the default camera's 1.5 m above the origin
    c = np.stack([f.T_world_cam[:3, 3] for f in out])
    c_gt = gt.T_world_cam[:, :3, 3]
    moved = np.linalg.norm(c[s : first_seen + 1] - c[first_seen], axis=1)
    moved_gt = np.linalg.norm(c_gt[s : first_seen + 1] - c_gt[first_seen], axis=1)
    assert np.abs(moved - moved_gt).max() < 0.03, (moved, moved_gt)
