"""BVH export: one file per person, the SMPL-24 skeleton with the body model's rest offsets.

What the file holds:

- ``HIERARCHY``: the 24 SMPL joints under their SMPL names (``pelvis`` the ROOT), depth-first;
  ``OFFSET`` = the joint's rest position minus its parent's for the person's shape (mean betas
  over the track) from the run's body model (glamr_core.body_model: $GLAMR_SMPL_MODEL or the
  default), in metres, in SMPL's own y-up body frame. Leaves (head, hands, feet) get an
  ``End Site`` (the head 10 cm up, a hand half its last bone on, a foot 8 cm forward).
- Channels: ``Xposition Yposition Zposition Zrotation Xrotation Yrotation`` on every joint
  (rotations intrinsic, ``R = Rz @ Rx @ Ry``, degrees). Stage IV publishes a shape (betas) per
  frame, so the bones' lengths change a little from frame to frame: a joint's position channels
  are its offset for that frame's shape (they replace the OFFSET, as in the files Maya and
  MotionBuilder write, and as Blender's importer reads them). With ``fixed_skeleton`` every
  joint but the root has rotation channels only, on the mean shape's bones: constant bone
  lengths for retargeting, joints within the shape change of the published ones.
- ``MOTION``: the person's frames from first to last appearance, infilled frames included;
  ``Frame Time`` = the median step of the run's committed stamps. The root's position channels
  are the pelvis position, absolute (the root OFFSET is 0, so readers that add the offset and
  readers that replace it agree).
- Axes: the world z up is written y up, ``(x, y, z) -> (x, z, -y)`` (glamr_core.export.axes);
  Blender's BVH import with its default axes and scale 1 restores the z-up world in metres.

Joint positions from the file (glamr_core.bvh forward kinematics, back to z up) equal the
published joints (tests check 1 mm on a run); with ``fixed_skeleton`` they equal the body
model's joints for the mean shape.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import numpy.typing as npt

from glamr_core import geometry
from glamr_core.body_model import BodyModel
from glamr_core.export.axes import matrix_to_euler_zxy, rotation_to_y_up, to_y_up
from glamr_core.export.run import PersonTrack
from glamr_core.types import SMPL_JOINT_NAMES, SMPL_PARENTS

FloatArray = npt.NDArray[np.float64]

ROTATION_CHANNELS = "Zrotation Xrotation Yrotation"
POSITION_ROTATION_CHANNELS = "Xposition Yposition Zposition " + ROTATION_CHANNELS


def rest_offsets(model: BodyModel, betas: FloatArray) -> FloatArray:
    """(24, 3) rest offset of each joint from its parent (the root's: 0), body frame, metres."""
    return np.asarray(frame_offsets(model, np.asarray(betas, dtype=np.float64)[None])[0])


def _children(j: int) -> list[int]:
    return [c for c, p in enumerate(SMPL_PARENTS) if p == j]


def depth_first_order() -> list[int]:
    """SMPL joint indices in the order the file declares them."""
    order: list[int] = []

    def visit(j: int) -> None:
        order.append(j)
        for c in _children(j):
            visit(c)

    visit(0)
    return order


def _end_site(j: int, offsets: FloatArray) -> FloatArray:
    name = SMPL_JOINT_NAMES[j]
    if name == "head":
        return np.array([0.0, 0.10, 0.0])
    if name.endswith("_foot"):
        return np.array([0.0, 0.0, 0.08])
    return np.asarray(0.5 * offsets[j])  # the hands: half the wrist -> hand bone further on


def _fmt(v: FloatArray) -> str:
    return " ".join(f"{x:.6f}" for x in v)


def frame_offsets(model: BodyModel, betas: FloatArray) -> FloatArray:
    """(T, 24, 3) rest offsets per frame for betas (T, B)."""
    rest = np.asarray(model.rest_joints(np.asarray(betas, dtype=np.float64)), dtype=np.float64)
    off = np.zeros_like(rest)
    for j, p in enumerate(SMPL_PARENTS):
        if p >= 0:
            off[:, j] = rest[:, j] - rest[:, p]
    return off


def bvh_text(
    track: PersonTrack, model: BodyModel, frame_time_s: float, fixed_skeleton: bool = False
) -> str:
    """The BVH file of one person's track (see the module docstring)."""
    offsets = rest_offsets(model, track.mean_betas())
    order = depth_first_order()
    lines = ["HIERARCHY"]

    def write(j: int, depth: int) -> None:
        pad = "  " * depth
        kind = "ROOT" if j == 0 else "JOINT"
        lines.append(f"{pad}{kind} {SMPL_JOINT_NAMES[j]}")
        lines.append(f"{pad}{{")
        lines.append(f"{pad}  OFFSET {_fmt(np.zeros(3) if j == 0 else offsets[j])}")
        chans = ROTATION_CHANNELS if j and fixed_skeleton else POSITION_ROTATION_CHANNELS
        lines.append(f"{pad}  CHANNELS {len(chans.split())} {chans}")
        kids = _children(j)
        for c in kids:
            write(c, depth + 1)
        if not kids:
            lines.append(f"{pad}  End Site")
            lines.append(f"{pad}  {{")
            lines.append(f"{pad}    OFFSET {_fmt(_end_site(j, offsets))}")
            lines.append(f"{pad}  }}")
        lines.append(f"{pad}}}")

    write(0, 0)
    t = track.num_frames
    local = np.empty((t, 24, 3, 3))
    local[:, 0] = rotation_to_y_up(geometry.axis_angle_to_matrix(track.root_orient))
    local[:, 1:] = geometry.axis_angle_to_matrix(track.body_pose)
    euler = np.rad2deg(matrix_to_euler_zxy(local))  # (T, 24, 3)
    per_frame = frame_offsets(model, track.betas)
    cols = []
    for j in order:
        if j == 0:
            cols.append(to_y_up(track.root_position))
        elif not fixed_skeleton:
            cols.append(per_frame[:, j])
        cols.append(euler[:, j])
    values = np.concatenate(cols, axis=1)
    lines.append("MOTION")
    lines.append(f"Frames: {t}")
    lines.append(f"Frame Time: {frame_time_s:.8f}")
    lines.extend(_fmt(row) for row in values)
    return "\n".join(lines) + "\n"


def write_bvh(
    track: PersonTrack,
    model: BodyModel,
    frame_time_s: float,
    path: Path,
    fixed_skeleton: bool = False,
) -> Path:
    """Write :func:`bvh_text` to ``path``."""
    path.write_text(bvh_text(track, model, frame_time_s, fixed_skeleton))
    return path
