"""The child side of the launcher: ``python -m glamr_ros.graph.node_runner SPEC.json``.

SPEC.json (written by :mod:`glamr_ros.graph.launcher`, one per process) is either

- ``{"kind": "nodes", "executor": "multi_threaded" | "single_threaded", "nodes": [NODE, ...]}``:
  instantiate each node class (see :mod:`glamr_ros.graph.registry` for the contract) with its own
  ``cli_args`` (name, namespace, remappings, parameter files) and ``parameter_overrides``, spin
  them all in one executor (one node = process mode, several = composed mode); or
- ``{"kind": "entry", "target": "module:function", "argv": [...]}``: call a console entry point
  (``main(args=None)``) with ``sys.argv`` set to ``[target, *argv]``.

NODE = ``{"name", "namespace", "target", "parameters": {flat name: value},
"remappings": [[from, to], ...], "parameter_files": [path, ...]}``.

NODE also has ``"on_exit"`` (``shutdown`` or ``continue``, see :func:`spin_until_done`).

Exit status: 0 when the nodes finished (``node.exit_code`` set to 0, see
:func:`spin_until_done`) or were stopped by SIGINT/SIGTERM; the non-zero code a node reported;
1 (with a traceback) when a node failed to start or a callback raised.
"""

from __future__ import annotations

import json
import sys
import traceback
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, Protocol

from glamr_core.errors import GlamrError
from glamr_ros.graph.sigsafe import (
    die_with_parent,
    enable_faulthandler,
    install_interrupt_handlers,
    release_signal_handlers,
    stop_requested,
    stop_signals_deferred,
    stop_signals_polled,
)

EXECUTOR_ENV = "GLAMR_EXECUTOR"
"""Environment variable: ``wait_set`` gives single-node processes rclpy's SingleThreadedExecutor
instead of the default EventsExecutor (:func:`single_executor`)."""


def single_executor(context: Any = None) -> Any:
    """The executor of a process that spins its nodes on one thread: rclpy's EventsExecutor
    (rclpy.experimental, in rclpy since 7.1.4) by default; ``GLAMR_EXECUTOR=wait_set`` gives
    the SingleThreadedExecutor (also where the EventsExecutor cannot be imported).

    The EventsExecutor keeps its wait set in C++ and dispatches each ready callback from an
    event queue; the SingleThreadedExecutor rebuilds its wait set in Python on every wait:
    106 us of CPU per message received by a node with 15 subscriptions and 2 timers, against
    12 us (docs/streaming_speed.md). On the demo bag the graph's real-time factor went from
    0.73 x to 0.82 x in one run alternating the two (0.77-0.93 x and 1.14 x in single runs;
    docs/streaming_speed.md, session 19). It became the default once the
    nodes stopped raising inside callbacks: a stop signal is a polled flag while spinning
    (:func:`glamr_ros.graph.sigsafe.stop_signals_polled`) and a node that is done sets
    ``exit_code`` instead of raising SystemExit, because the EventsExecutor logs any exception
    from a callback as FATAL with a stack."""
    import os

    from rclpy.executors import SingleThreadedExecutor

    if os.environ.get(EXECUTOR_ENV, "events") != "wait_set":
        try:
            from rclpy.experimental.events_executor import EventsExecutor
        except ImportError:
            return SingleThreadedExecutor(context=context)
        return EventsExecutor(context=context)
    return SingleThreadedExecutor(context=context)


def node_cli_args(node: dict[str, Any]) -> list[str]:
    """``--ros-args`` for one node: name, namespace, remappings, parameter files."""
    args = ["--ros-args", "-r", f"__node:={node['name']}"]
    if node["namespace"]:
        args += ["-r", f"__ns:={node['namespace']}"]
    for src, dst in node["remappings"]:
        args += ["-r", f"{src}:={dst}"]
    for path in node["parameter_files"]:
        args += ["--params-file", str(path)]
    return args


def spin_until_done(executor: Any, nodes: Sequence[Any], finishers: Sequence[bool]) -> int:
    """Spin ``nodes`` (already added to ``executor``) until they are done.

    A node that can finish by itself has an ``exit_code`` attribute, None while it runs, which
    it sets to its exit status when it is done (0 finished, anything else failure); it may also
    raise ``SystemExit(code)`` from a callback (seen with a single-threaded executor only). The
    loop ends when a node reports a non-zero code (that code), when a node whose ``finishers``
    flag is set reports 0, when every node with ``exit_code`` has reported, or when the context
    shuts down, or on SIGINT/SIGTERM (0; while the loop runs a stop signal is a flag it polls,
    :func:`glamr_ros.graph.sigsafe.stop_signals_polled`; also 0 when the context is shut down
    between the loop's check and the executor's wait, which then fails on the invalid context).
    Other exceptions from callbacks propagate.
    """
    from rclpy.utilities import ok

    context = executor.context
    watched = [
        (node, fin)
        for node, fin in zip(nodes, finishers, strict=True)
        if hasattr(node, "exit_code")
    ]
    with stop_signals_polled():
        while ok(context=context) and not stop_requested():
            done = [(node.exit_code, fin) for node, fin in watched if node.exit_code is not None]
            for code, fin in done:
                if code != 0 or fin:
                    return int(code)
            if watched and len(done) == len(watched):
                return 0
            try:
                executor.spin_once(timeout_sec=0.1)
            except SystemExit as stop:
                return stop.code if isinstance(stop.code, int) else (0 if stop.code is None else 1)
            except Exception:
                if not ok(context=context):
                    return 0  # shut down while spin_once set up its wait (RCLError)
                raise
    return 0


