"""Conversion between glamr_core.types and the ROS messages (glamr_msgs, geometry_msgs, ...).

One module for both message flavours: rosbags message objects (bags written and read without
ROS, the default) and rclpy's generated classes (the nodes). Both are built by field name, so
the converters take a :class:`MessageFactory` that makes a message from its type name and
fields; :data:`ROSBAGS` is the rosbags one, :func:`rclpy_factory` the rclpy one (it imports
the generated packages lazily, so glamr_core never imports rclpy). Reading needs no factory:
both flavours expose fields as attributes and arrays convert with ``np.asarray``.

Frames and units are those of the .msg files: observations in the camera's optical frame,
HumanPoseArray in the world frame (``world`` by default), PoseStamped ``T_world_cam``
(position = camera centre in the world, orientation quaternion x, y, z, w).
Conversion errors (wrong array sizes, NaN) raise :class:`MessageConversionError`.
"""

from __future__ import annotations

import importlib
import threading
from collections.abc import Callable, Container
from typing import Any

import numpy as np
import numpy.typing as npt

from glamr_core import geometry as geo
from glamr_core.errors import InputDataError
from glamr_core.keypoints import OPENPOSE18_NAMES, keypoint_names
from glamr_core.kinematics import axis_angle_to_matrix as _aa_to_matrix
from glamr_core.tf_buffer import TfBuffer
from glamr_core.types import (
    NUM_BETAS,
    SMPL_JOINT_NAMES,
    SMPL_PARENTS,
    BodyMotion,
    CameraDelta,
    CameraIntrinsics,
    CentreMotion,
    FrameBodyMotion,
    FrameObservations,
    FrameTrajectories,
    FrameWorldPoses,
    HumanPose,
    KeypointFormat,
    PersonObservation,
    PersonTrajectory,
)

FloatArray = npt.NDArray[np.float64]

#: Make a message: (type name like "glamr_msgs/msg/HumanPose", field values) -> message.
MessageFactory = Callable[..., Any]

T_OBSERVATIONS = "glamr_msgs/msg/PersonObservationArray"
T_CAMERA_MOTION = "glamr_msgs/msg/CameraMotion"
T_BODY_MOTION = "glamr_msgs/msg/BodyMotionArray"
T_TRAJECTORIES = "glamr_msgs/msg/TrajectoryArray"
T_HUMANS = "glamr_msgs/msg/HumanPoseArray"
T_POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
T_CAMERA_INFO = "sensor_msgs/msg/CameraInfo"


class MessageConversionError(InputDataError):
    """A message cannot be converted to or from the core types."""


def _rosbags_make(msgtype: str, **fields: Any) -> Any:
    from glamr_core.bagio import typestore

    return typestore().types[msgtype](**fields)


ROSBAGS: MessageFactory = _rosbags_make
"""Factory for rosbags message objects (what glamr_core.bagio writes)."""


def rclpy_factory() -> MessageFactory:
    """Factory for rclpy's generated message classes (imported on first use)."""

    classes: dict[str, Any] = {}

    def make(msgtype: str, **fields: Any) -> Any:
        cls = classes.get(msgtype)
        if cls is None:
            pkg, _, name = msgtype.split("/")
            cls = classes[msgtype] = getattr(importlib.import_module(f"{pkg}.msg"), name)
        return cls(**fields)

    return make


def _f32(x: Any, n: int | None, what: str) -> npt.NDArray[np.float32]:
    a = np.asarray(x, dtype=np.float64).reshape(-1)
    if n is not None and a.size != n:
        raise MessageConversionError(f"{what}: expected {n} values, got {a.size}")
    if not np.all(np.isfinite(a)):
        raise MessageConversionError(f"{what} contains NaN or inf; stage outputs must be finite")
    return a.astype(np.float32)


def _time(make: MessageFactory, stamp_ns: int) -> Any:
    return make("builtin_interfaces/msg/Time", sec=int(stamp_ns // 1_000_000_000),
                nanosec=int(stamp_ns % 1_000_000_000))  # fmt: skip


def _header(make: MessageFactory, stamp_ns: int, frame_id: str) -> Any:
    return make("std_msgs/msg/Header", stamp=_time(make, stamp_ns), frame_id=frame_id)


def stamp_ns_of(msg: Any) -> int:
    """``header.stamp`` of a message in ns."""
    return int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)


# -- observations --------------------------------------------------------------------------


def person_observation_to_msg(p: PersonObservation, make: MessageFactory = ROSBAGS) -> Any:
    """PersonObservation -> glamr_msgs/PersonObservation."""
    return make(
        "glamr_msgs/msg/PersonObservation",
        id=p.track_id,
        visible=bool(p.visible),
        confidence=float(p.confidence),
        bbox=_f32(p.bbox, 4, "bbox"),
        keypoint_format=int(p.keypoint_format),
        keypoints_2d=_f32(p.keypoints_2d, None, "keypoints_2d"),
        body_pose=_f32(p.body_pose, 69, "body_pose"),
        root_orient=_f32(p.root_orient, 3, "root_orient"),
        root_position=_f32(p.root_position, 3, "root_position"),
        betas=_f32(p.betas, NUM_BETAS, "betas"),
        joints_3d=_f32(p.joints_3d, 72, "joints_3d"),
    )


def _intrinsics_fields(k: CameraIntrinsics) -> dict[str, Any]:
    return {
        "intrinsics": np.array([k.fx, k.fy, k.cx, k.cy], dtype=np.float64),
        "width": int(k.width),
        "height": int(k.height),
    }


def observations_to_msg(
    frame: FrameObservations, frame_id: str = "camera", make: MessageFactory = ROSBAGS
) -> Any:
    """FrameObservations -> glamr_msgs/PersonObservationArray."""
    return make(
        T_OBSERVATIONS,
        header=_header(make, frame.stamp_ns, frame_id),
        frame_index=int(frame.frame_index),
        people=[person_observation_to_msg(p, make) for p in frame.people],
        **_intrinsics_fields(frame.intrinsics),
    )


