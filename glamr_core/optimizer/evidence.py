"""Camera evidence: what stage IV is told about the camera besides the people, one explicit input.

Each frame of stage IV (the streaming smoother's ``step`` and the batch reference's
``SequenceInput.camera_evidence``) takes a tuple of :class:`CameraEvidence` items. An item is a
frozen dataclass; its energy term is registered for its class in glamr_core.optimizer.energy
(``EVIDENCE_TERMS``), so a new kind of evidence (an absolute pose from TF with a covariance,
odometry, a gravity direction from an IMU) is one class here plus one term there; the
smoother, the batch solver and the stage objects pass the items through unchanged.

:class:`AbsolutePose` (a camera pose from TF) makes the fixed frame stage IV's world.

Items that relate a frame to the previous one (:class:`RelativeRotation`, :class:`CentreHold`)
are ignored at the first frame of a window or sequence (there is no previous frame to tie to).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from glamr_core.errors import InputDataError

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class CameraEvidence:
    """Base of every kind of camera evidence (one frame's item)."""


@dataclass(frozen=True)
class RelativeRotation(CameraEvidence):
    """The camera's rotation since the previous frame, measured from the image (the background
    turning; glamr_core.perception.camera_motion): ``R_{cam t-1 <- cam t}``. Energy: E_vo
    (EnergyWeights.lambda_vo, vo_sigma; committed cameras keep their rotation with
    vo_hold_weight); also the camera's warm start."""

    rotation: FloatArray
    """(3, 3) rotation R_{cam t-1 <- cam t}."""
    prev_stamp_ns: int | None = None
    """Stamp of the frame the rotation is measured from; a stage that gets it checks that this
    is the frame it saw last (None: the caller vouches that it is)."""

    def __post_init__(self) -> None:
        R = np.asarray(self.rotation, np.float64)
        if R.shape != (3, 3) or not np.isfinite(R).all():
            raise InputDataError(f"RelativeRotation needs a finite (3, 3) rotation, got {R.shape}")


@dataclass(frozen=True)
class CentreHold(CameraEvidence):
    """The camera centre did not move since the previous frame (a tripod, a pan-tilt head, a
    robot standing still). Energy: lambda_cam * cam_w_fixed_centre * weight * fps^2 |c_t -
    c_{t-1}|^2; also the warm start keeps the centre."""

    weight: float = 1.0
    """Multiplier of EnergyWeights.cam_w_fixed_centre for this frame."""
    prev_stamp_ns: int | None = None
    """Stamp of the frame the centre is said to be unchanged from (the image verdict of
    glamr_core.perception.camera_motion); a stage that gets it checks that this is the frame it
    saw last, as for RelativeRotation (None: the caller vouches that it is)."""


@dataclass(frozen=True)
class AbsolutePose(CameraEvidence):
    """The camera's pose in a fixed frame (a robot's TF: odometry, joint states), with a stated
    trust. Stage IV's world is then that frame (z up, REP-105 ``odom`` / ``map``): the camera
    starts at this pose, people are placed through it, and no gauge is needed. Energy (E_abs,
    ``EnergyWeights.lambda_abs``): ``lambda_abs * e^T Sigma^-1 e`` with ``e = (c - c_meas,
    log(R R_meas^T))``, the rotation error as a rotation vector about the *fixed* frame's axes
    (so a yaw sigma is about gravity), the order of geometry_msgs/PoseWithCovariance (x, y, z,
    rotation about x, y, z)."""

    T_fixed_camera: FloatArray
    """(4, 4) camera pose in the fixed frame (OpenCV camera axes, as stage IV's cameras)."""
    covariance: FloatArray
    """(6, 6) symmetric positive definite covariance of e (m^2, rad^2)."""

    def __post_init__(self) -> None:
        T = np.asarray(self.T_fixed_camera, np.float64)
        C = np.asarray(self.covariance, np.float64)
        if T.shape != (4, 4) or not np.isfinite(T).all():
            raise InputDataError(f"AbsolutePose needs a finite (4, 4) pose, got {T.shape}")
        if C.shape != (6, 6) or not np.isfinite(C).all() or not np.allclose(C, C.T):
            raise InputDataError("AbsolutePose needs a finite symmetric (6, 6) covariance")
        if np.linalg.eigvalsh(C).min() <= 0:
            raise InputDataError("AbsolutePose covariance must be positive definite")

    @staticmethod
    def from_sigmas(T_fixed_camera: FloatArray, translation_m: float, roll_pitch_rad: float,
                    yaw_rad: float) -> AbsolutePose:  # fmt: skip
        """Independent errors: ``translation_m`` per axis, ``roll_pitch_rad`` about the fixed
        x and y axes (an IMU-backed tilt), ``yaw_rad`` about the fixed z (odometry heading)."""
        s = [translation_m] * 3 + [roll_pitch_rad, roll_pitch_rad, yaw_rad]
        return AbsolutePose(np.asarray(T_fixed_camera, np.float64), np.diag(np.square(s)))

    def sqrt_information(self) -> FloatArray:
        """(6, 6) upper-triangular L with L^T L = Sigma^-1 (residual L e)."""
        info = np.linalg.inv(np.asarray(self.covariance, np.float64))
        return np.asarray(np.linalg.cholesky(0.5 * (info + info.T)).T)


FrameEvidence = tuple[CameraEvidence, ...]
"""One frame's camera evidence."""


def find(items: Sequence[CameraEvidence], kind: type[CameraEvidence]) -> CameraEvidence | None:
    """The first item of ``kind`` in one frame's evidence (None if there is none)."""
    return next((e for e in items if isinstance(e, kind)), None)


def relative_rotation(items: Sequence[CameraEvidence]) -> FloatArray | None:
    """The measured rotation R_{cam t-1 <- cam t} of a frame, or None."""
    e = find(items, RelativeRotation)
    return None if e is None else np.asarray(e.rotation, np.float64)  # type: ignore[attr-defined]


def absolute_pose(items: Sequence[CameraEvidence]) -> FloatArray | None:
    """The camera pose (4, 4) a frame's evidence gives in the fixed frame, or None."""
    e = find(items, AbsolutePose)
    return None if e is None else np.asarray(e.T_fixed_camera, np.float64)  # type: ignore[attr-defined]


def holds_centre(items: Sequence[CameraEvidence]) -> bool:
    """Whether a frame's evidence says the camera centre stayed where it was."""
    return find(items, CentreHold) is not None
