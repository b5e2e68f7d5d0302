"""``glamr run-many BAG_OR_GLOB... --out DIR``: ``glamr run`` over many bags at once, on Ray.

Each bag is one Ray task; the task runs ``glamr run BAG --out DIR/<name>`` in a child process
(the same command, so the same outputs as a single run), and ``glamr run`` leases a free ROS
domain host-wide for its graph (glamr_ros.graph.rosenv) with discovery kept on the host, so
bags running side by side, on one machine or many, never see each other's topics.

- Ray: without ``--address`` the command starts a local Ray of ``--parallel`` CPUs and stops it
  at the end; with ``--address`` (``auto``, ``HOST:PORT`` or ``ray://HOST:PORT``) it submits to
  an existing cluster and keeps at most ``--parallel`` bags in flight, each asking for
  ``--cpus-per-bag`` CPUs, so Ray places them on whichever nodes have room.
- A bag is done when ``DIR/<name>/run_many.json`` exists (written last, after ``glamr run``
  succeeded). A rerun skips done bags and runs the others again. A bag runs into
  ``DIR/<name>.partial/`` and is renamed to ``DIR/<name>/`` when it succeeds; a failed one is
  kept as ``DIR/<name>.failed/`` (its logs, ``error.txt``) and does not stop the others.
- Names: the bag's folder name (or the .mcap's stem), made unique with ``-2``, ``-3``...;
  ``DIR/run_many_bags.json`` remembers which bag got which name, so reruns agree.
- At the end: ``DIR/fleet_summary.md`` / ``.json`` (one row per bag: status, frames in / out,
  people, real-time factor, camera figures, wall time, the error of a failed bag) and
  ``DIR/fleet_summary.png``. Exit status 0 when every bag is done, 1 when any failed.
"""

from __future__ import annotations

import argparse
import contextlib
import glob
import json
import logging
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from glamr_core.errors import BagError, ConfigError
from glamr_core.paths import repo_root

MARKER = "run_many.json"
NAMES_FILE = "run_many_bags.json"
SUMMARY = "fleet_summary"
#: Environment variables passed to the Ray workers (where the project and its data are).
FORWARDED_ENV = (
    "PYTHONPATH",
    "GLAMR_CACHE_DIR",
    "GLAMR_DATA_DIR",
    "GLAMR_SMPL_MODEL",
    "GLAMR_BLAZEPOSE_DIR",
    "OPENBLAS_CORETYPE",
    "OPENBLAS_L2_SIZE",
)

EPILOG = """\
examples:
  glamr run-many bags/demo 'recordings/*' --out out/fleet            # local Ray, 2 bags at a time
  glamr run-many 'recordings/*' --out out/fleet --parallel 4 --no-video
  glamr run-many 'recordings/*' --out /shared/fleet --address auto   # the cluster of `ray start`
  glamr run-many ... --param infiller.method:=linear                  # passed to every glamr run

what it writes (DIR = --out):
  DIR/<name>/            what `glamr run BAG --out DIR/<name>` writes: outputs/ (the MCAP bag),
                         summary.json, top_down.png, overlay.mp4, logs/; plus run_many.json
                         (written last: the bag is done)
  DIR/<name>.failed/     a bag that failed: its logs and error.txt (tried again on a rerun)
  DIR/fleet_summary.md   one row per bag: status, frames in / out, people, real-time factor,
  DIR/fleet_summary.json camera figures, wall time, the error of a failed bag
  DIR/fleet_summary.png  real-time factor and frames per bag

Run the same command again to finish an interrupted or partly failed job: bags already done are
skipped. Quote globs so that the shell does not expand them (both work).

A real cluster: every node needs this project and its venv at the same path (or PYTHONPATH set
the same), the body model / weights / data cache, and the bags and DIR on a shared filesystem
at the same paths; start the head with `ray start --head` and each worker with
`ray start --address HEAD:6379`, then run this command on a node with --address auto (or
HEAD:6379; --node-ip if the node has several addresses), or from outside the cluster with
--address ray://HEAD:10001 (Ray Client).
"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``glamr run-many``."""
    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    parser.epilog = EPILOG
    parser.add_argument(
        "bags",
        nargs="+",
        metavar="BAG_OR_GLOB",
        help="input bags (folders with metadata.yaml, or .mcap files) or globs",
    )
    parser.add_argument("--out", type=Path, required=True, help="output folder (one run per bag)")
    parser.add_argument(
        "--address",
        default=None,
        help="an existing Ray cluster (auto, HOST:PORT, ray://HOST:PORT); "
        "default: start a local Ray for this command",
    )
    parser.add_argument(
        "--node-ip",
        default=None,
        metavar="IP",
        help="with --address: this machine's address in the cluster, where Ray cannot tell "
        "(several interfaces; a test cluster on 127.0.0.1)",
    )
    parser.add_argument(
        "--parallel", type=int, default=2, help="bags at once (local Ray: its CPUs; default 2)"
    )
    parser.add_argument(
        "--cpus-per-bag", type=float, default=1.0, help="Ray CPUs one bag asks for (default 1)"
    )
    parser.add_argument(
        "--param",
        action="append",
        default=[],
        metavar="NODE.NAME:=VALUE",
        help="node parameter for every run (as in glamr run)",
    )
    parser.add_argument("--composed", action="store_true", help="glamr run --composed")
    parser.add_argument("--no-video", action="store_true", help="skip the overlay videos")
    parser.add_argument(
        "--timeout",
        type=float,
        default=3600.0,
        help="give up on one bag after this many seconds (default 3600)",
    )
    parser.add_argument("--quiet", action="store_true", help="no progress bar")


