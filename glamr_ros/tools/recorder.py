"""Recorder node and ``glamr record``: topics -> a rosbag2 MCAP bag (metadata version 9).

Subscribes to the given topics (or every topic it discovers, less ROS internals) as raw CDR
(``raw=True``: bytes are written as they arrived, nothing is deserialised), with each type's full
message definition in the bag (custom glamr_msgs / hri_msgs / tf2_msgs included, via
:mod:`glamr_core.bagio`), so rosbags and the mcap library read it back.

QoS (``qos``): ``reliable`` (default, offline), depth ``qos_depth``; a topic whose publishers
are all best-effort is subscribed best-effort (otherwise they would not match). ``best_effort``
(live mode) subscribes every topic best-effort: it matches any publisher and never slows it
down; messages the player promised but that never arrived are counted as drops (printed, and
on /diagnostics), not an error.

Start-up handshake (:mod:`glamr_ros.graph.lockstep`): on the player's plan message the recorder
subscribes at once to every planned topic it records (types from the plan, no graph
discovery needed) and declares them on /glamr/lockstep/ready, with the stages' topics it
already records, so the player sends nothing before these subscriptions are matched (its own,
and the stages' publishers of them): the first message of every topic is recorded. A topic
subscribed later is added to the declaration.

Log time of each message: ``log_time`` = ``receive`` (the node clock when it arrived, like
rosbag2; with ``use_sim_time`` that is the player's /clock) or ``header`` (the message's
header stamp where its type has one: deterministic offline runs; a message without a header,
e.g. std_msgs/String, gets the latest header stamp recorded before it, and one that arrives
before any header stamp waits for the first one, or gets its receive time if none comes before
the player's done message or the end).

Lockstep: with ``lockstep`` it acks every message of ``frame_topic`` after writing it (see
:mod:`glamr_ros.graph.lockstep`), so player -> recorder is a lockstep pair.

Stops (and finalises the bag: MCAP summary + metadata.yaml) on SIGINT / SIGTERM, when
``expected_frames`` frames are recorded, when the player's done message has arrived and every
recorded topic it names has its count (or ``idle_timeout`` s pass with nothing new: then a
shortfall is an error, exit 1), or after ``max_idle`` s without any message. Prints
``N frames out`` (frames = messages on ``frame_topic``, or on the busiest topic if that is not
recorded).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from dataclasses import dataclass
from typing import Any

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from rclpy.utilities import try_shutdown
from std_msgs.msg import String

from glamr_core import bagio
from glamr_core.errors import BagError, ConfigError, GlamrError
from glamr_ros.graph import lockstep
from glamr_ros.graph.lockstep import QOS_DEPTH
from glamr_ros.graph.params import declare_config
from glamr_ros.graph.rosenv import FASTDDS_PROFILE
from glamr_ros.graph.sigsafe import (
    enable_faulthandler,
    install_stop_handlers,
    release_signal_handlers,
    stop_signals_deferred,
)
from glamr_ros.tools.bag_player import _msg_class, spin_until_exit

PERSON_TOPIC_PREFIX = "/humans/bodies/"
"""Topics that come and go with the people (REP-155's per-body topics; /humans/bodies/tracked
keeps its publisher for the whole run)."""
DISCOVERY_SETTLE_S = 1.5
"""A best-effort recorder publishes its final /diagnostics status no earlier than this many
seconds after it started, so that subscribers started around the same time are matched."""

# Never recorded when recording "all topics" (name them explicitly to record them).
INTERNAL_TOPICS = (
    "/rosout",
    "/parameter_events",
    "/clock",
    lockstep.ACK_TOPIC,
    lockstep.DONE_TOPIC,
    lockstep.READY_TOPIC,
    lockstep.PLAN_TOPIC,
)


@dataclass(frozen=True)
class RecorderConfig:
    """Parameters of the recorder (ROS parameters of the same names)."""

    out: str = ""
    """Output bag directory (must not exist; required)."""
    topics: tuple[str, ...] = ()
    """Topics to record; empty records every topic discovered (less ROS internals)."""
    frame_topic: str = "/camera/image_raw"
    """Topic whose messages are the frames (counted, acked in lockstep)."""
    lockstep: bool = False
    """Ack each frame on /glamr/lockstep/ack after writing it."""
    log_time: str = "receive"
    """Log time of a message: 'receive' (node clock on arrival) or 'header' (its header stamp)."""
    stop_on_done: bool = True
    """Stop when the player's done message is in and its counts are met."""
    idle_timeout: float = 3.0
    """After the done message: stop when nothing arrived for this many seconds."""
    max_idle: float = 0.0
    """Stop after this many seconds without any message (0: never)."""
    expected_frames: int = 0
    """Stop once this many frames are recorded (0: off)."""
    discovery_period: float = 0.2
    """Seconds between looks at the ROS graph for new topics."""
    qos_depth: int = QOS_DEPTH
    """Subscription history depth."""
    person_topic_idle_s: float = 10.0
    """A per-person topic (/humans/bodies/<id>/...) without any publisher for this many seconds
    is unsubscribed (stage IV retires a person's publishers after the person left; its messages
    are in the bag; it is subscribed again if it comes back). 0: never."""
    qos: str = "reliable"
    """'reliable' (offline: a shortfall against the player's counts is an error) or
    'best_effort' (live: every topic subscribed best-effort, shortfalls counted as drops on
    /diagnostics)."""

    def validated(self) -> RecorderConfig:
        """Check value ranges; ConfigError with what to change."""
        if not self.out:
            raise ConfigError("parameter 'out' is empty: give the bag directory to write")
        if self.log_time not in ("receive", "header"):
            raise ConfigError(f"log_time must be 'receive' or 'header', got {self.log_time!r}")
        if self.person_topic_idle_s < 0:
            raise ConfigError("person_topic_idle_s must be >= 0")
        if self.qos_depth < 1 or self.discovery_period <= 0:
            raise ConfigError("qos_depth must be >= 1 and discovery_period > 0")
        if self.qos not in lockstep.QOS_KINDS:
            raise ConfigError(f"qos must be one of {lockstep.QOS_KINDS}, got {self.qos!r}")
        return self


