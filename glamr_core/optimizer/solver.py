"""Minimising the stage IV energy over a window: Levenberg-Marquardt (default) or Adam.

Levenberg-Marquardt with IRLS for the Geman-McClure 2D term: each iteration linearises every
block (``energy.block_linearise``: vmap + jacfwd), accumulates J^T J and J^T r into LAPACK band
storage (variables are ordered frame-major, so a block that touches frames t-2..t only fills a
band of ``6 (3 (1 + P)) - 1`` sub-diagonals), adds Marquardt damping and solves with
``scipy.linalg.solveh_banded`` (banded Cholesky, O(N b^2)). A step is kept only if the true
(robust) energy drops; the damping adapts. Adam (the paper's optimiser) is kept for comparison.
"""

from __future__ import annotations

import time
from contextlib import AbstractContextManager, nullcontext
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.linalg
import torch
from torch import Tensor

from glamr_core.optimizer.config import EnergyWeights, SolverConfig
from glamr_core.optimizer.energy import (
    TERMS,
    Block,
    assign_variables,
    block_energy,
    block_linearise,
    build_blocks,
    retract,
    window_energy,
)
from glamr_core.optimizer.problem import Window


@dataclass
class SolveStats:
    """What one solve did."""

    method: str
    iterations: int
    """LM: linearisations (accepted + rejected steps); Adam: steps."""
    accepted: int
    energy_init: float
    energy_final: float
    num_variables: int
    ms: float
    terms_final: dict[str, float] = field(default_factory=dict)


@dataclass
class _Pattern:
    cols: np.ndarray  # type: ignore[type-arg]  # (n, 6m) column of each Jacobian column, -1 frozen
    pair_mask: np.ndarray  # type: ignore[type-arg]  # (n, 6m, 6m) lower-triangle entries kept
    pair_flat: np.ndarray  # type: ignore[type-arg]  # flat band index of each kept entry
    col_mask: np.ndarray  # type: ignore[type-arg]
    col_flat: np.ndarray  # type: ignore[type-arg]


def _patterns(blocks: list[Block], n_unknown: int) -> tuple[list[_Pattern], int]:
    cols_all = []
    bw = 0
    for b in blocks:
        ids = b.var_ids.numpy()
        cols = np.where(ids[:, :, None] >= 0, ids[:, :, None] * 6 + np.arange(6), -1)
        cols = cols.reshape(b.n, -1)
        cols_all.append(cols)
        valid = np.where(cols >= 0, cols, np.nan)
        if b.n:
            span = np.nanmax(valid, axis=1) - np.nanmin(valid, axis=1)
            bw = max(bw, int(np.nanmax(span)))
    pats = []
    for cols in cols_all:
        r, c = cols[:, :, None], cols[:, None, :]
        mask = (r >= 0) & (c >= 0) & (r >= c)
        rr, cc = np.broadcast_to(r, mask.shape)[mask], np.broadcast_to(c, mask.shape)[mask]
        cm = cols >= 0
        pats.append(_Pattern(cols, mask, (rr - cc) * n_unknown + cc, cm, cols[cm]))
    return pats, bw


def _apply_delta(w: Window, cam_id: Tensor, root_id: Tensor, delta: Tensor) -> Window:
    """A copy of the window's state moved by delta (n_vars, 6) (masks shared)."""
    cam_R, cam_t = w.cam_R.clone(), w.cam_t.clone()
    root_R, root_p = w.root_R.clone(), w.root_p.clone()
    tc = torch.nonzero(cam_id >= 0, as_tuple=True)[0]
    cam_R[tc], cam_t[tc] = retract(w.cam_R[tc], w.cam_t[tc], delta[cam_id[tc]])
    pp, tp = torch.nonzero(root_id >= 0, as_tuple=True)
    root_R[pp, tp], root_p[pp, tp] = retract(
        w.root_R[pp, tp], w.root_p[pp, tp], delta[root_id[pp, tp]]
    )
    out = Window(**{**w.__dict__})
    out.cam_R, out.cam_t, out.root_R, out.root_p = cam_R, cam_t, root_R, root_p
    return out


def _set_state(dst: Window, src: Window) -> None:
    dst.cam_R, dst.cam_t, dst.root_R, dst.root_p = src.cam_R, src.cam_t, src.root_R, src.root_p


