"""``glamr robot-planner``: subscribe to GLAMR's outputs the way a robot's planner does and
measure them (the live acceptance test).

Subscribes to /humans/global_poses (reliable, depth 10), /tf (body_<id> frames) and
/diagnostics, until ``--duration`` s have passed or no pose came for ``--idle`` s after the
first. Latency = arrival (wall clock) - header stamp (the image's stamp, wall-clock based on a
live camera: glamr robot-sim). Prints (and with ``--out`` writes) JSON: messages received, the
frame ids, latency median / p95 / max, people per message, body_<id> TF parents, and per
stage node the last frames_in / frames_out / drops of /diagnostics.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from glamr_core import msgconv
from glamr_ros.tools.robot_sim import emit


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--duration", type=float, default=60.0, help="listen at most this long, s")
    parser.add_argument("--idle", type=float, default=10.0,
                        help="stop when no pose came for this long after the first, s")  # fmt: skip
    parser.add_argument("--out", type=Path, default=None, help="write the JSON here")


def run(args: argparse.Namespace) -> int:
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from glamr_msgs.msg import HumanPoseArray
    from rclpy.qos import qos_profile_sensor_data
    from rclpy.utilities import try_shutdown
    from tf2_msgs.msg import TFMessage

    rclpy.init()
    node = rclpy.create_node("robot_planner")
    got: list[tuple[float, int, str, int]] = []
    parents: dict[str, str] = {}
    diag: dict[str, dict[str, str]] = {}

    def on_humans(msg: Any) -> None:
        got.append((time.time_ns(), msgconv.stamp_ns_of(msg), msg.header.frame_id,
                    len(msg.humans)))  # fmt: skip

    def on_tf(msg: Any) -> None:
        for ts in msg.transforms:
            if ts.child_frame_id.startswith("body_"):
                parents[ts.child_frame_id] = ts.header.frame_id

    def on_diag(msg: Any) -> None:
        for s in msg.status:
            keys = ("frames_in", "frames_out", "drops", "tf", "tf_frames")
            diag[s.name] = {v.key: v.value for v in s.values if v.key in keys}

    node.create_subscription(HumanPoseArray, "/humans/global_poses", on_humans, 10)
    node.create_subscription(TFMessage, "/tf", on_tf, qos_profile_sensor_data)
    node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, 10)
    end = time.monotonic() + args.duration
    last = None
    try:
        while time.monotonic() < end:
            rclpy.spin_once(node, timeout_sec=0.1)
            if got and last != len(got):
                last, last_t = len(got), time.monotonic()
            if got and time.monotonic() - last_t > args.idle:
                break
    except KeyboardInterrupt:
        pass
    finally:
        node.destroy_node()
        try_shutdown()
    lat = np.array([(r - s) / 1e6 for r, s, _, _ in got])
    stats = {
        "received": len(got),
        "frame_ids": sorted({f for _, _, f, _ in got}),
        "latency_ms": None if not len(lat) else {
            "median": float(np.median(lat)), "p95": float(np.percentile(lat, 95)),
            "max": float(lat.max())},
        "people_per_message_max": max((n for *_, n in got), default=0),
        "body_tf_parents": sorted(set(parents.values())),
        "diagnostics": diag,
    }  # fmt: skip
    emit(stats, args.out)
    return 0


if __name__ == "__main__":
    p = argparse.ArgumentParser(prog="glamr robot-planner")
    add_arguments(p)
    sys.exit(run(p.parse_args()))