class Recorder(Node):
    """Records topics to an MCAP bag (see the module docstring)."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("recorder", **kwargs)
        self.config = declare_config(self, RecorderConfig, "recorder").validated()
        self.writer = bagio.BagWriter(self.config.out)
        self.exit_code: int | None = None
        self.shortfall: dict[str, tuple[int, int]] = {}
        self.dropped: dict[str, int] = {}
        self._subs: dict[str, Any] = {}
        self._idle_since: dict[str, float] = {}  # per-person topics without a publisher
        self.retired_topics = 0
        self._idle_checked = 0.0
        self._header: dict[str, bool] = {}
        self._done: dict[str, int] | None = None
        self._last_msg = time.monotonic()
        self._closed = False
        self._last_header_ns: int | None = None
        self._held: list[tuple[str, bytes]] = []  # headerless, before any header stamp
        self._planned = False  # declared ready (on the player's plan) yet
        self._acker = lockstep.Acker(self, declare=False) if self.config.lockstep else None
        self._ready = self._acker.ready if self._acker else lockstep.ReadyDeclarer(self)
        self.create_subscription(String, lockstep.DONE_TOPIC, self._on_done, lockstep.done_qos())
        self.create_subscription(String, lockstep.PLAN_TOPIC, self._on_plan, lockstep.ready_qos())
        self._t_created = time.monotonic()
        self._diag_pub = (
            self.create_publisher(DiagnosticArray, "/diagnostics", 10)
            if self.config.qos == "best_effort"
            else None
        )
        self._discover()
        self.create_timer(self.config.discovery_period, self._discover)
        self.create_timer(0.05, self._check_stop)
        if self._diag_pub is not None:
            self.create_timer(1.0, self._publish_diagnostics)

    # -- subscriptions ------------------------------------------------------------------------
    def _wanted(self, topic: str) -> bool:
        if self.config.topics:
            return topic in self.config.topics
        return topic not in INTERNAL_TOPICS

    def _discover(self) -> None:
        self._retire_idle()
        for topic, types in self.get_topic_names_and_types():
            if topic in self._subs or not self._wanted(topic):
                continue
            if len(types) != 1:
                self.get_logger().warning(f"{topic} has several types {types}; not recorded")
                continue
            msgtype = types[0]
            if msgtype.count("/") != 2:
                continue
            pubs = self.get_publishers_info_by_topic(topic)
            if not pubs:
                continue
            best_effort = all(
                p.qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT for p in pubs
            )
            # a topic that appeared mid-run with transient-local publishers (the per-person
            # REP-155 topics): subscribe so too, and get the messages sent before we matched
            latched = all(
                p.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in pubs
            )
            self._subscribe(topic, msgtype, best_effort, latched)

    def _retire_idle(self) -> None:
        """Unsubscribe from a per-person topic (PERSON_TOPIC_PREFIX) that has had no publisher
        for ``person_topic_idle_s`` (stage IV retires a person's publishers some seconds after
        the person left): a long run would otherwise hold a subscription for everyone ever seen.
        Its messages are in the bag; if the topic comes back it is subscribed again."""
        now = time.monotonic()
        idle_s = self.config.person_topic_idle_s
        if idle_s <= 0 or now - self._idle_checked < min(1.0, idle_s):
            return
        self._idle_checked = now
        for topic in [t for t in self._subs if t.startswith(PERSON_TOPIC_PREFIX)]:
            if self.count_publishers(topic) > 0:
                self._idle_since.pop(topic, None)
            elif now - self._idle_since.setdefault(topic, now) > idle_s:
                self.destroy_subscription(self._subs.pop(topic))
                del self._idle_since[topic]
                self.retired_topics += 1
                self.get_logger().info(f"stopped recording {topic}: no publisher for "
                                       f"{idle_s:g} s ({self.writer.counts.get(topic, 0)} "
                                       "messages recorded)")  # fmt: skip

    def _subscribe(
        self, topic: str, msgtype: str, best_effort: bool, latched: bool = False
    ) -> bool:
        """Record ``topic`` from now on (False, logged, if its type cannot be recorded)."""
        try:
            cls = _msg_class(msgtype)
            self.writer.add_topic(topic, msgtype)
        except BagError as err:
            self.get_logger().error(f"cannot record {topic}: {err}")
            return False
        kind = "best_effort" if best_effort or self.config.qos == "best_effort" else "reliable"
        self._header[topic] = bagio.has_header(msgtype)
        self._subs[topic] = self.create_subscription(
            cls, topic, self._callback(topic),
            lockstep.data_qos(self.config.qos_depth, kind, latched), raw=True,
        )  # fmt: skip
        self.get_logger().info(
            f"recording {topic} ({msgtype}, {kind}{', transient local' if latched else ''})"
        )
        if self._planned:  # the declaration lists every recorded topic (the player's check)
            self._declare()
        return True

    def _declare(self) -> None:
        """Declare the recorded topics; without a topic list also :data:`lockstep.ALL_TOPICS`,
        so the player waits until the stages' outputs have matched this recorder too (their
        publishers may not exist yet when the plan comes: their first messages would be lost)."""
        extra = [] if self.config.topics else [lockstep.ALL_TOPICS]
        self._ready.declare(sorted(self._subs) + extra)

    def _on_plan(self, msg: Any) -> None:
        """The player's plan: subscribe to every planned topic recorded, declare them ready."""
        topics, qos = lockstep.decode_plan(msg.data)
        for topic, msgtype in sorted(topics.items()):
            if topic not in self._subs and self._wanted(topic):
                self._subscribe(topic, msgtype, qos == "best_effort")
        self._planned = True
        self._declare()

    def _callback(self, topic: str) -> Any:
        is_frame = topic == self.config.frame_topic

        def on_message(data: bytes) -> None:
            if self._closed:
                return
            limit = self.config.expected_frames
            if is_frame and limit and self.writer.counts.get(topic, 0) >= limit:
                return  # the bag holds exactly expected_frames frames
            stamp = bagio.header_stamp_ns(data) if self._header[topic] else 0
            if self.config.log_time == "header":
                if not self._header[topic]:
                    if self._last_header_ns is None:
                        self._held.append((topic, bytes(data)))
                        self._last_msg = time.monotonic()
                        return
                    stamp = self._last_header_ns
                elif self._last_header_ns is None:
                    for held_topic, held in self._held:
                        self.writer.write(held_topic, stamp, held)
                    self._held.clear()
                self._last_header_ns = max(stamp, self._last_header_ns or stamp)
                log_ns = stamp
            else:
                log_ns = self.get_clock().now().nanoseconds
            self.writer.write(topic, log_ns, data)
            self._last_msg = time.monotonic()
            if is_frame and self._acker is not None and self._header[topic]:
                self._acker.ack(stamp)

        return on_message

    def _on_done(self, msg: Any) -> None:
        self._done = lockstep.decode_done(msg.data)
        self._flush_held()  # no header stamp came before the end: receive time
        self.get_logger().info(f"player done: {self._done}")

    # -- stopping -----------------------------------------------------------------------------
    @property
    def frames_out(self) -> int:
        """Messages recorded on the frame topic (or on the busiest topic)."""
        counts = self.writer.counts
        if self.config.frame_topic in counts:
            return counts[self.config.frame_topic]
        return max(counts.values(), default=0)

    def _check_stop(self) -> None:
        if self.exit_code is not None:  # the spin loop sees exit_code and ends
            return
        cfg = self.config
        idle = time.monotonic() - self._last_msg
        if cfg.expected_frames and self.frames_out >= cfg.expected_frames:
            self.finish(0)
        elif cfg.stop_on_done and self._done is not None:
            promised = {t: n for t, n in self._done.items() if t in self._subs}
            have = self.writer.counts
            if all(have.get(t, 0) >= n for t, n in promised.items()):
                self.finish(0)
            elif idle > cfg.idle_timeout:
                short = {t: (have.get(t, 0), n) for t, n in promised.items() if have.get(t, 0) < n}
                if cfg.qos == "best_effort":  # live mode: losses are expected, counted
                    self.dropped = {t: n - got for t, (got, n) in short.items()}
                    self.finish(0)
                else:
                    self.shortfall = short
                    self.finish(1)
        elif cfg.max_idle and idle > cfg.max_idle:
            self.finish(0)

    def finish(self, code: int) -> None:
        """Finalise the bag (idempotent) and set the exit code."""
        if not self._closed:
            self._closed = True
            with stop_signals_deferred():  # a stop signal now must not leave the bag half-done
                self._flush_held()
                self.writer.close()
        if self.exit_code is None:
            self.exit_code = code
            self._publish_diagnostics(final=True)
            print(self.summary(), flush=True)

    def _flush_held(self) -> None:
        """Write the headerless messages still waiting for a header stamp, at receive time."""
        now = self.get_clock().now().nanoseconds
        for topic, held in self._held:
            self.writer.write(topic, now, held)
        self._held.clear()

    def _publish_diagnostics(self, final: bool = False) -> None:
        """Best-effort mode: per-topic received counts and drops on /diagnostics (the last one,
        at the end, with message 'final: N dropped')."""
        if self._diag_pub is None:
            return
        promised = self._done or {}
        counts = self.writer.counts
        values = [KeyValue(key=f"received {t}", value=str(n)) for t, n in sorted(counts.items())]
        dropped = self.dropped or {
            t: n - counts.get(t, 0) for t, n in promised.items() if t in self._subs
        }
        values += [KeyValue(key=f"dropped {t}", value=str(n)) for t, n in sorted(dropped.items())]
        status = DiagnosticStatus(
            level=DiagnosticStatus.WARN if any(dropped.values()) else DiagnosticStatus.OK,
            name=f"{self.get_fully_qualified_name()}: recorder",
            message=("final: " if final else "")
            + (f"{sum(dropped.values())} dropped" if promised else "recording"),
            hardware_id="glamr",
            values=values,
        )
        array = DiagnosticArray(status=[status])
        array.header.stamp = self.get_clock().now().to_msg()
        if final:
            # The process ends next. A short-lived recorder may not have matched the
            # /diagnostics subscribers yet, so give discovery DISCOVERY_SETTLE_S from the
            # node's creation, then wait for the matched subscribers' acknowledgements. (The
            # lost final statuses seen in tests were fixed by the faster announcements in
            # config/fastdds_profile.xml; this covers recordings shorter than discovery.)
            time.sleep(max(0.0, DISCOVERY_SETTLE_S - (time.monotonic() - self._t_created)))
        self._diag_pub.publish(array)
        if final:
            self._diag_pub.wait_for_all_acked(Duration(seconds=1.0))

    def summary(self) -> str:
        """``N frames out`` with per-topic counts (and any shortfall)."""
        per = ", ".join(f"{t}: {n}" for t, n in sorted(self.writer.counts.items()))
        line = f"{self.frames_out} frames out ({per}) -> {self.config.out}"
        if self.shortfall:
            line += f"; MISSING (got, promised): {self.shortfall}"
        if self.dropped:
            line += f"; dropped (best-effort): {self.dropped}"
        return line

    def destroy_node(self) -> None:
        self.finish(130 if self.exit_code is None else self.exit_code)
        super().destroy_node()


