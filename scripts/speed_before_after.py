#!/usr/bin/env python3
"""Streaming stages II-IV before/after a change, in one run, on the product path: CPU ms per
frame per stage of the node configuration on the code of a base commit and on the working tree.

    .venv/bin/python scripts/speed_before_after.py --base COMMIT [--frames 300]
        [--obs-bag build/demo_run/outputs] [--graph BAG ...] [--out docs/results/speed_before_after]

Both sides run ``StreamingChain`` with the node graph's default configuration (``GlamrConfig()``
here; ``ChainConfig()`` on trees older than the unified configuration, which the nodes also
ran by default), torch on one thread, on the first ``--frames`` frames of every sequence of the
synthetic suite and on a recorded observation stream (``--obs-bag``, e.g. the outputs bag of
``glamr run bags/demo``). The base commit's ``glamr_core`` is exported with ``git archive`` into
build/speed_base/<commit> and run from there; base and new alternate per input. Each stage's
``step`` / ``flush`` is timed from outside with the process's CPU time, BLAS worker threads
included (session 25: the thread's alone missed them; the same wrapper on both
sides), so waiting for a core is not counted. The committed outputs of both are compared.

``--graph BAG ...``: also the node graph (``glamr run``, separate processes, lockstep) of both
trees on each bag, alternately: once as fast as it goes (``bag_player.rate`` 0: processing
time, real-time factor, CPU seconds of all the graph's processes, each stage node's CPU
accounting where the tree has it) and once played in real time (rate 1: latency from a frame's
arrival at the graph to its committed output, median / p95, less the configured lag as in
``glamr bench-graph``). The base tree's ``glamr_ros`` is exported with its ``glamr_core``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
CHILD = r"""
import json, sys, time
import numpy as np, torch
torch.set_num_threads(1)
import os, glamr_core
if os.path.exists(os.path.join(os.path.dirname(glamr_core.__file__), "config.py")):
    from glamr_core.config import GlamrConfig as Cfg
else:  # a tree from before the unified configuration
    from glamr_core.stages import ChainConfig as Cfg
from glamr_core.stages import StreamingChain
src, what, n, out = sys.argv[1], sys.argv[2], int(sys.argv[3]), sys.argv[4]
if what == "bag":
    from glamr_core import bagio, msgconv
    with bagio.BagReader(src) as r:
        obs = [msgconv.msg_to_observations(r.deserialize(m))
               for m in r.messages(["/glamr/observations"])]
else:
    from glamr_core.synth.bags import read_sequence_bag
    obs = read_sequence_bag(src).observations
if n:
    obs = obs[:n]
chain = StreamingChain(Cfg())
cpu = {"stage2": 0.0, "stage3": 0.0, "stage4": 0.0}
def timed(stage, name):
    for meth in ("step", "flush"):
        f = getattr(stage, meth)
        def w(*a, f=f):
            c0 = time.process_time()
            try:
                return f(*a)
            finally:
                cpu[name] += time.process_time() - c0
        setattr(stage, meth, w)
timed(chain.stage2, "stage2"); timed(chain.stage3, "stage3"); timed(chain.stage4, "stage4")
c0 = time.process_time()
res = chain.run(obs)
total = time.process_time() - c0
np.savez(out, cams=np.stack([f.T_world_cam for f in res]),
         joints=np.concatenate([h.joints.ravel() for f in res for h in f.humans] or [np.zeros(0)]))
k = len(obs)
print(json.dumps({"frames": k, "people": sum(len(f.people) for f in obs) / max(k, 1),
                  "ms": {**{s: v * 1e3 / k for s, v in cpu.items()}, "total": total * 1e3 / k}}))
"""

CHILD_GRAPH = r"""
import argparse, json, os, resource, sys, time
from pathlib import Path
import numpy as np
from glamr_ros.tools import run_offline
bag, out, rate, dump = sys.argv[1], Path(sys.argv[2]), float(sys.argv[3]), sys.argv[4]
parser = argparse.ArgumentParser()
run_offline.add_arguments(parser)
args = parser.parse_args([bag, "--out", str(out), "--quiet", "--no-video",
                          "--param", f"bag_player.rate:={rate}"])
args.latency = rate > 0
info = run_offline.BagInfo(Path(bag))
load0 = os.getloadavg()
t0 = time.monotonic()
timings = run_offline.run_graph(info, out, args)
wall = time.monotonic() - t0
ru = resource.getrusage(resource.RUSAGE_CHILDREN)
from glamr_core.synth.bags import read_result_bag
frames = [f for f in read_result_bag(out / "outputs") if f.committed]
np.savez(dump, cams=np.stack([f.T_world_cam for f in frames]),
         joints=np.concatenate([h.joints.ravel() for f in frames for h in f.humans]
                               or [np.zeros(0)]))
