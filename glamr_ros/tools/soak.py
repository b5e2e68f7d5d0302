"""``glamr soak BAG --out DIR --duration S``: a long looped ``glamr run`` with every process's
memory sampled, then a Ctrl-C and the time until every process is gone.

It runs ``glamr run BAG --out DIR/run --param bag_player.loop:=true`` (each pass's stamps
continue after the last pass's, ``bag_player.loop_restamp``, so the graph takes the passes as
one long stream) in its own process group. Every ``--sample-period`` s it reads the resident
memory (VmRSS, /proc/PID/status) of ``glamr run`` and of every process below it (the launcher
starts each node in a session of its own, so the nodes are found as the run's descendants by
parent pid, and named by their launch spec, ``logs/<graph|player>/<name>.spec.json``). After
``--duration`` s it sends SIGINT to the run's process group (what a terminal's Ctrl-C does),
measures the time until the run and every node it started are gone, counts the processes left
(orphans: a node seen during the run and still alive, or any process naming the run's folder,
``--orphan-wait`` s after the run ended; they are then killed), and checks that the outputs bag
is finalised (it opens and its messages read) and that summary.json was written.

Growth per process: RSS at the end (the last sample before the SIGINT) over RSS at the first
sample after ``--warmup`` s; the slope of a least-squares line through the samples after the
warm-up is reported beside it (MB per 10 min). Goals (issue 20): growth under ``--max-growth``
(5 %) for every node, the stop within ``--max-stop`` (10 s), no orphan; the exit status is 1
when one is missed. Writes DIR/rss.csv (every sample) and, through
:mod:`glamr_core.bench.report`, ``--report`` (default docs/results/soak) .md / .json.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from glamr_core import bagio
from glamr_core.bench.report import results_dir, write_report
from glamr_core.errors import BagError, GraphError
from glamr_core.paths import repo_root

TITLE = "Soak: a looped glamr run, memory per node, Ctrl-C stop time"
RUN_NAME = "glamr run"
"""The name of ``glamr run`` itself (the supervisor: the launcher, the progress observer)."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``glamr soak``."""
    parser.add_argument("bag", type=Path, help="input bag (images, or /glamr/observations)")
    parser.add_argument("--out", type=Path, required=True, help="output folder (new or empty)")
    parser.add_argument("--duration", type=float, default=1800.0, help="seconds of looping "
                        "before the SIGINT (default %(default)g)")  # fmt: skip
    parser.add_argument("--warmup", type=float, default=180.0, help="seconds after the start "
                        "before the reference RSS is taken (default %(default)g)")  # fmt: skip
    parser.add_argument("--sample-period", type=float, default=5.0, help="seconds between RSS "
                        "samples (default %(default)g)")  # fmt: skip
    parser.add_argument("--max-growth", type=float, default=5.0, metavar="PCT",
                        help="goal: RSS growth per node in %% (default %(default)g)")  # fmt: skip
    parser.add_argument("--max-stop", type=float, default=10.0, metavar="S",
                        help="goal: seconds from SIGINT until every process is gone "
                        "(default %(default)g)")  # fmt: skip
    parser.add_argument("--orphan-wait", type=float, default=5.0, metavar="S",
                        help="seconds after the run ended before a node still alive counts "
                        "as an orphan (default %(default)g)")  # fmt: skip
    parser.add_argument("--stop-limit", type=float, default=120.0, metavar="S",
                        help="seconds to wait for the run to end after the SIGINT before "
                        "killing it (default %(default)g)")  # fmt: skip
    parser.add_argument("--param", action="append", default=[], metavar="NODE.NAME:=VALUE",
                        help="passed to glamr run (loop is always on)")  # fmt: skip
    parser.add_argument("--composed", action="store_true", help="glamr run --composed")
    parser.add_argument("--report", type=Path, default=None, metavar="PREFIX",
                        help="report prefix (default docs/results/soak)")  # fmt: skip


# -- processes -------------------------------------------------------------------------------


