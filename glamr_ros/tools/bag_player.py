"""Bag player node and ``glamr play``: replays a rosbag2 bag (directory or bare .mcap) onto topics.

Publishes every selected topic with its recorded type, as the recorded CDR bytes (untouched:
Image and CompressedImage pass through byte for byte), in log-time order, and publishes
``/clock`` (rosgraph_msgs/Clock = the log time of the message about to go out), so nodes with
``use_sim_time`` follow the bag.

Timing: ``rate`` 1.0 plays in real time (message i goes out at ``t0 + (log_i - log_0) / rate``),
2.0 twice as fast, 0 as fast as possible. ``start_offset`` / ``duration`` (seconds) cut the bag,
``loop`` repeats it, ``topics`` selects, ``remap`` renames (``/from:=/to``).

Offline lockstep (``lockstep``): see :mod:`glamr_ros.graph.lockstep`. At most ``lockstep_window``
frames of ``frame_topic`` are in flight until ``lockstep_consumers`` consumers ack them, so a
slow consumer still gets every frame.

Start-up: the player publishes its plan (topics and types) and, before the first message,
waits for the ready declarations of ``ready_consumers`` consumers (default: the lockstep
consumers) and for a matched subscription per declaring consumer on every topic it publishes,
so no consumer misses the first messages of any topic (:mod:`glamr_ros.graph.lockstep`, start-up
handshake); then until every consumer's outputs have matched the consumers that declared them
(a stage's output, the next stage and the recorder). ``wait_subscribers`` additionally waits
for N matched subscriptions on the frame topic (consumers that do not declare).

``loop`` replays the bag until stopped; with ``loop_restamp`` (the default) every pass's header
stamps, log times and /clock continue after the previous pass's, one frame period later
(offset = the pass's duration + one frame period), so a graph takes the passes as one long
stream instead of dropping every later pass as duplicate stamps; ``loop_restamp`` false
replays the recorded bytes untouched. ``qos`` ``best_effort`` (live mode) publishes
best-effort: a slow subscriber loses messages instead of slowing the player (not with
lockstep).

Before publishing anything the bag is validated in one pass (BagError, exit 1): missing path,
truncated or corrupt MCAP, empty bag, requested topic not in the bag, header stamps going
backwards on a topic (refused; ``allow_non_monotonic`` plays such a bag with a warning), images
in an encoding :mod:`glamr_core.imageconv` cannot decode (refused; ``any_encoding`` plays them).

At the end it prints ``N frames in`` (frames = messages on ``frame_topic``) and exits 0.
"""

from __future__ import annotations

import argparse
import importlib
import os
import struct
import sys
import threading
import time
from dataclasses import dataclass
from typing import Any

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from rclpy.utilities import try_shutdown
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Header, String

from glamr_core import bagio, imageconv
from glamr_core.errors import BagError, ConfigError, EncodingError, GlamrError
from glamr_ros.graph import lockstep
from glamr_ros.graph.lockstep import QOS_DEPTH
from glamr_ros.graph.params import declare_config
from glamr_ros.graph.rosenv import FASTDDS_PROFILE
from glamr_ros.graph.sigsafe import (
    enable_faulthandler,
    install_stop_handlers,
    release_signal_handlers,
    stop_requested,
)

DEFAULT_FRAME_TOPIC = "/camera/image_raw"
# After the awaited subscriptions matched (the writer's side of discovery), the time left for the
# readers' side: a sample sent before a reader has matched its writer is delivered only by the
# reliable protocol's repair, late (the first frame 79 ms late on a loaded machine, a rate-1
# timing test failing about once in a dozen full-suite runs).
MATCH_SETTLE_S = 0.25
_IMAGE_TYPES = ("sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage")


