"""``glamr bench-pipeline``: stages II-IV, measured on the code the nodes run, with the nodes'
configuration.

Every method runs ``glamr_core.config.GlamrConfig()`` (the node graph's defaults) with the
``--param NODE.PATH:=VALUE`` overrides given, through the same two algorithms the product has:
:class:`glamr_core.stages.StreamingChain` (what the node graph does, minus DDS) and
:func:`glamr_core.stages.run_batch` (what ``glamr run --batch`` does). The configuration run is
printed and written to the report.

Accuracy (one row per method, the suite's sequences pooled as ``glamr eval-suite`` does):

- ``camera-frame + linear`` / ``camera-frame + last pose``: glamr_core.baselines (camera fixed
  at its first ground-truth pose, a calibrated mount).
- ``no trajectory predictor (batch)``: batch with ``traj_pred.method:=camera_frame``.
- ``6-DoF root, global (batch)``: batch with ``optimizer.weights.trajectory_space:=global``.
- ``batch``: the batch reference. ``causal``: the streaming chain.
- with ``--oracle``, the last three again with the ground-truth egocentric trajectory as stage
  III (in each person's own frame: no world information; an upper bound on stage III).

With ``--tf`` (a robot's TF, glamr_core.odometry: the true camera as odom -> base_link with
the drift of ``--tf-scale-error`` / ``--tf-yaw-drift``, what ``glamr make-synth --tf`` writes,
made here from each sequence's ground-truth camera): ``batch + TF`` / ``causal + TF`` and the
same with an exact TF (no drift); the camera from TF is AbsolutePose evidence (the optimizer
node's default trust), the outputs are in odom (the true world at frame 0), and the committed
camera's centre / rotation errors against the truth (no alignment) are reported too.

Speed (``--speed``): the streaming chain, node configuration, one torch thread, CPU time per
stage per frame (the process's CPU time, a BLAS library's worker threads included; waiting
for a core is not counted), on every sequence of
the suite (its first ``--speed-frames`` frames) and, with ``--obs-bag``, on a recorded
observation stream (``glamr run bags/demo --out D`` records stage I's output in D/outputs).
``--graph BAG`` also runs ``glamr run`` on an observation bag and reports its real-time factor.
"""

from __future__ import annotations

import argparse
import json
import os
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

from glamr_core import config as cfgmod
from glamr_core import evaluation as E
from glamr_core.bench.report import write_report
from glamr_core.config import GlamrConfig
from glamr_core.eval_suite import baseline_last, baseline_linear
from glamr_core.geometry import axis_angle_to_matrix, global_to_ego
from glamr_core.odometry import (
    OdometryDrift,
    add_tf_arguments,
    robot_tf,
    tf_drift,
    tf_sigmas,
)
from glamr_core.optimizer.evidence import AbsolutePose
from glamr_core.paths import repo_root
from glamr_core.stages import StreamingChain, TrajectoryTrackStream, run_batch
from glamr_core.synth.bags import SequenceBag, read_sequence_bag
from glamr_core.synth.noise import forward_axis, reflect_in_depth
from glamr_core.synth.suite import (
    SUITE_VERSION,
    SUITE_VERSIONS,
    build_suite,
    default_suite_dir,
    suite_specs,
)
from glamr_core.trajectory import CommittedTrajectory
from glamr_core.types import (
    BodyMotion,
    CameraDelta,
    FrameObservations,
    FrameWorldPoses,
    split_origin,
)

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


class _ListStream:
    def __init__(self, ego: FloatArray) -> None:
        self.ego, self.n = ego, 0

    def step(self, motion: BodyMotion) -> list[CommittedTrajectory]:
        f = CommittedTrajectory(self.n, self.ego[self.n], np.zeros(3), np.eye(3))
        self.n += 1
        return [f]

    def flush(self) -> list[CommittedTrajectory]:
        return []