def solve_lm(
    w: Window, weights: EnergyWeights, cfg: SolverConfig, anchor_weight: float = 0.0
) -> SolveStats:
    """Levenberg-Marquardt on the window's free variables; updates ``w`` in place."""
    t0 = time.perf_counter()
    blocks = build_blocks(w, weights, cfg.pen_gate_m, anchor_weight)
    cam_id, root_id, n_vars = assign_variables(w)
    N = 6 * n_vars
    e0, terms = window_energy(blocks, w)
    if n_vars == 0:
        return SolveStats("lm", 0, 0, e0, e0, 0, 0.0, terms)
    pats, bw = _patterns(blocks, N)
    energy, mu, it, accepted = e0, cfg.damping_init, 0, 0
    rel = 1.0
    while it < cfg.max_iters:
        H = np.zeros((bw + 1) * N)
        g = np.zeros(N)
        for b, pat in zip(blocks, pats, strict=True):
            Rs, ts = b.gather(w.cam_R, w.cam_t, w.root_R, w.root_p)
            with torch.no_grad():
                r, J = block_linearise(b, Rs, ts)
            Jt = J.transpose(1, 2)
            Hb = torch.bmm(Jt, J).numpy()
            gb = torch.bmm(Jt, r[:, :, None])[:, :, 0].numpy()
            H += np.bincount(pat.pair_flat, Hb[pat.pair_mask], minlength=H.size)
            g += np.bincount(pat.col_flat, gb[pat.col_mask], minlength=N)
        ab = H.reshape(bw + 1, N)
        diag = ab[0].copy()
        improved = False
        while it < cfg.max_iters:
            it += 1
            ad = ab.copy()
            ad[0] = diag + mu * diag + 1e-9
            try:
                dx = scipy.linalg.solveh_banded(ad, -g, lower=True, check_finite=False)
            except np.linalg.LinAlgError:
                mu *= 10.0
                continue
            delta = torch.from_numpy(dx).reshape(n_vars, 6)
            cand = _apply_delta(w, cam_id, root_id, delta)
            e_new, t_new = window_energy(blocks, cand)
            if np.isfinite(e_new) and e_new < energy:
                _set_state(w, cand)
                terms = t_new
                rel = (energy - e_new) / max(energy, 1e-12)
                energy, mu, improved = e_new, max(mu / 3.0, 1e-9), True
                accepted += 1
                break
            mu *= 10.0
        if not improved or rel < cfg.rel_tol:
            break
    ms = (time.perf_counter() - t0) * 1e3
    return SolveStats("lm", it, accepted, e0, energy, N, ms, terms)


def solve_adam(
    w: Window, weights: EnergyWeights, cfg: SolverConfig, anchor_weight: float = 0.0
) -> SolveStats:
    """The paper's optimiser: Adam on tangent increments of the free variables; in place."""
    t0 = time.perf_counter()
    blocks = build_blocks(w, weights, cfg.pen_gate_m, anchor_weight)
    cam_id, root_id, n_vars = assign_variables(w)
    e0, _ = window_energy(blocks, w)
    if n_vars == 0:
        return SolveStats("adam", 0, 0, e0, e0, 0, 0.0)
    delta = torch.zeros(n_vars, 6, dtype=w.cam_R.dtype, requires_grad=True)
    opt = torch.optim.Adam([delta], lr=cfg.adam_lr)
    for _ in range(cfg.adam_iters):
        opt.zero_grad()
        cand = _apply_delta(w, cam_id, root_id, delta)
        e = torch.zeros((), dtype=w.cam_R.dtype)
        for b in blocks:
            Rs, ts = b.gather(cand.cam_R, cand.cam_t, cand.root_R, cand.root_p)
            e = e + block_energy(b, Rs, ts)
        e.backward()  # type: ignore[no-untyped-call]
        opt.step()
    with torch.no_grad():
        _set_state(w, _apply_delta(w, cam_id, root_id, delta.detach()))
    energy, terms = window_energy(blocks, w, by_term=True)
    ms = (time.perf_counter() - t0) * 1e3
    return SolveStats("adam", cfg.adam_iters, cfg.adam_iters, e0, energy, 6 * n_vars, ms, terms)


_BLAS: list[Any] = []  # the threadpoolctl controller, made once (it scans the loaded libraries)


def _blas_limit(threads: int | None) -> AbstractContextManager[Any]:
    """A context limiting the BLAS libraries' threads (``None``: no change)."""
    if threads is None:
        return nullcontext()
    if not _BLAS:
        from threadpoolctl import ThreadpoolController  # type: ignore[import-untyped]

        _BLAS.append(ThreadpoolController())
    limit: AbstractContextManager[Any] = _BLAS[0].limit(limits=threads, user_api="blas")
    return limit


def solve_window(
    w: Window, weights: EnergyWeights, cfg: SolverConfig, anchor_weight: float = 0.0
) -> SolveStats:
    """Minimise the energy over the free frames of ``w`` (in place) with ``cfg.method``,
    the BLAS library limited to ``cfg.blas_threads`` threads meanwhile."""
    with _blas_limit(cfg.blas_threads):
        if cfg.method == "adam":
            return solve_adam(w, weights, cfg, anchor_weight)
        return solve_lm(w, weights, cfg, anchor_weight)


__all__ = ["TERMS", "SolveStats", "solve_adam", "solve_lm", "solve_window"]
