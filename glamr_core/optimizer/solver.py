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
from functools import partial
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
    block_residuals,
    build_blocks,
    res_2d,
    retract,
    window_energy,
)
from glamr_core.optimizer.kernels import FROM_2D, KERNELS, Jac, Kernel, RowSparseJac, so3_exp
from glamr_core.optimizer.problem import Window
from glamr_core.optimizer.uncertainty import NormalEquations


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
    normal: NormalEquations | None = field(default=None, repr=False)
    """LM: the last linearisation's J^T J (glamr_core.optimizer.uncertainty); None otherwise."""


@dataclass
class _Band:
    """Where each block's Jacobian products land in the LAPACK lower band of J^T J: the
    half-bandwidth, per block the kept entries of its flat (n, 6m, 6m) J^T J (lower triangle,
    free columns) and of its flat (n, 6m) J^T r, and the band / vector index of every kept
    entry (blocks in order)."""

    bw: int
    pair_pos: list[np.ndarray]  # type: ignore[type-arg]
    col_pos: list[np.ndarray]  # type: ignore[type-arg]
    pair_flat: np.ndarray  # type: ignore[type-arg]
    col_flat: np.ndarray  # type: ignore[type-arg]


_BAND_CACHE: dict[tuple[object, ...], _Band] = {}
_BAND_CACHE_SIZE = 16


def _band(blocks: list[Block], n_unknown: int) -> _Band:
    """The band layout of the blocks' variable ids. It depends only on those ids, which repeat
    from one causal window to the next, so it is cached by them."""
    ids = [b.var_ids.numpy() for b in blocks]
    key = (n_unknown, *((i.shape, i.tobytes()) for i in ids))
    hit = _BAND_CACHE.get(key)
    if hit is not None:
        return hit
    cols_all = []
    bw = 0
    for v in ids:
        cols = np.where(v[:, :, None] >= 0, v[:, :, None] * 6 + np.arange(6), -1)
        cols = cols.reshape(v.shape[0], -1)
        cols_all.append(cols)
        valid = np.where(cols >= 0, cols, np.nan)
        if v.shape[0]:
            span = np.nanmax(valid, axis=1) - np.nanmin(valid, axis=1)
            bw = max(bw, int(np.nanmax(span)))
    pair_pos, col_pos, pair_flat, col_flat = [], [], [], []
    for cols in cols_all:
        r, c = cols[:, :, None], cols[:, None, :]
        mask = (r >= 0) & (c >= 0) & (r >= c)
        rr, cc = np.broadcast_to(r, mask.shape)[mask], np.broadcast_to(c, mask.shape)[mask]
        cm = cols >= 0
        pair_pos.append(np.flatnonzero(mask))
        col_pos.append(np.flatnonzero(cm))
        pair_flat.append((rr - cc) * n_unknown + cc)
        col_flat.append(cols[cm])
    band = _Band(bw, pair_pos, col_pos, np.concatenate(pair_flat), np.concatenate(col_flat))
    if len(_BAND_CACHE) >= _BAND_CACHE_SIZE:
        _BAND_CACHE.pop(next(iter(_BAND_CACHE)))
    _BAND_CACHE[key] = band
    return band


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


@dataclass
class _LmBlock:
    """One block as the LM loop evaluates it: its numpy kernel (or None: the torch
    ``block_linearise`` fallback), where its slots lie in the flat pose arrays, its data and
    weights as numpy arrays, and where its Jacobian products land in the band."""

    block: Block
    kernel: Kernel | None
    slots: np.ndarray  # type: ignore[type-arg]  # (n, m) flat pose index of each slot
    data: tuple[np.ndarray, ...]  # type: ignore[type-arg]
    scale: np.ndarray  # type: ignore[type-arg]  # (n, r)
    scale2: np.ndarray  # type: ignore[type-arg]  # scale ** 2
    pair_pos: np.ndarray  # type: ignore[type-arg]  # kept entries of the flat (n, 6m, 6m)
    col_pos: np.ndarray  # type: ignore[type-arg]  # kept entries of the flat (n, 6m)
    base: int = -1
    """kernels.FROM_2D blocks: the index of the E_2D block whose projection they reuse (-1:
    their own kernel)."""
    base_rows: np.ndarray | None = None  # type: ignore[type-arg]  # (n,) their rows there
    shared: bool = False
    """E_2D: other blocks reuse its projection."""


