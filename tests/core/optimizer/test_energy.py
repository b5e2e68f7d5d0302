"""Each energy term against a hand-computed case; Jacobians and gradients."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from glamr_core.errors import ConfigError
from glamr_core.geometry import axis_angle_to_matrix, global_to_ego, rotation_z
from glamr_core.optimizer.config import EnergyWeights, SolverConfig
from glamr_core.optimizer.energy import (
    ANALYTIC,
    Block,
    block_energy,
    block_linearise,
    build_blocks,
    hidden_reg_scale,
    window_energy,
)
from glamr_core.optimizer.init import DEFAULT_T_WORLD_CAM
from glamr_core.optimizer.problem import SPHERE_RADII, Window, empty_window
from glamr_core.optimizer.solver import solve_adam

LEVEL = torch.from_numpy(DEFAULT_T_WORLD_CAM[:3, :3].copy())  # optical z = world +x
INTR = torch.tensor([1000.0, 1000.0, 320.0, 240.0], dtype=torch.float64)


def only(weights: EnergyWeights, **kw: float) -> EnergyWeights:
    """All lambdas 0 except the given ones."""
    base = {"lambda_2d": 0.0, "lambda_traj": 0.0, "lambda_reg": 0.0, "lambda_cam": 0.0,
            "lambda_pen": 0.0, "gauge_weight": 0.0}  # fmt: skip
    base.update(kw)
    return EnergyWeights(**{**weights.__dict__, **base})


def one_person_window(T: int = 3, K: int = 1) -> Window:
    w = empty_window(1, T, K)
    w.intr = INTR.clone()
    w.cam_R = LEVEL.repeat(T, 1, 1)
    w.present[:] = True
    w.is_start[0, 0] = True
    w.root_p[0, :, 0] = 5.0
    return w


def energy(w: Window, cfg: EnergyWeights) -> float:
    return window_energy(build_blocks(w, cfg), w)[0]


def test_reprojection_hand_case_and_geman_mcclure() -> None:
    w = one_person_window(T=1, K=2)
    w.visible[:] = True
    w.pts[0, 0] = torch.tensor([[0.0, 0.0, 0.0], [0.0, 1.0, 0.5]], dtype=torch.float64)
    # point 2 at world (5, 1, 0.5) -> camera (-1, -0.5, 5) -> (320 - 200, 240 - 100)
    w.kp[0, 0] = torch.tensor([[320.0, 240.0], [120.0, 140.0]], dtype=torch.float64)
    w.conf[0, 0] = 1.0
    cfg = only(EnergyWeights(), lambda_2d=1.0)
    assert energy(w, cfg) == pytest.approx(0.0, abs=1e-9)
    w.kp[0, 0, 1, 0] += 100.0  # 100 px off in u: GM(100; sigma 100) = 100^2 / 2
    w.conf[0, 0, 1] = 0.5
    assert energy(w, cfg) == pytest.approx(0.25 * 5000.0, rel=1e-9)


def test_centre_term_is_the_confidence_weighted_mean_reprojection_offset() -> None:
    """E_2D's per-person offset: keypoint 2 is 100 px off in u with half the confidence of
    keypoint 1, so the mean offset is 100 / 3 px; the body's size does not enter."""
    w = one_person_window(T=1, K=2)
    w.visible[:] = True
    w.pts[0, 0] = torch.tensor([[0.0, 0.0, 0.0], [0.0, 1.0, 0.5]], dtype=torch.float64)
    w.kp[0, 0] = torch.tensor([[320.0, 240.0], [220.0, 140.0]], dtype=torch.float64)
    w.conf[0, 0] = torch.tensor([1.0, 0.5], dtype=torch.float64)
    cfg = only(EnergyWeights(), lambda_2d_centre=2.0)
    cfg = EnergyWeights(**{**cfg.__dict__, "centre_sigma": None})
    assert energy(w, cfg) == pytest.approx(2.0 * (100.0 / 3.0) ** 2, rel=1e-9)
    s = 30.0
    r2 = (100.0 / 3.0) ** 2
    cfg_r = EnergyWeights(**{**cfg.__dict__, "centre_sigma": s})
    assert energy(w, cfg_r) == pytest.approx(2.0 * s * s * r2 / (s * s + r2), rel=1e-9)
    # a body twice as large, seen twice as large, with the same 100 px error: same offset
    w2 = one_person_window(T=1, K=2)
    w2.visible[:] = True
    w2.pts[0, 0] = 2.0 * w.pts[0, 0]
    w2.kp[0, 0] = torch.tensor([[320.0, 240.0], [-80.0 + 100.0, 40.0]], dtype=torch.float64)
    w2.conf[0, 0] = w.conf[0, 0]
    big = energy(w2, cfg)
    assert big == pytest.approx(2.0 * (100.0 / 3.0) ** 2, rel=1e-9)
    assert not any(b.fn.__name__ == "res_2d_centre" for b in build_blocks(w, EnergyWeights()))
    with pytest.raises(ConfigError):
        EnergyWeights(centre_sigma=0.0)