def _run_node(params: dict[str, Any] | None, args: list[str] | None) -> int:
    from rclpy.parameter import Parameter

    os.environ.setdefault("FASTRTPS_DEFAULT_PROFILES_FILE", str(FASTDDS_PROFILE))
    enable_faulthandler()
    install_stop_handlers()
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    node: Recorder | None = None
    try:
        overrides = [Parameter(k, value=v) for k, v in (params or {}).items()]
        node = Recorder(parameter_overrides=overrides)
        code = spin_until_exit(node)
        node.finish(code)
        if node.shortfall:
            print(f"glamr record: error: messages lost: {node.shortfall}", file=sys.stderr)
        return 0 if code == 130 else code
    except KeyboardInterrupt:  # Ctrl-C before spinning: the bag (if any) is finalised below
        return 0
    finally:
        release_signal_handlers()
        if node is not None:
            node.destroy_node()
        try_shutdown()


def main(args: list[str] | None = None) -> int:
    """Console entry point ``glamr_recorder --ros-args -p out:=BAG ...``."""
    try:
        return _run_node(None, args)
    except GlamrError as err:
        print(f"glamr_recorder: error: {err}", file=sys.stderr)
        return 1


# -- glamr record -----------------------------------------------------------------------------
def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``glamr record``."""
    parser.add_argument("--out", "-o", required=True, help="output bag directory (new)")
    parser.add_argument("--topics", nargs="+", default=[], help="topics (default: all)")
    parser.add_argument("--frame-topic", default="/camera/image_raw", help="frames' topic")
    parser.add_argument("--lockstep", action="store_true", help="ack frames (lockstep)")
    parser.add_argument("--log-time", choices=["receive", "header"], default="receive")
    parser.add_argument("--no-stop-on-done", action="store_true", help="ignore the player's done")
    parser.add_argument("--idle-timeout", type=float, default=3.0, help="s after done")
    parser.add_argument("--max-idle", type=float, default=0.0, help="stop after s idle (0: off)")
    parser.add_argument("--expected-frames", type=int, default=0, help="stop after N frames")
    parser.add_argument(
        "--qos", choices=lockstep.QOS_KINDS, default="reliable", help="subscriptions' QoS"
    )


def run(args: argparse.Namespace) -> int:
    """``glamr record``: record until done/SIGINT, print ``N frames out``."""
    params = {
        "out": str(args.out),
        "topics": list(args.topics) or [""],
        "frame_topic": str(args.frame_topic),
        "lockstep": bool(args.lockstep),
        "log_time": str(args.log_time),
        "stop_on_done": not args.no_stop_on_done,
        "idle_timeout": float(args.idle_timeout),
        "max_idle": float(args.max_idle),
        "expected_frames": int(args.expected_frames),
        "qos": str(args.qos),
    }
    return _run_node(params, ["--ros-args"])


if __name__ == "__main__":
    raise SystemExit(main())