res = {"frames_in": info.frames, "frames_out": len(frames), "duration_s": info.duration_s,
       "processing_s": timings["processing_s"], "startup_s": timings.get("startup_s"),
       "wall_s": wall, "graph_cpu_s": ru.ru_utime + ru.ru_stime,
       "load_start": load0, "load_end": os.getloadavg(),
       "stages": {n: {k[6:]: float(v) for k, v in d.items() if k.startswith("cpu_s_")}
                  for n, d in timings.get("stages", {}).items()}}
res["real_time_factor"] = info.duration_s / res["processing_s"]
lat = np.asarray(timings.get("latency_s", []), dtype=np.float64)
if lat.size:
    try:
        from glamr_ros.tools.bench_graph import _lag_frames
        fps = (len(info.stamps) - 1) / max((info.stamps[-1] - info.stamps[0]) / 1e9, 1e-9)
        lag_s = _lag_frames(info) / fps
    except Exception:
        lag_s = 0.0
    res.update({"latency_frames": int(lat.size), "lag_s": lag_s,
                "latency_ms_median": float(np.median(lat) * 1e3),
                "latency_ms_p95": float(np.percentile(lat, 95) * 1e3),
                "latency_beyond_lag_ms_median": float(np.median(lat - lag_s) * 1e3),
                "latency_beyond_lag_ms_p95": float(np.percentile(lat - lag_s, 95) * 1e3)})
print(json.dumps(res))
"""


def graph_rows(a: argparse.Namespace, trees: list[tuple[str, Path]], tmp: Path,
               done: Any) -> list[dict[str, Any]]:  # fmt: skip
    """``--graph``: each bag through both trees' node graphs (see the module docstring)."""
    import shutil

    import numpy as np

    rows: list[dict[str, Any]] = []
    for bag in a.graph:
        row: dict[str, Any] = {"bag": str(bag)}
        for rate in (0.0, 1.0) if a.latency != "none" else (0.0,):
            for label, tree in trees:
                skip_base = a.graph_trees == "new" or (rate > 0 and a.latency == "new")
                if label == "base" and skip_base:
                    continue
                out = tmp / f"graph_{label}"
                shutil.rmtree(out, ignore_errors=True)
                env = dict(os.environ, PYTHONPATH=str(tree))
                p = subprocess.run([sys.executable, "-c", CHILD_GRAPH, str(bag.resolve()),
                                    str(out), str(rate), str(tmp / f"graph_{label}.npz")],
                                   env=env, cwd=tree, capture_output=True, text=True)  # fmt: skip
                if p.returncode:  # reported in the table, the other runs go on
                    print(p.stdout[-3000:], p.stderr[-3000:], file=sys.stderr)
                    res = {"error": f"exit {p.returncode}: {p.stderr.strip()[-300:]}"}
                else:
                    res = json.loads(p.stdout.strip().splitlines()[-1])
                row.setdefault(label, {})["rate_0" if rate == 0 else "rate_1"] = res
                print(f"graph {bag} {label} rate {rate}: {json.dumps(res)[:400]}",
                      file=sys.stderr)  # fmt: skip
            if rate == 0 and all("error" not in row.get(k, {}).get("rate_0", {"error": 1})
                                 for k in ("base", "new")):  # fmt: skip
                b, n = np.load(tmp / "graph_base.npz"), np.load(tmp / "graph_new.npz")
                same = (b["cams"].shape == n["cams"].shape
                        and b["joints"].shape == n["joints"].shape)  # fmt: skip
                row["max_diff_m"] = (float(max(np.abs(b["cams"] - n["cams"]).max(),
                                               np.abs(b["joints"] - n["joints"]).max(initial=0)))
                                     if same else None)  # fmt: skip
            done([*rows, row])
        rows.append(row)
    return rows


