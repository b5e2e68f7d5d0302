"""``glamr bench-camera-motion``: image-based camera rotation and stage IV's E_vo on a bag with
camera ground truth (/gt/camera_pose, e.g. the demo bag's purely rotating virtual camera).

In process, no ROS graph: stage I (glamr_core.perception.stage1.Stage1 with the graph's
default settings) on every image, the background rotation estimator
(glamr_core.perception.camera_motion) beside it, then stages II-IV (glamr_core.stages, the
classes the nodes wrap, default configuration = the graph's) with and without E_vo, causal and
batch. Reported (one table): the estimator's per-frame error and its chained drift against the
ground truth, its cost per frame (wall and CPU time, load average), and per stage IV variant
the camera rotation error relative to the first frame (median / max, deg; the number
``glamr run`` puts into summary.json) and how far the camera centre travels (the true camera
does not move). Writes ``camera_motion.md`` / ``.json``.
"""

from __future__ import annotations

import argparse
import copy
import os
import time
from dataclasses import replace
from pathlib import Path
from typing import Any, Literal, get_args

import numpy as np

from glamr_core.bench.report import write_report
from glamr_core.config import InfillerMethod
from glamr_core.paths import repo_root

TITLE = "Camera rotation from the background, and stage IV with E_vo"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``glamr bench-camera-motion``."""
    parser.add_argument("bag", type=Path, nargs="?", default=repo_root() / "bags" / "demo",
                        help="image bag with /gt/camera_pose (default: bags/demo)")  # fmt: skip
    parser.add_argument("--max-frames", type=int, default=0, help="0 = all frames")
    parser.add_argument("--param", action="append", default=[], metavar="NODE.NAME:=VALUE",
                        help="override the node configuration, as `glamr run --param`")
    parser.add_argument("--no-batch", action="store_true", help="skip the batch rows")
    parser.add_argument("--infiller", default="auto",
                        choices=list(get_args(InfillerMethod)),
                        help="stage II method (default auto, as the graph)")  # fmt: skip
    parser.add_argument("--out", type=Path, default=repo_root() / "docs" / "results",
                        help="folder for camera_motion.md / .json")  # fmt: skip


def _angle_deg(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    d = np.einsum("...ji,...jk->...ik", A, B)
    c = np.clip((np.trace(d, axis1=-2, axis2=-1) - 1) / 2, -1.0, 1.0)
    return np.asarray(np.degrees(np.arccos(c)))


def _read(bag: Path, max_frames: int) -> tuple[list[np.ndarray], list[int], Any, np.ndarray]:
    from glamr_core import bagio, imageconv, msgconv
    from glamr_core.errors import BagError

    images: list[np.ndarray] = []
    stamps: list[int] = []
    gts: list[np.ndarray] = []
    K = None
    with bagio.BagReader(bag) as r:
        topics = [t for t in ("/camera/image_raw/compressed", "/camera/image_raw") if t in r.topics]
        if not topics or "/gt/camera_pose" not in r.topics:
            raise BagError(f"{bag}: needs an image topic and /gt/camera_pose (make it with "
                           "glamr make-bag --pan-amp ...)")  # fmt: skip
        want = [topics[0], "/gt/camera_pose"] + (
            ["/camera/camera_info"] if "/camera/camera_info" in r.topics else []
        )
        for m in r.messages(want):
            msg = r.deserialize(m)
            if m.topic == "/gt/camera_pose":
                gts.append(msgconv.pose_stamped_to_matrix(msg)[:3, :3])
            elif m.topic == "/camera/camera_info":
                K = K or msgconv.camera_info_to_intrinsics(msg)
            elif len(images) < max_frames or max_frames <= 0:
                if m.topic.endswith("compressed"):
                    images.append(imageconv.compressed_to_array(msg, "rgb8"))
                else:
                    px = imageconv.image_to_array(msg)
                    images.append(imageconv.convert_color(px, str(msg.encoding), "rgb8"))
                stamps.append(msgconv.stamp_ns_of(msg))
    n = len(images)
    return images, stamps, K, np.stack(gts[:n])


def _stage4_row(name: str, frames: list[Any], gt: np.ndarray, fn: Any) -> dict[str, Any]:
    from glamr_core.report import camera_rotation_errors

    t0 = time.perf_counter()
    out = fn(frames)
    secs = time.perf_counter() - t0
    T = np.stack([f.T_world_cam for f in out])
    err = camera_rotation_errors(list(T), list(gt[: len(T)]))
    c = T[:, :3, 3]
    return {
        "method": name, "frames": len(out),
        "rotation_error_median_deg": float(np.median(err)),
        "rotation_error_max_deg": float(err.max()),
        "centre_travel_max_m": float(np.linalg.norm(c - c[0], axis=1).max()),
        "seconds": secs,
    }  # fmt: skip


def run(args: argparse.Namespace) -> int:
    import cv2
    import torch

    from glamr_core.config import GlamrConfig, apply_overrides, describe_text
    from glamr_core.optimizer.config import EnergyWeights
    from glamr_core.perception.camera_motion import CameraMotionEstimator
    from glamr_core.perception.stage1 import Stage1
    from glamr_core.stages import StreamingChain, run_batch

    torch.set_num_threads(1)
    cv2.setNumThreads(1)
    images, stamps, K, gt = _read(args.bag, args.max_frames)
    # the node graph's configuration (GlamrConfig defaults with --param / --infiller)
    base = apply_overrides(GlamrConfig(), list(args.param) + (
        [f"infiller.method:={args.infiller}"] if args.infiller != "auto" else []))  # fmt: skip
    stage1 = Stage1(base.tracker_hmr)
    est = CameraMotionEstimator()
    frames, wall, cpu = [], [], []
    load0 = os.getloadavg()[0]
    for i, (im, st) in enumerate(zip(images, stamps, strict=True)):
        f = stage1.step(im, st, i, K)
        t0, c0 = time.perf_counter(), time.process_time()
        f.camera_delta = est.step_frame(im, f)
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
        frames.append(f)
    load1 = os.getloadavg()[0]
    # estimator accuracy: per measurement (against the true rotation since the image it is
    # relative to: the previous one, or across a bridged gap the last measured one) and chained
    # (a gap filled with the true rotation)
    index = {s: i for i, s in enumerate(stamps)}
    ok = [t for t in range(1, len(frames)) if frames[t].camera_delta is not None]
    ref = {t: index[frames[t].camera_delta.prev_stamp_ns] for t in ok}  # type: ignore[union-attr]
    per = np.array([
        _angle_deg(gt[ref[t]].T @ gt[t], frames[t].camera_delta.rotation)  # type: ignore[union-attr]
        for t in ok
    ])  # fmt: skip
    acc = [np.eye(3)]
    for t in range(1, len(frames)):
        cd = frames[t].camera_delta
        acc.append(acc[ref[t]] @ cd.rotation if cd is not None else acc[-1] @ gt[t - 1].T @ gt[t])
    drift = _angle_deg(np.einsum("ji,tjk->tik", gt[0], gt), np.stack(acc))
    inliers = [frames[t].camera_delta.inliers for t in ok]  # type: ignore[union-attr]
    estimator = {
        "frames": len(frames), "estimates": len(ok),
        "missing": est.missing, "bridged": est.bridged,
        "per_frame_error_median_deg": float(np.median(per)),
        "per_frame_error_max_deg": float(per.max()),
        "chained_drift_end_deg": float(drift[-1]), "chained_drift_max_deg": float(drift.max()),
        "inliers_median": float(np.median(inliers)),
        "ms_wall_median": 1e3 * float(np.median(wall)),
        "ms_wall_p95": 1e3 * float(np.percentile(wall, 95)),
        "ms_cpu_median": 1e3 * float(np.median(cpu)),
        "load_average": [load0, load1],
    }  # fmt: skip
    no_vo = copy.deepcopy(frames)
    for f in no_vo:
        f.camera_delta = None

    def chain(weights: EnergyWeights, dof: Literal["auto", "free", "rotation_only"] | None = None,
              commit_measured: bool | None = None) -> Any:  # fmt: skip
        causal = base.optimizer.causal
        if commit_measured is not None:
            causal = replace(causal, commit_measured_rotation=commit_measured)
        o = replace(base.optimizer, weights=weights, causal=causal,
                    camera_dof=dof or base.optimizer.camera_dof)  # fmt: skip
        cfg = replace(base, optimizer=o)
        return lambda fr: StreamingChain(cfg).run(copy.deepcopy(fr))

    def batch(weights: EnergyWeights) -> Any:
        cfg = replace(base, optimizer=replace(base.optimizer, weights=weights))
        return lambda fr: run_batch(copy.deepcopy(fr), cfg).frames

    w = base.optimizer.weights
    variants: list[tuple[str, list[Any], Any]] = [
        ("causal, paper energy (no E_vo)", no_vo, chain(w)),
        ("causal + E_vo (default)", frames, chain(w)),
        ("causal + E_vo, commit_measured_rotation off (before session 12)", frames,
         chain(w, commit_measured=False)),
        ("causal + E_vo, camera_dof free", frames, chain(w, "free")),
        ("causal + E_vo, rotation_only", frames, chain(w, "rotation_only")),
    ] + [
        (f"causal + E_vo, lambda_vo = vo_hold_weight = {lam:.0e}", frames,
         chain(replace(w, lambda_vo=lam, vo_hold_weight=lam)))
        for lam in (1e9, 1e10, 1e11) if lam != w.lambda_vo or lam != w.vo_hold_weight
    ] + [
        ("causal + E_vo, lambda_vo = vo_hold_weight = 1e11, commit_measured_rotation off", frames,
         chain(replace(w, lambda_vo=1e11, vo_hold_weight=1e11), commit_measured=False)),
        ("causal + E_vo, no hold of committed cameras", frames,
         chain(replace(w, vo_hold_weight=0.0))),
    ]  # fmt: skip
    if not args.no_batch:
        variants += [
            ("batch, paper energy (no E_vo)", no_vo, batch(w)),
            ("batch + E_vo (default)", frames, batch(w)),
        ]
    rows = [_stage4_row(name, fr, gt, fn) for name, fr, fn in variants]
    bag = Path(args.bag).resolve()
    shown = bag.relative_to(repo_root()) if bag.is_relative_to(repo_root()) else bag
    cmd = "glamr bench-camera-motion " + " ".join(
        [str(shown)]
        + (["--max-frames", str(args.max_frames)] if args.max_frames else [])
        + (["--no-batch"] if args.no_batch else [])
        + (["--infiller", args.infiller] if args.infiller != "auto" else [])
        + [f"--param {p}" for p in args.param]
    )
    report = {"bag": str(args.bag), "estimator": estimator, "stage4": rows}
    e: dict[str, Any] = estimator
    md = [
        f"In process; load average {e['load_average'][0]:.1f} -> "
        f"{e['load_average'][1]:.1f} during stage I on the shared 2-core machine.", "",
        "Estimator (glamr_core.perception.camera_motion) against /gt/camera_pose:", "",
        "| frames | estimates | per-frame error median / max (deg) | chained drift end / max (deg) "
        "| inliers (median) | ms per frame wall median / p95 | ms CPU median | missing | bridged |",
        "|---|---|---|---|---|---|---|---|---|",
        f"| {e['frames']} | {e['estimates']} | {e['per_frame_error_median_deg']:.4f} / "
        f"{e['per_frame_error_max_deg']:.4f} | {e['chained_drift_end_deg']:.3f} / "
        f"{e['chained_drift_max_deg']:.3f} | {e['inliers_median']:.0f} | "
        f"{e['ms_wall_median']:.1f} / {e['ms_wall_p95']:.1f} | {e['ms_cpu_median']:.1f} | "
        f"{e['missing']} | {e['bridged']} |", "",
        "Stages II-IV (default stage II / III methods, as the graph runs them): camera rotation "
        "relative to the first frame against the ground truth, and the camera centre's travel "
        "(the true camera does not move):", "",
        "| stage IV | rotation error median (deg) | max (deg) | centre travel max (m) | s |",
        "|---|---|---|---|---|",
    ] + [
        f"| {r['method']} | {r['rotation_error_median_deg']:.2f} | "
        f"{r['rotation_error_max_deg']:.2f} | {r['centre_travel_max_m']:.1f} | {r['seconds']:.0f} |"
        for r in rows
    ]  # fmt: skip
    text = "\n".join(md) + "\n"
    print(text)
    config = {**vars(args), "configuration": describe_text(base)}
    write_report(args.out / "camera_motion", TITLE, text, report, command=cmd, config=config)
    return 0