# -- the bags ----------------------------------------------------------------------------------


def expand_bags(items: list[str]) -> list[Path]:
    """Bags from paths and globs, in the order given (duplicates once).

    Raises:
        BagError: a path that does not exist, or a glob that matches nothing.
    """
    out: list[Path] = []
    for item in items:
        if glob.has_magic(item):
            found = sorted(glob.glob(item))
            if not found:
                raise BagError(f"{item!r} matches no file or folder")
            paths = [Path(p) for p in found]
        else:
            p = Path(item)
            if not p.exists():
                raise BagError(f"bag {item!r} does not exist")
            paths = [p]
        for p in paths:
            p = p.resolve()
            if p.is_file() and p.suffix != ".mcap" and p.name != "metadata.yaml":
                continue  # a glob's stray files (notes, scripts) are not bags
            if p.name == "metadata.yaml":
                p = p.parent
            if p not in out:
                out.append(p)
    if not out:
        raise BagError(f"no bags in {' '.join(items)}")
    return out


def assign_names(bags: list[Path], out: Path) -> dict[Path, str]:
    """A unique folder name per bag, the same as in earlier runs into ``out``."""
    known: dict[str, str] = {}
    path = out / NAMES_FILE
    if path.exists():
        with contextlib.suppress(OSError, ValueError):
            known = json.loads(path.read_text())
    taken = set(known.values())
    names: dict[Path, str] = {}
    for bag in bags:
        name = known.get(str(bag))
        if name is None:
            stem = bag.stem if bag.suffix == ".mcap" else bag.name
            stem = "".join(c if c.isalnum() or c in "-_." else "_" for c in stem) or "bag"
            name, k = stem, 1
            while name in taken or name.endswith((".partial", ".failed")):
                k += 1
                name = f"{stem}-{k}"
            taken.add(name)
            known[str(bag)] = name
        names[bag] = name
    out.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(known, indent=2))
    return names


def bag_fingerprint(bag: Path) -> list[Any]:
    """(name, size, mtime) of the bag's files: a changed bag is run again."""
    files = sorted(bag.iterdir()) if bag.is_dir() else [bag]
    return [[f.name, f.stat().st_size, int(f.stat().st_mtime)] for f in files if f.is_file()]


def done_record(out: Path, name: str, bag: Path) -> dict[str, Any] | None:
    """The record of a bag done earlier (None: not done, or the bag changed since)."""
    try:
        rec: dict[str, Any] = json.loads((out / name / MARKER).read_text())
    except (OSError, ValueError):
        return None
    if rec.get("bag") != str(bag) or rec.get("fingerprint") != bag_fingerprint(bag):
        return None
    return rec


