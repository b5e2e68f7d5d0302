"""``glamr bench-infiller``: stage II on the motion corpus' TEST split (paper Table 3 layout).

Protocol (seeded, reproducible):

- **windows**: ``--windows`` 50-frame windows drawn from the test clips (clip chosen with
  probability proportional to its length, whole-frame start, no augmentation).
- **occlusion**: the paper's training scheme: frames 10 .. 10 + g - 1 invisible, g uniform in
  10..40 (so the longest gaps have no visible frame after them: generation without an end
  anchor).
- **methods**: the CVAE infiller with the best of 5 prior samples, the prior mean, and
  reconstructed from the posterior (ground truth given to the posterior network, as the
  paper's "reconstructed" row); linear interpolation (held at the end when the gap has no end);
  last pose.
- **PA-MPJPE** (mm) on the infilled frames only: joints by forward kinematics of the body model
  (zero root, mean shape), per-frame Procrustes (:func:`glamr_core.metrics.pa_mpjpe_split`);
  best-of-5 keeps, per window, the sample with the lowest mean over its infilled frames.
- **motion quality** on the infilled frames, world joints with the ground-truth root trajectory:
  acceleration error (mm/frame^2, :func:`glamr_core.metrics.accel_error` over the gap and one
  frame each side), the distribution of joint acceleration magnitudes (mean, p50, p95, and the
  1-D Wasserstein distance to the ground truth's distribution) and foot sliding
  (:func:`glamr_core.metrics.foot_sliding`, mm per contact frame; ground truth has its own value).
  (FID on a kinetic feature set was not built: it needs a feature extractor trained on a large
  motion corpus, which does not exist here.)
- **streaming** rows: the same windows' first 40 frames through the fixed-lag stream (lag 10) of
  the CVAE and of linear interpolation, i.e. the causal variants with only 10 frames of
  look-ahead, on the same infilled frames.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import torch

from glamr_core import metrics
from glamr_core.bench.report import write_report
from glamr_core.body_model import BodyModel
from glamr_core.corpus import load_split
from glamr_core.infiller import (
    CvaeInfiller,
    LastPoseInfiller,
    LinearInterpolationInfiller,
    MotionInfillerNet,
    load_infiller,
)
from glamr_core.paths import repo_root

FloatArray = npt.NDArray[np.float64]
DEFAULT_WEIGHTS = repo_root() / "glamr_core" / "weights" / "infiller.pt"

TITLE = "Stage II benchmark: motion infiller on the corpus' test split"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``glamr bench-infiller``."""
    parser.add_argument("--weights", type=Path, default=DEFAULT_WEIGHTS, help="infiller weights")
    parser.add_argument("--windows", type=int, default=1000, help="test windows (default 1000)")
    parser.add_argument("--samples", type=int, default=5, help="k of best-of-k (default 5)")
    parser.add_argument("--seed", type=int, default=0, help="seed of windows and occlusions")
    parser.add_argument("--lag", type=int, default=10, help="lag of the streaming rows")
    parser.add_argument("--out", type=Path, default=repo_root() / "docs" / "results",
                        help="folder for bench_infiller.md / .json")  # fmt: skip


def _windows(n: int, seed: int) -> tuple[FloatArray, FloatArray, FloatArray, npt.NDArray[np.bool_]]:
    """Test windows: body_pose (N, 50, 23, 3), root_orient (N, 50, 3), root_pos (N, 50, 3),
    visible (N, 50)."""
    ds = load_split("test")
    rng = np.random.default_rng(seed)
    lengths = ds.clip_lengths()
    ok = np.flatnonzero(lengths >= 50)
    p = lengths[ok] / lengths[ok].sum()
    clips = rng.choice(ok, size=n, p=p)
    bp, ro, rp = [], [], []
    for c in clips:
        s = int(ds.clip_start[c]) + int(rng.integers(0, lengths[c] - 50 + 1))
        bp.append(ds.body_pose[s : s + 50])
        ro.append(ds.root_orient[s : s + 50])
        rp.append(ds.root_position[s : s + 50])
    vis = np.ones((n, 50), dtype=bool)
    gaps = rng.integers(10, 41, size=n)
    for i, g in enumerate(gaps):
        vis[i, 10 : 10 + g] = False
    return (np.asarray(bp, np.float64), np.asarray(ro, np.float64),
            np.asarray(rp, np.float64), vis)  # fmt: skip


