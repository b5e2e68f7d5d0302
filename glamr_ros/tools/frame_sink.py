"""A measuring consumer: receives frames raw, optionally works slowly, acks, writes a report.

Used by the player benchmark and the lockstep tests as the "downstream stage":
``python -m glamr_ros.tools.frame_sink --topic T --report OUT.json [--delay S] [--lockstep]``.

For every message on ``topic`` it records the header stamp, the CRC-32 and length of the raw
CDR bytes and the arrival time (``time.time_ns()``), sleeps ``delay`` seconds (a slow stage),
then acks the frame (lockstep). When the player's done message has arrived and the promised
count is in (or ``idle_timeout`` passes), it writes the JSON report and exits 0
(1 if frames are missing).

Report: ``{"topic", "count", "stamps_ns": [...], "crc32": [...], "sizes": [...],
"recv_ns": [...], "promised": int | null}``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import zlib
from pathlib import Path
from typing import Any

import rclpy
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from rclpy.utilities import try_shutdown
from std_msgs.msg import String

from glamr_core import bagio
from glamr_ros.graph import lockstep
from glamr_ros.graph.sigsafe import (
    enable_faulthandler,
    install_stop_handlers,
    release_signal_handlers,
)
from glamr_ros.tools.bag_player import _msg_class, spin_until_exit


class FrameSink(Node):
    """See the module docstring."""

    def __init__(
        self,
        topic: str,
        msgtype: str,
        report: Path,
        delay_s: float = 0.0,
        ack: bool = True,
        idle_timeout_s: float = 5.0,
        **kwargs: Any,
    ) -> None:
        super().__init__("frame_sink", **kwargs)
        self.topic, self.report_path, self.delay_s = topic, report, delay_s
        self.idle_timeout_s = idle_timeout_s
        self.stamps: list[int] = []
        self.crcs: list[int] = []
        self.sizes: list[int] = []
        self.recv: list[int] = []
        self.promised: int | None = None
        self.exit_code: int | None = None
        """0 once every promised frame arrived, 1 when the input went idle short of them."""
        self._last = time.monotonic()
        self.create_subscription(
            _msg_class(msgtype), topic, self._on_frame, lockstep.data_qos(), raw=True
        )
        self._acker = lockstep.Acker(self) if ack else None  # declares the subscription ready
        self.create_subscription(String, lockstep.DONE_TOPIC, self._on_done, lockstep.done_qos())
        self.create_timer(0.05, self._check)

    def _on_frame(self, data: bytes) -> None:
        self.recv.append(time.time_ns())
        stamp = bagio.header_stamp_ns(data)
        self.stamps.append(stamp)
        self.crcs.append(zlib.crc32(data))
        self.sizes.append(len(data))
        if self.delay_s > 0:
            time.sleep(self.delay_s)
        self._last = time.monotonic()
        if self._acker is not None:
            self._acker.ack(stamp)

    def _on_done(self, msg: Any) -> None:
        counts = lockstep.decode_done(msg.data)
        self.promised = counts.get(self.topic, 0)

    def _check(self) -> None:
        if self.promised is None:
            return
        complete = len(self.stamps) >= self.promised
        if complete or time.monotonic() - self._last > self.idle_timeout_s:
            self.write_report()
            self.exit_code = 0 if complete else 1  # the spin loop sees it and ends

    def write_report(self) -> None:
        """Write the JSON report (see the module docstring)."""
        self.report_path.write_text(
            json.dumps(
                {
                    "topic": self.topic,
                    "count": len(self.stamps),
                    "stamps_ns": self.stamps,
                    "crc32": self.crcs,
                    "sizes": self.sizes,
                    "recv_ns": self.recv,
                    "promised": self.promised,
                }
            )
        )


def main(argv: list[str] | None = None) -> int:
    """``python -m glamr_ros.tools.frame_sink``: run one sink until the player is done."""
    parser = argparse.ArgumentParser(prog="frame_sink", description=__doc__)
    parser.add_argument("--topic", default="/camera/image_raw")
    parser.add_argument("--type", default="sensor_msgs/msg/Image", dest="msgtype")
    parser.add_argument("--report", type=Path, required=True)
    parser.add_argument("--delay", type=float, default=0.0, help="seconds of work per frame")
    parser.add_argument("--no-ack", action="store_true", help="do not take part in lockstep")
    parser.add_argument("--idle-timeout", type=float, default=5.0)
    args = parser.parse_args(argv)
    enable_faulthandler()
    install_stop_handlers()
    rclpy.init(args=["--ros-args"], signal_handler_options=SignalHandlerOptions.NO)
    node = FrameSink(
        args.topic, args.msgtype, args.report, args.delay, not args.no_ack, args.idle_timeout
    )
    try:
        code = spin_until_exit(node)
        if code == 130:
            node.write_report()
        print(f"{len(node.stamps)} frames received on {args.topic}", flush=True)
        return code
    finally:
        release_signal_handlers()
        node.destroy_node()
        try_shutdown()


if __name__ == "__main__":
    sys.exit(main())
