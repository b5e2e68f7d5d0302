"""The offline lockstep protocol: flow control so a consumer gets every frame, however slow.

Defined here once; the bag player, the recorder and every stage node that takes part use it.

Protocol
--------
- The player publishes *frames* on one **frame topic** (default ``/camera/image_raw``; any type
  whose first field is a ``std_msgs/Header``) and other recorded topics in time order in between.
  Everything goes out with reliable QoS (depth :data:`QOS_DEPTH`).
- Each **consumer** (a stage node, the recorder) publishes on :data:`ACK_TOPIC`
  (``std_msgs/msg/Header``) after it has *finished* with a frame: ``stamp`` = the header stamp
  of the last frame it is done with (its output for that frame is published), ``frame_id`` =
  the consumer's id (its fully qualified node name). Acks are cumulative: acking stamp s acks
  every frame stamped <= s. A stage with a fixed lag acks a frame once that frame's input has
  been taken in (the lag frames still go out when the player says it is done).
- The player keeps at most ``window`` frames in flight: frames sent whose stamp is later than
  the smallest latest-ack over the ``consumers`` it expects. With ``window`` at most the
  consumers' subscription depth nothing is ever dropped, at any speed.
- **Start-up handshake** (so nobody misses the first messages of any topic): before publishing
  data the player publishes a :data:`PLAN_TOPIC` ``std_msgs/msg/String``, JSON
  ``{"topics": {topic: type, ...}, "qos": "reliable"|"best_effort"}`` (transient local: a
  consumer that starts later still gets it). Each consumer, once it has created its
  subscriptions, publishes on :data:`READY_TOPIC` (``std_msgs/msg/String``, transient local)
  JSON ``{"id": consumer id, "topics": [subscribed topics]}`` (:class:`ReadyDeclarer`; an
  :class:`Acker` declares its node's subscriptions when it is made). The player waits for the
  declarations of ``ready_consumers`` distinct consumers, then until each topic it publishes
  has at least as many *matched* subscriptions (``Publisher.get_subscription_count()``) as
  consumers declared it, and only then sends the first message. A declaration is the
  consumer's promise that its subscriptions exist; the matched count is the player's side of
  the DDS match (a reliable writer delivers only to readers it has matched), so the first
  message of every declared topic reaches every declared consumer. A declaration also holds
  ``"publishes": {topic: matched subscriptions}`` of the consumer's own publishers and is sent
  again when a count changes; the player further waits until each consumer's topic has
  matched as many subscriptions as other consumers declared on it (:func:`chain_shortfalls`),
  so a stage's first output reaches the next stage and the recorder too.
- At the end the player waits for all frames to be acked (or ``ack_timeout_s``), then publishes
  a :data:`DONE_TOPIC` ``std_msgs/msg/String`` holding JSON ``{"topic": published count, ...}``
  (transient-local, so a late subscriber gets it), then exits. The recorder stops when it has
  what the done message promises for the topics it records, or after an idle timeout.

:class:`FlowWindow` is the player's side as plain logic (thread-safe, no ROS);
:class:`Acker` is the consumer's side, one line per processed frame.
"""

from __future__ import annotations

import contextlib
import json
import threading
import time
from collections import deque
from typing import Any

ACK_TOPIC = "/glamr/lockstep/ack"
"""Consumers publish std_msgs/msg/Header here: stamp = last finished frame, frame_id = id."""
DONE_TOPIC = "/glamr/player/done"
"""The player publishes std_msgs/msg/String JSON {topic: count} here when it has finished."""
READY_TOPIC = "/glamr/lockstep/ready"
"""Consumers publish std_msgs/msg/String JSON {"id": ..., "topics": [...]} here when subscribed."""
PLAN_TOPIC = "/glamr/player/plan"
"""The player publishes std_msgs/msg/String JSON {"topics": {topic: type}, "qos": ...} here."""
QOS_DEPTH = 100
"""History depth of lockstep publishers and subscriptions (reliable); window must be <= it."""


