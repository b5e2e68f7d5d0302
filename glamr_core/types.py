"""Plain data exchanged between the stages (mirrors msg_schemas/glamr_msgs, no ROS).

Conventions used everywhere in glamr_core (see also glamr_core.geometry):
- World frame: z up, x/y horizontal, metres. Camera frame: OpenCV optical (x right, y down,
  z forward). ``T_a_b`` maps points in frame b into frame a: ``p_a = R_a_b @ p_b + t_a_b``.
- Rotations are axis-angle (radians) unless named otherwise; quaternions are (x, y, z, w)
  as in ROS; 6D = the first two columns of the rotation matrix, column-major
  ``[r00, r10, r20, r01, r11, r21]``.
- SMPL: 24 joints in SMPL order (0 pelvis ... 23 right_hand, see SMPL_JOINT_NAMES); body pose
  = joints 1..23 as axis-angle, shape (23, 3); root = joint 0. "Root position" is the pelvis
  joint position, never SMPL's ``transl`` parameter. Betas have NUM_BETAS entries.
- Time: each frame carries the source image's stamp in nanoseconds and a 0-based frame index.
  The learned stages run at INTERNAL_FPS.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import IntEnum
from typing import Literal

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]

INTERNAL_FPS = 30.0
NUM_BETAS = 10
NUM_JOINTS = 24
NUM_BODY_JOINTS = 23

SMPL_JOINT_NAMES: tuple[str, ...] = (
    "pelvis", "left_hip", "right_hip", "spine1", "left_knee", "right_knee", "spine2",
    "left_ankle", "right_ankle", "spine3", "left_foot", "right_foot", "neck", "left_collar",
    "right_collar", "head", "left_shoulder", "right_shoulder", "left_elbow", "right_elbow",
    "left_wrist", "right_wrist", "left_hand", "right_hand",
)  # fmt: skip
SMPL_PARENTS: tuple[int, ...] = (
    -1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19, 20, 21,
)  # fmt: skip


class KeypointFormat(IntEnum):
    """Which 2D keypoint set an observation carries (same values as the .msg constants)."""

    COCO17 = 0
    OPENPOSE18 = 1
    BLAZEPOSE33 = 2
    SMPL24 = 3


@dataclass(frozen=True)
class CameraIntrinsics:
    """Pinhole intrinsics in pixels."""

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int

    @staticmethod
    def default_for(width: int, height: int) -> CameraIntrinsics:
        """Documented default when no CameraInfo is given: f = sqrt(W^2 + H^2), centred."""
        f = float(np.hypot(width, height))
        return CameraIntrinsics(f, f, (width - 1) / 2.0, (height - 1) / 2.0, width, height)

    def matrix(self) -> FloatArray:
        """K (3, 3)."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])


@dataclass
class PersonObservation:
    """Stage I output for one tracked person in one frame (camera frame).

    Attributes:
        track_id: stable id for the whole run.
        visible: detected in this frame; if False the pose fields are not meaningful.
        confidence: in [0, 1].
        bbox: (4,) xmin, ymin, xmax, ymax pixels.
        keypoint_format: which set ``keypoints_2d`` holds.
        keypoints_2d: (K, 3) u, v pixels and confidence.
        body_pose: (23, 3) axis-angle.
        root_orient: (3,) axis-angle, camera frame.
        root_position: (3,) pelvis position, camera frame, metres.
        betas: (NUM_BETAS,).
        joints_3d: (24, 3) camera frame, metres.
    """

    track_id: str
    visible: bool
    confidence: float
    bbox: FloatArray
    keypoint_format: KeypointFormat
    keypoints_2d: FloatArray
    body_pose: FloatArray
    root_orient: FloatArray
    root_position: FloatArray
    betas: FloatArray
    joints_3d: FloatArray


CentreMotion = Literal["still", "moved", "unknown"]
"""Whether the camera centre moved between two images (CameraDelta.centre)."""


