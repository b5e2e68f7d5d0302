"""``glamr robot-sim BAG``: play a bag the way a robot publishes its camera, for the live graph
(glamr_ros/launch/live.yaml) and its acceptance test.

Unlike the bag player (lockstep, the bag's stamps), this restamps every message with the wall
clock (a live camera's stamps) and publishes in real time at ``--fps`` (frames the rate skips are
not sent), on the caller's ROS domain:

- the images (the bag's /camera/image_raw or /camera/image_raw/compressed) and
  /camera/camera_info with sensor-data QoS (best effort, keep last 5);
- /tf: the bag's own /tf, or with ``--tf-from-gt`` the ground-truth camera as odom -> base_link
  (glamr_core.odometry drift model, ``--tf-scale-error`` / ``--tf-yaw-drift``), each frame's
  transform before its image (reliable, depth 100, as tf2);
- /tf_static: the bag's, or base_link -> the images' frame, latched (reliable, transient local).

At the end it prints (and with ``--out`` writes) JSON: frames published, rate, duration.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from glamr_core import bagio, msgconv
from glamr_core.errors import BagError, GraphError
from glamr_core.odometry import (
    BASE_FRAME,
    ODOM_FRAME,
    TF_STATIC_TOPIC,
    TF_TOPIC,
    OdometryDrift,
    add_tf_arguments,
    base_to_camera,
    robot_tf,
)

IMAGE_TOPICS = ("/camera/image_raw/compressed", "/camera/image_raw")
INFO_TOPIC = "/camera/camera_info"
GT_TOPIC = "/gt/camera_pose"


def _gt_world_cam(bag: bagio.BagReader, mount: np.ndarray | None = None
                  ) -> dict[int, np.ndarray]:  # fmt: skip
    """The bag's /gt/camera_pose as T_world_cam by stamp; make-bag's ``camera_initial`` rotations
    are put on ``mount`` (T_base_camera; default level at 1.2 m, looking along x:
    glamr_core.odometry.base_to_camera)."""
    out = {}
    for m in bag.messages([GT_TOPIC]):
        msg = bag.deserialize(m)
        p, o = msg.pose.position, msg.pose.orientation
        T = np.eye(4)
        from glamr_core.tf_buffer import quat_to_matrix

        T[:3, :3] = quat_to_matrix(np.array([o.x, o.y, o.z, o.w]))
        T[:3, 3] = [p.x, p.y, p.z]
        if msg.header.frame_id == "camera_initial":
            T = (base_to_camera() if mount is None else mount) @ T
        out[msgconv.stamp_ns_of(msg)] = T
    return out


def _wait_for_node(node: Any, name: str, timeout_s: float) -> None:
    """Spin until a /diagnostics status named ``name`` arrives (GraphError after timeout_s)."""
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray

    seen: list[bool] = []
    sub = node.create_subscription(
        DiagnosticArray, "/diagnostics",
        lambda m: seen.extend(True for s in m.status if s.name == name), 10)  # fmt: skip
    end = time.monotonic() + timeout_s
    while not seen and time.monotonic() < end:
        rclpy.spin_once(node, timeout_sec=0.2)
    node.destroy_subscription(sub)
    if not seen:
        raise GraphError(f"no /diagnostics from {name} within {timeout_s:g} s")


def _set_stamp(msg: Any, stamp_ns: int) -> None:
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(int(stamp_ns), 1_000_000_000)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("bag", type=Path, help="an image bag (glamr make-bag; bags/demo)")
    parser.add_argument("--fps", type=float, default=None, help="frame rate (default: the bag's)")
    parser.add_argument("--max-frames", type=int, default=None)
    parser.add_argument("--loop", type=int, default=1,
                        help="play the bag this many times, stamps going on")  # fmt: skip
    parser.add_argument("--start-delay", type=float, default=2.0,
                        help="seconds from start-up to the first frame")  # fmt: skip
    parser.add_argument("--tf-from-gt", action="store_true",
                        help="publish /gt/camera_pose as the robot's TF (with --tf-scale-error / "
                        "--tf-yaw-drift; --tf is implied)")  # fmt: skip
    add_tf_arguments(parser)
    parser.add_argument("--tf-height", type=float, default=1.2,
                        help="with --tf-from-gt: the camera's height above the floor, m")
    parser.add_argument("--tf-pitch", type=float, default=0.0,
                        help="with --tf-from-gt: the camera's downward pitch, deg (give the "
                        "video camera's own mount: a level TF contradicts a camera looking "
                        "down, and stage IV trusts the TF; glamr make-bag --tf-pitch)")
    parser.add_argument("--wait-for", default=None, metavar="NODE",
                        help="first wait until /diagnostics has a status of this node (e.g. "
                        "/tracker_hmr: its models are loaded and it spins)")  # fmt: skip
    parser.add_argument("--wait-timeout", type=float, default=600.0)
    parser.add_argument("--linger", type=float, default=1.0, help="seconds to stay up at the end")
    parser.add_argument("--out", type=Path, default=None, help="write the stats JSON here")


def run(args: argparse.Namespace) -> int:
    import rclpy
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
    from rclpy.serialization import deserialize_message
    from rclpy.utilities import try_shutdown
    from tf2_msgs.msg import TFMessage

    from glamr_ros.tools.bag_player import _msg_class

    with bagio.BagReader(args.bag) as bag:
        image_topic = next((t for t in IMAGE_TOPICS if t in bag.topics), None)
        if image_topic is None:
            raise BagError(f"{args.bag} has no image topic ({', '.join(IMAGE_TOPICS)})")
        img_cls = _msg_class(bag.topics[image_topic].msgtype)
        own_tf = not args.tf_from_gt
        topics = [image_topic] + [t for t in (INFO_TOPIC, TF_TOPIC, TF_STATIC_TOPIC)
                                  if t in bag.topics and (own_tf or "tf" not in t)]  # fmt: skip
        classes = {image_topic: img_cls, INFO_TOPIC: _msg_class("sensor_msgs/msg/CameraInfo"),
                   TF_TOPIC: TFMessage, TF_STATIC_TOPIC: TFMessage}  # fmt: skip
        msgs = [(m.topic, m.stamp_ns, bytes(m.data)) for m in bag.messages(topics)]
        mount = base_to_camera(args.tf_height, args.tf_pitch)
        gt = _gt_world_cam(bag, mount) if args.tf_from_gt else {}
    frames = [s for t, s, _ in msgs if t == image_topic]
    if not frames:
        raise BagError(f"{args.bag}: no frames on {image_topic}")
    span_s = max((frames[-1] - frames[0]) / 1e9, 1e-9)
    bag_fps = (len(frames) - 1) / span_s if len(frames) > 1 else 10.0
    fps = args.fps or bag_fps
    keep, next_t = set(), frames[0]
    for s in frames:  # the frames a slower rate keeps
        if s >= next_t - 1e6:
            keep.add(s)
            next_t += round(1e9 / fps)
        if args.max_frames and len(keep) >= args.max_frames:
            break
    rclpy.init()
    node = rclpy.create_node("robot_sim")
    latched = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)  # fmt: skip
    sensor = qos_profile_sensor_data
    pubs = {image_topic: node.create_publisher(img_cls, image_topic, sensor),
            INFO_TOPIC: node.create_publisher(classes[INFO_TOPIC], INFO_TOPIC, sensor),
            TF_TOPIC: node.create_publisher(TFMessage, TF_TOPIC, 100),
            TF_STATIC_TOPIC: node.create_publisher(TFMessage, TF_STATIC_TOPIC, latched),
            }  # fmt: skip
    if args.wait_for:
        _wait_for_node(node, args.wait_for, args.wait_timeout)
    make = msgconv.rclpy_factory()
    t0_wall = time.monotonic() + args.start_delay
    t0_ros = time.time_ns() + int(args.start_delay * 1e9)
    s0 = frames[0]
    drift = OdometryDrift(args.tf_scale_error, args.tf_yaw_drift)
    odom: dict[int, np.ndarray] = {}
    frame_id = "camera"
    if gt:
        st = sorted(gt)
        T_ob, T_bc = robot_tf(np.stack([gt[s] for s in st]), st, drift,  # type: ignore[arg-type]
                              mount)
        odom = dict(zip(st, T_ob, strict=True))
    published = 0
    latencies = []
    try:
        loop_ns = frames[-1] - frames[0] + round(1e9 / fps)
        for k, (topic, s, data) in ((k, m) for k in range(args.loop) for m in msgs):
            if topic in (image_topic, INFO_TOPIC) and s not in keep:
                continue
            off = s - s0 + k * loop_ns  # since the first frame (the bag repeated)
            stamp = t0_ros + off
            wait = t0_wall + off / 1e9 - time.monotonic()
            if wait > 0:
                time.sleep(wait)
            msg = deserialize_message(data, classes[topic])
            if topic in (TF_TOPIC, TF_STATIC_TOPIC):
                for ts in msg.transforms:
                    _set_stamp(ts, t0_ros + (msgconv.stamp_ns_of(ts) - s0) + k * loop_ns)
            else:
                _set_stamp(msg, stamp)
            if topic == image_topic:
                frame_id = msg.header.frame_id or "camera"
                if s in odom:
                    if published == 0:
                        pubs[TF_STATIC_TOPIC].publish(make(
                            "tf2_msgs/msg/TFMessage", transforms=[msgconv.transform_stamped_msg(
                                T_bc, stamp, BASE_FRAME, frame_id, make)]))  # fmt: skip
                    pubs[TF_TOPIC].publish(make("tf2_msgs/msg/TFMessage", transforms=[
                        msgconv.transform_stamped_msg(odom[s], stamp, ODOM_FRAME, BASE_FRAME,
                                                      make)]))  # fmt: skip
                published += 1
                latencies.append(time.monotonic() - (t0_wall + off / 1e9))
            pubs[topic].publish(msg)
        time.sleep(args.linger)
    except KeyboardInterrupt:
        pass
    finally:
        node.destroy_node()
        try_shutdown()
    stats = {"bag": str(args.bag), "image_topic": image_topic, "frame_id": frame_id,
             "fps": fps, "frames_published": published,
             "duration_s": published / fps if fps else None, "loops": args.loop,
             "tf": "from /gt/camera_pose" if gt else ("bag" if TF_TOPIC in topics else "none"),
             "late_ms_max": 1e3 * max(latencies, default=0.0)}  # fmt: skip
    emit(stats, args.out)
    return 0


def emit(stats: dict[str, Any], out: Path | None) -> None:
    """Print the stats as JSON and write them to ``out`` (when given)."""
    text = json.dumps(stats, indent=1)
    print(text)
    if out:
        out.write_text(text)


if __name__ == "__main__":
    p = argparse.ArgumentParser(prog="glamr robot-sim")
    add_arguments(p)
    sys.exit(run(p.parse_args()))
