"""glamr_core.msgconv: core types <-> glamr_msgs round trips (rosbags flavour, through CDR)."""

from __future__ import annotations

import numpy as np
import pytest

from glamr_core import geometry as geo
from glamr_core import msgconv as C
from glamr_core.bagio import typestore
from glamr_core.types import (
    CameraIntrinsics,
    FrameObservations,
    FrameWorldPoses,
    HumanPose,
    KeypointFormat,
    PersonObservation,
)


def _cdr(msg: object, msgtype: str) -> object:
    ts = typestore()
    return ts.deserialize_cdr(ts.serialize_cdr(msg, msgtype), msgtype)


def test_observations_round_trip() -> None:
    rng = np.random.default_rng(0)
    intr = CameraIntrinsics(1000.0, 1001.0, 639.5, 359.5, 1280, 720)
    p = PersonObservation(
        track_id="p3", visible=True, confidence=0.75, bbox=np.array([1.0, 2.0, 300.0, 400.0]),
        keypoint_format=KeypointFormat.COCO17, keypoints_2d=rng.normal(size=(17, 3)),
        body_pose=rng.normal(size=(23, 3)), root_orient=rng.normal(size=3),
        root_position=rng.normal(size=3), betas=rng.normal(size=10),
        joints_3d=rng.normal(size=(24, 3)),
    )  # fmt: skip
    frame = FrameObservations(1_700_000_000_123_456_789, 42, intr, [p])
    back = C.msg_to_observations(_cdr(C.observations_to_msg(frame), C.T_OBSERVATIONS))
    assert back.stamp_ns == frame.stamp_ns and back.frame_index == 42
    assert back.intrinsics == intr
    q = back.people[0]
    assert q.track_id == "p3" and q.visible and q.keypoint_format == KeypointFormat.COCO17
    for name in ("bbox", "keypoints_2d", "body_pose", "root_orient", "root_position", "betas",
                 "joints_3d"):  # fmt: skip
        np.testing.assert_allclose(getattr(q, name), getattr(p, name), rtol=1e-6, atol=1e-6)


def test_world_poses_and_camera_round_trip() -> None:
    rng = np.random.default_rng(1)
    R = geo.axis_angle_to_matrix(rng.normal(size=3))
    T = np.asarray(geo.make_transform(R, rng.normal(size=3)))
    h = HumanPose("a", False, 0.5, rng.normal(size=(23, 3)), rng.normal(size=3),
                  rng.normal(size=3), rng.normal(size=10), rng.normal(size=(24, 3)))  # fmt: skip
    frame = FrameWorldPoses(5_000_000_001, 7, True, T, [h])
    hm = _cdr(C.humans_to_msg(frame), C.T_HUMANS)
    cm = _cdr(C.pose_stamped_msg(T, frame.stamp_ns), C.T_POSE_STAMPED)
    back = C.msgs_to_world_poses(hm, cm)
    assert back.stamp_ns == frame.stamp_ns and back.committed and back.frame_index == 7
    np.testing.assert_allclose(back.T_world_cam, T, atol=1e-12)
    np.testing.assert_allclose(back.humans[0].joints, h.joints, atol=1e-6)
    assert back.humans[0].track_id == "a" and not back.humans[0].observed


def test_camera_info_round_trip() -> None:
    intr = CameraIntrinsics(800.0, 810.0, 320.0, 240.0, 640, 480)
    msg = _cdr(C.camera_info_msg(intr, 10), C.T_CAMERA_INFO)
    assert C.camera_info_to_intrinsics(msg) == intr


def test_bad_values_are_refused() -> None:
    h = HumanPose("a", True, 1.0, np.zeros((22, 3)), np.zeros(3), np.zeros(3), np.zeros(10),
                  np.zeros((24, 3)))  # fmt: skip
    with pytest.raises(C.MessageConversionError, match="69"):
        C.humans_to_msg(FrameWorldPoses(0, 0, True, np.eye(4), [h]))
    with pytest.raises(C.MessageConversionError, match="NaN"):
        C.pose_stamped_msg(np.full((4, 4), np.nan), 0)


def test_batched_camera_poses_match_single() -> None:
    rng = np.random.default_rng(2)
    Ts = np.stack([geo.make_transform(geo.axis_angle_to_matrix(rng.normal(size=3)),
                                      rng.normal(size=3)) for _ in range(5)])  # fmt: skip
    msgs = [_cdr(m, C.T_POSE_STAMPED) for m in C.pose_stamped_msgs(Ts, list(range(5)))]
    np.testing.assert_allclose(C.pose_stamped_to_matrices(msgs), Ts, atol=1e-12)
    for m, T in zip(msgs, Ts, strict=True):
        np.testing.assert_allclose(C.pose_stamped_to_matrix(m), T, atol=1e-12)
    assert [C.stamp_ns_of(m) for m in msgs] == list(range(5))


