"""Rotations, rigid transforms, heading and the egocentric trajectory: the one geometry module.

Conventions (the same as glamr_core.types; every other module follows them):

- Rotation matrices act on column vectors: ``p_a = R_a_b @ p_b``. ``T_a_b`` (4, 4) maps points
  in frame b into frame a: ``p_a = R_a_b @ p_b + t_a_b``; ``compose(T_a_b, T_b_c) = T_a_c``.
- Axis-angle: (..., 3), the rotation axis times the angle in radians (right-hand rule).
- Quaternions: (..., 4) in ROS order (x, y, z, w). Functions returning quaternions return unit
  quaternions with w >= 0.
- 6D: (..., 6) the first two columns of the rotation matrix, column-major
  ``[r00, r10, r20, r01, r11, r21]`` (Zhou et al. 2019); back to a matrix by Gram-Schmidt.
- World frame: z up, metres. Camera frame: OpenCV optical (x right, y down, z forward);
  :func:`project_points` maps camera-frame points to pixels.
- SMPL canonical body frame: SMPL's native frame is y up, x = the body's left, z = the body's
  forward. A body's world orientation ``R`` (the SMPL root rotation in the z-up world) therefore
  has up axis ``R[:, 1]``, left axis ``R[:, 0]`` and forward axis ``R[:, 2]``; a person standing
  upright has ``R @ [0, 1, 0] ~ [0, 0, 1]``.
- Heading: the twist about world z of the body after the swing that aligns its up axis
  ``R[:, 1]`` with world z (swing-twist decomposition), i.e. the yaw of the forward axis once the
  body is stood upright. Not an Euler yaw. **Heading 0 = facing world +x**; heading pi/2 =
  facing world +y (counter-clockwise seen from above). :data:`SMPL_CANONICAL_ROT` is the
  orientation of an upright body with heading 0 (forward = +x, left = +y, up = +z), and
  ``R = heading_matrix(heading(R)) @ swing`` with ``swing`` a rotation whose heading is 0.
  Closed form: with ``Q = R @ SMPL_CANONICAL_ROT.T = [forward, left, up]`` (columns),
  ``heading = atan2(Q10 - Q01, Q00 + Q11)``; undefined only for a body exactly upside down.
- Egocentric trajectory psi (T, 11), DESIGN.md, root = pelvis joint position p_t, root
  rotation R_t, heading h_t:
  ``psi_t = [dx, dy, z, eta (6), cos dh, sin dh]`` where
  ``(dx, dy) = Rz(h_{t-1})^T (p_t - p_{t-1})_xy`` (t = 0: the absolute ``(x_0, y_0)``),
  ``z = p_t,z`` (absolute root height), ``eta = 6D(Rz(h_t)^T R_t)``, and
  ``dh = h_t - h_{t-1}`` (t = 0: the absolute heading ``h_0``). :func:`ego_to_global`
  integrates headings and steps. Column indices: :data:`EGO_DXY`, :data:`EGO_Z`,
  :data:`EGO_ETA`, :data:`EGO_DHEADING`.

Every public function accepts a numpy array or a torch tensor and returns the same kind:
numpy inputs are computed in float64 and returned as float64 arrays; torch inputs keep their
dtype and device and are differentiable, batched over any leading dimensions. Gradients are
finite everywhere except where the quantity itself is undefined (heading of an upside-down
body; 6D with collinear columns). Near angle pi the axis-angle of a rotation flips sign
(both are the same rotation); that discontinuity is inherent, its gradients are finite.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TypeVar

import numpy as np
import numpy.typing as npt
import torch
from torch import Tensor

from glamr_core.errors import InputDataError

ArrayT = TypeVar("ArrayT", np.ndarray, Tensor)  # type: ignore[type-arg]

#: Orientation (3, 3) of an upright SMPL body facing world +x (heading 0) in the z-up world:
#: columns = where SMPL's x (left), y (up), z (forward) axes point: +y, +z, +x.
SMPL_CANONICAL_ROT: np.ndarray = np.array(  # type: ignore[type-arg]
    [[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]
)

EGO_DIM = 11
EGO_DXY = slice(0, 2)
EGO_Z = 2
EGO_ETA = slice(3, 9)
EGO_DHEADING = slice(9, 11)

_SMALL = 1e-6  # |angle|^2 below which Taylor series replace sin(x)/x and friends


# --------------------------------------------------------------------------------------------
# numpy / torch dispatch


def _to_tensor(x: np.ndarray | Tensor) -> Tensor:  # type: ignore[type-arg]
    if isinstance(x, Tensor):
        return x
    a = np.asarray(x, dtype=np.float64)
    return torch.from_numpy(a if a.flags.writeable else a.copy())


def _back(out: Tensor, like: ArrayT) -> ArrayT:
    if isinstance(like, Tensor):
        return out
    arr: ArrayT = out.detach().cpu().numpy()
    return arr


def _apply1(fn: Callable[[Tensor], Tensor], x: ArrayT) -> ArrayT:
    return _back(fn(_to_tensor(x)), x)


def _apply2(fn: Callable[[Tensor, Tensor], Tensor], x: ArrayT, y: ArrayT) -> ArrayT:
    tx, ty = _to_tensor(x), _to_tensor(y)
    if isinstance(x, Tensor) != isinstance(y, Tensor):
        raise InputDataError("mix of numpy and torch inputs: pass both as numpy or both as torch")
    if tx.dtype != ty.dtype:
        ty = ty.to(tx.dtype)
    return _back(fn(tx, ty), x)


def batch_shape(*shapes: tuple[int, ...] | torch.Size) -> tuple[int, ...]:
    """The broadcast of batch shapes. ``torch.broadcast_shapes`` gives the same, but its first
    call imports torch.fx's symbolic shapes and sympy (about 0.3 s of CPU, 480 modules), which
    landed in the first stage IV window of every run."""
    return tuple(np.broadcast_shapes(*(tuple(s) for s in shapes)))


def _check_last(x: Tensor | npt.NDArray[np.float64], shape: tuple[int, ...], name: str
                ) -> None:  # fmt: skip
    if tuple(x.shape[x.ndim - len(shape) :]) != shape or x.ndim < len(shape):
        want = "(..., " + ", ".join(str(s) for s in shape) + ")"
        raise InputDataError(f"{name} must have shape {want}, got {tuple(x.shape)}")


def _safe_sqrt(x: Tensor) -> Tensor:
    """sqrt with a zero (not infinite) gradient at 0."""
    positive = x > 0
    return torch.where(positive, torch.sqrt(torch.where(positive, x, torch.ones_like(x))), 0.0 * x)


def _safe_norm(v: Tensor) -> Tensor:
    """Euclidean norm over the last axis with a finite gradient at 0. (..., n) -> (...,)."""
    return _safe_sqrt((v * v).sum(-1))


def _normalize(v: Tensor, eps: float = 1e-12) -> Tensor:
    return v / torch.sqrt((v * v).sum(-1, keepdim=True).clamp_min(eps))


# --------------------------------------------------------------------------------------------
# torch kernels (private); the public API below wraps them for numpy and torch


def _skew(v: Tensor) -> Tensor:
    x, y, z = v.unbind(-1)
    o = torch.zeros_like(x)
    return torch.stack([o, -z, y, z, o, -x, -y, x, o], -1).reshape(*v.shape[:-1], 3, 3)


def _aa_to_mat(aa: Tensor) -> Tensor:
    _check_last(aa, (3,), "axis-angle")
    th2 = (aa * aa).sum(-1)
    small = th2 < _SMALL
    th2_safe = torch.where(small, torch.ones_like(th2), th2)
    th = torch.sqrt(th2_safe)
    a = torch.where(small, 1.0 - th2 / 6.0 + th2 * th2 / 120.0, torch.sin(th) / th)
    b = torch.where(small, 0.5 - th2 / 24.0 + th2 * th2 / 720.0, (1.0 - torch.cos(th)) / th2_safe)
    k = _skew(aa)
    eye = torch.eye(3, dtype=aa.dtype, device=aa.device).expand_as(k)
    return eye + a[..., None, None] * k + b[..., None, None] * (k @ k)


def _quat_to_mat(q: Tensor) -> Tensor:
    _check_last(q, (4,), "quaternion")
    x, y, z, w = q.unbind(-1)
    s = 2.0 / (q * q).sum(-1)
    m = torch.stack(
        [
            1 - s * (y * y + z * z), s * (x * y - z * w), s * (x * z + y * w),
            s * (x * y + z * w), 1 - s * (x * x + z * z), s * (y * z - x * w),
            s * (x * z - y * w), s * (y * z + x * w), 1 - s * (x * x + y * y),
        ],
        -1,
    )  # fmt: skip
    return m.reshape(*q.shape[:-1], 3, 3)


def _mat_to_quat(m: Tensor) -> Tensor:
    """Shepperd's method, branch chosen per element by the largest candidate (as PyTorch3D)."""
    _check_last(m, (3, 3), "rotation matrix")
    m00, m01, m02 = m[..., 0, 0], m[..., 0, 1], m[..., 0, 2]
    m10, m11, m12 = m[..., 1, 0], m[..., 1, 1], m[..., 1, 2]
    m20, m21, m22 = m[..., 2, 0], m[..., 2, 1], m[..., 2, 2]
    q_abs = _safe_sqrt(
        torch.stack(
            [
                1.0 + m00 + m11 + m22,  # 4 w^2
                1.0 + m00 - m11 - m22,  # 4 x^2
                1.0 - m00 + m11 - m22,  # 4 y^2
                1.0 - m00 - m11 + m22,  # 4 z^2
            ],
            -1,
        )
    )
    # rows: candidate (w, x, y, z) * 2 * q_abs[i]
    cand = torch.stack(
        [
            torch.stack([q_abs[..., 0] ** 2, m21 - m12, m02 - m20, m10 - m01], -1),
            torch.stack([m21 - m12, q_abs[..., 1] ** 2, m10 + m01, m02 + m20], -1),
            torch.stack([m02 - m20, m10 + m01, q_abs[..., 2] ** 2, m12 + m21], -1),
            torch.stack([m10 - m01, m20 + m02, m21 + m12, q_abs[..., 3] ** 2], -1),
        ],
        -2,
    )
    cand = cand / (2.0 * q_abs[..., None].clamp_min(0.1))
    best = q_abs.argmax(-1)
    wxyz = torch.gather(cand, -2, best[..., None, None].expand(*best.shape, 1, 4)).squeeze(-2)
    wxyz = torch.where(wxyz[..., :1] < 0, -wxyz, wxyz)
    wxyz = _normalize(wxyz)
    return torch.cat([wxyz[..., 1:], wxyz[..., :1]], -1)