def _arr(x: Any, n: int, what: str, shape: tuple[int, ...] | None = None) -> FloatArray:
    """A received array field as float64, size-checked (variable-size fields may be wrong)."""
    a = np.asarray(x, dtype=np.float64).reshape(-1)
    if a.size != n:
        raise MessageConversionError(f"{what}: expected {n} values, got {a.size}")
    return a.reshape(shape) if shape is not None else a


def _msg_intrinsics(msg: Any) -> CameraIntrinsics:
    vals = _arr(msg.intrinsics, 4, "intrinsics")
    fx, fy, cx, cy = (float(v) for v in vals)
    if not np.all(np.isfinite(vals)) or fx <= 0 or fy <= 0:
        raise MessageConversionError(f"intrinsics must be finite with fx, fy > 0, got {vals}")
    if int(msg.width) <= 0 or int(msg.height) <= 0:
        raise MessageConversionError(f"image size must be > 0, got {msg.width}x{msg.height}")
    return CameraIntrinsics(fx, fy, cx, cy, int(msg.width), int(msg.height))


def msg_to_person_observation(p: Any) -> PersonObservation:
    """glamr_msgs/PersonObservation -> PersonObservation (float64 arrays).

    Raises:
        MessageConversionError: wrong keypoint count or format, or NaN / inf in the pose fields
            of a visible observation (invisible ones may carry anything there).
    """
    kp = np.asarray(p.keypoints_2d, dtype=np.float64)
    if kp.size % 3:
        raise MessageConversionError(
            f"observation {p.id!r}: keypoints_2d has {kp.size} values, not a multiple of 3"
        )
    try:
        fmt = KeypointFormat(int(p.keypoint_format))
    except ValueError as err:
        raise MessageConversionError(
            f"observation {p.id!r}: unknown keypoint_format {p.keypoint_format}"
        ) from err
    if kp.size and kp.size // 3 != len(keypoint_names(fmt)):
        raise MessageConversionError(
            f"observation {p.id!r}: {kp.size // 3} keypoints, but {fmt.name} has "
            f"{len(keypoint_names(fmt))}"
        )
    obs = PersonObservation(
        track_id=str(p.id),
        visible=bool(p.visible),
        confidence=float(p.confidence),
        bbox=_arr(p.bbox, 4, "bbox"),
        keypoint_format=fmt,
        keypoints_2d=kp.reshape(-1, 3),
        body_pose=_arr(p.body_pose, 69, "body_pose", (23, 3)),
        root_orient=_arr(p.root_orient, 3, "root_orient"),
        root_position=_arr(p.root_position, 3, "root_position"),
        betas=_arr(p.betas, NUM_BETAS, "betas"),
        joints_3d=_arr(p.joints_3d, 72, "joints_3d", (24, 3)),
    )
    if obs.visible:
        for name in ("bbox", "keypoints_2d", "body_pose", "root_orient", "root_position",
                     "betas", "joints_3d"):  # fmt: skip
            if not np.all(np.isfinite(getattr(obs, name))):
                raise MessageConversionError(
                    f"visible observation {obs.track_id!r}: {name} contains NaN or inf"
                )
    return obs


def msg_to_observations(msg: Any) -> FrameObservations:
    """glamr_msgs/PersonObservationArray -> FrameObservations (float64 arrays)."""
    people = [msg_to_person_observation(p) for p in msg.people]
    _unique_ids([p.track_id for p in people], "PersonObservationArray")
    return FrameObservations(stamp_ns_of(msg), int(msg.frame_index), _msg_intrinsics(msg), people)


CENTRE_CODES: dict[str, int] = {"unknown": 0, "still": 1, "moved": 2}
"""CameraDelta.centre -> glamr_msgs/CameraMotion.centre (CENTRE_UNKNOWN / _STILL / _MOVED)."""
CENTRE_NAMES: dict[int, CentreMotion] = {0: "unknown", 1: "still", 2: "moved"}


def _share(x: float) -> float:
    """CameraMotion.parallax_fraction -> CameraDelta's (negative = not decided -> NaN)."""
    return x if x >= 0 else float("nan")


def camera_motion_to_msg(
    frame: FrameObservations, frame_id: str = "camera", make: MessageFactory = ROSBAGS
) -> Any:
    """The frame's camera_delta (or its absence: ``valid`` false) -> glamr_msgs/CameraMotion."""
    cd = frame.camera_delta
    q = np.array([0.0, 0.0, 0.0, 1.0])
    if cd is not None:
        q = np.asarray(geo.matrix_to_quaternion(np.asarray(cd.rotation, np.float64)))
        if not np.all(np.isfinite(q)):
            raise MessageConversionError("camera_delta.rotation contains NaN or inf")
    return make(
        T_CAMERA_MOTION,
        header=_header(make, frame.stamp_ns, frame_id),
        frame_index=int(frame.frame_index),
        valid=cd is not None,
        prev_stamp_ns=int(cd.prev_stamp_ns) if cd is not None else 0,
        rotation=q.astype(np.float64),
        inliers=int(cd.inliers) if cd is not None else 0,
        rms_px=float(cd.rms_px) if cd is not None else 0.0,
        centre=CENTRE_CODES[cd.centre] if cd is not None else 0,
        parallax_fraction=(float(cd.parallax_fraction)
                           if cd is not None and np.isfinite(cd.parallax_fraction) else -1.0),
    )


