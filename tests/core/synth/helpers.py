"""Test-only body skeleton and procedural motions for the synthetic-benchmark tests.

The skeleton is SMPL's 24-joint tree with approximate rest offsets (canonical frame: y up,
x = the body's left, z = forward); the motions are a procedural walk (legs and arms swinging,
the root moving forward along its heading) and a standing sway. They exercise the generator
without the corpus; the benchmark suite itself plays mocap clips.
"""

from __future__ import annotations

import numpy as np

from glamr_core import geometry as geo
from glamr_core import kinematics
from glamr_core.corpus import MotionClip

REST = np.array(
    [
        [0, 0, 0], [0.06, -0.09, 0], [-0.06, -0.09, 0], [0, 0.11, -0.02], [0.04, -0.47, 0],
        [-0.04, -0.47, 0], [0, 0.245, -0.01], [0.03, -0.87, -0.04], [-0.03, -0.87, -0.04],
        [0, 0.30, -0.01], [0.05, -0.93, 0.08], [-0.05, -0.93, 0.08], [0, 0.51, -0.04],
        [0.07, 0.42, -0.02], [-0.07, 0.42, -0.02], [0, 0.60, 0.01], [0.18, 0.47, -0.03],
        [-0.18, 0.47, -0.03], [0.44, 0.47, -0.05], [-0.44, 0.47, -0.05], [0.69, 0.48, -0.05],
        [-0.69, 0.48, -0.05], [0.77, 0.47, -0.06], [-0.77, 0.47, -0.06],
    ],
    dtype=np.float64,
)  # fmt: skip


def joints_fn(
    body_pose: np.ndarray, root_rotmat: np.ndarray, root_position: np.ndarray, betas: np.ndarray
) -> np.ndarray:
    """FK of the test skeleton: (N, 23, 3), (N, 3, 3), (N, 3), (N, B) -> (N, 24, 3)."""
    scale = 1.0 + 0.05 * betas[:, 0]
    rest = REST[None] * scale[:, None, None]  # bones scaled; the root is placed by root_position
    return kinematics.joints(rest, geo.axis_angle_to_matrix(body_pose), root_rotmat, root_position)


def walk_clip(name: str, T: int = 120, speed: float = 1.2, fps: float = 30.0) -> MotionClip:
    """A procedural walk facing +x along +x at ``speed`` m/s, pelvis 0.93 m up."""
    t = np.arange(T) / fps
    ph = 2 * np.pi * 0.9 * t
    pose = np.zeros((T, 23, 3))
    swing = 0.4 * np.sin(ph)
    pose[:, 0, 0] = -swing  # left hip about x (SMPL x = left axis: flexion)
    pose[:, 1, 0] = swing
    pose[:, 3, 0] = 0.3 * (1 + np.sin(ph))  # knees
    pose[:, 4, 0] = 0.3 * (1 - np.sin(ph))
    pose[:, 15, 2] = -1.2  # arms down
    pose[:, 16, 2] = 1.2
    R = np.repeat(geo.SMPL_CANONICAL_ROT[None], T, 0)
    pos = np.stack([speed * t, np.zeros(T), 0.93 + 0.02 * np.cos(2 * ph)], -1)
    aa = np.asarray(geo.matrix_to_axis_angle(R))
    f32 = np.float32
    return MotionClip(name, {}, fps, pose.astype(f32), aa.astype(f32), pos.astype(f32), REST)


def arc_clip(
    name: str, turn_deg: float, T: int = 120, speed: float = 1.2, fps: float = 30.0
) -> MotionClip:
    """:func:`walk_clip`'s gait walked along a circular arc: the heading turns by
    ``turn_deg`` over the clip and the pelvis always moves the way it faces."""
    straight = walk_clip(name, T, speed, fps)
    h = np.radians(turn_deg) * np.arange(T) / (T - 1)
    step = speed / fps * np.stack([np.cos(h), np.sin(h)], -1)
    xy = np.concatenate([np.zeros((1, 2)), np.cumsum(step[:-1], axis=0)])
    pos = np.concatenate([xy, np.asarray(straight.root_position)[:, 2:]], -1)
    R = geo.rotation_z(h) @ geo.SMPL_CANONICAL_ROT
    aa = np.asarray(geo.matrix_to_axis_angle(R))
    f32 = np.float32
    return MotionClip(name, {}, fps, straight.body_pose, aa.astype(f32), pos.astype(f32), REST)


def stand_clip(name: str, T: int = 90, fps: float = 30.0) -> MotionClip:
    """A procedural standing sway in place facing +x."""
    t = np.arange(T) / fps
    pose = np.zeros((T, 23, 3))
    pose[:, 15, 2] = -1.2 + 0.3 * np.sin(2 * np.pi * 0.5 * t)
    pose[:, 16, 2] = 1.2
    R = np.repeat(geo.SMPL_CANONICAL_ROT[None], T, 0)
    pos = np.stack([np.zeros(T), 0.01 * np.sin(t), np.full(T, 0.93)], -1)
    aa = np.asarray(geo.matrix_to_axis_angle(R))
    f32 = np.float32
    return MotionClip(name, {}, fps, pose.astype(f32), aa.astype(f32), pos.astype(f32), REST)


def pool() -> list[MotionClip]:
    """A small clip pool: two walks of different speeds and a stand."""
    return [walk_clip("walk_a"), walk_clip("walk_b", T=150, speed=0.8), stand_clip("stand")]
