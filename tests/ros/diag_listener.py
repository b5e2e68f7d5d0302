"""Test helper: ``python -m tests.ros.diag_listener OUT.json`` waits (LISTEN_S at most) for a
recorder's final /diagnostics status (message 'final: ...') and writes it as JSON
``{"message": ..., "values": {key: value}}``; exit 0, or 1 on timeout. Prints ``listening``
once subscribed and ``found`` once the file is written.

The file is written before the node and context are torn down, and a watchdog
(``faulthandler``, WATCHDOG_S after the start) prints every thread's stack to stderr and ends
the process if anything hangs: one CI run saw this helper outlive its own 30 s deadline
without a word, so the next such failure shows where it stood."""

from __future__ import annotations

import faulthandler
import json
import sys
import time
from pathlib import Path
from typing import Any

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.executors import SingleThreadedExecutor
from rclpy.utilities import try_shutdown

LISTEN_S = 40.0
WATCHDOG_S = 50.0


def main(argv: list[str]) -> int:
    """Listen on /diagnostics until the final recorder status; write it to ``argv[0]``."""
    faulthandler.dump_traceback_later(WATCHDOG_S, exit=True)
    out = Path(argv[0])
    rclpy.init(args=["--ros-args"])
    node = rclpy.create_node("diag_listener")
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    found: list[dict[str, Any]] = []

    def on_diag(msg: Any) -> None:
        for status in msg.status:
            if status.name.endswith("recorder") and status.message.startswith("final"):
                values = {kv.key: kv.value for kv in status.values}
                found.append({"message": status.message, "values": values})

    node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, 10)
    print("listening", flush=True)  # the test starts the recorder after this line
    deadline = time.monotonic() + LISTEN_S
    try:
        while not found and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.1)
        if found:
            out.write_text(json.dumps(found[0]))
            print("found", flush=True)
    finally:
        executor.shutdown()
        node.destroy_node()  # type: ignore[no-untyped-call]
        try_shutdown()
    return 0 if found else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
