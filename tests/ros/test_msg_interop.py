"""rclpy messages <-> bagio/imageconv: CDR bytes and type hashes interoperate (no DDS needed)."""

from __future__ import annotations

import numpy as np
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import CompressedImage, Image

from glamr_core import bagio, imageconv
from tests.bag_helpers import frame_pixels, image_msg


def test_rclpy_image_fill_and_read() -> None:
    px = frame_pixels(3, 48, 64)
    msg = imageconv.fill_image(Image(), px, "rgb8")
    assert msg.step == 64 * 3
    assert np.array_equal(imageconv.image_to_array(msg), px)


def test_rosbags_cdr_goes_into_rclpy_and_back() -> None:
    store = bagio.typestore()
    raw = store.serialize_cdr(image_msg(5, 1_000_000_123, 48, 64), "sensor_msgs/msg/Image")
    msg = deserialize_message(bytes(raw), Image)
    assert msg.header.stamp.nanosec == 123
    assert np.array_equal(imageconv.image_to_array(msg), frame_pixels(5, 48, 64))
    # Same message back (padding bytes may differ between CDR implementations, values do not).
    again = store.deserialize_cdr(serialize_message(msg), "sensor_msgs/msg/Image")
    assert again.header.stamp.nanosec == 123 and bytes(again.data) == bytes(raw[-len(again.data) :])


def test_rclpy_compressed_round_trip() -> None:
    px = frame_pixels(1, 32, 32)
    fmt, data = imageconv.array_to_compressed(px, "rgb8", "png")
    msg = CompressedImage(format=fmt)
    msg.data = data
    back = deserialize_message(serialize_message(msg), CompressedImage)
    assert np.array_equal(imageconv.compressed_to_array(back, "rgb8"), px)


def test_custom_type_cdr_interop() -> None:
    from hri_msgs.msg import IdsList

    msg = IdsList(ids=["a", "bb"])
    msg.header.stamp.sec = 7
    raw = serialize_message(msg)
    obj = bagio.typestore().deserialize_cdr(raw, "hri_msgs/msg/IdsList")
    assert obj.ids == ["a", "bb"] and obj.header.stamp.sec == 7
    back = deserialize_message(
        bytes(bagio.typestore().serialize_cdr(obj, "hri_msgs/msg/IdsList")), IdsList
    )
    assert back == msg


def test_camera_motion_cdr_interop() -> None:
    from glamr_msgs.msg import CameraMotion

    from glamr_core import msgconv
    from glamr_core.types import CameraDelta, CameraIntrinsics, FrameObservations

    R = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    frame = FrameObservations(
        3_000_000_007, 4, CameraIntrinsics.default_for(64, 48), [], CameraDelta(R, 2, 30, 0.5)
    )
    made = msgconv.camera_motion_to_msg(frame, "cam", msgconv.rclpy_factory())
    obj = bagio.typestore().deserialize_cdr(serialize_message(made), msgconv.T_CAMERA_MOTION)
    back = msgconv.msg_to_camera_delta(obj)
    assert back is not None and obj.frame_index == 4 and back.prev_stamp_ns == 2
    np.testing.assert_allclose(back.rotation, R, atol=1e-15)
    raw = bagio.typestore().serialize_cdr(obj, msgconv.T_CAMERA_MOTION)
    assert deserialize_message(bytes(raw), CameraMotion) == made


def test_path_cdr_deserialises_to_the_path_message_of_the_same_poses() -> None:
    """msgconv.PathCdr (the optimizer's /glamr/camera_path, joined per-pose CDR) gives the
    message path_msg builds, for frame ids of every length modulo 8 and a bounded history."""
    from nav_msgs.msg import Path

    from glamr_core import geometry as geo
    from glamr_core import msgconv

    make = msgconv.rclpy_factory()
    rng = np.random.default_rng(3)
    for frame_id in ("w", "od", "map", "odom", "world", "camera", "world_ab", "a_long_frame"):
        for maxlen in (None, 3):
            cdr, poses = msgconv.PathCdr(maxlen), []
            for i in range(7):
                T = np.eye(4)
                T[:3, :3] = geo.axis_angle_to_matrix(rng.normal(size=3))
                T[:3, 3] = rng.normal(size=3)
                stamp = 1_700_000_000_123_456_789 + i * 33_333_333
                poses = [*poses, (stamp, T)][-(maxlen or 100):]
                cdr.append(msgconv.pose_stamped_msg(T, stamp, frame_id, make))
                ref = msgconv.path_msg(poses, frame_id, make)
                data = cdr.cdr(frame_id)
                assert len(data) == len(serialize_message(ref))
                assert deserialize_message(data, Path) == ref
                assert len(cdr) == len(poses)