def _aa_to_quat(aa: Tensor) -> Tensor:
    _check_last(aa, (3,), "axis-angle")
    th2 = (aa * aa).sum(-1)
    small = th2 < _SMALL
    th = torch.sqrt(torch.where(small, torch.ones_like(th2), th2))
    half = torch.where(small, 0.5 - th2 / 48.0 + th2 * th2 / 3840.0, torch.sin(th / 2) / th)
    w = torch.where(small, 1.0 - th2 / 8.0 + th2 * th2 / 384.0, torch.cos(th / 2))
    q = torch.cat([aa * half[..., None], w[..., None]], -1)
    return torch.where(q[..., 3:] < 0, -q, q)


def _quat_to_aa(q: Tensor) -> Tensor:
    _check_last(q, (4,), "quaternion")
    q = _normalize(q)
    q = torch.where(q[..., 3:] < 0, -q, q)
    v, w = q[..., :3], q[..., 3]
    s2 = (v * v).sum(-1)
    small = s2 < _SMALL
    s = torch.sqrt(torch.where(small, torch.ones_like(s2), s2))
    # angle = 2 atan2(|v|, w); factor = angle / |v|; near |v| = 0 (w ~ 1): 2/w - 2 s^2 / (3 w^3)
    w_safe = torch.where(small, w, torch.ones_like(w))
    factor = torch.where(
        small, 2.0 / w_safe - 2.0 * s2 / (3.0 * w_safe**3), 2.0 * torch.atan2(s, w) / s
    )
    return v * factor[..., None]