class OracleTrajectorySource:
    """Stage III stand-in for measuring stage IV alone: the ground-truth egocentric
    trajectory of each person in their own frame (start at the origin, heading 0); it carries
    no information about the world frame or the camera (a glamr_core.stages.TrajectorySource)."""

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
        tr = self.tr[split_origin(tid)]
        R = np.stack([tr[t][0] for t in range(start, start + n)])
        p = np.stack([tr[t][1] for t in range(start, start + n)])
        e = np.asarray(global_to_ego(p, R))
        e[0, :2], e[0, 9:] = 0.0, (1.0, 0.0)
        return e

    def batch(self, track_id: str, start: int, motions: list[BodyMotion]) -> FloatArray:
        return self._ego(track_id, start, len(motions))

    def new_stream(self, track_id: str, start: int) -> TrajectoryTrackStream:
        last = max(self.tr[split_origin(track_id)])
        return _ListStream(self._ego(track_id, start, last + 1 - start))


def _oracle(s: SequenceBag) -> OracleTrajectorySource:
    return OracleTrajectorySource(s.ground_truth)


def _batch(cfg: GlamrConfig, oracle: bool = False) -> Method:
    return lambda s: run_batch(s.observations, cfg, _oracle(s) if oracle else None).frames


def _stream(cfg: GlamrConfig, oracle: bool = False) -> Method:
    return lambda s: StreamingChain(cfg, trajectory_source=_oracle(s) if oracle else None).run(
        s.observations
    )


def tf_evidence(s: SequenceBag, drift: OdometryDrift) -> dict[int, tuple[Any, ...]]:
    """Per stamp, the camera from a robot's TF of the sequence's true camera (``drift``) as
    stage IV evidence, with the optimizer node's default trust."""
    stamps = [f.stamp_ns for f in s.ground_truth]
    T_ob, T_bc = robot_tf(np.stack([f.T_world_cam for f in s.ground_truth]), stamps, drift)
    sig = tf_sigmas()
    return {st: (AbsolutePose.from_sigmas(T @ T_bc, *sig),)
            for st, T in zip(stamps, T_ob, strict=True)}  # fmt: skip


def with_image_rotation(s: SequenceBag, noise_deg: float, seed: int = 0) -> SequenceBag:
    """The sequence with what stage I measures from the background of real images on every
    frame after the first (``FrameObservations.camera_delta``): the true camera's rotation
    since the previous frame, turned by a random ``noise_deg`` about a random axis (stage I on
    the demo bag: 0.003 deg per frame; fast pan 0.004-0.02, docs/results/camera_motion.md);
    the centre verdict "unknown". The synthetic suites' observations carry none, so without
    this their no-TF rows are the people-only setting of the paper, not the product's on an
    image bag."""
    rng = np.random.default_rng(seed)
    obs = list(s.observations)
    Rs = [np.asarray(f.T_world_cam, np.float64)[:3, :3] for f in s.ground_truth]
    out = [obs[0]]
    for t in range(1, len(obs)):
        axis = rng.normal(size=3)
        noise = axis_angle_to_matrix(axis / np.linalg.norm(axis) * np.radians(noise_deg))
        d = CameraDelta(np.asarray(Rs[t - 1].T @ Rs[t] @ noise), obs[t - 1].stamp_ns, 200, 0.5)
        out.append(replace(obs[t], camera_delta=d))
    return replace(s, observations=out)