@dataclass(frozen=True)
class CameraDelta:
    """Image-based camera rotation from the previous image to this one (stage I's background
    motion estimate, glamr_core.perception.camera_motion; stage IV's optional E_vo term).

    Attributes:
        rotation: (3, 3) R_{cam t-1 <- cam t} = R_world_cam(t-1)^T R_world_cam(t): a direction
            d_t in this image's camera frame is d_{t-1} = rotation @ d_t in the previous one,
            so for a purely rotating camera pixels map as x_{t-1} ~ K rotation K^-1 x_t.
        prev_stamp_ns: stamp of the image it is relative to (stage IV uses the measurement only
            when its previous frame has this stamp).
        inliers: background correspondences consistent with the rotation.
        rms_px: their reprojection error (root mean square, pixels).
        centre: whether the camera centre moved between the two images, decided from the
            background (rotation-only vs general two-view model): ``"still"``, ``"moved"`` or
            ``"unknown"`` (not decided). Stage IV holds the centre where it is ``"still"``.
        parallax_fraction: the share of the rigidly moving background correspondences the
            rotation leaves unexplained (the evidence of the verdict; NaN when not decided).
    """

    rotation: FloatArray
    prev_stamp_ns: int
    inliers: int
    rms_px: float
    centre: CentreMotion = "unknown"
    parallax_fraction: float = float("nan")


@dataclass
class FrameObservations:
    """All stage I observations of one image."""

    stamp_ns: int
    frame_index: int
    intrinsics: CameraIntrinsics
    people: list[PersonObservation] = field(default_factory=list)
    camera_delta: CameraDelta | None = None
    """Camera rotation since the previous image, when stage I estimated one."""


@dataclass
class BodyMotion:
    """Stage II output for one person in one committed frame."""

    observation: PersonObservation
    infilled: bool
    body_pose: FloatArray  # (23, 3)
    betas: FloatArray  # (NUM_BETAS,)


@dataclass
class FrameBodyMotion:
    stamp_ns: int
    frame_index: int
    intrinsics: CameraIntrinsics
    people: list[BodyMotion] = field(default_factory=list)


@dataclass
class PersonTrajectory:
    """Stage III output for one person in one committed frame.

    Attributes:
        ego_trajectory: (11,) egocentric psi_t (see glamr_core.geometry.global_to_ego).
        root_orient: (3,) axis-angle in the person's own trajectory frame.
        root_position: (3,) pelvis position in the person's own trajectory frame.
    """

    motion: BodyMotion
    ego_trajectory: FloatArray
    root_orient: FloatArray
    root_position: FloatArray


@dataclass
class FrameTrajectories:
    stamp_ns: int
    frame_index: int
    intrinsics: CameraIntrinsics
    people: list[PersonTrajectory] = field(default_factory=list)


@dataclass
class HumanPose:
    """Stage IV output: one person's SMPL body in the world frame."""

    track_id: str
    observed: bool
    confidence: float
    body_pose: FloatArray  # (23, 3)
    root_orient: FloatArray  # (3,) world
    root_position: FloatArray  # (3,) pelvis, world
    betas: FloatArray  # (NUM_BETAS,)
    joints: FloatArray  # (24, 3) world
    velocity: FloatArray | None = None
    """(3,) pelvis velocity in the world frame, m/s (None: unknown, e.g. an old bag)."""
    position_covariance: FloatArray | None = None
    """(3, 3) covariance of root_position, m^2 (None: unknown;
    glamr_core.optimizer.uncertainty)."""
    time_since_seen: float | None = None
    """Seconds since the person was last observed, at or before this frame (0 when observed;
    None: not observed yet, or unknown)."""


SPLIT_SEPARATOR = "#"
"""Stage IV's id of a person it split off a stage I track: ``<stage I id>#<k>``, the k-th time
(glamr_core.optimizer.config.CausalConfig.reentry_reach_mps)."""


def split_origin(track_id: str) -> str:
    """The stage I track id a stage IV id comes from: ``'X#k'`` -> ``'X'``, any other id as is."""
    head, sep, tail = track_id.rpartition(SPLIT_SEPARATOR)
    return head if sep and head and tail.isdigit() else track_id


@dataclass
class FrameWorldPoses:
    """Stage IV output for one committed frame: all people + the camera pose."""

    stamp_ns: int
    frame_index: int
    committed: bool
    T_world_cam: FloatArray  # (4, 4)
    humans: list[HumanPose] = field(default_factory=list)