def _mat_to_6d(m: Tensor) -> Tensor:
    _check_last(m, (3, 3), "rotation matrix")
    return torch.cat([m[..., :, 0], m[..., :, 1]], -1)


def _6d_to_mat(d6: Tensor) -> Tensor:
    _check_last(d6, (6,), "6D rotation")
    a1, a2 = d6[..., :3], d6[..., 3:]
    b1 = _normalize(a1)
    b2 = _normalize(a2 - (b1 * a2).sum(-1, keepdim=True) * b1)
    b3 = torch.linalg.cross(b1, b2)
    return torch.stack([b1, b2, b3], -1)


def _rz(h: Tensor) -> Tensor:
    c, s = torch.cos(h), torch.sin(h)
    o, one = torch.zeros_like(h), torch.ones_like(h)
    return torch.stack([c, -s, o, s, c, o, o, o, one], -1).reshape(*h.shape, 3, 3)


def _heading(m: Tensor) -> Tensor:
    _check_last(m, (3, 3), "rotation matrix")
    fwd, left = m[..., :, 2], m[..., :, 0]
    return torch.atan2(fwd[..., 1] - left[..., 0], fwd[..., 0] + left[..., 1])


def _wrap(a: Tensor) -> Tensor:
    return torch.atan2(torch.sin(a), torch.cos(a))


