"""numpy kernels of the energy's residual blocks: residuals, and analytic Jacobians from the
residuals' intermediates.

The residual functions of glamr_core.optimizer.energy (torch, batched) are the energy's
definition; the Levenberg-Marquardt loop (glamr_core.optimizer.solver) evaluates the same
residuals here in numpy, because at a window's sizes (tens of instances of 3x3 products per
block) the cost is per-operation overhead, which is several times lower in numpy than in torch.

A kernel ``k(Rs, ts, *data) -> (raw (n, r), jac)`` takes the slot poses Rs (n, m, 3, 3),
ts (n, m, 3) and the block's data as numpy arrays; ``jac()`` computes the Jacobian J (n, r, 6m)
from the residual's intermediates when it is needed (an LM candidate is linearised only once it
is accepted and the loop goes on). J is with respect to the slot increments (rotation (3)
then translation (3) per slot: ``R exp([d]x)``, ``t + d``), the column order of
:func:`glamr_core.optimizer.energy.block_linearise`. :data:`KERNELS` maps the torch residual
function to its kernel; a block whose function has none is linearised by ``block_linearise``
(so a new term needs no kernel to work, only to be fast). tests/core/optimizer/test_kernels.py
checks every kernel against its torch residual and against central differences.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import numpy.typing as npt

from glamr_core.geometry import _SMALL
from glamr_core.optimizer import energy as E

F = npt.NDArray[np.float64]
Jac = Callable[[], F]
Kernel = Callable[..., tuple[F, Jac]]


def _skew(v: F) -> F:
    o = np.zeros_like(v[..., 0])
    x, y, z = v[..., 0], v[..., 1], v[..., 2]
    return np.stack([o, -z, y, z, o, -x, -y, x, o], -1).reshape(*v.shape[:-1], 3, 3)


_EYE = np.eye(3)
_NSK = -_skew(_EYE)  # (3, 3, 3): -[e_k]x, so d col_k(R exp([d]x)) / d d = R @ _NSK[k]


def rot6d(R: F) -> F:
    """(..., 6): the first two columns of R (glamr_core.geometry.matrix_to_rot6d)."""
    return np.concatenate([R[..., :, 0], R[..., :, 1]], -1)


def d6d(R: F) -> F:
    """(..., 6, 3): d 6D(R exp([d]x)) / d d at 0."""
    return np.concatenate([R @ _NSK[0], R @ _NSK[1]], -2)


def _heading(R: F) -> F:
    """Heading (n,) of rotations R (n, 3, 3): glamr_core.geometry.heading, atan2(R_12 - R_00,
    R_02 + R_10)."""
    return np.arctan2(R[:, 1, 2] - R[:, 0, 0], R[:, 0, 2] + R[:, 1, 0])


def heading_jac(R: F) -> F:
    """d heading / d d (n, 3) for the increment d of R exp([d]x) (energy._heading_jac)."""
    a, b = R[:, 1, 2] - R[:, 0, 0], R[:, 0, 2] + R[:, 1, 0]
    # rows of d col_j / d d = R @ _NSK[j]: col 0 -> (0, -R[:, 2], R[:, 1]); col 2 -> (-R1, R0, 0)
    da = np.empty((R.shape[0], 3))
    db = np.empty((R.shape[0], 3))
    da[:, 0], da[:, 1], da[:, 2] = -R[:, 1, 1], R[:, 1, 0] + R[:, 0, 2], -R[:, 0, 1]
    db[:, 0], db[:, 1], db[:, 2] = -R[:, 0, 1], R[:, 0, 0] - R[:, 1, 2], R[:, 1, 1]
    dh: F = (b[:, None] * da - a[:, None] * db) / (a * a + b * b)[:, None]
    return dh


def _eta(R: F) -> tuple[F, F, F, F, F]:
    """Heading h (n,), its cos and sin, M = Rz(h)^T R (n, 3, 3) and eta = 6D(M) (n, 6)."""
    h = _heading(R)
    c, s = np.cos(h), np.sin(h)
    z = np.zeros_like(c)
    RzT = np.stack([c, s, z, -s, c, z, z, z, z + 1.0], -1).reshape(-1, 3, 3)
    M = RzT @ R
    return h, c, s, M, rot6d(M)


def _eta_jac(R: F, c: F, s: F, M: F, dh: F) -> F:
    """d eta / d(rot) (n, 6, 3) from :func:`_eta`'s intermediates and the heading derivative;
    d(Rz(h)^T)/dh = [[-s, c, 0], [-c, -s, 0], 0]."""
    z = np.zeros_like(c)
    dRzT = np.stack([-s, c, z, -c, -s, z, z, z, z], -1).reshape(-1, 3, 3)
    dM = dRzT @ R  # d M / d h
    return np.concatenate(
        [dM[:, :, 0, None] * dh[:, None, :] + M @ _NSK[0],
         dM[:, :, 1, None] * dh[:, None, :] + M @ _NSK[1]], -2
    )  # fmt: skip


def _cross(a: F, b: F) -> F:
    """a x b over the last axis (broadcast), without numpy.cross's overhead."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], -1)


