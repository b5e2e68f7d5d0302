"""Training windows for the infiller and the trajectory predictor, with augmentation.

Everything is sampled on the fly from one split of :mod:`glamr_core.corpus`, in torch, per
batch (no per-window Python loops):

- **time warping**: a window of n output frames reads the clip at times ``start + k * r`` with
  the rate ``r`` log-uniform in ``[1 / max_warp, max_warp]``; rotations are interpolated between
  the two neighbouring frames by normalised quaternion interpolation (nlerp, sign-aligned; at
  30 fps neighbours are a few degrees apart, where nlerp and slerp agree to ~1e-5 rad),
  positions linearly.
- **mirroring** (probability 1/2): left and right joints swapped and the motion reflected
  through a vertical plane. SMPL's canonical body frame has x = the body's left, so a local
  rotation ``R`` becomes ``M_b R M_b`` with ``M_b = diag(-1, 1, 1)`` (axis-angle
  ``(x, y, z) -> (x, -y, -z)``, quaternion ``(x, -y, -z, w)``); the root rotation becomes
  ``M_w R M_b`` and the root position ``M_w p`` with ``M_w = diag(1, -1, 1)`` (the world's
  xz-plane). The trajectory input joints of the mirrored clip are precomputed by FK.
- **bone-length scaling** (trajectory only): input joints and the whole target trajectory are
  scaled by one factor per window, uniform in ``[1 - bone_scale, 1 + bone_scale]`` (a bigger
  body takes longer steps). Not applicable to the infiller, whose data are joint rotations.
- **random start position and heading**: applied to the world trajectory before the target is
  expressed in the trajectory frame of the window's first frame. That canonicalisation (the
  predictor's output frame, DESIGN.md) cancels it exactly, which the tests check; it is kept
  so that nothing in the pipeline may rely on the corpus' absolute positions or headings.
- **occlusion** (infiller): the paper's scheme, frames ``[context, context + g)`` invisible with
  ``g`` uniform in 10..40; with probability ``p_late_gap`` the gap starts later (uniform in
  ``[context, window - 10]``), and with probability ``p_unseen_tail`` every frame after a random
  position is invisible too (the streaming window, whose future is not seen yet).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import torch
from torch import Tensor

from glamr_core import geometry as geo
from glamr_core import kinematics
from glamr_core.corpus import MotionDataset
from glamr_core.errors import InputDataError
from glamr_core.types import SMPL_JOINT_NAMES

FloatArray = npt.NDArray[np.float64]

#: index -> mirrored index over the 24 SMPL joints (left <-> right).
MIRROR_PERM: tuple[int, ...] = tuple(
    SMPL_JOINT_NAMES.index(
        n.replace("left_", "@").replace("right_", "left_").replace("@", "right_")
    )
    for n in SMPL_JOINT_NAMES
)
_BODY_PERM = [p - 1 for p in MIRROR_PERM[1:]]  # over the 23 body joints
_M_B = torch.diag(torch.tensor([-1.0, 1.0, 1.0]))
_M_W = torch.diag(torch.tensor([1.0, -1.0, 1.0]))


def mirror_body_pose_aa(aa: Tensor) -> Tensor:
    """Mirror body poses (..., 23, 3) axis-angle: swap sides, (x, y, z) -> (x, -y, -z)."""
    sign = torch.tensor([1.0, -1.0, -1.0], dtype=aa.dtype)
    return aa[..., _BODY_PERM, :] * sign


def mirror_root(rot: Tensor, pos: Tensor) -> tuple[Tensor, Tensor]:
    """Mirror root rotations (..., 3, 3) and positions (..., 3): ``M_w R M_b``, ``M_w p``."""
    mw, mb = _M_W.to(rot), _M_B.to(rot)
    return mw @ rot @ mb, pos @ mw.T


def zero_root_joints(body_pose: FloatArray, rest_joints: FloatArray) -> FloatArray:
    """Trajectory-predictor input by FK: body_pose (T, 23, 3) -> (T, 23, 3) non-root joints
    relative to the pelvis, with zero root rotation/translation and the given rest joints."""
    T = len(body_pose)
    aa = np.concatenate([np.zeros((T, 1, 3)), np.asarray(body_pose, np.float64)], axis=1)
    local = np.asarray(geo.axis_angle_to_matrix(aa))
    pos = kinematics.joints(rest_joints, local, root_position=np.zeros((T, 3)))
    return pos[:, 1:] - pos[:, :1]


@dataclass(frozen=True)
class AugmentConfig:
    """Augmentation settings (see the module docstring)."""

    max_warp: float = 1.25
    """Time-warp rates are log-uniform in [1 / max_warp, max_warp]; 1 disables."""
    mirror: bool = True
    """Mirror half of the windows."""
    bone_scale: float = 0.1
    """Trajectory: scale factor uniform in [1 - bone_scale, 1 + bone_scale]."""
    random_heading_position: bool = True
    """Random start heading (any) and position (+-5 m) before canonicalisation."""


class ClipBank:
    """A split held as torch tensors for fast window sampling.

    Attributes (N frames over all clips):
        quat: (N, 24, 4) float32 local rotations as unit quaternions (x, y, z, w), joint 0 =
            the root orientation in the world.
        root_pos: (N, 3) float32 pelvis positions.
        joints: (2, N, 23, 3) float32 zero-root FK joints relative to the pelvis, for the clip
            and its mirror image (index 1), trajectory only (None when not asked for).
        clip_start: (C + 1,) int64.
    """

    def __init__(self, data: MotionDataset, with_joints: bool, min_len: int) -> None:
        lengths = data.clip_lengths()
        keep = [i for i in range(len(data)) if lengths[i] >= min_len]
        if not keep:
            raise InputDataError(f"split {data.split!r} has no clip of >= {min_len} frames")
        self.names = [data.names[i] for i in keep]
        starts = [0]
        quats, roots, joints_m, joints_n = [], [], [], []
        for i in keep:
            clip = data[i]
            aa = np.concatenate([clip.root_orient[:, None], clip.body_pose], 1).astype(np.float64)
            quats.append(np.asarray(geo.axis_angle_to_quaternion(aa), np.float32))
            roots.append(clip.root_position.astype(np.float32))
            if with_joints:
                bp = clip.body_pose.astype(np.float64)
                joints_n.append(zero_root_joints(bp, data.rest_joints).astype(np.float32))
                mbp = mirror_body_pose_aa(torch.from_numpy(bp)).numpy()
                joints_m.append(zero_root_joints(mbp, data.rest_joints).astype(np.float32))
            starts.append(starts[-1] + clip.num_frames)
        self.quat = torch.from_numpy(np.concatenate(quats))
        self.root_pos = torch.from_numpy(np.concatenate(roots))
        self.joints: Tensor | None = None
        if with_joints:
            self.joints = torch.from_numpy(
                np.stack([np.concatenate(joints_n), np.concatenate(joints_m)])
            )
        self.clip_start = torch.tensor(starts, dtype=torch.int64)
        self.lengths = self.clip_start[1:] - self.clip_start[:-1]
        self.num_frames = int(starts[-1])

    def sample_times(
        self, n: int, batch: int, aug: AugmentConfig, gen: torch.Generator
    ) -> tuple[Tensor, Tensor, Tensor]:
        """Source frame indices i0 (B, n), i0 + 1 and weights a (B, n) for time-warped windows,
        clips drawn with probability proportional to their length."""
        logw = float(np.log(max(aug.max_warp, 1.0)))
        rate = torch.exp((torch.rand(batch, generator=gen) * 2 - 1) * logw)
        need = (n - 1) * rate + 1  # source frames spanned
        clip = torch.multinomial(self.lengths.float(), batch, replacement=True, generator=gen)
        L = self.lengths[clip].float()
        rate = torch.minimum(rate, (L - 1.0001) / max(n - 1, 1))  # short clips: slow down
        need = (n - 1) * rate + 1
        start = torch.rand(batch, generator=gen) * (L - need).clamp(min=0)
        if aug.max_warp <= 1.0:
            start = start.floor()  # no warping: whole source frames
        t = start[:, None] + torch.arange(n, dtype=torch.float32)[None] * rate[:, None]
        t = t.clamp(max=L[:, None] - 1.0001)
        i0 = t.floor().long()
        a = t - i0.float()
        base = self.clip_start[clip][:, None]
        return base + i0, base + i0 + 1, a

    def interp_quat(self, i0: Tensor, i1: Tensor, a: Tensor) -> Tensor:
        """nlerp of the local rotations: (B, n, 24, 4)."""
        q0, q1 = self.quat[i0], self.quat[i1]
        sign = torch.sign((q0 * q1).sum(-1, keepdim=True))
        sign = torch.where(sign == 0, torch.ones_like(sign), sign)
        q: Tensor = (1 - a)[..., None, None] * q0 + a[..., None, None] * sign * q1
        out: Tensor = q / q.norm(dim=-1, keepdim=True)
        return out

    def interp_lin(self, x: Tensor, i0: Tensor, i1: Tensor, a: Tensor) -> Tensor:
        """Linear interpolation of per-frame rows of x (N, ...) -> (B, n, ...)."""
        w = a.reshape(*a.shape, *([1] * (x.ndim - 1)))
        return (1 - w) * x[i0] + w * x[i1]


def occlusion_mask(
    batch: int, window: int, context: int, gen: torch.Generator,
    min_gap: int = 10, max_gap: int = 40, p_late_gap: float = 0.3, p_unseen_tail: float = 0.3,
) -> Tensor:  # fmt: skip
    """Visibility (B, window) bool for infiller training (see the module docstring)."""
    ar = torch.arange(window)[None]
    g = torch.randint(min_gap, max_gap + 1, (batch,), generator=gen)
    late = torch.rand(batch, generator=gen) < p_late_gap
    s_late = torch.randint(context, window - min_gap + 1, (batch,), generator=gen)
    s = torch.where(late, s_late, torch.full_like(s_late, context))
    vis = ~((ar >= s[:, None]) & (ar < (s + g)[:, None]))
    tail = torch.rand(batch, generator=gen) < p_unseen_tail
    t0 = torch.randint(context + 1, window + 1, (batch,), generator=gen)
    vis &= ~(tail[:, None] & (ar >= t0[:, None]))
    vis[:, :context] = True
    return vis


@dataclass
class InfillerBatch:
    """gt (B, h, 69) axis-angle; visible (B, h) bool."""

    gt: Tensor
    visible: Tensor


class InfillerSampler:
    """Random augmented infiller windows from a :class:`ClipBank`."""

    def __init__(self, bank: ClipBank, window: int, context: int, aug: AugmentConfig) -> None:
        self.bank, self.window, self.context, self.aug = bank, window, context, aug

    def sample(self, batch: int, gen: torch.Generator) -> InfillerBatch:
        i0, i1, a = self.bank.sample_times(self.window, batch, self.aug, gen)
        q = self.bank.interp_quat(i0, i1, a)[:, :, 1:]  # body joints
        aa = geo.quaternion_to_axis_angle(q)
        if self.aug.mirror:
            m = torch.rand(batch, generator=gen) < 0.5
            aa = torch.where(m[:, None, None, None], mirror_body_pose_aa(aa), aa)
        vis = occlusion_mask(batch, self.window, self.context, gen)
        return InfillerBatch(aa.reshape(batch, self.window, 69).float(), vis)


@dataclass
class TrajectoryBatch:
    """joints (B, n_in, 69) input; position (B, n, 3) / rotation (B, n, 3, 3) target in the
    trajectory frame of frame 0 (n_in = n + delay for the causal net)."""

    joints: Tensor
    position: Tensor
    rotation: Tensor


def canonicalise(position: Tensor, rotation: Tensor) -> tuple[Tensor, Tensor]:
    """Express a trajectory (B, n, 3) / (B, n, 3, 3) in the frame of its first frame: xy = 0
    and heading 0 at frame 0 (height kept)."""
    h0 = geo.heading(rotation[:, 0])  # (B,)
    Rz_inv = geo.rotation_z(-h0)  # (B, 3, 3)
    off = position[:, :1].clone()
    off[..., 2] = 0.0
    pos = (position - off) @ Rz_inv.transpose(-1, -2)
    rot = Rz_inv[:, None] @ rotation
    return pos, rot


class TrajectorySampler:
    """Random augmented trajectory windows from a :class:`ClipBank` built with joints."""

    def __init__(self, bank: ClipBank, length: int, delay: int, aug: AugmentConfig) -> None:
        if bank.joints is None:
            raise InputDataError("TrajectorySampler needs a ClipBank built with joints")
        self.bank, self.length, self.delay, self.aug = bank, length, delay, aug

    def sample(self, batch: int, gen: torch.Generator) -> TrajectoryBatch:
        bank = self.bank
        assert bank.joints is not None
        n_in = self.length + self.delay
        i0, i1, a = bank.sample_times(n_in, batch, self.aug, gen)
        m = (torch.rand(batch, generator=gen) < 0.5) & self.aug.mirror
        jn = bank.interp_lin(bank.joints[0], i0, i1, a)
        jm = bank.interp_lin(bank.joints[1], i0, i1, a)
        joints = torch.where(m[:, None, None, None], jm, jn)
        n = self.length
        q = bank.interp_quat(i0[:, :n], i1[:, :n], a[:, :n])[:, :, 0]
        rot = geo.quaternion_to_matrix(q)
        pos = bank.interp_lin(bank.root_pos, i0[:, :n], i1[:, :n], a[:, :n])
        mrot, mpos = mirror_root(rot, pos)
        rot = torch.where(m[:, None, None, None], mrot, rot)
        pos = torch.where(m[:, None, None], mpos, pos)
        if self.aug.random_heading_position:
            h = (torch.rand(batch, generator=gen) * 2 - 1) * np.pi
            Rz = geo.rotation_z(h)
            shift = (torch.rand(batch, 1, 3, generator=gen) * 2 - 1) * 5.0
            shift[..., 2] = 0.0
            pos = pos @ Rz.transpose(-1, -2) + shift
            rot = Rz[:, None] @ rot
        pos, rot = canonicalise(pos, rot)
        s = 1.0 + (torch.rand(batch, generator=gen) * 2 - 1) * self.aug.bone_scale
        joints = joints * s[:, None, None, None]
        pos = pos * s[:, None, None]
        return TrajectoryBatch(joints.reshape(batch, n_in, 69).float(), pos.float(), rot.float())