def _rot2(h: Tensor, v: Tensor) -> Tensor:
    """Rotate 2D vectors v (..., 2) by angles h (...,)."""
    c, s = torch.cos(h), torch.sin(h)
    return torch.stack([c * v[..., 0] - s * v[..., 1], s * v[..., 0] + c * v[..., 1]], -1)


def _global_to_ego(pos: Tensor, rot: Tensor) -> Tensor:
    _check_last(pos, (3,), "root_position")
    _check_last(rot, (3, 3), "root_rotmat")
    if pos.ndim < 2 or pos.shape[-2] == 0 or rot.shape[:-2] != pos.shape[:-1]:
        raise InputDataError(
            f"root_position (..., T, 3) and root_rotmat (..., T, 3, 3) must share (..., T) "
            f"with T >= 1, got {tuple(pos.shape)} and {tuple(rot.shape)}"
        )
    h = _heading(rot)  # (..., T)
    step = pos[..., 1:, :2] - pos[..., :-1, :2]
    dxy = torch.cat([pos[..., :1, :2], _rot2(-h[..., :-1], step)], -2)
    eta = _mat_to_6d(_rz(h).transpose(-1, -2) @ rot)
    dh = torch.cat([h[..., :1], _wrap(h[..., 1:] - h[..., :-1])], -1)
    return torch.cat(
        [dxy, pos[..., 2:3], eta, torch.cos(dh)[..., None], torch.sin(dh)[..., None]], -1
    )


def _ego_to_global(psi: Tensor) -> tuple[Tensor, Tensor]:
    _check_last(psi, (EGO_DIM,), "ego trajectory")
    if psi.ndim < 2 or psi.shape[-2] == 0:
        raise InputDataError(
            f"ego trajectory must have shape (..., T, 11), T >= 1, got {tuple(psi.shape)}"
        )
    dh = torch.atan2(psi[..., 10], psi[..., 9])
    h = torch.cumsum(dh, -1)  # (..., T)
    d = psi[..., :2]
    steps = torch.cat([d[..., :1, :], _rot2(h[..., :-1], d[..., 1:, :])], -2)
    xy = torch.cumsum(steps, -2)
    pos = torch.cat([xy, psi[..., 2:3]], -1)
    rot = _rz(h) @ _6d_to_mat(psi[..., 3:9])
    return pos, rot


