"""What every GLAMR stage node shares: input queue + worker, QoS by mode, lockstep acks,
end of stream, /diagnostics, malformed-input rejection, restart rejoin.

A stage node (tracker_hmr_node, infiller_node, traj_pred_node, optimizer_node) subclasses
:class:`StageNode` and supplies three things: ``convert(topic, msg)`` (message -> core frame,
raising MessageConversionError / InputDataError on malformed input), ``process(frame)`` (the
core stage's ``step``, returning output frames) and ``flush()`` (the stage's end of stream),
plus ``publish(outputs)``.

Data path: the subscription callback (executor thread) only puts the raw CDR bytes in a queue;
a worker thread deserialises, converts, steps the stage, publishes and acks, so a slow stage
never blocks the executor.

- **offline** (``mode: offline``): reliable QoS of depth ``qos_depth``, the queue is unbounded
  (the player's lockstep window bounds it), every input frame is acked on /glamr/lockstep/ack
  after it was taken in (``lockstep``).
- **live**: subscriptions use sensor-data QoS (best effort, keep last ``queue_size``), the queue
  keeps at most ``queue_size`` frames: when full the oldest is dropped and counted. Memory stays
  bounded whatever the input rate.

End of stream: the player's done message (/glamr/player/done) and each stage's own end message
(:data:`STREAM_END_TOPIC`, same JSON ``{topic: count}``) announce how many messages went out on
a topic. When the node's input topic has been announced and that many frames were received (or
``end_idle_timeout`` s passed without input), the stage is flushed, its outputs published and
its own end message sent with its output counts; offline (``exit_on_end``) the node then
finishes (exit 0).

Malformed input (undecodable CDR, wrong sizes, NaN, duplicate ids, frames out of order) is
rejected: counted, logged, reported on /diagnostics at ERROR level, acked (so the run goes on),
never a crash.

Restart: with ``run_dir`` set, the node leaves a start marker there (holding its pid); a node
that finds its marker is a restart. It then acks everything sent so far (a cumulative ack
with the largest stamp), so the player, which held frames in flight for the dead node, goes
on; frames lost with the dead process appear as a gap downstream (reported in the outputs'
frame indices and in ``gaps`` on /diagnostics).
"""

from __future__ import annotations

import os
import threading
import time
from collections import deque
from collections.abc import Callable
from pathlib import Path
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from rclpy.serialization import deserialize_message
from std_msgs.msg import String

from glamr_core.errors import GlamrError, InputDataError
from glamr_ros.graph import lockstep, params
from glamr_ros.graph.sigsafe import stop_requested

STREAM_END_TOPIC = "/glamr/stream_end"
"""Each stage publishes std_msgs/String JSON {output topic: messages published} here after its
flush (transient local), like the player's done message."""
LAST_INDEX = "#last_frame_index"
"""Key suffix in a stage's end message: ``{topic + LAST_INDEX: frame index of its last output}``
(downstream flushes once it has that frame: robust to counts from a restarted upstream)."""
_NOT_OUTPUTS = ("/rosout", "/parameter_events", "/diagnostics", STREAM_END_TOPIC,
                lockstep.ACK_TOPIC, lockstep.READY_TOPIC)  # fmt: skip
CPU_PARTS = ("total", "convert", "process", "publish", "ack")
"""Parts of a frame's handling whose worker-thread CPU time a stage node accounts (/diagnostics
``cpu_s_<part>``): deserialise + convert, the stage's step, publish, the lockstep ack."""
MAX_ACK_SEC = 2**31 - 1
"""builtin_interfaces/Time.sec of the rejoin ack (acks every frame)."""


def _stamp_ns(msg: Any) -> int:
    return int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)


def _raw_stamp(data: bytes, cls: Any) -> int | None:
    """The header stamp of a message that does not deserialise (None: no header, too short)."""
    from glamr_core import bagio

    fields = list(cls.get_fields_and_field_types().items())
    if not fields or fields[0][1] != "std_msgs/Header":
        return None
    try:
        return bagio.header_stamp_ns(data)
    except GlamrError:
        return None