def _share_2d(out: list[_LmBlock]) -> None:
    """Point each kernels.FROM_2D block at the E_2D block's rows of the same (camera, root)
    slots, where those hold the same keypoints: one projection per LM evaluation instead of
    one per block (the blocks are built from the same visible person-frames)."""
    base = next((k for k, lb in enumerate(out) if lb.block.fn is res_2d), -1)
    if base < 0:
        return
    b0 = out[base]
    V = int(b0.slots.max()) + 1
    key0 = b0.slots[:, 0] * V + b0.slots[:, 1]
    order = np.argsort(key0, kind="stable")
    for lb in out:
        if lb.block.fn not in FROM_2D or lb.slots.size == 0 or int(lb.slots.max()) >= V:
            continue
        key = lb.slots[:, 0] * V + lb.slots[:, 1]
        rows = order[np.minimum(np.searchsorted(key0[order], key), key0.size - 1)]
        if not np.array_equal(key0[rows], key) or not all(
            np.array_equal(d0[rows], d) for d0, d in zip(b0.data, lb.data[:3], strict=True)
        ):
            continue
        lb.base, lb.base_rows = base, rows
        b0.shared = True


def _flat_state(w: Window) -> tuple[np.ndarray, np.ndarray]:  # type: ignore[type-arg]
    """The window's poses as flat arrays R (V, 3, 3), t (V, 3), V = (1 + P) Tw: the cameras of
    the window's frames first, then each person's roots (absent entries hold finite values)."""
    P, T = w.num_people, w.num_frames
    R = torch.cat([w.cam_R[None], w.root_R], 0).reshape((1 + P) * T, 3, 3)
    t = torch.cat([w.cam_t[None], w.root_p], 0).reshape((1 + P) * T, 3)
    return R.numpy().copy(), t.numpy().copy()


def _set_flat_state(w: Window, R: np.ndarray, t: np.ndarray) -> None:  # type: ignore[type-arg]
    P, T = w.num_people, w.num_frames
    Rt, tt = torch.from_numpy(R), torch.from_numpy(t)
    w.cam_R, w.cam_t = Rt[:T], tt[:T]
    w.root_R, w.root_p = Rt[T:].reshape(P, T, 3, 3), tt[T:].reshape(P, T, 3)


def _lm_blocks(w: Window, blocks: list[Block], band: _Band, cam_id: Tensor, root_id: Tensor,
               n_vars: int) -> tuple[list[_LmBlock], np.ndarray]:  # type: ignore[type-arg]  # fmt: skip
    """The blocks as the LM loop evaluates them and the flat pose index of each free variable
    (n_vars,)."""
    T = w.num_frames
    out = []
    for k, b in enumerate(blocks):
        cols = [b.slot_t[:, j] if cam else (b.slot_p[:, j] + 1) * T + b.slot_t[:, j]
                for j, cam in enumerate(b.slot_cam)]  # fmt: skip
        sc = b.scale.numpy()
        out.append(_LmBlock(b, KERNELS.get(b.fn), torch.stack(cols, 1).numpy(),
                            tuple(d.numpy() for d in b.data), sc, sc * sc,
                            band.pair_pos[k], band.col_pos[k]))  # fmt: skip
    _share_2d(out)
    ids = torch.cat([cam_id[None], root_id], 0).reshape(-1).numpy()  # (V,), -1 = not a variable
    var_slot = np.zeros(n_vars, dtype=np.int64)
    var_slot[ids[ids >= 0]] = np.flatnonzero(ids >= 0)
    return out, var_slot


_Lin = tuple[np.ndarray, np.ndarray]  # type: ignore[type-arg]


