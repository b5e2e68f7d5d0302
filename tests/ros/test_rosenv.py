"""The ROS child environment: leased domains, localhost discovery, the bootstrap-marker pitfall."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from glamr_core.errors import ConfigError
from glamr_ros.graph.rosenv import (
    AUTO_DOMAIN_RANGE,
    FASTDDS_PROFILE,
    PYTHON,
    RosEnv,
    clean_zombie_shm,
    fixed_domain,
    lease_domain,
)


def test_concurrent_leases_get_distinct_domains_and_released_ones_are_reused(
    tmp_path: Path,
) -> None:
    a, b = lease_domain(tmp_path), lease_domain(tmp_path)
    assert a.domain_id != b.domain_id
    first = a.domain_id
    a.release()
    c = lease_domain(tmp_path)  # same pid: the search starts at the same id
    assert c.domain_id == first
    b.release()
    c.release()


def test_a_lease_held_by_another_process_is_skipped(tmp_path: Path) -> None:
    code = (
        "import time; from pathlib import Path; from glamr_ros.graph.rosenv import lease_domain;"
        f"lease = lease_domain(Path({str(tmp_path)!r})); print(lease.domain_id, flush=True);"
        "time.sleep(30)"
    )
    holder = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout is not None
        held = int(holder.stdout.readline())
        leases = [lease_domain(tmp_path) for _ in range(len(AUTO_DOMAIN_RANGE) - 1)]
        assert set(AUTO_DOMAIN_RANGE) - {lease.domain_id for lease in leases} == {held}
        with pytest.raises(ConfigError, match="are leased"):
            lease_domain(tmp_path)  # every id is taken now, the other process's included
        for lease in leases:
            lease.release()
    finally:
        holder.kill()
        holder.wait()


def test_child_env_sets_the_ros_variables() -> None:
    env = RosEnv(42).child_env(base={"ROS_LOCALHOST_ONLY": "1", "HOME": "/x"})
    assert env["ROS_DOMAIN_ID"] == "42"
    assert env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    assert env["FASTRTPS_DEFAULT_PROFILES_FILE"] == str(FASTDDS_PROFILE)
    assert Path(env["ROS_LOG_DIR"]).name == "ros_logs"
    assert "ROS_LOCALHOST_ONLY" not in env and env["HOME"] == "/x"
    assert FASTDDS_PROFILE.is_file()


def test_bootstrap_marker_kept_for_this_venv_and_dropped_for_other_interpreters() -> None:
    venv_libs = os.path.join(sys.prefix, "lib", "ros_x.libs")
    base = {"_ROS_WHEELS_BOOTSTRAP_COMPLETE": "1", "LD_LIBRARY_PATH": f"{venv_libs}:/opt/other"}
    mine = RosEnv(1).child_env(base=base, python=PYTHON)
    assert mine["_ROS_WHEELS_BOOTSTRAP_COMPLETE"] == "1"
    other = RosEnv(1).child_env(base=base, python="/usr/bin/python3")
    assert "_ROS_WHEELS_BOOTSTRAP_COMPLETE" not in other
    assert other["LD_LIBRARY_PATH"] == "/opt/other"


def test_fixed_domain_range_is_checked() -> None:
    assert fixed_domain(7).domain_id == 7
    with pytest.raises(ConfigError, match=r"0\.\.232"):
        fixed_domain(300)


def test_zombie_fast_dds_files_are_removed_and_live_ones_kept(tmp_path: Path) -> None:
    """A segment or port whose lock file nobody holds belongs to a dead process: it goes, with
    its lock file and a port's mutex, and so does a port without any lock file (no listener);
    one whose lock is held (here by this test, as its live process would) stays."""
    import fcntl

    names = ["fastrtps_aaaaaaaaaaaaaaaa", "fastrtps_aaaaaaaaaaaaaaaa_el",
             "fastrtps_bbbbbbbbbbbbbbbb", "fastrtps_bbbbbbbbbbbbbbbb_el",
             "fastrtps_port1234", "fastrtps_port1234_sl", "sem.fastrtps_port1234_mutex",
             "fastrtps_port1236", "sem.fastrtps_port1236_mutex",
             "fastrtps_port1238", "fastrtps_port1238_el", "other_file"]  # fmt: skip
    for n in names:
        (tmp_path / n).write_bytes(b"x")
    held = os.open(tmp_path / "fastrtps_aaaaaaaaaaaaaaaa_el", os.O_RDWR)
    port = os.open(tmp_path / "fastrtps_port1238_el", os.O_RDWR)
    fcntl.flock(held, fcntl.LOCK_SH)  # live processes' locks
    fcntl.flock(port, fcntl.LOCK_EX)
    try:
        assert clean_zombie_shm(tmp_path) == 3
    finally:
        os.close(held)
        os.close(port)
    left = sorted(p.name for p in tmp_path.iterdir())
    assert left == ["fastrtps_aaaaaaaaaaaaaaaa", "fastrtps_aaaaaaaaaaaaaaaa_el",
                    "fastrtps_port1238", "fastrtps_port1238_el", "other_file"]  # fmt: skip
    assert clean_zombie_shm(tmp_path / "missing") == 0


def test_fast_dds_files_another_process_has_open_are_kept(tmp_path: Path) -> None:
    """Another graph starting at the same moment creates a port's file before its lock file,
    and a lock file before it locks it: files a live process has open or mapped stay (here a
    child holds them open, unlocked), and go once it has exited."""
    names = ["fastrtps_port2000", "sem.fastrtps_port2000_mutex",  # lock-less: being created
             "fastrtps_cccccccccccccccc", "fastrtps_cccccccccccccccc_el"]  # lock not yet taken
    for n in names:
        (tmp_path / n).write_bytes(b"x")
    code = ("import sys, time\n"
            "fs = [open(p, 'rb') for p in sys.argv[1:]]\n"
            "print('open', flush=True)\n"
            "time.sleep(60)\n")  # fmt: skip
    held = [str(tmp_path / names[0]), str(tmp_path / names[3])]
    child = subprocess.Popen([sys.executable, "-c", code, *held], stdout=subprocess.PIPE, text=True)
    try:
        assert child.stdout is not None and child.stdout.readline().strip() == "open"
        assert clean_zombie_shm(tmp_path) == 0
        assert sorted(p.name for p in tmp_path.iterdir()) == sorted(names)
    finally:
        child.kill()
        child.wait()
    assert clean_zombie_shm(tmp_path) == 2
    assert list(tmp_path.iterdir()) == []