def test_traj_term_is_6d_distance_of_camera_frame_orientation() -> None:
    w = one_person_window(T=1)
    w.visible[:] = True
    w.cam_R[:] = torch.eye(3, dtype=torch.float64)
    th = 0.3
    w.root_R[0, 0] = torch.from_numpy(rotation_z(np.asarray(th)))
    cfg = only(EnergyWeights(traj_sigma=None, traj_w_rot=1.0), lambda_traj=2.0)
    assert energy(w, cfg) == pytest.approx(2.0 * 4 * (1 - math.cos(th)), rel=1e-9)
    # the rotation weight scales it
    assert energy(w, only(EnergyWeights(traj_sigma=None, traj_w_rot=0.3), lambda_traj=2.0)
                  ) == pytest.approx(0.3 * 2.0 * 4 * (1 - math.cos(th)), rel=1e-9)  # fmt: skip
    # robust version: each 6D component r costs s^2 r^2 / (s^2 + r^2), bounded for flips
    robust = only(EnergyWeights(traj_sigma=0.5, traj_w_rot=1.0), lambda_traj=2.0)
    r = np.array([math.cos(th) - 1, math.sin(th), -math.sin(th), math.cos(th) - 1])
    assert energy(w, robust) == pytest.approx(2.0 * (0.25 * r**2 / (0.25 + r**2)).sum(), rel=1e-9)
    w.root_R[0, 0] = torch.from_numpy(rotation_z(np.asarray(math.pi)))  # a front/back flip
    assert energy(w, robust) < 2.0 * 6 * 0.25 < energy(w, cfg)


def test_egocentric_reg_zero_on_prior_and_weighted_steps() -> None:
    w = one_person_window(T=3)
    R = axis_angle_to_matrix(np.array([[1.2, 0.1, 0.4], [1.1, 0.2, 0.5], [1.2, 0.0, 0.6]]))
    p = np.array([[0.0, 0.0, 0.9], [0.05, 0.02, 0.91], [0.1, 0.05, 0.9]])
    w.root_R[0] = torch.from_numpy(R)
    w.root_p[0] = torch.from_numpy(p)
    w.ego[0] = torch.from_numpy(global_to_ego(p, R))
    w.visible[:] = True  # (hidden frames are scaled by reg_hidden_factor, tested below)
    cfg = only(EnergyWeights(), lambda_reg=100.0)
    assert energy(w, cfg) == pytest.approx(0.0, abs=1e-12)
    # start xy / heading are free
    w.root_p[0, :, :2] += 3.0
    w.root_R[0] = torch.from_numpy(rotation_z(np.asarray(0.7))) @ w.root_R[0]
    w.root_p[0] = w.root_p[0] @ torch.from_numpy(rotation_z(np.asarray(0.7))).T
    assert energy(w, cfg) == pytest.approx(0.0, abs=1e-9)
    # a step error d along the previous heading costs lambda * (fps d)^2 * w_dx
    w.ego[0, 2, 0] += 0.01
    assert energy(w, cfg) == pytest.approx(100.0 * 3.0 * (30 * 0.01) ** 2, rel=1e-6)


