"""A robot's TF tree for test data: a true camera path as ``odom -> base_link`` (wheel odometry
with a drift model) and a static ``base_link -> camera`` (``glamr make-bag --tf``, ``glamr
make-synth --tf``).

Drift model (dead reckoning with a scale error and a heading bias): the base's true motion is
integrated step by step, each step's translation scaled by ``1 + scale_error`` and turned by the
heading error accumulated so far, which grows at ``yaw_drift_deg_per_min``; the orientation
carries the same heading error about the odom z axis. Roll and pitch stay exact (an IMU-backed
tilt). The odom frame coincides with the true world at the first frame, so the TF camera can be
compared with the truth directly.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from glamr_core.errors import ConfigError

FloatArray = npt.NDArray[np.float64]
Stamps = Sequence[int] | npt.NDArray[np.int64]

ODOM_FRAME = "odom"
BASE_FRAME = "base_link"

TF_SIGMA_TRANSLATION_M = 0.1
"""Default trust in a TF camera position (the optimizer node's ``tf_sigma_translation``)."""
TF_SIGMA_ROLL_PITCH_DEG = 1.0
"""Default trust in a TF camera tilt (``tf_sigma_roll_pitch_deg``)."""
TF_SIGMA_YAW_DEG = 2.0
"""Default trust in a TF camera heading (``tf_sigma_yaw_deg``)."""


def tf_sigmas(translation_m: float = TF_SIGMA_TRANSLATION_M,
              roll_pitch_deg: float = TF_SIGMA_ROLL_PITCH_DEG,
              yaw_deg: float = TF_SIGMA_YAW_DEG) -> tuple[float, float, float]:  # fmt: skip
    """(m, rad, rad): the arguments of AbsolutePose.from_sigmas after the camera pose."""
    return translation_m, math.radians(roll_pitch_deg), math.radians(yaw_deg)


R_BASE_OPTICAL = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
"""Rotation of an optical frame (z forward, x right, y down) in a body frame (x forward, y left,
z up), REP-103."""


@dataclass(frozen=True)
class OdometryDrift:
    """How the simulated odometry drifts."""

    scale_error: float = 0.01
    """Relative error of every translation step (0.01: the odometry reports 1 % more distance)."""
    yaw_drift_deg_per_min: float = 3.0
    """Heading error growth, degrees per minute (about the odom z axis)."""

    def __post_init__(self) -> None:
        if not (math.isfinite(self.scale_error) and self.scale_error > -1):
            raise ConfigError(f"odometry scale_error must be > -1, got {self.scale_error}")
        if not math.isfinite(self.yaw_drift_deg_per_min):
            raise ConfigError("odometry yaw_drift_deg_per_min must be finite")


def base_to_camera(height_m: float = 1.2, pitch_deg: float = 0.0) -> FloatArray:
    """Static (4, 4) T_base_camera: an optical frame ``height_m`` above base_link, looking along
    base x (REP-103), pitched down by ``pitch_deg`` (a turn about base y)."""
    a = math.radians(pitch_deg)
    Ry = np.array([[math.cos(a), 0.0, math.sin(a)], [0.0, 1.0, 0.0],
                   [-math.sin(a), 0.0, math.cos(a)]])  # fmt: skip
    T = np.eye(4)
    T[:3, :3] = Ry @ R_BASE_OPTICAL
    T[2, 3] = height_m
    return T


def _rz(a: FloatArray) -> FloatArray:
    c, s = np.cos(a), np.sin(a)
    out = np.zeros((*a.shape, 3, 3))
    out[..., 0, 0], out[..., 0, 1], out[..., 1, 0], out[..., 1, 1] = c, -s, s, c
    out[..., 2, 2] = 1.0
    return out


def drifted_odometry(T_world_base: FloatArray, stamps_ns: Stamps, drift: OdometryDrift
                     ) -> FloatArray:  # fmt: skip
    """(T, 4, 4) T_odom_base of the drift model (module docstring) for the true (T, 4, 4)
    T_world_base at ``stamps_ns`` (T,)."""
    T_wb = np.asarray(T_world_base, np.float64)
    t_s = (np.asarray(stamps_ns, np.int64) - int(stamps_ns[0])) / 1e9
    yaw = np.deg2rad(drift.yaw_drift_deg_per_min) * t_s / 60.0
    steps = np.diff(T_wb[:, :3, 3], axis=0) * (1.0 + drift.scale_error)
    turned = np.einsum("tij,tj->ti", _rz(yaw[:-1]), steps)
    out = np.zeros_like(T_wb)
    out[:, 3, 3] = 1.0
    out[:, :3, :3] = _rz(yaw) @ T_wb[:, :3, :3]
    out[:, :3, 3] = T_wb[0, :3, 3] + np.concatenate([np.zeros((1, 3)), np.cumsum(turned, 0)])
    return out


def robot_tf(T_world_cam: FloatArray, stamps_ns: Stamps, drift: OdometryDrift,
             T_base_cam: FloatArray | None = None) -> tuple[FloatArray, FloatArray]:  # fmt: skip
    """(T_odom_base (T, 4, 4), T_base_cam (4, 4)) of a true camera path T_world_cam (T, 4, 4):
    the base is the camera moved back by the static mount (``base_to_camera()`` by default)."""
    T_bc = base_to_camera() if T_base_cam is None else np.asarray(T_base_cam, np.float64)
    T_cb = np.linalg.inv(T_bc)
    T_wb = np.asarray(T_world_cam, np.float64) @ T_cb
    return drifted_odometry(T_wb, stamps_ns, drift), T_bc


TF_TOPIC = "/tf"
TF_STATIC_TOPIC = "/tf_static"
T_TF = "tf2_msgs/msg/TFMessage"


class RobotTfWriter:
    """Writes a robot's TF for a true camera path into a bag being written
    (glamr_core.bagio.BagWriter): ``/tf_static`` base_link -> ``camera_frame`` once, before the
    first frame, and ``/tf`` odom -> base_link (:func:`robot_tf`, drifting) per frame; call
    :meth:`write` for frame k before the frame's own messages."""

    def __init__(self, bag: Any, T_world_cam: FloatArray, stamps_ns: Stamps,
                 drift: OdometryDrift, camera_frame: str,
                 T_base_cam: FloatArray | None = None) -> None:  # fmt: skip
        from glamr_core import msgconv

        self._mc = msgconv
        self.bag = bag
        self.stamps = [int(s) for s in stamps_ns]
        self.T_odom_base, self.T_base_cam = robot_tf(T_world_cam, self.stamps, drift, T_base_cam)
        self.camera_frame = camera_frame
        bag.add_topic(TF_STATIC_TOPIC, T_TF)
        bag.add_topic(TF_TOPIC, T_TF)

    def _msg(self, T: FloatArray, stamp: int, parent: str, child: str) -> Any:
        ts = self._mc.transform_stamped_msg(T, stamp, parent, child)
        return self._mc.ROSBAGS(T_TF, transforms=[ts])

    def write(self, k: int) -> None:
        s = self.stamps[k]
        if k == 0:
            mount = self._msg(self.T_base_cam, s, BASE_FRAME, self.camera_frame)
            self.bag.write_msg(TF_STATIC_TOPIC, s, mount)
        self.bag.write_msg(TF_TOPIC, s, self._msg(self.T_odom_base[k], s, ODOM_FRAME, BASE_FRAME))


def tf_buffer_from_bag(bag: Any) -> Any:
    """A glamr_core.tf_buffer.TfBuffer (no pruning) of every /tf and /tf_static message of an
    open glamr_core.bagio.BagReader (empty when the bag has neither)."""
    from glamr_core import msgconv
    from glamr_core.tf_buffer import TfBuffer

    buf = TfBuffer(cache_s=1e9)
    topics = [t for t in (TF_STATIC_TOPIC, TF_TOPIC) if t in bag.topics]
    for m in bag.messages(topics) if topics else []:
        msgconv.feed_tf(buf, bag.deserialize(m), static=m.topic == TF_STATIC_TOPIC)
    return buf


def tf_camera_evidence(bag: Any, stamps_ns: Sequence[int], camera_frame: str,
                       fixed_frame: str = ODOM_FRAME,
                       sigmas: tuple[float, float, float] | None = None,
                       ) -> dict[int, tuple[Any, ...]]:  # fmt: skip
    """Per stamp, the camera pose from a bag's TF as stage IV evidence (AbsolutePose with
    ``sigmas`` = translation m, roll / pitch rad, yaw rad), what the optimizer node builds from
    /tf live; stamps TF does not cover are left out (empty when the bag has no TF)."""
    from glamr_core.optimizer.evidence import AbsolutePose
    from glamr_core.tf_buffer import TfLookupError

    sigmas = sigmas or tf_sigmas()
    buf = tf_buffer_from_bag(bag)
    out: dict[int, tuple[Any, ...]] = {}
    for s in stamps_ns:
        try:
            T = buf.lookup(fixed_frame, camera_frame, int(s))
        except TfLookupError:
            continue
        out[int(s)] = (AbsolutePose.from_sigmas(T, *sigmas),)
    return out


def add_tf_arguments(parser: argparse.ArgumentParser) -> None:
    """``--tf``, ``--tf-scale-error``, ``--tf-yaw-drift`` of glamr make-synth and make-bag."""
    g = parser.add_argument_group("robot TF (odom -> base_link with odometry drift, "
                                  "base_link -> camera static)")  # fmt: skip
    g.add_argument("--tf", action="store_true",
                   help="also write the true camera as a robot's /tf and /tf_static")  # fmt: skip
    g.add_argument("--tf-scale-error", type=float, default=0.01,
                   help="odometry distance error, fraction (0.01 = 1 %%)")  # fmt: skip
    g.add_argument("--tf-yaw-drift", type=float, default=3.0,
                   help="odometry heading drift, deg per minute")  # fmt: skip


def tf_drift(args: argparse.Namespace) -> OdometryDrift | None:
    """The drift model the --tf flags ask for (None without --tf)."""
    return OdometryDrift(args.tf_scale_error, args.tf_yaw_drift) if args.tf else None