@dataclass(frozen=True)
class PlayerConfig:
    """Parameters of the bag player (ROS parameters of the same names)."""

    bag: str = ""
    """Bag directory (with metadata.yaml) or .mcap file (required)."""
    rate: float = 1.0
    """Playback speed factor: 1.0 real time, 2.0 twice as fast, 0 as fast as possible."""
    start_offset: float = 0.0
    """Seconds to skip from the bag's first message."""
    duration: float = 0.0
    """Seconds to play from the start offset; 0 plays to the end."""
    loop: bool = False
    """Play the bag again and again until stopped."""
    loop_restamp: bool = True
    """With loop: each pass's header stamps (and log times, /clock) continue after the last
    pass's: offset by the pass's duration plus one frame period, so a graph takes the looped
    bag as one long stream; false repeats the recorded stamps in every pass."""
    topics: tuple[str, ...] = ()
    """Topics to play (bag names, before remapping); empty plays all."""
    remap: tuple[str, ...] = ()
    """Topic renames as '/from:=/to'."""
    frame_topic: str = DEFAULT_FRAME_TOPIC
    """Topic (bag name) whose messages are the frames counted and flow-controlled; if the bag
    lacks it, the first Image or CompressedImage topic is used."""
    lockstep: bool = False
    """Offline lockstep: wait for consumers' acks on /glamr/lockstep/ack."""
    lockstep_window: int = 4
    """Lockstep: most frames in flight (<= consumers' queue depth, 100)."""
    lockstep_consumers: int = 1
    """Lockstep: how many distinct consumers must ack each frame."""
    ack_timeout: float = 60.0
    """Lockstep: seconds without room in the window before giving up (exit 1)."""
    wait_subscribers: int = 0
    """Before playing, wait until the frame topic has this many matched subscriptions
    (0: lockstep waits for lockstep_consumers; set it when the consumers are a chain of stages
    of which only the first subscribes to the frame topic)."""
    ready_consumers: int = -1
    """Before playing, wait for the ready declarations (/glamr/lockstep/ready) of this many
    consumers, then until every topic they declared has one matched subscription per declaring
    consumer; -1: lockstep_consumers with lockstep, else 0 (no handshake)."""
    qos: str = "reliable"
    """QoS reliability of the played topics: 'reliable' (offline, nothing lost) or
    'best_effort' (live mode: slow subscribers drop messages; not with lockstep)."""
    wait_timeout: float = 30.0
    """Seconds to wait for subscribers before giving up (exit 1)."""
    start_timeout: float = 0.0
    """Seconds the start-up handshake waits for the consumers (0: ``wait_timeout``); larger when
    the player starts beside a graph that is still loading its models (``glamr run``)."""
    allow_non_monotonic: bool = False
    """Play a bag whose header stamps go backwards (warn instead of refusing)."""
    clock: bool = True
    """Publish /clock."""
    any_encoding: bool = False
    """Play images in encodings glamr_core.imageconv cannot decode (refused by default)."""
    qos_depth: int = QOS_DEPTH
    """History depth of the reliable publishers."""
    pace_topic: str = ""
    """Offline pacing (empty: off): a topic whose messages' header stamps are the frames the
    graph has finished (glamr run: /humans/global_poses); at most pace_window frames are sent
    beyond the newest stamp seen there, so a later stage slower than the first (which alone
    acks, lockstep) cannot pile up an unbounded input queue (memory grew without bound)."""
    pace_type: str = "glamr_msgs/msg/HumanPoseArray"
    """Pacing: the message type of pace_topic (its first field is a std_msgs/Header)."""
    pace_window: int = 150
    """Pacing: most frames sent beyond the newest finished one; more than the graph's total
    lag in input frames plus lockstep_window, or the stream cannot finish."""
    pace_timeout: float = 10.0
    """Pacing: seconds without progress on pace_topic after which the next frame is sent
    anyway (a graph that finishes nothing, every frame rejected, must not stall the run)."""

    @property
    def remap_pairs(self) -> dict[str, str]:
        """``remap`` as ``{from: to}`` (ConfigError for an item that is not '/from:=/to')."""
        pairs: dict[str, str] = {}
        for item in self.remap:
            src, sep, dst = item.partition(":=")
            if not sep or not src or not dst:
                raise ConfigError(f"remap {item!r} is not '/from:=/to'")
            pairs[src] = dst
        return pairs

    def validated(self) -> PlayerConfig:
        """Check value ranges; ConfigError with what to change."""
        if self.rate < 0:
            raise ConfigError(f"rate must be >= 0 (0 = as fast as possible), got {self.rate}")
        if self.start_offset < 0 or self.duration < 0:
            raise ConfigError("start_offset and duration must be >= 0 seconds")
        if self.lockstep_window < 1 or self.lockstep_window > self.qos_depth:
            raise ConfigError(
                f"lockstep_window must be in 1..qos_depth ({self.qos_depth}), "
                f"got {self.lockstep_window}"
            )
        if self.lockstep_consumers < 1:
            raise ConfigError("lockstep_consumers must be >= 1")
        if self.pace_topic and (self.pace_window < 1 or self.pace_timeout <= 0):
            raise ConfigError("pace_window must be >= 1 and pace_timeout > 0")
        if self.ready_consumers < -1 or self.wait_subscribers < 0:
            raise ConfigError("ready_consumers must be >= -1 and wait_subscribers >= 0")
        if self.start_timeout < 0:
            raise ConfigError(f"start_timeout must be >= 0, got {self.start_timeout}")
        if self.qos not in lockstep.QOS_KINDS:
            raise ConfigError(f"qos must be one of {lockstep.QOS_KINDS}, got {self.qos!r}")
        if self.lockstep and self.qos != "reliable":
            raise ConfigError(
                "lockstep needs qos 'reliable' (a best-effort frame may be lost and never "
                "acked); use qos 'best_effort' without lockstep (live mode)"
            )
        if not self.bag:
            raise ConfigError("parameter 'bag' is empty: give the bag to play")
        self.remap_pairs  # noqa: B018 (checks every remap item)
        return self