def ack_qos() -> Any:
    """QoS of the ack topic: reliable, keep last :data:`QOS_DEPTH`."""
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(
        depth=QOS_DEPTH, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST
    )


def done_qos() -> Any:
    """QoS of the done topic: reliable, transient local, depth 1."""
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(
        depth=1,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL,
    )


QOS_KINDS = ("reliable", "best_effort")
"""Values of the player's and recorder's ``qos`` parameter."""


def data_qos(depth: int = QOS_DEPTH, kind: str = "reliable", latched: bool = False) -> Any:
    """QoS of played/recorded data: keep last ``depth``, reliable (offline mode: nothing lost)
    or ``kind="best_effort"`` (live mode: a slow subscriber loses messages instead of slowing
    the publisher). ``latched``: transient local, for topics that appear mid-run (a
    subscriber that matches late still gets the last ``depth`` messages)."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    if kind not in QOS_KINDS:
        raise ValueError(f"qos kind must be one of {QOS_KINDS}, got {kind!r}")
    reliability = (
        ReliabilityPolicy.RELIABLE if kind == "reliable" else ReliabilityPolicy.BEST_EFFORT
    )
    durability = DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE
    return QoSProfile(depth=depth, reliability=reliability, history=HistoryPolicy.KEEP_LAST,
                      durability=durability)  # fmt: skip


def encode_plan(topics: dict[str, str], qos: str) -> str:
    """The plan message's text: ``topics`` {published name: 'pkg/msg/Type'}, ``qos`` kind."""
    return json.dumps({"topics": topics, "qos": qos}, sort_keys=True)


def decode_plan(text: str) -> tuple[dict[str, str], str]:
    """Inverse of :func:`encode_plan`: (topics, qos kind)."""
    raw = json.loads(text)
    return {str(k): str(v) for k, v in raw["topics"].items()}, str(raw["qos"])


def encode_ready(consumer_id: str, topics: list[str],
                 publishes: dict[str, int] | None = None) -> str:  # fmt: skip
    """The ready message's text: ``consumer_id`` has subscriptions on ``topics``; its
    publishers' matched subscription counts ``publishes`` {topic: matched}."""
    raw: dict[str, Any] = {"id": consumer_id, "topics": sorted(set(topics))}
    if publishes:
        raw["publishes"] = dict(sorted(publishes.items()))
    return json.dumps(raw)


def decode_ready(text: str) -> tuple[str, list[str], dict[str, int]]:
    """Inverse of :func:`encode_ready`: (consumer id, topics, publishes)."""
    raw = json.loads(text)
    publishes = {str(t): int(n) for t, n in raw.get("publishes", {}).items()}
    return str(raw["id"]), [str(t) for t in raw["topics"]], publishes


def subscription_needs(declared: dict[str, list[str]], published: list[str]) -> dict[str, int]:
    """How many matched subscriptions each ``published`` topic needs: the number of consumers
    (``declared`` {id: topics}) that declared it. Topics nobody declared need 0."""
    return {t: sum(t in topics for topics in declared.values()) for t in published}


ALL_TOPICS = "*"
"""In a declaration's topics: the consumer reads every topic the other consumers publish (the
recorder without a topic list). The player then also waits for its match on each of them
(:func:`chain_needs`), though the consumer can only subscribe once it has discovered them."""


def chain_needs(declared: dict[str, list[str]], publishes: dict[str, dict[str, int]]
                ) -> dict[str, dict[str, tuple[int, int]]]:  # fmt: skip
    """Between the consumers themselves (stage -> stage -> recorder): for each consumer's
    published topic that other consumers declared subscriptions on (by name or by
    :data:`ALL_TOPICS`), (matched, needed): its publisher's matched subscriptions and how many
    other consumers declared the topic. ``declared`` {id: topics}, ``publishes``
    {id: {topic: matched}}."""
    needs: dict[str, dict[str, tuple[int, int]]] = {}
    for pid, pubs in publishes.items():
        for topic, matched in pubs.items():
            need = sum(topic in topics or ALL_TOPICS in topics
                       for cid, topics in declared.items() if cid != pid)  # fmt: skip
            if need:
                needs.setdefault(pid, {})[topic] = (matched, need)
    return needs


