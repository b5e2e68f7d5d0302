"""Process-level hygiene for the ROS node mains: a crash-free Ctrl-C and readable crashes.

**The SIGSEGV on Ctrl-C** (seen as exit -11 of the recorder right after SIGINT, reproduced in
8 of 50 runs of a recorder interrupted while it records a new topic, on a loaded 2-core
machine): rclpy 7.1 handles SIGINT in two places. The C signal handler chains to Python's
(``KeyboardInterrupt`` in the main thread) and wakes a *deferred* thread that walks a
lock-free global list of the executors' SIGINT guard conditions and triggers each
(``rcl_trigger_guard_condition``). Meanwhile the main thread leaves ``executor.spin()``; the
executor is freed at once (the context keeps only a weak reference to it) or shut down, which
unregisters its guard condition (freeing the old list) and destroys it. When the deferred
thread runs late, it triggers freed memory: the core dumps show that thread crashing inside
``rcl_trigger_guard_condition`` while the main thread was finalising the bag.

:func:`release_signal_handlers` uninstalls rclpy's signal handlers, which joins the deferred
thread (after any trigger in progress; a wake-up still pending is then skipped), so the guard
conditions can be destroyed safely afterwards. Call it after spinning and before any executor
is shut down or dropped. A second Ctrl-C after that is Python's ``KeyboardInterrupt``.

**Exit status -2 after a clean Ctrl-C** (seen in about 1 of 5 recorders interrupted within
~0.5 s of starting to record): a ``KeyboardInterrupt`` that passes through a builtin
``exec(str)`` (dataclasses and rosbags' type registration build classes that way) sets
CPython's "unhandled KeyboardInterrupt" flag even when our code catches it, and the
interpreter then ends by killing itself with SIGINT after ``main()`` returned 0.

So the bag player, the recorder and the frame sink do not use rclpy's signal handling nor
``KeyboardInterrupt`` at all: :func:`install_stop_handlers` turns SIGINT / SIGTERM into a flag
(:data:`STOP`) that :func:`glamr_ros.tools.bag_player.spin_until_exit` polls every 0.1 s, and they
call ``rclpy.init(..., signal_handler_options=SignalHandlerOptions.NO)``. A second signal
while stopping raises ``KeyboardInterrupt`` (give up finalising at once).
:func:`release_signal_handlers` is the fix for nodes that keep rclpy's handlers
(``glamr_ros.graph.node_runner``): it uninstalls them, which joins the deferred thread (after any
trigger in progress; a wake-up still pending is then skipped), so the guard conditions can be
destroyed safely afterwards. Call it after spinning, before any executor is shut down or
dropped.

:func:`enable_faulthandler` makes a fatal signal print every Python thread's traceback.

**No orphans** (:func:`die_with_parent`): the launcher starts each node in a session of its own
(so a terminal's Ctrl-C reaches only the launcher, which stops them in order). A launcher that
dies without stopping them (SIGKILL, a crash, an OOM kill) would leave them running for good,
the recorder with its bag never finalised. So every process the launcher starts asks the
kernel for SIGTERM when its parent dies (``PR_SET_PDEATHSIG``): the nodes stop as on
SIGTERM, the recorder finalises its bag. The parent's pid travels in :data:`PARENT_PID_ENV`;
a child whose parent is already gone when it gets there exits at once. The launcher read the
node's output through a pipe, which is now broken: the stop handlers first point stdout and
stderr at the node's log file (:func:`reroute_output_if_orphaned`), so the clean-up neither
fails on EPIPE nor goes unlogged. (Linux delivers the
signal when the parent *thread* that forked ends: the launcher spawns from its main thread.)
"""

from __future__ import annotations

import contextlib
import ctypes
import faulthandler
import os
import signal
import sys
import threading
import time
from collections.abc import Iterator
from types import FrameType