# -- one bag (runs in a Ray worker) ------------------------------------------------------------


def run_one(
    bag: str, out_dir: str, name: str, run_args: list[str], timeout: float
) -> dict[str, Any]:
    """Run ``glamr run`` on one bag into ``out_dir/name``; returns its fleet-summary record.

    Never raises for a failing bag: the record says ``status: failed`` and why.
    """
    out, bagp = Path(out_dir), Path(bag)
    final, partial, failed = out / name, out / f"{name}.partial", out / f"{name}.failed"
    for stale in (partial, final):
        if stale.exists():  # an interrupted attempt, or a done bag whose input changed
            shutil.rmtree(stale)
    rec: dict[str, Any] = {"name": name, "bag": bag, "host": socket.gethostname()}
    with contextlib.suppress(Exception):
        import ray

        rec["ray_node"] = ray.get_runtime_context().get_node_id()
    cmd = [
        sys.executable,
        "-m",
        "glamr_ros.tools.cli",
        "run",
        bag,
        "--out",
        str(partial),
        "--quiet",
        *run_args,
    ]
    t0 = time.monotonic()
    # Its own session, so that stopping it reaches the whole graph (player, nodes, recorder);
    # SIGINT (glamr run's clean stop) if this worker dies first.
    proc = subprocess.Popen(
        cmd,
        cwd=repo_root(),
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
        preexec_fn=_die_with_parent,
    )
    try:
        text, _ = proc.communicate(timeout=timeout)
        rc = proc.returncode
    except subprocess.TimeoutExpired:
        text = _stop(proc) + f"\nglamr run-many: gave up after {timeout:.0f} s"
        rc = None
    except BaseException:  # cancelled (KeyboardInterrupt from ray.cancel): stop the graph too
        _stop(proc)
        raise
    rec["wall_s"] = time.monotonic() - t0
    rec["exit_status"] = rc
    summary_path = partial / "summary.json"
    if rc == 0 and summary_path.exists():
        summary = json.loads(summary_path.read_text())
        rec.update(status="done", error=None, **fleet_figures(summary, partial / "outputs"))
        rec["fingerprint"] = bag_fingerprint(bagp)
        rec["finished"] = time.strftime("%Y-%m-%dT%H:%M:%S%z")
        (partial / MARKER).write_text(json.dumps(rec, indent=2))
        partial.rename(final)
        if failed.exists():
            shutil.rmtree(failed)
        return rec
    rec.update(status="failed", error=_error_line(text, rc))
    if failed.exists():
        shutil.rmtree(failed)
    failed.mkdir(parents=True, exist_ok=True)
    if partial.exists():
        for item in partial.iterdir():
            shutil.move(str(item), failed / item.name)
        partial.rmdir()
    (failed / "error.txt").write_text(" ".join(cmd) + f"\nexit status {rc}\n\n{text}")
    return rec


_LIBC: Any = None
with contextlib.suppress(OSError):
    import ctypes

    _LIBC = ctypes.CDLL(None)


def _die_with_parent() -> None:
    """In the child before exec: SIGINT when the parent (the Ray worker) dies (Linux)."""
    if _LIBC is not None:
        _LIBC.prctl(1, int(signal.SIGINT))  # PR_SET_PDEATHSIG


def _descendants(pid: int) -> list[int]:
    """Every process below ``pid`` (Linux /proc; empty elsewhere)."""
    kids: dict[int, list[int]] = {}
    with contextlib.suppress(OSError):
        for d in Path("/proc").iterdir():
            if not d.name.isdigit():
                continue
            try:
                ppid = int((d / "stat").read_text().rsplit(")", 1)[1].split()[1])
            except (OSError, ValueError, IndexError):
                continue
            kids.setdefault(ppid, []).append(int(d.name))
    out: list[int] = []
    todo = [pid]
    while todo:
        for child in kids.get(todo.pop(), []):
            out.append(child)
            todo.append(child)
    return out


