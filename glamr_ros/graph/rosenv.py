"""The one place that builds the environment of a ROS child process (and of this process).

Every process GLAMR-ROS starts (launcher nodes, test graphs, the demo) gets:

- ``ROS_DOMAIN_ID``: a domain that no other GLAMR graph on this host is using. Domains are
  leased with a host-wide lock file under ``$TMPDIR/glamr_ros_domains/`` (``fcntl.flock``,
  released when the lease closes or the process dies), so concurrent test runs and launches,
  from any checkout, never cross-talk.
- ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``: discovery stays on this host
  (``ROS_LOCALHOST_ONLY`` is deprecated in Jazzy).
- ``ROS_LOG_DIR``: rcl's log files under ``build/ros_logs/`` instead of ``~/.ros/log``.
- ``FASTRTPS_DEFAULT_PROFILES_FILE``: ``glamr_ros/config/fastdds_profile.xml`` (32 MB
  shared-memory segment so full-size images pass, UDPv4 on 127.0.0.1 only).
- ``PYTHONUNBUFFERED=1`` and ``RCUTILS_COLORIZED_OUTPUT=0`` so forwarded logs arrive line by line.

Children must be started with :data:`PYTHON` (this venv's interpreter). The ROS wheels' ``.pth``
bootstrapper re-execs every Python of the venv with ``LD_LIBRARY_PATH`` set and marks that with
``_ROS_WHEELS_BOOTSTRAP_COMPLETE=1``; if the marker leaked into another interpreter, its
``import rclpy`` would fail. :meth:`RosEnv.child_env` therefore keeps the marker only for this
venv's interpreter and strips it (with the venv's library folders) for anything else.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import sys
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import Literal

from glamr_core.errors import ConfigError
from glamr_core.paths import build_dir

#: This venv's Python: the interpreter every ROS child process must use.
PYTHON = sys.executable
#: The Fast DDS profile every GLAMR process loads.
FASTDDS_PROFILE = Path(__file__).resolve().parents[1] / "config" / "fastdds_profile.xml"
#: Domain ids leased automatically (0 is everybody's default; ids above 101 collide with
#: ephemeral ports on Linux for Fast DDS' port formula).
AUTO_DOMAIN_RANGE = range(1, 101)
_BOOTSTRAP_MARKER = "_ROS_WHEELS_BOOTSTRAP_COMPLETE"

DiscoveryRange = Literal["LOCALHOST", "SUBNET", "SYSTEM_DEFAULT", "OFF"]


def ros_log_root() -> Path:
    """``build/ros_logs``: where rcl log files and the launcher's per-node logs go."""
    return build_dir() / "ros_logs"


class DomainLease:
    """A ``ROS_DOMAIN_ID`` held exclusively by this process until :meth:`release`.

    Use as a context manager, or call :meth:`release` (also released when the process exits).
    """

    def __init__(self, domain_id: int, lock_file: Path | None, fd: int | None) -> None:
        self.domain_id = domain_id
        self._lock_file = lock_file
        self._fd = fd

    def release(self) -> None:
        """Give the domain back (idempotent)."""
        if self._fd is not None:
            with contextlib.suppress(OSError):
                fcntl.flock(self._fd, fcntl.LOCK_UN)
            os.close(self._fd)
            self._fd = None

    def __enter__(self) -> DomainLease:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.release()

    def __del__(self) -> None:
        self.release()

    def __repr__(self) -> str:
        return f"DomainLease(domain_id={self.domain_id}, held={self._fd is not None})"


SHM_DIR = Path("/dev/shm")
"""Where Fast DDS keeps its shared-memory segments and ports on Linux."""