def test_egocentric_reg_is_scaled_at_frames_where_the_person_is_hidden() -> None:
    w = one_person_window(T=4)
    R = axis_angle_to_matrix(np.array([[1.2, 0.1, 0.4]] * 4))
    p = np.array([[0.0, 0.0, 0.9], [0.05, 0.0, 0.9], [0.1, 0.0, 0.9], [0.15, 0.0, 0.9]])
    w.root_R[0] = torch.from_numpy(R)
    w.root_p[0] = torch.from_numpy(p)
    w.ego[0] = torch.from_numpy(global_to_ego(p, R))
    w.ego[0, 2, 0] += 0.01  # a step error at frame 2
    w.ego[0, 3, 0] += 0.02  # and at frame 3
    w.visible[0] = torch.tensor([True, True, False, True])
    full = 100.0 * 3.0 * 900 * (0.01**2 + 0.02**2)
    cfg = only(EnergyWeights(reg_hidden_factor=1.0), lambda_reg=100.0)
    assert energy(w, cfg) == pytest.approx(full, rel=1e-6)
    # only frame 2's step, the hidden one, is scaled
    hid = EnergyWeights(**{**cfg.__dict__, "reg_hidden_factor": 0.25})
    assert energy(w, hid) == pytest.approx(100.0 * 3.0 * 900 * (0.25 * 0.01**2 + 0.02**2), rel=1e-6)
    with pytest.raises(ConfigError):
        EnergyWeights(reg_hidden_factor=-1.0)


def test_hidden_reg_weight_ramps_with_the_distance_to_the_nearest_visible_frame() -> None:
    vis = torch.tensor([[True, False, False, False, False, True], [False] * 6])
    step = hidden_reg_scale(vis, 0.03, 0.0) ** 2
    assert step[0].tolist() == pytest.approx([1, 0.03, 0.03, 0.03, 0.03, 1])
    ramp = hidden_reg_scale(vis, 0.03, 2.0) ** 2
    e1, e2 = 0.03 + 0.97 * math.exp(-0.5), 0.03 + 0.97 * math.exp(-1.0)
    assert ramp[0].tolist() == pytest.approx([1, e1, e2, e2, e1, 1])
    # a person never visible in the window gets the floor everywhere
    assert ramp[1].tolist() == pytest.approx([0.03] * 6)
    assert (hidden_reg_scale(vis, 1.0, 2.0) == 1).all()


def test_egocentric_reg_reads_the_heading_change_as_a_direction() -> None:
    """Stage III nets output the heading change (cos, sin) at any length (EgoToGlobal takes
    atan2; the trained net gives about 1.9) and eta slightly off a rotation: E_reg must still
    be zero on the trajectory that psi integrates to, and weigh a heading error as with unit
    (cos, sin)."""
    w = one_person_window(T=3)
    R = axis_angle_to_matrix(np.array([[1.2, 0.1, 0.4], [1.1, 0.2, 0.5], [1.2, 0.0, 0.6]]))
    p = np.array([[0.0, 0.0, 0.9], [0.05, 0.02, 0.91], [0.1, 0.05, 0.9]])
    w.root_R[0] = torch.from_numpy(R)
    w.root_p[0] = torch.from_numpy(p)
    psi = torch.from_numpy(global_to_ego(p, R))
    cfg = only(EnergyWeights(), lambda_reg=100.0)
    w.ego[0] = psi
    w.root_R[0, 2] = torch.from_numpy(rotation_z(np.asarray(0.02))) @ w.root_R[0, 2]
    e_unit = energy(w, cfg)
    assert e_unit > 1.0
    scaled = psi.clone()
    scaled[:, 9:11] *= 1.9
    scaled[:, 3:9] *= 1.05
    w.ego[0] = scaled
    assert energy(w, cfg) == pytest.approx(e_unit, rel=1e-9)
    w.root_R[0] = torch.from_numpy(R)
    assert energy(w, cfg) == pytest.approx(0.0, abs=1e-9)


