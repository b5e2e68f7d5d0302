"""A small ground-truth scene for the optimiser tests: people walking known paths, a moving
camera, projected keypoints with noise, stage I / III stand-ins derived from the ground truth.

The body is a rigid 24-point skeleton in the SMPL root frame (x left, y up, z forward), which is
all stage IV sees of a body (its keypoints' 3D points in the root frame).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from glamr_core.geometry import (
    SMPL_CANONICAL_ROT,
    axis_angle_to_matrix,
    global_to_ego,
    heading,
    rotation_z,
)
from glamr_core.optimizer.batch import SequenceInput
from glamr_core.optimizer.init import inv_pose, pose
from glamr_core.optimizer.problem import SPHERE_JOINTS, PersonSeries
from glamr_core.types import CameraIntrinsics

SKELETON = np.array(
    [
        [0, 0, 0], [0.09, -0.08, 0], [-0.09, -0.08, 0], [0, 0.12, -0.02], [0.1, -0.48, 0.02],
        [-0.1, -0.48, 0.02], [0, 0.25, -0.02], [0.1, -0.88, -0.03], [-0.1, -0.88, -0.03],
        [0, 0.38, 0], [0.11, -0.93, 0.1], [-0.11, -0.93, 0.1], [0, 0.5, 0], [0.08, 0.45, 0],
        [-0.08, 0.45, 0], [0, 0.62, 0.03], [0.18, 0.42, 0], [-0.18, 0.42, 0], [0.24, 0.18, 0],
        [-0.24, 0.18, 0], [0.27, -0.05, 0.05], [-0.27, -0.05, 0.05], [0.28, -0.12, 0.06],
        [-0.28, -0.12, 0.06],
    ],
    dtype=np.float64,
)  # fmt: skip
ROOT_HEIGHT = 0.93


@dataclass
class GroundTruth:
    T_world_cam: np.ndarray  # (T, 4, 4)
    roots: list[tuple[np.ndarray, np.ndarray]]  # per person R (n, 3, 3), p (n, 3)


def look_at(centre: np.ndarray, target: np.ndarray) -> np.ndarray:
    """R_world_cam (3, 3) of an upright optical camera at centre looking at target."""
    z = target - centre
    z = z / np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x = x / np.linalg.norm(x)
    y = np.cross(z, x)
    return np.stack([x, y, z], 1)


def walk(T: int, start_xy: tuple[float, float], h0: float, speed: float, turn: float
         ) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """Root R (T, 3, 3), p (T, 3) of a walk with constant speed (m/s) and turn rate (rad/s)."""
    dt = 1 / 30
    h = h0 + turn * dt * np.arange(T)
    xy = np.zeros((T, 2))
    xy[0] = start_xy
    for t in range(1, T):
        xy[t] = xy[t - 1] + speed * dt * np.array([np.cos(h[t - 1]), np.sin(h[t - 1])])
    bob = 0.02 * np.sin(2 * np.pi * 1.8 * dt * np.arange(T))
    p = np.concatenate([xy, (ROOT_HEIGHT + bob)[:, None]], 1)
    tilt = axis_angle_to_matrix(np.stack([0.05 * np.sin(0.3 * np.arange(T)),
                                          np.zeros(T), np.zeros(T)], 1))  # fmt: skip
    R = rotation_z(h) @ SMPL_CANONICAL_ROT @ tilt
    return R, p


def make_scene(
    T: int = 90,
    n_people: int = 1,
    kp_noise: float = 0.0,
    rot_noise: float = 0.0,
    depth_noise: float = 0.0,
    ego_noise: float = 0.0,
    spans: list[tuple[int, int]] | None = None,
    hidden: list[tuple[int, int, int]] | None = None,
    seed: int = 0,
) -> tuple[SequenceInput, GroundTruth]:
    """A camera moving sideways and panning to follow ``n_people`` walking people.

    spans: per person (first frame, last frame + 1); hidden: (person, a, b) frames a..b-1 not
    visible (their keypoints confidence 0).
    """
    rng = np.random.default_rng(seed)
    intr = CameraIntrinsics.default_for(640, 480)
    K = intr.matrix()
    spans = spans or [(0, T)] * n_people
    people = []
    for i in range(n_people):
        R, p = walk(T, (0.0, 1.2 * i), 0.2 * i, 1.1 + 0.1 * i, 0.25 - 0.1 * i)
        people.append((R, p))
    centre_target = np.mean([p[1] for p in people], 0)
    t_ax = np.arange(T) / 30
    cam_c = np.stack([-1.0 + 0.6 * t_ax, -5.5 + 0.2 * t_ax, 1.6 + 0.05 * np.sin(t_ax)], 1)
    T_wc = np.stack([pose(look_at(cam_c[t], centre_target[t] + [0, 0, -0.2]), cam_c[t])
                     for t in range(T)])  # fmt: skip
    T_cw = inv_pose(T_wc)
    persons = []
    gts = []
    for i, (R, p) in enumerate(people):
        a, b = spans[i]
        R, p = R[a:b], p[a:b]
        n = b - a
        gts.append((R, p))
        xw = np.einsum("tij,kj->tki", R, SKELETON) + p[:, None]
        xc = np.einsum("tij,tkj->tki", T_cw[a:b, :3, :3], xw) + T_cw[a:b, None, :3, 3]
        uv = (xc @ K.T)[..., :2] / xc[..., 2:3] + kp_noise * rng.standard_normal((n, 24, 2))
        vis = np.ones(n, dtype=bool)
        for j, ha, hb in hidden or []:
            if j == i:
                vis[ha - a : hb - a] = False
        conf = np.where(vis[:, None], 1.0, 0.0) * np.ones((n, 24))
        cam_rot = T_cw[a:b, :3, :3] @ R
        noise_R = axis_angle_to_matrix(rot_noise * rng.standard_normal((n, 3)))
        cam_rot = cam_rot @ noise_R
        cam_pos = np.einsum("tij,tj->ti", T_cw[a:b, :3, :3], p) + T_cw[a:b, :3, 3]
        cam_pos = cam_pos * (1 + depth_noise * rng.standard_normal((n, 1)))
        # stage III stand-in: the GT egocentric trajectory in the person's own frame (start at
        # the origin, heading 0) plus noise on the per-frame steps.
        h0 = float(heading(R[0]))
        Rz0 = rotation_z(np.asarray(-h0))
        p_own = (p - [p[0, 0], p[0, 1], 0]) @ Rz0.T
        ego = global_to_ego(p_own, Rz0 @ R)
        ego[1:, :2] += ego_noise * rng.standard_normal((n - 1, 2))
        dh = np.arctan2(ego[1:, 10], ego[1:, 9]) + 0.05 * ego_noise * rng.standard_normal(n - 1)
        ego[1:, 9], ego[1:, 10] = np.cos(dh), np.sin(dh)
        persons.append(
            PersonSeries(
                track_id=f"p{i}", start=a, points_local=np.repeat(SKELETON[None], n, 0),
                kp2d=uv, kp_conf=conf, visible=vis, cam_rot=cam_rot, cam_pos=cam_pos, ego=ego,
                spheres_local=np.repeat(SKELETON[None, list(SPHERE_JOINTS)], n, 0),
            )
        )  # fmt: skip
    return SequenceInput(intr, T, persons), GroundTruth(T_wc, gts)


def to_gauge_frame(gt: GroundTruth, person: int = 0) -> GroundTruth:
    """The ground truth expressed in the first person's start frame (the solver's world)."""
    R, p = gt.roots[person]
    h0 = float(heading(R[0]))
    A = pose(rotation_z(np.asarray(-h0)), np.zeros(3))
    A[:3, 3] = -(A[:3, :3] @ np.array([p[0, 0], p[0, 1], 0.0]))
    roots = [(A[:3, :3] @ Rr, pr @ A[:3, :3].T + A[:3, 3]) for Rr, pr in gt.roots]
    return GroundTruth(A @ gt.T_world_cam, roots)