@torch.inference_mode()
def _cvae_rows(
    net: MotionInfillerNet, pose: FloatArray, vis: npt.NDArray[np.bool_], k: int, seed: int
) -> dict[str, FloatArray]:
    """(N, 50, 23, 3) predictions per CVAE mode; samples as (k, N, 50, 23, 3)."""
    N = len(pose)
    p = torch.from_numpy(pose.reshape(N, 50, 69)).float()
    v = torch.from_numpy(vis)
    outs: dict[str, list[torch.Tensor]] = {
        "mean": [],
        "post": [],
        **{f"s{i}": [] for i in range(k)},
    }
    g = torch.Generator().manual_seed(seed + 1)
    eps_all = torch.randn(k, N, net.cfg.latent, generator=g)
    for a in range(0, N, 128):
        pb, vb = p[a : a + 128], v[a : a + 128]
        outs["mean"].append(net(pb, vb).pose)
        outs["post"].append(net(pb, vb, gt_pose=pb).pose)
        for i in range(k):
            outs[f"s{i}"].append(net(pb, vb, eps=eps_all[i, a : a + 128]).pose)
    res: dict[str, FloatArray] = {}
    for key, lst in outs.items():
        o = torch.cat(lst)
        o = torch.where(v[..., None], p, o)
        res[key] = o.double().numpy().reshape(N, 50, 23, 3)
    res["samples"] = np.stack([res.pop(f"s{i}") for i in range(k)])
    return res


def _stream(method: Any, pose: FloatArray, vis: npt.NDArray[np.bool_], lag: int) -> FloatArray:
    out = np.empty_like(pose)
    for i in range(len(pose)):
        st = method.new_stream(lag, None)
        got = []
        for t in range(pose.shape[1]):
            got += st.step(pose[i, t], np.zeros(10), bool(vis[i, t]))
        got += st.flush()
        out[i] = np.stack([c.body_pose for c in got])
    return out


def _wasserstein(a: FloatArray, b: FloatArray) -> float:
    """1-D Wasserstein-1 distance between two samples (quantile matching on 200 quantiles)."""
    q = np.linspace(0.0025, 0.9975, 200)
    return float(np.abs(np.quantile(a, q) - np.quantile(b, q)).mean())


def _evaluate(
    name: str, pred: FloatArray, gt: FloatArray, vis: npt.NDArray[np.bool_], bm: BodyModel,
    ro: FloatArray, rp: FloatArray, gt_world: FloatArray, gt_acc: FloatArray,
) -> dict[str, Any]:  # fmt: skip
    """pred (K, N, 50, 23, 3) (K samples) -> metrics on infilled frames."""
    K, N = pred.shape[:2]
    local = np.asarray(bm.joints(pred.reshape(K * N * 50, 23, 3))).reshape(K, N, 50, 24, 3)
    local_gt = np.asarray(bm.joints(gt.reshape(N * 50, 23, 3))).reshape(N, 50, 24, 3)
    pa = np.empty(N)
    best = np.zeros(N, dtype=int)
    for i in range(N):
        errs = [metrics.pa_mpjpe_split(local[kk, i], local_gt[i], vis[i])[1] for kk in range(K)]
        best[i] = int(np.argmin(errs))
        pa[i] = errs[best[i]]
    # world joints of the chosen sample with the ground-truth root trajectory
    chosen = pred[best, np.arange(N)]  # (N, 50, 23, 3)
    world = np.asarray(bm.joints(chosen.reshape(N * 50, 23, 3), ro.reshape(-1, 3),
                                 rp.reshape(-1, 3))).reshape(N, 50, 24, 3)  # fmt: skip
    acc_err, slide, accs = [], [], []
    for i in range(N):
        inv = np.flatnonzero(~vis[i])
        a, b = max(0, inv[0] - 1), min(50, inv[-1] + 2)
        acc_err.append(metrics.accel_error(world[i, a:b], gt_world[i, a:b]))
        slide.append(metrics.foot_sliding(world[i, a:b], gt_world[i, a:b]))
        w = world[i, a:b]
        accs.append(np.linalg.norm(w[:-2] - 2 * w[1:-1] + w[2:], axis=-1).ravel() * 1000.0)
    acc = np.concatenate(accs)
    return {
        "method": name,
        "pa_mpjpe_mm": float(pa.mean()),
        "accel_err_mm_f2": float(np.nanmean(acc_err)),
        "accel_mean_mm_f2": float(acc.mean()),
        "accel_p50_mm_f2": float(np.percentile(acc, 50)),
        "accel_p95_mm_f2": float(np.percentile(acc, 95)),
        "accel_w1_to_gt_mm_f2": _wasserstein(acc, gt_acc),
        "foot_sliding_mm": float(np.nanmean(slide)),
    }


