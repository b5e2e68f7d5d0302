"""Skeleton mappings: how a BVH skeleton's joints map onto SMPL-24 (see
:mod:`glamr_core.corpus.retargeting` for how they are used)."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from glamr_core import geometry as geo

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

MAPPINGS: dict[str, SkeletonMapping] = {"bandai-namco": BANDAI_MAPPING, "cmu": CMU_MAPPING}
