"""The SMPL-24 kinematic chain in numpy (float64): joints and global rotations from a pose.

One implementation for every numpy caller (the corpus, the training data, the trajectory
input); the torch chain of the body model (:func:`glamr_core.body_model.forward_kinematics`)
is the reference it is tested against (equal to 1e-10, tests/core/test_kinematics.py).

The tree is :data:`glamr_core.types.SMPL_PARENTS`. The chain runs level by level over its
depth (8 levels below the root for SMPL) instead of joint by joint: the same products, a few
times fewer numpy calls, and batched over any leading dimensions.

Conventions (those of :mod:`glamr_core.types`): local rotations ``L_j`` (joint 0's is the
root orientation in the world), global ``G_j = G_parent L_j``, joints
``p_j = p_parent + G_parent (r_j - r_parent)`` from the rest joints ``r`` (24, 3) of a shape,
and ``p_0`` = the root position (the pelvis, not SMPL's ``transl``), by default the rest
pelvis ``r_0`` as in the body model.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from glamr_core.errors import InputDataError
from glamr_core.types import NUM_JOINTS, SMPL_PARENTS

FloatArray = npt.NDArray[np.float64]
IndexArray = npt.NDArray[np.intp]


def _levels() -> list[tuple[IndexArray, IndexArray]]:
    """(joints, their parents) per depth of the SMPL tree, root excluded."""
    depth = [0] * NUM_JOINTS
    for j in range(1, NUM_JOINTS):
        depth[j] = depth[SMPL_PARENTS[j]] + 1
    levels = []
    for d in range(1, max(depth) + 1):
        idx = [j for j in range(NUM_JOINTS) if depth[j] == d]
        levels.append(
            (np.array(idx, dtype=np.intp), np.array([SMPL_PARENTS[j] for j in idx], np.intp))
        )
    return levels


#: (joints, parents) per level of the tree below the root.
LEVELS: list[tuple[IndexArray, IndexArray]] = _levels()
#: Parent of each joint, the root its own (so that ``rest - rest[PARENT0]`` are the bones).
PARENT0: IndexArray = np.array([max(p, 0) for p in SMPL_PARENTS], dtype=np.intp)


class ChainPose(NamedTuple):
    """What :func:`forward_kinematics` returns."""

    joints: FloatArray
    """(..., 24, 3) joint positions."""
    rotations: FloatArray
    """(..., 24, 3, 3) global joint rotations."""


def axis_angle_to_matrix(aa: npt.ArrayLike) -> FloatArray:
    """Rodrigues' formula in numpy: axis-angle (..., 3) -> rotation matrices (..., 3, 3)
    (the values of :func:`glamr_core.geometry.axis_angle_to_matrix`, without torch)."""
    v = np.asarray(aa, dtype=np.float64)
    theta2 = np.sum(v * v, axis=-1)[..., None, None]
    theta = np.sqrt(theta2)
    small = theta2 < 1e-12
    safe = np.where(small, 1.0, theta)
    a = np.where(small, 1.0 - theta2 / 6.0, np.sin(safe) / safe)
    b = np.where(small, 0.5 - theta2 / 24.0, (1.0 - np.cos(safe)) / (safe * safe))
    k = np.zeros((*v.shape[:-1], 3, 3))
    k[..., 0, 1], k[..., 0, 2], k[..., 1, 2] = -v[..., 2], v[..., 1], -v[..., 0]
    k[..., 1, 0], k[..., 2, 0], k[..., 2, 1] = v[..., 2], -v[..., 1], v[..., 0]
    return np.asarray(np.eye(3) + a * k + b * (k @ k), dtype=np.float64)


def local_rotations(pose: npt.ArrayLike, root_rotation: npt.ArrayLike | None = None) -> FloatArray:
    """(..., 24, 3, 3) local rotations from a pose of any of the accepted forms.

    Args:
        pose: axis-angle (..., 23, 3) or (..., 24, 3), or matrices (..., 23, 3, 3) or
            (..., 24, 3, 3); 23 joints = SMPL joints 1..23 (the body pose), 24 = root first.
        root_rotation: with a 23-joint pose, the root orientation: axis-angle (..., 3) or a
            matrix (..., 3, 3); None = identity. Must be None with a 24-joint pose.

    Raises:
        InputDataError: shapes that are none of these, or a root rotation twice.
    """
    p = np.asarray(pose, dtype=np.float64)
    if p.ndim >= 3 and p.shape[-2:] == (3, 3) and p.shape[-3] in (NUM_JOINTS - 1, NUM_JOINTS):
        rot = p
    elif p.ndim >= 2 and p.shape[-1] == 3 and p.shape[-2] in (NUM_JOINTS - 1, NUM_JOINTS):
        rot = axis_angle_to_matrix(p)
    else:
        raise InputDataError(
            "pose must be axis-angle (..., 23, 3) / (..., 24, 3) or rotation matrices "
            f"(..., 23, 3, 3) / (..., 24, 3, 3), got {p.shape}"
        )
    if rot.shape[-3] == NUM_JOINTS:
        if root_rotation is not None:
            raise InputDataError(
                "a 24-joint pose carries the root rotation as joint 0: pass root_rotation only "
                "with a 23-joint body pose"
            )
        return rot
    if root_rotation is None:
        root = np.broadcast_to(np.eye(3), (*rot.shape[:-3], 1, 3, 3))
    else:
        r = np.asarray(root_rotation, dtype=np.float64)
        if r.ndim >= 2 and r.shape[-2:] == (3, 3):
            root = r[..., None, :, :]
        elif r.shape[-1:] == (3,):
            root = axis_angle_to_matrix(r)[..., None, :, :]
        else:
            raise InputDataError(
                f"root_rotation must be axis-angle (..., 3) or a matrix (..., 3, 3), got {r.shape}"
            )
        batch = np.broadcast_shapes(root.shape[:-3], rot.shape[:-3])
        root = np.broadcast_to(root, (*batch, 1, 3, 3))
        rot = np.broadcast_to(rot, (*batch, NUM_JOINTS - 1, 3, 3))
    return np.concatenate([root, rot], axis=-3)


def forward_kinematics(
    rest_joints: npt.ArrayLike,
    pose: npt.ArrayLike,
    root_rotation: npt.ArrayLike | None = None,
    root_position: npt.ArrayLike | None = None,
) -> ChainPose:
    """SMPL-24 forward kinematics (skeleton only, no skinning), batched over leading dims.

    Args:
        rest_joints: (24, 3) or (..., 24, 3) rest joints of a shape (canonical frame, metres).
        pose: see :func:`local_rotations` (axis-angle or matrices, 23 or 24 joints).
        root_rotation: see :func:`local_rotations`.
        root_position: (..., 3) world position of joint 0 (the pelvis); None = the rest
            pelvis ``rest_joints[..., 0, :]`` (the body model's convention).

    Returns:
        :class:`ChainPose`: joints (..., 24, 3) and global rotations (..., 24, 3, 3).

    Raises:
        InputDataError: bad shapes.
    """
    single = _single_frame(rest_joints, pose, root_rotation, root_position)
    if single is not None:
        return single
    local = local_rotations(pose, root_rotation)
    rest = np.asarray(rest_joints, dtype=np.float64)
    if rest.shape[-2:] != (NUM_JOINTS, 3):
        raise InputDataError(f"rest_joints must be (..., 24, 3), got {rest.shape}")
    root = rest[..., 0, :] if root_position is None else np.asarray(root_position, np.float64)
    if root.shape[-1:] != (3,):
        raise InputDataError(f"root_position must be (..., 3), got {root.shape}")
    batch = np.broadcast_shapes(local.shape[:-3], rest.shape[:-2], root.shape[:-1])
    local = np.broadcast_to(local, (*batch, NUM_JOINTS, 3, 3))
    g = np.empty((*batch, NUM_JOINTS, 3, 3))
    p = np.empty((*batch, NUM_JOINTS, 3))
    g[..., 0, :, :] = local[..., 0, :, :]
    p[..., 0, :] = root
    bones = (rest - rest[..., PARENT0, :])[..., None]
    for idx, par in LEVELS:
        gp = g[..., par, :, :]
        g[..., idx, :, :] = gp @ local[..., idx, :, :]
        p[..., idx, :] = p[..., par, :] + (gp @ bones[..., idx, :, :])[..., 0]
    return ChainPose(joints=p, rotations=g)


def _single_frame(
    rest_joints: npt.ArrayLike, pose: npt.ArrayLike, root_rotation: npt.ArrayLike | None,
    root_position: npt.ArrayLike | None,
) -> ChainPose | None:
    """:func:`forward_kinematics` of one frame (rest (24, 3), an axis-angle pose (23, 3) with an
    axis-angle root or none, or (24, 3)), joint by joint on 3x3 arrays: the level-wise chain's
    fancy indexing and broadcasting cost more than its saved calls for a single frame (about
    260 us against 90 us here, a stage's per-frame call). None: not that case."""
    rest = np.asarray(rest_joints, dtype=np.float64)
    p_aa = np.asarray(pose, dtype=np.float64)
    if rest.shape != (NUM_JOINTS, 3) or p_aa.shape not in ((NUM_JOINTS - 1, 3), (NUM_JOINTS, 3)):
        return None
    if p_aa.shape[0] == NUM_JOINTS:
        if root_rotation is not None:
            return None  # local_rotations raises the error
        aa = p_aa
    else:
        r = np.zeros(3) if root_rotation is None else np.asarray(root_rotation, np.float64)
        if r.shape != (3,):
            return None
        aa = np.concatenate([r[None], p_aa])
    root = rest[0] if root_position is None else np.asarray(root_position, dtype=np.float64)
    if root.shape != (3,):
        return None
    local = axis_angle_to_matrix(aa)
    if root_rotation is None and p_aa.shape[0] == NUM_JOINTS - 1:
        local[0] = np.eye(3)
    bones = rest - rest[PARENT0]
    g: list[FloatArray] = [local[0]] * NUM_JOINTS
    p: list[FloatArray] = [root] * NUM_JOINTS
    for j in range(1, NUM_JOINTS):
        gp = g[SMPL_PARENTS[j]]
        g[j] = gp @ local[j]
        p[j] = p[SMPL_PARENTS[j]] + gp @ bones[j]
    return ChainPose(joints=np.stack(p), rotations=np.stack(g))


def joints(
    rest_joints: npt.ArrayLike,
    pose: npt.ArrayLike,
    root_rotation: npt.ArrayLike | None = None,
    root_position: npt.ArrayLike | None = None,
) -> FloatArray:
    """(..., 24, 3) joints of :func:`forward_kinematics` (same arguments)."""
    return forward_kinematics(rest_joints, pose, root_rotation, root_position).joints