class StopSignals:
    """SIGINT / SIGTERM as a flag instead of ``KeyboardInterrupt`` (see the module docstring)."""

    def __init__(self) -> None:
        self.event = threading.Event()
        self.signum: int | None = None
        """The first stop signal received (None: none yet)."""

    def install(self) -> None:
        """Handle SIGINT and SIGTERM in this process (call from the main thread)."""
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, self._handler)

    def _handler(self, signum: int, frame: FrameType | None) -> None:
        reroute_output_if_orphaned()
        if self.event.is_set() and not _Deferral.depth:  # a second one: stop finalising now
            raise KeyboardInterrupt
        self.signum = signum
        self.event.set()

    @property
    def requested(self) -> bool:
        """True once SIGINT or SIGTERM arrived."""
        return self.event.is_set()


STOP = StopSignals()
"""This process's stop flag (installed by :func:`install_stop_handlers`)."""


def install_stop_handlers() -> StopSignals:
    """Install :data:`STOP` for SIGINT and SIGTERM and return it; then initialise rclpy with
    ``signal_handler_options=SignalHandlerOptions.NO``."""
    STOP.install()
    return STOP


DUMP_SIGNAL = signal.SIGUSR1
"""On this signal a node process prints every thread's traceback and runs on: the launcher sends
it before SIGKILL, so a node that hung while stopping leaves in its log where it hung."""


def enable_faulthandler() -> None:
    """Print Python tracebacks of all threads on SIGSEGV/SIGFPE/SIGABRT/SIGBUS/SIGILL, and on
    :data:`DUMP_SIGNAL` (without stopping)."""
    if not faulthandler.is_enabled():
        faulthandler.enable(file=sys.stderr, all_threads=True)
    with contextlib.suppress(ValueError, RuntimeError, OSError):  # not the main thread, etc.
        faulthandler.register(DUMP_SIGNAL, file=sys.stderr, all_threads=True, chain=False)


def release_signal_handlers() -> None:
    """Uninstall rclpy's signal handlers and join its deferred signal thread (idempotent).

    After this no rclpy thread touches the executors' SIGINT guard conditions, so executors
    may be shut down or garbage-collected. Safe to call when rclpy was never initialised.
    """
    from rclpy.signals import uninstall_signal_handlers

    uninstall_signal_handlers()


PARENT_PID_ENV = "GLAMR_PARENT_PID"
"""Environment variable in which the launcher gives its children its pid."""
LOG_FILE_ENV = "GLAMR_NODE_LOG"
"""Environment variable in which the launcher names the log file it writes a child's output to."""
_PR_SET_PDEATHSIG = 1


def _launcher_pid() -> int | None:
    """The pid of the launcher that started this process (:data:`PARENT_PID_ENV`), else None."""
    parent = os.environ.get(PARENT_PID_ENV, "")
    return int(parent) if parent.isdigit() else None