def _project_so3(m: Tensor) -> Tensor:
    _check_last(m, (3, 3), "matrix")
    u, _s, vh = torch.linalg.svd(m)
    det: Tensor = torch.linalg.det(u @ vh)
    ones = torch.ones_like(det)
    d = torch.stack([ones, ones, torch.sign(det) + (det == 0).to(det.dtype)], -1)
    out: Tensor = u @ (d[..., :, None] * vh)
    return out


def _make_T(r: Tensor, t: Tensor) -> Tensor:
    _check_last(r, (3, 3), "rotation")
    _check_last(t, (3,), "translation")
    batch = batch_shape(r.shape[:-2], t.shape[:-1])
    top = torch.cat([r.expand(*batch, 3, 3), t.expand(*batch, 3)[..., None]], -1)
    bottom = torch.zeros(*batch, 1, 4, dtype=r.dtype, device=r.device)
    bottom[..., 0, 3] = 1.0
    return torch.cat([top, bottom], -2)


def _invert_T(T: Tensor) -> Tensor:
    _check_last(T, (4, 4), "transform")
    rt = T[..., :3, :3].transpose(-1, -2)
    return _make_T(rt, -(rt @ T[..., :3, 3:4])[..., 0])


def _apply_T(T: Tensor, p: Tensor) -> Tensor:
    _check_last(T, (4, 4), "transform")
    _check_last(p, (3,), "points")
    return (T[..., :3, :3] @ p[..., None])[..., 0] + T[..., :3, 3]


def _project(p: Tensor, k: Tensor) -> Tensor:
    _check_last(p, (3,), "points")
    _check_last(k, (3, 3), "K")
    z = p[..., 2:3]
    z = torch.where(z.abs() < 1e-6, torch.full_like(z, 1e-6), z)
    uv1 = (k @ (p / z)[..., None])[..., 0]
    return uv1[..., :2]


# --------------------------------------------------------------------------------------------
# public API: rotations


def axis_angle_to_matrix(aa: ArrayT) -> ArrayT:
    """Rodrigues. aa (..., 3) radians -> R (..., 3, 3)."""
    return _apply1(_aa_to_mat, aa)


def matrix_to_axis_angle(m: ArrayT) -> ArrayT:
    """R (..., 3, 3) -> axis-angle (..., 3) with angle in [0, pi]."""
    return _apply1(lambda x: _quat_to_aa(_mat_to_quat(x)), m)


def quaternion_to_matrix(q: ArrayT) -> ArrayT:
    """q (..., 4) (x, y, z, w), any non-zero norm -> R (..., 3, 3)."""
    return _apply1(_quat_to_mat, q)


def matrix_to_quaternion(m: ArrayT) -> ArrayT:
    """R (..., 3, 3) -> unit q (..., 4) (x, y, z, w), w >= 0."""
    return _apply1(_mat_to_quat, m)


def axis_angle_to_quaternion(aa: ArrayT) -> ArrayT:
    """aa (..., 3) -> unit q (..., 4) (x, y, z, w), w >= 0."""
    return _apply1(_aa_to_quat, aa)


def quaternion_to_axis_angle(q: ArrayT) -> ArrayT:
    """q (..., 4) (x, y, z, w) -> aa (..., 3), angle in [0, pi]."""
    return _apply1(_quat_to_aa, q)


def matrix_to_rot6d(m: ArrayT) -> ArrayT:
    """R (..., 3, 3) -> 6D (..., 6) = [r00, r10, r20, r01, r11, r21]."""
    return _apply1(_mat_to_6d, m)


def rot6d_to_matrix(d6: ArrayT) -> ArrayT:
    """6D (..., 6) (any two non-collinear vectors) -> R (..., 3, 3) by Gram-Schmidt."""
    return _apply1(_6d_to_mat, d6)


def axis_angle_to_rot6d(aa: ArrayT) -> ArrayT:
    """aa (..., 3) -> 6D (..., 6)."""
    return _apply1(lambda x: _mat_to_6d(_aa_to_mat(x)), aa)