def shm_files_in_use(shm_dir: Path = SHM_DIR, proc: Path = Path("/proc")) -> set[str]:
    """Names of the files in ``shm_dir`` that a live process has open or mapped (from every
    readable ``/proc/<pid>/fd`` and ``/proc/<pid>/maps``, this process's included)."""
    prefix = f"{os.path.realpath(shm_dir)}/"
    used: set[str] = set()
    for d in proc.iterdir():
        if not d.name.isdigit():
            continue
        with contextlib.suppress(OSError):
            text = (d / "maps").read_text(errors="replace")
            if prefix in text:
                for line in text.splitlines():
                    i = line.find(prefix)
                    if i >= 0:
                        used.add(line[i + len(prefix):].removesuffix(" (deleted)"))
        with contextlib.suppress(OSError):
            for fd in os.scandir(d / "fd"):
                with contextlib.suppress(OSError):
                    target = os.readlink(fd.path)
                    if target.startswith(prefix):
                        used.add(target[len(prefix):])
    return used


def clean_zombie_shm(shm_dir: Path = SHM_DIR) -> int:
    """Remove the Fast DDS shared-memory files of processes that are gone; returns how many
    segments and ports were removed.

    Every Fast DDS segment (``fastrtps_<16 hex>``) and port (``fastrtps_port<N>``) has a lock
    file (``<name>_el`` or ``_sl``) that its process holds locked while it is alive, so a lock
    file that can be locked belongs to a dead process (the rule of eProsima's ``fastdds shm
    clean``, which the pip wheels do not ship). A process killed with SIGKILL, or crashed,
    never removes its files. Left behind, a dead port whose number a later participant of the
    same domain gets took reliable messages that never arrived: in this project's test runs a
    stage node that received nothing after earlier tests had killed graphs (the infiller's
    "0 frames in"). A port without any lock file has no listener (a listener holds one), and
    its mutex may be held by a writer that died: it goes too.

    Only files that no live process has open or mapped go (:func:`shm_files_in_use`): another
    graph starting at the same moment (``glamr run-many``, two users' runs) creates a port's
    file before its lock, and a lock file before it locks it; removed in between, that graph's
    participant failed to open its port ("open_and_lock_file failed", seen once with two test
    runs at once) and its nodes never discovered each other. Called when a domain is leased,
    before any node of the graph starts."""
    if not shm_dir.is_dir():
        return 0
    used = shm_files_in_use(shm_dir)
    removed = 0

    def free(*names: str) -> bool:
        return not any(n in used for n in names)

    # a port that no listener holds (no lock file at all): its listener is gone; a writer that
    # died inside the port's mutex would block every later writer to that port number
    for port in sorted(shm_dir.glob("fastrtps_port*")):
        name = port.name
        if name.endswith(("_el", "_sl")) or any(
            (shm_dir / f"{name}{k}").exists() for k in ("_el", "_sl")
        ):
            continue
        if not free(name, f"sem.{name}_mutex"):
            continue  # mapped by a live writer, or being created
        for f in (name, f"sem.{name}_mutex"):
            with contextlib.suppress(OSError):
                (shm_dir / f).unlink()
        removed += 1
    for lock in sorted(shm_dir.glob("fastrtps_*_[es]l")):
        base = lock.name[:-3]
        if not free(base, lock.name, f"sem.{base}_mutex"):
            continue  # open or mapped: its process is alive
        try:
            fd = os.open(lock, os.O_RDWR)
        except OSError:
            continue  # gone meanwhile, or not ours to open
        try:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                continue  # held: its process is alive
            for name in (base, lock.name, f"sem.{base}_mutex"):
                with contextlib.suppress(OSError):
                    (shm_dir / name).unlink()
            removed += 1
        finally:
            os.close(fd)
    return removed


def lease_domain(lock_dir: Path | None = None) -> DomainLease:
    """Lease a free ROS domain id from :data:`AUTO_DOMAIN_RANGE`.

    The search starts at an offset derived from the pid (so concurrent processes rarely probe the
    same id first) and takes the first id whose lock file can be locked.

    Raises:
        ConfigError: every domain in the range is held (too many graphs running at once).
    """
    # Host-wide (not per checkout): two clones of the project running tests at once must not
    # lease the same domain.
    lock_dir = lock_dir or Path(tempfile.gettempdir()) / "glamr_ros_domains"
    lock_dir.mkdir(parents=True, exist_ok=True)
    ids = list(AUTO_DOMAIN_RANGE)
    start = os.getpid() % len(ids)
    for domain_id in ids[start:] + ids[:start]:
        path = lock_dir / f"domain_{domain_id}.lock"
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            continue
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode())
        clean_zombie_shm()  # a dead graph's ports must not swallow this one's messages
        return DomainLease(domain_id, path, fd)
    raise ConfigError(
        f"all ROS domains {ids[0]}..{ids[-1]} are leased (lock files in {lock_dir}): stop other "
        "GLAMR graphs or pass an explicit domain id"
    )