def _ppid_map() -> dict[int, int]:
    """``{pid: parent pid}`` of every process (from /proc/PID/stat)."""
    out: dict[int, int] = {}
    for d in os.listdir("/proc"):
        if not d.isdigit():
            continue
        try:
            with open(f"/proc/{d}/stat", "rb") as f:
                stat = f.read()
        except OSError:
            continue
        # pid (comm) state ppid ...: comm may hold spaces and parentheses
        rest = stat[stat.rfind(b")") + 2 :].split()
        if len(rest) >= 2 and rest[0] != b"Z":
            out[int(d)] = int(rest[1])
    return out


def descendants(root: int) -> list[int]:
    """``root`` and every live (not zombie) process below it, by parent pid."""
    children: dict[int, list[int]] = {}
    ppids = _ppid_map()
    for pid, ppid in ppids.items():
        children.setdefault(ppid, []).append(pid)
    found, todo = [], [root] if root in ppids else []
    while todo:
        pid = todo.pop()
        found.append(pid)
        todo.extend(children.get(pid, []))
    return found


def rss_kb(pid: int) -> int | None:
    """VmRSS of ``pid`` in kB (None when it is gone or a zombie)."""
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1])
    except OSError:
        return None
    return None


def cmdline(pid: int) -> list[str]:
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as f:
            return [a.decode(errors="replace") for a in f.read().split(b"\0") if a]
    except OSError:
        return []


def process_name(pid: int, root: int) -> str | None:
    """The node name of a launched process (its spec file's stem), ``glamr run`` for the
    root, None for anything else (e.g. a short-lived helper)."""
    if pid == root:
        return RUN_NAME
    argv = cmdline(pid)
    for a in argv:
        if a.endswith(".spec.json"):
            return Path(a).name.removesuffix(".spec.json")
    return None


def alive(pid: int) -> bool:
    """``pid`` exists and is not a zombie."""
    try:
        with open(f"/proc/{pid}/stat", "rb") as f:
            stat = f.read()
    except OSError:
        return False
    return stat[stat.rfind(b")") + 2 :][:1] != b"Z"


def naming(folder: Path) -> list[int]:
    """Live processes (other than this one) whose command line names ``folder``."""
    key = str(folder)
    return [
        int(d)
        for d in os.listdir("/proc")
        if d.isdigit() and int(d) != os.getpid() and alive(int(d))
        and any(key in a for a in cmdline(int(d)))
    ]  # fmt: skip


# -- sampling --------------------------------------------------------------------------------


@dataclass
class Samples:
    """RSS samples of the run's processes: ``rows`` = (t since start s, name, pid, rss kB)."""

    root: int
    t0: float
    rows: list[tuple[float, str, int, int]] = field(default_factory=list)
    pids: dict[str, list[int]] = field(default_factory=dict)  # every pid seen per name

    def sample(self) -> int:
        """One sample of every named process; returns how many were sampled."""
        t = time.monotonic() - self.t0
        n = 0
        for pid in descendants(self.root):
            name = process_name(pid, self.root)
            kb = rss_kb(pid) if name else None
            if name is None or kb is None:
                continue
            seen = self.pids.setdefault(name, [])
            if pid not in seen:
                seen.append(pid)
            self.rows.append((t, name, pid, kb))
            n += 1
        return n

    def write_csv(self, path: Path) -> None:
        lines = ["t_s,name,pid,rss_kb", *(f"{t:.2f},{n},{p},{kb}" for t, n, p, kb in self.rows)]
        path.write_text("\n".join(lines) + "\n")