def test_camera_uprightness_and_acceleration() -> None:
    w = one_person_window(T=3)
    w.present[:] = False
    cfg = only(EnergyWeights(), lambda_cam=10.0)
    cfg = EnergyWeights(**{**cfg.__dict__, "cam_w_rot_acc": 0.0, "cam_w_trans_acc": 0.0})
    assert energy(w, cfg) == pytest.approx(0.0, abs=1e-12)
    th = 0.2  # pitch the camera down about its x axis
    w.cam_R[:] = LEVEL @ torch.from_numpy(axis_angle_to_matrix(np.array([-th, 0.0, 0.0])))
    assert energy(w, cfg) == pytest.approx(3 * 10.0 * (1 - math.cos(th)), rel=1e-9)
    acc = EnergyWeights(**{**cfg.__dict__, "cam_w_up": 0.0, "cam_w_trans_acc": 1.0,
                           "cam_gap_factor": 1.0})  # fmt: skip
    w.cam_t[:, 0] = torch.tensor([0.0, 1.0, 2.0], dtype=torch.float64)  # constant velocity
    assert energy(w, acc) == pytest.approx(0.0, abs=1e-9)
    w.cam_t[2, 0] = 2.5  # second difference 0.5 m
    assert energy(w, acc) == pytest.approx(10.0 * (900 * 0.5) ** 2, rel=1e-9)
    # nobody is visible in this window: the gap factor scales the acceleration term
    gap = EnergyWeights(**{**acc.__dict__, "cam_gap_factor": 1e-4})
    assert energy(w, gap) == pytest.approx(1e-4 * 10.0 * (900 * 0.5) ** 2, rel=1e-9)


def test_penetration_counts_overlapping_spheres_only() -> None:
    w = empty_window(2, 1, 1)
    w.present[:] = True
    w.is_start[:, 0] = True
    w.spheres[:] = 0.0  # every sphere at the pelvis
    w.root_p[1, 0, 0] = 0.1
    cfg = only(EnergyWeights(), lambda_pen=1.0)
    r = np.array(SPHERE_RADII)
    expected = (np.maximum(r[:, None] + r[None] - 0.1, 0.0) ** 2).sum()
    assert energy(w, cfg) == pytest.approx(expected, rel=1e-6)
    w.root_p[1, 0, 0] = 2.0  # beyond every radius sum (and the gate)
    assert energy(w, cfg) == 0.0


def random_window(seed: int = 0) -> Window:
    g = np.random.default_rng(seed)
    T, K = 6, 5
    w = one_person_window(T=T, K=K)
    w2 = empty_window(2, T, K)
    for name in ("intr", "cam_R"):
        setattr(w2, name, getattr(w, name))
    w2.present[:] = True
    w2.visible[:] = True
    w2.is_start[:, 0] = True
    w2.gauge[0] = True
    w2.root_R = torch.from_numpy(axis_angle_to_matrix(g.normal(0, 0.5, (2, T, 3))))
    w2.root_p = torch.from_numpy(np.array([5.0, 0.0, 0.9]) + g.normal(0, 0.3, (2, T, 3)))
    w2.prior_R, w2.prior_p = w2.root_R.clone(), w2.root_p.clone()
    w2.pts = torch.from_numpy(g.normal(0, 0.3, (2, T, K, 3)))
    w2.kp = torch.from_numpy(g.normal(0, 50, (2, T, K, 2)) + np.array([320.0, 240.0]))
    w2.conf = torch.ones(2, T, K, dtype=torch.float64)
    w2.hmr_R = torch.from_numpy(axis_angle_to_matrix(g.normal(0, 0.5, (2, T, 3))))
    w2.ego = torch.from_numpy(g.normal(0, 0.1, (2, T, 11)))
    w2.spheres = torch.from_numpy(g.normal(0, 0.2, (2, T, len(SPHERE_RADII), 3)))
    w2.cam_t = torch.from_numpy(g.normal(0, 0.1, (T, 3)))
    return w2


