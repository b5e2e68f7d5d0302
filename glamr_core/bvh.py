"""A vectorised BVH (Biovision Hierarchy) reader and the forward kinematics of its skeleton.

The file format:

- ``HIERARCHY``: a tree of ``ROOT`` / ``JOINT`` blocks, each with an ``OFFSET x y z`` (the
  joint's position in its parent's frame at zero rotation) and ``CHANNELS n name...``; an
  ``End Site`` block holds only an offset (the tip of the last bone of a chain).
- ``MOTION``: ``Frames: T``, ``Frame Time: dt`` (seconds) and T lines of channel values, in
  the order the channels were declared walking the hierarchy depth-first.

Conventions of this module:

- Rotation channels are Euler angles in **degrees**, composed in the order listed, as
  intrinsic rotations: ``CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation
  Yrotation`` gives the local rotation ``R = Rz(a) @ Rx(b) @ Ry(c)``. Each joint may have its
  own order (:attr:`BvhSkeleton.rotation_orders`).
- A joint with position channels takes its local translation from them, **replacing** its
  offset (what Maya / MotionBuilder exports write: the values equal the offset for joints
  that do not stretch). Without position channels the translation is the offset.
- Forward kinematics: ``G_j = G_parent @ L_j`` and ``p_j = p_parent + G_parent @ t_j``, in the
  file's own world frame and units (most files: y up, centimetres or inches; conversion to the
  project's z-up metres is the retargeting's job, see :mod:`glamr_core.corpus`).

The motion block is parsed with one numpy call for the whole file, and rotations and forward
kinematics are vectorised over frames (the only Python loops run over joints).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt

from glamr_core.errors import InputDataError

FloatArray = npt.NDArray[np.float64]

_POSITION_CHANNELS = ("Xposition", "Yposition", "Zposition")
_ROTATION_CHANNELS = ("Xrotation", "Yrotation", "Zrotation")


@dataclass(frozen=True)
class BvhSkeleton:
    """The hierarchy of a BVH file.

    Attributes:
        names: joint names, depth-first order of the file (index = joint id).
        parents: parent index per joint, -1 for the root; parents[j] < j.
        offsets: (J, 3) rest offset of each joint in its parent's frame (file units).
        channels: per joint, the channel names in file order.
        channel_start: per joint, the column of its first channel in the motion block.
        rotation_orders: per joint, the axes of its rotation channels in order, e.g. "ZXY"
            (empty when the joint has no rotation channels).
        end_sites: joint index -> (3,) offset of its End Site in the joint's frame.
    """

    names: tuple[str, ...]
    parents: tuple[int, ...]
    offsets: FloatArray
    channels: tuple[tuple[str, ...], ...]
    channel_start: tuple[int, ...]
    rotation_orders: tuple[str, ...]
    end_sites: dict[int, FloatArray]

    @property
    def num_joints(self) -> int:
        return len(self.names)

    @property
    def num_channels(self) -> int:
        return sum(len(c) for c in self.channels)

    def index(self, name: str) -> int:
        """The index of joint ``name``.

        Raises:
            InputDataError: no joint of that name (the message lists the joints).
        """
        try:
            return self.names.index(name)
        except ValueError as err:
            raise InputDataError(
                f"BVH skeleton has no joint {name!r}; its joints are {', '.join(self.names)}: "
                "check the joint-name mapping against the file"
            ) from err

    def children(self, j: int) -> list[int]:
        return [c for c, p in enumerate(self.parents) if p == j]


@dataclass(frozen=True)
class Bvh:
    """A parsed BVH file.

    Attributes:
        skeleton: the hierarchy.
        frame_time: seconds per frame.
        channels: (T, C) raw channel values, C = skeleton.num_channels (degrees and file units).
    """

    skeleton: BvhSkeleton
    frame_time: float
    channels: FloatArray

    @property
    def num_frames(self) -> int:
        return int(self.channels.shape[0])

    @property
    def fps(self) -> float:
        return 1.0 / self.frame_time

    def local_rotations(self) -> FloatArray:
        """(T, J, 3, 3) local rotation matrices from the rotation channels (identity if none)."""
        sk = self.skeleton
        out = np.broadcast_to(np.eye(3), (self.num_frames, sk.num_joints, 3, 3)).copy()
        for j in range(sk.num_joints):
            order = sk.rotation_orders[j]
            if not order:
                continue
            cols = [
                sk.channel_start[j] + i
                for i, c in enumerate(sk.channels[j])
                if c in _ROTATION_CHANNELS
            ]
            out[:, j] = euler_to_matrix(np.deg2rad(self.channels[:, cols]), order)
        return out

    def local_translations(self) -> FloatArray:
        """(T, J, 3) local translations: position channels where present, else the offset."""
        sk = self.skeleton
        out = np.broadcast_to(sk.offsets, (self.num_frames, sk.num_joints, 3)).copy()
        for j in range(sk.num_joints):
            for i, c in enumerate(sk.channels[j]):
                if c in _POSITION_CHANNELS:
                    out[:, j, _POSITION_CHANNELS.index(c)] = self.channels[
                        :, sk.channel_start[j] + i
                    ]
        return out


def _axis_rotation(angle: FloatArray, axis: str) -> FloatArray:
    """(..., 3, 3) rotation by ``angle`` (..., radians) about the x, y or z axis."""
    c, s = np.cos(angle), np.sin(angle)
    o, z = np.ones_like(angle), np.zeros_like(angle)
    if axis == "X":
        m = [o, z, z, z, c, -s, z, s, c]
    elif axis == "Y":
        m = [c, z, s, z, o, z, -s, z, c]
    elif axis == "Z":
        m = [c, -s, z, s, c, z, z, z, o]
    else:
        raise InputDataError(f"unknown rotation axis {axis!r}: use X, Y or Z")
    return np.stack(m, axis=-1).reshape(*angle.shape, 3, 3)


def euler_to_matrix(angles: FloatArray, order: str) -> FloatArray:
    """Intrinsic Euler angles to rotation matrices.

    Args:
        angles: (..., len(order)) radians, in the order of ``order``.
        order: axes such as "ZXY": ``R = Rz(angles[..., 0]) @ Rx(angles[..., 1]) @ Ry(...)``.

    Returns:
        (..., 3, 3).
    """
    out = np.broadcast_to(np.eye(3), (*angles.shape[:-1], 3, 3)).copy()
    for i, axis in enumerate(order):
        out = out @ _axis_rotation(angles[..., i], axis)
    return out


def _tokens(text: str) -> list[str]:
    return text.replace("{", " { ").replace("}", " } ").split()


def parse_bvh(text: str, source: str = "<string>") -> Bvh:
    """Parse the text of a BVH file.

    Args:
        text: the whole file.
        source: a name for error messages (the file path).

    Raises:
        InputDataError: the text is not a valid BVH file (the message says where and why).
    """
    head, sep, motion = text.partition("MOTION")
    if not sep:
        raise InputDataError(f"{source}: no MOTION section; is this a BVH file?")
    tok = _tokens(head)
    if not tok or tok[0] != "HIERARCHY":
        raise InputDataError(f"{source}: does not start with HIERARCHY; is this a BVH file?")

    names: list[str] = []
    parents: list[int] = []
    offsets: list[list[float]] = []
    channels: list[tuple[str, ...]] = []
    end_sites: dict[int, FloatArray] = {}
    stack: list[int] = []  # joint index per open brace (-2 for an End Site)
    pending: int | None = None
    i = 1
    try:
        while i < len(tok):
            t = tok[i]
            if t in ("ROOT", "JOINT"):
                if t == "ROOT" and names:
                    raise InputDataError(
                        f"{source}: more than one ROOT; only one skeleton per file"
                    )
                parent = next((s for s in reversed(stack) if s >= 0), -1)
                names.append(tok[i + 1])
                parents.append(parent)
                offsets.append([0.0, 0.0, 0.0])
                channels.append(())
                pending = len(names) - 1
                i += 2
            elif t == "End":
                pending = -2
                i += 2  # "End Site"
            elif t == "{":
                if pending is None:
                    raise InputDataError(f"{source}: '{{' without a joint before it")
                stack.append(pending)
                pending = None
                i += 1
            elif t == "}":
                stack.pop()
                i += 1
            elif t == "OFFSET":
                vec = [float(v) for v in tok[i + 1 : i + 4]]
                if stack[-1] == -2:
                    owner = next(s for s in reversed(stack) if s >= 0)
                    end_sites[owner] = np.array(vec)
                else:
                    offsets[stack[-1]] = vec
                i += 4
            elif t == "CHANNELS":
                n = int(tok[i + 1])
                channels[stack[-1]] = tuple(tok[i + 2 : i + 2 + n])
                i += 2 + n
            else:
                raise InputDataError(f"{source}: unexpected token {t!r} in the HIERARCHY")
    except (IndexError, ValueError) as err:
        raise InputDataError(f"{source}: malformed HIERARCHY near token {i} ({err})") from err
    if stack or not names:
        raise InputDataError(f"{source}: unbalanced braces or no joints in the HIERARCHY")

    rotation_orders = []
    starts = []
    col = 0
    for j, ch in enumerate(channels):
        unknown = [c for c in ch if c not in _POSITION_CHANNELS + _ROTATION_CHANNELS]
        if unknown:
            raise InputDataError(f"{source}: joint {names[j]} has unknown channels {unknown}")
        rotation_orders.append("".join(c[0] for c in ch if c in _ROTATION_CHANNELS))
        starts.append(col)
        col += len(ch)

    skeleton = BvhSkeleton(
        names=tuple(names),
        parents=tuple(parents),
        offsets=np.array(offsets, dtype=np.float64).reshape(-1, 3),
        channels=tuple(channels),
        channel_start=tuple(starts),
        rotation_orders=tuple(rotation_orders),
        end_sites=end_sites,
    )

    # MOTION: "Frames: T", "Frame Time: dt", then the numbers.
    lines = motion.lstrip().split("\n", 2)
    for k, label in enumerate(("Frames:", "Frame Time:")):
        if len(lines) <= k or not lines[k].strip().startswith(label):
            raise InputDataError(f"{source}: malformed MOTION header (missing {label!r} line)")
    try:
        num_frames = int(lines[0].split(":", 1)[1])
        frame_time = float(lines[1].split(":", 1)[1])
    except ValueError as err:
        raise InputDataError(f"{source}: malformed MOTION header ({err})") from err
    body = lines[2] if len(lines) > 2 else ""
    values = np.array(body.split(), dtype=np.float64)
    c = skeleton.num_channels
    if c == 0 or values.size % c or values.size // c < num_frames:
        raise InputDataError(
            f"{source}: the MOTION block has {values.size} values, expected {num_frames} frames "
            f"x {c} channels; the file is truncated or its header does not match"
        )
    if frame_time <= 0.0:
        raise InputDataError(f"{source}: Frame Time {frame_time} must be positive")
    data = values.reshape(-1, c)[:num_frames]
    return Bvh(skeleton=skeleton, frame_time=frame_time, channels=data)


def read_bvh(path: str | Path) -> Bvh:
    """Read and parse a BVH file.

    Raises:
        InputDataError: the file is missing or not a valid BVH file.
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8", errors="replace")
    except OSError as err:
        raise InputDataError(f"cannot read BVH file {p}: {err}") from err
    return parse_bvh(text, source=str(p))