def _malloc_trim() -> Callable[[], None]:
    """glibc's ``malloc_trim(0)`` (a no-op elsewhere): hands the heap's free pages back to the
    kernel. Stage IV allocates and frees tens of MB per window solve from two threads; without
    it glibc keeps the fragmented free memory, and the optimizer's RSS climbed by 10-18 % over
    a six-minute soak (a high-water mark, not a leak: the same frames in one process held
    steady). Called once per /diagnostics period."""
    import ctypes
    import ctypes.util

    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        trim = libc.malloc_trim
    except (OSError, AttributeError):
        return lambda: None
    trim.argtypes, trim.restype = [ctypes.c_size_t], ctypes.c_int

    def call() -> None:
        trim(0)

    return call


def _per_person_key(topic: str) -> str | None:
    """``/humans/bodies/*/roi`` for ``/humans/bodies/<id>/roi`` (one CPU account for everyone's
    topic of a kind: /diagnostics must not grow with every person seen), else None."""
    parts = topic.split("/")
    if len(parts) == 5 and parts[1] == "humans" and parts[2] == "bodies":
        return f"/humans/bodies/*/{parts[4]}"
    return None


class StageNode(Node):
    """Base class of the stage nodes (module docstring).

    Args:
        node_name: default node name.
        section: parameter section of glamr_ros/config/glamr.yaml.
        inputs: ``[(topic, message class, is_frame)]``; frames are queued and processed,
            others (e.g. CameraInfo) go to :meth:`on_side_input` in the executor thread.
    """

    def __init__(
        self, node_name: str, section: str, inputs: list[tuple[str, Any, bool]], **kwargs: Any
    ) -> None:
        super().__init__(node_name, **kwargs)
        self.params = params.declare(self, section)
        """This node's decoded parameters: ``common``, ``extras`` (its ROS-side settings) and
        ``section`` (its GlamrConfig section)."""
        self.common = self.params.common
        self.exit_code: int | None = None
        self._set_threads()
        c = self.common
        self.out_qos = (
            lockstep.data_qos(c.qos_depth)
            if c.offline
            else QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                            history=HistoryPolicy.KEEP_LAST)
        )  # fmt: skip
        in_qos = (
            lockstep.data_qos(c.qos_depth)
            if c.offline
            else QoSProfile(
                depth=c.queue_size,
                reliability=qos_profile_sensor_data.reliability,
                history=HistoryPolicy.KEEP_LAST,
            )
        )
        self._queue: deque[tuple[str, bytes, float]] = deque()
        self._cond = threading.Condition()
        self._stop = threading.Event()
        self._busy = False
        self._types: dict[str, Any] = {}
        self.input_topics: list[str] = []
        for topic, cls, is_frame in inputs:
            if is_frame:
                sub = self.create_subscription(cls, topic, self._enqueue_cb(topic), in_qos,
                                               raw=True)  # fmt: skip
                self._types[topic] = cls
                self.input_topics.append(sub.topic_name)
            else:
                side = lockstep.data_qos(10, "reliable" if c.offline else "best_effort")
                self.create_subscription(cls, topic, self.on_side_input, side)  # live: sensor QoS
        # statistics
        self.frames_in = 0
        self.frames_out = 0
        self.dropped = 0
        self.rejected = 0
        self.last_rejection = ""
        self.out_counts: dict[str, int] = {}
        self._proc_times: list[float] = []
        self._window_in = 0
        self._window_t = time.monotonic()
        self._last_input = time.monotonic()
        self._promised: dict[str, int] = {}
        self._promised_last: int | None = None  # frame index of the upstream's last output
        self._last_in_index = -1
        self._last_out_index = -1
        self._flushed = False
        self._had_upstream = False  # an input topic had a publisher at some point
        self._last_stamp: int | None = None  # header stamp of the last frame taken in
        self._max_gap_ns = round(self.common.max_gap_s * 1e9)
        self.discontinuities = 0
        self._index_shift = 0
        self._cut_pending = False
        self._last_raw_index = -2
        self._last_index = -1  # frame index (renumbered) of the last frame taken in
        self._stats_lock = threading.Lock()
        self.cpu_s: dict[str, float] = {k: 0.0 for k in CPU_PARTS}
        """Thread CPU seconds of the worker per part of a frame's handling (CPU_PARTS), and
        ``publish:<topic>`` per output topic where the node publishes through :meth:`send`."""
        self._cpu0 = time.process_time()

        # Offline, every stage node declares its subscriptions on /glamr/lockstep/ready (the
        # player's start-up handshake: it plays once all declared readers are matched); only
        # the acking stage does so through its Acker. The declaration is made in start(), once
        # the subclass has made its output publishers: it carries their matched counts, so the
        # player also waits until the next stage and the recorder have matched them.
        self.acker = lockstep.Acker(self, declare=False) if (c.offline and c.lockstep) else None
        self._ready: lockstep.ReadyDeclarer | None = None
        if c.offline:
            self._ready = (
                self.acker.ready if self.acker is not None else lockstep.ReadyDeclarer(self)
            )
        self._end_pub = self.create_publisher(String, STREAM_END_TOPIC, lockstep.done_qos())
        self.create_subscription(String, lockstep.DONE_TOPIC, self._on_end, lockstep.done_qos())
        self.create_subscription(String, STREAM_END_TOPIC, self._on_end, _end_sub_qos())
        self._diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self._trim = _malloc_trim()
        self.create_timer(c.diagnostics_period, self._publish_diagnostics)
        self.create_timer(0.1, self._check_end)
        self.restarted = self._mark_start()
        self._worker = threading.Thread(target=self._work, name=f"{node_name}_worker",
                                        daemon=True)  # fmt: skip

    def start(self) -> None:
        """Declare ready (offline) and start the worker (subclasses call this at the end of
        their ``__init__``, after making their publishers and subscriptions)."""
        if self._ready is not None:
            self._ready.declare()
        if self.restarted and self.acker is not None:
            self.get_logger().warning(
                "restarted in a running lockstep graph: rejoining (frames lost with the previous "
                "process show as a gap downstream)"
            )
            self._rejoin_until = time.monotonic() + 60.0
            # repeated until input flows: the ack publisher is new, the player's reader may not
            # have matched it yet (acks are cumulative, repeating one is harmless)
            self._rejoin_timer = self.create_timer(0.5, self._rejoin)
        self._worker.start()

    def _rejoin(self) -> None:
        if self.acker is None or self.frames_in > 0 or time.monotonic() > self._rejoin_until:
            self._rejoin_timer.cancel()
            return
        self.acker.ack(MAX_ACK_SEC * 1_000_000_000)

    # -- hooks for subclasses --------------------------------------------------------------------
    def convert(self, topic: str, msg: Any) -> Any:
        """Message of a frame input -> core frame (raise GlamrError subclasses if malformed)."""
        raise NotImplementedError

    def process(self, frame: Any) -> list[Any]:
        """The stage's ``step``: core frame -> output frames that became final."""
        raise NotImplementedError

    def flush(self) -> list[Any]:
        """The stage's end of stream."""
        raise NotImplementedError

    def publish(self, outputs: list[Any]) -> None:
        """Publish output frames (count them with :meth:`count_out`)."""
        raise NotImplementedError

    def on_discontinuity(self) -> None:
        """A stamp jump larger than ``max_gap_s`` before the frame being taken in. Default: if
        the frame indices run on across it (the upstream did not cut), the indices from here
        on are one higher (:meth:`renumber`), so the core stages see a gap and cut their
        per-person streams there, as after frames lost upstream."""
        self._cut_pending = True

    def renumber(self, frame: Any) -> Any:
        """The frame with its index moved past the discontinuities cut here so far, and on
        after the last frame taken in where the upstream's indices start again although the
        stamps go on (a looped bag's next pass, a restarted stage I)."""
        if not hasattr(frame, "frame_index"):
            return frame
        raw = int(frame.frame_index)
        if self._cut_pending and raw == self._last_raw_index + 1:
            self._index_shift += 1
        elif self._last_index >= 0 and raw + self._index_shift <= self._last_index:
            self._index_shift = self._last_index + 1 - raw
        self._cut_pending = False
        self._last_raw_index = raw
        frame.frame_index = raw + self._index_shift
        return frame

    def on_side_input(self, msg: Any) -> None:
        """A non-frame input message (executor thread)."""

    def status_values(self) -> dict[str, str]:
        """Extra key/values for /diagnostics."""
        return {}

    def send(self, pub: Any, msg: Any) -> None:
        """Publish ``msg`` (a message or its CDR bytes) on ``pub``, count it and account its
        thread CPU time to ``publish:<topic>``."""
        t0 = time.thread_time()
        pub.publish(msg)
        topic = pub.topic_name
        key = "publish:" + (_per_person_key(topic) or topic)
        with self._stats_lock:
            self.out_counts[topic] = self.out_counts.get(topic, 0) + 1
            self.cpu_s[key] = self.cpu_s.get(key, 0.0) + time.thread_time() - t0

    def count_out(self, topic: str, n: int = 1) -> None:
        """Record ``n`` messages published on ``topic`` (for the end-of-stream counts)."""
        with self._stats_lock:
            self.out_counts[topic] = self.out_counts.get(topic, 0) + n

    # -- input ---------------------------------------------------------------------------------
    def _set_threads(self) -> None:
        import torch

        if self.common.torch_threads > 0 and torch.get_num_threads() != self.common.torch_threads:
            torch.set_num_threads(self.common.torch_threads)

    def _enqueue_cb(self, topic: str) -> Any:
        def on_msg(data: bytes) -> None:
            with self._cond:
                if not self.common.offline and len(self._queue) >= self.common.queue_size:
                    self._queue.popleft()
                    self.dropped += 1
                self._queue.append((topic, data, time.perf_counter()))
                self._last_input = time.monotonic()
                self._cond.notify()

        return on_msg

    def queue_depth(self) -> int:
        with self._cond:
            return len(self._queue)

    def _settle_outputs(self, timeout_s: float = 10.0) -> None:
        """A restarted node's publishers are new: wait until their subscription counts are
        non-zero and stable for a second (the downstream readers matched them), so the first
        outputs are not sent before anyone can receive them."""
        pubs = [p for p in self.publishers if p.topic_name not in ("/rosout", "/parameter_events")]
        deadline = time.monotonic() + timeout_s
        last: list[int] = []
        stable_since = time.monotonic()
        while time.monotonic() < deadline and not self._stop.is_set():
            counts = [p.get_subscription_count() for p in pubs]
            if counts != last:
                last, stable_since = counts, time.monotonic()
            elif (
                all(c > 0 for c in counts if c is not None)
                and time.monotonic() - stable_since > 1.0
            ):
                return
            time.sleep(0.05)

    def _work(self) -> None:
        if self.restarted:
            self._settle_outputs()
        while not self._stop.is_set():
            with self._cond:
                while not self._queue and not self._stop.is_set():
                    self._cond.wait(0.1)
                if self._stop.is_set():
                    return
                topic, data, t_recv = self._queue.popleft()
                self._busy = True
            try:
                self._handle(topic, data, t_recv)
                with self._cond:
                    self._busy = False
            except Exception as err:  # a bug in a stage: report, fail the node
                if self._stop.is_set() or not self.context.ok():
                    return  # shutting down: publishing into a finished context fails
                self.get_logger().error(f"stage failed: {err!r}")
                import traceback

                traceback.print_exc()
                self.exit_code = 1
                return

    def _handle(self, topic: str, data: bytes, t_recv: float) -> None:
        cpu = self.cpu_s
        t0 = time.thread_time()
        try:
            self._handle_timed(topic, data, t_recv, t0)
        finally:
            cpu["total"] += time.thread_time() - t0

    def _handle_timed(self, topic: str, data: bytes, t_recv: float, t0: float) -> None:
        cpu = self.cpu_s
        stamp: int | None = None
        try:
            try:
                msg = deserialize_message(data, self._types[topic])
            except Exception as err:  # rclpy's RMWError on bytes that are not this type's CDR
                # the stamp for the ack from the raw bytes (the player waits for it)
                stamp = _raw_stamp(data, self._types[topic])
                raise InputDataError(f"undecodable message ({str(err).split(',')[0]})") from err
            stamp = _stamp_ns(msg) if hasattr(msg, "header") else None
            if stamp is not None and self._last_stamp is not None and stamp <= self._last_stamp:
                # a duplicate (or backwards) stamp is one frame sent twice, not a new frame:
                # dropped and counted, never processed twice
                same = "the same as" if stamp == self._last_stamp else "before"
                raise InputDataError(
                    f"stamp {stamp / 1e9:.9f} s is {same} the previous frame's "
                    f"({self._last_stamp / 1e9:.9f} s): dropped"
                )
            frame = self.convert(topic, msg)
            cpu["convert"] += time.thread_time() - t0
        except (GlamrError, ValueError, TypeError, AttributeError, IndexError) as err:
            self._reject(f"{topic}: {err}")
            self._ack(stamp)
            return
        if stamp is not None:
            if self._last_stamp is not None and stamp - self._last_stamp > self._max_gap_ns:
                self.discontinuities += 1
                self.get_logger().warning(
                    f"{topic}: stamps jump by {(stamp - self._last_stamp) / 1e9:.1f} s (more "
                    f"than max_gap_s {self._max_gap_ns / 1e9:g}): a discontinuity, cut here"
                )
                self.on_discontinuity()
            frame = self.renumber(frame)
        with self._stats_lock:
            self.frames_in += 1
            self._window_in += 1
            self._last_in_index = getattr(frame, "frame_index", self._last_in_index)
        t1 = time.thread_time()
        try:
            outs = self.process(frame)
        except GlamrError as err:
            self._reject(f"{topic}: {err}")
            self._ack(stamp)
            return
        if stamp is not None:
            self._last_stamp = stamp  # taken in: later frames must come after it
        self._last_index = getattr(frame, "frame_index", self._last_index)
        t2 = time.thread_time()
        cpu["process"] += t2 - t1
        if outs:
            self.publish(outs)
            with self._stats_lock:
                self.frames_out += len(outs)
                self._last_out_index = getattr(outs[-1], "frame_index", self._last_out_index)
        with self._stats_lock:
            self._proc_times.append(time.perf_counter() - t_recv)
        t3 = time.thread_time()
        cpu["publish"] += t3 - t2
        self._ack(stamp)
        cpu["ack"] += time.thread_time() - t3

    def _ack(self, stamp: int | None) -> None:
        if self.acker is not None and stamp is not None:
            self.acker.ack(stamp)

    def _reject(self, text: str) -> None:
        with self._stats_lock:
            self.rejected += 1
            self.last_rejection = text
        self.get_logger().error(f"rejected input: {text}")
        self._publish_diagnostics()

    # -- end of stream -------------------------------------------------------------------------
    def _on_end(self, msg: Any) -> None:
        try:
            counts = lockstep.decode_done(msg.data)
        except (ValueError, TypeError, AttributeError):
            return
        for t, n in counts.items():
            if t in self.input_topics:
                self._promised[t] = n
            elif t.endswith(LAST_INDEX) and t[: -len(LAST_INDEX)] in self.input_topics:
                self._promised_last = n

    def _check_end(self) -> None:
        if self.exit_code is not None:  # the spin loop sees it and ends (no raise in a callback)
            return
        with self._cond:
            busy = self._busy or bool(self._queue)
        if self._flushed or busy:
            return
        if not self._promised:
            # no end announced, but the upstream has gone (finished, or died without saying so)
            # and nothing came for a long time: end the stream (a restart returns much sooner).
            # Whether or not any frame came: an upstream that rejected everything is gone too.
            pubs = sum(self.count_publishers(t) for t in self.input_topics)
            self._had_upstream = self._had_upstream or pubs > 0
            gone = self.common.offline and self._had_upstream and pubs == 0
            if not (gone and time.monotonic() - self._last_input > self.common.upstream_gone_s):
                return
            self._promised = {t: 0 for t in self.input_topics}
            self._promised_last = None
        promised = sum(self._promised.values())
        idle = time.monotonic() - self._last_input
        with self._stats_lock:
            seen = self.frames_in + self.rejected
        complete = seen >= promised
        if self._promised_last is not None:  # an upstream stage: its last frame is what counts
            complete = self._last_in_index >= self._promised_last
        if complete or idle > self.common.end_idle_timeout:
            with self._cond:  # the worker is idle: the queue is empty
                self._flushed = True
                outs = self.flush()
                if outs:
                    self.publish(outs)
                    self.frames_out += len(outs)
                if outs:
                    self._last_out_index = getattr(outs[-1], "frame_index", self._last_out_index)
            if not complete:
                self.get_logger().warning(
                    f"input ended with {seen} of {promised} frames (the rest was lost upstream)"
                )
            # every output topic, 0 where nothing was published: an empty announcement would
            # leave the next stage waiting for ever (a stage that rejected every frame)
            counts = {t: 0 for t in self.output_topics()} | dict(self.out_counts)
            for t in list(counts):
                counts[t + LAST_INDEX] = self._last_out_index
            self._end_pub.publish(String(data=lockstep.encode_done(counts)))
            self._publish_diagnostics()
            print(self.summary(), flush=True)
            if self.common.offline and self.common.exit_on_end:
                self._linger()
                self.exit_code = 0

    def output_topics(self) -> list[str]:
        """The topics this node publishes frames on (not diagnostics or protocol topics)."""
        return [p.topic_name for p in self.publishers if p.topic_name not in _NOT_OUTPUTS]

    def _linger(self) -> None:
        """Before exiting: wait until every reliable subscriber has acknowledged what this node
        published (the flushed frames and the end message), so nothing dies with the process."""
        from rclpy.duration import Duration

        for pub in list(self.publishers):
            if stop_requested():  # stopped while lingering: exit now
                return
            try:
                pub.wait_for_all_acked(Duration(seconds=5.0))
            except Exception as err:  # best effort: report, go on exiting
                if self.context.ok():
                    self.get_logger().warning(f"{pub.topic_name}: not all acked: {err!r}")

    def summary(self) -> str:
        return (
            f"{self.get_name()}: {self.frames_in} frames in, {self.frames_out} out, "
            f"{self.rejected} rejected, {self.dropped} dropped; CPU s "
            + ", ".join(f"{k} {v:.2f}" for k, v in self.cpu_values().items())
        )

    def cpu_values(self) -> dict[str, float]:
        """CPU seconds: the worker's parts (:attr:`cpu_s`), ``process_cpu`` (this process since
        the node was made, every thread) and ``other_threads`` (process_cpu less the worker's
        total: the executor's callbacks and waits, DDS threads)."""
        with self._stats_lock:
            vals = dict(self.cpu_s)
        proc = time.process_time() - self._cpu0
        return vals | {"process_cpu": proc, "other_threads": proc - vals["total"]}

    # -- restart detection ---------------------------------------------------------------------
    def _mark_start(self) -> bool:
        if not self.common.run_dir:
            return False
        d = Path(self.common.run_dir)
        d.mkdir(parents=True, exist_ok=True)
        marker = d / f"{self.get_name()}.started"
        existed = marker.exists()
        marker.write_text(str(os.getpid()))
        return existed

    # -- diagnostics ---------------------------------------------------------------------------
    def _publish_diagnostics(self) -> None:
        self._trim()
        now = time.monotonic()
        with self._stats_lock:
            dt = max(now - self._window_t, 1e-6)
            rate = self._window_in / dt
            times = sorted(self._proc_times)
            self._proc_times.clear()
            self._window_in = 0
            self._window_t = now
            vals = {
                "frames_in": str(self.frames_in),
                "frames_out": str(self.frames_out),
                "rate_hz": f"{rate:.2f}",
                "latency_ms_median": f"{1e3 * times[len(times) // 2]:.1f}" if times else "nan",
                "latency_ms_max": f"{1e3 * times[-1]:.1f}" if times else "nan",
                "queue_depth": str(len(self._queue)),
                "drops": str(self.dropped),
                "rejected": str(self.rejected),
                "discontinuities": str(self.discontinuities),
                "mode": self.common.mode,
            }
        vals.update({f"cpu_s_{k}": f"{v:.3f}" for k, v in self.cpu_values().items()})
        vals.update(self.status_values())
        level = DiagnosticStatus.OK
        message = "ok"
        if self.rejected:
            level, message = DiagnosticStatus.ERROR, f"rejected input: {self.last_rejection}"
        elif self.dropped:
            level, message = DiagnosticStatus.WARN, f"{self.dropped} input frames dropped"
        status = DiagnosticStatus(
            level=level, name=self.get_fully_qualified_name(), message=message[:500],
            hardware_id="glamr", values=[KeyValue(key=k, value=v) for k, v in vals.items()],
        )  # fmt: skip
        arr = DiagnosticArray(status=[status])
        arr.header.stamp = self.get_clock().now().to_msg()
        self._diag_pub.publish(arr)

    def destroy_node(self) -> None:
        self._stop.set()
        with self._cond:
            self._cond.notify_all()
        if self._worker.is_alive():
            self._worker.join(timeout=5.0)
        super().destroy_node()


def _end_sub_qos() -> Any:
    from rclpy.qos import DurabilityPolicy

    return QoSProfile(
        depth=10,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL,
    )