def _stop(proc: subprocess.Popen[str], grace_s: float = 90.0) -> str:
    """Stop a ``glamr run``: one SIGINT (its clean stop, which stops its graph), then after
    ``grace_s`` SIGKILL to it and to every process below it (the graph's nodes run in their own
    sessions, so they would outlive it). Returns its output."""
    with contextlib.suppress(ProcessLookupError):
        os.killpg(proc.pid, signal.SIGINT)
    try:
        text, _ = proc.communicate(timeout=grace_s)
        return text or ""
    except subprocess.TimeoutExpired:
        pass
    for pid in [proc.pid, *_descendants(proc.pid)]:
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.kill(pid, signal.SIGKILL)
    text, _ = proc.communicate()
    return text or ""


def _error_line(text: str, rc: int | None) -> str:
    """The line of a failed run's output that says why (glamr's own error line if any)."""
    lines = [ln.strip() for ln in text.splitlines() if ln.strip()]
    for ln in lines:
        if ln.startswith(("glamr run: error:", "glamr run-many:")):
            return ln.removeprefix("glamr run: error: ")
    tail = next((ln for ln in reversed(lines) if "Error" in ln), lines[-1] if lines else "")
    return f"exit status {rc}: {tail}"


def fleet_figures(summary: dict[str, Any], outputs: Path) -> dict[str, Any]:
    """The fleet-summary figures of one run: from its summary.json and camera path."""
    fig: dict[str, Any] = {
        "frames_in": summary.get("frames_in"),
        "frames_out": summary.get("frames_out"),
        "missing": len(summary.get("missing_frames", [])),
        "people": len(summary.get("people", {})),
        "bag_duration_s": summary.get("bag_duration_s"),
        "processing_s": summary.get("timings", {}).get("processing_s"),
        "real_time_factor": summary.get("real_time_factor"),
        "throughput_fps": summary.get("throughput_fps"),
        "camera_rotation_error_deg": (summary.get("camera_rotation_error_deg") or {}).get("median"),
    }
    with contextlib.suppress(Exception):  # figures only: a run without a camera path has none
        fig.update(camera_path_figures(outputs))
    return fig


def camera_path_figures(outputs: Path) -> dict[str, float]:
    """Camera travel (m, sum of centre steps) and turn (deg, first to last) of a run."""
    import numpy as np

    from glamr_core import bagio, msgconv
    from glamr_core.geometry import relative_angle

    with bagio.BagReader(outputs) as r:
        msgs = [r.deserialize(m) for m in r.messages(["/glamr/camera_pose"])]
    T = msgconv.pose_stamped_to_matrices(msgs)
    if len(T) < 2:
        return {}
    steps = np.linalg.norm(np.diff(T[:, :3, 3], axis=0), axis=1)
    turn = float(np.rad2deg(relative_angle(T[0, :3, :3], T[-1, :3, :3])))
    return {"camera_travel_m": float(steps.sum()), "camera_turn_deg": turn}


# -- the fleet ---------------------------------------------------------------------------------


def _ray_init(args: argparse.Namespace) -> Any:
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    try:
        import ray
    except ModuleNotFoundError as err:
        raise ConfigError(
            "glamr run-many needs Ray: pip install ray (see requirements.txt)"
        ) from err
    env = {k: os.environ[k] for k in FORWARDED_ENV if k in os.environ}
    env["RAY_USAGE_STATS_ENABLED"] = "0"
    runtime_env = {"env_vars": env}
    common: dict[str, Any] = {
        "runtime_env": runtime_env,
        "log_to_driver": False,
        "logging_level": logging.WARNING,
    }
    try:
        if args.address:
            if args.node_ip:  # which of this machine's addresses its raylet is on
                common["_node_ip_address"] = args.node_ip
            ray.init(address=args.address, **common)
        else:
            ncpu = max(1, round(args.parallel * args.cpus_per_bag))
            ray.init(
                address="local",
                _node_ip_address="127.0.0.1",  # a local Ray stays on loopback
                num_cpus=ncpu,
                include_dashboard=False,
                object_store_memory=100 * 1024 * 1024,
                **common,
            )
    except (ConnectionError, RuntimeError, ValueError) as err:
        raise ConfigError(f"cannot start or reach Ray ({args.address or 'local'}): {err}") from err
    return ray


