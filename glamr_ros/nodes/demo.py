"""Two tiny nodes to check a set-up and the launcher: ``talker`` and ``listener``.

``glamr launch glamr_ros/launch/talker_listener.yaml`` starts both; the listener logs what it
hears and, with ``count`` > 0, ends the launch once it has heard that many messages.
"""

from __future__ import annotations

from typing import Any

from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import String

from glamr_ros.graph.node_runner import node_main

_QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)


class Talker(Node):
    """Publishes ``"<message> <i>"`` on ``chatter`` at ``rate_hz``.

    Parameters: ``message`` (str), ``rate_hz`` (float > 0), ``count`` (int; finish after that
    many messages, 0 = forever).
    """

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("talker", **kwargs)
        self.message = str(self.declare_parameter("message", "hello").value)
        rate_hz = float(self.declare_parameter("rate_hz", 10.0).value)
        self.count = int(self.declare_parameter("count", 0).value)
        if rate_hz <= 0:
            raise ValueError(f"parameter rate_hz must be > 0, got {rate_hz}")
        self.exit_code: int | None = None
        self.pub = self.create_publisher(String, "chatter", _QOS)
        self.sent = 0
        self.timer = self.create_timer(1.0 / rate_hz, self._tick)

    def _tick(self) -> None:
        if self.count and self.sent >= self.count:
            self.timer.cancel()
            self.exit_code = 0
            return
        msg = String()
        msg.data = f"{self.message} {self.sent}"
        self.pub.publish(msg)
        self.sent += 1


class Listener(Node):
    """Logs every message on ``chatter``; with ``count`` > 0 finishes after that many."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("listener", **kwargs)
        self.count = int(self.declare_parameter("count", 0).value)
        self.heard = 0
        self.exit_code: int | None = None
        self.sub = self.create_subscription(String, "chatter", self._on_msg, _QOS)

    def _on_msg(self, msg: String) -> None:
        self.heard += 1
        self.get_logger().info(f"heard {msg.data!r}")
        if self.count and self.heard >= self.count:
            self.exit_code = 0


talker_main = node_main(Talker)
listener_main = node_main(Listener)
