"""``glamr bench-stream``: cost of the streaming stages II and III per person per frame, 1 core.

One person's stream over ``--frames`` frames of a test-split motion (clips concatenated), with
occlusion gaps covering about ``--occluded`` of the frames (gap lengths uniform in 10..60
frames), torch on one thread. Reported: the amortised cost (total time / frames) in wall-clock
time and in CPU time of this process (on a shared machine the CPU time is the cost on one core;
the wall time includes waiting for the core), the median and the 99th percentile of single
``step()`` calls, and for the infiller the number of network runs. The trajectory stream is
timed on its own (input joints precomputed), together with the zero-root forward kinematics
that makes its input from the body pose, and for 4 people stepped as one batch
(glamr_core.trajectory.step_streams, as stage III does; cost per person-frame).
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import torch

from glamr_core.bench.report import write_report
from glamr_core.body_model import BodyModel
from glamr_core.corpus import load_split
from glamr_core.infiller import CvaeInfiller, LinearInterpolationInfiller
from glamr_core.paths import repo_root
from glamr_core.trajectory import TrajectoryPredictor, step_streams, trajectory_input_from_pose

WEIGHTS = repo_root() / "glamr_core" / "weights"

TITLE = "Streaming cost per person per frame (stages II and III, one core)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``glamr bench-stream``."""
    parser.add_argument("--frames", type=int, default=3000, help="frames per stream")
    parser.add_argument("--occluded", type=float, default=0.2, help="fraction in gaps")
    parser.add_argument("--lag", type=int, default=10, help="infiller lag (frames)")
    parser.add_argument("--weights-dir", type=Path, default=WEIGHTS, help="folder of the .pt")
    parser.add_argument("--out", type=Path, default=repo_root() / "docs" / "results",
                        help="folder for bench_stream.md / .json")  # fmt: skip


def _visibility(T: int, frac: float, rng: np.random.Generator) -> npt.NDArray[np.bool_]:
    vis = np.ones(T, dtype=bool)
    t = 30
    while t < T:
        g = int(rng.integers(10, 61))
        vis[t : t + g] = False
        mean_gap = 35.0
        t += g + max(10, int(rng.exponential(mean_gap * (1 - frac) / max(frac, 1e-3))))
    return vis


def _time(fn: Any, n: int, per_call: int = 1) -> dict[str, float]:
    """Amortised wall and CPU ms, median and p99 wall ms of n calls fn(i), each divided by
    ``per_call`` (people per call)."""
    per = np.empty(n)
    t_all, c_all = time.perf_counter(), time.process_time()
    for i in range(n):
        t = time.perf_counter()
        fn(i)
        per[i] = time.perf_counter() - t
    total, cpu = time.perf_counter() - t_all, time.process_time() - c_all
    k = 1e3 / per_call
    return {
        "amortised_ms": total / n * k,
        "amortised_cpu_ms": cpu / n * k,
        "median_ms": float(np.median(per)) * k,
        "p99_ms": float(np.percentile(per, 99)) * k,
    }


def run(args: argparse.Namespace) -> int:
    """Run the micro-benchmark, print the table, write docs/results/bench_stream.{md,json}."""
    torch.set_num_threads(1)
    load0 = os.getloadavg()
    ds = load_split("test")
    T = min(args.frames, ds.num_frames)
    pose = ds.body_pose[:T].astype(np.float64)
    betas = np.zeros(10)
    vis = _visibility(T, args.occluded, np.random.default_rng(0))
    rows: list[dict[str, Any]] = []

    cvae = CvaeInfiller.from_file(args.weights_dir / "infiller.pt")
    lerp = LinearInterpolationInfiller()
    for name, stream in (
        ("infiller CVAE", cvae.new_stream(args.lag, None)),
        ("infiller linear interpolation", lerp.new_stream(args.lag, None)),
    ):
        tm = _time(lambda i, s=stream: s.step(pose[i], betas, bool(vis[i])), T)
        row: dict[str, Any] = {"stream": name, "lag": args.lag, "frames": T, **tm}
        runs = getattr(stream.planner, "runs", None)
        if runs is not None:
            row["network_runs"] = runs
        rows.append(row)

    bm = BodyModel.default()
    traj = TrajectoryPredictor.from_file(args.weights_dir / "traj_causal.pt")
    joints = trajectory_input_from_pose(bm, pose)
    lag = traj.net.cfg.delay
    s1 = traj.new_stream(None)
    tm = _time(lambda i: s1.step(joints[i]), T)
    rows.append({"stream": "trajectory causal LSTM (input joints given)", "lag": lag,
                 "frames": T, **tm})  # fmt: skip
    s2 = traj.new_stream(None)
    tm = _time(lambda i: s2.step(trajectory_input_from_pose(bm, pose[i : i + 1])[0]), T)
    rows.append({"stream": "trajectory causal LSTM + zero-root FK", "lag": lag, "frames": T,
                 **tm})  # fmt: skip
    s4 = [traj.new_stream(None) for _ in range(4)]
    off = [0, T // 4, T // 2, 3 * T // 4]  # four different motions
    tm = _time(lambda i: step_streams(s4, [joints[(i + o) % T] for o in off]), T, per_call=4)
    rows.append({"stream": "trajectory causal LSTM, 4 people as one batch (per person)",
                 "lag": lag, "frames": T, **tm})  # fmt: skip
    load = os.getloadavg()  # 1 / 5 / 15-minute averages at the end of the run
    command = (
        f"glamr bench-stream --frames {args.frames} --occluded {args.occluded} --lag {args.lag}"
    )
    result = {
        "torch_threads": 1,
        "load_average_1_5_15": [round(x, 2) for x in load],
        "load_average_at_start": [round(x, 2) for x in load0],
        "occluded_fraction": float((~vis).mean()),
        "rows": rows,
    }
    md = _markdown(result)
    print(md)
    write_report(args.out / "bench_stream", TITLE, md, result, command=command, config=args)
    return 0


def _markdown(r: dict[str, Any]) -> str:
    lines = [
        f"Torch threads {r['torch_threads']}; load average (1/5/15 min) at the start "
        f"{r.get('load_average_at_start', '-')}, at the end {r['load_average_1_5_15']} (other "
        "jobs share the 2 cores: the wall times include waiting for a core, the CPU times are "
        "this process's own; both are upper bounds).  ",
        f"One person, {r['rows'][0]['frames']} frames of test-split motion, "
        f"{100 * r['occluded_fraction']:.0f} % of the frames in occlusion gaps of 10-60 frames.",
        "",
        "| stream | lag | amortised CPU ms/frame | amortised wall ms/frame | median step ms "
        "| p99 step ms | network runs |",
        "|---|---|---|---|---|---|---|",
    ]
    for x in r["rows"]:
        cpu = x.get("amortised_cpu_ms")
        lines.append(
            f"| {x['stream']} | {x['lag']} | {'-' if cpu is None else f'{cpu:.3f}'} | "
            f"{x['amortised_ms']:.3f} | {x['median_ms']:.3f} | "
            f"{x['p99_ms']:.3f} | {x.get('network_runs', '-')} |"
        )
    return "\n".join(lines) + "\n"
