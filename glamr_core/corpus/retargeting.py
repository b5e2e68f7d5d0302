"""Retargeting BVH skeletons to SMPL-24.

Retargeting (:func:`retarget`), for any BVH skeleton described by a :class:`SkeletonMapping`:

1. Forward kinematics of the BVH (:mod:`glamr_core.bvh`) gives global joint rotations ``G_b``
   and positions; they are converted to the project's world (z up, metres) by the mapping's
   ``file_to_world`` rotation and ``metres_per_unit``.
2. Every SMPL joint has a *position source* (a BVH joint, or a point interpolated on a BVH
   segment, e.g. SMPL's spine3 between Bandai's Chest and Neck) and a *rotation source* (the
   BVH joint whose rotation carries the SMPL joint's outgoing bones).
3. A *reference pose* of the BVH skeleton (its zero pose when that is a T-pose, as in CMU, or
   a given neutral standing pose, as for Bandai Namco) fixes a per-joint rest-pose correction
   ``C_j``: the SMPL global rotation ``S_j`` the body has in the reference pose is found by
   making SMPL's rest bone directions agree with the BVH's (all child bones at once by an SVD
   fit when a joint has two or more, e.g. the pelvis; the minimal swing from the parent's
   frame when it has one; the parent's rotation when it has none, e.g. hands, toes, head),
   and ``C_j = G_ref^T S_ref``. Then per frame ``S_j(t) = G_b(t) @ C_j`` and the SMPL local
   rotations are ``S_parent^T S_j``. SMPL joints without a source (the two hand joints)
   get the identity local rotation.
4. Root position (= the SMPL pelvis joint, never ``transl``): the BVH hip centre, scaled by
   the ratio of the body model's leg length to the BVH's (so that the feet stay on the floor
   and steps do not slide for a body of the model's size; ``scale_to_body=False`` keeps the
   BVH's metres), minus the model's pelvis-to-hip-centre offset rotated by the root rotation.
5. Resampled to 30 fps (slerp of local rotations, linear root position) when the file has
   another frame rate.

Conventions: those of :mod:`glamr_core.types` and :mod:`glamr_core.geometry`. SMPL's
canonical body frame is y up, x = the body's left, z = forward. A y-up BVH file whose subject
faces +z with its left at +x (Bandai Namco, CMU) maps to the world by
``SMPL_CANONICAL_ROT``: the file's forward becomes world +x (heading 0) and its up world +z.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt

from glamr_core import geometry as geo
from glamr_core import kinematics
from glamr_core.bvh import (
    Bvh,
    bvh_forward_kinematics,
    euler_to_matrix,
    forward_kinematics,
    read_bvh,
)
from glamr_core.corpus.mappings import BANDAI_MAPPING, SkeletonMapping
from glamr_core.errors import InputDataError
from glamr_core.types import INTERNAL_FPS, NUM_JOINTS, SMPL_JOINT_NAMES, SMPL_PARENTS

FloatArray = npt.NDArray[np.float64]

_EPS_LENGTH = 1e-4  # metres: bones shorter than this give no direction


# --------------------------------------------------------------------------------------------
# rotation helpers (numpy, float64)


def _unit(v: FloatArray) -> FloatArray:
    return np.asarray(v / np.linalg.norm(v, axis=-1, keepdims=True), dtype=np.float64)


def _min_rotation(a: FloatArray, b: FloatArray) -> FloatArray:
    """(3, 3) the smallest rotation taking unit vector a (3,) to unit vector b (3,)."""
    axis = np.cross(a, b)
    s, c = float(np.linalg.norm(axis)), float(np.dot(a, b))
    if s < 1e-9:
        if c > 0:
            return np.eye(3)
        perp = np.cross(a, [1.0, 0.0, 0.0])
        if np.linalg.norm(perp) < 1e-6:
            perp = np.cross(a, [0.0, 1.0, 0.0])
        return np.asarray(geo.axis_angle_to_matrix(_unit(perp) * np.pi))
    return np.asarray(geo.axis_angle_to_matrix(axis / s * np.arctan2(s, c)))


def _fit_rotation(src: FloatArray, dst: FloatArray) -> FloatArray:
    """(3, 3) rotation R minimising sum |R src_i - dst_i|^2 (Kabsch), src/dst (N, 3) unit."""
    u, _s, vt = np.linalg.svd(dst.T @ src)
    d = np.sign(np.linalg.det(u @ vt))
    return np.asarray(u @ np.diag([1.0, 1.0, d]) @ vt)


# --------------------------------------------------------------------------------------------
# retargeting


@dataclass(frozen=True)
class RetargetedMotion:
    """One BVH clip as SMPL-24 motion at ``fps``.

    Attributes:
        body_pose: (T, 23, 3) axis-angle local rotations of SMPL joints 1..23.
        root_orient: (T, 3) axis-angle world rotation of the pelvis (z-up world).
        root_position: (T, 3) world pelvis position, metres.
        fps: frames per second (30 unless asked otherwise).
        scale: the factor applied to the BVH's positions (body model / BVH leg length).
        source_joints: (T, 24, 3) the BVH's positions of the mapped SMPL joints, world metres,
            multiplied by ``scale``; NaN for SMPL joints without a source (the hands).
        source_rest_joints: (24, 3) an SMPL-topology rest skeleton with the BVH's own bone
            lengths (canonical frame): FK with it reproduces ``source_joints`` exactly (up to
            resampling), which isolates the rotation part of the retargeting error.
    """

    body_pose: FloatArray
    root_orient: FloatArray
    root_position: FloatArray
    fps: float
    scale: float
    source_joints: FloatArray
    source_rest_joints: FloatArray

    @property
    def num_frames(self) -> int:
        return int(self.body_pose.shape[0])

    def local_rotations(self) -> FloatArray:
        """(T, 24, 3, 3) local rotation matrices (joint 0 = root orientation)."""
        aa = np.concatenate([self.root_orient[:, None], self.body_pose], axis=1)
        return np.asarray(geo.axis_angle_to_matrix(aa))


def _bvh_index(bvh: Bvh, name: str, mapping: SkeletonMapping) -> int:
    try:
        return bvh.skeleton.index(name)
    except InputDataError as err:
        raise InputDataError(
            f"{err}; the mapping {mapping.name!r} does not fit this file: pick the mapping of "
            "its skeleton (see glamr_core.corpus.MAPPINGS) or write one"
        ) from err


def _source_positions(
    bvh: Bvh, mapping: SkeletonMapping, positions: FloatArray, rest_joints: FloatArray
) -> FloatArray:
    """(T, 24, 3) SMPL joint positions from BVH positions (T, J, 3); NaN where unmapped."""
    out = np.full((positions.shape[0], NUM_JOINTS, 3), np.nan)
    for j, name in enumerate(SMPL_JOINT_NAMES):
        src = mapping.position_source(name)
        if isinstance(src, str):
            out[:, j] = positions[:, _bvh_index(bvh, src, mapping)]
        elif src is not None:
            a, b = src
            sa = _smpl_index_of(mapping, a)
            sb = _smpl_index_of(mapping, b)
            seg = rest_joints[sb] - rest_joints[sa]
            alpha = float(np.dot(rest_joints[j] - rest_joints[sa], seg) / np.dot(seg, seg))
            pa = positions[:, _bvh_index(bvh, a, mapping)]
            pb = positions[:, _bvh_index(bvh, b, mapping)]
            out[:, j] = pa + alpha * (pb - pa)
    return out


def _smpl_index_of(mapping: SkeletonMapping, bvh_joint: str) -> int:
    for name, src in mapping.joints.items():
        if src == bvh_joint:
            return SMPL_JOINT_NAMES.index(name)
    raise InputDataError(
        f"mapping {mapping.name!r}: interpolation endpoint {bvh_joint!r} must itself be mapped "
        "to an SMPL joint in `joints`"
    )


def _triad(
    a_src: FloatArray, b_src: FloatArray, a_dst: FloatArray, b_dst: FloatArray
) -> FloatArray:
    """(3, 3) rotation taking direction a_src exactly to a_dst and the plane (a_src, b_src) to
    the plane (a_dst, b_dst) (TRIAD); inputs (3,), any length, a and b not parallel."""

    def frame(a: FloatArray, b: FloatArray) -> FloatArray:
        x = _unit(a)
        z = _unit(np.cross(x, b))
        return np.stack([x, np.cross(z, x), z], axis=1)

    return np.asarray(frame(a_dst, b_dst) @ frame(a_src, b_src).T)


def _reference_rotations(rest_joints: FloatArray, ref_src: FloatArray) -> FloatArray:
    """(24, 3, 3) SMPL global rotations of the reference pose from bone-direction agreement.

    Per joint, the bones to its children are compared (a child at the joint's own position,
    like CMU's zero-offset LowerBack, is replaced by its first descendant that is not):

    - a joint with a left and a right child and a middle one (pelvis: hips + spine; spine3:
      collars + neck): the left-right axis is matched exactly and the middle bone's plane;
    - other joints with two or more non-collinear bones: least-squares (Kabsch) fit;
    - one bone: the smallest swing from the parent's frame (no twist relative to the parent);
    - none (hands, toes, head): the parent's rotation (local identity in the reference).

    Args:
        rest_joints: (24, 3) the body model's rest joints (canonical frame).
        ref_src: (24, 3) the BVH reference pose's SMPL joint positions (world); NaN = unmapped.
    """
    children: list[list[int]] = [[] for _ in range(NUM_JOINTS)]
    for c, p in enumerate(SMPL_PARENTS):
        if p >= 0:
            children[p].append(c)

    def resolve(j: int, c: int) -> int | None:
        """c, or its first descendant, that lies away from j in both skeletons."""
        u = ref_src[c] - ref_src[j]
        if not np.all(np.isfinite(u)):
            return None
        d = rest_joints[c] - rest_joints[j]
        if min(np.linalg.norm(u), np.linalg.norm(d)) > _EPS_LENGTH:
            return c
        for g in children[c]:
            r = resolve(j, g)
            if r is not None:
                return r
        return None

    out = np.empty((NUM_JOINTS, 3, 3))
    for j, p in enumerate(SMPL_PARENTS):
        parent_rot = out[p] if p >= 0 else np.eye(3)
        targets = {c: resolve(j, c) for c in children[j]}
        ok = {c: t for c, t in targets.items() if t is not None}
        names = {SMPL_JOINT_NAMES[c]: t for c, t in ok.items()}
        left = next((t for n, t in names.items() if n.startswith("left_")), None)
        right = next((t for n, t in names.items() if n.startswith("right_")), None)
        middle = next((t for n, t in names.items() if not n.startswith(("left_", "right_"))), None)
        if left is not None and right is not None and middle is not None:
            out[j] = _triad(
                rest_joints[left] - rest_joints[right],
                rest_joints[middle] - rest_joints[j],
                ref_src[left] - ref_src[right],
                ref_src[middle] - ref_src[j],
            )
            continue
        src = [_unit(rest_joints[t] - rest_joints[j]) for t in ok.values()]
        dst = [_unit(ref_src[t] - ref_src[j]) for t in ok.values()]
        if len(src) >= 2 and max(np.linalg.norm(np.cross(d, dst[0])) for d in dst) > 0.1:
            out[j] = _fit_rotation(np.array(src), np.array(dst))
        elif src:
            out[j] = parent_rot @ _min_rotation(src[0], parent_rot.T @ dst[0])
        else:
            out[j] = parent_rot
    return out


def _source_rest_skeleton(
    rest_joints: FloatArray, ref_src: FloatArray, ref_rot: FloatArray
) -> FloatArray:
    """(24, 3) SMPL-topology rest joints with the BVH's bone vectors (canonical frame)."""
    out = np.empty((NUM_JOINTS, 3))
    out[0] = 0.0
    for j, p in enumerate(SMPL_PARENTS):
        if p < 0:
            continue
        if np.all(np.isfinite(ref_src[j])):
            out[j] = out[p] + ref_rot[p].T @ (ref_src[j] - ref_src[p])
        else:
            out[j] = out[p] + rest_joints[j] - rest_joints[p]
    return out


def _leg_length(joints: FloatArray) -> float:
    """Mean hip-knee-ankle length of the two legs, joints (24, 3)."""
    n = SMPL_JOINT_NAMES
    total = 0.0
    for side in ("left", "right"):
        hip, knee, ankle = (joints[n.index(f"{side}_{k}")] for k in ("hip", "knee", "ankle"))
        total += float(np.linalg.norm(knee - hip) + np.linalg.norm(ankle - knee))
    return total / 2.0


def _resample_rotations(rot: FloatArray, src_fps: float, dst_fps: float) -> FloatArray:
    """(T, ..., 3, 3) -> (T', ..., 3, 3) by slerp at dst_fps over the same duration."""
    t_src = np.arange(rot.shape[0]) / src_fps
    t_dst = np.arange(int(np.floor(t_src[-1] * dst_fps + 1e-2)) + 1) / dst_fps
    x = t_dst * src_fps
    i0 = np.clip(np.floor(x).astype(int), 0, rot.shape[0] - 1)
    i1 = np.clip(i0 + 1, 0, rot.shape[0] - 1)
    w = (x - i0)[(...,) + (None,) * (rot.ndim - 2)]
    q0 = np.asarray(geo.matrix_to_quaternion(rot[i0]))
    q1 = np.asarray(geo.matrix_to_quaternion(rot[i1]))
    dot = np.sum(q0 * q1, axis=-1, keepdims=True)
    q1 = np.where(dot < 0, -q1, q1)
    dot = np.abs(dot)
    theta = np.arccos(np.clip(dot, -1.0, 1.0))
    sin = np.sin(theta)
    small = sin < 1e-6
    safe = np.where(small, 1.0, sin)
    a = np.where(small, 1.0 - w, np.sin((1.0 - w) * theta) / safe)
    b = np.where(small, w, np.sin(w * theta) / safe)
    return np.asarray(geo.quaternion_to_matrix(a * q0 + b * q1))


def _resample_linear(x: FloatArray, src_fps: float, dst_fps: float) -> FloatArray:
    """(T, ...) -> (T', ...) by linear interpolation at dst_fps over the same duration."""
    t_src = np.arange(x.shape[0]) / src_fps
    t_dst = np.arange(int(np.floor(t_src[-1] * dst_fps + 1e-2)) + 1) / dst_fps
    flat = x.reshape(x.shape[0], -1)
    out = np.stack([np.interp(t_dst, t_src, flat[:, k]) for k in range(flat.shape[1])], axis=1)
    return out.reshape(len(t_dst), *x.shape[1:])


def retarget(
    bvh: Bvh,
    mapping: SkeletonMapping,
    rest_joints: FloatArray,
    *,
    fps: float = INTERNAL_FPS,
    scale_to_body: bool = True,
) -> RetargetedMotion:
    """Retarget a BVH clip to SMPL-24 local rotations and a root trajectory (module docstring).

    Args:
        bvh: the parsed file.
        mapping: its skeleton's mapping (e.g. :data:`BANDAI_MAPPING`, :data:`CMU_MAPPING`).
        rest_joints: (24, 3) the target body model's rest joints, canonical frame (y up), metres.
        fps: output frame rate.
        scale_to_body: scale the BVH's positions by the leg-length ratio (see module docstring).

    Raises:
        InputDataError: the mapping names joints the file does not have, or bad shapes.
    """
    rest_joints = np.asarray(rest_joints, dtype=np.float64)
    if rest_joints.shape != (NUM_JOINTS, 3):
        raise InputDataError(f"rest_joints must be (24, 3), got {rest_joints.shape}")
    sk = bvh.skeleton
    a = np.asarray(mapping.file_to_world, dtype=np.float64)
    m = float(mapping.metres_per_unit)

    # The BVH in the world: (T, J, 3, 3) rotations and (T, J, 3) positions in metres.
    g_rot, g_pos = bvh_forward_kinematics(bvh)
    g_rot = a @ g_rot
    g_pos = (g_pos @ a.T) * m

    # The reference pose (one frame).
    ref_local = np.broadcast_to(np.eye(3), (1, sk.num_joints, 3, 3)).copy()
    for name, angles in mapping.reference_euler.items():
        j = _bvh_index(bvh, name, mapping)
        ref_local[0, j] = euler_to_matrix(np.deg2rad(np.asarray(angles)), sk.rotation_orders[j])
    ref_rot, ref_pos = forward_kinematics(sk, ref_local, sk.offsets[None].copy())
    ref_rot = a @ ref_rot[0]
    ref_pos = (ref_pos[0] @ a.T) * m

    ref_src = _source_positions(bvh, mapping, ref_pos[None], rest_joints)[0]
    smpl_ref = _reference_rotations(rest_joints, ref_src)

    # Global SMPL rotations per frame: S_j(t) = G_src(t) @ C_j, C_j = G_src_ref^T @ S_ref_j.
    t = bvh.num_frames
    smpl_glob = np.empty((t, NUM_JOINTS, 3, 3))
    for j, name in enumerate(SMPL_JOINT_NAMES):
        src = mapping.rotation_source(name)
        if src is None:
            p = SMPL_PARENTS[j]
            smpl_glob[:, j] = smpl_glob[:, p] @ (smpl_ref[p].T @ smpl_ref[j])
            continue
        b = _bvh_index(bvh, src, mapping)
        smpl_glob[:, j] = g_rot[:, b] @ (ref_rot[b].T @ smpl_ref[j])
    local = np.empty_like(smpl_glob)
    local[:, 0] = smpl_glob[:, 0]
    parents = list(SMPL_PARENTS[1:])
    local[:, 1:] = np.swapaxes(smpl_glob[:, parents], -1, -2) @ smpl_glob[:, 1:]

    source_rest = _source_rest_skeleton(rest_joints, ref_src, smpl_ref)
    scale = _leg_length(rest_joints) / _leg_length(source_rest) if scale_to_body else 1.0
    src_joints = _source_positions(bvh, mapping, g_pos, rest_joints) * scale

    hip_l, hip_r = SMPL_JOINT_NAMES.index("left_hip"), SMPL_JOINT_NAMES.index("right_hip")
    hip_centre = 0.5 * (src_joints[:, hip_l] + src_joints[:, hip_r])
    pelvis_offset = rest_joints[0] - 0.5 * (rest_joints[hip_l] + rest_joints[hip_r])
    root_position = hip_centre + smpl_glob[:, 0] @ pelvis_offset

    if abs(bvh.fps - fps) > 1e-3 * fps and t > 1:
        local = _resample_rotations(local, bvh.fps, fps)
        root_position = _resample_linear(root_position, bvh.fps, fps)
        src_joints = _resample_linear(src_joints, bvh.fps, fps)

    aa = np.asarray(geo.matrix_to_axis_angle(local))
    return RetargetedMotion(
        body_pose=aa[:, 1:],
        root_orient=aa[:, 0],
        root_position=root_position,
        fps=float(fps),
        scale=float(scale),
        source_joints=src_joints,
        source_rest_joints=source_rest,
    )


def retargeting_error(
    motion: RetargetedMotion, rest_joints: FloatArray, root_position: FloatArray | None = None
) -> tuple[FloatArray, FloatArray]:
    """Per-frame, per-joint distance between SMPL FK and the BVH's mapped joints, metres.

    Args:
        motion: a retargeted clip.
        rest_joints: (24, 3) the skeleton to run FK with: the body model's (the error then
            holds the difference in proportions), or ``motion.source_rest_joints`` together
            with ``root_position=motion.source_joints[:, 0]`` (the BVH's own pelvis, as the
            root offset is defined for the body model) to measure the rotations alone.
        root_position: (T, 3) FK root; default ``motion.root_position``.

    Returns:
        errors (T, 24) (NaN for unmapped joints) and the FK joints (T, 24, 3).
    """
    root = motion.root_position if root_position is None else root_position
    joints = kinematics.joints(rest_joints, motion.local_rotations(), root_position=root)
    return np.linalg.norm(joints - motion.source_joints, axis=-1), joints


def bone_direction_error(motion: RetargetedMotion, rest_joints: FloatArray) -> FloatArray:
    """Angle (T, 24) in radians between each SMPL bone (parent -> joint) after FK and the
    same bone of the BVH; NaN where either end is unmapped or the bone has no length.

    Independent of bone lengths, so it measures the retargeting of rotations for any body
    model, while :func:`retargeting_error` also contains the proportion differences.
    """
    joints = kinematics.joints(
        rest_joints, motion.local_rotations(), root_position=motion.root_position
    )
    out = np.full(joints.shape[:2], np.nan)
    src = motion.source_joints
    for j, p in enumerate(SMPL_PARENTS):
        if p < 0:
            continue
        a = joints[:, j] - joints[:, p]
        b = src[:, j] - src[:, p]
        na, nb = np.linalg.norm(a, axis=-1), np.linalg.norm(b, axis=-1)
        ok = np.isfinite(nb) & (nb > _EPS_LENGTH) & (na > _EPS_LENGTH)
        cos = np.sum(a * b, axis=-1) / np.where(ok, na * nb, 1.0)
        out[:, j] = np.where(ok, np.arccos(np.clip(cos, -1.0, 1.0)), np.nan)
    return out


def measure_retargeting(
    paths: Sequence[Path], rest_joints: FloatArray, progress: bool = False
) -> dict[str, object]:
    """Retargeting error over BVH files, per SMPL joint and overall.

    Three figures, all over every frame of every file and the 22 mapped joints:

    - ``rotation_mm``: FK with the BVH's own bone vectors (``source_rest_joints``) and its
      pelvis: the error of the rotation retargeting alone (should be ~0).
    - ``body_model_mm``: FK of the body model (``rest_joints``) with the stored root
      position against the BVH joints scaled by the leg-length ratio: what a consumer of the
      corpus sees; it contains the difference in proportions between the two skeletons.
    - ``bone_angle_deg``: angle between each SMPL bone after FK and the same BVH bone
      (independent of lengths).

    Returns:
        {"files", "frames", "rotation_mm": {...}, "body_model_mm": {...},
        "bone_angle_deg": {...}} with "mean", "p95", "max" and "per_joint" (mean) each.
    """
    rot_err: list[FloatArray] = []
    body_err: list[FloatArray] = []
    bone_err: list[FloatArray] = []
    iterator: Iterable[Path] = paths
    if progress:
        from tqdm import tqdm

        iterator = tqdm(paths, desc="measure", unit="file", mininterval=0.5)
    for path in iterator:
        m = retarget(read_bvh(path), BANDAI_MAPPING, rest_joints)
        src_root = m.source_joints[:, 0]
        # Rotation-only: unscaled source skeleton, so undo the scale on the targets.
        unscaled = RetargetedMotion(
            body_pose=m.body_pose,
            root_orient=m.root_orient,
            root_position=m.root_position,
            fps=m.fps,
            scale=1.0,
            source_joints=m.source_joints / m.scale,
            source_rest_joints=m.source_rest_joints,
        )
        e_rot, _ = retargeting_error(unscaled, m.source_rest_joints, src_root / m.scale)
        e_body, _ = retargeting_error(m, rest_joints)
        rot_err.append(e_rot)
        body_err.append(e_body)
        bone_err.append(bone_direction_error(m, rest_joints))

    def summary(parts: list[FloatArray], factor: float) -> dict[str, object]:
        a = np.concatenate(parts) * factor
        flat = a[np.isfinite(a)]
        per_joint = {
            SMPL_JOINT_NAMES[j]: round(float(np.mean(a[:, j])), 2)
            for j in range(NUM_JOINTS)
            if np.all(np.isfinite(a[:, j]))
        }
        return {
            "mean": float(flat.mean()),
            "p95": float(np.percentile(flat, 95)),
            "max": float(flat.max()),
            "per_joint": per_joint,
        }

    return {
        "files": len(paths),
        "frames": int(sum(len(e) for e in rot_err)),
        "rotation_mm": summary(rot_err, 1000.0),
        "body_model_mm": summary(body_err, 1000.0),
        "bone_angle_deg": summary(bone_err, 180.0 / np.pi),
    }