def with_stage1_flips(s: SequenceBag, rate_hz: float, mean_s: float, toward_factor: float = 0.1,
                      seed: int = 0) -> SequenceBag:
    """The sequence with stage I's front / back confusion as the single-frame keypoint model
    makes it on real footage: a person seen from behind read as facing the camera (and, less
    often, the reverse): on a flipped frame the person is
    :func:`glamr_core.synth.noise.reflect_in_depth` (2D sides swapped, the body reflected in depth
    about its pelvis and relabelled). Per track a flipped state starts with ``rate_hz`` per
    second while the person faces away from the camera (``toward_factor`` x that while facing
    it) and ends with ``1 / mean_s`` per second; a track's first frame is flipped at the
    stationary odds ``rate mean_s / (1 + rate mean_s)`` (on the demo bag people walking away
    were often read facing the camera from their first frame on).

    Measured on the demo bag (``scripts/reprojection_breakdown.py``; the committed bodies'
    walking direction as the reference): stage I faces more than 90 deg from the walking
    direction on 20 % of walking person-frames (the committed bodies 3 %), most of it whole
    stretches of people walking away from the camera (one track 76 % of its frames), about 9 %
    for people walking towards it. rate 0.5 / s, mean 2 s, factor 0.1 give a flipped share of
    50 % facing away and 9 % facing the camera. The synthetic suites' own flips (synth.noise:
    0.05 per second, 8 frames) turn the root alone and leave the 2D keypoints right."""
    rng = np.random.default_rng(seed)
    stamps = [o.stamp_ns for o in s.observations]
    dt = float(np.median(np.diff(stamps))) * 1e-9 if len(stamps) > 1 else 1.0 / 30.0
    flipped: set[str] = set()
    seen: set[str] = set()
    out: list[FrameObservations] = []
    for o in s.observations:
        people = []
        for q in o.people:
            if not q.visible:
                people.append(q)
                continue
            rate = rate_hz * (1.0 if float(forward_axis(q)[2]) > 0.0 else toward_factor)
            if q.track_id not in seen:  # a track starts in either reading, at the stationary odds
                seen.add(q.track_id)
                if rng.random() < rate * mean_s / (1.0 + rate * mean_s):
                    flipped.add(q.track_id)
            elif q.track_id in flipped:
                if rng.random() < dt / mean_s:
                    flipped.discard(q.track_id)
            elif rng.random() < rate * dt:
                flipped.add(q.track_id)
            people.append(reflect_in_depth(q) if q.track_id in flipped else q)
        out.append(replace(o, people=people))
    return replace(s, observations=out)


def tf_methods(cfg: GlamrConfig, drift: OdometryDrift) -> list[tuple[str, Method]]:
    """``--tf`` rows: batch / causal with the drifting TF, and with an exact one."""
    exact = OdometryDrift(0.0, 0.0)
    label = f"{drift.scale_error:.0%} scale, {drift.yaw_drift_deg_per_min:g} deg/min"
    out: list[tuple[str, Method]] = []

    def batch(dr: OdometryDrift) -> Method:
        return lambda s: run_batch(s.observations, cfg, camera_evidence=tf_evidence(s, dr)).frames

    def causal(dr: OdometryDrift) -> Method:
        return lambda s: StreamingChain(cfg, camera_evidence=tf_evidence(s, dr)).run(
            s.observations)  # fmt: skip

    for name, dr in ((f"TF {label}", drift), ("exact camera TF", exact)):
        out += [(f"batch + {name}", batch(dr)), (f"causal + {name}", causal(dr))]
    return out


def camera_vs_truth(frames: list[FrameWorldPoses], gt: list[FrameWorldPoses]
                    ) -> tuple[FloatArray, FloatArray]:  # fmt: skip
    """Per frame, the committed camera's centre error (m) and rotation error (deg) against the
    truth, in the same frame (no alignment)."""
    by = {f.stamp_ns: f.T_world_cam for f in gt}
    c = [float(np.linalg.norm(f.T_world_cam[:3, 3] - by[f.stamp_ns][:3, 3])) for f in frames]
    R = np.stack([f.T_world_cam[:3, :3].T @ by[f.stamp_ns][:3, :3] for f in frames])
    cos = np.clip((np.trace(R, axis1=1, axis2=2) - 1) / 2, -1.0, 1.0)
    return np.asarray(c), np.degrees(np.arccos(cos))


def methods(cfg: GlamrConfig, oracle: bool) -> list[tuple[str, Method]]:
    """The benchmark's rows, every one derived from ``cfg`` (module docstring)."""
    glob = replace(cfg, optimizer=replace(cfg.optimizer, weights=replace(
        cfg.optimizer.weights, trajectory_space="global")))  # fmt: skip
    cam = replace(cfg, traj_pred=replace(cfg.traj_pred, method="camera_frame"))
    c = cfg.optimizer.causal
    out: list[tuple[str, Method]] = [
        ("camera-frame + linear", baseline_linear),
        ("camera-frame + last pose", baseline_last),
        ("no trajectory predictor (batch)", _batch(cam)),
    ]
    for name, orc in [("learned", False)] + ([("oracle", True)] if oracle else []):
        out += [
            (f"6-DoF root, global (batch, {name} III)", _batch(glob, orc)),
            (f"batch ({name} III)", _batch(cfg, orc)),
            (f"causal L={c.lag} W={c.window} S={c.stride} ({name} III)", _stream(cfg, orc)),
        ]
    return out


