"""``glamr bench-trajectory``: stage III on the motion corpus' TEST split (paper Table 4 layout).

Protocol:

- Every test clip is cut into segments of ``--segment`` frames (300 = 10 s at 30 fps, the
  G-MPJPE segment length); a final piece of at least ``--min-frames`` frames counts as a segment
  of its own. Each segment is predicted on its own from its ground-truth body motion (stage III
  in isolation, as the paper's Table 4): input = zero-root FK joints of the default body model
  (mean shape), output = the root trajectory in the segment's own trajectory frame.
- World joints / vertices: the default body model posed with the ground-truth body pose and
  the predicted (or ground-truth) root; the body model's mesh gives G-PVE.
- **G-MPJPE / G-PVE** (mm, :func:`glamr_core.metrics.g_mpjpe`: aligned at the segment's first
  frame by root xy and heading only) and **Accel** error (mm/frame^2,
  :func:`glamr_core.metrics.accel_error`). Best of k: per segment, the sample with the lowest
  G-MPJPE (its G-PVE and Accel are reported); "mean" rows decode the prior mean.
- Rows: the paper's model (egocentric, bidirectional LSTM), the two ablations (Transformer;
  direct global output), and this project's causal streaming variant (unidirectional LSTM,
  lag 10). Also "locomotion" columns: only clips tagged locomotion (walk, run, ...), where the
  trajectory matters most; the rest of the test split is mostly gestures in place.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import torch

from glamr_core import geometry as geo
from glamr_core import metrics
from glamr_core.bench.report import write_report
from glamr_core.body_model import BodyModel
from glamr_core.corpus import load_split
from glamr_core.paths import repo_root
from glamr_core.trajectory import TrajectoryPredictor, TrajectoryResult, trajectory_input_from_pose

FloatArray = npt.NDArray[np.float64]
WEIGHTS = repo_root() / "glamr_core" / "weights"
MODELS: tuple[tuple[str, str], ...] = (
    ("egocentric CVAE LSTM (paper)", "trajectory.pt"),
    ("ablation: Transformer instead of LSTMs", "traj_transformer.pt"),
    ("ablation: direct global output", "traj_global.pt"),
    ("causal streaming variant (uni-LSTM, lag 10)", "traj_causal.pt"),
)

TITLE = "Stage III benchmark: trajectory predictor on the corpus' test split"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``glamr bench-trajectory``."""
    parser.add_argument("--weights-dir", type=Path, default=WEIGHTS, help="folder of the .pt files")
    parser.add_argument("--samples", type=int, default=5, help="k of best-of-k (default 5)")
    parser.add_argument("--segment", type=int, default=300, help="segment frames (default 300)")
    parser.add_argument("--min-frames", type=int, default=100, help="shortest segment kept")
    parser.add_argument("--max-segments", type=int, default=0, help="limit (0: all)")
    parser.add_argument(
        "--models",
        nargs="*",
        default=[m[1] for m in MODELS],
        help="weight files to run (default: all four)",
    )
    parser.add_argument(
        "--merge",
        action="store_true",
        help="keep the rows of other models from an existing bench_trajectory.json",
    )
    parser.add_argument("--out", type=Path, default=repo_root() / "docs" / "results",
                        help="folder for bench_trajectory.md / .json")  # fmt: skip


def _segments(args: argparse.Namespace) -> list[dict[str, Any]]:
    ds = load_split("test")
    segs = []
    for clip in ds:
        T = clip.num_frames
        for s in range(0, T, args.segment):
            e = min(T, s + args.segment)
            if e - s < args.min_frames:
                continue
            segs.append({
                "name": clip.name, "start": s,
                "locomotion": clip.tags.get("category") == "locomotion",
                "body_pose": clip.body_pose[s:e].astype(np.float64),
                "root_orient": clip.root_orient[s:e].astype(np.float64),
                "root_position": clip.root_position[s:e].astype(np.float64),
            })  # fmt: skip
    if args.max_segments:
        rng = np.random.default_rng(0)
        keep = sorted(rng.choice(len(segs), size=min(args.max_segments, len(segs)), replace=False))
        segs = [segs[i] for i in keep]
    return segs


def _align(seg: dict[str, Any], res: TrajectoryResult, pts: FloatArray) -> FloatArray:
    """Move predicted world points (T, P, 3) so that the root xy and heading equal the ground
    truth's at the first frame (the G-MPJPE alignment)."""
    gt_R = np.asarray(geo.axis_angle_to_matrix(seg["root_orient"][:1]))
    dh = float(np.asarray(geo.heading(gt_R))[0] - np.asarray(geo.heading(res.root_rotmat[:1]))[0])
    R = metrics.yaw_matrix(dh)
    piv = np.array([res.root_position[0, 0], res.root_position[0, 1], 0.0])
    tgt = np.array([seg["root_position"][0, 0], seg["root_position"][0, 1], 0.0])
    out: FloatArray = (pts - piv) @ R.T + tgt
    return out


