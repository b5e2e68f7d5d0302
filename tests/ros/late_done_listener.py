"""A consumer that subscribes to the player's done topic only ``DELAY`` s after declaring
ready: ``python -m tests.ros.late_done_listener TOPIC DELAY TIMEOUT``; exits 0 once the done
message arrived, 1 if it did not within TIMEOUT s of subscribing (test_player_startup)."""

from __future__ import annotations

import sys
import time

import rclpy
from rclpy.node import Node
from sensor_msgs.msg import Image
from std_msgs.msg import String

from glamr_ros.graph import lockstep


def main() -> int:
    topic, delay, timeout = sys.argv[1], float(sys.argv[2]), float(sys.argv[3])
    rclpy.init()
    node = Node("late_done_listener")
    node.create_subscription(Image, topic, lambda _m: None, 10)
    ready = lockstep.ReadyDeclarer(node)
    ready.declare()
    got: list[str] = []
    t0 = time.monotonic()
    while time.monotonic() - t0 < delay:
        rclpy.spin_once(node, timeout_sec=0.05)
    node.create_subscription(String, lockstep.DONE_TOPIC, lambda m: got.append(m.data),
                             lockstep.done_qos())  # fmt: skip
    t1 = time.monotonic()
    while not got and time.monotonic() - t1 < timeout:
        rclpy.spin_once(node, timeout_sec=0.05)
    print("done" if got else "no done message", flush=True)
    node.destroy_node()
    rclpy.shutdown()
    return 0 if got else 1


if __name__ == "__main__":
    sys.exit(main())
