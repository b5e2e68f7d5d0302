"""Test harness for ROS graphs, built on the launcher (:mod:`glamr_ros.graph.launcher`).

A :class:`RosGraph` leases its own ``ROS_DOMAIN_ID`` (so concurrent test runs never cross-talk),
starts a launch description with :class:`glamr_ros.graph.launcher.Launch` (the same code as
``glamr launch``), and adds an observer node in this process, on the same domain, in its own
rclpy context, spun by a background thread. Through it a test waits for topics and publishers
with the rclpy graph API (``get_topic_names_and_types``, ``get_publishers_info_by_topic``),
collects messages, publishes, and finally stops the graph and checks its exit status::

    with RosGraph.from_dict({"nodes": [{"name": "talker", "node": "talker"}]}, tmp_path) as g:
        g.wait_for_publishers("/chatter")
        msgs = g.collect("/chatter", String, count=3)
    assert g.returncode == 0

Every wait polls the launch too: if a node fails meanwhile, :class:`GraphError` is raised at
once with the tail of that node's output. pytest fixtures: tests/ros/conftest.py.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from types import TracebackType
from typing import Any, Generic, TextIO, TypeVar

import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from rclpy.utilities import try_shutdown

from glamr_core.errors import GraphError
from glamr_ros.graph.launcher import Launch, LaunchSpec, load_launch_file, parse_launch
from glamr_ros.graph.rosenv import DomainLease, RosEnv, lease_domain

M = TypeVar("M")

#: QoS of the observer's subscriptions and publishers unless a test gives its own.
RELIABLE = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)


class Collector(Generic[M]):
    """Messages of one topic received by the observer, in arrival order (or, with ``keep``,
    what ``keep`` makes of each: a long run keeps a stamp, not every message)."""

    def __init__(self, graph: RosGraph, topic: str, keep: Callable[[Any], Any] | None = None
                 ) -> None:  # fmt: skip
        self.graph = graph
        self.topic = topic
        self.messages: list[M] = []
        self.arrival: list[float] = []  # time.monotonic() of each message
        self._keep = keep
        self._cond = threading.Condition()

    def _on_msg(self, msg: M) -> None:
        kept = msg if self._keep is None else self._keep(msg)
        with self._cond:
            self.messages.append(kept)
            self.arrival.append(time.monotonic())
            self._cond.notify_all()

    def wait_for(self, count: int, timeout: float = 30.0) -> list[M]:
        """Wait until ``count`` messages arrived; returns a copy of all received so far.

        Raises:
            GraphError: timeout (message says how many came) or a node of the graph failed.
        """
        self.graph.wait_until(
            lambda: len(self.messages) >= count,
            timeout,
            f"{count} messages on {self.topic} (got {{n}})",
            lambda: len(self.messages),
        )
        with self._cond:
            return list(self.messages)


class RosGraph:
    """A launched graph in its own ROS domain plus an observer node (see module docstring)."""

    def __init__(
        self,
        spec: LaunchSpec,
        log_dir: Path,
        *,
        echo: TextIO | None = None,
        cwd: Path | None = None,
    ) -> None:
        self.spec = spec
        self.log_dir = log_dir
        self.echo = echo
        self.cwd = cwd
        self._lease: DomainLease | None = None
        self.env: RosEnv | None = None
        self.launch: Launch | None = None
        self._context: Context | None = None
        self._executor: SingleThreadedExecutor | None = None
        self._thread: threading.Thread | None = None
        self._node: Node | None = None
        self.returncode: int | None = None

    # -- construction --------------------------------------------------------------------------

    @classmethod
    def from_dict(
        cls,
        data: Mapping[str, Any],
        log_dir: Path,
        arguments: Mapping[str, str] | None = None,
        **kwargs: Any,
    ) -> RosGraph:
        """A graph from a launch description given as a dict (the YAML schema, docs/launch.md)."""
        return cls(parse_launch(dict(data), arguments), log_dir, **kwargs)

    @classmethod
    def from_file(
        cls, path: Path, log_dir: Path, arguments: Mapping[str, str] | None = None, **kwargs: Any
    ) -> RosGraph:
        """A graph from a launch YAML file."""
        return cls(load_launch_file(path, arguments), log_dir, **kwargs)

    # -- lifetime ------------------------------------------------------------------------------

    @property
    def node(self) -> Node:
        """The observer node (exists between :meth:`start` and :meth:`stop`)."""
        if self._node is None:
            raise GraphError("the graph is not started: call start() or use it in a with block")
        return self._node

    @property
    def domain_id(self) -> int:
        if self._lease is None:
            raise GraphError("the graph is not started")
        return self._lease.domain_id

    def start(self) -> RosGraph:
        """Lease a domain, start the observer, then the launch's processes."""
        self._lease = lease_domain()
        self.env = RosEnv(self._lease.domain_id)
        self.env.apply_to_process(domain=False)
        self._context = Context()
        rclpy.init(
            args=["--ros-args"],
            context=self._context,
            domain_id=self._lease.domain_id,
            signal_handler_options=SignalHandlerOptions.NO,
        )
        self._node = Node(
            "glamr_test_observer",
            context=self._context,
            start_parameter_services=False,
            enable_rosout=False,
        )
        self._executor = SingleThreadedExecutor(context=self._context)
        self._executor.add_node(self._node)
        self._thread = threading.Thread(target=self._spin, name="ros_graph_observer", daemon=True)
        self._thread.start()
        self.launch = Launch(
            self.spec, self.env, log_dir=self.log_dir, echo=self.echo, cwd=self.cwd
        )
        self.launch.start()
        return self

    def _spin(self) -> None:
        assert self._executor is not None and self._context is not None
        while self._context.ok():
            try:
                self._executor.spin_once(timeout_sec=0.05)
            except Exception:  # the context was torn down under us by stop()
                if self._context.ok():
                    raise
                return

    def stop(self) -> int:
        """Stop the launch (SIGINT, SIGTERM, SIGKILL) and the observer; returns the exit status."""
        if self.launch is not None and self.returncode is None:
            self.returncode = self.launch.stop("test graph stopped")
        if self._context is not None:
            if self._executor is not None and self._node is not None:
                self._executor.remove_node(self._node)
            try_shutdown(context=self._context)
            if self._thread is not None:
                self._thread.join(timeout=5.0)
            if self._executor is not None:
                self._executor.shutdown(timeout_sec=1.0)
            if self._node is not None:
                self._node.destroy_node()
            self._context = self._executor = self._thread = self._node = None
        if self._lease is not None:
            self._lease.release()
            self._lease = None
        return self.returncode if self.returncode is not None else 0

    def wait(self, timeout: float = 60.0) -> int:
        """Wait for every process to end by itself; returns the launch's exit status.

        Raises:
            GraphError: still running after ``timeout`` s (the graph is then stopped).
        """
        assert self.launch is not None
        rc = self.launch.wait(timeout)
        if rc is None:
            self.stop()
            raise GraphError(f"graph still running after {timeout:g} s\n{self.logs_tail()}")
        self.returncode = rc
        return rc

    def __enter__(self) -> RosGraph:
        return self.start()

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.stop()

    # -- output --------------------------------------------------------------------------------

    def lines(self, name: str) -> list[str]:
        """Every output line of process ``name`` (a node name, or a container name)."""
        assert self.launch is not None
        for proc in self.launch.processes:
            if proc.name == name:
                return list(proc.lines)
        raise KeyError(f"no process {name!r} (have {[p.name for p in self.launch.processes]})")

    def logs_tail(self, lines: int = 30) -> str:
        """The last output lines of every process, for error messages."""
        if self.launch is None:
            return ""
        parts = []
        for proc in self.launch.processes:
            tail = "\n".join(f"  {line}" for line in proc.lines[-lines:])
            parts.append(f"--- {proc.name} (exit {proc.returncode}):\n{tail}")
        return "\n".join(parts)

    # -- waiting -------------------------------------------------------------------------------

    def check_alive(self) -> None:
        """Raise :class:`GraphError` if a node of the graph has failed."""
        assert self.launch is not None
        rc = self.launch.poll()
        if self.launch.failures:
            raise GraphError(f"{'; '.join(self.launch.failures)}\n{self.logs_tail()}")
        del rc

    def wait_until(
        self,
        cond: Callable[[], bool],
        timeout: float,
        what: str,
        progress: Callable[[], object] | None = None,
    ) -> None:
        """Poll ``cond`` every 20 ms, checking the graph is alive; :class:`GraphError` on timeout.

        ``what`` describes the awaited condition; ``{n}`` in it is replaced by ``progress()``.
        """
        deadline = time.monotonic() + timeout
        while not cond():
            self.check_alive()
            if time.monotonic() > deadline:
                n = progress() if progress is not None else "?"
                raise GraphError(
                    f"timed out after {timeout:g} s waiting for {what.format(n=n)}\n"
                    f"{self.logs_tail()}"
                )
            time.sleep(0.02)

    def topics(self) -> dict[str, list[str]]:
        """``topic -> [type, ...]`` as the observer sees the graph now."""
        return dict(self.node.get_topic_names_and_types())

    def wait_for_topic(
        self, topic: str, type_name: str | None = None, timeout: float = 30.0
    ) -> None:
        """Wait until ``topic`` exists (with ``type_name``, e.g. ``std_msgs/msg/String``)."""

        def ok() -> bool:
            types = self.topics().get(topic)
            return types is not None and (type_name is None or type_name in types)

        self.wait_until(ok, timeout, f"topic {topic} ({type_name or 'any type'})")

    def wait_for_publishers(self, topic: str, count: int = 1, timeout: float = 30.0) -> None:
        """Wait until ``topic`` has at least ``count`` publishers (besides the observer)."""

        def n() -> int:
            infos = self.node.get_publishers_info_by_topic(topic)
            return sum(1 for i in infos if i.node_name != self.node.get_name())

        self.wait_until(
            lambda: n() >= count, timeout, f"{count} publishers on {topic} (got {{n}})", n
        )

    def wait_for_subscribers(self, topic: str, count: int = 1, timeout: float = 30.0) -> None:
        """Wait until ``topic`` has at least ``count`` subscribers (besides the observer)."""

        def n() -> int:
            infos = self.node.get_subscriptions_info_by_topic(topic)
            return sum(1 for i in infos if i.node_name != self.node.get_name())

        self.wait_until(
            lambda: n() >= count, timeout, f"{count} subscribers on {topic} (got {{n}})", n
        )

    def wait_for_node(self, name: str, namespace: str = "/", timeout: float = 30.0) -> None:
        """Wait until a node called ``name`` in ``namespace`` is in the graph."""

        def ok() -> bool:
            return (name, namespace) in self.node.get_node_names_and_namespaces()

        self.wait_until(ok, timeout, f"node {namespace.rstrip('/')}/{name}")

    # -- messages ------------------------------------------------------------------------------

    def subscribe(
        self, topic: str, msg_type: type[M], qos: QoSProfile = RELIABLE, *,
        keep: Callable[[Any], Any] | None = None, raw: bool = False,
    ) -> Collector[M]:  # fmt: skip
        """Start collecting ``topic`` now; read ``collector.messages`` or ``wait_for(n)``.
        ``keep``: store ``keep(msg)`` instead of each message; ``raw``: messages as CDR bytes."""
        collector: Collector[M] = Collector(self, topic, keep)
        self.node.create_subscription(msg_type, topic, collector._on_msg, qos, raw=raw)
        return collector

    def collect(
        self,
        topic: str,
        msg_type: type[M],
        count: int,
        timeout: float = 30.0,
        qos: QoSProfile = RELIABLE,
    ) -> list[M]:
        """Subscribe to ``topic`` and return the first ``count`` messages that arrive."""
        return self.subscribe(topic, msg_type, qos).wait_for(count, timeout)[:count]

    def publisher(self, topic: str, msg_type: type[Any], qos: QoSProfile = RELIABLE) -> Any:
        """An observer-side publisher on ``topic``."""
        return self.node.create_publisher(msg_type, topic, qos)