def k_2d(Rs: F, ts: F, pts: F, kp: F, intr: F) -> tuple[F, Jac]:
    """:func:`energy.res_2d` / :func:`energy.jac_2d`. Slots: camera, root.

    With a^T = d(u or v) / dX_c (the pinhole derivative, zero in z where z is clamped) and
    X_c = R_c^T (R_r q + p_r - t_c): d / d(rot_c) = a x X_c, d / dt_c = -R_c a,
    d / d(rot_r) = -(R_r^T R_c a) x q, d / dp_r = R_c a (rows g^T [v]x = (g x v)^T)."""
    Rc, tc, Rr, pr = Rs[:, 0], ts[:, 0], Rs[:, 1], ts[:, 1]
    n, K = pts.shape[0], pts.shape[1]
    xw = pts @ Rr.transpose(0, 2, 1) + pr[:, None]
    xc = (xw - tc[:, None]) @ Rc  # (n, K, 3)
    zr = xc[..., 2]
    z = np.maximum(zr, 0.05)
    fx, fy = intr[:, 0, None], intr[:, 1, None]
    u = fx * xc[..., 0] / z + intr[:, 2, None]
    v = fy * xc[..., 1] / z + intr[:, 3, None]
    raw = (np.stack([u, v], -1) - kp).reshape(n, 2 * K)

    def jac() -> F:
        live = zr >= 0.05
        inv_z = 1.0 / z
        A = np.zeros((n, K, 2, 3))
        A[..., 0, 0] = fx * inv_z
        A[..., 1, 1] = fy * inv_z
        A[..., 0, 2] = np.where(live, -fx * xc[..., 0] * inv_z * inv_z, 0.0)
        A[..., 1, 2] = np.where(live, -fy * xc[..., 1] * inv_z * inv_z, 0.0)
        G = A.reshape(n, 2 * K, 3) @ Rc.transpose(0, 2, 1)  # rows a^T R_c^T = (R_c a)^T
        J = np.empty((n, K, 2, 12))
        J[..., 0:3] = _cross(A, xc[:, :, None, :])
        J[..., 3:6] = -G.reshape(n, K, 2, 3)
        J[..., 6:9] = -_cross((G @ Rr).reshape(n, K, 2, 3), pts[:, :, None, :])
        J[..., 9:12] = G.reshape(n, K, 2, 3)
        return J.reshape(n, 2 * K, 12)

    return raw, jac


def centre_from_2d(raw2: F, jac2: Jac, pts: F, kp: F, intr: F, wk: F) -> tuple[F, Jac]:
    """:func:`k_2d_centre` from E_2D's pixel residuals raw2 (n, 2K) and their Jacobian at the
    same slots (the solver shares one projection between E_2D and its offset / size parts)."""
    n, K = kp.shape[0], kp.shape[1]
    w = wk[:, :, None]

    def jac() -> F:
        out: F = (w[..., None] * jac2().reshape(n, K, 2, 12)).sum(1)
        return out

    return (w * raw2.reshape(n, K, 2)).sum(1), jac


