"""The stage IV energy: E = l2d E_2D + l_traj E_traj + l_reg E_reg + l_cam E_cam + l_pen E_pen.

Each term is a set of residual *blocks*; a block instance touches one to three variable slots
(a camera pose or a person's root pose at one frame), so the Gauss-Newton system is banded in a
frame-major variable order. Every residual function is batched over leading dimensions;
its Jacobian with respect to the tangent increments of its slots (rotation increments on the
right, ``R <- R exp([d]x)``, translation increments added) is a central difference evaluated
in one batched call (see :func:`block_linearise`). Terms (the window: problem.Window):

- E_2D: sum over visible (person, frame, keypoint) of ``conf^2 * rho(u - u_obs)`` per pixel
  coordinate, rho = Geman-McClure with scale ``kp_sigma`` (reference code), keypoints with
  confidence below ``kp_min_conf`` dropped. Minimised by IRLS inside Levenberg-Marquardt.
- E_traj: over visible frames, ``w_r |6D(R_cam^T R_root) - 6D(R_hmr)|^2 +
  w_t |R_cam^T (p - c) - p_hmr|^2``: the world root seen through the camera vs stage I's
  camera-frame root (paper; w_t = 0 by default).
- E_reg (egocentric, the paper): ``sum_t |fps * sqrt(w_psi) * (psi_t - psi_hat_t)|^2`` with
  ``psi_t = GlobalToEgo`` of the root poses at t-1, t, psi_hat = stage III's psi made
  well-formed (:func:`well_formed_psi`: unit (cos, sin), heading-free eta); at each person's
  first frame only z and eta are regularised (start xy and heading are free). The "global"
  ablation instead penalises the world root velocity and absolute rotation against stage III's
  trajectory aligned at the start.
- E_cam: ``w_up (1 + <C_y, Z>)`` (camera y = image down, upright camera costs 0) plus squared
  second differences (times fps^2) of 6D(R_world_cam) and of the camera centre, optional first
  differences.
- E_pen: for pairs of people present in the same frame, ``sum relu(r_a + r_b - |c_a - c_b|)^2``
  over body-sphere pairs (problem.SPHERE_JOINTS / SPHERE_RADII).
- Gauge: the first person's start xy / heading held at the initial value (the energy is
  invariant to moving the whole scene in xy / yaw).
- Camera evidence (glamr_core.optimizer.evidence; one registered term per kind,
  :data:`EVIDENCE_TERMS`): E_vo (an extension beyond the paper, as SLAHMR / TRAM use
  image-based camera motion) for frames with a measured background rotation D_t =
  R_{cam t-1 <- cam t}, ``|6D(R_world_cam(t-1)^T R_world_cam(t)) - 6D(D_t)|^2``, Geman-McClure
  with scale ``vo_sigma`` (in a causal window with measurements, committed cameras keep their
  committed rotation, ``vo_hold_weight``); a held camera centre, ``fps^2 |c_t - c_{t-1}|^2``
  (counted in E_cam); a camera pose from TF (AbsolutePose), E_abs ``lambda_abs e^T Sigma^-1 e``
  (:func:`res_abs_pose`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor

from glamr_core.errors import ConfigError
from glamr_core.geometry import (
    axis_angle_to_matrix,
    heading,
    matrix_to_rot6d,
    remove_heading,
    rot6d_to_matrix,
    rotation_z,
)
from glamr_core.optimizer.config import EnergyWeights
from glamr_core.optimizer.evidence import (
    AbsolutePose,
    CameraEvidence,
    CentreHold,
    RelativeRotation,
)
from glamr_core.optimizer.problem import Window

ResidualFn = Callable[..., Tensor]

TERMS: tuple[str, ...] = ("2d", "traj", "reg", "cam", "pen", "gauge", "anchor", "vo", "abs")


# --------------------------------------------------------------------------------------------
# per-instance residual functions: Rs (m, 3, 3), ts (m, 3) are the slots' poses


def _T(m: Tensor) -> Tensor:
    return m.transpose(-1, -2)


def _mv(m: Tensor, v: Tensor) -> Tensor:
    return (m @ v[..., None])[..., 0]


def _rot2(h: Tensor, v: Tensor) -> Tensor:
    c, s = torch.cos(h), torch.sin(h)
    return torch.stack([c * v[..., 0] - s * v[..., 1], s * v[..., 0] + c * v[..., 1]], -1)


def res_2d(Rs: Tensor, ts: Tensor, pts: Tensor, kp: Tensor, intr: Tensor) -> Tensor:
    """Reprojection residual (..., 2K): projected minus observed pixels. Slots: camera, root.

    pts (..., K, 3) root-frame points, kp (..., K, 2) pixels, intr (..., 4) fx fy cx cy.
    """
    xw = pts @ _T(Rs[..., 1, :, :]) + ts[..., 1, None, :]
    xc = (xw - ts[..., 0, None, :]) @ Rs[..., 0, :, :]
    z = xc[..., 2].clamp(min=0.05)
    u = intr[..., 0, None] * xc[..., 0] / z + intr[..., 2, None]
    v = intr[..., 1, None] * xc[..., 1] / z + intr[..., 3, None]
    return (torch.stack([u, v], -1) - kp).flatten(-2)


def res_2d_centre(Rs: Tensor, ts: Tensor, pts: Tensor, kp: Tensor, intr: Tensor, wk: Tensor
                  ) -> Tensor:  # fmt: skip
    """(..., 2): the weighted mean over a person's keypoints of :func:`res_2d` (pixels), wk
    (..., K) summing to 1. Slots: camera, root. E_2D's per-person offset: where the body sits
    in the image, which its size (stage I's depth and shape errors) barely changes."""
    r2 = res_2d(Rs, ts, pts, kp, intr)
    r = r2.reshape(*r2.shape[:-1], -1, 2)
    out: Tensor = (wk[..., None] * r).sum(-2)
    return out


def res_2d_size(Rs: Tensor, ts: Tensor, pts: Tensor, kp: Tensor, intr: Tensor, wk: Tensor
                ) -> Tensor:  # fmt: skip
    """(..., 1): log of the body's projected image size over its observed size (the
    wk-weighted RMS distance of the keypoints from their weighted centroid), wk (..., K)
    summing to 1. Slots: camera, root. E_2D's depth cue: how far away a body of stage I's
    shape must be to look as large as it does, whatever its offset or orientation error."""
    r2 = res_2d(Rs, ts, pts, kp, intr)
    u = r2.reshape(*r2.shape[:-1], -1, 2) + kp
    w = wk[..., None]

    def spread(x: Tensor) -> Tensor:
        c = (w * x).sum(-2, keepdim=True)
        return (w * (x - c) ** 2).sum((-2, -1)).clamp(min=1e-12)

    return 0.5 * (torch.log(spread(u)) - torch.log(spread(kp)))[..., None]


def res_traj(Rs: Tensor, ts: Tensor, hmr_R: Tensor, hmr_p: Tensor) -> Tensor:
    """(..., 9): 6D rotation difference, camera-frame translation difference.
    Slots: camera, root."""
    m = _T(Rs[..., 0, :, :]) @ Rs[..., 1, :, :]
    rot = matrix_to_rot6d(m) - matrix_to_rot6d(hmr_R)
    trans = _mv(_T(Rs[..., 0, :, :]), ts[..., 1, :] - ts[..., 0, :]) - hmr_p
    return torch.cat([rot, trans], -1)


def res_depth(Rs: Tensor, ts: Tensor, hmr_p: Tensor) -> Tensor:
    """(..., 1): relative depth error of the root seen through the camera against stage I's
    camera-frame root, ``(z_cam - z_hmr) / z_hmr`` (along the optical axis; the bearing is the
    2D keypoints'). Slots: camera, root."""
    y = _mv(_T(Rs[..., 0, :, :]), ts[..., 1, :] - ts[..., 0, :])
    z1 = hmr_p[..., 2].clamp(min=0.05)
    return ((y[..., 2] - z1) / z1)[..., None]


def _ego_step(R0: Tensor, p0: Tensor, R1: Tensor, p1: Tensor) -> Tensor:
    h0, h1 = heading(R0), heading(R1)
    dxy = _rot2(-h0, p1[..., :2] - p0[..., :2])
    eta = matrix_to_rot6d(_T(rotation_z(h1)) @ R1)
    dh = h1 - h0
    return torch.cat(
        [dxy, p1[..., 2:3], eta, torch.cos(dh)[..., None], torch.sin(dh)[..., None]], -1
    )


def well_formed_psi(psi: Tensor) -> Tensor:
    """Stage III's psi (..., 11) made reachable by GlobalToEgo: the heading change (cos, sin)
    scaled to unit length ((1, 0) where it is ~0) and eta projected onto a heading-free
    rotation. EgoToGlobal reads the heading change through atan2, so a trajectory network is
    free to output any length there (the trained stage III net outputs about 1.9); compared
    as is with the unit (cos, sin) of the solved roots, that length left a residual no pose
    can remove (about 2.3e8 of energy on a 600-frame person), which swamped the solver's
    relative stopping test and its Gauss-Newton model (docs/optimizer.md)."""
    cs = psi[..., 9:11]
    n = cs.norm(dim=-1, keepdim=True)
    unit = torch.tensor([1.0, 0.0], dtype=psi.dtype).expand_as(cs)
    cs = torch.where(n > 1e-9, cs / n.clamp(min=1e-9), unit)
    eta = matrix_to_rot6d(remove_heading(rot6d_to_matrix(psi[..., 3:9])))
    return torch.cat([psi[..., :3], eta, cs], -1)


def res_reg_ego(Rs: Tensor, ts: Tensor, psi: Tensor) -> Tensor:
    """(..., 11): GlobalToEgo of (root t-1, root t) minus stage III's psi_t.
    Slots: root t-1, root t."""
    return _ego_step(Rs[..., 0, :, :], ts[..., 0, :], Rs[..., 1, :, :], ts[..., 1, :]) - psi


def res_reg_ego_start(Rs: Tensor, ts: Tensor, psi: Tensor) -> Tensor:
    """(..., 7): absolute z and eta at a person's first frame (xy, heading free). Slot: root."""
    R = Rs[..., 0, :, :]
    eta = matrix_to_rot6d(_T(rotation_z(heading(R))) @ R)
    return torch.cat([ts[..., 0, 2:3] - psi[..., 2:3], eta - psi[..., 3:9]], -1)


def res_reg_global(Rs: Tensor, ts: Tensor, q0: Tensor, q1: Tensor, Q1: Tensor) -> Tensor:
    """(..., 9) ablation: world velocity xy, absolute z, absolute 6D rotation vs the aligned
    stage III trajectory (q0, q1 (..., 3) prior positions at t-1, t; Q1 (..., 3, 3) prior
    rotation at t). Slots: root t-1, root t."""
    v = (ts[..., 1, :] - ts[..., 0, :]) - (q1 - q0)
    rot = matrix_to_rot6d(Rs[..., 1, :, :]) - matrix_to_rot6d(Q1)
    return torch.cat([v[..., :2], ts[..., 1, 2:3] - q1[..., 2:3], rot], -1)


def res_reg_global_start(Rs: Tensor, ts: Tensor, q: Tensor, Q: Tensor) -> Tensor:
    """(..., 7) ablation at the first frame: z and absolute rotation. Slot: root."""
    rot = matrix_to_rot6d(Rs[..., 0, :, :]) - matrix_to_rot6d(Q)
    return torch.cat([ts[..., 0, 2:3] - q[..., 2:3], rot], -1)


def res_gauge(Rs: Tensor, ts: Tensor, q: Tensor, Q: Tensor) -> Tensor:
    """(..., 4): start xy and heading direction (cos, sin) vs the initial ones. Slot: root."""
    h, hq = heading(Rs[..., 0, :, :]), heading(Q)
    d = torch.stack([torch.cos(h) - torch.cos(hq), torch.sin(h) - torch.sin(hq)], -1)
    return torch.cat([ts[..., 0, :2] - q[..., :2], d], -1)


def res_cam_up(Rs: Tensor, ts: Tensor) -> Tensor:
    """(..., 3): C_y + Z; its squared norm is 2 (1 + <C_y, Z>). Slot: camera."""
    up = Rs[..., 0, :, 1]
    return up + torch.tensor([0.0, 0.0, 1.0], dtype=Rs.dtype)


def res_cam_acc(Rs: Tensor, ts: Tensor) -> Tensor:
    """(..., 9): second differences of 6D(R_world_cam) and the centre.
    Slots: camera t-2, t-1, t."""
    r = matrix_to_rot6d(Rs)
    acc_r = r[..., 2, :] - 2 * r[..., 1, :] + r[..., 0, :]
    return torch.cat([acc_r, ts[..., 2, :] - 2 * ts[..., 1, :] + ts[..., 0, :]], -1)


def res_cam_vel(Rs: Tensor, ts: Tensor) -> Tensor:
    """(..., 9): first differences of 6D(R_world_cam) and the centre. Slots: camera t-1, t."""
    r = matrix_to_rot6d(Rs)
    return torch.cat([r[..., 1, :] - r[..., 0, :], ts[..., 1, :] - ts[..., 0, :]], -1)


def res_vo(Rs: Tensor, ts: Tensor, D: Tensor) -> Tensor:
    """(..., 6): 6D of the relative camera rotation R_{t-1}^T R_t minus 6D of the measured one
    D (..., 3, 3) (R_{cam t-1 <- cam t}). Slots: camera t-1, camera t."""
    return matrix_to_rot6d(_T(Rs[..., 0, :, :]) @ Rs[..., 1, :, :]) - matrix_to_rot6d(D)


def res_cam_step(Rs: Tensor, ts: Tensor) -> Tensor:
    """(..., 3): camera centre step c_t - c_{t-1} (rotation-only camera prior).
    Slots: camera t-1, camera t."""
    return ts[..., 1, :] - ts[..., 0, :]


def res_anchor(Rs: Tensor, ts: Tensor, A: Tensor, a: Tensor) -> Tensor:
    """(..., 9): 6D and translation difference to a committed pose (A (..., 3, 3), a (..., 3)).
    Slot: the camera or a root."""
    rot = matrix_to_rot6d(Rs[..., 0, :, :]) - matrix_to_rot6d(A)
    return torch.cat([rot, ts[..., 0, :] - a], -1)


def res_pen(Rs: Tensor, ts: Tensor, sa: Tensor, sb: Tensor, radii: Tensor) -> Tensor:
    """(..., S*S): sphere overlaps between person a and b. sa, sb (..., S, 3) local centres,
    radii (..., S). Slots: root a, root b (same frame)."""
    ca = sa @ _T(Rs[..., 0, :, :]) + ts[..., 0, None, :]
    cb = sb @ _T(Rs[..., 1, :, :]) + ts[..., 1, None, :]
    d = torch.sqrt(((ca[..., :, None, :] - cb[..., None, :, :]) ** 2).sum(-1) + 1e-12)
    return torch.relu(radii[..., :, None] + radii[..., None, :] - d).flatten(-2)


# --------------------------------------------------------------------------------------------
# blocks


@dataclass
class Block:
    """All instances of one residual function.

    Attributes:
        term: which energy term it belongs to (one of TERMS).
        fn: the per-instance residual function.
        slot_cam: (m,) bool, slot k is a camera (else a root).
        slot_p: (n, m) person index of each slot (ignored for cameras).
        slot_t: (n, m) window frame index of each slot.
        data: per-instance data tensors, each (n, ...).
        scale: (n, r) per-residual weights (sqrt of the energy weight).
        robust_sigma: Geman-McClure scale, or None for plain least squares.
        var_ids: (n, m) variable index of each slot, -1 where frozen.
    """

    term: str
    fn: ResidualFn
    slot_cam: tuple[bool, ...]
    slot_p: Tensor
    slot_t: Tensor
    data: tuple[Tensor, ...]
    scale: Tensor
    robust_sigma: float | None
    var_ids: Tensor

    @property
    def n(self) -> int:
        return int(self.slot_t.shape[0])

    def gather(
        self, cam_R: Tensor, cam_t: Tensor, root_R: Tensor, root_p: Tensor
    ) -> tuple[Tensor, Tensor]:
        """Slot poses: Rs (n, m, 3, 3), ts (n, m, 3)."""
        Rs, ts = [], []
        for k, is_cam in enumerate(self.slot_cam):
            t = self.slot_t[:, k]
            if is_cam:
                Rs.append(cam_R[t])
                ts.append(cam_t[t])
            else:
                p = self.slot_p[:, k]
                Rs.append(root_R[p, t])
                ts.append(root_p[p, t])
        return torch.stack(Rs, 1), torch.stack(ts, 1)


def _robust_energy(raw: Tensor, scale: Tensor, sigma: float | None) -> Tensor:
    sq = raw * raw
    if sigma is not None:
        s2 = sigma * sigma
        sq = s2 * sq / (s2 + sq)
    return (scale * scale * sq).sum()


def block_residuals(b: Block, Rs: Tensor, ts: Tensor) -> Tensor:
    """Raw residuals (n, r) of a block at slot poses Rs (n, m, 3, 3), ts (n, m, 3)."""
    return b.fn(Rs, ts, *b.data)


def block_energy(b: Block, Rs: Tensor, ts: Tensor) -> Tensor:
    """Scalar energy of a block (robust kernel applied)."""
    if b.n == 0:
        return torch.zeros((), dtype=Rs.dtype)
    return _robust_energy(block_residuals(b, Rs, ts), b.scale, b.robust_sigma)


_FD_STEP = 1e-6
_FD_CACHE: dict[tuple[int, torch.dtype], tuple[Tensor, Tensor]] = {}


def _fd_perturbations(m: int, dtype: torch.dtype) -> tuple[Tensor, Tensor]:
    """dR (12m + 1, m, 3, 3), dT (12m + 1, m, 3): the unperturbed copy first, then per slot
    rotation +h e_x..e_z, -h e_x..e_z, translation +h, -h (h = _FD_STEP)."""
    key = (m, dtype)
    if key not in _FD_CACHE:
        aa = torch.cat([torch.eye(3), -torch.eye(3)]).to(dtype) * _FD_STEP
        E = axis_angle_to_matrix(aa)  # (6, 3, 3)
        D = 12 * m
        dR = torch.eye(3, dtype=dtype).repeat(D + 1, m, 1, 1)
        dT = torch.zeros(D + 1, m, 3, dtype=dtype)
        for k in range(m):
            base = 1 + 12 * k
            dR[base : base + 6, k] = E
            dT[base + 6 : base + 9, k] = torch.eye(3, dtype=dtype) * _FD_STEP
            dT[base + 9 : base + 12, k] = -torch.eye(3, dtype=dtype) * _FD_STEP
        _FD_CACHE[key] = (dR, dT)
    return _FD_CACHE[key]


def jac_2d(Rs: Tensor, ts: Tensor, pts: Tensor, kp: Tensor, intr: Tensor) -> tuple[Tensor, Tensor]:
    """Analytic residual (n, 2K) and Jacobian (n, 2K, 12) of :func:`res_2d`.

    With X_c = R_c^T (R_r q + p_r - t_c): dX_c/d(rot_c) = [X_c]x, dX_c/dt_c = -R_c^T,
    dX_c/d(rot_r) = -R_c^T R_r [q]x, dX_c/dp_r = R_c^T; then the pinhole derivative.
    """
    Rc, tc, Rr, pr = Rs[:, 0], ts[:, 0], Rs[:, 1], ts[:, 1]
    n, K = pts.shape[0], pts.shape[1]
    RcT = Rc.transpose(-1, -2)
    xw = pts @ Rr.transpose(-1, -2) + pr[:, None]
    xc = (xw - tc[:, None]) @ Rc  # (n, K, 3)
    zr = xc[..., 2]
    clamped = zr < 0.05
    z = zr.clamp(min=0.05)
    fx, fy, cx, cy = intr[:, 0, None], intr[:, 1, None], intr[:, 2, None], intr[:, 3, None]
    u = fx * xc[..., 0] / z + cx
    v = fy * xc[..., 1] / z + cy
    raw = (torch.stack([u, v], -1) - kp).reshape(n, 2 * K)
    zero = torch.zeros_like(z)
    inv_z = 1.0 / z
    dz_u = torch.where(clamped, zero, -fx * xc[..., 0] * inv_z * inv_z)
    dz_v = torch.where(clamped, zero, -fy * xc[..., 1] * inv_z * inv_z)
    dproj = torch.stack(
        [torch.stack([fx * inv_z, zero, dz_u], -1), torch.stack([zero, fy * inv_z, dz_v], -1)],
        -2,
    )  # (n, K, 2, 3)
    d_rot_c = _skew(xc)
    d_t_c = -RcT[:, None].expand(n, K, 3, 3)
    d_rot_r = -(RcT @ Rr)[:, None] @ _skew(pts)
    d_p_r = RcT[:, None].expand(n, K, 3, 3)
    dX = torch.cat([d_rot_c, d_t_c, d_rot_r, d_p_r], -1)  # (n, K, 3, 12)
    J = (dproj @ dX).reshape(n, 2 * K, 12)
    return raw, J


def jac_2d_centre(Rs: Tensor, ts: Tensor, pts: Tensor, kp: Tensor, intr: Tensor, wk: Tensor
                  ) -> tuple[Tensor, Tensor]:  # fmt: skip
    """Analytic residual (n, 2) and Jacobian (n, 2, 12) of :func:`res_2d_centre`."""
    raw, J = jac_2d(Rs, ts, pts, kp, intr)
    n, K = pts.shape[0], pts.shape[1]
    w = wk[:, :, None]
    return (w * raw.reshape(n, K, 2)).sum(1), (w[..., None] * J.reshape(n, K, 2, 12)).sum(1)


def jac_2d_size(Rs: Tensor, ts: Tensor, pts: Tensor, kp: Tensor, intr: Tensor, wk: Tensor
                ) -> tuple[Tensor, Tensor]:  # fmt: skip
    """Analytic residual (n, 1) and Jacobian (n, 1, 12) of :func:`res_2d_size`: with
    S = sum_k w_k |u_k - c|^2, dS = 2 sum_k w_k (u_k - c) . du_k (the centroid's own change
    drops out), and d (log S / 2) = dS / (2 S)."""
    raw, J = jac_2d(Rs, ts, pts, kp, intr)
    n, K = pts.shape[0], pts.shape[1]
    u = raw.reshape(n, K, 2) + kp
    w = wk[:, :, None]
    du = u - (w * u).sum(1, keepdim=True)
    dk = kp - (w * kp).sum(1, keepdim=True)
    Su = (w * du * du).sum((1, 2)).clamp(min=1e-12)
    Sk = (w * dk * dk).sum((1, 2)).clamp(min=1e-12)
    r = 0.5 * (torch.log(Su) - torch.log(Sk))
    g = (w * du).reshape(n, 1, 2 * K) / Su[:, None, None]
    return r[:, None], g @ J


def _skew(v: Tensor) -> Tensor:
    z = torch.zeros_like(v[..., 0])
    return torch.stack(
        [z, -v[..., 2], v[..., 1], v[..., 2], z, -v[..., 0], -v[..., 1], v[..., 0], z], -1
    ).reshape(*v.shape[:-1], 3, 3)


_E = torch.eye(3, dtype=torch.float64)
_SKEW_E0 = _skew(_E[0])
_SKEW_E1 = _skew(_E[1])


def _d6d(R: Tensor) -> Tensor:
    """(..., 6, 3): d 6D(R exp([d]x)) / d d at 0 (columns k: -R [e_k]x)."""
    return torch.cat([-R @ _SKEW_E0.to(R.dtype), -R @ _SKEW_E1.to(R.dtype)], -2)


def jac_traj(Rs: Tensor, ts: Tensor, hmr_R: Tensor, hmr_p: Tensor) -> tuple[Tensor, Tensor]:
    """Analytic residual (n, 9) and Jacobian (n, 9, 12) of :func:`res_traj`."""
    Rc, tc, Rr, pr = Rs[:, 0], ts[:, 0], Rs[:, 1], ts[:, 1]
    n = Rc.shape[0]
    RcT = Rc.transpose(-1, -2)
    M = RcT @ Rr
    y = _mv(RcT, pr - tc)
    raw = torch.cat([matrix_to_rot6d(M) - matrix_to_rot6d(hmr_R), y - hmr_p], -1)
    J = torch.zeros(n, 9, 12, dtype=Rs.dtype)
    J[:, 0:3, 0:3] = _skew(M[..., 0])
    J[:, 3:6, 0:3] = _skew(M[..., 1])
    J[:, 0:6, 6:9] = _d6d(M)
    J[:, 6:9, 0:3] = _skew(y)
    J[:, 6:9, 3:6] = -RcT
    J[:, 6:9, 9:12] = RcT
    return raw, J


def jac_depth(Rs: Tensor, ts: Tensor, hmr_p: Tensor) -> tuple[Tensor, Tensor]:
    """Analytic residual (n, 1) and Jacobian (n, 1, 12) of :func:`res_depth`."""
    Rc, tc, pr = Rs[:, 0], ts[:, 0], ts[:, 1]
    RcT = Rc.transpose(-1, -2)
    y = _mv(RcT, pr - tc)
    z1 = hmr_p[:, 2].clamp(min=0.05)
    raw = ((y[:, 2] - z1) / z1)[:, None]
    J = torch.zeros(Rc.shape[0], 1, 12, dtype=Rs.dtype)
    J[:, 0, 0:3] = _skew(y)[:, 2] / z1[:, None]
    J[:, 0, 3:6] = -RcT[:, 2] / z1[:, None]
    J[:, 0, 9:12] = RcT[:, 2] / z1[:, None]
    return raw, J


def jac_cam_up(Rs: Tensor, ts: Tensor) -> tuple[Tensor, Tensor]:
    """Analytic residual (n, 3) and Jacobian (n, 3, 6) of :func:`res_cam_up`."""
    R = Rs[:, 0]
    J = torch.zeros(R.shape[0], 3, 6, dtype=Rs.dtype)
    J[:, :, 0:3] = -R @ _SKEW_E1.to(R.dtype)
    return res_cam_up(Rs, ts), J


def _jac_cam_diff(Rs: Tensor, ts: Tensor, coef: tuple[float, ...]) -> tuple[Tensor, Tensor]:
    n, m = Rs.shape[0], len(coef)
    r6 = matrix_to_rot6d(Rs)  # (n, m, 6)
    c = torch.tensor(coef, dtype=Rs.dtype)
    raw = torch.cat([torch.einsum("k,nkd->nd", c, r6), torch.einsum("k,nkd->nd", c, ts)], -1)
    J = torch.zeros(n, 9, 6 * m, dtype=Rs.dtype)
    eye = torch.eye(3, dtype=Rs.dtype)
    for k, ck in enumerate(coef):
        J[:, 0:6, 6 * k : 6 * k + 3] = ck * _d6d(Rs[:, k])
        J[:, 6:9, 6 * k + 3 : 6 * k + 6] = ck * eye
    return raw, J


def jac_cam_acc(Rs: Tensor, ts: Tensor) -> tuple[Tensor, Tensor]:
    """Analytic residual (n, 9) and Jacobian (n, 9, 18) of :func:`res_cam_acc`."""
    return _jac_cam_diff(Rs, ts, (1.0, -2.0, 1.0))


def jac_cam_vel(Rs: Tensor, ts: Tensor) -> tuple[Tensor, Tensor]:
    """Analytic residual (n, 9) and Jacobian (n, 9, 12) of :func:`res_cam_vel`."""
    return _jac_cam_diff(Rs, ts, (-1.0, 1.0))


def jac_vo(Rs: Tensor, ts: Tensor, D: Tensor) -> tuple[Tensor, Tensor]:
    """Analytic residual (n, 6) and Jacobian (n, 6, 12) of :func:`res_vo`.

    With M = R_0^T R_1: d col_j(M) / d(rot_0) = [col_j(M)]x (as the camera slot of
    :func:`jac_traj`), d 6D(M) / d(rot_1) = :func:`_d6d` (M); translations do not enter."""
    R0, R1 = Rs[:, 0], Rs[:, 1]
    M = R0.transpose(-1, -2) @ R1
    J = torch.zeros(R0.shape[0], 6, 12, dtype=Rs.dtype)
    J[:, 0:3, 0:3] = _skew(M[..., 0])
    J[:, 3:6, 0:3] = _skew(M[..., 1])
    J[:, :, 6:9] = _d6d(M)
    return matrix_to_rot6d(M) - matrix_to_rot6d(D), J


def jac_cam_step(Rs: Tensor, ts: Tensor) -> tuple[Tensor, Tensor]:
    """Analytic residual (n, 3) and Jacobian (n, 3, 12) of :func:`res_cam_step`."""
    J = torch.zeros(Rs.shape[0], 3, 12, dtype=Rs.dtype)
    eye = torch.eye(3, dtype=Rs.dtype)
    J[:, :, 3:6] = -eye
    J[:, :, 9:12] = eye
    return res_cam_step(Rs, ts), J


_SKEW_E2 = _skew(_E[2])


def _heading_jac(R: Tensor) -> tuple[Tensor, Tensor]:
    """Heading (n,) of rotations R (n, 3, 3) (glamr_core.geometry.heading: atan2(R_12 - R_00,
    R_02 + R_10)) and its derivative (n, 3) w.r.t. the increment d of R exp([d]x)
    (d col_j(R) / d d = -R [e_j]x)."""
    a, b = R[:, 1, 2] - R[:, 0, 0], R[:, 0, 2] + R[:, 1, 0]
    d0, d2 = -R @ _SKEW_E0.to(R.dtype), -R @ _SKEW_E2.to(R.dtype)
    da, db = d2[:, 1] - d0[:, 0], d2[:, 0] + d0[:, 1]
    dh = (b[:, None] * da - a[:, None] * db) / (a * a + b * b)[:, None]
    return torch.atan2(a, b), dh


def jac_reg_ego(Rs: Tensor, ts: Tensor, psi: Tensor) -> tuple[Tensor, Tensor]:
    """Residual (n, 11) and analytic Jacobian (n, 11, 12) of :func:`res_reg_ego`.

    psi = (Rot(-h0) (p1 - p0)_xy, p1_z, 6D(Rz(h1)^T R1), cos(h1 - h0), sin(h1 - h0)): the
    heading derivatives from :func:`_heading_jac`; d(Rz(h)^T)/dh = [[-s, c, 0], [-c, -s, 0], 0].
    """
    R0, p0, R1, p1 = Rs[:, 0], ts[:, 0], Rs[:, 1], ts[:, 1]
    n = R0.shape[0]
    h0, dh0 = _heading_jac(R0)
    h1, dh1 = _heading_jac(R1)
    J = torch.zeros(n, 11, 12, dtype=Rs.dtype)
    c0, s0 = torch.cos(h0), torch.sin(h0)
    v = p1[:, :2] - p0[:, :2]
    out = torch.stack([c0 * v[:, 0] + s0 * v[:, 1], -s0 * v[:, 0] + c0 * v[:, 1]], -1)
    rot = torch.stack([torch.stack([c0, s0], -1), torch.stack([-s0, c0], -1)], -2)  # (n, 2, 2)
    J[:, 0:2, 0:3] = torch.stack([out[:, 1], -out[:, 0]], -1)[:, :, None] * dh0[:, None, :]
    J[:, 0:2, 3:5] = -rot
    J[:, 0:2, 9:11] = rot
    J[:, 2, 11] = 1.0
    c1, s1 = torch.cos(h1), torch.sin(h1)
    z = torch.zeros_like(c1)
    dRzT = torch.stack([torch.stack([-s1, c1, z], -1), torch.stack([-c1, -s1, z], -1),
                        torch.stack([z, z, z], -1)], -2)  # fmt: skip
    M = _T(rotation_z(h1)) @ R1
    dM = dRzT @ R1  # (n, 3, 3): d M / d h1
    J[:, 3:6, 6:9] = dM[:, :, 0, None] * dh1[:, None, :] - M @ _SKEW_E0.to(Rs.dtype)
    J[:, 6:9, 6:9] = dM[:, :, 1, None] * dh1[:, None, :] - M @ _SKEW_E1.to(Rs.dtype)
    sd, cd = torch.sin(h1 - h0), torch.cos(h1 - h0)
    J[:, 9, 0:3] = sd[:, None] * dh0
    J[:, 9, 6:9] = -sd[:, None] * dh1
    J[:, 10, 0:3] = -cd[:, None] * dh0
    J[:, 10, 6:9] = cd[:, None] * dh1
    return res_reg_ego(Rs, ts, psi), J


def jac_pen(Rs: Tensor, ts: Tensor, sa: Tensor, sb: Tensor, radii: Tensor
            ) -> tuple[Tensor, Tensor]:  # fmt: skip
    """Residual (n, S*S) and analytic Jacobian (n, S*S, 12) of :func:`res_pen`.

    r_ij = relu(rad_i + rad_j - |c_i - c_j|) with c_i = R_a s_i + t_a, c_j = R_b s_j + t_b; where
    active, with u = (c_i - c_j) / |c_i - c_j|: dr/d(rot_a) = (R_a^T u) x s_i, dr/dt_a = -u,
    dr/d(rot_b) = -(R_b^T u) x s_j, dr/dt_b = u (d c / d(rot) = -R [s]x)."""
    Ra, ta, Rb, tb = Rs[:, 0], ts[:, 0], Rs[:, 1], ts[:, 1]
    n, S = sa.shape[0], sa.shape[1]
    ca = sa @ _T(Ra) + ta[:, None, :]
    cb = sb @ _T(Rb) + tb[:, None, :]
    diff = ca[:, :, None, :] - cb[:, None, :, :]  # (n, S, S, 3)
    d = torch.sqrt((diff**2).sum(-1) + 1e-12)
    active = (radii[:, :, None] + radii[:, None, :] - d) > 0
    u = torch.where(active[..., None], diff / d[..., None], torch.zeros_like(diff))
    ua = u @ Ra[:, None]  # rows R_a^T u
    ub = u @ Rb[:, None]
    J = torch.cat(
        [torch.linalg.cross(ua, sa[:, :, None, :].expand_as(ua)), -u,
         -torch.linalg.cross(ub, sb[:, None, :, :].expand_as(ub)), u], -1,
    )  # fmt: skip
    return res_pen(Rs, ts, sa, sb, radii), J.reshape(n, S * S, 12)


def jac_anchor(Rs: Tensor, ts: Tensor, A: Tensor, a: Tensor) -> tuple[Tensor, Tensor]:
    """Analytic residual (n, 9) and Jacobian (n, 9, 6) of :func:`res_anchor`."""
    J = torch.zeros(Rs.shape[0], 9, 6, dtype=Rs.dtype)
    J[:, 0:6, 0:3] = _d6d(Rs[:, 0])
    J[:, 6:9, 3:6] = torch.eye(3, dtype=Rs.dtype)
    return res_anchor(Rs, ts, A, a), J


#: Residual functions with a hand-written Jacobian (same column order as the FD one); the
#: egocentric / global reg, gauge and penetration blocks use central differences.
ANALYTIC: dict[ResidualFn, Callable[..., tuple[Tensor, Tensor]]] = {
    res_2d: jac_2d,
    res_2d_centre: jac_2d_centre,
    res_2d_size: jac_2d_size,
    res_traj: jac_traj,
    res_depth: jac_depth,
    res_cam_up: jac_cam_up,
    res_cam_acc: jac_cam_acc,
    res_cam_vel: jac_cam_vel,
    res_anchor: jac_anchor,
    res_reg_ego: jac_reg_ego,
    res_pen: jac_pen,
    res_vo: jac_vo,
    res_cam_step: jac_cam_step,
}


def block_linearise(b: Block, Rs: Tensor, ts: Tensor, analytic: bool = True
                    ) -> tuple[Tensor, Tensor]:  # fmt: skip
    """IRLS-weighted residuals r (n, r) and Jacobians J (n, r, 6m) w.r.t. the slot increments
    (rotation (3) then translation (3) per slot: ``R exp([d]x)``, ``t + d``).

    E_2D has an analytic Jacobian (:func:`jac_2d`, used when ``analytic``); every other block
    uses the central difference with step 1e-6 (float64, error ~1e-10 relative), all 12m
    perturbed copies evaluated in one batched call of the residual function.
    """
    m = len(b.slot_cam)
    n = b.n
    jf = ANALYTIC.get(b.fn) if analytic else None
    if jf is not None:
        raw, jac = jf(Rs, ts, *b.data)
    else:
        dR, dT = _fd_perturbations(m, Rs.dtype)
        Rp = Rs[:, None] @ dR[None]  # (n, D+1, m, 3, 3)
        tp = ts[:, None] + dT[None]
        data = tuple(d[:, None] for d in b.data)
        out = b.fn(Rp, tp, *data)  # (n, D+1, r)
        raw = out[:, 0]
        f = out[:, 1:].reshape(n, m, 2, 2, 3, -1)  # (n, slot, rot/trans, +/-, axis, r)
        jac = (f[:, :, :, 0] - f[:, :, :, 1]) / (2 * _FD_STEP)  # (n, m, 2, 3, r)
        jac = jac.reshape(n, 6 * m, -1).transpose(1, 2)  # (n, r, 6m)
    w = b.scale
    if b.robust_sigma is not None:
        s2 = b.robust_sigma**2
        w = w * (s2 / (s2 + raw * raw))
    return w * raw, w[..., None] * jac


def retract(R: Tensor, t: Tensor, delta: Tensor) -> tuple[Tensor, Tensor]:
    """Apply increments delta (..., 6) = (rotation, translation): R exp([d]x), t + d."""
    return R @ axis_angle_to_matrix(delta[..., :3]), t + delta[..., 3:]


# --------------------------------------------------------------------------------------------
# building the blocks of a window


def assign_variables(w: Window) -> tuple[Tensor, Tensor, int]:
    """Frame-major variable ids: cam_id (Tw,), root_id (P, Tw) (-1 = frozen / absent), count."""
    P, T = w.num_people, w.num_frames
    free = torch.arange(T) >= w.n_fixed
    mask = torch.cat([free[:, None], (w.present & free[None]).T], 1)  # (T, 1 + P)
    ids = torch.cumsum(mask.reshape(-1).long(), 0).reshape(T, 1 + P) - 1
    ids = torch.where(mask, ids, torch.full_like(ids, -1))
    return ids[:, 0].clone(), ids[:, 1:].T.clone(), int(mask.sum())


def hidden_reg_scale(visible: Tensor, factor: float, ramp: float) -> Tensor:
    """(P, T) residual scale of E_reg (the square root of the energy multiplier): 1 at visible
    frames, ``sqrt(factor)`` at hidden ones, or with ``ramp`` > 0 the square root of
    ``factor + (1 - factor) exp(-d / ramp)`` for d frames to the nearest visible frame."""
    P, T = visible.shape
    if factor == 1.0:
        return torch.ones(P, T, dtype=torch.float64)
    if ramp <= 0:
        m = torch.full((P, T), factor, dtype=torch.float64)
    else:
        t = torch.arange(T, dtype=torch.float64).expand(P, T)
        big = torch.full_like(t, float("inf"))
        last = torch.cummax(torch.where(visible, t, -big), 1).values  # last visible <= t
        nxt = torch.flip(torch.cummin(torch.flip(torch.where(visible, t, big), [1]), 1).values,
                         [1])  # fmt: skip
        d = torch.minimum(t - last, nxt - t)  # inf where the person is never visible
        m = factor + (1.0 - factor) * torch.exp(-d / ramp)
    return torch.where(visible, torch.ones_like(m), m).sqrt()


AddBlock = Callable[..., None]
"""``add(term, fn, slot_cam, sp, st, data, scale, sigma=None)`` of :func:`build_blocks`."""
EvidenceTerm = Callable[[Window, list[tuple[int, CameraEvidence]], EnergyWeights, AddBlock, Tensor],
                        None]  # fmt: skip
"""Adds the residual blocks of one kind of camera evidence: (window, [(frame, item)], weights,
add, free (T,) bool)."""

EVIDENCE_TERMS: dict[type, EvidenceTerm] = {}
"""Energy term per camera evidence class (glamr_core.optimizer.evidence); :func:`evidence_term`
registers one."""


def evidence_term(kind: type[CameraEvidence]) -> Callable[[EvidenceTerm], EvidenceTerm]:
    """Decorator: register the energy term of camera evidence ``kind``."""

    def reg(fn: EvidenceTerm) -> EvidenceTerm:
        EVIDENCE_TERMS[kind] = fn
        return fn

    return reg


def _after_first(found: list[tuple[int, CameraEvidence]], free: Tensor
                 ) -> tuple[Tensor, list[CameraEvidence]]:  # fmt: skip
    """The items at free frames t >= 1 (relative items need frame t - 1 in the window)."""
    keep = [(t, e) for t, e in found if t >= 1 and bool(free[t])]
    return torch.tensor([t for t, _ in keep], dtype=torch.long), [e for _, e in keep]


@evidence_term(RelativeRotation)
def _relative_rotation_term(w: Window, found: list[tuple[int, CameraEvidence]],
                            cfg: EnergyWeights, add: AddBlock, free: Tensor) -> None:  # fmt: skip
    """E_vo: ``|6D(R_world_cam(t-1)^T R_world_cam(t)) - 6D(D_t)|^2``, Geman-McClure
    ``vo_sigma``; in a causal window, committed cameras keep their rotation (vo_hold_weight)."""
    if cfg.lambda_vo <= 0:
        return
    tvo, items = _after_first(found, free)
    if not items:
        return
    dt = w.cam_R.dtype
    D = torch.from_numpy(np.stack([np.asarray(e.rotation, np.float64)  # type: ignore[attr-defined]
                                   for e in items])).to(dt)  # fmt: skip
    zo = torch.zeros_like(tvo)
    add("vo", res_vo, (True, True), torch.stack([zo, zo], 1), torch.stack([tvo - 1, tvo], 1),
        (D,), torch.full((tvo.numel(), 6), math.sqrt(cfg.lambda_vo), dtype=dt),
        cfg.vo_sigma)  # fmt: skip
    if cfg.vo_hold_weight > 0:  # committed cameras inside a causal window keep their rotation
        th = torch.nonzero(w.anchored & free, as_tuple=True)[0]
        sh9 = torch.zeros(th.numel(), 9, dtype=dt)
        sh9[:, :6] = math.sqrt(cfg.vo_hold_weight)
        add("vo", res_anchor, (True,), torch.zeros_like(th)[:, None], th[:, None],
            (w.anchor_cam_R[th], w.anchor_cam_t[th]), sh9)  # fmt: skip


@evidence_term(CentreHold)
def _centre_hold_term(w: Window, found: list[tuple[int, CameraEvidence]], cfg: EnergyWeights,
                      add: AddBlock, free: Tensor) -> None:  # fmt: skip
    """``lambda_cam * cam_w_fixed_centre * weight * fps^2 |c_t - c_{t-1}|^2`` (counted in E_cam);
    in a causal window, a held committed camera keeps its centre (``vo_hold_weight``, as the
    committed rotations under E_vo: without it each solve may shift the whole held chain, and
    the committed stream jumps by that shift at every stride)."""
    if cfg.lambda_cam <= 0 or cfg.cam_w_fixed_centre <= 0:
        return
    tc, items = _after_first(found, free)
    if not items:
        return
    dt = w.cam_R.dtype
    wt = torch.tensor([e.weight for e in items], dtype=dt)  # type: ignore[attr-defined]
    sc = torch.sqrt(cfg.lambda_cam * cfg.cam_w_fixed_centre * wt) * cfg.fps_scale
    zc = torch.zeros_like(tc)
    add("cam", res_cam_step, (True, True), torch.stack([zc, zc], 1), torch.stack([tc - 1, tc], 1),
        (), sc[:, None].expand(tc.numel(), 3))  # fmt: skip
    if cfg.vo_hold_weight > 0:  # held committed cameras inside a causal window keep their centre
        held = torch.zeros(w.num_frames, dtype=torch.bool)
        held[tc] = True
        th = torch.nonzero(w.anchored & free & held, as_tuple=True)[0]
        sh9 = torch.zeros(th.numel(), 9, dtype=dt)
        sh9[:, 6:] = math.sqrt(cfg.vo_hold_weight)
        add("cam", res_anchor, (True,), torch.zeros_like(th)[:, None], th[:, None],
            (w.anchor_cam_R[th], w.anchor_cam_t[th]), sh9)  # fmt: skip


def _log_so3(R: Tensor) -> tuple[Tensor, Tensor]:
    """Rotation vector phi (..., 3) of R (..., 3, 3) (angle < pi) and its angle (...)."""
    c = ((R[..., 0, 0] + R[..., 1, 1] + R[..., 2, 2] - 1) / 2).clamp(-1.0, 1.0)
    th = torch.acos(c)
    v = torch.stack([R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0],
                     R[..., 1, 0] - R[..., 0, 1]], -1)  # fmt: skip
    small = th < 1e-6
    ths = torch.where(small, torch.ones_like(th), th)
    k = torch.where(small, 0.5 + th * th / 12, ths / (2 * torch.sin(ths)))
    return k[..., None] * v, th