def _msg_class(msgtype: str) -> Any:
    """The rclpy message class for 'pkg/msg/Name'; BagError if its package is not installed."""
    pkg, _, name = msgtype.split("/")
    try:
        return getattr(importlib.import_module(f"{pkg}.msg"), name)
    except (ImportError, AttributeError) as err:
        raise BagError(
            f"the bag has type {msgtype} but its Python interface package {pkg} is not "
            "installed; install it (or skip that topic with --topics)"
        ) from err


def _time_msg(stamp_ns: int) -> Any:
    clock = Clock()
    clock.clock.sec, clock.clock.nanosec = divmod(stamp_ns, 1_000_000_000)
    return clock


class BagPlayer(Node):
    """Plays a bag (see the module docstring). Raises SystemExit(code) from a timer at the end."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("bag_player", **kwargs)
        self.config = declare_config(self, PlayerConfig, "bag_player").validated()
        self.exit_code: int | None = None
        self.frames_in = 0
        self.counts: dict[str, int] = {}
        self.late_max_s = 0.0
        self._summary_printed = False

        self._reader = bagio.BagReader(self.config.bag)
        try:
            self._prepare()
        except BaseException:
            self._reader.close()
            raise
        self._stop = threading.Event()
        self._offset_ns = 0  # loop_restamp: added to the stamps of the pass being played
        self._thread = threading.Thread(target=self._run_thread, name="bag_player", daemon=True)
        self._finish_timer = self.create_timer(0.05, self._check_finished)
        self._thread.start()

    # -- set-up -------------------------------------------------------------------------------
    def _prepare(self) -> None:
        cfg = self.config
        reader = self._reader
        topics = reader.require_topics(cfg.topics) if cfg.topics else list(reader.topics)
        for src in cfg.remap_pairs:
            if src not in reader.topics:
                raise BagError(
                    f"remap source {src} is not a topic of the bag; topics: {list(reader.topics)}"
                )
        self.topics = topics
        self.frame_topic = self._pick_frame_topic(topics)
        duration = cfg.duration if cfg.duration > 0 else None
        try:
            self.expected = reader.check_stamps(
                topics, cfg.start_offset, duration, None if cfg.any_encoding else self._inspect
            )
        except BagError as err:
            if not (cfg.allow_non_monotonic and "go backwards" in str(err)):
                raise
            self.get_logger().warning(f"{err} (playing anyway: allow_non_monotonic)")
        qos = lockstep.data_qos(cfg.qos_depth, cfg.qos)
        self._pubs: dict[str, Any] = {}
        plan: dict[str, str] = {}
        for topic in topics:
            msgtype = reader.topics[topic].msgtype
            out = cfg.remap_pairs.get(topic, topic)
            self._pubs[topic] = self.create_publisher(_msg_class(msgtype), out, qos)
            plan[self._pubs[topic].topic_name] = msgtype
            self.counts[out] = 0
        self._clock_pub = self.create_publisher(Clock, "/clock", 10) if cfg.clock else None
        self._done_pub = self.create_publisher(String, lockstep.DONE_TOPIC, lockstep.done_qos())
        self._plan_pub = self.create_publisher(String, lockstep.PLAN_TOPIC, lockstep.ready_qos())
        self._plan_text = lockstep.encode_plan(plan, cfg.qos)
        self._ready: dict[str, list[str]] = {}
        self._ready_publishes: dict[str, dict[str, int]] = {}
        self._ready_lock = threading.Lock()
        # one historical sample per consumer arrives at once: keep them all (not only the last)
        ready_sub = lockstep.ready_qos()
        ready_sub.depth = QOS_DEPTH
        self.create_subscription(String, lockstep.READY_TOPIC, self._on_ready, ready_sub)
        self.window: lockstep.FlowWindow | None = None
        if cfg.lockstep:
            if self.frame_topic is None:
                raise BagError(
                    "lockstep needs a frame topic with a std_msgs/Header (an Image or "
                    f"CompressedImage topic); the bag has {list(reader.topics)}: set frame_topic"
                )
            self.window = lockstep.FlowWindow(cfg.lockstep_window, cfg.lockstep_consumers)
            self.create_subscription(Header, lockstep.ACK_TOPIC, self._on_ack, lockstep.ack_qos())
        self.pace: lockstep.FlowWindow | None = None
        self.pace_timeouts = 0
        if cfg.pace_topic and self.frame_topic is not None:
            self.pace = lockstep.FlowWindow(cfg.pace_window, 1)
            self.create_subscription(_msg_class(cfg.pace_type), cfg.pace_topic, self._on_pace,
                                     lockstep.data_qos(cfg.qos_depth), raw=True)  # fmt: skip

    def _inspect(self, msg: bagio.BagMessage) -> None:
        """Refuse images the GLAMR consumers cannot decode (see glamr_core.imageconv)."""
        if msg.msgtype in _IMAGE_TYPES:
            try:
                imageconv.check_message(msg.msgtype, self._reader.deserialize(msg))
            except EncodingError as err:
                raise EncodingError(
                    f"{msg.topic} in {self.config.bag!r}: {err}; or pass --any-encoding to "
                    "play it anyway"
                ) from err

    def _pick_frame_topic(self, topics: list[str]) -> str | None:
        types = {t: self._reader.topics[t].msgtype for t in topics}
        if self.config.frame_topic in types and bagio.has_header(types[self.config.frame_topic]):
            return self.config.frame_topic
        for t, ty in types.items():
            if ty in _IMAGE_TYPES:
                return t
        return None

    def _on_ready(self, msg: Any) -> None:
        consumer, topics, publishes = lockstep.decode_ready(msg.data)
        with self._ready_lock:
            self._ready[consumer] = topics
            self._ready_publishes[consumer] = publishes

    def _on_pace(self, data: bytes) -> None:
        assert self.pace is not None
        self.pace.ack("pace", bagio.header_stamp_ns(data))

    def _wait_pace(self) -> None:
        """Pacing: wait for room (fewer than pace_window frames beyond the newest finished),
        at most pace_timeout s without progress."""
        assert self.pace is not None
        deadline = time.monotonic() + self.config.pace_timeout
        before = self.pace.in_flight
        while not self.pace.wait_room(0.1):
            if self._stop.is_set():
                return
            now_in = self.pace.in_flight
            if now_in < before:  # progress: wait on
                before, deadline = now_in, time.monotonic() + self.config.pace_timeout
            elif time.monotonic() > deadline:
                self.pace_timeouts += 1
                if self.pace_timeouts == 1:
                    self.get_logger().warning(
                        f"pacing: nothing finished on {self.config.pace_topic} for "
                        f"{self.config.pace_timeout:g} s with {now_in} frames in flight; "
                        "sending on"
                    )
                return

    def _on_ack(self, msg: Any) -> None:
        assert self.window is not None
        self.window.ack(msg.frame_id, msg.stamp.sec * 1_000_000_000 + msg.stamp.nanosec)

    # -- playing ------------------------------------------------------------------------------
    def _run_thread(self) -> None:
        try:
            self._wait_for_subscribers()
            while True:
                first, last, frames = self._play_once()
                if not self.config.loop or self._stop.is_set():
                    break
                if self.config.loop_restamp and last is not None and first is not None:
                    period = (last - first) // max(frames - 1, 1) if frames > 1 else 33_333_333
                    self._offset_ns += last - first + max(period, 1)
            if self.window is not None:
                self._wait_window(self.window.wait_drained)
            if self._stop.is_set():
                self.exit_code = 130
                return
            self._wait_all_acked()
            self._publish_done()
            self.exit_code = 0
        except GlamrError as err:
            self.get_logger().error(str(err))
            print(f"glamr play: error: {err}", file=sys.stderr, flush=True)
            self.exit_code = 1
        except Exception as err:  # a bug: report it, exit non-zero
            if self._stop.is_set():
                self.exit_code = 130
                return
            self.get_logger().error(f"player failed: {err!r}")
            self.exit_code = 1
            raise

    def _publish_done(self) -> None:
        """Publish the done message once the consumers that declared ready have matched the
        done topic, and wait until they acknowledged it. Transient local only serves late
        subscribers while the publisher lives, and the player exits right after: a recorder
        whose done subscription was still unmatched then never heard the end and waited
        forever (seen once in a fresh-clone demo run)."""
        from rclpy.duration import Duration

        need = self.ready_needed
        deadline = time.monotonic() + float(self.config.wait_timeout)
        while self._done_pub.get_subscription_count() < need and time.monotonic() < deadline:
            if self._stop.wait(0.01):
                return
        if self._done_pub.get_subscription_count() < need:
            self.get_logger().warning(
                f"{lockstep.DONE_TOPIC}: {self._done_pub.get_subscription_count()} of {need} "
                f"consumers matched after {self.config.wait_timeout} s; publishing anyway"
            )
        self._done_pub.publish(String(data=lockstep.encode_done(self.counts)))
        if not self._done_pub.wait_for_all_acked(Duration(seconds=float(self.config.wait_timeout))):
            self.get_logger().warning(f"{lockstep.DONE_TOPIC}: not acknowledged by every consumer")

    def _wait_all_acked(self) -> None:
        """Reliable QoS: wait until every matched subscriber has acknowledged every published
        message before announcing the end, so the done message cannot overtake data still in
        flight on another topic (seen without lockstep: a recorder got 1 of 3 messages)."""
        from rclpy.duration import Duration

        timeout = Duration(seconds=float(self.config.wait_timeout))
        for pub in self._pubs.values():
            if not pub.wait_for_all_acked(timeout):
                self.get_logger().warning(
                    f"{pub.topic_name}: not every subscriber acknowledged every message within "
                    f"{self.config.wait_timeout} s"
                )

    @property
    def ready_needed(self) -> int:
        """How many consumers' ready declarations the player waits for before playing."""
        cfg = self.config
        if cfg.ready_consumers >= 0:
            return cfg.ready_consumers
        return cfg.lockstep_consumers if cfg.lockstep else 0

    def _wait_for_subscribers(self) -> None:
        """The start-up handshake (see :mod:`glamr_ros.graph.lockstep`): publish the plan, wait for
        ``ready_needed`` declarations, then for the matched subscriptions they promise (and
        ``wait_subscribers`` on the frame topic). BagError after ``start_timeout`` (or
        ``wait_timeout``)."""
        cfg = self.config
        self._plan_pub.publish(String(data=self._plan_text))
        timeout = cfg.start_timeout or cfg.wait_timeout
        deadline = time.monotonic() + timeout
        ready_needed = self.ready_needed
        while True:
            with self._ready_lock:
                declared = dict(self._ready)
            if len(declared) >= ready_needed:
                break
            if time.monotonic() > deadline:
                raise BagError(
                    f"only {len(declared)} of {ready_needed} consumer(s) declared ready on "
                    f"{lockstep.READY_TOPIC} after {timeout} s (seen: "
                    f"{sorted(declared) or 'none'}); start the consumer(s) first (same "
                    "ROS_DOMAIN_ID) or lower ready_consumers"
                )
            if self._stop.wait(0.02):
                return
        pubs = {p.topic_name: p for p in self._pubs.values()}
        if self._clock_pub is not None:
            pubs[self._clock_pub.topic_name] = self._clock_pub
        need = lockstep.subscription_needs(declared, list(pubs)) if ready_needed else {}
        floor = cfg.wait_subscribers or (cfg.lockstep_consumers if cfg.lockstep else 0)
        if self.frame_topic is not None and floor:
            frame = self._pubs[self.frame_topic].topic_name
            need[frame] = max(need.get(frame, 0), floor)
        while True:
            short = {
                t: (pubs[t].get_subscription_count(), n)
                for t, n in need.items()
                if pubs[t].get_subscription_count() < n
            }
            if not short:
                break
            if time.monotonic() > deadline:
                raise BagError(
                    f"matched subscriptions (have, need) {short} after {timeout} s "
                    f"(ready consumers: {sorted(declared) or 'none'}); start the consumer(s) "
                    "first (same ROS_DOMAIN_ID) or lower wait_subscribers/ready_consumers"
                )
            if self._stop.wait(0.005):
                return
        chain = self._wait_chain(deadline) if ready_needed else 0
        if any(need.values()) and self._stop.wait(MATCH_SETTLE_S):
            return
        if any(need.values()):
            matched = ", ".join(f"{t} x{n}" for t, n in sorted(need.items()) if n)
            between = f"; {chain} topics between the consumers matched" if chain else ""
            self.get_logger().info(
                f"ready: {sorted(declared) or 'no declarations'}; matched {matched}{between}"
            )

    def _wait_chain(self, deadline: float) -> int:
        """Wait until each consumer's published topics have matched the other consumers that
        declared them (stage -> stage -> recorder; :func:`lockstep.chain_shortfalls`): a
        stage's first output is not sent before its readers can get it. The number of such
        topics; BagError at ``deadline``."""
        while True:
            with self._ready_lock:
                declared = dict(self._ready)
                publishes = dict(self._ready_publishes)
            short = lockstep.chain_shortfalls(declared, publishes)
            if not short:
                return sum(map(len, lockstep.chain_needs(declared, publishes).values()))
            if time.monotonic() > deadline:
                text = "; ".join(f"{pid}: {t} matched {have} of {n}"
                                 for pid, ts in sorted(short.items())
                                 for t, (have, n) in sorted(ts.items()))  # fmt: skip
                raise BagError(
                    f"consumers' outputs not matched by the consumers that declared them after "
                    f"{self.config.wait_timeout} s ({text}); a QoS mismatch, or discovery "
                    "between the nodes failing (same ROS_DOMAIN_ID and transport?)"
                )
            if self._stop.wait(0.01):
                return 0

    def _play_once(self) -> tuple[int | None, int | None, int]:
        """One pass; returns (first, last log time, frames) of the pass (before the offset)."""
        cfg = self.config
        duration = cfg.duration if cfg.duration > 0 else None
        t0_wall: float | None = None
        t0_log = 0
        first: int | None = None
        last: int | None = None
        frames = 0
        offset = self._offset_ns
        for msg in self._reader.messages(self.topics, cfg.start_offset, duration):
            if self._stop.is_set():
                return first, last, frames
            first = msg.stamp_ns if first is None else first
            last = msg.stamp_ns
            if offset:
                msg = msg._replace(stamp_ns=msg.stamp_ns + offset, data=self._shifted(msg, offset))
            is_frame = msg.topic == self.frame_topic
            frames += int(is_frame)
            if is_frame and self.pace is not None:
                self._wait_pace()
            if is_frame and self.window is not None:
                self._wait_window(self.window.wait_room)
                if self._stop.is_set():
                    return first, last, frames
            if cfg.rate > 0:
                if t0_wall is None:
                    t0_wall, t0_log = time.perf_counter(), msg.stamp_ns
                target = t0_wall + (msg.stamp_ns - t0_log) / 1e9 / cfg.rate
                self._sleep_until(target)
                self.late_max_s = max(self.late_max_s, time.perf_counter() - target)
            if self._clock_pub is not None:
                self._clock_pub.publish(_time_msg(msg.stamp_ns))
            if is_frame and self.window is not None:
                self.window.sent(bagio.header_stamp_ns(msg.data))
            if is_frame and self.pace is not None:
                self.pace.sent(bagio.header_stamp_ns(msg.data))
            data = msg.data if isinstance(msg.data, bytes) else bytes(msg.data)
            pub = self._pubs[msg.topic]
            pub.publish(data)
            self.counts[pub.topic_name] += 1
            if is_frame:
                self.frames_in += 1
        if self.window is not None and cfg.loop:
            # Stamps repeat in the next loop: let the consumers finish this one first.
            self._wait_window(self.window.wait_drained)
            self.window.reset()
        if self.pace is not None and cfg.loop and not cfg.loop_restamp:
            self.pace.reset()  # the next pass's stamps repeat this one's
        return first, last, frames

    def _shifted(self, msg: bagio.BagMessage, offset: int) -> bytes | memoryview:
        """``msg``'s bytes with its header stamp moved by ``offset`` ns (loop_restamp)."""
        if not bagio.has_header(msg.msgtype) or len(msg.data) < 12:
            return msg.data
        data = bytes(msg.data)
        endian = "<" if data[1] == 1 else ">"
        sec, nsec = divmod(bagio.header_stamp_ns(data) + offset, 1_000_000_000)
        return data[:4] + struct.pack(f"{endian}iI", sec, nsec) + data[12:]

    def _wait_window(self, wait: Any) -> None:
        """Call ``wait(0.2)`` until it is True, the node stops, or ack_timeout passes."""
        deadline = time.monotonic() + self.config.ack_timeout
        while not wait(0.2):
            if self._stop.is_set():
                return
            if time.monotonic() > deadline:
                raise BagError(self._ack_timeout_text())

    def _sleep_until(self, target: float) -> None:
        while True:
            left = target - time.perf_counter()
            if left <= 0 or self._stop.is_set():
                return
            # sleep coarse, then spin the last half millisecond for precise timing
            if left > 0.002:
                self._stop.wait(left - 0.001)
            else:
                time.sleep(0)

    def _ack_timeout_text(self) -> str:
        assert self.window is not None
        return (
            f"lockstep: no ack for {self.config.ack_timeout} s with {self.window.in_flight} "
            f"frame(s) in flight; acks seen from {self.window.consumer_ids or 'nobody'} "
            f"(expected {self.config.lockstep_consumers} consumer(s) on {lockstep.ACK_TOPIC}); "
            "is the consumer running and acking?"
        )

    def _check_finished(self) -> None:
        if self.exit_code is not None:  # the spin loop sees exit_code and ends
            self.print_summary()

    def print_summary(self) -> None:
        """Print :meth:`summary` to stdout once (also under the launcher)."""
        if not self._summary_printed:
            self._summary_printed = True
            print(self.summary(), flush=True)

    def summary(self) -> str:
        """``N frames in`` line with per-topic counts."""
        per = ", ".join(f"{t}: {n}" for t, n in sorted(self.counts.items()))
        return f"{self.frames_in} frames in ({per})"

    def destroy_node(self) -> None:
        if self.exit_code is not None:  # the spin loop may end before _check_finished ran
            self.print_summary()
        self._stop.set()
        if hasattr(self, "_thread") and self._thread.is_alive():
            self._thread.join(timeout=5.0)
        self._reader.close()
        super().destroy_node()