def forward_kinematics(
    skeleton: BvhSkeleton, local_rotations: FloatArray, local_translations: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Global joint rotations and positions of a BVH skeleton.

    Args:
        skeleton: the hierarchy (parents only are used).
        local_rotations: (T, J, 3, 3).
        local_translations: (T, J, 3), file units.

    Returns:
        global_rotations (T, J, 3, 3) and global_positions (T, J, 3), file frame and units.
    """
    rot = np.empty_like(local_rotations)
    pos = np.empty_like(local_translations)
    for j, p in enumerate(skeleton.parents):
        if p < 0:
            rot[:, j] = local_rotations[:, j]
            pos[:, j] = local_translations[:, j]
        else:
            rot[:, j] = rot[:, p] @ local_rotations[:, j]
            pos[:, j] = pos[:, p] + np.einsum("tij,tj->ti", rot[:, p], local_translations[:, j])
    return rot, pos


def bvh_forward_kinematics(bvh: Bvh) -> tuple[FloatArray, FloatArray]:
    """:func:`forward_kinematics` of a parsed file: (T, J, 3, 3) rotations, (T, J, 3) positions."""
    return forward_kinematics(bvh.skeleton, bvh.local_rotations(), bvh.local_translations())


def end_site_positions(
    skeleton: BvhSkeleton, global_rotations: FloatArray, global_positions: FloatArray
) -> dict[int, FloatArray]:
    """World positions of the End Sites: joint index -> (T, 3)."""
    return {
        j: global_positions[:, j] + global_rotations[:, j] @ off
        for j, off in skeleton.end_sites.items()
    }