def _evaluate(lbs: list[_LmBlock], R: np.ndarray, t: np.ndarray  # type: ignore[type-arg]
              ) -> tuple[float, dict[str, float], list[_Weighted | _Fallback]]:  # fmt: skip
    """Robust energy (energy.window_energy's sums) at poses R, t, its split per term, and per
    block a function giving its IRLS-weighted residuals and Jacobian there
    (energy.block_linearise), computed only when called."""
    total = 0.0
    terms = dict.fromkeys(TERMS, 0.0)
    pending: list[_Weighted | _Fallback] = []
    shared: dict[int, tuple[np.ndarray, Jac]] = {}  # type: ignore[type-arg]
    for k, lb in enumerate(lbs):
        b, idx = lb.block, lb.slots
        if lb.base >= 0 and lb.base_rows is not None:
            raw2, jac2 = shared[lb.base]
            rows = lb.base_rows
            raw, jac = FROM_2D[b.fn](raw2[rows], partial(_rows_of, jac2, rows), *lb.data)
        elif lb.kernel is not None:
            Rs, ts = R[idx], t[idx]
            raw, jac = lb.kernel(Rs, ts, *lb.data)
            if lb.shared:
                jac = _Once(jac)
                shared[k] = (raw, jac)
        else:
            Rs, ts = R[idx], t[idx]
            tR, tt = torch.from_numpy(Rs), torch.from_numpy(ts)
            raw = block_residuals(b, tR, tt).numpy()
            jac = None
        sq = raw * raw
        wr = lb.scale
        if b.robust_sigma is not None:
            s2 = b.robust_sigma**2
            rho = s2 / (s2 + sq)
            sq = sq * rho
            wr = wr * rho
        e = float((lb.scale2 * sq).sum())
        total += e
        terms[b.term] = terms.get(b.term, 0.0) + e
        pending.append(_Weighted(wr, raw, jac) if jac is not None
                       else _Fallback(b, tR, tt))  # fmt: skip
    return total, terms, pending


class _Once:
    """A Jacobian computed on its first call and returned as is after (E_2D's, shared)."""

    def __init__(self, jac: Jac) -> None:
        self.jac = jac
        self.value: np.ndarray | None = None  # type: ignore[type-arg]

    def __call__(self) -> np.ndarray:  # type: ignore[type-arg]
        if self.value is None:
            self.value = self.jac()
        return self.value


def _rows_of(jac: Jac, rows: np.ndarray) -> np.ndarray:  # type: ignore[type-arg]
    out: np.ndarray = jac()[rows]  # type: ignore[type-arg]
    return out


def _normal_terms(r: np.ndarray, J: np.ndarray  # type: ignore[type-arg]
                  ) -> tuple[np.ndarray, np.ndarray]:  # type: ignore[type-arg]  # fmt: skip
    """Per instance J^T J (n, c, c) and J^T r (n, c)."""
    Jt = J.transpose(0, 2, 1)
    return Jt @ J, (Jt @ r[:, :, None])[..., 0]


class _Weighted:
    """A kernel block's IRLS-weighted residuals and Jacobian at the evaluated poses: ``()``
    gives them (energy.block_linearise's), ``normal()`` its J^T J and J^T r per instance; both
    computed only when called. With a :class:`~glamr_core.optimizer.kernels.RowSparseJac`,
    ``normal()`` multiplies out only the rows that may be nonzero."""

    def __init__(self, wr: np.ndarray, raw: np.ndarray, jac: Jac) -> None:  # type: ignore[type-arg]
        self.wr, self.raw, self.jac = wr, raw, jac

    def __call__(self) -> _Lin:
        return self.wr * self.raw, self.wr[..., None] * self.jac()

    def normal(self) -> tuple[np.ndarray, np.ndarray]:  # type: ignore[type-arg]
        if not isinstance(self.jac, RowSparseJac):
            return _normal_terms(*self())
        n, _, c = self.jac.shape
        idx, Jr = self.jac.rows()
        wr = self.wr[idx]
        hr, gr = _normal_terms(wr * self.raw[idx], wr[..., None] * Jr)
        h, g = np.zeros((n, c, c)), np.zeros((n, c))
        h[idx], g[idx] = hr, gr
        return h, g


