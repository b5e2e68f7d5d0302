"""Skeleton mappings: how a BVH skeleton's joints map onto SMPL-24 (see
:mod:`glamr_core.corpus.retargeting` for how they are used)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import numpy.typing as npt

from glamr_core import geometry as geo
from glamr_core.errors import ConfigError, InputDataError
from glamr_core.types import SMPL_JOINT_NAMES

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class SkeletonMapping:
    """How one BVH skeleton maps onto SMPL-24.

    Attributes:
        name: a short name for messages and the dataset metadata.
        joints: SMPL joint name -> BVH joint name, used as both position and rotation source.
        interpolated: SMPL joint name -> (BVH joint a, BVH joint b): the SMPL joint lies on the
            segment a -> b (at the fraction of the body model's rest skeleton, projected on the
            segment between the SMPL joints that a and b map to) and turns with a's rotation.
        rotation_sources: SMPL joint name -> BVH joint name, overriding ``joints`` for the
            rotation only (for skeletons whose bones are carried by another joint).
        metres_per_unit: file units to metres (0.01 for centimetres).
        file_to_world: (3, 3) rotation taking the file's axes to the z-up world.
        reference_euler: BVH joint name -> Euler angles in degrees (in that joint's rotation
            channel order) of the reference pose; joints not listed are at zero. Empty: the
            file's zero pose is the reference.
    """

    name: str
    joints: Mapping[str, str]
    interpolated: Mapping[str, tuple[str, str]] = field(default_factory=dict)
    rotation_sources: Mapping[str, str] = field(default_factory=dict)
    metres_per_unit: float = 0.01
    file_to_world: FloatArray = field(default_factory=lambda: geo.SMPL_CANONICAL_ROT.copy())
    reference_euler: Mapping[str, tuple[float, float, float]] = field(default_factory=dict)

    def position_source(self, smpl_joint: str) -> str | tuple[str, str] | None:
        if smpl_joint in self.joints:
            return self.joints[smpl_joint]
        return self.interpolated.get(smpl_joint)

    def rotation_source(self, smpl_joint: str) -> str | None:
        if smpl_joint in self.rotation_sources:
            return self.rotation_sources[smpl_joint]
        if smpl_joint in self.joints:
            return self.joints[smpl_joint]
        if smpl_joint in self.interpolated:
            return self.interpolated[smpl_joint][0]
        return None


#: Bandai Namco Research Motion Dataset 1 and 2 (22 joints, y up, cm, subject facing +z).
#: The reference pose is a neutral stand (arms hanging, palms in): frame 0 of
#: dataset-2_wave-left-hand_normal_001.bvh, rounded to 0.1 degree (ZXY order).
BANDAI_MAPPING = SkeletonMapping(
    name="bandai-namco",
    joints={
        "pelvis": "Hips",
        "left_hip": "UpperLeg_L",
        "right_hip": "UpperLeg_R",
        "spine1": "Spine",
        "left_knee": "LowerLeg_L",
        "right_knee": "LowerLeg_R",
        "spine2": "Chest",
        "left_ankle": "Foot_L",
        "right_ankle": "Foot_R",
        "left_foot": "Toes_L",
        "right_foot": "Toes_R",
        "neck": "Neck",
        "left_collar": "Shoulder_L",
        "right_collar": "Shoulder_R",
        "head": "Head",
        "left_shoulder": "UpperArm_L",
        "right_shoulder": "UpperArm_R",
        "left_elbow": "LowerArm_L",
        "right_elbow": "LowerArm_R",
        "left_wrist": "Hand_L",
        "right_wrist": "Hand_R",
    },
    interpolated={"spine3": ("Chest", "Neck")},
    metres_per_unit=0.01,
    reference_euler={
        "Hips": (89.1, -2.4, 1.4),
        "Spine": (95.3, 86.5, -95.3),
        "Chest": (-0.9, 0.6, 0.1),
        "Neck": (2.0, -2.8, 3.3),
        "Head": (7.7, -1.5, -3.9),
        "Shoulder_L": (-90.5, 1.5, -72.1),
        "UpperArm_L": (-67.1, 38.2, -12.5),
        "LowerArm_L": (4.7, 11.9, -21.8),
        "Hand_L": (1.2, 5.5, -5.9),
        "Shoulder_R": (87.7, 7.4, -72.6),
        "UpperArm_R": (-65.6, 38.8, -10.9),
        "LowerArm_R": (2.8, 8.5, -18.5),
        "Hand_R": (8.4, 5.4, -2.5),
        "UpperLeg_L": (-176.8, -9.6, -3.4),
        "LowerLeg_L": (-0.1, 0.2, 17.3),
        "Foot_L": (-0.4, 3.9, -62.6),
        "Toes_L": (-0.0, -0.0, -16.6),
        "UpperLeg_R": (179.4, 11.7, 179.2),
        "LowerLeg_R": (-0.1, 0.2, 14.3),
        "Foot_R": (1.1, 6.5, -62.4),
        "Toes_R": (-0.0, -0.1, -19.8),
    },
)

#: CMU Graphics Lab mocap as BVH (the cgspeed / amc2bvh 31-joint skeleton: Hips, LHipJoint,
#: LeftUpLeg, ..., LowerBack, Spine, Spine1, Neck, Neck1, Head, LeftShoulder, LeftArm, ...).
#: Zero pose = T-pose facing +z, y up, 120 fps, units of 1/0.45 inch (0.056444 m).
#: Zero-offset joints (LowerBack, Neck, LeftShoulder) carry the SMPL joints placed at their
#: parent so that every SMPL bone is carried by the BVH joint that moves it.
CMU_MAPPING = SkeletonMapping(
    name="cmu",
    joints={
        "pelvis": "Hips",
        "left_hip": "LeftUpLeg",
        "right_hip": "RightUpLeg",
        "spine1": "LowerBack",
        "left_knee": "LeftLeg",
        "right_knee": "RightLeg",
        "spine2": "Spine",
        "left_ankle": "LeftFoot",
        "right_ankle": "RightFoot",
        "spine3": "Spine1",
        "left_foot": "LeftToeBase",
        "right_foot": "RightToeBase",
        "neck": "Neck",
        "left_collar": "LeftShoulder",
        "right_collar": "RightShoulder",
        "head": "Neck1",
        "left_shoulder": "LeftArm",
        "right_shoulder": "RightArm",
        "left_elbow": "LeftForeArm",
        "right_elbow": "RightForeArm",
        "left_wrist": "LeftHand",
        "right_wrist": "RightHand",
    },
    metres_per_unit=0.056444,
)

#: CMU Graphics Lab mocap as BVH with the original ASF bone names (the other common
#: conversion: root / hip, lhipjoint, lfemur, ltibia, lfoot, ltoes, lowerback, upperback,
#: thorax, lowerneck, upperneck, head, lclavicle, lhumerus, lradius, lwrist, ...): the same
#: skeleton as :data:`CMU_MAPPING` joint for joint (lfemur = LeftUpLeg, ltibia = LeftLeg,
#: upperback = Spine, thorax = Spine1, lowerneck = Neck, upperneck = Neck1, lclavicle =
#: LeftShoulder, lhumerus = LeftArm, lradius = LeftForeArm, lwrist = LeftHand). Names are
#: matched regardless of case (:func:`fit_to_joints`), so ``LowerBack`` / ``LHipJoint``
#: spellings of the same bones fit too.
CMU_ASF_MAPPING = SkeletonMapping(
    name="cmu-asf",
    joints={
        "pelvis": "root",
        "left_hip": "lfemur",
        "right_hip": "rfemur",
        "spine1": "lowerback",
        "left_knee": "ltibia",
        "right_knee": "rtibia",
        "spine2": "upperback",
        "left_ankle": "lfoot",
        "right_ankle": "rfoot",
        "spine3": "thorax",
        "left_foot": "ltoes",
        "right_foot": "rtoes",
        "neck": "lowerneck",
        "left_collar": "lclavicle",
        "right_collar": "rclavicle",
        "head": "upperneck",
        "left_shoulder": "lhumerus",
        "right_shoulder": "rhumerus",
        "left_elbow": "lradius",
        "right_elbow": "rradius",
        "left_wrist": "lwrist",
        "right_wrist": "rwrist",
    },
    metres_per_unit=0.056444,
)

MAPPINGS: dict[str, SkeletonMapping] = {
    "bandai-namco": BANDAI_MAPPING, "cmu": CMU_MAPPING, "cmu-asf": CMU_ASF_MAPPING,
}  # fmt: skip

ROOT_ALIASES: tuple[str, ...] = ("root", "hips", "hip")
"""Root joint names taken as one another when fitting a mapping to a file."""


def fit_to_joints(mapping: SkeletonMapping, names: Sequence[str]) -> SkeletonMapping | None:
    """``mapping`` with its BVH joint names spelt as in a file with joints ``names``, matching
    regardless of case (and the root as any of :data:`ROOT_ALIASES`); None when a joint it
    needs is missing."""
    lower = {n.lower(): n for n in names}
    root = next((lower[a] for a in ROOT_ALIASES if a in lower), None)

    def spell(n: str) -> str | None:
        if n.lower() in lower:
            return lower[n.lower()]
        return root if n.lower() in ROOT_ALIASES else None

    needed = set(mapping.joints.values()) | set(mapping.rotation_sources.values())
    needed |= {x for ab in mapping.interpolated.values() for x in ab}
    needed |= set(mapping.reference_euler)
    got = {n: spell(n) for n in needed}
    if any(v is None for v in got.values()):
        return None
    g: dict[str, str] = {k: v for k, v in got.items() if v is not None}
    return replace(
        mapping,
        joints={k: g[v] for k, v in mapping.joints.items()},
        interpolated={k: (g[a], g[b]) for k, (a, b) in mapping.interpolated.items()},
        rotation_sources={k: g[v] for k, v in mapping.rotation_sources.items()},
        reference_euler={g[k]: v for k, v in mapping.reference_euler.items()},
    )


def load_mapping(path: str | Path) -> SkeletonMapping:
    """A mapping from a JSON or YAML file with the fields of :class:`SkeletonMapping`:
    ``joints`` (SMPL joint -> BVH joint, required), optional ``name``, ``interpolated`` (SMPL
    joint -> [a, b]), ``rotation_sources``, ``metres_per_unit``, ``file_to_world`` (3x3) and
    ``reference_euler`` (BVH joint -> 3 degrees).

    Raises:
        ConfigError: unreadable file, unknown field or SMPL joint, wrong shapes."""
    import json

    import yaml

    p = Path(path)
    try:
        text = p.read_text()
        raw = json.loads(text) if p.suffix == ".json" else yaml.safe_load(text)
    except (OSError, ValueError, yaml.YAMLError) as err:
        raise ConfigError(f"cannot read skeleton mapping {p}: {err}") from err
    if not isinstance(raw, dict) or not isinstance(raw.get("joints"), dict):
        raise ConfigError(f"skeleton mapping {p} must be a mapping with a 'joints' mapping")
    known = {"name", "joints", "interpolated", "rotation_sources", "metres_per_unit",
             "file_to_world", "reference_euler"}  # fmt: skip
    extra = set(raw) - known
    if extra:
        raise ConfigError(
            f"skeleton mapping {p}: unknown fields {sorted(extra)}; known {sorted(known)}"
        )
    for part in ("joints", "interpolated", "rotation_sources"):
        bad = set(raw.get(part, {}) or {}) - set(SMPL_JOINT_NAMES)
        if bad:
            raise ConfigError(f"skeleton mapping {p}: {part} names no SMPL joint {sorted(bad)}; "
                              f"SMPL joints are {', '.join(SMPL_JOINT_NAMES)}")  # fmt: skip
    try:
        f2w = np.asarray(raw.get("file_to_world", geo.SMPL_CANONICAL_ROT), np.float64)
        if f2w.shape != (3, 3):
            raise ValueError(f"file_to_world must be 3x3, got {f2w.shape}")
        interp = {k: (str(v[0]), str(v[1])) for k, v in (raw.get("interpolated") or {}).items()}
        rot_src = raw.get("rotation_sources") or {}
        ref = {str(k): (float(v[0]), float(v[1]), float(v[2]))
               for k, v in (raw.get("reference_euler") or {}).items()}  # fmt: skip
        return SkeletonMapping(
            name=str(raw.get("name", p.stem)),
            joints={str(k): str(v) for k, v in raw["joints"].items()},
            interpolated=interp,
            rotation_sources={str(k): str(v) for k, v in rot_src.items()},
            metres_per_unit=float(raw.get("metres_per_unit", 0.01)),
            file_to_world=f2w,
            reference_euler=ref,
        )
    except (TypeError, ValueError, IndexError) as err:
        raise ConfigError(f"skeleton mapping {p}: {err}") from err


def choose_mapping(skeleton: str, names: Sequence[str]) -> SkeletonMapping:
    """The mapping for a BVH file with joints ``names``: ``skeleton`` is a name of
    :data:`MAPPINGS`, ``auto`` (the first built-in mapping that fits the file) or the path of a
    mapping file (:func:`load_mapping`); fitted to the file's spelling (:func:`fit_to_joints`).

    Raises:
        ConfigError: unknown name; InputDataError: the mapping does not fit (the file's joints
            and what to do are in the message)."""
    if skeleton == "auto":
        candidates = list(MAPPINGS.values())
    elif skeleton in MAPPINGS:
        candidates = [MAPPINGS[skeleton]]
    elif Path(skeleton).suffix in (".json", ".yaml", ".yml") or Path(skeleton).is_file():
        candidates = [load_mapping(skeleton)]
    else:
        raise ConfigError(f"unknown skeleton {skeleton!r}: use auto, one of {sorted(MAPPINGS)} "
                          "or the path of a mapping file (.json / .yaml)")  # fmt: skip
    for m in candidates:
        fitted = fit_to_joints(m, names)
        if fitted is not None:
            return fitted
    tried = ", ".join(m.name for m in candidates)
    raise InputDataError(
        f"no skeleton mapping fits this BVH file (tried {tried}); its joints are "
        f"{', '.join(names)}: pass --skeleton with a mapping file (JSON or YAML: 'joints' maps "
        "SMPL joint names to these, see glamr_core.corpus.mappings.load_mapping)"
    )
