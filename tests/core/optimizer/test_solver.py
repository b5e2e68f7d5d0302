"""The LM solver's hot paths: the analytic egocentric-step Jacobian against central differences,
and the BLAS thread limit during a solve."""

from __future__ import annotations

import pytest
import torch

from glamr_core.errors import ConfigError
from glamr_core.optimizer.config import EnergyWeights, SolverConfig
from glamr_core.optimizer.energy import ANALYTIC, block_linearise, build_blocks, res_reg_ego
from glamr_core.optimizer.solver import solve_window
from tests.core.optimizer.test_energy import random_window


def test_reg_ego_jacobian_is_analytic_and_matches_central_differences() -> None:
    assert res_reg_ego in ANALYTIC
    w = random_window()
    blocks = [b for b in build_blocks(w, EnergyWeights()) if b.fn is res_reg_ego]
    assert blocks and blocks[0].n > 3
    for b in blocks:
        Rs, ts = b.gather(w.cam_R, w.cam_t, w.root_R, w.root_p)
        ra, Ja = block_linearise(b, Rs, ts, analytic=True)
        rf, Jf = block_linearise(b, Rs, ts, analytic=False)
        assert torch.equal(ra, rf)
        scale = float(Jf.abs().max())
        assert float((Ja - Jf).abs().max()) < 1e-8 * scale


def test_solve_runs_on_the_configured_blas_threads_and_restores_them() -> None:
    from threadpoolctl import threadpool_info  # type: ignore[import-untyped]

    import glamr_core.optimizer.solver as solver

    seen: list[set[int]] = []
    orig = solver.solve_lm

    def spy(*a: object, **k: object) -> object:
        seen.append({i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"})
        return orig(*a, **k)  # type: ignore[arg-type]

    before = {i["filepath"]: i["num_threads"] for i in threadpool_info()}
    solver.solve_lm = spy  # type: ignore[assignment]
    try:
        solve_window(random_window(), EnergyWeights(), SolverConfig(max_iters=2))
    finally:
        solver.solve_lm = orig
    assert seen == [{1}]
    assert {i["filepath"]: i["num_threads"] for i in threadpool_info()} == before
    with pytest.raises(ConfigError, match="blas_threads"):
        SolverConfig(blas_threads=0)


def test_penetration_jacobian_is_analytic_and_matches_central_differences() -> None:
    from glamr_core.geometry import axis_angle_to_matrix
    from glamr_core.optimizer.energy import Block, jac_pen, res_pen

    assert ANALYTIC[res_pen] is jac_pen
    g = torch.Generator().manual_seed(0)
    n, S = 6, 18
    Rs = torch.from_numpy(axis_angle_to_matrix(torch.randn(n, 2, 3, generator=g).numpy()))
    ts = 0.15 * torch.randn(n, 2, 3, generator=g, dtype=torch.float64)
    sa = 0.3 * torch.randn(n, S, 3, generator=g, dtype=torch.float64)
    sb = 0.3 * torch.randn(n, S, 3, generator=g, dtype=torch.float64)
    radii = 0.1 + 0.03 * torch.rand(n, S, generator=g, dtype=torch.float64)
    zero = torch.zeros(n, 2, dtype=torch.long)
    b = Block("pen", res_pen, (False, False), zero, zero, (sa, sb, radii),
              torch.ones(n, S * S, dtype=torch.float64), None, zero)  # fmt: skip
    ra, Ja = block_linearise(b, Rs, ts, analytic=True)
    rf, Jf = block_linearise(b, Rs, ts, analytic=False)
    assert torch.equal(ra, rf)
    assert int((ra > 0).sum()) > 20  # overlapping spheres exist
    away = ((ra > 1e-5) | (ra == 0))[..., None].expand_as(Ja)  # off the relu kink
    assert float((Ja - Jf).abs()[away].max()) < 1e-8