def msg_to_camera_delta(msg: Any) -> CameraDelta | None:
    """glamr_msgs/CameraMotion -> CameraDelta (None where ``valid`` is false).

    Raises:
        MessageConversionError: a valid message whose quaternion is not finite or not of unit
            length (1e-3)."""
    if not bool(msg.valid):
        return None
    q = _arr(msg.rotation, 4, "CameraMotion.rotation")
    n = float(np.linalg.norm(q)) if np.all(np.isfinite(q)) else float("nan")
    if not abs(n - 1.0) < 1e-3:
        raise MessageConversionError(
            f"CameraMotion.rotation must be a unit quaternion (x, y, z, w), got {q}"
        )
    R = np.asarray(geo.quaternion_to_matrix(q / n), np.float64)
    code = int(getattr(msg, "centre", 0))  # absent from messages of the older definition
    if code not in CENTRE_NAMES:
        raise MessageConversionError(f"CameraMotion.centre must be 0, 1 or 2, got {code}")
    return CameraDelta(R, int(msg.prev_stamp_ns), int(msg.inliers), float(msg.rms_px),
                       CENTRE_NAMES[code],
                       _share(float(getattr(msg, "parallax_fraction", -1.0))))  # fmt: skip


def _unique_ids(ids: list[str], what: str) -> None:
    if len(set(ids)) != len(ids):
        raise MessageConversionError(f"{what}: person ids must be unique per frame, got {ids}")


# -- body motion (stage II) and trajectories (stage III) -------------------------------------


def body_motion_to_msg(
    frame: FrameBodyMotion, frame_id: str = "camera", make: MessageFactory = ROSBAGS
) -> Any:
    """FrameBodyMotion -> glamr_msgs/BodyMotionArray."""
    return make(
        T_BODY_MOTION,
        header=_header(make, frame.stamp_ns, frame_id),
        frame_index=int(frame.frame_index),
        people=[_body_motion_msg(m, make) for m in frame.people],
        **_intrinsics_fields(frame.intrinsics),
    )


def _body_motion_msg(m: BodyMotion, make: MessageFactory) -> Any:
    return make(
        "glamr_msgs/msg/BodyMotion",
        observation=person_observation_to_msg(m.observation, make),
        infilled=bool(m.infilled),
        body_pose=_f32(m.body_pose, 69, "body_pose"),
        betas=_f32(m.betas, NUM_BETAS, "betas"),
    )


def _msg_body_motion(m: Any) -> BodyMotion:
    out = BodyMotion(
        observation=msg_to_person_observation(m.observation),
        infilled=bool(m.infilled),
        body_pose=_arr(m.body_pose, 69, "body_pose", (23, 3)),
        betas=_arr(m.betas, NUM_BETAS, "betas"),
    )
    if not (np.all(np.isfinite(out.body_pose)) and np.all(np.isfinite(out.betas))):
        raise MessageConversionError(f"body motion of {out.observation.track_id!r} has NaN/inf")
    return out


def msg_to_body_motion(msg: Any) -> FrameBodyMotion:
    """glamr_msgs/BodyMotionArray -> FrameBodyMotion (float64 arrays)."""
    people = [_msg_body_motion(m) for m in msg.people]
    _unique_ids([p.observation.track_id for p in people], "BodyMotionArray")
    return FrameBodyMotion(stamp_ns_of(msg), int(msg.frame_index), _msg_intrinsics(msg), people)


def trajectories_to_msg(
    frame: FrameTrajectories, frame_id: str = "camera", make: MessageFactory = ROSBAGS
) -> Any:
    """FrameTrajectories -> glamr_msgs/TrajectoryArray."""
    people = [
        make(
            "glamr_msgs/msg/Trajectory",
            motion=_body_motion_msg(t.motion, make),
            ego_trajectory=_f32(t.ego_trajectory, 11, "ego_trajectory"),
            root_orient=_f32(t.root_orient, 3, "root_orient"),
            root_position=_f32(t.root_position, 3, "root_position"),
        )
        for t in frame.people
    ]
    return make(
        T_TRAJECTORIES,
        header=_header(make, frame.stamp_ns, frame_id),
        frame_index=int(frame.frame_index),
        people=people,
        **_intrinsics_fields(frame.intrinsics),
    )


def msg_to_trajectories(msg: Any) -> FrameTrajectories:
    """glamr_msgs/TrajectoryArray -> FrameTrajectories (float64 arrays)."""
    people = []
    for t in msg.people:
        pt = PersonTrajectory(
            motion=_msg_body_motion(t.motion),
            ego_trajectory=_arr(t.ego_trajectory, 11, "ego_trajectory"),
            root_orient=_arr(t.root_orient, 3, "root_orient"),
            root_position=_arr(t.root_position, 3, "root_position"),
        )
        for name in ("ego_trajectory", "root_orient", "root_position"):
            if not np.all(np.isfinite(getattr(pt, name))):
                raise MessageConversionError(
                    f"trajectory of {pt.motion.observation.track_id!r}: {name} has NaN/inf"
                )
        people.append(pt)
    _unique_ids([p.motion.observation.track_id for p in people], "TrajectoryArray")
    return FrameTrajectories(stamp_ns_of(msg), int(msg.frame_index), _msg_intrinsics(msg), people)


def camera_info_msg(
    intr: CameraIntrinsics, stamp_ns: int, frame_id: str = "camera", make: MessageFactory = ROSBAGS
) -> Any:
    """sensor_msgs/CameraInfo of a distortion-free pinhole camera."""
    K = intr.matrix()
    P = np.zeros((3, 4))
    P[:, :3] = K
    return make(
        T_CAMERA_INFO,
        header=_header(make, stamp_ns, frame_id),
        height=int(intr.height),
        width=int(intr.width),
        distortion_model="plumb_bob",
        d=np.zeros(5, dtype=np.float64),
        k=K.reshape(-1).astype(np.float64),
        r=np.eye(3).reshape(-1),
        p=P.reshape(-1),
        binning_x=0,
        binning_y=0,
        roi=make(
            "sensor_msgs/msg/RegionOfInterest",
            x_offset=0,
            y_offset=0,
            height=0,
            width=0,
            do_rectify=False,
        ),
    )