def chain_shortfalls(declared: dict[str, list[str]], publishes: dict[str, dict[str, int]]
                     ) -> dict[str, dict[str, tuple[int, int]]]:  # fmt: skip
    """The entries of :func:`chain_needs` whose publisher has matched fewer subscriptions than
    the other consumers declared. Empty: every declared reader of a consumer's output is
    matched, so its first message reaches them all."""
    short: dict[str, dict[str, tuple[int, int]]] = {}
    for pid, topics in chain_needs(declared, publishes).items():
        for topic, (matched, need) in topics.items():
            if matched < need:
                short.setdefault(pid, {})[topic] = (matched, need)
    return short


def encode_done(counts: dict[str, int]) -> str:
    """The done message's text for published ``counts`` per topic."""
    return json.dumps(counts, sort_keys=True)


def decode_done(text: str) -> dict[str, int]:
    """Inverse of :func:`encode_done`."""
    raw = json.loads(text)
    return {str(k): int(v) for k, v in raw.items()}


class FlowWindow:
    """The player's lockstep bookkeeping: which frames are in flight, who acked what.

    Args:
        window: most frames in flight (sent, not yet acked by every consumer), >= 1.
        consumers: how many distinct consumers must ack a frame before it leaves the window.
    """

    def __init__(self, window: int, consumers: int) -> None:
        if window < 1 or consumers < 1:
            raise ValueError("window and consumers must be >= 1")
        self.window = window
        self.consumers = consumers
        self._in_flight: deque[int] = deque()
        self._acks: dict[str, int] = {}
        self._cond = threading.Condition()

    def sent(self, stamp_ns: int) -> None:
        """Record that the frame stamped ``stamp_ns`` went out."""
        with self._cond:
            self._in_flight.append(stamp_ns)

    def ack(self, consumer: str, stamp_ns: int) -> None:
        """Record an ack (cumulative) from ``consumer``; wakes a waiting :meth:`wait_room`."""
        with self._cond:
            self._acks[consumer] = max(stamp_ns, self._acks.get(consumer, stamp_ns))
            self._release()
            self._cond.notify_all()

    def _release(self) -> None:
        if len(self._acks) < self.consumers:
            return
        acked = min(self._acks.values())
        while self._in_flight and self._in_flight[0] <= acked:
            self._in_flight.popleft()

    @property
    def in_flight(self) -> int:
        """Frames sent and not yet acked by all consumers."""
        with self._cond:
            return len(self._in_flight)

    @property
    def consumer_ids(self) -> list[str]:
        """Consumers that have acked at least once."""
        with self._cond:
            return sorted(self._acks)

    def wait_room(self, timeout_s: float) -> bool:
        """Block until fewer than ``window`` frames are in flight; False on timeout."""
        return self._wait(lambda: len(self._in_flight) < self.window, timeout_s)

    def wait_drained(self, timeout_s: float) -> bool:
        """Block until no frame is in flight; False on timeout."""
        return self._wait(lambda: not self._in_flight, timeout_s)

    def reset(self) -> None:
        """Forget acks and in-flight frames (between loops, whose stamps repeat)."""
        with self._cond:
            self._in_flight.clear()
            self._acks.clear()

    def _wait(self, pred: Any, timeout_s: float) -> bool:
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while not pred():
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self._cond.wait(min(left, 0.5))
            return True


def ready_qos() -> Any:
    """QoS of the plan and ready topics: reliable, transient local, depth 1 (per publisher)."""
    return done_qos()


_PROTOCOL_TOPICS = (ACK_TOPIC, DONE_TOPIC, READY_TOPIC, PLAN_TOPIC, "/rosout",
                    "/parameter_events")  # fmt: skip