def graph_table(rows: list[dict[str, Any]]) -> str:
    """The graph rows as Markdown."""
    def f(v: Any, d: int = 2) -> str:
        return "-" if v is None else f"{v:.{d}f}"

    lines = ["| bag | tree | frames in / out | duration s | processing s | real-time factor | "
             "graph CPU s (all processes) | latency ms median / p95 (real-time play) | "
             "beyond the lag ms median / p95 | load average at start |",
             "|---|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for r in rows:
        for label in ("base", "new"):
            if label not in r:
                continue
            t, lt = r[label].get("rate_0", {}), r[label].get("rate_1", {})
            lines.append(
                f"| {r['bag']} | {label} | {t.get('frames_in')} / {t.get('frames_out')} | "
                f"{f(t.get('duration_s'), 1)} | {f(t.get('processing_s'), 1)} | "
                f"{f(t.get('real_time_factor'))} | {f(t.get('graph_cpu_s'), 1)} | "
                f"{f(lt.get('latency_ms_median'), 0)} / {f(lt.get('latency_ms_p95'), 0)} | "
                f"{f(lt.get('latency_beyond_lag_ms_median'), 0)} / "
                f"{f(lt.get('latency_beyond_lag_ms_p95'), 0)} | "
                f"{f((t.get('load_start') or [None])[0], 1)} |"
            )
    lines.append("")
    lines.append("Committed outputs of the graph, base vs new (max abs diff, m): "
                 + ", ".join(f"{r['bag']}: {r.get('max_diff_m')}" for r in rows))
    stage_lines = ["", "Stage nodes' own CPU accounting (new tree, rate 0; s over the run: "
                   "worker total = convert + process + publish + ack; other threads = "
                   "executor and DDS):", "",
                   "| bag | node | worker total | convert | process | publish | other threads "
                   "| process CPU |", "|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for r in rows:
        for node, c in r.get("new", {}).get("rate_0", {}).get("stages", {}).items():
            if not c:
                continue
            stage_lines.append(
                f"| {r['bag']} | {node} | {f(c.get('total'))} | {f(c.get('convert'))} | "
                f"{f(c.get('process'))} | {f(c.get('publish'))} | "
                f"{f(c.get('other_threads'))} | {f(c.get('process_cpu'))} |"
            )
    return "\n".join(lines + stage_lines)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--base", required=True, help="commit to compare against")
    ap.add_argument("--new", default=None,
                    help="commit to measure (default: the working tree; a commit is exported "
                    "like the base, so edits made while it runs do not leak in)")
    ap.add_argument("--frames", type=int, default=300, help="first N frames per input (0 = all)")
    ap.add_argument("--sequences", nargs="*", default=None, help="suite sequences (default all)")
    ap.add_argument("--obs-bag", type=Path, default=None, help="also this recorded stream")
    ap.add_argument("--graph", type=Path, nargs="*", default=[], metavar="BAG",
                    help="also run both trees' node graphs on these bags (glamr run)")
    ap.add_argument("--latency", choices=("both", "new", "none"), default="both",
                    help="--graph: which trees also get the real-time (latency) run; a base "
                    "that is far below real time takes as long at rate 1 as at rate 0")
    ap.add_argument("--graph-first", action="store_true", help="run the graph bags first")
    ap.add_argument("--graph-trees", choices=("both", "new"), default="both",
                    help="--graph: run both trees or only the new one")
    ap.add_argument("--no-chain", action="store_true",
                    help="only the graph runs (no StreamingChain inputs)")
    ap.add_argument("--out", type=Path, default=None, help="write OUT.md / OUT.json")
    a = ap.parse_args()
    def export(commit: str) -> tuple[str, Path]:
        sha = subprocess.check_output(["git", "rev-parse", "--short", commit], cwd=ROOT,
                                      text=True).strip()  # fmt: skip
        tree = ROOT / "build" / "speed_base" / sha
        if not (tree / "glamr_core").is_dir() or not (tree / "glamr_ros").is_dir():
            tree.mkdir(parents=True, exist_ok=True)
            arc = subprocess.run(["git", "archive", sha, "glamr_core", "glamr_ros"], cwd=ROOT,
                                 check=True, capture_output=True).stdout  # fmt: skip
            subprocess.run(["tar", "-x", "-C", str(tree)], input=arc, check=True)
        cache = tree / "data_cache"  # model files (BlazePose) are not in git: share this tree's
        if not cache.exists() and (ROOT / "data_cache").is_dir():
            cache.symlink_to(ROOT / "data_cache", target_is_directory=True)
        return sha, tree

    sha, base = export(a.base)
    new_sha, new_tree = export(a.new) if a.new else ("working tree", ROOT)
    sys.path.insert(0, str(ROOT))
    from glamr_core.synth.suite import default_suite_dir, suite_specs

    suite = default_suite_dir()
    names = a.sequences or [s.name for s in suite_specs()]
    inputs = [(n, str(suite / n), "seq") for n in names]
    if a.obs_bag:
        inputs.append((f"recorded {a.obs_bag}", str(a.obs_bag.resolve()), "bag"))
    tmp = ROOT / "build" / "speed_base" / ("out_" + a.out.name if a.out else "out")  # per report
    tmp.mkdir(parents=True, exist_ok=True)
    rows: list[dict[str, Any]] = []
    graph: list[dict[str, Any]] = []
    import numpy as np

    def graph_done(g: list[dict[str, Any]]) -> None:
        graph[:] = g
        report(a, rows, graph, sha, new_sha)

    trees = [("base", base), ("new", new_tree)]
    if a.graph and a.graph_first:
        graph_rows(a, trees, tmp, graph_done)
    for name, src, what in [] if a.no_chain else inputs:
        row: dict[str, object] = {"input": name}
        for label, tree in (("base", base), ("new", new_tree)):
            env = dict(os.environ, PYTHONPATH=str(tree))
            dump = tmp / f"{label}.npz"
            load = os.getloadavg()[0]
            p = subprocess.run([sys.executable, "-c", CHILD, src, what, str(a.frames), str(dump)],
                               env=env, cwd=tree, capture_output=True, text=True)  # fmt: skip
            if p.returncode:
                print(p.stderr, file=sys.stderr)
                raise SystemExit(f"{label} failed on {name}")
            row[label] = {**json.loads(p.stdout.strip().splitlines()[-1]), "load": load}
        b, n = np.load(tmp / "base.npz"), np.load(tmp / "new.npz")
        same = b["cams"].shape == n["cams"].shape and b["joints"].shape == n["joints"].shape
        row["max_diff_m"] = (float(max(np.abs(b["cams"] - n["cams"]).max(),
                                       np.abs(b["joints"] - n["joints"]).max(initial=0.0)))
                             if same else None)  # fmt: skip
        rows.append(row)
        bt, nt = row["base"]["ms"]["total"], row["new"]["ms"]["total"]  # type: ignore[index]
        print(f"{name}: base {bt:.1f} new {nt:.1f} CPU ms/frame (x{nt / bt:.2f}), "
              f"outputs differ by {row['max_diff_m']}", file=sys.stderr)  # fmt: skip
        report(a, rows, graph, sha, new_sha)  # after every input: a stop keeps what was measured
    if a.graph and not a.graph_first:
        graph_rows(a, trees, tmp, graph_done)
    return 0


def report(a: argparse.Namespace, rows: list[dict[str, Any]], graph: list[dict[str, Any]],
           sha: str, new_sha: str) -> None:  # fmt: skip
    """Print and (with --out) write the tables of what was measured so far."""
    head = ("| input | frames | people/frame | base II / III / IV | new II / III / IV | "
            "base total | new total | new / base | outputs max diff (m) |")
    lines = [head, "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        b_, n_ = r["base"], r["new"]  # type: ignore[assignment]
        bm, nm = b_["ms"], n_["ms"]  # type: ignore[index]
        lines.append(
            f"| {r['input']} | {n_['frames']} | {n_['people']:.1f} | "  # type: ignore[index]
            f"{bm['stage2']:.2f} / {bm['stage3']:.2f} / {bm['stage4']:.2f} | "
            f"{nm['stage2']:.2f} / {nm['stage3']:.2f} / {nm['stage4']:.2f} | {bm['total']:.2f} | "
            f"{nm['total']:.2f} | {nm['total'] / bm['total']:.2f} | {r['max_diff_m']} |"
        )
    tot_b = sum(r["base"]["ms"]["total"] * r["base"]["frames"] for r in rows)  # type: ignore[index]
    tot_n = sum(r["new"]["ms"]["total"] * r["new"]["frames"] for r in rows)  # type: ignore[index]
    table = "\n".join(lines)
    ratio = f"{tot_n / tot_b:.3f}" if tot_b else "-"
    print(table)
    print(f"all inputs: new / base CPU = {ratio}")
    md = []
    if graph:
        gt = graph_table(graph)
        print(gt)
        md += ["## The node graph (`glamr run`, processes, lockstep), base vs new", "", gt, ""]
    md += ["## Streaming stages II-IV (StreamingChain, node configuration)", "",
           "CPU ms per input frame (process CPU time of each stage's step/flush, BLAS worker "
           "threads included, one torch "
           f"thread), the first {a.frames or 'all'} frames of each input; base {sha}, new "
           f"{new_sha}, alternating per input (load average per run in the .json).", "",
           table, "", f"All inputs together: new / base CPU = {ratio}.", ""]  # fmt: skip
    if a.out:
        from glamr_core.bench.report import write_report

        cmd = "scripts/speed_before_after.py " + " ".join(sys.argv[1:])
        write_report(a.out, "Speed before / after: base commit vs working tree",
                     "\n".join(md), {"base": sha, "new": new_sha, "rows": rows,
                                     "graph": graph},
                     command=cmd, config={"GlamrConfig": "node defaults (both trees)"})


if __name__ == "__main__":
    raise SystemExit(main())