def res_abs_pose(Rs: Tensor, ts: Tensor, A: Tensor, a: Tensor, L: Tensor) -> Tensor:
    """(..., 6): ``L e`` with ``e = (c - a, log(R A^T))`` (E_abs; A (..., 3, 3), a (..., 3) the
    TF camera pose, L (..., 6, 6) the square-root information of AbsolutePose). Slot: camera."""
    phi, _ = _log_so3(Rs[..., 0, :, :] @ _T(A))
    e = torch.cat([ts[..., 0, :] - a, phi], -1)
    return _mv(L, e)


def jac_abs_pose(Rs: Tensor, ts: Tensor, A: Tensor, a: Tensor, L: Tensor
                 ) -> tuple[Tensor, Tensor]:  # fmt: skip
    """Analytic residual (n, 6) and Jacobian (n, 6, 6) of :func:`res_abs_pose`. With X = R A^T,
    R exp([d]x) A^T = X exp([A d]x), so d log(X) / d d = Jr^-1(phi) A (Jr: the right Jacobian
    of SO(3)); the translation part is the identity."""
    phi, th = _log_so3(Rs[:, 0] @ _T(A))
    e = torch.cat([ts[:, 0] - a, phi], -1)
    K = _skew(phi)
    small = th < 1e-4
    ts_ = torch.where(small, torch.ones_like(th), th)
    b = torch.where(small, 1.0 / 12 + th * th / 720,
                    1 / ts_**2 - (1 + torch.cos(ts_)) / (2 * ts_ * torch.sin(ts_)))  # fmt: skip
    eye = torch.eye(3, dtype=Rs.dtype)
    Jr_inv = eye + 0.5 * K + b[:, None, None] * (K @ K)
    Je = torch.zeros(Rs.shape[0], 6, 6, dtype=Rs.dtype)
    Je[:, 0:3, 3:6] = eye
    Je[:, 3:6, 0:3] = Jr_inv @ A
    return _mv(L, e), L @ Je