def reroute_output_if_orphaned() -> bool:
    """When the launcher is gone, point this process's stdout / stderr (file descriptors 1 and
    2) at its log file (:data:`LOG_FILE_ENV`, appended; ``/dev/null`` without one) and return
    True. Called by the stop-signal handlers: the launcher reads a node's output through a
    pipe, so once it has died (SIGKILL) every later write to that pipe fails with EPIPE, and
    a ``print`` on the way out (a node's summary, a warning) raised BrokenPipeError in the
    middle of its clean-up. The clean-up's messages then reach the log too."""
    parent = _launcher_pid()
    if parent is None or os.getppid() == parent:
        return False
    target = os.environ.get(LOG_FILE_ENV) or os.devnull
    try:
        fd = os.open(target, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
    except OSError:
        fd = os.open(os.devnull, os.O_WRONLY)
    for std in (1, 2):
        with contextlib.suppress(OSError):
            os.dup2(fd, std)
    os.close(fd)
    os.environ[PARENT_PID_ENV] = ""  # done once
    with contextlib.suppress(Exception):
        print(f"[{os.getpid()}] the launcher is gone: output goes to this file now", flush=True)
    return True


def die_with_parent(sig: int = signal.SIGTERM) -> None:
    """Get ``sig`` when the launcher that started this process dies (see the module docstring).

    No-op when not started by the launcher (:data:`PARENT_PID_ENV` unset) or not on Linux. A
    process whose launcher is already gone exits with status 1 at once.
    """
    parent = _launcher_pid()
    if parent is None or not sys.platform.startswith("linux"):
        return
    libc = ctypes.CDLL(None, use_errno=True)
    if libc.prctl(_PR_SET_PDEATHSIG, int(sig), 0, 0, 0) != 0:
        return  # not allowed here: the launcher's own stop is all there is
    if os.getppid() != parent:
        print("the launcher that started this process is gone: exiting", file=sys.stderr)
        os._exit(1)
    threading.Thread(target=_watch_parent, args=(parent,), name="glamr-parent-watch",
                     daemon=True).start()  # fmt: skip


PARENT_POLL_S = 0.2
"""How often a node process checks that its launcher is alive (:func:`_watch_parent`)."""


def _watch_parent(parent: int) -> None:
    """Reroute this process's output to its log as soon as the launcher is gone, without waiting
    for the stop signal's Python handler: a recorder once ended after its launcher's SIGKILL
    with an empty bag and nothing in its log (CI, session 18), so whatever it wrote on the way
    out had gone to the dead pipe."""
    while os.getppid() == parent:
        time.sleep(PARENT_POLL_S)
    reroute_output_if_orphaned()


class _Deferral:
    """While :func:`stop_signals_deferred` runs, the stop handlers remember instead of raise."""

    depth = 0
    pending: int | None = None


class _Polled:
    """State of :func:`stop_signals_polled`."""

    depth = 0
    signum: int | None = None


def _interrupt(signum: int, frame: FrameType | None) -> None:
    """SIGINT / SIGTERM as KeyboardInterrupt, unless deferred (:func:`stop_signals_deferred`) or
    polled (:func:`stop_signals_polled`)."""
    reroute_output_if_orphaned()
    if _Deferral.depth:
        _Deferral.pending = signum
        return
    if _Polled.depth:
        if _Polled.signum is None:
            _Polled.signum = signum
        return
    raise KeyboardInterrupt


def install_interrupt_handlers() -> None:
    """SIGINT and SIGTERM raise KeyboardInterrupt (deferrable); call before ``rclpy.init``, whose
    own handler chains to these. (rclpy's SIGTERM handler chains to the one it finds: left at
    SIG_DFL that killed the process half-way through its clean-up, a recorder's bag unfinished.)"""
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, _interrupt)


@contextlib.contextmanager
def stop_signals_deferred() -> Iterator[None]:
    """Hold SIGINT / SIGTERM back while the block runs, for work that must not be cut
    half-way (a node's clean-up, a bag's finalisation): a stop signal landing in it (a second
    SIGTERM was seen during the recorder's metadata.yaml write after its launcher was killed)
    is only remembered; :func:`deferred_signal` says which. Python runs signal handlers in the
    main thread only, so this holds whichever thread the kernel picked."""
    _Deferral.depth += 1
    try:
        yield
    finally:
        _Deferral.depth -= 1


@contextlib.contextmanager
def stop_signals_polled() -> Iterator[None]:
    """While the block runs (an executor's spin loop), SIGINT / SIGTERM only set a flag that the
    loop polls (:func:`stop_requested`) instead of raising KeyboardInterrupt wherever the main
    thread happens to be. The main thread runs the executor's callbacks, and rclpy's
    EventsExecutor (the default, :func:`glamr_ros.graph.node_runner.single_executor`) logs an
    exception raised inside a callback as FATAL with a stack, although the stop is a clean one.
    A callback that blocks for long (a stage waiting for its readers' acks at the end) polls
    :func:`stop_requested` itself. The flag holds the signals received inside the outermost
    such block (it is cleared when that block is entered)."""
    if not _Polled.depth:
        _Polled.signum = None
    _Polled.depth += 1
    try:
        yield
    finally:
        _Polled.depth -= 1


def stop_requested() -> bool:
    """True once a stop signal arrived that was turned into a flag: inside
    :func:`stop_signals_polled`, or by :data:`STOP` where :func:`install_stop_handlers` ran."""
    return _Polled.signum is not None or STOP.requested


def deferred_signal() -> int | None:
    """The stop signal that came during :func:`stop_signals_deferred` (None: none)."""
    return _Deferral.pending
