"""Two consumers in a chain for the player's start-up check between consumers
(test_player_startup): ``python -m tests.ros.chain_consumers TOPIC SINK_QOS FRAMES TIMEOUT``.

``chain_stage`` subscribes the frames on TOPIC and forwards each as a std_msgs/String on
``/chain/mid`` (best-effort publisher); ``chain_sink`` subscribes ``/chain/mid`` with SINK_QOS
(``best_effort``: matches; ``reliable``: never matches a best-effort publisher). Both declare
ready (lockstep.ReadyDeclarer). Prints ``sink got N`` and exits 0 once the sink has FRAMES
messages, 1 after TIMEOUT s."""

from __future__ import annotations

import sys
import time

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from sensor_msgs.msg import Image
from std_msgs.msg import String

from glamr_ros.graph import lockstep

MID = "/chain/mid"


def main() -> int:
    topic, sink_qos = sys.argv[1], sys.argv[2]
    frames, timeout = int(sys.argv[3]), float(sys.argv[4])
    rclpy.init()
    stage, sink = Node("chain_stage"), Node("chain_sink")
    pub = stage.create_publisher(String, MID, lockstep.data_qos(10, "best_effort"))

    def forward(m: Image) -> None:
        pub.publish(String(data=str(m.header.stamp.sec)))

    stage.create_subscription(Image, topic, forward, lockstep.data_qos(10))
    got: list[str] = []

    def keep(m: String) -> None:
        got.append(m.data)

    sink.create_subscription(String, MID, keep, lockstep.data_qos(10, sink_qos))
    for node in (stage, sink):
        lockstep.ReadyDeclarer(node).declare()
    ex = SingleThreadedExecutor()
    ex.add_node(stage)
    ex.add_node(sink)
    t0 = time.monotonic()
    while len(got) < frames and time.monotonic() - t0 < timeout:
        ex.spin_once(timeout_sec=0.05)
    print(f"sink got {len(got)}", flush=True)
    ex.shutdown()
    rclpy.shutdown()
    return 0 if len(got) >= frames else 1


if __name__ == "__main__":
    sys.exit(main())