def size_from_2d(raw2: F, jac2: Jac, pts: F, kp: F, intr: F, wk: F) -> tuple[F, Jac]:
    """:func:`k_2d_size` from E_2D's pixel residuals and Jacobian (see :func:`centre_from_2d`)."""
    n, K = kp.shape[0], kp.shape[1]
    w = wk[:, :, None]
    u = raw2.reshape(n, K, 2) + kp
    du = u - (w * u).sum(1, keepdims=True)
    dk = kp - (w * kp).sum(1, keepdims=True)
    Su = np.maximum((w * du * du).sum((1, 2)), 1e-12)
    Sk = np.maximum((w * dk * dk).sum((1, 2)), 1e-12)

    def jac() -> F:
        g = (w * du).reshape(n, 1, 2 * K) / Su[:, None, None]
        out: F = g @ jac2()
        return out

    return (0.5 * (np.log(Su) - np.log(Sk)))[:, None], jac


def k_2d_centre(Rs: F, ts: F, pts: F, kp: F, intr: F, wk: F) -> tuple[F, Jac]:
    """:func:`energy.res_2d_centre` / :func:`energy.jac_2d_centre`. Slots: camera, root."""
    return centre_from_2d(*k_2d(Rs, ts, pts, kp, intr), pts, kp, intr, wk)


def k_2d_size(Rs: F, ts: F, pts: F, kp: F, intr: F, wk: F) -> tuple[F, Jac]:
    """:func:`energy.res_2d_size` / :func:`energy.jac_2d_size`. Slots: camera, root."""
    return size_from_2d(*k_2d(Rs, ts, pts, kp, intr), pts, kp, intr, wk)


def k_traj(Rs: F, ts: F, hmr_R: F, hmr_p: F) -> tuple[F, Jac]:
    """:func:`energy.res_traj` / :func:`energy.jac_traj`. Slots: camera, root."""
    Rc, tc, Rr, pr = Rs[:, 0], ts[:, 0], Rs[:, 1], ts[:, 1]
    RcT = Rc.transpose(0, 2, 1)
    M = RcT @ Rr
    y = (RcT @ (pr - tc)[:, :, None])[..., 0]
    raw = np.concatenate([rot6d(M) - rot6d(hmr_R), y - hmr_p], -1)

    def jac() -> F:
        J = np.zeros((Rc.shape[0], 9, 12))
        J[:, 0:3, 0:3] = _skew(M[..., 0])
        J[:, 3:6, 0:3] = _skew(M[..., 1])
        J[:, 0:6, 6:9] = d6d(M)
        J[:, 6:9, 0:3] = _skew(y)
        J[:, 6:9, 3:6] = -RcT
        J[:, 6:9, 9:12] = RcT
        return J

    return raw, jac


def k_depth(Rs: F, ts: F, hmr_p: F) -> tuple[F, Jac]:
    """:func:`energy.res_depth` / :func:`energy.jac_depth`. Slots: camera, root."""
    Rc, tc, pr = Rs[:, 0], ts[:, 0], ts[:, 1]
    RcT = Rc.transpose(0, 2, 1)
    y = (RcT @ (pr - tc)[:, :, None])[..., 0]
    z1 = np.maximum(hmr_p[:, 2], 0.05)
    raw = ((y[:, 2] - z1) / z1)[:, None]

    def jac() -> F:
        J = np.zeros((Rc.shape[0], 1, 12))
        inv = (1.0 / z1)[:, None]
        J[:, 0, 0:3] = _skew(y)[:, 2] * inv
        J[:, 0, 3:6] = -RcT[:, 2] * inv
        J[:, 0, 9:12] = RcT[:, 2] * inv
        return J

    return raw, jac


