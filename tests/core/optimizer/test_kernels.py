"""The numpy kernels of the LM loop (glamr_core.optimizer.kernels): each one's residual against
the torch residual function that defines the term, its analytic Jacobian against central
differences, and the solver's energy / linearisation against energy.window_energy /
energy.block_linearise (a block without a kernel falls back to the latter)."""

from __future__ import annotations

import copy
from dataclasses import replace

import numpy as np
import pytest
import torch

from glamr_core.geometry import axis_angle_to_matrix
from glamr_core.optimizer import solver as S
from glamr_core.optimizer.config import EnergyWeights, SolverConfig
from glamr_core.optimizer.energy import (
    Block,
    block_linearise,
    block_residuals,
    build_blocks,
    window_energy,
)
from glamr_core.optimizer.evidence import CentreHold, RelativeRotation
from glamr_core.optimizer.kernels import KERNELS, so3_exp
from glamr_core.optimizer.problem import Window
from tests.core.optimizer.test_energy import random_window


def every_term_window(seed: int = 0) -> tuple[Window, EnergyWeights, float]:
    """Two overlapping people, measured camera rotations and held centres, committed frames:
    every kernel has instances (translation E_traj and camera velocity on too)."""
    w = random_window(seed)
    g = np.random.default_rng(seed + 10)
    T = w.num_frames
    D = axis_angle_to_matrix(g.normal(0, 0.05, (T, 3)))
    w.camera_evidence = [(RelativeRotation(D[t]), CentreHold()) for t in range(T)]
    w.anchored[:2] = True
    w.hmr_p = w.hmr_p + torch.tensor([0.0, 0.0, 6.0], dtype=w.hmr_p.dtype)  # in front: depth term
    cfg = EnergyWeights(traj_w_trans=1.0, traj_w_depth=1.0, cam_w_rot_vel=1.0,
                        cam_w_trans_vel=1.0, lambda_2d_centre=1.0,
                        lambda_2d_size=1.0)  # fmt: skip
    return w, cfg, 1.0


def _unit(b: Block) -> Block:
    """The block with unit weights and no robust kernel: block_linearise then gives the raw
    residual and its plain Jacobian."""
    return replace(b, scale=torch.ones_like(b.scale), robust_sigma=None)


def _kernel_out(b: Block, Rs: torch.Tensor, ts: torch.Tensor
                ) -> tuple[np.ndarray, np.ndarray]:  # type: ignore[type-arg]  # fmt: skip
    raw, jac = KERNELS[b.fn](Rs.numpy(), ts.numpy(), *(d.numpy() for d in b.data))
    return raw, jac()


@pytest.mark.parametrize("seed", [0, 1])
def test_every_kernel_matches_its_residual_and_central_differences(seed: int) -> None:
    w, cfg, anchor = every_term_window(seed)
    blocks = build_blocks(w, cfg, anchor_weight=anchor)
    names = {b.fn.__name__ for b in blocks if b.fn in KERNELS}
    assert names == {f.__name__ for f in KERNELS}, names
    for b in blocks:
        if b.fn not in KERNELS:
            continue
        Rs, ts = b.gather(w.cam_R, w.cam_t, w.root_R, w.root_p)
        raw, J = _kernel_out(b, Rs, ts)
        ref = block_residuals(b, Rs, ts).numpy()
        assert np.allclose(raw, ref, rtol=1e-12, atol=1e-12), b.fn.__name__
        _, Jf = block_linearise(_unit(b), Rs, ts, analytic=False)
        Jf_ = Jf.numpy()
        assert J.shape == Jf_.shape
        if b.fn.__name__ == "res_pen":  # off the relu kink only
            away = ((raw > 1e-5) | (raw == 0))[..., None].repeat(J.shape[-1], -1)
            assert int((raw > 0).sum()) > 20
            assert np.abs(J - Jf_)[away].max() < 1e-7
        else:
            scale = max(1.0, float(np.abs(Jf_).max()))
            assert np.abs(J - Jf_).max() < 1e-6 * scale, b.fn.__name__


