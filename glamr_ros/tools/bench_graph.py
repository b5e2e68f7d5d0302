"""``glamr bench-graph``: the whole graph on a bag, multi-process vs composed.

For each mode (``processes``: one process per node; ``composed``: every node in one process,
multi-threaded executor) the bag goes through ``glamr run`` twice:

- **throughput** (player rate 0, lockstep): committed frames per second of wall time from the
  first frame played to the optimizer's end of stream, and that as a factor of real time
  (bag duration / processing time; >= 1 keeps up with the camera);
- **latency** (player rate 1.0, real time): per frame, the arrival of the committed
  /humans/global_poses at an observer minus the arrival of the same-stamped input frame, minus
  the configured lag (stages II + III + IV lags in frames / the bag's frame rate): the cost the
  graph adds on top of the fixed-lag design. Median, 95th percentile, max.

Prints a table and writes docs/results/bench_graph.{md,json} (or ``--out``).
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from glamr_core.bench.report import write_report
from glamr_core.config import GlamrConfig
from glamr_core.paths import repo_root
from glamr_ros.graph import params
from glamr_ros.tools import run_offline

TITLE = "The GLAMR graph end to end: throughput and latency, multi-process vs composed"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``glamr bench-graph``."""
    parser.add_argument("--bag", type=Path, default=repo_root() / "bags" / "demo")
    parser.add_argument("--modes", nargs="+", default=["processes", "composed"],
                        choices=["processes", "composed"])  # fmt: skip
    parser.add_argument("--skip-latency", action="store_true", help="throughput runs only")
    parser.add_argument("--out", type=Path, default=repo_root() / "docs" / "results")


def _lag_frames(info: run_offline.BagInfo) -> int:
    from glamr_core.stages import TrajectoryStage

    cfg = GlamrConfig()
    traj = TrajectoryStage(cfg.traj_pred)
    ratio = 1
    if traj.predictor is not None and len(info.stamps) > 1:
        dt = (info.stamps[1] - info.stamps[0]) / 1e9
        ratio = max(1, round(30.0 * dt))
    return params.total_lag_frames(cfg, -(-traj.lag // ratio))


def _one(bag: Path, composed: bool, rate: float, latency: bool) -> dict[str, Any]:
    with tempfile.TemporaryDirectory(prefix="bench_graph_") as d:
        parser = argparse.ArgumentParser()
        run_offline.add_arguments(parser)
        argv = [str(bag), "--out", str(Path(d) / "run"), "--quiet", "--no-video",
                "--param", f"bag_player.rate:={rate}"]  # fmt: skip
        if composed:
            argv.append("--composed")
        args = parser.parse_args(argv)
        args.latency = latency
        info = run_offline.BagInfo(bag)
        t0 = time.monotonic()
        timings = run_offline.run_graph(info, Path(d) / "run", args)
        from glamr_core.synth.bags import read_result_bag

        frames = read_result_bag(Path(d) / "run" / "outputs")
        timings["wall_s"] = time.monotonic() - t0
        timings["frames_out"] = len(frames)
        timings["frames_in"] = info.frames
        timings["bag_duration_s"] = info.duration_s
        return timings


def run(args: argparse.Namespace) -> int:
    """Run the benchmark, print the table, write bench_graph.{md,json}."""
    info = run_offline.BagInfo(args.bag)
    fps = (len(info.stamps) - 1) / max((info.stamps[-1] - info.stamps[0]) / 1e9, 1e-9)
    lag = _lag_frames(info)
    rows = []
    for mode in args.modes:
        composed = mode == "composed"
        t = _one(args.bag, composed, 0.0, False)
        row: dict[str, Any] = {
            "mode": mode, "frames_in": t["frames_in"], "frames_out": t["frames_out"],
            "processing_s": t["processing_s"], "startup_s": t["startup_s"],
            "throughput_fps": t["frames_out"] / t["processing_s"],
            "real_time_factor": t["bag_duration_s"] / t["processing_s"],
        }  # fmt: skip
        if not args.skip_latency:
            lt = _one(args.bag, composed, 1.0, True)
            lat = np.asarray(lt.get("latency_s", []), dtype=np.float64) - lag / fps
            row.update({
                "latency_frames": int(lat.size),
                "latency_ms_median": float(np.median(lat) * 1e3) if lat.size else None,
                "latency_ms_p95": float(np.percentile(lat, 95) * 1e3) if lat.size else None,
                "latency_ms_max": float(lat.max() * 1e3) if lat.size else None,
                "latency_run_real_time_factor": lt["bag_duration_s"] / lt["processing_s"],
            })  # fmt: skip
        rows.append(row)
        print(json.dumps(row), flush=True)
    command = "glamr bench-graph " + " ".join(
        [f"--bag {args.bag}", "--modes " + " ".join(args.modes)]
        + (["--skip-latency"] if args.skip_latency else [])
    )
    result = {
        "bag": str(args.bag), "bag_fps": fps, "bag_frames": info.frames,
        "configured_lag_frames": lag, "configured_lag_s": lag / fps,
        "load_average_1_5_15": [round(x, 2) for x in os.getloadavg()],
        "rows": rows,
    }  # fmt: skip
    md = _markdown(result)
    print(md)
    write_report(args.out / "bench_graph", TITLE, md, result, command=command, config=args)
    return 0


def _f(v: Any, fmt: str) -> str:
    return "-" if v is None else format(v, fmt)


def _markdown(r: dict[str, Any]) -> str:
    lines = [
        f"Bag: {r['bag']} ({r['bag_frames']} frames at {r['bag_fps']:.1f} fps); configured lag "
        f"{r['configured_lag_frames']} frames = {r['configured_lag_s']:.2f} s.  ",
        f"Load average at the end {r['load_average_1_5_15']} (the machine is shared with other "
        "jobs).",
        "",
        "Throughput: player rate 0 in lockstep (as fast as the graph goes). Latency: player at "
        "real time, committed output arrival minus input arrival minus the configured lag.",
        "",
        "| mode | frames in / out | throughput fps | x real time | latency median ms | "
        "p95 ms | max ms | start-up s |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for x in r["rows"]:
        lines.append(
            f"| {x['mode']} | {x['frames_in']} / {x['frames_out']} | "
            f"{x['throughput_fps']:.2f} | {x['real_time_factor']:.2f} | "
            f"{_f(x.get('latency_ms_median'), '.0f')} | {_f(x.get('latency_ms_p95'), '.0f')} | "
            f"{_f(x.get('latency_ms_max'), '.0f')} | {x['startup_s']:.1f} |"
        )
    return "\n".join(lines) + "\n"