ANALYTIC[res_abs_pose] = jac_abs_pose


@evidence_term(AbsolutePose)
def _absolute_pose_term(w: Window, found: list[tuple[int, CameraEvidence]], cfg: EnergyWeights,
                        add: AddBlock, free: Tensor) -> None:  # fmt: skip
    """E_abs: ``lambda_abs e^T Sigma^-1 e`` at each free frame with a TF camera pose."""
    if cfg.lambda_abs <= 0:
        return
    keep = [(t, e) for t, e in found if bool(free[t])]
    if not keep:
        return
    dt = w.cam_R.dtype
    tt = torch.tensor([t for t, _ in keep], dtype=torch.long)
    T = np.stack([np.asarray(e.T_fixed_camera, np.float64)  # type: ignore[attr-defined]
                  for _, e in keep])  # fmt: skip
    L = np.stack([e.sqrt_information() for _, e in keep])  # type: ignore[attr-defined]
    A = torch.from_numpy(T[:, :3, :3].copy()).to(dt)
    a = torch.from_numpy(T[:, :3, 3].copy()).to(dt)
    add("abs", res_abs_pose, (True,), torch.zeros_like(tt)[:, None], tt[:, None],
        (A, a, torch.from_numpy(L).to(dt)),
        torch.full((tt.numel(), 6), math.sqrt(cfg.lambda_abs), dtype=dt))  # fmt: skip