def _sequences(args: argparse.Namespace, names: list[str], frames: int
               ) -> list[tuple[str, SequenceBag]]:  # fmt: skip
    suite_dir = args.suite_dir or default_suite_dir(args.suite)
    specs = [s for s in suite_specs(version=args.suite) if s.name in set(names)]
    build_suite(suite_dir, specs, force=False, log=lambda s: print(s, file=sys.stderr),
                version=args.suite)  # fmt: skip
    out = []
    for spec in specs:
        seq = read_sequence_bag(suite_dir / spec.name)
        if frames:
            seq = SequenceBag(seq.info, seq.intrinsics, seq.observations[:frames],
                              seq.ground_truth[:frames])  # fmt: skip
        out.append((spec.name, seq))
    return out


def accuracy(args: argparse.Namespace, cfg: GlamrConfig) -> dict[str, Any]:
    seqs = _sequences(args, list(args.only), args.frames)
    rows = []
    todo = methods(cfg, args.oracle)
    if getattr(args, "methods", None):
        todo = [m for m in todo if m[0].startswith(tuple(args.methods))]
    drift = tf_drift(args)
    if drift is not None:
        todo = [m for m in todo if m[0].startswith(("batch (learned", "causal L="))]
        todo += tf_methods(cfg, drift)
    for label, fn in todo:
        scores, ms, nfr = [], 0.0, 0
        cam_c: list[FloatArray] = []
        cam_r: list[FloatArray] = []
        for name, seq in seqs:
            t0 = time.perf_counter()
            frames = fn(seq)
            ms += (time.perf_counter() - t0) * 1e3
            nfr += len(seq.observations)
            scores.append(E.score_sequence(name, [frames], seq.ground_truth, 30.0, None))
            if drift is not None and "TF" in label:
                c, r = camera_vs_truth(frames, seq.ground_truth)
                cam_c.append(c)
                cam_r.append(r)
        suite = E.aggregate_suite(scores)
        row: dict[str, Any] = {
            "method": label,
            **suite.to_dict(),
            "ms_per_frame": ms / max(nfr, 1),
            "per_sequence": {s.name: s.total.to_dict() for s in scores},
        }
        if cam_c:
            row["camera_vs_truth"] = {
                "centre_m_median": float(np.median(np.concatenate(cam_c))),
                "centre_m_p95": float(np.percentile(np.concatenate(cam_c), 95)),
                "rotation_deg_median": float(np.median(np.concatenate(cam_r))),
                "rotation_deg_p95": float(np.percentile(np.concatenate(cam_r), 95)),
            }
            print(f"  {label}: camera vs truth {row['camera_vs_truth']}", file=sys.stderr)
        rows.append(row)
        print(f"  {label}: G-MPJPE {row.get('g_mpjpe')} ms/frame {row['ms_per_frame']:.1f}",
              file=sys.stderr)  # fmt: skip
    return {"sequences": [n for n, _ in seqs],
            "frames": sum(len(s.observations) for _, s in seqs), "rows": rows}  # fmt: skip


def stream_speed(cfg: GlamrConfig, obs: list[FrameObservations]) -> dict[str, Any]:
    """The streaming chain over ``obs``: CPU ms per frame per stage (process CPU time,
    BLAS worker threads included)."""
    chain = StreamingChain(cfg)
    n_out = 0
    c0, t0 = time.process_time(), time.perf_counter()
    for f in obs:
        n_out += len(chain.step(f))
    n_out += len(chain.flush())
    cpu, wall = time.process_time() - c0, time.perf_counter() - t0
    n = max(len(obs), 1)
    people = sum(len(f.people) for f in obs) / n
    return {
        "frames": len(obs), "committed": n_out, "people_per_frame": people,
        "cpu_ms_per_frame": {**{k: v * 1e3 / n for k, v in chain.cpu_s.items()},
                             "total": cpu * 1e3 / n},
        "frames_per_cpu_s": len(obs) / max(cpu, 1e-9), "wall_s": wall,
    }  # fmt: skip