def _score(
    bm: BodyModel, seg: dict[str, Any], results: list[TrajectoryResult], gt_j: FloatArray,
    gt_v: FloatArray,
) -> tuple[float, float, float]:  # fmt: skip
    """(G-MPJPE, G-PVE, Accel) of the sample with the lowest G-MPJPE; the segment is one
    G-MPJPE segment (aligned at its first frame)."""
    bp = torch.from_numpy(seg["body_pose"])
    T = len(bp)
    gt_root = seg["root_position"]
    gh = np.asarray(geo.heading(np.asarray(geo.axis_angle_to_matrix(seg["root_orient"]))))
    seg_s = T / 30.0 + 1.0

    def posed(res: TrajectoryResult, vertices: bool) -> FloatArray:
        aa = torch.from_numpy(np.asarray(geo.matrix_to_axis_angle(res.root_rotmat)))
        out = bm(bp, aa, torch.from_numpy(res.root_position), vertices=vertices)
        return (out.vertices if vertices else out.joints).numpy()  # type: ignore[no-any-return]

    def g(res: TrajectoryResult, pts: FloatArray, gt: FloatArray) -> float:
        ph = np.asarray(geo.heading(res.root_rotmat))
        return metrics.g_mpjpe(pts, gt, res.root_position, gt_root, ph, gh, 30.0, seg_s)

    errs = [g(r, posed(r, False), gt_j) for r in results]
    res = results[int(np.argmin(errs))]
    j = posed(res, False)
    return min(errs), g(res, posed(res, True), gt_v), metrics.accel_error(_align(seg, res, j), gt_j)


def run(args: argparse.Namespace) -> int:
    """Run the benchmark, print the table, write docs/results/bench_trajectory.{md,json}."""
    torch.set_num_threads(1)
    t0 = time.monotonic()
    bm = BodyModel.default(torch.float64)
    segs = _segments(args)
    gts = []
    for seg in segs:
        o = bm(torch.from_numpy(seg["body_pose"]), torch.from_numpy(seg["root_orient"]),
               torch.from_numpy(seg["root_position"]))  # fmt: skip
        gts.append((o.joints.numpy(), o.vertices.numpy()))
        seg["input"] = trajectory_input_from_pose(bm, seg["body_pose"])
    loco = np.array([s["locomotion"] for s in segs])
    rows = []
    for name, fname in MODELS:
        if fname not in args.models:
            continue
        path = args.weights_dir / fname
        if not path.is_file():
            print(f"  {name}: {path} missing, skipped", flush=True)
            continue
        pred = TrajectoryPredictor.from_file(path)
        for mode in ("best", "mean"):
            seeds: list[int | None] = list(range(args.samples)) if mode == "best" else [None]
            scores = np.empty((len(segs), 3))
            for i, seg in enumerate(segs):
                scores[i] = _score(bm, seg, pred.predict_samples(seg["input"], seeds), *gts[i])
            label = f"{name}, best of {args.samples}" if mode == "best" else f"{name}, mean"
            row: dict[str, Any] = {"method": label, "weights": fname}
            for part, mask in (("all", np.ones(len(segs), bool)), ("loco", loco)):
                if mask.any():
                    row[f"g_mpjpe_{part}"] = float(scores[mask, 0].mean())
                    row[f"g_pve_{part}"] = float(scores[mask, 1].mean())
                    row[f"accel_{part}"] = float(scores[mask, 2].mean())
            rows.append(row)
            print(f"  {label}: G-MPJPE {row['g_mpjpe_all']:.0f} mm", flush=True)
    old = args.out / "bench_trajectory.json"
    if args.merge and old.is_file():
        kept = [r for r in json.loads(old.read_text())["rows"] if r["weights"] not in args.models]
        order = [m[1] for m in MODELS]
        rows = sorted(kept + rows, key=lambda r: (order.index(r["weights"]), "mean" in r["method"]))
    command = (
        f"glamr bench-trajectory --samples {args.samples} --segment {args.segment} "
        f"--min-frames {args.min_frames} --max-segments {args.max_segments}"
    )
    result = {
        "torch_threads": 1,
        "segments": len(segs),
        "locomotion_segments": int(loco.sum()),
        "frames": int(sum(len(s["body_pose"]) for s in segs)),
        "rows": rows,
        "wall_s": round(time.monotonic() - t0, 1),
    }
    md = _markdown(result)
    print(md)
    write_report(args.out / "bench_trajectory", TITLE, md, result, command=command, config=args)
    return 0


def _markdown(r: dict[str, Any]) -> str:
    lines = [
        f"Wall time {r['wall_s']} s, torch threads {r['torch_threads']}.  ",
        f"{r['segments']} segments ({r['locomotion_segments']} locomotion), {r['frames']} frames, "
        "each predicted on its own from its ground-truth body motion. G-MPJPE / G-PVE (mm): "
        "aligned at the segment's first frame by root xy and heading; Accel error "
        "(mm/frame^2). Protocol: glamr_core/bench/trajectory.py docstring.",
        "",
        "| method | G-MPJPE | G-PVE | Accel | G-MPJPE loco | G-PVE loco | Accel loco |",
        "|---|---|---|---|---|---|---|",
    ]
    for x in r["rows"]:
        lines.append(
            f"| {x['method']} | {x['g_mpjpe_all']:.1f} | {x['g_pve_all']:.1f} | "
            f"{x['accel_all']:.2f} | {x.get('g_mpjpe_loco', float('nan')):.1f} | "
            f"{x.get('g_pve_loco', float('nan')):.1f} | {x.get('accel_loco', float('nan')):.2f} |"
        )
    return "\n".join(lines) + "\n"