def growth(samples: Samples, warmup: float, until: float) -> list[dict[str, Any]]:
    """Per process name: RSS at the first sample at or after ``warmup`` s and at the last
    sample before ``until`` s, growth %, the peak, and the least-squares slope after the
    warm-up (MB per 10 min). Only the last pid of a name counts (a respawned node starts anew)."""
    rows = []
    for name, pids in samples.pids.items():
        pid = pids[-1]
        mine = [(t, kb) for t, n, p, kb in samples.rows if n == name and p == pid and t <= until]
        after = [(t, kb) for t, kb in mine if t >= warmup]
        if not after:
            continue
        t_ref, ref = after[0]
        t_end, end = after[-1]
        tenth = max(1, len(after) // 10)  # the allocators' sawtooth: medians of tenths
        first = float(np.median([kb for _, kb in after[:tenth]]))
        last = float(np.median([kb for _, kb in after[-tenth:]]))
        slope = None
        if len(after) >= 3 and after[-1][0] > after[0][0]:
            ts = np.array([t for t, _ in after])
            ks = np.array([kb for _, kb in after], dtype=np.float64)
            slope = float(np.polyfit(ts, ks, 1)[0]) * 600.0 / 1024.0
        rows.append({
            "name": name, "pid": pid, "restarts": len(pids) - 1,
            "rss_first_mb": mine[0][1] / 1024.0, "t_ref_s": t_ref, "rss_ref_mb": ref / 1024.0,
            "t_end_s": t_end, "rss_end_mb": end / 1024.0,
            "rss_peak_mb": max(kb for _, kb in after) / 1024.0,
            "growth_pct": 100.0 * (end - ref) / ref, "slope_mb_per_10min": slope,
            "growth_median_pct": 100.0 * (last - first) / first,
            "samples": len(after),
        })  # fmt: skip
    order = {RUN_NAME: -1}
    return sorted(rows, key=lambda r: (order.get(r["name"], 0), r["name"]))


# -- the soak --------------------------------------------------------------------------------


def _run_command(args: argparse.Namespace, run_dir: Path) -> list[str]:
    cmd = [sys.executable, "-m", "glamr_ros.tools.cli", "run", str(args.bag), "--out",
           str(run_dir), "--quiet", "--no-video", "--max-loss", "1",
           "--timeout", str(args.duration + args.stop_limit + 3600.0),
           "--param", "bag_player.loop:=true"]  # fmt: skip
    for p in args.param:
        cmd += ["--param", p]
    if args.composed:
        cmd.append("--composed")
    return cmd


def _playing(run_dir: Path) -> bool:
    log = run_dir / "logs" / "player" / "bag_player.log"
    return log.exists() and "matched" in log.read_text(errors="replace")


def _check_outputs(run_dir: Path) -> dict[str, Any]:
    """Whether the outputs bag opens and reads to the end, its message counts, summary.json."""
    res: dict[str, Any] = {"outputs_readable": False, "summary_written": False}
    try:
        with bagio.BagReader(run_dir / "outputs") as r:
            counts = {t: 0 for t in r.topics}
            for m in r.messages():
                counts[m.topic] += 1
        res["outputs_readable"] = True
        res["outputs_messages"] = sum(counts.values())
        res["outputs_global_poses"] = counts.get("/humans/global_poses", 0)
    except (BagError, OSError, ValueError) as err:
        res["outputs_error"] = str(err)
    summary = run_dir / "summary.json"
    if summary.exists():
        s = json.loads(summary.read_text())
        res["summary_written"] = True
        for k in ("frames_in", "frames_out", "committed", "duplicate_frames", "throughput_fps"):
            res[k] = s.get(k)
        res["missing_frames"] = len(s.get("missing_frames", []))
        res["interrupted"] = s.get("timings", {}).get("interrupted")
        stages = s.get("timings", {}).get("stages", {})  # each stage's last /diagnostics
        res["queue_depth_at_end"] = {n: v.get("queue_depth") for n, v in stages.items()}
    return res


def soak(args: argparse.Namespace) -> dict[str, Any]:
    """Run the soak (see the module docstring); returns the result dict."""
    out = Path(args.out).expanduser().absolute()
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise GraphError(f"--out {out} is not a new or empty folder")
    out.mkdir(parents=True, exist_ok=True)
    run_dir = out / "run"
    cmd = _run_command(args, run_dir)
    log = open(out / "glamr_run.log", "w")  # noqa: SIM115 (closed below)
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        [str(repo_root()), *filter(None, [os.environ.get("PYTHONPATH")])]))  # fmt: skip
    t_launch = time.monotonic()
    proc = subprocess.Popen(cmd, cwd=repo_root(), stdout=log, stderr=subprocess.STDOUT,
                            start_new_session=True, env=env)  # fmt: skip
    samples = Samples(proc.pid, t_launch)
    res: dict[str, Any] = {"command": cmd}
    try:
        while not _playing(run_dir):  # the start-up is not part of the soak's duration
            if proc.poll() is not None:
                raise GraphError(f"glamr run ended before playing (exit {proc.returncode}); "
                                 f"see {out / 'glamr_run.log'}")  # fmt: skip
            if time.monotonic() - t_launch > 600:
                raise GraphError("glamr run did not start playing within 600 s")
            time.sleep(0.5)
        res["startup_s"] = time.monotonic() - t_launch
        samples.t0 = t0 = time.monotonic()
        next_t = t0
        while time.monotonic() - t0 < args.duration:
            if proc.poll() is not None:
                raise GraphError(f"glamr run ended during the soak (exit {proc.returncode}); "
                                 f"see {out / 'glamr_run.log'}")  # fmt: skip
            if time.monotonic() >= next_t:
                samples.sample()
                next_t += args.sample_period
            time.sleep(min(0.2, max(0.0, next_t - time.monotonic())))
        samples.sample()
        t_sig = time.monotonic()
        seen = {pid for pids in samples.pids.values() for pid in pids}
        nodes = {pid for name, pids in samples.pids.items() if name != RUN_NAME for pid in pids}
        os.killpg(proc.pid, signal.SIGINT)
        t_nodes_gone: float | None = None
        gone: dict[int, float] = {}  # node pid -> seconds after the SIGINT it was gone
        while proc.poll() is None and time.monotonic() - t_sig < args.stop_limit:
            for p in nodes - gone.keys():
                if not alive(p):
                    gone[p] = time.monotonic() - t_sig
            if t_nodes_gone is None and not any(alive(p) for p in nodes):
                t_nodes_gone = time.monotonic()
            time.sleep(0.05)
        res["node_stop_s"] = {name: max((gone.get(p, -1.0) for p in pids), default=-1.0)
                              for name, pids in samples.pids.items() if name != RUN_NAME}
        if proc.poll() is None:
            res["killed"] = True
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
        t_run_gone = time.monotonic()
        if t_nodes_gone is None and not any(alive(p) for p in nodes):
            t_nodes_gone = t_run_gone
        res["nodes_stop_s"] = None if t_nodes_gone is None else t_nodes_gone - t_sig
        while any(alive(p) for p in seen) and time.monotonic() - t_run_gone < args.orphan_wait:
            time.sleep(0.05)
        t_all_gone = time.monotonic()
        left = sorted({p for p in seen if alive(p)} | set(naming(run_dir)))
        res["orphans"] = [{"pid": p, "cmdline": " ".join(cmdline(p))[:200]} for p in left]
        for p in left:  # leave nothing behind
            with contextlib.suppress(ProcessLookupError):
                os.kill(p, signal.SIGKILL)
        res["exit_status"] = proc.returncode
        res["run_stop_s"] = t_run_gone - t_sig
        res["stop_s"] = t_all_gone - t_sig if not left else None
        res["soak_s"] = t_sig - t0
    finally:
        if proc.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
        log.close()
        samples.write_csv(out / "rss.csv")
    res["processes"] = growth(samples, args.warmup, res["soak_s"])
    res.update(_check_outputs(run_dir))
    res["frames_per_pass"] = res.get("frames_in")
    if res.get("frames_in"):
        res["passes"] = (res.get("frames_out") or 0) / res["frames_in"]
    return res