def read_observations(bag: Path) -> list[FrameObservations]:
    """Stage I's output recorded in a bag (/glamr/observations), in order."""
    from glamr_core import bagio, msgconv

    with bagio.BagReader(bag) as r:
        return [msgconv.msg_to_observations(r.deserialize(m))
                for m in r.messages(["/glamr/observations"])]  # fmt: skip


def speed(args: argparse.Namespace, cfg: GlamrConfig) -> dict[str, Any]:
    res: dict[str, Any] = {}
    names = [s.name for s in suite_specs(version=args.suite)]
    for name, seq in _sequences(args, names, args.speed_frames):
        r = stream_speed(cfg, seq.observations)
        res[name] = r
        print(f"  speed {name}: {r['cpu_ms_per_frame']['total']:.1f} CPU ms/frame "
              f"({r['people_per_frame']:.1f} people)", file=sys.stderr)  # fmt: skip
    if args.obs_bag:
        r = stream_speed(cfg, read_observations(args.obs_bag))
        res[f"recorded: {args.obs_bag}"] = r
        print(f"  speed {args.obs_bag}: {r['cpu_ms_per_frame']['total']:.1f} CPU ms/frame",
              file=sys.stderr)  # fmt: skip
    return res


def graph_speed(bag: Path, overrides: list[str]) -> dict[str, Any]:
    """``glamr run BAG`` (the node graph, processes): its summary's real-time figures."""
    import subprocess
    import tempfile

    with tempfile.TemporaryDirectory(prefix="bench_pipeline_graph_") as d:
        cmd = [sys.executable, "-m", "glamr_ros.tools.cli", "run", str(bag), "--out",
               str(Path(d) / "run"), "--no-video", "--quiet"]  # fmt: skip
        for o in overrides:
            cmd += ["--param", o]
        t0 = time.perf_counter()
        load = os.getloadavg()[0]
        ru0 = resource.getrusage(resource.RUSAGE_CHILDREN)
        subprocess.run(cmd, check=True, cwd=repo_root())
        ru = resource.getrusage(resource.RUSAGE_CHILDREN)
        wall = time.perf_counter() - t0
        summary = json.loads((Path(d) / "run" / "summary.json").read_text())
    stages = {n: {k[6:]: float(v) for k, v in st.items() if k.startswith("cpu_s_")}
              for n, st in summary.get("timings", {}).get("stages", {}).items()}  # fmt: skip
    return {"bag": str(bag), "wall_s_including_startup": wall, "load_average_1min": load,
            "graph_cpu_s": (ru.ru_utime + ru.ru_stime) - (ru0.ru_utime + ru0.ru_stime),
            "stage_cpu_s": stages,
            "frames_in": summary.get("frames_in"), "frames_out": summary.get("frames_out"),
            "duration_s": summary.get("bag_duration_s"),
            "processing_s": summary.get("timings", {}).get("processing_s"),
            "real_time_factor": summary.get("real_time_factor")}  # fmt: skip


def _fmt(v: Any, digits: int = 1) -> str:
    return "-" if v is None else f"{v:.{digits}f}"


