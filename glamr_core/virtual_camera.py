"""A virtual camera that rotates inside a static camera's image: exact camera ground truth.

A static camera's frame warped by a rotation homography is the view of a camera with the same
optical centre, turned by a known rotation (DESIGN.md, "Evaluation"). This module holds the
maths (no I/O): the pan/tilt/roll path, the rotations, the homography, choosing the virtual
field of view so the view stays inside the source image, and the warp.

Conventions (OpenCV camera frame: x right, y down, z forward; rotations act on column vectors):

- ``R_src_virt(t)`` (3, 3): orientation of the virtual camera at time t in the source (static)
  camera's frame, ``d_src = R_src_virt(t) @ d_virt`` for a viewing direction d. It is the
  pan-tilt head rotation ``R_y(pan) @ R_x(tilt) @ R_z(roll)`` (intrinsic y, x', z''):
  **pan** about the camera's y (down) axis, positive = turning right (the scene moves left in the
  image); **tilt** about x, positive = looking up (the scene moves down); **roll** about the
  optical axis z, positive = the camera rolls clockwise as seen from behind it (the scene turns
  counter-clockwise in the image).
- ``R_t`` = :meth:`CameraPath.relative_rotation`: the rotation of the virtual camera relative to
  its first-frame orientation, ``R_t = R_src_virt(0)^T @ R_src_virt(t)``, so that
  ``d_cam0 = R_t @ d_cam_t``: the orientation of camera t in the frame of camera 0 (the "world"
  of the ground truth; ``T_world_cam`` with zero translation). ``R_0 = I``.
- Pixels: ``x ~ K @ d``. The source image has intrinsics ``K`` (3, 3), the virtual one ``K_v``.
  The homography taking source pixels to virtual pixels at time t is
  ``H_t = K_v @ R_src_virt(t)^T @ K^-1`` (i.e. ``K_v R K^-1`` with ``R = R_virt_src(t)``); the
  warp samples the source at ``H_t^-1 @ x_v`` for every virtual pixel ``x_v``.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field

import cv2
import numpy as np
import numpy.typing as npt

from glamr_core.errors import ConfigError
from glamr_core.types import CameraIntrinsics, FloatArray


def rot_x(a: float) -> FloatArray:
    """Rotation (3, 3) by ``a`` radians about x."""
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(a: float) -> FloatArray:
    """Rotation (3, 3) by ``a`` radians about y."""
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(a: float) -> FloatArray:
    """Rotation (3, 3) by ``a`` radians about z."""
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


@dataclass(frozen=True)
class AxisPath:
    """The angle of one axis over time: ``offset + amplitude * sin(2 pi t / period) + rate * t``.

    Attributes:
        amplitude_deg: amplitude of the sinusoid, degrees (0 = none).
        period_s: period of the sinusoid, seconds (> 0).
        rate_deg_s: constant angular rate added, degrees per second.
        offset_deg: constant angle, degrees (the orientation at t = 0).
    """

    amplitude_deg: float = 0.0
    period_s: float = 10.0
    rate_deg_s: float = 0.0
    offset_deg: float = 0.0

    def angle(self, t: float) -> float:
        """Angle at time ``t`` seconds, radians."""
        deg = (
            self.offset_deg
            + self.amplitude_deg * np.sin(2.0 * np.pi * t / self.period_s)
            + self.rate_deg_s * t
        )
        return float(np.deg2rad(deg))

    def moves(self) -> bool:
        return self.amplitude_deg != 0.0 or self.rate_deg_s != 0.0

    def validated(self, name: str) -> AxisPath:
        if not self.period_s > 0:
            raise ConfigError(f"{name} period must be > 0 s, got {self.period_s}")
        return self


@dataclass(frozen=True)
class CameraPath:
    """Pan, tilt and roll paths of the virtual camera (see the module docstring)."""

    pan: AxisPath = field(default_factory=AxisPath)
    tilt: AxisPath = field(default_factory=AxisPath)
    roll: AxisPath = field(default_factory=AxisPath)

    def validated(self) -> CameraPath:
        self.pan.validated("pan")
        self.tilt.validated("tilt")
        self.roll.validated("roll")
        return self

    def moves(self) -> bool:
        """True if any axis changes over time."""
        return self.pan.moves() or self.tilt.moves() or self.roll.moves()

    def angles(self, t: float) -> tuple[float, float, float]:
        """``(pan, tilt, roll)`` at ``t`` seconds, radians."""
        return self.pan.angle(t), self.tilt.angle(t), self.roll.angle(t)

    def orientation(self, t: float) -> FloatArray:
        """``R_src_virt(t)`` (3, 3) = ``R_y(pan) R_x(tilt) R_z(roll)``."""
        pan, tilt, roll = self.angles(t)
        return rot_y(pan) @ rot_x(tilt) @ rot_z(roll)

    def relative_rotation(self, t: float) -> FloatArray:
        """``R_t`` (3, 3): camera t's orientation in camera 0's frame (``d_0 = R_t d_t``)."""
        return self.orientation(0.0).T @ self.orientation(t)


def homography(K_src: FloatArray, K_virt: FloatArray, R_src_virt: FloatArray) -> FloatArray:
    """``H`` (3, 3) mapping source pixels to virtual pixels: ``K_v R_src_virt^T K^-1``."""
    H = K_virt @ R_src_virt.T @ np.linalg.inv(K_src)
    return np.asarray(H / H[2, 2])


def _corners(width: int, height: int) -> FloatArray:
    """Pixel corners (4, 3) homogeneous: the outer edges of the image, (-0.5, -0.5)..."""
    x0, y0, x1, y1 = -0.5, -0.5, width - 0.5, height - 0.5
    return np.array([[x0, y0, 1.0], [x1, y0, 1.0], [x1, y1, 1.0], [x0, y1, 1.0]])


def view_inside(
    K_src: FloatArray,
    src_size: tuple[int, int],
    K_virt: FloatArray,
    virt_size: tuple[int, int],
    R_src_virt: FloatArray,
) -> bool:
    """True if every pixel of the virtual view samples inside the source image.

    Sizes are ``(width, height)``. The virtual image's border maps to a convex quadrilateral in
    the source (a homography of a rectangle, in front of the camera), so checking its four
    corners suffices.
    """
    back = K_src @ R_src_virt @ np.linalg.inv(K_virt)
    pts = _corners(*virt_size) @ back.T
    if np.any(pts[:, 2] <= 0):
        return False
    uv = pts[:, :2] / pts[:, 2:3]
    w, h = src_size
    return bool(
        np.all(
            (uv[:, 0] >= -0.5) & (uv[:, 0] <= w - 0.5) & (uv[:, 1] >= -0.5) & (uv[:, 1] <= h - 0.5)
        )
    )


def virtual_intrinsics(
    src: CameraIntrinsics, out_size: tuple[int, int], zoom: float
) -> CameraIntrinsics:
    """``K_v`` for an output of ``out_size`` (width, height): the source's focal length scaled by
    the output/source width ratio, times ``zoom`` (> 1 narrows the field of view), centred."""
    w, h = out_size
    f = zoom * (w / src.width)
    return CameraIntrinsics(f * src.fx, f * src.fy, (w - 1) / 2.0, (h - 1) / 2.0, w, h)


def fit_zoom(
    src: CameraIntrinsics,
    out_size: tuple[int, int],
    orientations: list[FloatArray],
    margin: float = 1.02,
) -> float:
    """The smallest zoom (>= 1) at which the virtual view stays inside the source image for every
    orientation ``R_src_virt`` given, times ``margin``.

    Raises:
        ConfigError: no zoom up to 20 works (the rotation is too large for the source's view).
    """
    K = src.matrix()
    size = (src.width, src.height)

    def ok(z: float) -> bool:
        Kv = virtual_intrinsics(src, out_size, z).matrix()
        return all(view_inside(K, size, Kv, out_size, R) for R in orientations)

    lo, hi = 1.0, 20.0
    if ok(lo):
        return lo * margin if ok(lo * margin) else lo
    if not ok(hi):
        raise ConfigError(
            "the virtual camera turns too far for the source's field of view (no zoom up to 20 "
            "keeps the view inside the image): reduce the pan/tilt/roll amplitudes or rates"
        )
    for _ in range(50):
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if ok(mid) else (mid, hi)
    return hi * margin


def frame_overlap(K_virt: FloatArray, size: tuple[int, int], orientations: list[FloatArray],
                  grid: int = 9) -> float:  # fmt: skip
    """The smallest share of a frame's view that the previous frame also sees, over the path
    (consecutive ``R_src_virt``; a grid x grid sample of pixels): 1 = a still camera, 0 = frames
    that do not overlap at all (nothing for an image-based estimate to match)."""
    if len(orientations) < 2:
        return 1.0
    w, h = size
    u, v = np.meshgrid(np.linspace(0, w - 1, grid), np.linspace(0, h - 1, grid))
    x = np.stack([u.ravel(), v.ravel(), np.ones(u.size)], 0)
    d = np.linalg.inv(K_virt) @ x  # (3, n) directions of frame k + 1
    worst = 1.0
    for Ra, Rb in itertools.pairwise(orientations):
        q = K_virt @ (Ra.T @ Rb @ d)
        ok = q[2] > 1e-9
        px, py = q[0] / np.where(ok, q[2], 1.0), q[1] / np.where(ok, q[2], 1.0)
        inside = ok & (px >= 0) & (px <= w - 1) & (py >= 0) & (py <= h - 1)
        worst = min(worst, float(inside.mean()))
    return worst


def warp(
    image: npt.NDArray[np.uint8],
    H: FloatArray,
    out_size: tuple[int, int],
) -> npt.NDArray[np.uint8]:
    """The virtual view: ``image`` (H, W, C) warped by ``H`` (source -> virtual pixels) into
    ``out_size`` (width, height), bilinear; (h, w, C) uint8."""
    out = cv2.warpPerspective(
        image, H, out_size, flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE
    )
    return np.asarray(out, dtype=np.uint8)