def fixed_domain(domain_id: int) -> DomainLease:
    """A lease-like handle for a domain chosen by the user (not locked, nothing to release)."""
    if not 0 <= domain_id <= 232:
        raise ConfigError(f"ROS_DOMAIN_ID must be in 0..232, got {domain_id}")
    return DomainLease(domain_id, None, None)


@dataclass(frozen=True)
class RosEnv:
    """The ROS-related environment of a graph's processes.

    Attributes:
        domain_id: ``ROS_DOMAIN_ID`` of every process in the graph.
        log_dir: ``ROS_LOG_DIR`` (rcl's log files).
        discovery_range: ``ROS_AUTOMATIC_DISCOVERY_RANGE``; LOCALHOST keeps traffic on this host.
        profile_file: ``FASTRTPS_DEFAULT_PROFILES_FILE`` (the Fast DDS XML profile).
        extra: further variables set in every child (after the ROS ones).
    """

    domain_id: int
    log_dir: Path = field(default_factory=ros_log_root)
    discovery_range: DiscoveryRange = "LOCALHOST"
    profile_file: Path = FASTDDS_PROFILE
    extra: dict[str, str] = field(default_factory=dict)

    def ros_variables(self) -> dict[str, str]:
        """Only the variables this module sets (for logs and for :meth:`apply_to_process`)."""
        return {
            "ROS_DOMAIN_ID": str(self.domain_id),
            "ROS_AUTOMATIC_DISCOVERY_RANGE": self.discovery_range,
            "ROS_LOG_DIR": str(self.log_dir),
            "FASTRTPS_DEFAULT_PROFILES_FILE": str(self.profile_file),
            "PYTHONUNBUFFERED": "1",
            "RCUTILS_COLORIZED_OUTPUT": "0",
            **self.extra,
        }

    def child_env(self, base: dict[str, str] | None = None, python: str = PYTHON) -> dict[str, str]:
        """The full environment for a child process run by ``python``.

        Args:
            base: the environment to start from (default: this process's ``os.environ``).
            python: the interpreter the child runs; for anything but this venv's interpreter the
                ROS-wheel bootstrap marker and the venv's library folders are removed so the
                child's own bootstrap (if any) runs.
        """
        env = dict(os.environ if base is None else base)
        env.pop("ROS_LOCALHOST_ONLY", None)  # deprecated; conflicts with the discovery range
        if os.path.realpath(python) != os.path.realpath(PYTHON):
            env.pop(_BOOTSTRAP_MARKER, None)
            prefix = os.path.realpath(sys.prefix)
            kept = [
                p
                for p in env.get("LD_LIBRARY_PATH", "").split(os.pathsep)
                if p and not os.path.realpath(p).startswith(prefix)
            ]
            if kept:
                env["LD_LIBRARY_PATH"] = os.pathsep.join(kept)
            else:
                env.pop("LD_LIBRARY_PATH", None)
        env.update(self.ros_variables())
        self.log_dir.mkdir(parents=True, exist_ok=True)
        return env

    def apply_to_process(self, domain: bool = True) -> None:
        """Set these variables in this process (call before its first ``rclpy.init``).

        Args:
            domain: also set ``ROS_DOMAIN_ID``; the test harness passes False and gives its
                rclpy context the domain explicitly, so the process keeps its own default.

        Fast DDS reads the profile file once, when the first participant of the process is
        made; a process that already made one keeps its transports (it still interoperates).
        """
        self.log_dir.mkdir(parents=True, exist_ok=True)
        os.environ.pop("ROS_LOCALHOST_ONLY", None)
        variables = self.ros_variables()
        if not domain:
            del variables["ROS_DOMAIN_ID"]
        os.environ.update(variables)