def table(acc: dict[str, Any]) -> str:
    head = ["method", *[c[1] for c in COLUMNS], "ms/frame"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in acc["rows"]:
        cells = [r["method"], *[_fmt(r.get(k)) for k, _ in COLUMNS], _fmt(r["ms_per_frame"])]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def speed_table(sp: dict[str, Any]) -> str:
    lines = ["| input | frames | people/frame | II | III | IV | total CPU ms/frame | "
             "frames per CPU s |", "|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for name, r in sp.items():
        c = r["cpu_ms_per_frame"]
        lines.append(f"| {name} | {r['frames']} | {r['people_per_frame']:.1f} | "
                     f"{c['stage2']:.2f} | {c['stage3']:.2f} | {c['stage4']:.2f} | "
                     f"{c['total']:.2f} | {r['frames_per_cpu_s']:.1f} |")  # fmt: skip
    return "\n".join(lines)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--param", action="append", default=[], metavar="NODE.NAME:=VALUE",
                        help="override the node configuration, as `glamr run --param` "
                        "(e.g. infiller.method:=linear); default: the node graph's defaults")
    parser.add_argument("--only", nargs="+", default=list(DEFAULT_SEQUENCES), metavar="NAME",
                        help="accuracy: these suite sequences")  # fmt: skip
    parser.add_argument("--frames", type=int, default=0, help="truncate sequences (0 = all)")
    parser.add_argument("--suite", choices=SUITE_VERSIONS, default=SUITE_VERSION,
                        help="synthetic suite version")  # fmt: skip
    parser.add_argument("--suite-dir", type=Path, default=None)
    parser.add_argument("--oracle", action="store_true",
                        help="also the rows with the ground-truth trajectory as stage III")
    parser.add_argument("--no-accuracy", action="store_true")
    parser.add_argument("--speed", action="store_true",
                        help="streaming CPU cost per stage on every suite sequence")
    parser.add_argument("--speed-frames", type=int, default=300,
                        help="speed: the first N frames of each sequence (0 = all)")
    parser.add_argument("--obs-bag", type=Path, default=None,
                        help="speed: also this recorded observation stream (a glamr run outputs "
                        "bag, e.g. of bags/demo)")  # fmt: skip
    parser.add_argument("--graph", type=Path, nargs="*", default=[], metavar="BAG",
                        help="speed: also `glamr run` of these observation bags (real-time "
                        "factor of the node graph)")  # fmt: skip
    parser.add_argument("--weights-dir", type=Path, default=None,
                        help="stage II/III weights from this folder (infiller.pt, trajectory.pt, "
                        "traj_causal.pt, as `glamr train` writes them) instead of "
                        "glamr_core/weights/: the same as the three --param weights overrides")
    parser.add_argument("--methods", nargs="+", default=None, metavar="PREFIX",
                        help="accuracy: only the rows whose name starts with one of these "
                        "(e.g. 'camera-frame + linear' batch causal); default all")
    add_tf_arguments(parser)
    parser.add_argument("--out", type=Path,
                        default=repo_root() / "docs" / "results" / "bench_pipeline")


WEIGHTS_DIR_FILES = (("infiller.weights", "infiller.pt"), ("traj_pred.weights", "traj_causal.pt"),
                     ("traj_pred.batch_weights", "trajectory.pt"))  # fmt: skip
"""``--weights-dir``: the parameter each file of the folder sets."""


def weights_params(weights_dir: Path | None) -> list[str]:
    """The ``--param`` overrides ``--weights-dir`` stands for (none without it)."""
    if weights_dir is None:
        return []
    return [f"{k}:={(weights_dir / f).resolve()}" for k, f in WEIGHTS_DIR_FILES]


def bench_config(args: argparse.Namespace) -> GlamrConfig:
    """What the benchmark runs: the node graph's defaults with ``--weights-dir``'s overrides
    and then ``--param`` applied."""
    return cfgmod.apply_overrides(GlamrConfig(), weights_params(getattr(args, "weights_dir",
                                                                        None)) + list(args.param))


def weight_files(cfg: GlamrConfig) -> dict[str, dict[str, str]]:
    """The stage II/III weight files ``cfg`` names (default glamr_core/weights/...), with
    their sha256 (what a figure was measured with)."""
    import hashlib

    from glamr_core.stages import WEIGHTS_DIR

    out = {}
    for key, (given, name) in {"infiller": (cfg.infiller.weights, "infiller.pt"),
                               "traj_causal": (cfg.traj_pred.weights, "traj_causal.pt"),
                               "trajectory": (cfg.traj_pred.batch_weights, "trajectory.pt")
                               }.items():  # fmt: skip
        path = Path(given) if given else WEIGHTS_DIR / name
        sha = hashlib.sha256(path.read_bytes()).hexdigest() if path.is_file() else "missing"
        out[key] = {"path": str(path), "sha256": sha}
    return out


def run(args: argparse.Namespace) -> int:
    torch.set_num_threads(1)
    cfg = bench_config(args)
    conf_text = cfgmod.describe_text(cfg)
    print(f"configuration: {conf_text}", file=sys.stderr)
    command = "glamr bench-pipeline " + " ".join(sys.argv[2:])
    report: dict[str, Any] = {
        "configuration": conf_text,
        "configuration_full": cfgmod.describe(cfg),
        "suite_version": args.suite,
        "load_average_at_start": os.getloadavg(),
        "weights": weight_files(cfg),
    }
    md = [f"Configuration: {conf_text} (glamr_core.config.GlamrConfig; the same code as the "
          "nodes: glamr_core.stages.StreamingChain / run_batch).", "",
          "Weights: " + ", ".join(f"{k} `{v['path']}` (sha256 {v['sha256'][:16]})"
                                  for k, v in report["weights"].items()) + ".", ""]  # fmt: skip
    if not args.no_accuracy:
        acc = accuracy(args, cfg)
        report["accuracy"] = acc
        t = table(acc)
        tf_rows = [r for r in acc["rows"] if "camera_vs_truth" in r]
        if tf_rows:
            t += ("\n\nCommitted camera vs truth (odom = the true world at frame 0, no "
                  "alignment):\n\n| method | centre median m | centre p95 m | rotation median "
                  "deg | rotation p95 deg |\n|---|---|---|---|---|\n")  # fmt: skip
            t += "\n".join(
                f"| {r['method']} | {v['centre_m_median']:.3f} | {v['centre_m_p95']:.3f} | "
                f"{v['rotation_deg_median']:.2f} | {v['rotation_deg_p95']:.2f} |"
                for r in tf_rows if (v := r["camera_vs_truth"]))  # fmt: skip
        print(t)
        md += [f"Suite `{args.suite}`, sequences {', '.join(acc['sequences'])} "
               f"({acc['frames']} frames), mm unless noted; load average at start "
               f"{report['load_average_at_start'][0]:.1f} on {os.cpu_count()} cores.", "", t,
               ""]  # fmt: skip
    if args.speed:
        sp = speed(args, cfg)
        report["speed"] = sp
        t = speed_table(sp)
        print(t)
        md += ["## Streaming cost per stage (node configuration, one torch thread)", "",
               "CPU ms per input frame (CPU time of the process doing the work, its BLAS worker "
               "threads included; time "
               "spent waiting for a core is not counted); every suite sequence's first "
               f"{args.speed_frames or 'all'} frames.", "", t, ""]  # fmt: skip
    if args.graph:
        g = [graph_speed(b, weights_params(args.weights_dir) + list(args.param))
             for b in args.graph]
        report["graph"] = g
        md += ["## The node graph (`glamr run`, processes, lockstep)", "",
               "| bag | frames in / out | duration s | processing s | real-time factor | "
               "CPU s, all processes | stage nodes' CPU s: worker (process / publish), "
               "other threads | load average |",
               "|---|---|---|---|---|---|---|---|"]  # fmt: skip
        for r in g:
            per = "; ".join(f"{n} {c.get('total', 0):.1f} ({c.get('process', 0):.1f} / "
                            f"{c.get('publish', 0):.1f}), {c.get('other_threads', 0):.1f}"
                            for n, c in r["stage_cpu_s"].items() if c)  # fmt: skip
            md.append(f"| {r['bag']} | {r['frames_in']} / {r['frames_out']} | "
                      f"{_fmt(r['duration_s'])} | {_fmt(r['processing_s'])} | "
                      f"{_fmt(r['real_time_factor'], 3)} | {r['graph_cpu_s']:.1f} | {per or '-'} | "
                      f"{r['load_average_1min']:.1f} |")  # fmt: skip
            print(f"  graph {r}", file=sys.stderr)
        md.append("")
    report["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    write_report(args.out, "Stages II-IV through the product's code (bench-pipeline)",
                 "\n".join(md) + "\n", report, command=command,
                 config={"GlamrConfig": conf_text})  # fmt: skip
    print(f"wrote {args.out}.md / .json", file=sys.stderr)
    return 0


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="glamr bench-pipeline", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    add_arguments(p)
    return run(p.parse_args(argv))


if __name__ == "__main__":
    raise SystemExit(main())
