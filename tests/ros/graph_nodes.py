"""Small node classes for the launcher and harness tests (run inside launched processes)."""

from __future__ import annotations

import json
import os
from typing import Any

from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import String

LATCHED = QoSProfile(
    depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
)


class ParamReporter(Node):
    """Publishes (every 0.2 s, on ``report``) its parameters, name, namespace and pid as JSON."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("param_reporter", **kwargs)
        self.values = {
            "an_int": self.declare_parameter("an_int", 0).value,
            "a_float": self.declare_parameter("a_float", 0.0).value,
            "a_string": self.declare_parameter("a_string", "").value,
            "a_bool": self.declare_parameter("a_bool", False).value,
            "a_list": list(self.declare_parameter("a_list", [0]).value),
            "nested.leaf": self.declare_parameter("nested.leaf", "").value,
        }
        self.pub = self.create_publisher(String, "report", LATCHED)
        self.msg = String()
        self.msg.data = json.dumps(
            {
                "params": self.values,
                "name": self.get_name(),
                "namespace": self.get_namespace(),
                "pid": os.getpid(),
            }
        )
        self.timer = self.create_timer(0.2, lambda: self.pub.publish(self.msg))


class Failer(Node):
    """Fails ``delay`` s after start: sets ``exit_code`` to ``code`` or raises (``raise_error``)."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("failer", **kwargs)
        self.code = int(self.declare_parameter("code", 3).value)
        self.raise_error = bool(self.declare_parameter("raise_error", False).value)
        self.exit_code: int | None = None
        self.timer = self.create_timer(
            float(self.declare_parameter("delay", 0.5).value), self._fail
        )

    def _fail(self) -> None:
        self.timer.cancel()
        if self.raise_error:
            raise RuntimeError("failer: deliberate error in a callback")
        self.exit_code = self.code


class Hanger(Node):
    """Hangs in a callback with SIGINT and SIGTERM ignored, the way a node stuck in a native call
    while stopping looks to the launcher (publishes ``hanging`` on ``report`` first)."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("hanger", **kwargs)
        self.pub = self.create_publisher(String, "report", LATCHED)
        self.timer = self.create_timer(0.2, self.hang_in_a_callback)

    def hang_in_a_callback(self) -> None:
        import signal
        import time

        self.timer.cancel()
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        self.pub.publish(String(data="hanging"))
        while True:
            time.sleep(0.1)
