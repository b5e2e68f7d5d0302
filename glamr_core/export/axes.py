"""The one axis change of the export formats: GLAMR's z-up world to the y-up world of BVH / glTF.

GLAMR's world is REP-103: x forward, y left, z up, metres. BVH (as Blender, MotionBuilder and
game engines read it) and glTF 2.0 are y up, right-handed. The exporters write a world point
``(x, y, z)`` as ``(x, z, -y)``: a rotation of -90 degrees about x, so nothing is mirrored.
Blender's importers with their default axes (BVH: forward -Z, up Y; glTF: +Y up) turn it back
into the same z-up world, at scale 1 = metres.

SMPL's own body frame (x = the body's left, y up, z = the body's forward) is already y up, so the
rest skeleton and the mesh are written as they are and only the root's orientation and position
(world quantities) change axes.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]

#: p_yup = Y_UP_FROM_Z_UP @ p_world.
Y_UP_FROM_Z_UP: FloatArray = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])


def to_y_up(p: FloatArray) -> FloatArray:
    """Points (..., 3) of the z-up world in the y-up export frame."""
    return np.asarray(np.einsum("ij,...j->...i", Y_UP_FROM_Z_UP, p))


def from_y_up(p: FloatArray) -> FloatArray:
    """Points (..., 3) of the y-up export frame back in the z-up world."""
    return np.asarray(np.einsum("ji,...j->...i", Y_UP_FROM_Z_UP, p))


def rotation_to_y_up(r: FloatArray) -> FloatArray:
    """World orientations (..., 3, 3) (body or camera frame -> z-up world) -> y-up world."""
    return np.asarray(np.einsum("ij,...jk->...ik", Y_UP_FROM_Z_UP, r))


def matrix_to_euler_zxy(r: FloatArray) -> FloatArray:
    """Rotation matrices (..., 3, 3) -> intrinsic Z, X, Y angles (..., 3) in radians with
    ``R = Rz(a) @ Rx(b) @ Ry(c)`` (glamr_core.bvh.euler_to_matrix with order "ZXY").

    b is in [-pi/2, pi/2]; at b = +-pi/2 (gimbal lock) c is set to 0 and a carries the rest.
    """
    r = np.asarray(r, dtype=np.float64)
    # R[2, 1] = sin b, R[0, 1] = -sin a cos b, R[1, 1] = cos a cos b,
    # R[2, 0] = -cos b sin c, R[2, 2] = cos b cos c.
    cb = np.hypot(r[..., 0, 1], r[..., 1, 1])
    b = np.arctan2(r[..., 2, 1], cb)
    regular = cb > 1e-9
    a = np.where(
        regular, np.arctan2(-r[..., 0, 1], r[..., 1, 1]), np.arctan2(r[..., 1, 0], r[..., 0, 0])
    )
    c = np.where(regular, np.arctan2(-r[..., 2, 0], r[..., 2, 2]), 0.0)
    return np.stack([a, b, c], axis=-1)