def test_solver_energy_and_linearisation_equal_the_torch_definitions() -> None:
    for space in ("egocentric", "global"):  # "global": reg blocks without a kernel (fallback)
        w, cfg, anchor = every_term_window(2)
        w.conf[1, 4, 2:] = 0.0  # two keypoints left: in E_2D's offset part, not in its size part
        cfg = replace(cfg, trajectory_space=space)
        blocks = build_blocks(w, cfg, anchor_weight=anchor)
        cam_id, root_id, n_vars = S.assign_variables(w)
        lbs, _ = S._lm_blocks(w, blocks, S._band(blocks, 6 * n_vars), cam_id, root_id, n_vars)
        assert any(lb.kernel is None for lb in lbs) == (space == "global")
        # E_2D's offset / size blocks reuse its projection (one per evaluation), and their
        # residuals and Jacobians below are still those of their own torch definitions
        shared = [lb for lb in lbs if lb.base >= 0]
        assert {lb.block.fn.__name__ for lb in shared} == {"res_2d_centre", "res_2d_size"}
        assert all(lbs[lb.base].block.fn.__name__ == "res_2d" for lb in shared)
        n_size = next(lb.block.n for lb in shared if lb.block.fn.__name__ == "res_2d_size")
        assert n_size == lbs[shared[0].base].block.n - 1
        R, t = S._flat_state(w)
        e, terms, pending = S._evaluate(lbs, R, t)
        e_ref, terms_ref = window_energy(blocks, w)
        assert e == pytest.approx(e_ref, rel=1e-12)
        for k, v in terms_ref.items():
            assert terms[k] == pytest.approx(v, rel=1e-12, abs=1e-12), k
        for b, lin in zip(blocks, pending, strict=True):
            r, J = lin()
            Rs, ts = b.gather(w.cam_R, w.cam_t, w.root_R, w.root_p)
            r_ref, J_ref = block_linearise(b, Rs, ts)
            assert np.allclose(r, r_ref.numpy(), rtol=1e-10, atol=1e-10), b.fn.__name__
            scale = max(1.0, float(J_ref.abs().max()))
            assert np.abs(J - J_ref.numpy()).max() < 1e-6 * scale, b.fn.__name__


def test_so3_exp_is_the_geometry_formula() -> None:
    g = np.random.default_rng(3)
    aa = np.concatenate([g.normal(0, 1.0, (20, 3)), g.normal(0, 1e-4, (5, 3)), np.zeros((1, 3))])
    assert np.allclose(so3_exp(aa), axis_angle_to_matrix(aa), rtol=0, atol=1e-15)


def test_lm_lowers_the_energy_with_the_fallback_blocks_too() -> None:
    for space in ("egocentric", "global"):
        w, cfg, anchor = every_term_window(4)
        cfg = replace(cfg, trajectory_space=space)
        w0 = copy.deepcopy(w)
        st = S.solve_window(w, cfg, SolverConfig(max_iters=8), anchor)
        assert st.accepted >= 1 and st.energy_final < st.energy_init
        e_after = window_energy(build_blocks(w, cfg, anchor_weight=anchor), w)[0]
        assert st.energy_final == pytest.approx(e_after, rel=1e-9)
        assert not torch.equal(w.root_p, w0.root_p)


def test_band_layout_is_cached_by_the_variable_ids() -> None:
    w, cfg, anchor = every_term_window(5)
    blocks = build_blocks(w, cfg, anchor_weight=anchor)
    N = 6 * S.assign_variables(w)[2]
    S._BAND_CACHE.clear()
    first = S._band(blocks, N)
    assert S._band(build_blocks(w, cfg, anchor_weight=anchor), N) is first
    w.visible[1, 3] = False  # other instances: another layout
    other = S._band(build_blocks(w, cfg, anchor_weight=anchor), N)
    assert other is not first and len(other.pair_flat) < len(first.pair_flat)


def test_extend_roots_in_numpy_equals_extend_root_one_by_one() -> None:
    """init.extend_roots (numpy formulas, stage IV's per-frame path) steps n roots as
    extend_root (geometry's heading / rot6d / rotation_z) steps each."""
    from glamr_core import geometry as geo
    from glamr_core.optimizer.init import extend_root, extend_roots

    rng = np.random.default_rng(11)
    n = 7
    R = np.asarray(geo.axis_angle_to_matrix(rng.normal(size=(n, 3)) * 1.5), np.float64)
    p = rng.normal(size=(n, 3))
    psi = rng.normal(size=(n, 11))
    R2, p2 = extend_roots(R, p, psi)
    for k in range(n):
        Rk, pk = extend_root(R[k], p[k], psi[k])
        assert np.abs(R2[k] - Rk).max() < 1e-12 and np.abs(p2[k] - pk).max() < 1e-12
