"""Initialisation of stage IV (paper appendix): people's start alignment and the camera.

- Stage III gives each person's trajectory in their own frame. A person's start xy / heading in
  the world is initialised from the camera at their first frame: their world pose there is
  ``T_world_cam @ P_cam`` (stage I's camera-frame root), and their stage-III trajectory is
  turned about z and shifted in xy so that its first pose has that xy and heading (z and tilt
  stay stage III's). The first person ever seen, with no camera yet, defines the world frame:
  their own trajectory frame is the world (z up, ground at z = 0).
- The camera at frame t is the projection onto SE(3) of the visibility-weighted mean of
  ``P_global_i(t) @ P_cam_i(t)^-1`` over the visible (already aligned) people i, holding the last
  value when nobody is visible.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from glamr_core.geometry import (
    ego_to_global,
    heading,
    heading_np,
    project_to_se3,
    rot6d_to_matrix,
    rot6d_to_matrix_np,
    rotation_z,
    rotation_z_np,
)

FloatArray = npt.NDArray[np.float64]

#: Camera pose used before anyone has been seen: upright, looking along world +x, 1.5 m high.
DEFAULT_T_WORLD_CAM: FloatArray = np.array(
    [[0.0, 0.0, 1.0, 0.0], [-1.0, 0.0, 0.0, 0.0], [0.0, -1.0, 0.0, 1.5], [0.0, 0.0, 0.0, 1.0]]
)


def pose(R: FloatArray, p: FloatArray) -> FloatArray:
    """(..., 4, 4) from R (..., 3, 3) and p (..., 3)."""
    T = np.zeros((*R.shape[:-2], 4, 4))
    T[..., :3, :3] = R
    T[..., :3, 3] = p
    T[..., 3, 3] = 1.0
    return T


def inv_pose(T: FloatArray) -> FloatArray:
    """Inverse of rigid transforms (..., 4, 4)."""
    Rt = np.swapaxes(T[..., :3, :3], -1, -2)
    return pose(Rt, -np.einsum("...ij,...j->...i", Rt, T[..., :3, 3]))


def own_frame_trajectory(ego: FloatArray) -> tuple[FloatArray, FloatArray]:
    """EgoToGlobal of stage III's psi (n, 11) -> R (n, 3, 3), p (n, 3) in the person's frame."""
    p, R = ego_to_global(np.asarray(ego, dtype=np.float64))
    return R, p


def align_to(R: FloatArray, p: FloatArray, R_target: FloatArray, p_target: FloatArray
             ) -> tuple[FloatArray, FloatArray]:  # fmt: skip
    """Turn / shift a trajectory R (n, 3, 3), p (n, 3) about z so that its first pose has the
    heading and xy of (R_target (3, 3), p_target (3,)); heights and tilts are kept."""
    dphi = float(heading(R_target) - heading(R[0]))
    Rz = rotation_z(np.asarray(dphi))
    p_new = p @ Rz.T
    off = np.array([p_target[0] - p_new[0, 0], p_target[1] - p_new[0, 1], 0.0])
    return Rz @ R, p_new + off


def camera_from_people(
    R_world: FloatArray, p_world: FloatArray, R_cam: FloatArray, p_cam: FloatArray,
    weights: FloatArray,
) -> FloatArray:  # fmt: skip
    """T_world_cam (4, 4): SE(3) projection of sum_i w_i P_global_i P_cam_i^-1 / sum_i w_i.

    R_world (m, 3, 3), p_world (m, 3): people's world roots; R_cam, p_cam: the same in the
    camera frame (stage I); weights (m,) > 0.
    """
    M = pose(R_world, p_world) @ inv_pose(pose(R_cam, p_cam))
    mean = (weights[:, None, None] * M).sum(0) / weights.sum()
    return np.asarray(project_to_se3(mean))


def extend_root(R_prev: FloatArray, p_prev: FloatArray, psi: FloatArray
                ) -> tuple[FloatArray, FloatArray]:  # fmt: skip
    """One EgoToGlobal step: root at t from root at t-1 (R (3, 3), p (3,)) and psi_t (11,)."""
    h_prev = float(heading(R_prev))
    dh = float(np.arctan2(psi[10], psi[9]))
    c, s = np.cos(h_prev), np.sin(h_prev)
    p = np.array([p_prev[0] + c * psi[0] - s * psi[1], p_prev[1] + s * psi[0] + c * psi[1], psi[2]])
    R_local = rot6d_to_matrix(np.asarray(psi[3:9], dtype=np.float64))
    return rotation_z(np.asarray(h_prev + dh)) @ R_local, p


def extend_roots(R_prev: FloatArray, p_prev: FloatArray, psi: FloatArray
                 ) -> tuple[FloatArray, FloatArray]:  # fmt: skip
    """:func:`extend_root` of n roots at once: R_prev (n, 3, 3), p_prev (n, 3), psi (n, 11) ->
    R (n, 3, 3), p (n, 3)."""
    # geometry's numpy heading / 6D / Rz: called per frame, where torch's per-operation cost
    # was most of it
    h_prev = heading_np(np.asarray(R_prev, dtype=np.float64))
    dh = np.arctan2(psi[:, 10], psi[:, 9])
    c, s = np.cos(h_prev), np.sin(h_prev)
    p = np.stack([p_prev[:, 0] + c * psi[:, 0] - s * psi[:, 1],
                  p_prev[:, 1] + s * psi[:, 0] + c * psi[:, 1], psi[:, 2]], -1)  # fmt: skip
    R_local = rot6d_to_matrix_np(np.asarray(psi[:, 3:9], np.float64))
    return rotation_z_np(h_prev + dh) @ R_local, p


def initial_camera(
    t: int, people: list[tuple[FloatArray, FloatArray, FloatArray, FloatArray]],
    last: FloatArray | None,
) -> FloatArray | None:  # fmt: skip
    """Camera at one frame from the visible aligned people [(R_world, p_world, R_cam, p_cam)],
    else the held last value (None if there is none yet)."""
    del t
    if not people:
        return last
    Rw = np.stack([q[0] for q in people])
    pw = np.stack([q[1] for q in people])
    Rc = np.stack([q[2] for q in people])
    pc = np.stack([q[3] for q in people])
    return camera_from_people(Rw, pw, Rc, pc, np.ones(len(people)))
