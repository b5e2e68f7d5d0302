"""glamr_ros.graph.node_runner.spin_until_done: how the spin loop ends."""

from __future__ import annotations

from typing import Any

import pytest

from glamr_ros.graph.node_runner import spin_until_done


class _Executor:
    """Stands in for an rclpy executor: a real context, and a spin_once that runs ``step``."""

    def __init__(self, context: Any, step: Any) -> None:
        self.context = context
        self.step = step

    def spin_once(self, timeout_sec: float) -> None:
        self.step(self.context)


@pytest.fixture
def context() -> Any:
    import rclpy

    ctx = rclpy.Context()
    rclpy.init(args=["--ros-args"], context=ctx)
    yield ctx
    ctx.try_shutdown()


@pytest.mark.ros
def test_a_shutdown_during_the_wait_ends_the_loop_with_0(context: Any) -> None:
    """SIGINT between the loop's ok() check and the executor's wait set: the wait fails on the
    shut-down context (rclpy raises RCLError); that is the shutdown, not a failure (composed
    mode exited 1 on it)."""

    def shut_down_then_fail(ctx: Any) -> None:
        ctx.shutdown()
        raise RuntimeError("failed to initialize wait set: the given context is not valid")

    assert spin_until_done(_Executor(context, shut_down_then_fail), [], []) == 0


@pytest.mark.ros
def test_a_callback_error_on_a_live_context_propagates(context: Any) -> None:
    def fail(ctx: Any) -> None:
        raise RuntimeError("a callback failed")

    with pytest.raises(RuntimeError, match="callback failed"):
        spin_until_done(_Executor(context, fail), [], [])


@pytest.mark.ros
def test_a_finishing_node_ends_the_loop_with_its_code(context: Any) -> None:
    class Done:
        exit_code: int | None = None

    node = Done()

    def finish(ctx: Any) -> None:
        node.exit_code = 3

    assert spin_until_done(_Executor(context, finish), [node], [False]) == 3


@pytest.mark.ros
def test_a_stop_signal_inside_a_callback_is_a_flag_the_loop_ends_on(context: Any) -> None:
    """SIGINT while a callback runs: the callback finishes (no KeyboardInterrupt raised inside
    it, which the EventsExecutor logs as FATAL), and the loop ends with 0 at its next check."""
    import os
    import signal

    from glamr_ros.graph.sigsafe import install_interrupt_handlers, stop_requested

    saved = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    calls: list[str] = []

    def interrupted(ctx: Any) -> None:
        calls.append("before")
        os.kill(os.getpid(), signal.SIGINT)
        for _ in range(1000):  # the handler runs between these bytecodes
            pass
        calls.append("after")

    try:
        install_interrupt_handlers()
        assert spin_until_done(_Executor(context, interrupted), [], []) == 0
        assert calls == ["before", "after"] and stop_requested()
        with pytest.raises(KeyboardInterrupt):  # outside the spin loop it still raises
            os.kill(os.getpid(), signal.SIGINT)
            for _ in range(1000):
                pass
    finally:
        for sig, handler in saved.items():
            signal.signal(sig, handler)


@pytest.mark.ros
def test_single_node_processes_spin_the_events_executor_unless_told_otherwise(
    context: Any, monkeypatch: pytest.MonkeyPatch
) -> None:
    from rclpy.executors import SingleThreadedExecutor

    from glamr_ros.graph.node_runner import EXECUTOR_ENV, single_executor

    monkeypatch.delenv(EXECUTOR_ENV, raising=False)
    events = single_executor(context)
    monkeypatch.setenv(EXECUTOR_ENV, "wait_set")
    wait_set = single_executor(context)
    try:
        assert type(events).__name__ == "EventsExecutor"  # a pybind11 class in rclpy 7.1
        assert isinstance(wait_set, SingleThreadedExecutor)
    finally:
        events.shutdown()
        wait_set.shutdown()
