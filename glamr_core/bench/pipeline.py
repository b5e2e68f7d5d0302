"""``glamr bench-pipeline``: stages II-IV on the synthetic suite, one table, plus speed/memory.

Accuracy (one row per method, the suite's sequences pooled as ``glamr eval-suite`` does):

- ``camera-frame + linear`` / ``camera-frame + last pose``: glamr_core.baselines (camera fixed
  at its first ground-truth pose, a calibrated mount).
- ``no trajectory predictor``: the batch pipeline with the camera-frame trajectory source
  (stage I's camera-frame root under a static level camera as stage III).
- ``6-DoF root (global)``: batch, E_reg on the global root instead of the egocentric psi.
- ``batch``: the batch pipeline (the paper's algorithm, LM solver).
- ``causal L/W/S``: the streaming pipeline (fixed-lag stage II, causal stage III, the
  sliding-window stage IV).

The last three are run with each available stage III source: ``learned`` (the trained
networks: a bidirectional net for batch, the causal net for streaming; used when their weights
exist) and ``oracle`` (the ground-truth egocentric trajectory in each person's own frame: no
world information, an upper bound on stage III, labelled as such). Stage II is linear
interpolation unless ``--infiller-weights`` is given. ms/frame = wall time of the method over
the sequence / frames, torch on one thread.

Speed / memory (``--speed``): the streaming pipeline II-IV on one core over a long input made by
concatenating a suite sequence's observations (track ids renamed per repetition, so people
leave and new ones enter): frames/s for the 1-person and the 4-person sequence, and the
process RSS sampled along a 10-minute (18000-frame) 1-person stream.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import sys
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import torch

from glamr_core import evaluation as E
from glamr_core.eval_suite import baseline_last, baseline_linear
from glamr_core.geometry import axis_angle_to_matrix, global_to_ego
from glamr_core.optimizer import CausalConfig, EnergyWeights, SolverConfig, SolveStats
from glamr_core.paths import repo_root
from glamr_core.pipeline import (
    BatchPipeline,
    PipelineConfig,
    StreamingPipeline,
    TrajectoryFrame,
    TrajectorySource,
    TrajectoryTrackStream,
)
from glamr_core.synth.bags import SequenceBag, read_sequence_bag
from glamr_core.synth.suite import (
    SUITE_VERSION,
    SUITE_VERSIONS,
    build_suite,
    default_suite_dir,
    suite_specs,
)
from glamr_core.types import BodyMotion, FrameObservations, FrameWorldPoses, PersonObservation

FloatArray = npt.NDArray[np.float64]
Method = Callable[[SequenceBag], list[FrameWorldPoses]]

DEFAULT_SEQUENCES = ("pan_1p", "walk_1p", "orbit_1p", "pan_2p", "walk_2p")
COLUMNS = (
    ("g_mpjpe", "G-MPJPE"),
    ("w_mpjpe", "W-MPJPE-100"),
    ("wa_mpjpe", "WA-MPJPE-100"),
    ("pa_mpjpe_vis", "PA-MPJPE vis"),
    ("pa_mpjpe_inv", "PA-MPJPE inv"),
    ("accel", "Accel"),
    ("rte", "RTE %"),
    ("cam_rot", "Cam rot deg"),
)


def _weights(name: str) -> Path | None:
    for d in (
        repo_root() / "glamr_core" / "weights",
        repo_root() / "build" / "train" / name.replace("_", "-").removesuffix(".pt"),
    ):
        p = d / name
        if p.exists():
            return p
    return None


class _ListStream:
    def __init__(self, ego: FloatArray) -> None:
        self.ego, self.n = ego, 0

    def step(self, motion: BodyMotion) -> list[TrajectoryFrame]:
        f = TrajectoryFrame(self.n, self.ego[self.n], np.eye(3), np.zeros(3))
        self.n += 1
        return [f]

    def flush(self) -> list[TrajectoryFrame]:
        return []


class OracleTrajectorySource:
    """Stage III stand-in for measuring stage IV alone: the ground-truth egocentric
    trajectory of each person in their own frame (start at the origin, heading 0); it carries
    no information about the world frame or the camera."""

    name = "oracle"
    lag = 0

    def __init__(self, gt: list[FrameWorldPoses]) -> None:
        self.tr: dict[str, dict[int, tuple[FloatArray, FloatArray]]] = {}
        for f in gt:
            for h in f.humans:
                self.tr.setdefault(h.track_id, {})[f.frame_index] = (
                    np.asarray(axis_angle_to_matrix(h.root_orient)),
                    h.root_position,
                )

    def _ego(self, tid: str, start: int, n: int) -> FloatArray:
        tr = self.tr[tid.split("#")[0]]
        R = np.stack([tr[t][0] for t in range(start, start + n)])
        p = np.stack([tr[t][1] for t in range(start, start + n)])
        e = np.asarray(global_to_ego(p, R))
        e[0, :2], e[0, 9:] = 0.0, (1.0, 0.0)
        return e

    def batch(self, track_id: str, start: int, motions: list[BodyMotion]) -> FloatArray:
        return self._ego(track_id, start, len(motions))

    def new_stream(self, track_id: str, start: int) -> TrajectoryTrackStream:
        last = max(self.tr[track_id.split("#")[0]])
        return _ListStream(self._ego(track_id, start, last + 1 - start))


SourceMaker = Callable[[SequenceBag], TrajectorySource] | None


def _batch(cfg: PipelineConfig, mk: SourceMaker) -> Method:
    def f(s: SequenceBag) -> list[FrameWorldPoses]:
        return BatchPipeline(cfg, trajectory_source=None if mk is None else mk(s)).run(
            s.observations
        )

    return f


def _stream(cfg: PipelineConfig, mk: SourceMaker) -> Method:
    def f(s: SequenceBag) -> list[FrameWorldPoses]:
        src = None if mk is None else mk(s)
        return StreamingPipeline(cfg, trajectory_source=src).run(s.observations)

    return f


def methods(args: argparse.Namespace) -> list[tuple[str, Callable[[SequenceBag], Any]]]:
    base = PipelineConfig(
        infiller="cvae" if args.infiller_weights else "linear",
        infiller_weights=args.infiller_weights,
    )
    causal = CausalConfig(lag=args.lag, stride=args.stride, window=args.window)
    out: list[tuple[str, Callable[[SequenceBag], Any]]] = [
        ("camera-frame + linear", baseline_linear),
        ("camera-frame + last pose", baseline_last),
        (
            "no trajectory predictor (batch)",
            lambda s: BatchPipeline(replace(base, trajectory="camera-frame")).run(s.observations),
        ),
    ]
    sources: list[
        tuple[str, Callable[[SequenceBag], TrajectorySource] | None, PipelineConfig, PipelineConfig]
    ] = []
    tb, tc = args.trajectory_weights, args.trajectory_causal_weights
    if tb and tc:
        sources.append(
            (
                "learned",
                None,
                replace(base, trajectory="learned", trajectory_weights=str(tb)),
                replace(base, trajectory="learned", trajectory_weights=str(tc)),
            )
        )
    sources.append(("oracle", lambda s: OracleTrajectorySource(s.ground_truth), base, base))
    gw = replace(base.weights, trajectory_space="global")
    tag = f"L={causal.lag} W={causal.window} S={causal.stride}"
    for name, mk, cb, cc in sources:
        out += [
            (f"6-DoF root, global (batch, {name} III)", _batch(replace(cb, weights=gw), mk)),
            (f"batch ({name} III)", _batch(cb, mk)),
            (f"causal {tag} ({name} III)", _stream(replace(cc, causal=causal), mk)),
        ]
    return out


def accuracy(args: argparse.Namespace) -> dict[str, Any]:
    suite_dir = args.suite_dir or default_suite_dir(args.suite)
    specs = [s for s in suite_specs(version=args.suite) if s.name in set(args.only)]
    build_suite(
        suite_dir, specs, force=False, log=lambda s: print(s, file=sys.stderr), version=args.suite
    )
    seqs = []
    for spec in specs:
        seq = read_sequence_bag(suite_dir / spec.name)
        if args.frames:
            seq = SequenceBag(
                seq.info,
                seq.intrinsics,
                seq.observations[: args.frames],
                seq.ground_truth[: args.frames],
            )
        seqs.append((spec.name, seq))
    rows = []
    for label, fn in methods(args):
        scores, ms, nfr = [], 0.0, 0
        for name, seq in seqs:
            t0 = time.perf_counter()
            frames = fn(seq)
            ms += (time.perf_counter() - t0) * 1e3
            nfr += len(seq.observations)
            scores.append(E.score_sequence(name, [frames], seq.ground_truth, 30.0, None))
        suite = E.aggregate_suite(scores)
        row = {
            "method": label,
            **suite.to_dict(),
            "ms_per_frame": ms / max(nfr, 1),
            "per_sequence": {s.name: s.total.to_dict() for s in scores},
        }
        rows.append(row)
        print(
            f"  {label}: G-MPJPE {row.get('g_mpjpe')} ms/frame {row['ms_per_frame']:.1f}",
            file=sys.stderr,
        )
    return {
        "sequences": [n for n, _ in seqs],
        "frames": sum(len(s.observations) for _, s in seqs),
        "rows": rows,
    }


def _rss_mb() -> float:
    with open("/proc/self/statm") as fh:
        return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20


def _looped(obs: list[FrameObservations], n: int) -> list[FrameObservations]:
    out = []
    T = len(obs)
    for i in range(n):
        f = obs[i % T]
        rep = i // T
        people = [
            PersonObservation(**{**p.__dict__, "track_id": f"{p.track_id}#{rep}"}) for p in f.people
        ]
        out.append(FrameObservations(f.stamp_ns + rep * T * 33_333_333, i, f.intrinsics, people))
    return out


def speed(args: argparse.Namespace) -> dict[str, Any]:
    suite_dir = args.suite_dir or default_suite_dir(args.suite)
    res: dict[str, Any] = {}
    causal = CausalConfig(lag=args.lag, stride=args.stride, window=args.window)
    for name, n_frames, key in (
        ("pan_4p", args.speed_frames_4p, "4 people"),
        ("pan_1p", args.memory_frames, "1 person"),
    ):
        specs = [s for s in suite_specs(version=args.suite) if s.name == name]
        build_suite(suite_dir, specs, force=False, version=args.suite)
        seq = read_sequence_bag(suite_dir / name)
        obs = _looped(seq.observations, n_frames)
        src = (
            OracleTrajectorySource(seq.ground_truth) if not args.trajectory_causal_weights else None
        )
        cfg = PipelineConfig(causal=causal)
        if args.trajectory_causal_weights:
            cfg = replace(
                cfg, trajectory="learned", trajectory_weights=str(args.trajectory_causal_weights)
            )
        p = StreamingPipeline(cfg, trajectory_source=src)
        rss, out_n = [], 0
        load0 = os.getloadavg()
        t0, c0 = time.perf_counter(), time.process_time()
        for i, f in enumerate(obs):
            out_n += len(p.step(f))
            if i % 1000 == 0:
                rss.append((i, _rss_mb(), p.stage4.state_size()))
        out_n += len(p.finish())
        dt, cpu = time.perf_counter() - t0, time.process_time() - c0
        rss.append((n_frames, _rss_mb(), p.stage4.state_size()))
        res[key] = {
            "sequence": name,
            "frames": n_frames,
            "committed": out_n,
            "frames_per_s": n_frames / dt,
            "frames_per_cpu_s": n_frames / cpu,
            "load_average_start_end": [list(load0), list(os.getloadavg())],
            "stage_seconds": p.timing_s,
            "rss_mb_by_frame": rss,
            "source": "learned" if src is None else "oracle",
        }
        print(
            f"  speed {key}: {n_frames / dt:.1f} frames/s wall, {n_frames / cpu:.1f} per CPU "
            f"second, RSS {rss[0][1]:.0f} -> "
            f"{rss[-1][1]:.0f} MB",
            file=sys.stderr,
        )
    return res


def solvers(args: argparse.Namespace) -> list[dict[str, Any]]:
    """LM vs Adam on the same problems: the batch energy of the first ``--solver-frames``
    frames of a few sequences (oracle stage III), and the causal windows of a stream."""
    suite_dir = args.suite_dir or default_suite_dir(args.suite)
    rows: list[dict[str, Any]] = []
    for name in args.solver_sequences:
        seq = read_sequence_bag(suite_dir / name)
        obs = seq.observations[: args.solver_frames]
        for label, sc in (
            ("LM (IRLS, banded)", SolverConfig()),
            ("Adam 500 its, lr 1e-3 (paper)", SolverConfig(method="adam", adam_iters=500)),
            ("Adam 500 its, lr 1e-2", SolverConfig(method="adam", adam_iters=500, adam_lr=1e-2)),
        ):
            bp = BatchPipeline(
                PipelineConfig(batch_solver=sc),
                trajectory_source=OracleTrajectorySource(seq.ground_truth),
            )
            out = bp.run(obs)
            st = bp.last_stats
            assert isinstance(st, SolveStats)
            sc_ = E.score_sequence(name, [out], seq.ground_truth[: len(obs)], 30.0, None)
            rows.append(
                {
                    "problem": f"batch {name}[:{len(obs)}]",
                    "solver": label,
                    "iterations": st.iterations,
                    "ms": st.ms,
                    "energy_init": st.energy_init,
                    "energy_final": st.energy_final,
                    "unknowns": st.num_variables,
                    "g_mpjpe": sc_.total.to_dict().get("g_mpjpe"),
                }
            )
            print(f"  solver {rows[-1]}", file=sys.stderr)
        for label, sc in (
            ("LM warm start", CausalConfig().solver),
            ("Adam 100 its warm start, lr 1e-3", SolverConfig(method="adam", adam_iters=100)),
        ):
            cc = CausalConfig(lag=args.lag, stride=args.stride, window=args.window, solver=sc)
            sp = StreamingPipeline(
                PipelineConfig(causal=cc),
                trajectory_source=OracleTrajectorySource(seq.ground_truth),
            )
            out = sp.run(obs)
            stats = sp.stage4.optimizer.stats if sp.stage4.optimizer else []
            sc_ = E.score_sequence(name, [out], seq.ground_truth[: len(obs)], 30.0, None)
            rows.append(
                {
                    "problem": f"causal windows {name}[:{len(obs)}]",
                    "solver": label,
                    "iterations": float(np.mean([x.iterations for x in stats])),
                    "ms": float(np.mean([x.ms for x in stats])),
                    "energy_init": float(np.mean([x.energy_init for x in stats])),
                    "energy_final": float(np.mean([x.energy_final for x in stats])),
                    "unknowns": float(np.mean([x.num_variables for x in stats])),
                    "g_mpjpe": sc_.total.to_dict().get("g_mpjpe"),
                }
            )
            print(f"  solver {rows[-1]}", file=sys.stderr)
    return rows


def _fmt(v: Any) -> str:
    return "-" if v is None else f"{v:.1f}"


def table(acc: dict[str, Any]) -> str:
    head = ["method", *[c[1] for c in COLUMNS], "ms/frame"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in acc["rows"]:
        cells = [r["method"], *[_fmt(r.get(k)) for k, _ in COLUMNS], _fmt(r["ms_per_frame"])]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _opt_path(s: str) -> Path | None:
    return Path(s) if s else None


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--only", nargs="+", default=list(DEFAULT_SEQUENCES), metavar="NAME")
    parser.add_argument("--frames", type=int, default=0, help="truncate sequences (0 = all)")
    parser.add_argument(
        "--suite",
        choices=SUITE_VERSIONS,
        default=SUITE_VERSION,
        help="synthetic suite version (v2: people steered by clip choice, turns visible in the "
        "body pose; see docs/optimizer.md)",
    )
    parser.add_argument("--suite-dir", type=Path, default=None)
    parser.add_argument("--lag", type=int, default=10)
    parser.add_argument("--window", type=int, default=45)
    parser.add_argument("--stride", type=int, default=5)
    parser.add_argument("--infiller-weights", default=None)
    parser.add_argument(
        "--trajectory-weights",
        type=_opt_path,
        default=_weights("trajectory.pt"),
        help="batch stage III net ('' = none; default: glamr_core/weights or build/train)",
    )
    parser.add_argument(
        "--trajectory-causal-weights", type=Path, default=_weights("traj_causal.pt")
    )
    parser.add_argument("--speed", action="store_true", help="also the speed / memory run")
    parser.add_argument("--solvers", action="store_true", help="also LM vs Adam")
    parser.add_argument("--solver-sequences", nargs="+", default=["pan_1p", "pan_2p"])
    parser.add_argument("--solver-frames", type=int, default=150)
    parser.add_argument("--no-accuracy", action="store_true")
    parser.add_argument("--speed-frames-4p", type=int, default=900)
    parser.add_argument("--memory-frames", type=int, default=18000)
    parser.add_argument(
        "--out", type=Path, default=repo_root() / "docs" / "results" / "bench_pipeline"
    )


def run(args: argparse.Namespace) -> int:
    torch.set_num_threads(1)
    report: dict[str, Any] = {
        "command": "glamr bench-pipeline " + " ".join(sys.argv[2:]),
        "suite_version": args.suite,
        "machine": platform.processor() or platform.machine(),
        "load_average_at_start": os.getloadavg(),
        "infiller": args.infiller_weights or "linear interpolation",
        "trajectory_weights": [str(args.trajectory_weights), str(args.trajectory_causal_weights)],
        "energy_weights": EnergyWeights().__dict__,
    }
    md = ["# Stages II-IV on the synthetic suite", "", f"Command: `{report['command']}`", ""]
    if not args.no_accuracy:
        acc = accuracy(args)
        report["accuracy"] = acc
        t = table(acc)
        print(t)
        md += [
            f"Suite `{args.suite}`, sequences {', '.join(acc['sequences'])} "
            f"({acc['frames']} frames), mm unless noted; load average at start "
            f"{report['load_average_at_start'][0]:.1f} on {os.cpu_count()} cores.",
            "",
            t,
            "",
        ]
    if args.solvers:
        sv = solvers(args)
        report["solvers"] = sv
        md += [
            "## Solvers: Levenberg-Marquardt vs Adam (same energy, one thread)",
            "",
            "| problem | solver | iterations | ms | energy init | energy final | unknowns "
            "| G-MPJPE |",
            "|---|---|---|---|---|---|---|---|",
        ]
        for r in sv:
            md.append(
                f"| {r['problem']} | {r['solver']} | {r['iterations']:.1f} | "
                f"{r['ms']:.0f} | {r['energy_init']:.4g} | {r['energy_final']:.4g} | "
                f"{r['unknowns']:.0f} | {_fmt(r['g_mpjpe'])} |"
            )
        md.append("")
    if args.speed:
        sp = speed(args)
        report["speed"] = sp
        md += [
            "## Streaming speed and memory (one thread)",
            "",
            "frames/s on one core = frames / CPU seconds of this process (on the shared machine "
            "the wall-clock rate also counts the time spent waiting for a core: both shown, with "
            "the load average at the start and end of each run).",
            "",
        ]
        for k, v in sp.items():
            la = v["load_average_start_end"]
            md.append(
                f"- {k} ({v['sequence']} looped, {v['frames']} frames, {v['source']} "
                f"stage III): {v['frames_per_cpu_s']:.1f} frames per CPU second, "
                f"{v['frames_per_s']:.1f} frames/s wall (load {la[0][0]:.1f} -> "
                f"{la[1][0]:.1f}); RSS "
                f"{v['rss_mb_by_frame'][0][1]:.0f} MB at frame 0 -> "
                f"{v['rss_mb_by_frame'][-1][1]:.0f} MB at frame "
                f"{v['rss_mb_by_frame'][-1][0]}; stage seconds "
                + ", ".join(f"{a} {b:.1f}" for a, b in v["stage_seconds"].items())
            )
    report["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.with_suffix(".json").write_text(json.dumps(report, indent=1, default=str))
    args.out.with_suffix(".md").write_text("\n".join(md) + "\n")
    print(f"wrote {args.out}.md / .json", file=sys.stderr)
    return 0


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="glamr bench-pipeline", description=__doc__)
    add_arguments(p)
    return run(p.parse_args(argv))


if __name__ == "__main__":
    raise SystemExit(main())