def camera_info_to_intrinsics(msg: Any) -> CameraIntrinsics:
    """sensor_msgs/CameraInfo -> CameraIntrinsics (distortion ignored)."""
    k = np.asarray(msg.k, dtype=np.float64)
    return CameraIntrinsics(float(k[0]), float(k[4]), float(k[2]), float(k[5]),
                            int(msg.width), int(msg.height))  # fmt: skip


_QUAT_CACHE: dict[bytes, tuple[float, float, float, float]] = {}
_QUAT_CACHE_SIZE = 64
_QUAT_LOCK = threading.Lock()


def _matrix_to_quaternion(m: FloatArray) -> tuple[float, float, float, float]:
    """geo.matrix_to_quaternion of one (3, 3) rotation in plain numpy (Shepperd's method, the
    same branch choice; equal to 1e-15): the torch path costs about 0.3 ms of dispatch per
    call, and every person's body_<id> TF needs one per frame."""
    m00, m01, m02 = m[0]
    m10, m11, m12 = m[1]
    m20, m21, m22 = m[2]
    four = np.array([1.0 + m00 + m11 + m22, 1.0 + m00 - m11 - m22,
                     1.0 - m00 + m11 - m22, 1.0 - m00 - m11 + m22])  # fmt: skip
    q_abs = np.sqrt(np.maximum(four, 0.0))
    cand = np.array([
        [four[0] if four[0] > 0 else 0.0, m21 - m12, m02 - m20, m10 - m01],
        [m21 - m12, four[1] if four[1] > 0 else 0.0, m10 + m01, m02 + m20],
        [m02 - m20, m10 + m01, four[2] if four[2] > 0 else 0.0, m12 + m21],
        [m10 - m01, m20 + m02, m21 + m12, four[3] if four[3] > 0 else 0.0],
    ])  # fmt: skip
    i = int(np.argmax(q_abs))
    wxyz = cand[i] / (2.0 * max(float(q_abs[i]), 0.1))
    if wxyz[0] < 0:
        wxyz = -wxyz
    wxyz = wxyz / max(float(np.sqrt(wxyz @ wxyz)), 1e-12)
    return float(wxyz[1]), float(wxyz[2]), float(wxyz[3]), float(wxyz[0])


def _quaternion(R: FloatArray) -> tuple[float, float, float, float]:
    """geo.matrix_to_quaternion of one (3, 3) float64 rotation, remembered for the last
    :data:`_QUAT_CACHE_SIZE` matrices: a frame's camera pose goes out as a PoseStamped, on /tf
    and in the path, and each conversion is about 0.3 ms of torch dispatch."""
    key = np.ascontiguousarray(R, dtype=np.float64).tobytes()
    q = _QUAT_CACHE.get(key)
    if q is None:
        q = _matrix_to_quaternion(np.asarray(R, dtype=np.float64))
        with _QUAT_LOCK:  # composed mode: several nodes' threads
            if len(_QUAT_CACHE) >= _QUAT_CACHE_SIZE:
                _QUAT_CACHE.pop(next(iter(_QUAT_CACHE)))  # the oldest
            _QUAT_CACHE[key] = q
    return q


# -- world poses -----------------------------------------------------------------------------


def pose_stamped_msg(
    T_world_cam: FloatArray, stamp_ns: int, frame_id: str = "world", make: MessageFactory = ROSBAGS
) -> Any:
    """(4, 4) T_world_cam -> geometry_msgs/PoseStamped in ``frame_id``."""
    T = np.asarray(T_world_cam, dtype=np.float64)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise MessageConversionError(
            f"camera pose must be a finite (4, 4) matrix (no NaN / inf), got shape {T.shape}"
        )
    q = _quaternion(T[:3, :3])
    pose = make(
        "geometry_msgs/msg/Pose",
        position=make("geometry_msgs/msg/Point", x=float(T[0, 3]), y=float(T[1, 3]),
                      z=float(T[2, 3])),
        orientation=make("geometry_msgs/msg/Quaternion", x=float(q[0]), y=float(q[1]),
                         z=float(q[2]), w=float(q[3])),
    )  # fmt: skip
    return make(T_POSE_STAMPED, header=_header(make, stamp_ns, frame_id), pose=pose)


def pose_stamped_to_matrix(msg: Any) -> FloatArray:
    """geometry_msgs/PoseStamped -> (4, 4)."""
    p, o = msg.pose.position, msg.pose.orientation
    R = geo.quaternion_to_matrix(np.array([o.x, o.y, o.z, o.w], dtype=np.float64))
    return np.asarray(geo.make_transform(R, np.array([p.x, p.y, p.z], dtype=np.float64)))


def pose_stamped_msgs(
    T_world_cam: FloatArray,
    stamps_ns: list[int],
    frame_id: str = "world",
    make: MessageFactory = ROSBAGS,
) -> list[Any]:
    """Many poses at once (one batched rotation conversion): (N, 4, 4) -> N PoseStamped."""
    T = np.asarray(T_world_cam, dtype=np.float64)
    if T.ndim != 3 or T.shape[1:] != (4, 4) or len(T) != len(stamps_ns):
        raise MessageConversionError(
            f"need (N, 4, 4) poses and N stamps, got {T.shape} and {len(stamps_ns)}"
        )
    if not np.all(np.isfinite(T)):
        raise MessageConversionError("camera poses contain NaN or inf")
    q = np.asarray(geo.matrix_to_quaternion(T[:, :3, :3])) if len(T) else np.zeros((0, 4))
    out = []
    for i, stamp in enumerate(stamps_ns):
        pose = make(
            "geometry_msgs/msg/Pose",
            position=make("geometry_msgs/msg/Point", x=float(T[i, 0, 3]), y=float(T[i, 1, 3]),
                          z=float(T[i, 2, 3])),
            orientation=make("geometry_msgs/msg/Quaternion", x=float(q[i, 0]), y=float(q[i, 1]),
                             z=float(q[i, 2]), w=float(q[i, 3])),
        )  # fmt: skip
        out.append(make(T_POSE_STAMPED, header=_header(make, stamp, frame_id), pose=pose))
    return out