def run(args: argparse.Namespace) -> int:
    """Run the benchmark, print the table, write docs/results/bench_infiller.{md,json}."""
    torch.set_num_threads(1)
    t0 = time.monotonic()
    net = load_infiller(args.weights)
    bm = BodyModel.default(torch.float64)
    pose, ro, rp, vis = _windows(args.windows, args.seed)
    N = len(pose)
    gt_world = np.asarray(bm.joints(pose.reshape(-1, 23, 3), ro.reshape(-1, 3),
                                    rp.reshape(-1, 3))).reshape(N, 50, 24, 3)  # fmt: skip
    gt_accs = []
    gt_slide = []
    for i in range(N):
        inv = np.flatnonzero(~vis[i])
        a, b = max(0, inv[0] - 1), min(50, inv[-1] + 2)
        w = gt_world[i, a:b]
        gt_accs.append(np.linalg.norm(w[:-2] - 2 * w[1:-1] + w[2:], axis=-1).ravel() * 1000.0)
        gt_slide.append(metrics.foot_sliding(w, w))
    gt_acc = np.concatenate(gt_accs)
    cv = _cvae_rows(net, pose, vis, args.samples, args.seed)
    lin = np.stack(
        [
            LinearInterpolationInfiller().infill_batch(p, v, None)
            for p, v in zip(pose, vis, strict=True)
        ]
    )
    last = np.stack(
        [LastPoseInfiller().infill_batch(p, v, None) for p, v in zip(pose, vis, strict=True)]
    )
    cvae = CvaeInfiller(net)
    # streaming rows: the first 40 frames (context + gap + look-ahead) with lag args.lag
    s_cvae = _stream(cvae, pose, vis, args.lag)
    s_lin = _stream(LinearInterpolationInfiller(), pose, vis, args.lag)
    rows = []
    for name, pred in (
        (f"CVAE infiller, best of {args.samples} samples", cv["samples"]),
        ("CVAE infiller, prior mean", cv["mean"][None]),
        ("CVAE infiller, reconstructed (posterior)", cv["post"][None]),
        ("linear interpolation", lin[None]),
        ("last pose", last[None]),
        (f"CVAE infiller, streaming lag {args.lag} (prior mean)", s_cvae[None]),
        (f"linear interpolation, streaming lag {args.lag}", s_lin[None]),
    ):
        rows.append(_evaluate(name, pred, pose, vis, bm, ro, rp, gt_world, gt_acc))
        print(f"  {name}: PA-MPJPE {rows[-1]['pa_mpjpe_mm']:.1f} mm", flush=True)
    lin_pa = rows[3]["pa_mpjpe_mm"]
    for r in rows:
        r["ratio_to_linear"] = r["pa_mpjpe_mm"] / lin_pa
    gt_row = {"method": "ground truth", "accel_mean_mm_f2": float(gt_acc.mean()),
              "accel_p50_mm_f2": float(np.percentile(gt_acc, 50)),
              "accel_p95_mm_f2": float(np.percentile(gt_acc, 95)),
              "foot_sliding_mm": float(np.nanmean(gt_slide))}  # fmt: skip
    command = "glamr bench-infiller " + " ".join(
        f"--{k.replace('_', '-')} {v}"
        for k, v in vars(args).items()
        if k in ("windows", "samples", "seed", "lag")
    )
    result = {
        "weights": str(args.weights),
        "weights_meta": _meta(args.weights),
        "torch_threads": 1,
        "windows": N,
        "infilled_frames": int((~vis).sum()),
        "rows": rows,
        "ground_truth": gt_row,
        "wall_s": round(time.monotonic() - t0, 1),
    }
    md = _markdown(result)
    print(md)
    write_report(args.out / "bench_infiller", TITLE, md, result, command=command, config=args)
    return 0


def _meta(path: Path) -> dict[str, Any]:
    blob = torch.load(path, map_location="cpu", weights_only=True)
    meta = dict(blob.get("meta", {}))
    meta.pop("train_config", None)
    return meta


def _markdown(r: dict[str, Any]) -> str:
    m = r["weights_meta"]
    lines = [
        f"Wall time {r['wall_s']} s, torch threads {r['torch_threads']}.  ",
        f"Weights: `{Path(r['weights']).name}` ({m.get('steps', '?')} steps, "
        f"{m.get('frames_seen', '?')} frames seen).  ",
        f"{r['windows']} windows of 50 frames (10 context frames, then a gap of 10-40 frames, "
        f"rest visible), {r['infilled_frames']} infilled frames. Protocol: "
        "glamr_core/bench/infiller.py docstring.",
        "",
        "PA-MPJPE on infilled frames (mm; joints by FK of the default body model, zero root, "
        "mean shape); ratio = PA-MPJPE / linear interpolation's on the same frames. Motion "
        "quality on the gap (+1 frame each side), world joints with the ground-truth root: "
        "accel error, joint acceleration distribution (mm/frame^2) and its W1 distance to the "
        "ground truth's, foot sliding (mm per contact frame).",
        "",
        "| method | PA-MPJPE | ratio | accel err | accel mean | p50 | p95 | W1 to GT "
        "| foot sliding |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for x in r["rows"]:
        lines.append(
            f"| {x['method']} | {x['pa_mpjpe_mm']:.1f} | {x['ratio_to_linear']:.3f} | "
            f"{x['accel_err_mm_f2']:.2f} | {x['accel_mean_mm_f2']:.2f} | "
            f"{x['accel_p50_mm_f2']:.2f} | {x['accel_p95_mm_f2']:.2f} | "
            f"{x['accel_w1_to_gt_mm_f2']:.2f} | {x['foot_sliding_mm']:.1f} |"
        )
    g = r["ground_truth"]
    lines.append(
        f"| ground truth | - | - | - | {g['accel_mean_mm_f2']:.2f} | {g['accel_p50_mm_f2']:.2f} "
        f"| {g['accel_p95_mm_f2']:.2f} | 0 | {g['foot_sliding_mm']:.1f} |"
    )
    return "\n".join(lines) + "\n"
