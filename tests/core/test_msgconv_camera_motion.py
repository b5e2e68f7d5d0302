"""glamr_core.msgconv: CameraDelta <-> glamr_msgs/CameraMotion (rosbags flavour, through CDR)."""

from __future__ import annotations

import numpy as np
import pytest

from glamr_core import geometry as geo
from glamr_core import msgconv as C
from glamr_core.bagio import typestore
from glamr_core.types import CameraDelta, CameraIntrinsics, FrameObservations

INTR = CameraIntrinsics.default_for(384, 288)


def _cdr(msg: object) -> object:
    ts = typestore()
    return ts.deserialize_cdr(ts.serialize_cdr(msg, C.T_CAMERA_MOTION), C.T_CAMERA_MOTION)


def test_camera_motion_round_trip_and_invalid_frames() -> None:
    R = np.asarray(geo.axis_angle_to_matrix(np.array([0.001, -0.004, 0.0005])))
    frame = FrameObservations(2_000_000_123, 9, INTR, [], CameraDelta(R, 1_900_000_000, 211, 0.21))
    msg = _cdr(C.camera_motion_to_msg(frame, "camera_optical"))
    assert msg.header.frame_id == "camera_optical" and msg.frame_index == 9 and msg.valid  # type: ignore[attr-defined]
    assert C.stamp_ns_of(msg) == 2_000_000_123
    back = C.msg_to_camera_delta(msg)
    assert back is not None and back.prev_stamp_ns == 1_900_000_000 and back.inliers == 211
    assert back.rms_px == pytest.approx(0.21, rel=1e-6)
    np.testing.assert_allclose(back.rotation, R, atol=1e-14)
    none = _cdr(C.camera_motion_to_msg(FrameObservations(5, 0, INTR)))
    assert not none.valid and C.msg_to_camera_delta(none) is None  # type: ignore[attr-defined]


def test_a_valid_camera_motion_needs_a_unit_quaternion() -> None:
    frame = FrameObservations(5, 1, INTR, [], CameraDelta(np.eye(3), 4, 50, 0.1))
    msg = C.camera_motion_to_msg(frame)
    msg.rotation = np.array([0.0, 0.0, 0.0, 2.0])
    with pytest.raises(C.MessageConversionError, match="unit quaternion"):
        C.msg_to_camera_delta(msg)
    msg.rotation = np.array([np.nan, 0.0, 0.0, 1.0])
    with pytest.raises(C.MessageConversionError):
        C.msg_to_camera_delta(msg)


def test_the_centre_verdict_round_trips_and_a_bad_code_is_refused() -> None:
    for centre, share in (("still", 0.02), ("moved", 0.4), ("unknown", float("nan"))):
        cd = CameraDelta(np.eye(3), 4, 50, 0.1, centre, share)  # type: ignore[arg-type]
        msg = _cdr(C.camera_motion_to_msg(FrameObservations(5, 1, INTR, [], cd)))
        assert msg.centre == C.CENTRE_CODES[centre]  # type: ignore[attr-defined]
        back = C.msg_to_camera_delta(msg)
        assert back is not None and back.centre == centre
        np.testing.assert_allclose(back.parallax_fraction, share, rtol=1e-6)
    cd0 = CameraDelta(np.eye(3), 4, 50, 0.1)
    msg = C.camera_motion_to_msg(FrameObservations(5, 1, INTR, [], cd0))
    msg.centre = 7
    with pytest.raises(C.MessageConversionError, match="centre"):
        C.msg_to_camera_delta(msg)