def k_reg_ego(Rs: F, ts: F, psi: F) -> tuple[F, Jac]:
    """:func:`energy.res_reg_ego` / :func:`energy.jac_reg_ego`. Slots: root t-1, root t."""
    R0, p0, R1, p1 = Rs[:, 0], ts[:, 0], Rs[:, 1], ts[:, 1]
    h0 = _heading(R0)
    h1, c1, s1, M1, eta = _eta(R1)
    c0, s0 = np.cos(h0), np.sin(h0)
    v = p1[:, :2] - p0[:, :2]
    out = np.stack([c0 * v[:, 0] + s0 * v[:, 1], -s0 * v[:, 0] + c0 * v[:, 1]], -1)
    dh = h1 - h0
    sd, cd = np.sin(dh), np.cos(dh)
    raw = np.concatenate([out, p1[:, 2:3], eta, cd[:, None], sd[:, None]], -1) - psi

    def jac() -> F:
        dh0, dh1 = heading_jac(R0), heading_jac(R1)
        n = R0.shape[0]
        J = np.zeros((n, 11, 12))
        J[:, 0:2, 0:3] = np.stack([out[:, 1], -out[:, 0]], -1)[:, :, None] * dh0[:, None, :]
        rot = np.stack([c0, s0, -s0, c0], -1).reshape(n, 2, 2)
        J[:, 0:2, 3:5] = -rot
        J[:, 0:2, 9:11] = rot
        J[:, 2, 11] = 1.0
        J[:, 3:9, 6:9] = _eta_jac(R1, c1, s1, M1, dh1)
        J[:, 9, 0:3] = sd[:, None] * dh0
        J[:, 9, 6:9] = -sd[:, None] * dh1
        J[:, 10, 0:3] = -cd[:, None] * dh0
        J[:, 10, 6:9] = cd[:, None] * dh1
        return J

    return raw, jac


def k_reg_ego_start(Rs: F, ts: F, psi: F) -> tuple[F, Jac]:
    """:func:`energy.res_reg_ego_start` (absolute z and eta). Slot: root."""
    R = Rs[:, 0]
    _, c, s, M, eta = _eta(R)
    raw = np.concatenate([ts[:, 0, 2:3] - psi[:, 2:3], eta - psi[:, 3:9]], -1)

    def jac() -> F:
        J = np.zeros((Rs.shape[0], 7, 6))
        J[:, 0, 5] = 1.0
        J[:, 1:7, 0:3] = _eta_jac(R, c, s, M, heading_jac(R))
        return J

    return raw, jac


def k_gauge(Rs: F, ts: F, q: F, Q: F) -> tuple[F, Jac]:
    """:func:`energy.res_gauge` (start xy, heading direction). Slot: root."""
    R = Rs[:, 0]
    h, hq = _heading(R), _heading(Q)
    c, s = np.cos(h), np.sin(h)
    raw = np.concatenate([ts[:, 0, :2] - q[:, :2], (c - np.cos(hq))[:, None],
                          (s - np.sin(hq))[:, None]], -1)  # fmt: skip

    def jac() -> F:
        dh = heading_jac(R)
        J = np.zeros((R.shape[0], 4, 6))
        J[:, 0, 3] = 1.0
        J[:, 1, 4] = 1.0
        J[:, 2, 0:3] = -s[:, None] * dh
        J[:, 3, 0:3] = c[:, None] * dh
        return J

    return raw, jac


_Z = np.array([0.0, 0.0, 1.0])


def k_cam_up(Rs: F, ts: F) -> tuple[F, Jac]:
    """:func:`energy.res_cam_up`. Slot: camera."""
    R = Rs[:, 0]
    raw = R[:, :, 1] + _Z

    def jac() -> F:
        J = np.zeros((R.shape[0], 3, 6))
        J[:, :, 0:3] = R @ _NSK[1]
        return J

    return raw, jac