def pose_stamped_to_matrices(msgs: list[Any]) -> FloatArray:
    """Many geometry_msgs/PoseStamped -> (N, 4, 4) (one batched rotation conversion)."""
    if not msgs:
        return np.zeros((0, 4, 4))
    p = np.array([[m.pose.position.x, m.pose.position.y, m.pose.position.z] for m in msgs])
    o = np.array([[m.pose.orientation.x, m.pose.orientation.y, m.pose.orientation.z,
                   m.pose.orientation.w] for m in msgs], dtype=np.float64)  # fmt: skip
    return np.asarray(geo.make_transform(geo.quaternion_to_matrix(o), p))


def humans_to_msg(
    frame: FrameWorldPoses, frame_id: str = "world", make: MessageFactory = ROSBAGS
) -> Any:
    """FrameWorldPoses -> glamr_msgs/HumanPoseArray (the camera pose goes separately, see
    :func:`pose_stamped_msg`)."""
    humans = [
        make(
            "glamr_msgs/msg/HumanPose",
            id=h.track_id,
            observed=bool(h.observed),
            confidence=float(h.confidence),
            body_pose=_f32(h.body_pose, 69, "body_pose"),
            root_orient=_f32(h.root_orient, 3, "root_orient"),
            root_position=_f32(h.root_position, 3, "root_position"),
            betas=_f32(h.betas, NUM_BETAS, "betas"),
            joints=_f32(h.joints, 72, "joints"),
            **_planner_fields(h),
        )
        for h in frame.humans
    ]
    return make(
        T_HUMANS,
        header=_header(make, frame.stamp_ns, frame_id),
        frame_index=int(frame.frame_index),
        committed=bool(frame.committed),
        humans=humans,
    )


_UNKNOWN_COVARIANCE = np.array([-1.0] + [0.0] * 8)


def _planner_fields(h: HumanPose) -> dict[str, Any]:
    """HumanPose.msg's fields of glamr_msgs 0.2.0 (velocity, position_covariance,
    time_since_seen); the unknown markers of the .msg where the core value is None."""
    v = np.zeros(3, np.float32) if h.velocity is None else _f32(h.velocity, 3, "velocity")
    if h.position_covariance is None:
        cov = _UNKNOWN_COVARIANCE.copy()
    else:
        cov = np.asarray(h.position_covariance, np.float64).reshape(-1)
        if cov.size != 9 or not np.all(np.isfinite(cov)):
            raise MessageConversionError("position_covariance: expected 9 finite values")
    seen = -1.0 if h.time_since_seen is None else float(h.time_since_seen)
    return {"velocity": v, "position_covariance": cov, "time_since_seen": seen}


def _msg_planner_fields(h: Any) -> dict[str, Any]:
    """The fields of :func:`_planner_fields` back; None for what the message marks unknown, and
    for a message of glamr_msgs 0.1.0 (a bag recorded before they existed)."""
    v = getattr(h, "velocity", None)
    cov = getattr(h, "position_covariance", None)
    seen = getattr(h, "time_since_seen", None)
    c = None if cov is None else np.asarray(cov, np.float64)
    return {
        "velocity": None if v is None else np.asarray(v, np.float64),
        "position_covariance": None if c is None or c[0] < 0 else c.reshape(3, 3),
        "time_since_seen": None if seen is None or seen < 0 else float(seen),
    }


def msg_to_humans(msg: Any) -> list[HumanPose]:
    """glamr_msgs/HumanPoseArray -> list of HumanPose (float64 arrays); a message of
    glamr_msgs 0.1.0 gives None for the planner fields added in 0.2.0."""
    return [
        HumanPose(
            track_id=str(h.id),
            observed=bool(h.observed),
            confidence=float(h.confidence),
            body_pose=np.asarray(h.body_pose, dtype=np.float64).reshape(23, 3),
            root_orient=np.asarray(h.root_orient, dtype=np.float64),
            root_position=np.asarray(h.root_position, dtype=np.float64),
            betas=np.asarray(h.betas, dtype=np.float64),
            joints=np.asarray(h.joints, dtype=np.float64).reshape(24, 3),
            **_msg_planner_fields(h),
        )
        for h in msg.humans
    ]


def msgs_to_world_poses(humans_msg: Any, camera_msg: Any | None) -> FrameWorldPoses:
    """HumanPoseArray (+ PoseStamped T_world_cam, or None -> identity) -> FrameWorldPoses."""
    T = np.eye(4) if camera_msg is None else pose_stamped_to_matrix(camera_msg)
    return FrameWorldPoses(
        stamp_ns_of(humans_msg),
        int(humans_msg.frame_index),
        bool(humans_msg.committed),
        T,
        msg_to_humans(humans_msg),
    )


# -- outputs for robots and viewers: TF, path, markers, REP-155 --------------------------------


def _pose_fields(make: MessageFactory, T: FloatArray) -> tuple[Any, Any]:
    T = np.asarray(T, dtype=np.float64)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise MessageConversionError(f"a pose must be a finite (4, 4) matrix, got {T.shape}")
    q = _quaternion(T[:3, :3])
    quat = make("geometry_msgs/msg/Quaternion", x=float(q[0]), y=float(q[1]), z=float(q[2]),
                w=float(q[3]))  # fmt: skip
    return T[:3, 3], quat