def rot6d_to_axis_angle(d6: ArrayT) -> ArrayT:
    """6D (..., 6) -> aa (..., 3)."""
    return _apply1(lambda x: _quat_to_aa(_mat_to_quat(_6d_to_mat(x))), d6)


def quaternion_multiply(q1: ArrayT, q2: ArrayT) -> ArrayT:
    """Hamilton product q1 * q2 (..., 4), (x, y, z, w); as matrices R(q1) @ R(q2)."""

    def fn(a: Tensor, b: Tensor) -> Tensor:
        _check_last(a, (4,), "quaternion")
        _check_last(b, (4,), "quaternion")
        x1, y1, z1, w1 = a.unbind(-1)
        x2, y2, z2, w2 = b.unbind(-1)
        return torch.stack(
            [
                w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
                w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
                w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
            ],
            -1,
        )

    return _apply2(fn, q1, q2)


def rotation_angle(m: ArrayT) -> ArrayT:
    """Geodesic angle in [0, pi] of R (..., 3, 3) -> (...,); finite gradient at 0 and pi."""

    def fn(x: Tensor) -> Tensor:
        q = _mat_to_quat(x)
        return 2.0 * torch.atan2(_safe_norm(q[..., :3]), q[..., 3].abs())

    return _apply1(fn, m)


def relative_angle(m1: ArrayT, m2: ArrayT) -> ArrayT:
    """Geodesic angle (...,) between R1 (..., 3, 3) and R2 (..., 3, 3), radians."""
    return rotation_angle(_apply2(lambda a, b: a.transpose(-1, -2) @ b, m1, m2))


def project_to_so3(m: ArrayT) -> ArrayT:
    """Nearest rotation (Frobenius) to any (..., 3, 3) by SVD, det = +1.

    Torch gradients through the SVD are undefined when singular values repeat (e.g. exactly
    at a rotation); use :func:`rot6d_to_matrix` inside losses instead.
    """
    if isinstance(m, Tensor):
        return _project_so3(m)
    a = np.asarray(m, dtype=np.float64)  # numpy in, numpy out: LAPACK's SVD without torch
    _check_last(a, (3, 3), "matrix")
    u, _s, vh = np.linalg.svd(a)
    det = np.linalg.det(u @ vh)
    d = np.stack([np.ones_like(det), np.ones_like(det), np.sign(det) + (det == 0)], -1)
    out: ArrayT = u @ (d[..., :, None] * vh)
    return out


def rotation_z(h: ArrayT) -> ArrayT:
    """Rotation about world z by h (...,) radians -> (..., 3, 3)."""
    return _apply1(_rz, h)


# --------------------------------------------------------------------------------------------
# public API: SE(3) and projection


def make_transform(r: ArrayT, t: ArrayT) -> ArrayT:
    """R (..., 3, 3), t (..., 3) -> T (..., 4, 4) (leading dims broadcast)."""
    return _apply2(_make_T, r, t)


def compose(T_a_b: ArrayT, T_b_c: ArrayT) -> ArrayT:
    """T_a_b (..., 4, 4) @ T_b_c (..., 4, 4) -> T_a_c."""
    return _apply2(lambda a, b: a @ b, T_a_b, T_b_c)


def invert_transform(T_a_b: ArrayT) -> ArrayT:
    """T_a_b (..., 4, 4) -> T_b_a, using R^T (exact for rigid transforms)."""
    return _apply1(_invert_T, T_a_b)


def transform_points(T_a_b: ArrayT, p_b: ArrayT) -> ArrayT:
    """Points p_b (..., 3) in frame b -> p_a (..., 3); T_a_b (..., 4, 4) broadcasts.

    For N points under one transform pass T (..., 1, 4, 4) and p (..., N, 3).
    """
    return _apply2(_apply_T, T_a_b, p_b)


def project_to_se3(T: ArrayT) -> ArrayT:
    """Any (..., 4, 4) (e.g. a mean of transforms) -> the nearest rigid transform.

    The rotation block is projected onto SO(3) by SVD, the translation kept, the last row set
    to (0, 0, 0, 1).
    """
    return _apply1(lambda x: _make_T(_project_so3(x[..., :3, :3]), x[..., :3, 3]), T)