def _cam_diff(Rs: F, ts: F, coef: tuple[float, ...]) -> tuple[F, Jac]:
    r6 = rot6d(Rs)  # (n, m, 6)
    c = np.asarray(coef)
    raw = np.concatenate([np.einsum("k,nkd->nd", c, r6), np.einsum("k,nkd->nd", c, ts)], -1)

    def jac() -> F:
        n, m = Rs.shape[0], len(coef)
        J = np.zeros((n, 9, 6 * m))
        D = d6d(Rs)  # (n, m, 6, 3)
        for k, ck in enumerate(coef):
            J[:, 0:6, 6 * k : 6 * k + 3] = ck * D[:, k]
            J[:, 6:9, 6 * k + 3 : 6 * k + 6] = ck * _EYE
        return J

    return raw, jac


def k_cam_acc(Rs: F, ts: F) -> tuple[F, Jac]:
    """:func:`energy.res_cam_acc`. Slots: camera t-2, t-1, t."""
    return _cam_diff(Rs, ts, (1.0, -2.0, 1.0))


def k_cam_vel(Rs: F, ts: F) -> tuple[F, Jac]:
    """:func:`energy.res_cam_vel`. Slots: camera t-1, t."""
    return _cam_diff(Rs, ts, (-1.0, 1.0))


def k_vo(Rs: F, ts: F, D: F) -> tuple[F, Jac]:
    """:func:`energy.res_vo` / :func:`energy.jac_vo`. Slots: camera t-1, camera t."""
    M = Rs[:, 0].transpose(0, 2, 1) @ Rs[:, 1]
    raw = rot6d(M) - rot6d(D)

    def jac() -> F:
        J = np.zeros((M.shape[0], 6, 12))
        J[:, 0:3, 0:3] = _skew(M[..., 0])
        J[:, 3:6, 0:3] = _skew(M[..., 1])
        J[:, :, 6:9] = d6d(M)
        return J

    return raw, jac


def k_cam_step(Rs: F, ts: F) -> tuple[F, Jac]:
    """:func:`energy.res_cam_step`. Slots: camera t-1, camera t."""
    raw = ts[:, 1] - ts[:, 0]

    def jac() -> F:
        J = np.zeros((Rs.shape[0], 3, 12))
        J[:, :, 3:6] = -_EYE
        J[:, :, 9:12] = _EYE
        return J

    return raw, jac


def k_anchor(Rs: F, ts: F, A: F, a: F) -> tuple[F, Jac]:
    """:func:`energy.res_anchor` / :func:`energy.jac_anchor`. Slot: the camera or a root."""
    raw = np.concatenate([rot6d(Rs[:, 0]) - rot6d(A), ts[:, 0] - a], -1)

    def jac() -> F:
        J = np.zeros((Rs.shape[0], 9, 6))
        J[:, 0:6, 0:3] = d6d(Rs[:, 0])
        J[:, 6:9, 3:6] = _EYE
        return J

    return raw, jac


class RowSparseJac:
    """The Jacobian of a block whose rows are mostly zero (E_pen: most pairs of people near
    enough to be gated in do not overlap): ``rows()`` gives the indices of the rows that may be
    nonzero and their Jacobian, ``()`` the full (n, r, c) Jacobian with zeros elsewhere. Every
    other row's residual is zero too, so the solver accumulates J^T J and J^T r over ``rows()``
    only."""

    def __init__(self, n: int, r: int, c: int, rows: Callable[[], tuple[npt.NDArray[np.intp], F]]
                 ) -> None:  # fmt: skip
        self.shape = (n, r, c)
        self.rows = rows

    def __call__(self) -> F:
        idx, Jr = self.rows()
        J = np.zeros(self.shape)
        J[idx] = Jr
        return J