def build_blocks(
    w: Window, cfg: EnergyWeights, pen_gate_m: float = 1.5, anchor_weight: float = 0.0
) -> list[Block]:
    """All residual blocks of a window whose instances touch at least one free variable.

    ``anchor_weight`` > 0 adds the causal anchor prior on the window's committed frames."""
    cam_id, root_id, _ = assign_variables(w)
    P, T = w.num_people, w.num_frames
    dt = w.cam_R.dtype
    free_t = torch.arange(T) >= w.n_fixed
    blocks: list[Block] = []
    fps = cfg.fps_scale

    def add(
        term: str,
        fn: ResidualFn,
        slot_cam: tuple[bool, ...],
        sp: Tensor,
        st: Tensor,
        data: tuple[Tensor, ...],
        scale: Tensor,
        sigma: float | None = None,
    ) -> None:
        if st.shape[0] == 0:
            return
        ids = torch.stack(
            [
                cam_id[st[:, k]] if c else root_id[sp[:, k], st[:, k]]
                for k, c in enumerate(slot_cam)
            ],
            1,
        )
        keep = (ids >= 0).any(1)
        blocks.append(
            Block(
                term,
                fn,
                slot_cam,
                sp[keep],
                st[keep],
                tuple(d[keep] for d in data),
                scale[keep],
                sigma,
                ids[keep],
            )
        )

    # E_2D and E_traj: visible (person, free frame)
    pv, tv = torch.nonzero(w.visible & free_t[None], as_tuple=True)
    conf = w.conf[pv, tv]  # (n, K)
    if pv.numel() and cfg.lambda_2d > 0:
        scale = math.sqrt(cfg.lambda_2d) * conf.repeat_interleave(2, dim=1)
        add(
            "2d",
            res_2d,
            (True, False),
            torch.stack([pv, pv], 1),
            torch.stack([tv, tv], 1),
            (w.pts[pv, tv], w.kp[pv, tv], w.intr.expand(pv.numel(), 4)),
            scale,
            cfg.kp_sigma,
        )
    # E_2D's offset and size parts (extensions): per person-frame, keypoint weights summing to 1
    tot = conf.sum(1)
    for fn, lam, width, sigma, min_kp in (
        (res_2d_centre, cfg.lambda_2d_centre, 2, cfg.centre_sigma, 1),
        (res_2d_size, cfg.lambda_2d_size, 1, cfg.size_sigma, 3),
    ):
        ok = (conf > 0).sum(1) >= min_kp
        if lam <= 0 or not ok.any():
            continue
        pc, tc_ = pv[ok], tv[ok]
        add(
            "2d",
            fn,
            (True, False),
            torch.stack([pc, pc], 1),
            torch.stack([tc_, tc_], 1),
            (w.pts[pc, tc_], w.kp[pc, tc_], w.intr.expand(pc.numel(), 4),
             conf[ok] / tot[ok, None]),
            torch.full((pc.numel(), width), math.sqrt(lam), dtype=dt),
            sigma,
        )  # fmt: skip
    if pv.numel() and cfg.lambda_traj > 0:
        s = torch.tensor(
            [math.sqrt(cfg.lambda_traj * cfg.traj_w_rot)] * 6
            + [math.sqrt(cfg.lambda_traj * cfg.traj_w_trans)] * 3,
            dtype=dt,
        )
        add(
            "traj",
            res_traj,
            (True, False),
            torch.stack([pv, pv], 1),
            torch.stack([tv, tv], 1),
            (w.hmr_R[pv, tv], w.hmr_p[pv, tv]),
            s.expand(pv.numel(), 9),
            cfg.traj_sigma,
        )

    if pv.numel() and cfg.lambda_traj > 0 and cfg.traj_w_depth > 0:
        add(
            "traj",
            res_depth,
            (True, False),
            torch.stack([pv, pv], 1),
            torch.stack([tv, tv], 1),
            (w.hmr_p[pv, tv],),
            torch.full((pv.numel(), 1), math.sqrt(cfg.lambda_traj * cfg.traj_w_depth), dtype=dt),
            cfg.depth_sigma,
        )

    # E_reg
    wdx, wdy, wz, wdh, weta = (math.sqrt(cfg.lambda_reg * x) * fps for x in cfg.w_psi)
    prev_ok = torch.zeros_like(w.present)
    prev_ok[:, 1:] = w.present[:, 1:] & w.present[:, :-1] & ~w.is_start[:, 1:]
    pr, tr = torch.nonzero(prev_ok & free_t[None], as_tuple=True)
    ps, ts_ = torch.nonzero(w.is_start & w.present & free_t[None], as_tuple=True)
    if cfg.lambda_reg > 0:
        if cfg.trajectory_space == "egocentric":
            psi_hat = well_formed_psi(w.ego)
            s = torch.tensor([wdx, wdy, wz] + [weta] * 6 + [wdh] * 2, dtype=dt)
            s_hid = hidden_reg_scale(w.visible, cfg.reg_hidden_factor, cfg.reg_hidden_ramp)[
                pr, tr
            ].to(dt)
            s_reg = s.expand(pr.numel(), 11) * s_hid[:, None]
            if w.reg_scale is not None:  # the planar step (dx, dy, heading change) only
                s_reg[:, [0, 1, 9, 10]] *= w.reg_scale[pr, tr].to(dt)[:, None]
            add(
                "reg",
                res_reg_ego,
                (False, False),
                torch.stack([pr, pr], 1),
                torch.stack([tr - 1, tr], 1),
                (psi_hat[pr, tr],),
                s_reg,
            )
            s0 = torch.tensor([wz] + [weta] * 6, dtype=dt)
            add(
                "reg",
                res_reg_ego_start,
                (False,),
                ps[:, None],
                ts_[:, None],
                (psi_hat[ps, ts_],),
                s0.expand(ps.numel(), 7),
            )
        else:
            s = torch.tensor([wdx, wdy, wz] + [weta] * 6, dtype=dt)
            add(
                "reg",
                res_reg_global,
                (False, False),
                torch.stack([pr, pr], 1),
                torch.stack([tr - 1, tr], 1),
                (w.prior_p[pr, tr - 1], w.prior_p[pr, tr], w.prior_R[pr, tr]),
                s.expand(pr.numel(), 9),
            )
            s0 = torch.tensor([wz] + [weta] * 6, dtype=dt)
            add(
                "reg",
                res_reg_global_start,
                (False,),
                ps[:, None],
                ts_[:, None],
                (w.prior_p[ps, ts_], w.prior_R[ps, ts_]),
                s0.expand(ps.numel(), 7),
            )
    gs = w.gauge[ps]
    if gs.any() and cfg.gauge_weight > 0:
        pg, tg = ps[gs], ts_[gs]
        sg = torch.full((pg.numel(), 4), math.sqrt(cfg.gauge_weight), dtype=dt)
        add(
            "gauge",
            res_gauge,
            (False,),
            pg[:, None],
            tg[:, None],
            (w.prior_p[pg, tg], w.prior_R[pg, tg]),
            sg,
        )

    # E_cam
    tf = torch.nonzero(free_t, as_tuple=True)[0]
    z = torch.zeros_like(tf)
    if cfg.lambda_cam > 0 and cfg.cam_w_up > 0:
        su = torch.full((tf.numel(), 3), math.sqrt(cfg.lambda_cam * cfg.cam_w_up / 2.0), dtype=dt)
        add("cam", res_cam_up, (True,), z[:, None], tf[:, None], (), su)
    if cfg.lambda_cam > 0 and (cfg.cam_w_rot_acc > 0 or cfg.cam_w_trans_acc > 0):
        ta = tf[tf >= 2]
        sa = torch.tensor(
            [math.sqrt(cfg.lambda_cam * cfg.cam_w_rot_acc) * fps * fps] * 6
            + [math.sqrt(cfg.lambda_cam * cfg.cam_w_trans_acc) * fps * fps] * 3,
            dtype=dt,
        )
        za = torch.zeros_like(ta)
        nobody_a = ~w.visible.any(0)[ta - 1]
        one = torch.ones((), dtype=dt)
        gap = torch.where(nobody_a, one * math.sqrt(cfg.cam_gap_factor), one)
        add(
            "cam",
            res_cam_acc,
            (True, True, True),
            torch.stack([za, za, za], 1),
            torch.stack([ta - 2, ta - 1, ta], 1),
            (),
            sa.expand(ta.numel(), 9) * gap[:, None],
        )
    if cfg.lambda_cam > 0 and (cfg.cam_w_rot_vel > 0 or cfg.cam_w_trans_vel > 0):
        tv1 = tf[tf >= 1]
        sv = torch.tensor(
            [math.sqrt(cfg.lambda_cam * cfg.cam_w_rot_vel) * fps] * 6
            + [math.sqrt(cfg.lambda_cam * cfg.cam_w_trans_vel) * fps] * 3,
            dtype=dt,
        )
        zv = torch.zeros_like(tv1)
        add(
            "cam",
            res_cam_vel,
            (True, True),
            torch.stack([zv, zv], 1),
            torch.stack([tv1 - 1, tv1], 1),
            (),
            sv.expand(tv1.numel(), 9),
        )

    if cfg.lambda_cam > 0 and cfg.cam_w_hold > 0:
        nobody = ~w.visible.any(0)  # (T,)
        th = tf[(tf >= 1) & nobody[tf]]
        sh = torch.full((th.numel(), 9), math.sqrt(cfg.lambda_cam * cfg.cam_w_hold) * fps,
                        dtype=dt)  # fmt: skip
        zh = torch.zeros_like(th)
        add("cam", res_cam_vel, (True, True), torch.stack([zh, zh], 1),
            torch.stack([th - 1, th], 1), (), sh)  # fmt: skip

    # camera evidence (glamr_core.optimizer.evidence): each kind's registered term
    by_kind: dict[type, list[tuple[int, CameraEvidence]]] = {}
    for t, items in enumerate(w.camera_evidence):
        for e in items:
            by_kind.setdefault(type(e), []).append((t, e))
    for kind, found in by_kind.items():
        if kind not in EVIDENCE_TERMS:
            raise ConfigError(f"no energy term is registered for camera evidence {kind.__name__}")
        EVIDENCE_TERMS[kind](w, found, cfg, add, free_t)

    # E_pen: pairs present in the same free frame with pelvises closer than the gate
    if cfg.lambda_pen > 0 and P >= 2:
        ia, ib = torch.triu_indices(P, P, 1)
        both = w.present[ia] & w.present[ib] & free_t[None]  # (pairs, T)
        dist = (w.root_p[ia] - w.root_p[ib]).norm(dim=-1)
        q, tq = torch.nonzero(both & (dist < pen_gate_m), as_tuple=True)
        if q.numel():
            pa, pb = ia[q], ib[q]
            S = w.radii.numel()
            sp = torch.full((q.numel(), S * S), math.sqrt(cfg.lambda_pen), dtype=dt)
            add(
                "pen",
                res_pen,
                (False, False),
                torch.stack([pa, pb], 1),
                torch.stack([tq, tq], 1),
                (w.spheres[pa, tq], w.spheres[pb, tq], w.radii.expand(q.numel(), S)),
                sp,
            )
    # anchors: committed frames that are still inside the (causal) window
    if anchor_weight > 0:
        ta = torch.nonzero(w.anchored & free_t, as_tuple=True)[0]
        sa9 = math.sqrt(anchor_weight)
        za = torch.zeros_like(ta)
        add("anchor", res_anchor, (True,), za[:, None], ta[:, None],
            (w.anchor_cam_R[ta], w.anchor_cam_t[ta]),
            torch.full((ta.numel(), 9), sa9, dtype=dt))  # fmt: skip
        pa_, tpa = torch.nonzero(w.present & (w.anchored & free_t)[None], as_tuple=True)
        add("anchor", res_anchor, (False,), pa_[:, None], tpa[:, None],
            (w.anchor_root_R[pa_, tpa], w.anchor_root_p[pa_, tpa]),
            torch.full((pa_.numel(), 9), sa9, dtype=dt))  # fmt: skip
    return blocks


def window_energy(blocks: list[Block], w: Window, by_term: bool = True
                  ) -> tuple[float, dict[str, float]]:  # fmt: skip
    """Total energy of the window's current state and its split per term."""
    total = 0.0
    terms = dict.fromkeys(TERMS, 0.0)
    with torch.no_grad():
        for b in blocks:
            Rs, ts = b.gather(w.cam_R, w.cam_t, w.root_R, w.root_p)
            e = float(block_energy(b, Rs, ts))
            total += e
            terms[b.term] += e
    return total, (terms if by_term else {})