def transform_stamped_msg(
    T_parent_child: FloatArray, stamp_ns: int, parent: str, child: str,
    make: MessageFactory = ROSBAGS,
) -> Any:  # fmt: skip
    """(4, 4) T_parent_child -> geometry_msgs/TransformStamped (parent = header.frame_id)."""
    t, quat = _pose_fields(make, T_parent_child)
    return make(
        "geometry_msgs/msg/TransformStamped",
        header=_header(make, stamp_ns, parent),
        child_frame_id=child,
        transform=make(
            "geometry_msgs/msg/Transform",
            translation=make("geometry_msgs/msg/Vector3", x=float(t[0]), y=float(t[1]),
                             z=float(t[2])),
            rotation=quat,
        ),
    )  # fmt: skip


def feed_tf(buffer: TfBuffer, msg: Any, static: bool = False,
            skip: Container[tuple[str, str]] = frozenset()) -> int:  # fmt: skip
    """Add every transform of a tf2_msgs/TFMessage (rclpy or rosbags) to a
    glamr_core.tf_buffer.TfBuffer, except the (parent, child) pairs in ``skip`` (a node's own
    outputs). Returns how many were added; raises MessageConversionError naming the first
    malformed one (the others are still added)."""
    n, bad = 0, None
    for ts in msg.transforms:
        parent, child = str(ts.header.frame_id), str(ts.child_frame_id)
        if (parent, child) in skip:
            continue
        tr, q = ts.transform.translation, ts.transform.rotation
        try:
            buffer.set_transform(parent, child, stamp_ns_of(ts),
                                 np.array([tr.x, tr.y, tr.z]), np.array([q.x, q.y, q.z, q.w]),
                                 static)  # fmt: skip
            n += 1
        except InputDataError as err:
            bad = bad or err
    if bad is not None:
        raise MessageConversionError(f"TFMessage: {bad}") from bad
    return n


def rep155_id(track_id: str) -> str:
    """The id under which a person appears in REP-155 topics (/humans/bodies/<id>/...): the
    track id if it is a valid ROS name token, else with invalid characters replaced by '_' and
    a leading 'b' where it starts with a digit (stage I's numeric ids: '3' -> 'b3')."""
    safe = "".join(c if (c.isascii() and (c.isalnum() or c == "_")) else "_" for c in track_id)
    if not safe or not safe[0].isalpha():
        safe = "b" + safe
    return safe


def body_frame_id(track_id: str) -> str:
    """TF frame of a person (REP-155): ``body_<id>``."""
    return f"body_{track_id}"


def body_frame_pose(h: HumanPose) -> FloatArray:
    """(4, 4) T_world_body of a person: origin between the hips (the mean of the SMPL hip
    joints), x forward (the body's facing direction projected on the ground), z up (REP-103)."""
    j = np.asarray(h.joints, dtype=np.float64)
    origin = 0.5 * (j[1] + j[2])
    # geo.heading / geo.rotation_z in numpy (one person: torch's dispatch would dominate)
    R = _aa_to_matrix(np.asarray(h.root_orient, dtype=np.float64))
    yaw = float(np.arctan2(R[1, 2] - R[0, 0], R[0, 2] + R[1, 0]))
    c, s = np.cos(yaw), np.sin(yaw)
    T = np.eye(4)
    T[:2, :2] = ((c, -s), (s, c))
    T[:3, 3] = origin
    return T


def tf_message(
    frame: FrameWorldPoses, world_frame: str = "world", camera_frame: str | None = "camera",
    make: MessageFactory = ROSBAGS, sensor_frame: str | None = None,
) -> Any:  # fmt: skip
    """tf2_msgs/TFMessage with world -> camera (T_world_cam; not when ``camera_frame`` is None:
    a robot's camera already has a parent, REP-105) and world -> body_<id> per person, or with
    ``sensor_frame`` (the images' frame) sensor -> body_<id> (REP-155's parent)."""
    tfs = [] if camera_frame is None else [
        transform_stamped_msg(frame.T_world_cam, frame.stamp_ns, world_frame, camera_frame, make)
    ]  # fmt: skip
    parent, T_parent_world = world_frame, np.eye(4)
    if sensor_frame is not None:
        parent, T_parent_world = sensor_frame, geo.invert_transform(frame.T_world_cam)
    for h in frame.humans:
        tfs.append(transform_stamped_msg(T_parent_world @ body_frame_pose(h), frame.stamp_ns,
                                         parent, body_frame_id(h.track_id), make))  # fmt: skip
    return make("tf2_msgs/msg/TFMessage", transforms=tfs)


def path_msg(
    poses: list[tuple[int, FloatArray]], frame_id: str = "world", make: MessageFactory = ROSBAGS
) -> Any:
    """nav_msgs/Path of ``(stamp_ns, T_world_cam (4, 4))`` pairs (header stamp = the last)."""
    stamped = [pose_stamped_msg(T, s, frame_id, make) for s, T in poses]
    last = poses[-1][0] if poses else 0
    return make("nav_msgs/msg/Path", header=_header(make, last, frame_id), poses=stamped)


# -- nav_msgs/Path as CDR, built incrementally ----------------------------------------------
# A camera path holds the last N (default 1000) poses and goes out once per frame: building and
# serialising N PoseStamped objects per frame costs O(N) Python work (26 ms for 1000 poses on
# this machine), so the optimizer node keeps each pose's CDR bytes and joins them. Plain CDR
# (XCDR1, little endian, as rmw_fastrtps): primitives aligned to their size relative to the
# payload after the 4-byte encapsulation header, so a pose's bytes depend only on the offset
# at which it starts modulo 8 (kept for both possible 4-aligned offsets).

_CDR_LE = b"\x00\x01\x00\x00"