class _Fallback:
    """A block without a kernel, linearised by energy.block_linearise when called."""

    def __init__(self, b: Block, Rs: Tensor, ts: Tensor) -> None:
        self.b, self.Rs, self.ts = b, Rs, ts

    def __call__(self) -> _Lin:
        r, J = block_linearise(self.b, self.Rs, self.ts)
        return r.numpy(), J.numpy()

    def normal(self) -> tuple[np.ndarray, np.ndarray]:  # type: ignore[type-arg]
        return _normal_terms(*self())


def solve_lm(
    w: Window, weights: EnergyWeights, cfg: SolverConfig, anchor_weight: float = 0.0
) -> SolveStats:
    """Levenberg-Marquardt on the window's free variables; updates ``w`` in place.

    The poses live in flat numpy arrays during the solve (one gather per block, one retraction
    of all variables per step); the blocks are evaluated by their numpy kernels
    (glamr_core.optimizer.kernels: the residual, and the analytic Jacobian from its
    intermediates only where an accepted candidate is linearised next), and the normal
    equations of all blocks are accumulated by one bincount into the band (index patterns
    cached by the blocks' variable ids)."""
    t0 = time.perf_counter()
    with torch.no_grad():
        blocks = build_blocks(w, weights, cfg.pen_gate_m, anchor_weight)
        cam_id, root_id, n_vars = assign_variables(w)
        N = 6 * n_vars
        if n_vars == 0:
            e0, terms = window_energy(blocks, w)
            return SolveStats("lm", 0, 0, e0, e0, 0, 0.0, terms)
        band = _band(blocks, N)
        bw, pair_flat, col_flat = band.bw, band.pair_flat, band.col_flat
        lbs, vs = _lm_blocks(w, blocks, band, cam_id, root_id, n_vars)
        R, t = _flat_state(w)
        e0, terms, pending = _evaluate(lbs, R, t)
        energy, mu, it, accepted = e0, cfg.damping_init, 0, 0
        rel = 1.0
        while it < cfg.max_iters:
            h_vals, g_vals = [], []
            for lb, lin in zip(lbs, pending, strict=True):
                h, g_ = lin.normal()
                h_vals.append(h.reshape(-1)[lb.pair_pos])
                g_vals.append(g_.reshape(-1)[lb.col_pos])
            H = np.bincount(pair_flat, np.concatenate(h_vals), minlength=(bw + 1) * N)
            g = np.bincount(col_flat, np.concatenate(g_vals), minlength=N)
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
                delta = dx.reshape(n_vars, 6)
                cR, ct = R.copy(), t.copy()
                cR[vs] = R[vs] @ so3_exp(delta[:, :3])
                ct[vs] = t[vs] + delta[:, 3:]
                e_new, t_new, p_new = _evaluate(lbs, cR, ct)
                if np.isfinite(e_new) and e_new < energy:
                    R, t, pending = cR, ct, p_new
                    terms = t_new
                    rel = (energy - e_new) / max(energy, 1e-12)
                    energy, mu, improved = e_new, max(mu / 3.0, 1e-9), True
                    accepted += 1
                    break
                mu *= 10.0
            if not improved or rel < cfg.rel_tol:
                break
        if accepted:
            _set_flat_state(w, R, t)
        m = sum(int(np.count_nonzero(lb.scale)) for lb in lbs)
        hb = np.asarray(ab, np.float64) if it else None
        normal = None if hb is None else NormalEquations(hb, root_id.numpy(), energy, m)
    ms = (time.perf_counter() - t0) * 1e3
    return SolveStats("lm", it, accepted, e0, energy, N, ms, terms, normal)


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


def blas_limit(threads: int | None) -> AbstractContextManager[Any]:
    """A context limiting the BLAS libraries' threads (``None``: no change). Every banded
    factorisation of a solve's normal equations belongs inside it (the solve, and the root
    covariances from its last linearisation): threaded OpenBLAS on these small systems spins
    its threads, 2-10x slower in wall time and CPU when the cores are busy."""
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
    with blas_limit(cfg.blas_threads):
        if cfg.method == "adam":
            return solve_adam(w, weights, cfg, anchor_weight)
        return solve_lm(w, weights, cfg, anchor_weight)


__all__ = ["TERMS", "SolveStats", "blas_limit", "solve_adam", "solve_lm", "solve_window"]