def run(args: argparse.Namespace) -> int:
    """``glamr run-many``: run every bag not done yet, then write the fleet summary."""
    if args.parallel < 1:
        raise ConfigError("--parallel must be at least 1")
    bags = expand_bags(args.bags)
    out: Path = args.out.resolve()
    names = assign_names(bags, out)
    run_args = [a for p in args.param for a in ("--param", p)]
    run_args += ["--timeout", str(args.timeout)]
    run_args += ["--composed"] if args.composed else []
    run_args += ["--no-video"] if args.no_video else []
    records: dict[Path, dict[str, Any]] = {}
    todo: list[Path] = []
    for bag in bags:
        rec = done_record(out, names[bag], bag)
        if rec is not None:
            records[bag] = dict(rec, status="skipped (done before)")
        else:
            todo.append(bag)
    bar = _progress(len(bags), len(bags) - len(todo), args.quiet)
    t0 = time.monotonic()
    interrupted = False
    if todo:
        ray = _ray_init(args)
        task = ray.remote(num_cpus=args.cpus_per_bag, max_retries=0)(run_one)
        pending: dict[Any, Path] = {}
        queue = list(todo)
        try:
            while queue or pending:
                while queue and len(pending) < args.parallel:
                    bag = queue.pop(0)
                    ref = task.remote(str(bag), str(out), names[bag], run_args, args.timeout)
                    pending[ref] = bag
                ready, _ = ray.wait(list(pending), num_returns=1)
                for ref in ready:
                    bag = pending.pop(ref)
                    try:
                        records[bag] = ray.get(ref)
                    except Exception as err:  # the worker died (a crash, out of memory, ...)
                        records[bag] = {
                            "name": names[bag],
                            "bag": str(bag),
                            "status": "failed",
                            "error": f"Ray task failed: {type(err).__name__}: "
                            f"{str(err).splitlines()[0] if str(err) else ''}",
                        }
                    _advance(bar, records)
        except KeyboardInterrupt:
            interrupted = True
            for ref in pending:  # KeyboardInterrupt in the task: it stops its graph
                with contextlib.suppress(Exception):
                    ray.cancel(ref)
            with contextlib.suppress(Exception):
                ray.wait(list(pending), num_returns=len(pending), timeout=120.0)
            print(
                "\nglamr run-many: interrupted; bags done so far are kept (rerun to finish)",
                file=sys.stderr,
            )
        finally:
            ray.shutdown()
    if bar is not None:
        bar.close()
    fleet = [records.get(b, {"name": names[b], "bag": str(b), "status": "not run"}) for b in bags]
    wall = time.monotonic() - t0
    write_fleet_summary(out, fleet, wall, args)
    failed = [r for r in fleet if r["status"] == "failed"]
    done = [r for r in fleet if r["status"] != "failed" and r["status"] != "not run"]
    print(
        f"glamr run-many: {len(done)} of {len(fleet)} bags done "
        f"({sum(1 for r in fleet if r['status'].startswith('skipped'))} skipped as done before), "
        f"{len(failed)} failed, in {wall:.1f} s; {out / (SUMMARY + '.md')}"
    )
    for r in failed:
        print(
            f"  failed: {r['bag']}: {r['error']}  (logs: {out / (r['name'] + '.failed')})",
            file=sys.stderr,
        )
    if interrupted:
        return 130
    return 1 if failed else 0


def _progress(total: int, initial: int, quiet: bool) -> Any:
    if quiet:
        return None
    from tqdm import tqdm

    bar = tqdm(
        total=total,
        initial=initial,
        unit="bag",
        desc="glamr run-many",
        file=sys.stderr,
        dynamic_ncols=True,
    )
    if initial:
        bar.set_postfix_str(f"{initial} skipped (done before)")
    return bar