def _cdr_header(stamp_ns: int, frame_id: str, offset: int) -> bytes:
    """std_msgs/Header at payload ``offset`` (4-aligned): stamp, frame_id string."""
    import struct

    name = frame_id.encode() + b"\x00"
    sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
    return struct.pack("<iII", sec, nsec, len(name)) + name


def _pad(offset: int, align: int) -> bytes:
    return b"\x00" * (-offset % align)


class PathCdr:
    """The serialised nav_msgs/Path of the last ``maxlen`` poses (None: all), bytes equal to
    ``rclpy.serialization.serialize_message(path_msg(...))`` of the same poses.

    ``append(pose_msg)`` takes a geometry_msgs/PoseStamped (either flavour; its own header
    stamp and frame_id), ``cdr(frame_id)`` gives the Path with the last pose's stamp, ready for
    ``Publisher.publish(bytes)``.
    """

    def __init__(self, maxlen: int | None = None) -> None:
        from collections import deque

        self._parts: deque[tuple[bytes, bytes]] = deque(maxlen=maxlen)
        self._last_stamp = 0

    def __len__(self) -> int:
        return len(self._parts)

    def append(self, pose_msg: Any) -> None:
        import struct

        st, p, o = pose_msg.header.stamp, pose_msg.pose.position, pose_msg.pose.orientation
        stamp = int(st.sec) * 1_000_000_000 + int(st.nanosec)
        values = struct.pack("<7d", p.x, p.y, p.z, o.x, o.y, o.z, o.w)
        parts = []
        for start in (0, 4):  # the pose's offset modulo 8
            head = _cdr_header(stamp, pose_msg.header.frame_id, start)
            parts.append(head + _pad(start + len(head), 8) + values)
        self._parts.append((parts[0], parts[1]))
        self._last_stamp = stamp

    def cdr(self, frame_id: str) -> bytes:
        import struct

        head = _cdr_header(self._last_stamp, frame_id, 0)
        out = [_CDR_LE, head, _pad(len(head), 4), struct.pack("<I", len(self._parts))]
        offset = len(head) + len(out[2]) + 4
        for even, odd in self._parts:
            part = even if offset % 8 == 0 else odd
            out.append(part)
            offset += len(part)
        return b"".join(out)


#: Bones drawn for a skeleton marker: (child, parent) pairs of the SMPL tree.
SKELETON_BONES: tuple[tuple[int, int], ...] = tuple(
    (j, p) for j, p in enumerate(SMPL_PARENTS) if p >= 0
)


def _colour(track_id: str, make: MessageFactory, alpha: float) -> Any:
    import zlib

    h = (zlib.crc32(track_id.encode()) % 360) / 360.0
    import colorsys

    r, g, b = colorsys.hsv_to_rgb(h, 0.8, 0.95)
    return make("std_msgs/msg/ColorRGBA", r=float(r), g=float(g), b=float(b), a=float(alpha))


def _point(make: MessageFactory, x: FloatArray) -> Any:
    return make("geometry_msgs/msg/Point", x=float(x[0]), y=float(x[1]), z=float(x[2]))


def skeleton_markers_msg(
    frame: FrameWorldPoses, frame_id: str = "world", lifetime_s: float = 0.0,
    make: MessageFactory = ROSBAGS,
) -> Any:  # fmt: skip
    """visualization_msgs/MarkerArray: per person a LINE_LIST of the SMPL bones (namespace
    ``skeleton``, id = index in a stable per-id hash) and a TEXT label; a DELETEALL first so that
    people who left disappear. Infilled (not observed) people are drawn half transparent."""
    header = _header(make, frame.stamp_ns, frame_id)
    identity = make("geometry_msgs/msg/Pose",
                    position=make("geometry_msgs/msg/Point", x=0.0, y=0.0, z=0.0),
                    orientation=make("geometry_msgs/msg/Quaternion", x=0.0, y=0.0, z=0.0,
                                     w=1.0))  # fmt: skip
    sec, nsec = divmod(int(lifetime_s * 1e9), 1_000_000_000)
    life = make("builtin_interfaces/msg/Duration", sec=int(sec), nanosec=int(nsec))

    def marker(ns: str, mid: int, mtype: int, action: int, **kw: Any) -> Any:
        fields: dict[str, Any] = {
            "header": header, "ns": ns, "id": mid, "type": mtype, "action": action,
            "pose": identity,
            "scale": make("geometry_msgs/msg/Vector3", x=0.03, y=0.03, z=0.03),
            "color": make("std_msgs/msg/ColorRGBA", r=1.0, g=1.0, b=1.0, a=1.0),
            "lifetime": life, "frame_locked": False, "points": [], "colors": [], "text": "",
            "mesh_resource": "", "mesh_use_embedded_materials": False,
            "texture_resource": "",
            "texture": make("sensor_msgs/msg/CompressedImage",
                            header=_header(make, 0, ""), format="", data=np.zeros(0, np.uint8)),
            "uv_coordinates": [],
            "mesh_file": make("visualization_msgs/msg/MeshFile", filename="",
                              data=np.zeros(0, np.uint8)),
        }  # fmt: skip
        fields.update(kw)
        return make("visualization_msgs/msg/Marker", **fields)

    LINE_LIST, TEXT, ADD, DELETEALL = 5, 9, 0, 3
    markers = [marker("", 0, 0, DELETEALL)]
    for k, h in enumerate(frame.humans):
        j = np.asarray(h.joints, dtype=np.float64)
        alpha = 1.0 if h.observed else 0.45
        jl = j.tolist()
        pts = [make("geometry_msgs/msg/Point", x=jl[a][0], y=jl[a][1], z=jl[a][2])
               for bone in SKELETON_BONES for a in bone]  # fmt: skip
        markers.append(marker("skeleton", k, LINE_LIST, ADD, points=pts,
                              color=_colour(h.track_id, make, alpha)))  # fmt: skip
        head = j[15] + np.array([0.0, 0.0, 0.25])
        label_pose = make("geometry_msgs/msg/Pose", position=_point(make, head),
                          orientation=make("geometry_msgs/msg/Quaternion", x=0.0, y=0.0, z=0.0,
                                           w=1.0))  # fmt: skip
        markers.append(marker("label", k, TEXT, ADD, pose=label_pose, text=h.track_id,
                              scale=make("geometry_msgs/msg/Vector3", x=0.0, y=0.0, z=0.2),
                              color=_colour(h.track_id, make, alpha)))  # fmt: skip
    return make("visualization_msgs/msg/MarkerArray", markers=markers)