def test_planner_fields_round_trip_and_unknown_markers() -> None:
    """glamr_msgs 0.2.0: velocity, position_covariance, time_since_seen through CDR; None goes
    out as the .msg's unknown markers (covariance[0] = -1, time_since_seen = -1) and back."""
    rng = np.random.default_rng(3)
    A = rng.normal(size=(3, 3))
    cov = A @ A.T
    base = (rng.normal(size=(23, 3)), rng.normal(size=3), rng.normal(size=3),
            rng.normal(size=10), rng.normal(size=(24, 3)))  # fmt: skip
    known = HumanPose("a", True, 0.9, *base, velocity=np.array([0.4, -1.2, 0.05]),
                      position_covariance=cov, time_since_seen=1.5)  # fmt: skip
    unknown = HumanPose("b", False, 0.5, *base)
    msg = C.humans_to_msg(FrameWorldPoses(9, 1, True, np.eye(4), [known, unknown]))
    raw = msg.humans[1]
    assert raw.position_covariance[0] == -1.0 and raw.time_since_seen == -1.0
    a, b = C.msg_to_humans(_cdr(msg, C.T_HUMANS))
    np.testing.assert_allclose(a.velocity, [0.4, -1.2, 0.05], rtol=1e-6)
    np.testing.assert_allclose(a.position_covariance, cov, rtol=1e-12)
    assert a.time_since_seen == 1.5
    assert b.position_covariance is None and b.time_since_seen is None
    np.testing.assert_array_equal(b.velocity, np.zeros(3))
    bad = HumanPose("c", True, 1.0, *base, position_covariance=np.full((3, 3), np.nan))
    with pytest.raises(C.MessageConversionError, match="position_covariance"):
        C.humans_to_msg(FrameWorldPoses(0, 0, True, np.eye(4), [bad]))


def test_joint_states_rebuild_the_body_pose() -> None:
    """REP-155 joint_states: 69 named angles, Rz Rx Ry per joint, give back each joint's
    rotation of the SMPL body pose."""
    from glamr_core.bvh import euler_to_matrix

    rng = np.random.default_rng(5)
    bp = rng.normal(size=(23, 3)) * 0.6
    h = HumanPose("a", True, 1.0, bp, np.zeros(3), np.zeros(3), np.zeros(10), np.zeros((24, 3)))
    m = _cdr(C.joint_state_msg(h, 7, "body_a"), "sensor_msgs/msg/JointState")
    assert list(m.name) == list(C.JOINT_STATE_NAMES) and len(m.name) == 69
    assert m.name[:3] == ["left_hip_rz", "left_hip_rx", "left_hip_ry"]
    assert m.header.frame_id == "body_a" and C.stamp_ns_of(m) == 7
    R = euler_to_matrix(np.asarray(m.position).reshape(23, 3), "ZXY")
    np.testing.assert_allclose(R, geo.axis_angle_to_matrix(bp), atol=1e-12)


def test_numpy_rotation_paths_equal_the_geometry_functions() -> None:
    """The per-message conversions (quaternions of TF and poses, body_<id> frames) run in
    numpy, not through geometry's torch dispatch: the same values, also at 180 degrees and at
    the identity (each Shepperd branch is taken)."""
    rng = np.random.default_rng(4)
    aa = np.concatenate([rng.normal(0, 2.0, (400, 3)),
                         [[np.pi, 0, 0], [0, np.pi, 0], [0, 0, np.pi], [0, 0, 0]]])  # fmt: skip
    R = geo.axis_angle_to_matrix(aa)
    q = np.array([C._matrix_to_quaternion(r) for r in R])
    np.testing.assert_allclose(q, geo.matrix_to_quaternion(R), rtol=0, atol=1e-14)
    branches = {int(np.argmax([1 + r[0, 0] + r[1, 1] + r[2, 2], 1 + r[0, 0] - r[1, 1] - r[2, 2],
                               1 - r[0, 0] + r[1, 1] - r[2, 2], 1 - r[0, 0] - r[1, 1] + r[2, 2]]))
                for r in R}  # fmt: skip
    assert branches == {0, 1, 2, 3}
    for k in range(0, 400, 37):
        h = HumanPose(track_id="7", observed=True, confidence=1.0, body_pose=np.zeros((23, 3)),
                      root_orient=aa[k], root_position=np.zeros(3), betas=np.zeros(10),
                      joints=rng.normal(0, 1, (24, 3)))  # fmt: skip
        T = C.body_frame_pose(h)
        yaw = float(geo.heading(geo.axis_angle_to_matrix(aa[k])))
        np.testing.assert_allclose(T[:3, :3], geo.rotation_z(np.asarray(yaw)), atol=1e-14)
        np.testing.assert_allclose(T[:3, 3], 0.5 * (h.joints[1] + h.joints[2]), atol=0)
