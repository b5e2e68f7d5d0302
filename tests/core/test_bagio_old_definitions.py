"""Bags recorded before a glamr_msgs change decode with the definition they recorded (MCAP
schema records), not the installed one: HumanPose of glamr_msgs 0.1.0 (before velocity,
position_covariance, time_since_seen) and CameraMotion before its centre verdict.

The old definitions are the .msg text from git history (8ab56dd HumanPose.msg, 65dd1d3^
CameraMotion.msg), comments dropped; the bags are written here with rosbags' own writer and a
typestore holding only those definitions, as an older checkout would have written them."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from glamr_core import bagio, msgconv

HUMAN_POSE_0_1 = """string id
bool observed
float32 confidence
float32[69] body_pose
float32[3] root_orient
float32[3] root_position
float32[10] betas
float32[72] joints
"""
HUMAN_POSE_ARRAY = """std_msgs/Header header
uint32 frame_index
bool committed
HumanPose[] humans
"""
CAMERA_MOTION_OLD = """std_msgs/Header header
uint32 frame_index
bool valid
int64 prev_stamp_ns
float64[4] rotation
uint32 inliers
float32 rms_px
"""


def _old_store():  # type: ignore[no-untyped-def]
    store = get_typestore(Stores.ROS2_JAZZY)
    types = {}
    types.update(get_types_from_msg(HUMAN_POSE_0_1, "glamr_msgs/msg/HumanPose"))
    types.update(get_types_from_msg(HUMAN_POSE_ARRAY, "glamr_msgs/msg/HumanPoseArray"))
    types.update(get_types_from_msg(CAMERA_MOTION_OLD, "glamr_msgs/msg/CameraMotion"))
    store.register(types)
    return store


def _old_bag(path: Path) -> tuple[np.ndarray, np.ndarray]:
    store = _old_store()
    T = store.types
    rng = np.random.default_rng(4)
    root = rng.normal(size=3).astype(np.float32)
    joints = rng.normal(size=72).astype(np.float32)
    stamp = T["builtin_interfaces/msg/Time"](sec=12, nanosec=5)
    header = T["std_msgs/msg/Header"](stamp=stamp, frame_id="world")
    human = T["glamr_msgs/msg/HumanPose"](
        id="7", observed=True, confidence=0.8, body_pose=np.zeros(69, np.float32),
        root_orient=np.zeros(3, np.float32), root_position=root,
        betas=np.zeros(10, np.float32), joints=joints)  # fmt: skip
    arr = T["glamr_msgs/msg/HumanPoseArray"](header=header, frame_index=3, committed=True,
                                            humans=[human])  # fmt: skip
    q = np.array([0.0, 0.0, np.sin(0.05), np.cos(0.05)])
    cm = T["glamr_msgs/msg/CameraMotion"](header=header, frame_index=3, valid=True,
                                          prev_stamp_ns=11_900_000_000, rotation=q, inliers=40,
                                          rms_px=0.5)  # fmt: skip
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        ch = w.add_connection("/humans/global_poses", "glamr_msgs/msg/HumanPoseArray",
                              typestore=store)  # fmt: skip
        cc = w.add_connection("/glamr/camera_motion", "glamr_msgs/msg/CameraMotion",
                              typestore=store)  # fmt: skip
        w.write(ch, 12_000_000_005, store.serialize_cdr(arr, "glamr_msgs/msg/HumanPoseArray"))
        w.write(cc, 12_000_000_005, store.serialize_cdr(cm, "glamr_msgs/msg/CameraMotion"))
    return root, joints


def test_old_human_pose_and_camera_motion_bags_decode(tmp_path: Path) -> None:
    root, joints = _old_bag(tmp_path / "old")
    installed = bagio.typestore().fielddefs["glamr_msgs/msg/HumanPose"][1]
    assert [n for n, _ in installed][-3:] == ["velocity", "position_covariance",
                                              "time_since_seen"]  # fmt: skip
    with bagio.BagReader(tmp_path / "old") as r:
        assert r.recorded_definition_differs("/humans/global_poses")
        assert r.recorded_definition_differs("/glamr/camera_motion")
        hm = [r.deserialize(m) for m in r.messages(["/humans/global_poses"])]
        cm = [r.deserialize(m) for m in r.messages(["/glamr/camera_motion"])]
    humans = msgconv.msg_to_humans(hm[0])
    assert len(humans) == 1 and humans[0].track_id == "7" and humans[0].observed
    np.testing.assert_array_equal(humans[0].root_position, root)
    np.testing.assert_array_equal(humans[0].joints.reshape(-1), joints)
    assert humans[0].velocity is None and humans[0].position_covariance is None
    assert humans[0].time_since_seen is None
    delta = msgconv.msg_to_camera_delta(cm[0])
    assert delta is not None and delta.inliers == 40 and delta.centre == "unknown"
    assert abs(np.degrees(np.arccos((np.trace(delta.rotation) - 1) / 2)) - 5.73) < 0.01


def test_installed_definitions_are_used_for_new_bags(tmp_path: Path) -> None:
    from glamr_core.types import FrameWorldPoses, HumanPose

    h = HumanPose("1", True, 1.0, np.zeros((23, 3)), np.zeros(3), np.ones(3), np.zeros(10),
                  np.zeros((24, 3)), velocity=np.array([0.5, 0.0, 0.0]),
                  position_covariance=np.diag([0.04, 0.09, 0.01]), time_since_seen=0.0)  # fmt: skip
    with bagio.BagWriter(tmp_path / "new") as w:
        w.add_topic("/humans/global_poses", msgconv.T_HUMANS)
        w.write_msg("/humans/global_poses", 5,
                    msgconv.humans_to_msg(FrameWorldPoses(5, 0, True, np.eye(4), [h])))
    with bagio.BagReader(tmp_path / "new") as r:
        assert not r.recorded_definition_differs("/humans/global_poses")
        back = msgconv.msg_to_humans(r.deserialize(next(r.messages())))[0]
    np.testing.assert_allclose(back.position_covariance, np.diag([0.04, 0.09, 0.01]))
    np.testing.assert_allclose(back.velocity, [0.5, 0.0, 0.0])
    assert back.time_since_seen == 0.0