class NodeMain(Protocol):
    """A console entry point: ``main(args=None) -> exit status``."""

    def __call__(self, args: list[str] | None = None) -> int: ...


def node_main(cls: type[Any]) -> NodeMain:
    """A console entry point ``main(args=None)`` that runs one node class of the registry's
    contract: ``rclpy.init(args)``, spin until done / SIGINT, destroy, shut down.

    Usage in a node module: ``main = node_main(MyNode)``.
    """

    def main(args: list[str] | None = None) -> int:
        import rclpy
        from rclpy.executors import ExternalShutdownException
        from rclpy.utilities import try_shutdown

        enable_faulthandler()
        install_interrupt_handlers()  # SIGTERM stops as SIGINT; both polled while spinning
        rclpy.init(args=args)
        executor = single_executor()
        node = None
        try:
            node = cls()
            executor.add_node(node)
            return spin_until_done(executor, [node], [True])
        except (KeyboardInterrupt, ExternalShutdownException):
            return 0
        finally:
            release_signal_handlers()  # before the executor's guard goes (glamr_ros.graph.sigsafe)
            executor.shutdown(timeout_sec=1.0)
            if node is not None:
                node.destroy_node()
            try_shutdown()

    main.__doc__ = f"Console entry point of {cls.__name__}."
    return main


def _run_nodes(spec: dict[str, Any]) -> int:
    import rclpy
    from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from rclpy.utilities import try_shutdown

    from glamr_ros.graph.registry import import_target

    enable_faulthandler()
    # SIGTERM (the launcher's second step, or the kernel's when the launcher died) stops the
    # nodes as SIGINT does; a signal during the clean-up below waits for its end
    install_interrupt_handlers()
    rclpy.init(args=["--ros-args"])
    executor = (
        MultiThreadedExecutor()
        if spec["executor"] == "multi_threaded"
        else single_executor()
    )
    nodes: list[Node] = []
    code = 0
    try:
        for desc in spec["nodes"]:
            cls = import_target(desc["target"])
            if not (isinstance(cls, type) and issubclass(cls, Node)):
                raise TypeError(f"{desc['target']} is not an rclpy Node subclass")
            overrides = [Parameter(k, value=v) for k, v in desc["parameters"].items()]
            factory: Callable[..., Node] = cls
            node = factory(cli_args=node_cli_args(desc), parameter_overrides=overrides)
            nodes.append(node)
            executor.add_node(node)
        code = spin_until_done(executor, nodes, [d["on_exit"] == "shutdown" for d in spec["nodes"]])
    except (KeyboardInterrupt, ExternalShutdownException):
        code = 0
    except GlamrError as err:
        print(f"error: {err}", file=sys.stderr, flush=True)
        code = 1
    except BaseException:
        traceback.print_exc()
        code = 1
    finally:
        with stop_signals_deferred():  # a second stop signal must not cut the clean-up short
            release_signal_handlers()  # before the executor's guard goes (sigsafe)
            for node in nodes:
                executor.remove_node(node)
            # rclpy 7.1's MultiThreadedExecutor.shutdown does not wait for callbacks still
            # running in its thread pool (and destroys the guard condition they trigger when
            # they end): wait for them first, so none touches a destroyed guard or node.
            pool = getattr(executor, "_executor", None)
            if pool is not None:
                pool.shutdown(wait=True)
            executor.shutdown(timeout_sec=1.0)
            for node in nodes:
                node.destroy_node()
            try_shutdown()
    return code


def _run_entry(spec: dict[str, Any]) -> int:
    from glamr_ros.graph.registry import import_target

    func = import_target(spec["target"])
    if not callable(func):
        raise TypeError(f"{spec['target']} is not callable")
    sys.argv = [spec["target"], *spec["argv"]]
    try:
        result = func()
    except KeyboardInterrupt:
        return 0
    return result if isinstance(result, int) else 0


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 1:
        print("usage: python -m glamr_ros.graph.node_runner SPEC.json", file=sys.stderr)
        return 2
    die_with_parent()  # no node outlives its launcher (glamr_ros.graph.sigsafe)
    spec = json.loads(Path(argv[0]).read_text())
    try:
        if spec["kind"] == "nodes":
            return _run_nodes(spec)
        if spec["kind"] == "entry":
            return _run_entry(spec)
    except SystemExit:
        raise
    except KeyboardInterrupt:  # a second stop signal during the clean-up: stopped anyway
        return 130
    except GlamrError as err:
        print(f"error: {err}", file=sys.stderr, flush=True)
        return 1
    except BaseException:
        traceback.print_exc()
        return 1
    print(f"node_runner: unknown spec kind {spec['kind']!r}", file=sys.stderr)
    return 2


if __name__ == "__main__":
    raise SystemExit(main())