def spin_until_exit(node: Node) -> int:
    """Spin ``node`` on :func:`glamr_ros.graph.node_runner.single_executor` until it sets its
    ``exit_code`` (or raises SystemExit), or until SIGINT / SIGTERM (130).

    Stop signals: the :data:`glamr_ros.graph.sigsafe.STOP` flag (polled every 0.1 s) where the
    process installed it, else rclpy's KeyboardInterrupt / ExternalShutdownException. rclpy's
    signal handling is released before the executor goes away (an rclpy 7.1 use-after-free on
    Ctrl-C otherwise, see :mod:`glamr_ros.graph.sigsafe`): call it once per process, at the end.
    """
    from glamr_ros.graph.node_runner import single_executor

    executor = single_executor()
    try:
        executor.add_node(node)
        while not stop_requested():  # SIGINT / SIGTERM (install_stop_handlers); else rclpy's
            code = getattr(node, "exit_code", None)
            if code is not None:
                return int(code)
            executor.spin_once(timeout_sec=0.1)
        return 130
    except SystemExit as stop:
        return int(stop.code or 0)
    except (KeyboardInterrupt, ExternalShutdownException):
        return 130
    finally:
        release_signal_handlers()
        executor.remove_node(node)
        executor.shutdown(timeout_sec=0)
    return 0