WATCH_PERIOD_S = 0.1
"""How often a declarer checks its node's publishers' matched counts (re-declared on change)."""


class ReadyDeclarer:
    """A consumer's start-up declaration: ``ReadyDeclarer(node).declare(topics)`` once the
    subscriptions on ``topics`` exist (see the start-up handshake in the module docstring).

    The declaration also carries the matched subscription count of each of the node's
    publishers (``publishes``), and is published again whenever one changes (a timer every
    :data:`WATCH_PERIOD_S`): the player then also waits until every stage's output has matched
    the consumers that declared it (:func:`chain_shortfalls`), not only its own topics.

    Args:
        node: the rclpy node that subscribes.
        consumer_id: id of the declaration (default: the node's fully qualified name).
    """

    def __init__(self, node: Any, consumer_id: str | None = None) -> None:
        from std_msgs.msg import String

        self._string_cls = String
        self.consumer_id = consumer_id or node.get_fully_qualified_name()
        self._node = node
        self._pub = node.create_publisher(String, READY_TOPIC, ready_qos())
        self.declared: list[str] = []
        self._publishes: dict[str, int] = {}
        self._timer: Any = None
        self._lock = threading.Lock()

    def declare(self, topics: list[str] | None = None) -> None:
        """Declare subscriptions on ``topics`` (default: every subscription of the node, less
        the protocol's own topics). A later call replaces the earlier declaration."""
        if topics is None:
            topics = [
                s.topic_name
                for s in self._node.subscriptions
                if s.topic_name not in _PROTOCOL_TOPICS
            ]
        with self._lock:
            self.declared = sorted(set(topics))
            self._publishes = self.matched_counts()
            self._send()
        if self._timer is None:
            self._timer = self._node.create_timer(WATCH_PERIOD_S, self._watch)

    def matched_counts(self) -> dict[str, int]:
        """{topic: matched subscriptions} of the node's publishers (less the protocol's)."""
        counts: dict[str, int] = {}
        for p in list(self._node.publishers):
            if p.topic_name not in _PROTOCOL_TOPICS:
                with contextlib.suppress(Exception):  # a publisher destroyed meanwhile
                    counts[p.topic_name] = min(counts.get(p.topic_name, 1 << 30),
                                               p.get_subscription_count())  # fmt: skip
        return counts

    def _watch(self) -> None:
        counts = self.matched_counts()
        with self._lock:
            if counts != self._publishes:
                self._publishes = counts
                self._send()

    def _send(self) -> None:
        text = encode_ready(self.consumer_id, self.declared, self._publishes)
        self._pub.publish(self._string_cls(data=text))


class Acker:
    """A consumer's side of the protocol: ``Acker(node).ack(header_stamp)`` after each frame.

    Make it after the node's subscriptions: with ``declare`` (default) it declares them at once
    (:class:`ReadyDeclarer`), so a player waiting for ready consumers starts only once they
    are matched.

    Args:
        node: the rclpy node that consumes frames.
        consumer_id: id sent in ``frame_id`` (default: the node's fully qualified name).
        declare: declare the node's current subscriptions on :data:`READY_TOPIC` now.
    """

    def __init__(self, node: Any, consumer_id: str | None = None, declare: bool = True) -> None:
        from std_msgs.msg import Header

        self._header_cls = Header
        self.consumer_id = consumer_id or node.get_fully_qualified_name()
        self._pub = node.create_publisher(Header, ACK_TOPIC, ack_qos())
        self.ready = ReadyDeclarer(node, self.consumer_id)
        if declare:
            self.ready.declare()

    def ack(self, stamp: Any) -> None:
        """Ack every frame stamped <= ``stamp`` (a builtin_interfaces/Time or int ns)."""
        msg = self._header_cls(frame_id=self.consumer_id)
        if isinstance(stamp, int):
            msg.stamp.sec, msg.stamp.nanosec = divmod(stamp, 1_000_000_000)
        else:
            msg.stamp = stamp
        self._pub.publish(msg)