def project_points(p_cam: ArrayT, K: ArrayT) -> ArrayT:
    """Pinhole projection of camera-frame points (OpenCV optical).

    p_cam (..., 3) metres, K (..., 3, 3) broadcastable -> pixels (..., 2). Depths below 1e-6
    are clamped to 1e-6 (points behind the camera project mirrored; check z yourself).
    """
    return _apply2(_project, p_cam, K)


# --------------------------------------------------------------------------------------------
# public API: heading and the egocentric trajectory


def heading(m: ArrayT) -> ArrayT:
    """Heading (...,) radians in (-pi, pi] of SMPL root rotations R (..., 3, 3), world z-up.

    The twist about world z after the swing that stands the body upright (see module doc);
    0 = facing +x, pi/2 = facing +y.
    """
    return _apply1(_heading, m)


def heading_matrix(m: ArrayT) -> ArrayT:
    """Rz(heading(R)) (..., 3, 3) for R (..., 3, 3)."""
    return _apply1(lambda x: _rz(_heading(x)), m)


def remove_heading(m: ArrayT) -> ArrayT:
    """Rz(heading(R))^T @ R (..., 3, 3): the same body turned to face +x (heading 0)."""
    return _apply1(lambda x: _rz(_heading(x)).transpose(-1, -2) @ x, m)


def global_to_ego(root_position: ArrayT, root_rotmat: ArrayT) -> ArrayT:
    """GlobalToEgo. root_position (..., T, 3) pelvis, world; root_rotmat (..., T, 3, 3)
    SMPL root rotation, world -> psi (..., T, 11) as in the module doc."""
    return _apply2(_global_to_ego, root_position, root_rotmat)


def ego_to_global(psi: ArrayT) -> tuple[ArrayT, ArrayT]:
    """EgoToGlobal. psi (..., T, 11) -> (root_position (..., T, 3), root_rotmat (..., T, 3, 3)).

    Integrates headings (atan2 of the (cos, sin) pair, so it needs not be normalised) and
    steps; eta goes through Gram-Schmidt. Exact inverse of :func:`global_to_ego` on its outputs.
    """
    pos, rot = _ego_to_global(_to_tensor(psi))
    return _back(pos, psi), _back(rot, psi)