JOINT_STATE_AXES = ("z", "x", "y")
"""Per SMPL joint, three revolute angles applied in this order (intrinsic Z, X, Y: the BVH
export's convention, glamr_core.export.axes.matrix_to_euler_zxy)."""
JOINT_STATE_NAMES: tuple[str, ...] = tuple(
    f"{j}_r{a}" for j in SMPL_JOINT_NAMES[1:] for a in JOINT_STATE_AXES
)
"""The 69 names of /humans/bodies/<id>/joint_states: ``<smpl joint>_rz``, ``_rx``, ``_ry`` for
joints 1-23 in SMPL order (glamr_core.types.SMPL_JOINT_NAMES)."""


def joint_state_msg(h: HumanPose, stamp_ns: int, frame_id: str,
                    make: MessageFactory = ROSBAGS) -> Any:  # fmt: skip
    """REP-155 /humans/bodies/<id>/joint_states (sensor_msgs/JointState): the SMPL body pose
    (joints 1-23, each relative to its parent in SMPL's body frame: x = the body's left, y up,
    z forward) as three angles per joint (radians, :data:`JOINT_STATE_NAMES`): the joint's
    rotation is ``Rz(rz) @ Rx(rx) @ Ry(ry)``. No velocity or effort."""
    from glamr_core.export.axes import matrix_to_euler_zxy

    R = _aa_to_matrix(np.asarray(h.body_pose, np.float64).reshape(23, 3))
    ang = np.asarray(matrix_to_euler_zxy(R), np.float64).reshape(-1)
    return make("sensor_msgs/msg/JointState", header=_header(make, stamp_ns, frame_id),
                name=list(JOINT_STATE_NAMES), position=ang, velocity=np.zeros(0),
                effort=np.zeros(0))  # fmt: skip


def ids_list_msg(
    ids: list[str], stamp_ns: int, frame_id: str = "camera", make: MessageFactory = ROSBAGS
) -> Any:
    """hri_msgs/IdsList (REP-155 /humans/bodies/tracked)."""
    return make("hri_msgs/msg/IdsList", header=_header(make, stamp_ns, frame_id), ids=list(ids))


def roi_msg(
    obs: PersonObservation, intr: CameraIntrinsics, stamp_ns: int, frame_id: str = "camera",
    make: MessageFactory = ROSBAGS,
) -> Any:  # fmt: skip
    """hri_msgs/NormalizedRegionOfInterest2D of an observation's box (clipped to [0, 1])."""
    b = np.asarray(obs.bbox, dtype=np.float64)
    x0, x1 = np.clip([b[0] / intr.width, b[2] / intr.width], 0.0, 1.0)
    y0, y1 = np.clip([b[1] / intr.height, b[3] / intr.height], 0.0, 1.0)
    return make("hri_msgs/msg/NormalizedRegionOfInterest2D",
                header=_header(make, stamp_ns, frame_id), xmin=float(x0), ymin=float(y0),
                xmax=float(x1), ymax=float(y1),
                c=float(np.clip(obs.confidence, 0.0, 1.0)))  # fmt: skip


def openpose18_keypoints(obs: PersonObservation) -> FloatArray:
    """(18, 3) OpenPose-18 (REP-155 order) u, v pixels + confidence from an observation's
    keypoints (COCO-17: neck = midpoint of the shoulders with the smaller confidence; SMPL-24
    and BlazePose-33 by keypoint name where the name exists, else confidence 0)."""
    kp = np.asarray(obs.keypoints_2d, dtype=np.float64).reshape(-1, 3)
    names = keypoint_names(obs.keypoint_format)
    if obs.keypoint_format == KeypointFormat.OPENPOSE18:
        return kp.copy()
    idx = {n: i for i, n in enumerate(names)}
    out = np.zeros((18, 3))
    for k, n in enumerate(OPENPOSE18_NAMES):
        if n in idx and idx[n] < len(kp):
            out[k] = kp[idx[n]]
    if "neck" not in idx and "left_shoulder" in idx and "right_shoulder" in idx:
        a, b = kp[idx["left_shoulder"]], kp[idx["right_shoulder"]]
        out[1] = [0.5 * (a[0] + b[0]), 0.5 * (a[1] + b[1]), min(a[2], b[2])]
    return out


def skeleton2d_msg(
    obs: PersonObservation, intr: CameraIntrinsics, stamp_ns: int, frame_id: str = "camera",
    make: MessageFactory = ROSBAGS,
) -> Any:  # fmt: skip
    """hri_msgs/Skeleton2D: 18 OpenPose points, x = u / width, y = v / height, c."""
    kp = openpose18_keypoints(obs)
    kp[:, 0] /= intr.width  # one clip of the array, not 54 scalar ones: the same values
    kp[:, 1] /= intr.height
    pts = [
        make("hri_msgs/msg/NormalizedPointOfInterest2D", x=x, y=y, c=c)
        for x, y, c in np.clip(kp, 0.0, 1.0).tolist()
    ]
    return make("hri_msgs/msg/Skeleton2D", header=_header(make, stamp_ns, frame_id), skeleton=pts)