def verdicts(res: dict[str, Any], args: argparse.Namespace) -> list[str]:
    """The goals missed (empty: every goal met)."""
    missed = []
    for r in res["processes"]:
        if r["growth_pct"] >= args.max_growth:
            missed.append(f"{r['name']} grew {r['growth_pct']:.1f} % (goal < {args.max_growth:g})")
    if res.get("stop_s") is None or res["stop_s"] > args.max_stop:
        missed.append(f"stop took {res.get('stop_s') or res.get('run_stop_s', float('nan')):.1f}"
                      f" s (goal <= {args.max_stop:g})")  # fmt: skip
    if res.get("orphans"):
        missed.append(f"{len(res['orphans'])} orphan(s)")
    if not res.get("outputs_readable") or not res.get("summary_written"):
        missed.append("outputs bag or summary.json not finalised")
    return missed


def _queues(q: dict[str, Any] | None) -> str:
    return ", ".join(f"{n} {v}" for n, v in (q or {}).items()) or "-"


def _s(v: float | None) -> str:
    return "-" if v is None else f"{v:.2f} s"


def _body(res: dict[str, Any], args: argparse.Namespace, missed: list[str]) -> str:
    lines = [
        f"Bag `{args.bag}`, looped (`bag_player.loop:=true`, each pass restamped after the "
        f"last); soak {res['soak_s']:.0f} s after a start-up of {res['startup_s']:.0f} s; "
        f"RSS sampled every {args.sample_period:g} s; reference RSS at the first sample "
        f"after {args.warmup:g} s of playing; end RSS at the last sample before the SIGINT.",
        "",
        "| process | RSS at first sample MB | RSS after warm-up MB | RSS at end MB | peak MB | "
        "growth % | growth of the medians of the first and last tenth % | slope MB / 10 min | "
        "restarts |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in res["processes"]:
        slope = "" if r["slope_mb_per_10min"] is None else f"{r['slope_mb_per_10min']:+.2f}"
        lines.append(
            f"| {r['name']} | {r['rss_first_mb']:.1f} | {r['rss_ref_mb']:.1f} | "
            f"{r['rss_end_mb']:.1f} | {r['rss_peak_mb']:.1f} | {r['growth_pct']:+.2f} | "
            f"{r['growth_median_pct']:+.2f} | {slope} | {r['restarts']} |"
        )
    stop = res.get("stop_s")
    lines += [
        "",
        "| figure | value | goal |",
        "|---|---|---|",
        f"| frames committed (one pass = {res.get('frames_per_pass')}) | "
        f"{res.get('frames_out')} ({res.get('passes', 0):.2f} passes) | |",
        f"| Ctrl-C (SIGINT to the run's process group) until every process is gone | "
        f"{'not all gone' if stop is None else f'{stop:.2f} s'} (glamr run itself "
        f"{res['run_stop_s']:.2f} s, exit status {res['exit_status']}; every node gone after "
        f"{_s(res.get('nodes_stop_s'))}; glamr run then writes summary.json, top_down.png and "
        f"the overlay) | <= {args.max_stop:g} s |",
        "| each node gone after the SIGINT | " + ", ".join(
            f"{n} {t:.1f} s" if t >= 0 else f"{n} -"
            for n, t in sorted(res.get("node_stop_s", {}).items(), key=lambda x: x[1])) + " | |",
        f"| orphans | {len(res['orphans'])} | 0 |",
        f"| input queue per stage at the end (last /diagnostics) | "
        f"{_queues(res.get('queue_depth_at_end'))} | bounded |",
        f"| outputs bag finalised and readable | {res.get('outputs_readable')} "
        f"({res.get('outputs_messages', 0)} messages) | yes |",
        f"| summary.json written | {res.get('summary_written')} | yes |",
        "",
        "Goals: " + ("all met." if not missed else "**not met**: " + "; ".join(missed) + "."),
    ]
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    """``glamr soak``: run it, print the table, write the report; 1 when a goal is missed."""
    args.bag = Path(args.bag).expanduser().absolute()
    res = soak(args)
    missed = verdicts(res, args)
    body = _body(res, args, missed)
    prefix = args.report or results_dir() / "soak"
    cfg = {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items()}
    md, _ = write_report(prefix, TITLE, body, {**res, "goals_missed": missed}, config=cfg)
    print(body)
    print(f"report: {md}")
    return 1 if missed else 0