def ego_to_global_step(
    prev_position: npt.NDArray[np.float64],
    prev_heading: npt.NDArray[np.float64],
    psi: npt.NDArray[np.float64],
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """One EgoToGlobal step in numpy for a few streams at once (streaming, per frame):
    prev_position (B, 3) and prev_heading (B,) of the root at t-1, psi (B, 11) of frame t ->
    (root_position (B, 3), root_rotmat (B, 3, 3)) at t. Equal to frame 1 of
    :func:`ego_to_global` of the 2-frame psi [(prev xy, ., ., ., ., ., ., cos h, sin h), psi]
    to float rounding, without the torch round trip (microseconds instead of ~0.2 ms)."""
    ph = np.asarray(prev_heading, dtype=np.float64)
    p = np.asarray(psi, dtype=np.float64)
    h0 = np.arctan2(np.sin(ph), np.cos(ph))
    h = h0 + np.arctan2(p[:, 10], p[:, 9])
    c0, s0 = np.cos(h0), np.sin(h0)
    xy = np.asarray(prev_position, dtype=np.float64)[:, :2] + np.stack(
        [c0 * p[:, 0] - s0 * p[:, 1], s0 * p[:, 0] + c0 * p[:, 1]], -1
    )
    return np.concatenate([xy, p[:, 2:3]], -1), rotation_z_np(h) @ rot6d_to_matrix_np(p[:, 3:9])


def rot6d_to_matrix_np(d6: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    """:func:`rot6d_to_matrix` in numpy for the per-frame streaming steps (the same
    Gram-Schmidt, no torch round trip): 6D (..., 6) -> R (..., 3, 3)."""
    a1, a2 = d6[..., 0:3], d6[..., 3:6]
    b1 = a1 / np.sqrt(np.maximum((a1 * a1).sum(-1, keepdims=True), 1e-12))
    u = a2 - (b1 * a2).sum(-1, keepdims=True) * b1
    b2 = u / np.sqrt(np.maximum((u * u).sum(-1, keepdims=True), 1e-12))
    return np.stack([b1, b2, np.cross(b1, b2)], -1)


def rotation_z_np(h: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    """:func:`rotation_z` in numpy (streaming steps): h (n,) -> (n, 3, 3)."""
    c, s = np.cos(h), np.sin(h)
    o, one = np.zeros_like(h), np.ones_like(h)
    return np.stack([c, -s, o, s, c, o, o, o, one], -1).reshape(-1, 3, 3)


def heading_np(R: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    """:func:`heading` in numpy (streaming steps): R (..., 3, 3) -> (...,) (forward = column 2,
    left = column 0, as ``_heading``)."""
    out: npt.NDArray[np.float64] = np.arctan2(R[..., 1, 2] - R[..., 0, 0],
                                              R[..., 0, 2] + R[..., 1, 0])  # fmt: skip
    return out


def global_to_ego_step(
    prev_position: npt.NDArray[np.float64], prev_rotmat: npt.NDArray[np.float64],
    position: npt.NDArray[np.float64], rotmat: npt.NDArray[np.float64],
) -> npt.NDArray[np.float64]:
    """One GlobalToEgo step in numpy (streaming, per frame): the root at t-1 (3,) / (3, 3) and
    at t -> psi_t (11,). Equal to frame 1 of :func:`global_to_ego` of the two frames to float
    rounding, without the torch round trip."""
    p0, p1 = np.asarray(prev_position, np.float64), np.asarray(position, np.float64)
    R0, R1 = np.asarray(prev_rotmat, np.float64), np.asarray(rotmat, np.float64)

    def heading(R: npt.NDArray[np.float64]) -> float:  # heading_np's formula, libm's atan2
        return math.atan2(R[1, 2] - R[0, 0], R[0, 2] + R[1, 0])

    h0, h1 = heading(R0), heading(R1)
    c0, s0 = math.cos(h0), math.sin(h0)
    dx, dy = p1[0] - p0[0], p1[1] - p0[1]
    c1, s1 = math.cos(h1), math.sin(h1)
    local = np.array([[c1, s1, 0.0], [-s1, c1, 0.0], [0.0, 0.0, 1.0]]) @ R1  # Rz(h1)^T R1
    dh = h1 - h0
    dh = math.atan2(math.sin(dh), math.cos(dh))
    return np.array([c0 * dx + s0 * dy, -s0 * dx + c0 * dy, p1[2], *local[:, 0], *local[:, 1],
                     math.cos(dh), math.sin(dh)])  # fmt: skip


def wrap_angle(a: ArrayT) -> ArrayT:
    """Angles (...,) wrapped to (-pi, pi]."""
    return _apply1(_wrap, a)


__all__ = [
    "EGO_DHEADING",
    "EGO_DIM",
    "EGO_DXY",
    "EGO_ETA",
    "EGO_Z",
    "SMPL_CANONICAL_ROT",
    "axis_angle_to_matrix",
    "axis_angle_to_quaternion",
    "axis_angle_to_rot6d",
    "batch_shape",
    "compose",
    "ego_to_global",
    "global_to_ego",
    "global_to_ego_step",
    "heading",
    "heading_matrix",
    "invert_transform",
    "make_transform",
    "matrix_to_axis_angle",
    "matrix_to_quaternion",
    "matrix_to_rot6d",
    "project_points",
    "project_to_se3",
    "project_to_so3",
    "quaternion_multiply",
    "quaternion_to_axis_angle",
    "quaternion_to_matrix",
    "relative_angle",
    "remove_heading",
    "rot6d_to_axis_angle",
    "rot6d_to_matrix",
    "rotation_angle",
    "rotation_z",
    "transform_points",
    "wrap_angle",
]