def _run_node(params: dict[str, Any] | None, args: list[str] | None, lateness: bool) -> int:
    """Run a BagPlayer with ``params`` (ROS parameter overrides) until it ends or a stop
    signal; returns its exit code (130 on a stop signal). Shared by :func:`main` and
    :func:`run`."""
    from rclpy.parameter import Parameter

    os.environ.setdefault("FASTRTPS_DEFAULT_PROFILES_FILE", str(FASTDDS_PROFILE))
    enable_faulthandler()
    install_stop_handlers()
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    node: BagPlayer | None = None
    try:
        overrides = [Parameter(k, value=v) for k, v in (params or {}).items()]
        node = BagPlayer(parameter_overrides=overrides)
        code = spin_until_exit(node)
        node.print_summary()
        if lateness and node.late_max_s > 0:
            print(f"max lateness {node.late_max_s * 1e3:.2f} ms", flush=True)
        return code
    except KeyboardInterrupt:  # Ctrl-C before spinning
        return 130
    finally:
        release_signal_handlers()
        if node is not None:
            node.destroy_node()
        try_shutdown()


def main(args: list[str] | None = None) -> int:
    """Console entry point ``glamr_bag_player --ros-args -p bag:=BAG ...``."""
    try:
        return _run_node(None, args, lateness=False)
    except GlamrError as err:
        print(f"glamr_bag_player: error: {err}", file=sys.stderr)
        return 1