def k_pen(Rs: F, ts: F, sa: F, sb: F, radii: F) -> tuple[F, Jac]:
    """:func:`energy.res_pen` / :func:`energy.jac_pen`. Slots: root a, root b.

    Only pairs whose bodies can touch are computed: no sphere of a body reaches farther than
    ``max_i |s_i| + rad_i`` from its root, so a pair with roots farther apart than the sum of
    both reaches has no overlap (its residuals are exactly zero, its Jacobian too). The
    Jacobian is a :class:`RowSparseJac` over the pairs with an overlap."""
    n, S = sa.shape[0], sa.shape[1]
    raw = np.zeros((n, S * S))
    reach_a = (np.sqrt((sa * sa).sum(-1)) + radii).max(1)
    reach_b = (np.sqrt((sb * sb).sum(-1)) + radii).max(1)
    gap = np.sqrt(((ts[:, 0] - ts[:, 1]) ** 2).sum(-1))
    near = np.flatnonzero(gap <= reach_a + reach_b + 1e-6)
    Ra, ta, Rb, tb = Rs[near, 0], ts[near, 0], Rs[near, 1], ts[near, 1]
    san, sbn, rad = sa[near], sb[near], radii[near]
    ca = san @ Ra.transpose(0, 2, 1) + ta[:, None, :]
    cb = sbn @ Rb.transpose(0, 2, 1) + tb[:, None, :]
    # per coordinate (near, S, S): cheaper than a (near, S, S, 3) array reduced over its end
    dx, dy, dz = (ca[:, :, None, k] - cb[:, None, :, k] for k in range(3))
    d = np.sqrt(dx * dx + dy * dy + dz * dz + 1e-12)
    over = rad[:, :, None] + rad[:, None, :] - d
    raw[near] = np.maximum(over, 0.0).reshape(near.size, S * S)

    def rows() -> tuple[npt.NDArray[np.intp], F]:
        a = np.flatnonzero((over > 0).any((1, 2)))
        o, dd = over[a], d[a]
        df = np.stack([dx[a], dy[a], dz[a]], -1)
        u = np.where((o > 0)[..., None], df / dd[..., None], 0.0)
        ua = u @ Ra[a][:, None]  # rows R_a^T u
        ub = u @ Rb[a][:, None]
        J = np.concatenate(
            [_cross(ua, san[a][:, :, None, :]), -u, -_cross(ub, sbn[a][:, None, :, :]), u], -1
        )
        return near[a], J.reshape(a.size, S * S, 12)

    return raw, RowSparseJac(n, S * S, 12, rows)


def so3_exp(aa: F) -> F:
    """(..., 3, 3) rotation matrices of axis-angle vectors (..., 3), the formula of
    glamr_core.geometry.axis_angle_to_matrix (Taylor series below |angle|^2 = _SMALL)."""
    th2 = (aa * aa).sum(-1)
    small = th2 < _SMALL
    th2s = np.where(small, 1.0, th2)
    th = np.sqrt(th2s)
    a = np.where(small, 1.0 - th2 / 6.0 + th2 * th2 / 120.0, np.sin(th) / th)
    b = np.where(small, 0.5 - th2 / 24.0 + th2 * th2 / 720.0, (1.0 - np.cos(th)) / th2s)
    k = _skew(aa)
    return _EYE + a[..., None, None] * k + b[..., None, None] * (k @ k)


KERNELS: dict[E.ResidualFn, Kernel] = {
    E.res_2d: k_2d,
    E.res_2d_centre: k_2d_centre,
    E.res_2d_size: k_2d_size,
    E.res_traj: k_traj,
    E.res_depth: k_depth,
    E.res_reg_ego: k_reg_ego,
    E.res_reg_ego_start: k_reg_ego_start,
    E.res_gauge: k_gauge,
    E.res_cam_up: k_cam_up,
    E.res_cam_acc: k_cam_acc,
    E.res_cam_vel: k_cam_vel,
    E.res_vo: k_vo,
    E.res_cam_step: k_cam_step,
    E.res_anchor: k_anchor,
    E.res_pen: k_pen,
}
"""numpy kernel per torch residual function (the global-trajectory ablation has none: it is
linearised by ``energy.block_linearise``)."""

FROM_2D: dict[E.ResidualFn, Callable[..., tuple[F, Jac]]] = {
    E.res_2d_centre: centre_from_2d,
    E.res_2d_size: size_from_2d,
}
"""Residual functions computed from E_2D's projection of the same keypoints at the same slots:
``f(raw2, jac2, *data)``, raw2 / jac2 the :func:`k_2d` outputs (the block's first three data
arrays are E_2D's)."""