@pytest.mark.parametrize("space", ["egocentric", "global"])
def test_jacobians_match_finite_differences_of_the_energy(space: str) -> None:
    w = random_window()
    cfg = EnergyWeights(trajectory_space=space, traj_w_trans=1.0, cam_w_rot_vel=1.0)
    w.anchored[:2] = True
    blocks: list[Block] = build_blocks(w, cfg, anchor_weight=1.0)
    assert {b.term for b in blocks} >= {"2d", "traj", "reg", "cam", "gauge", "anchor"}
    for b in blocks:
        Rs, ts = b.gather(w.cam_R, w.cam_t, w.root_R, w.root_p)
        r, J = block_linearise(b, Rs, ts)
        assert torch.isfinite(J).all() and torch.isfinite(r).all()
        # gradient of the (non-robust part of the) energy: 2 J^T r == d E / d translation
        if b.robust_sigma is None:
            eps = 1e-6
            tp = ts.clone()
            tp[:, -1, 0] += eps
            tm = ts.clone()
            tm[:, -1, 0] -= eps
            fd = (block_energy(b, Rs, tp) - block_energy(b, Rs, tm)) / (2 * eps)
            an = 2 * torch.einsum("nr,nr->", r, J[:, :, 6 * (len(b.slot_cam) - 1) + 3])
            assert float(an) == pytest.approx(float(fd), rel=1e-4, abs=1e-6)
    analytic = [b for b in blocks if b.fn in ANALYTIC]
    names = {"res_2d", "res_traj", "res_cam_up", "res_cam_acc", "res_cam_vel", "res_anchor"}
    assert {b.fn.__name__ for b in analytic} >= names
    for b in analytic:
        Rs, ts = b.gather(w.cam_R, w.cam_t, w.root_R, w.root_p)
        ra, Ja = block_linearise(b, Rs, ts, analytic=True)
        rf, Jf = block_linearise(b, Rs, ts, analytic=False)
        assert torch.allclose(ra, rf, atol=1e-12)
        assert torch.allclose(Ja, Jf, rtol=1e-5, atol=1e-4), b.fn.__name__


def test_autograd_gradients_are_finite() -> None:
    w = random_window(1)
    w.root_R[0, 2] = torch.eye(3, dtype=torch.float64)  # identity: axis-angle at 0
    stats = solve_adam(w, EnergyWeights(), SolverConfig(method="adam", adam_iters=3))
    assert math.isfinite(stats.energy_final)
    assert torch.isfinite(w.cam_R).all() and torch.isfinite(w.root_p).all()


def test_depth_term_hand_case_and_jacobian() -> None:
    """E_traj's depth part: the root at world (5, 0, 0) is 5 m along the level camera's axis;
    stage I said 4 m -> relative error 0.25, energy lambda_traj * w_d * GM(0.25; sigma)."""
    w = one_person_window(T=1)
    w.visible[:] = True
    w.hmr_p[0, 0] = torch.tensor([0.0, 0.0, 4.0], dtype=torch.float64)
    cfg = only(EnergyWeights(), lambda_traj=2.0)
    cfg = EnergyWeights(**{**cfg.__dict__, "traj_w_rot": 0.0, "traj_w_depth": 3.0,
                           "depth_sigma": None})  # fmt: skip
    assert energy(w, cfg) == pytest.approx(2.0 * 3.0 * 0.25**2)
    s = 0.3
    cfg_r = EnergyWeights(**{**cfg.__dict__, "depth_sigma": s})
    assert energy(w, cfg_r) == pytest.approx(6.0 * s * s * 0.0625 / (s * s + 0.0625))
    w2 = random_window()
    w2.hmr_p = w2.hmr_p + torch.tensor([0.0, 0.0, 6.0], dtype=torch.float64)
    cfg2 = EnergyWeights(traj_w_depth=1.0)
    blocks = [b for b in build_blocks(w2, cfg2) if b.fn.__name__ == "res_depth"]
    assert blocks and blocks[0].n > 0
    for b in blocks:
        Rs, ts = b.gather(w2.cam_R, w2.cam_t, w2.root_R, w2.root_p)
        ra, Ja = block_linearise(b, Rs, ts, analytic=True)
        rf, Jf = block_linearise(b, Rs, ts, analytic=False)
        assert torch.allclose(ra, rf, atol=1e-12)
        assert torch.allclose(Ja, Jf, rtol=1e-5, atol=1e-6)
    assert not any(b.fn.__name__ == "res_depth" for b in build_blocks(w2, EnergyWeights()))