# -- glamr play -------------------------------------------------------------------------------
def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``glamr play``."""
    parser.add_argument("bag", help="bag directory (with metadata.yaml) or .mcap file")
    parser.add_argument("--rate", type=float, default=1.0, help="1 real time, 0 fastest")
    parser.add_argument("--start-offset", type=float, default=0.0, help="seconds to skip")
    parser.add_argument("--duration", type=float, default=0.0, help="seconds to play (0: all)")
    parser.add_argument("--loop", action="store_true", help="repeat until Ctrl-C; each pass's "
                        "stamps continue after the last pass's (the pass's duration + one frame "
                        "period later) unless --no-loop-restamp")  # fmt: skip
    parser.add_argument("--no-loop-restamp", action="store_true",
                        help="with --loop: replay the recorded stamps in every pass")
    parser.add_argument("--topics", nargs="+", default=[], help="topics to play (default all)")
    parser.add_argument("--remap", nargs="+", default=[], metavar="FROM:=TO", help="rename")
    parser.add_argument("--frame-topic", default=DEFAULT_FRAME_TOPIC, help="frames' topic")
    parser.add_argument("--lockstep", action="store_true", help="offline flow control by acks")
    parser.add_argument("--window", type=int, default=4, help="lockstep frames in flight")
    parser.add_argument("--consumers", type=int, default=1, help="lockstep consumers to wait for")
    parser.add_argument("--ack-timeout", type=float, default=60.0, help="lockstep ack timeout s")
    parser.add_argument("--wait-subscribers", type=int, default=0, help="wait for N subscribers")
    parser.add_argument("--wait-timeout", type=float, default=30.0, help="seconds to wait")
    parser.add_argument(
        "--ready-consumers", type=int, default=-1,
        help="wait for N consumers' ready declarations (-1: --consumers with --lockstep, else 0)",
    )  # fmt: skip
    parser.add_argument(
        "--qos", choices=lockstep.QOS_KINDS, default="reliable", help="played topics' QoS"
    )
    parser.add_argument("--allow-non-monotonic", action="store_true", help="warn, do not refuse")
    parser.add_argument("--no-clock", action="store_true", help="do not publish /clock")
    parser.add_argument("--any-encoding", action="store_true", help="play unsupported images")
    parser.add_argument("--pace-topic", default="", help="send at most --pace-window frames "
                        "beyond the newest header stamp seen on this topic (glamr run: "
                        "/humans/global_poses)")  # fmt: skip
    parser.add_argument("--pace-type", default=PlayerConfig.pace_type, help="its message type")
    parser.add_argument("--pace-window", type=int, default=PlayerConfig.pace_window,
                        help="pacing: frames beyond the newest finished (default %(default)s)")
    parser.add_argument("--pace-timeout", type=float, default=PlayerConfig.pace_timeout,
                        help="pacing: s without progress before sending on (default "
                        "%(default)s)")  # fmt: skip


def overrides_from_args(args: argparse.Namespace) -> dict[str, Any]:
    """ROS parameter values for ``glamr play`` arguments."""
    return {
        "bag": str(args.bag),
        "rate": float(args.rate),
        "start_offset": float(args.start_offset),
        "duration": float(args.duration),
        "loop": bool(args.loop),
        "loop_restamp": not args.no_loop_restamp,
        "topics": list(args.topics) or [""],
        "remap": list(args.remap) or [""],
        "frame_topic": str(args.frame_topic),
        "lockstep": bool(args.lockstep),
        "lockstep_window": int(args.window),
        "lockstep_consumers": int(args.consumers),
        "ack_timeout": float(args.ack_timeout),
        "wait_subscribers": int(args.wait_subscribers),
        "wait_timeout": float(args.wait_timeout),
        "ready_consumers": int(args.ready_consumers),
        "qos": str(args.qos),
        "allow_non_monotonic": bool(args.allow_non_monotonic),
        "clock": not args.no_clock,
        "any_encoding": bool(args.any_encoding),
        "pace_topic": str(args.pace_topic),
        "pace_type": str(args.pace_type),
        "pace_window": int(args.pace_window),
        "pace_timeout": float(args.pace_timeout),
    }


def run(args: argparse.Namespace) -> int:
    """``glamr play``: play the bag, print ``N frames in``; 1 on bad input."""
    # Validate the bag before starting ROS (fast failure, no DDS participant for nothing).
    with bagio.BagReader(args.bag) as bag:
        if args.topics:
            bag.require_topics(args.topics)
    return _run_node(overrides_from_args(args), ["--ros-args"], lateness=True)


if __name__ == "__main__":
    raise SystemExit(main())