def _advance(bar: Any, records: dict[Path, dict[str, Any]]) -> None:
    if bar is None:
        return
    n_ok = sum(1 for r in records.values() if r["status"] == "done")
    n_fail = sum(1 for r in records.values() if r["status"] == "failed")
    n_skip = sum(1 for r in records.values() if r["status"].startswith("skipped"))
    bar.set_postfix_str(f"done {n_ok}, failed {n_fail}, skipped {n_skip}")
    bar.update(1)


# -- the fleet summary -------------------------------------------------------------------------

_COLUMNS = (
    ("bag", "name", "{}"),
    ("status", "status", "{}"),
    ("frames in", "frames_in", "{}"),
    ("frames out", "frames_out", "{}"),
    ("people", "people", "{}"),
    ("real-time factor", "real_time_factor", "{:.3f}"),
    ("fps", "throughput_fps", "{:.2f}"),
    ("camera rot. err. median (deg)", "camera_rotation_error_deg", "{:.2f}"),
    ("camera travel (m)", "camera_travel_m", "{:.2f}"),
    ("camera turn (deg)", "camera_turn_deg", "{:.1f}"),
    ("wall (s)", "wall_s", "{:.1f}"),
    ("error", "error", "{}"),
)


def _cell(rec: dict[str, Any], key: str, fmt: str) -> str:
    v = rec.get(key)
    if v is None:
        return "" if key == "error" else "-"
    text = fmt.format(v)
    return text.replace("|", "\\|").replace("\n", " ")


def write_fleet_summary(
    out: Path, fleet: list[dict[str, Any]], wall_s: float, args: argparse.Namespace
) -> None:
    """``fleet_summary.json`` / ``.md`` / ``.png`` in ``out``."""
    meta = {
        "wall_s": wall_s,
        "bags": len(fleet),
        "address": args.address or "local",
        "parallel": args.parallel,
        "cpus_per_bag": args.cpus_per_bag,
        "written": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    }
    (out / f"{SUMMARY}.json").write_text(json.dumps({"run": meta, "bags": fleet}, indent=2))
    lines = [
        "# glamr run-many: fleet summary",
        "",
        f"{len(fleet)} bags, Ray {meta['address']}, {args.parallel} at a time; this invocation "
        f"took {wall_s:.1f} s (wall). Per-bag figures come from each run's summary.json; a "
        "skipped bag's are from the run that made it.",
        "",
        "| " + " | ".join(c[0] for c in _COLUMNS) + " |",
        "|" + "---|" * len(_COLUMNS),
    ]
    for rec in fleet:
        lines.append("| " + " | ".join(_cell(rec, k, f) for _, k, f in _COLUMNS) + " |")
    (out / f"{SUMMARY}.md").write_text("\n".join(lines) + "\n")
    plot_fleet(fleet, out / f"{SUMMARY}.png")


def plot_fleet(fleet: list[dict[str, Any]], path: Path) -> None:
    """One figure: real-time factor per bag (failed bags marked), frames out on the side."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = [r["name"] for r in fleet]
    rtf = [float(r.get("real_time_factor") or 0.0) for r in fleet]
    colours = [
        "tab:red"
        if r["status"] == "failed"
        else "tab:gray"
        if r["status"].startswith("skipped")
        else "tab:blue"
        for r in fleet
    ]
    fig, ax = plt.subplots(figsize=(8, 0.5 * len(fleet) + 1.5))
    y = list(range(len(fleet)))
    ax.barh(y, rtf, color=colours)
    top = max([*rtf, 1.0])
    for i, r in enumerate(fleet):
        label = (
            ("FAILED: " + str(r.get("error") or "").replace(str(r["bag"]), r["name"])[:70])
            if r["status"] == "failed"
            else (f"{r.get('frames_out', '-')} frames, {r.get('people', '-')} people")
        )
        ax.text(rtf[i] + 0.01 * top, i, label, va="center", fontsize=8)
    ax.set_yticks(y, names)
    ax.invert_yaxis()
    ax.axvline(1.0, color="k", lw=0.8, ls="--")
    ax.set_xlim(0, top * 1.6)
    ax.set_xlabel("real-time factor (bag duration / processing time; 1 = real time)")
    ax.set_title("glamr run-many: blue done, grey done before, red failed")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
