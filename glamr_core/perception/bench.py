"""Stage I benchmark on a video with hand-checked boxes: detection, identities, cost, 2D fit.

``python -m glamr_core.perception.bench [--run RUN.json] [--video V] [--gt GT.json]`` runs
Stage I over the video (or reads a run saved by ``glamr_core.perception.cli run``), prints one
table and writes ``docs/results/stage1_vtest.md`` and ``.json``:

- detection recall (IoU >= 0.5) for people >= 80 px tall and for all, precision;
- identity switches on the ground-truth identities over the whole video;
- CPU cost per person per frame (frame CPU time / visible people; one thread), median and
  p95, plus the wall-clock figures and the machine's load average during the run;
- median distance between the camera-frame SMPL's projected limb joints and the detected
  keypoints (the HMR's 2D fit).

``--spread RUN.json ...`` scores several saved runs of the same video (for example made with
``cli run --dither-seed N``) and writes one row per run with the spread over them
(``docs/results/stage1_vtest_spread.md``): how far the figures move under a perturbation the
size of a decoder's rounding.

``--ceiling`` asks, frame by frame with no tracking, which of Stage I's ways of finding a person
can find each ground-truth person at all (``docs/results/stage1_vtest_ceiling.md``): a coarse
(HOG) box over the whole frame checked as Stage I checks it, BlazePose's detector on square
crops centred on the true box, the landmark model on one upright ROI on the true box (the
lost-track search), and the best of a grid of ROIs around it. The grid needs the true box, so
it is a ceiling, not a method: it tells the landmark model's limit from the proposals' limit.

``--model-speed`` times one run of each model file on this machine, with its CPU's vector
extensions (``docs/results/stage1_model_speed.md``): the costs above scale with it, and the
int8 landmark model gains only where the CPU has int8 dot-product instructions.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from glamr_core.errors import InputDataError
from glamr_core.paths import data_file, repo_root
from glamr_core.perception.cli import add_landmark_model_argument, stage1_config
from glamr_core.perception.detector import POSE_DETECTOR_MODELS
from glamr_core.perception.gt_tool import match_boxes, score
from glamr_core.perception.landmarks import LANDMARK_MODELS, PoseRoi
from glamr_core.perception.models import (
    DerivedModelFile,
    ModelFile,
    load_interpreter,
)
from glamr_core.perception.seams import PersonKeypoints
from glamr_core.perception.stage1 import Stage1, Stage1Config, person_box
from glamr_core.perception.tracker import iou_matrix
from glamr_core.perception.video import iter_frames, run_bag, run_video
from glamr_core.types import FloatArray

# --ceiling's ROI grid around a true box: centre offsets (x height), vertical offsets of the
# ROI centre from 0.5 height below the top (x height), ROI sides (x height): 105 ROIs
CEILING_GRID = (
    (-0.15, -0.1, -0.05, 0.0, 0.05, 0.1, 0.15),
    (-0.05, 0.0, 0.05),
    (1.1, 1.2, 1.35, 1.5, 1.7),
)
CEILING_CROPS = (1.3, 1.6, 1.8)  # detector crop sides (x height): crop_scale, track, retry
CEILING_PATHS = ("hog_check", "detector_crop", "box_roi", "any_of_those", "roi_grid")


def summarise(run: dict[str, Any], gt: dict[str, Any] | None) -> dict[str, Any]:
    det = score(run, gt, 80.0) if gt is not None else None
    det_held = score(run, gt, 80.0, count_held=True) if gt is not None else None
    per_person_cpu, per_person_wall, per_visible_cpu, reproj = [], [], [], []
    for r in run["records"]:
        # the people Stage I tracks in the frame: found, or held by the landmark schedule
        # (reported without fresh keypoints; older runs have no "held")
        n = sum(1 for p in r["people"] if p["visible"] or p.get("held", False))
        nv = sum(1 for p in r["people"] if p["visible"])
        if n:
            per_person_cpu.append(r["cpu_ms"] / n)
            per_person_wall.append(r["ms"] / n)
        if nv:
            per_visible_cpu.append(r["cpu_ms"] / nv)
        reproj += [p["reprojection_px"] for p in r["people"] if p["visible"]]
    cpu = np.array(per_person_cpu)
    wall = np.array(per_person_wall)
    vis_cpu = np.array(per_visible_cpu)
    total_cpu = sum(r["cpu_ms"] for r in run["records"])
    person_frames = sum(
        1 for r in run["records"] for p in r["people"] if p["visible"] or p.get("held", False)
    )
    visible_frames = sum(1 for r in run["records"] for p in r["people"] if p["visible"])
    rp = np.array(reproj)
    phases: dict[str, float] = {}
    for r in run["records"]:
        for k, v in r.get("phase_cpu_ms", {}).items():
            phases[k] = phases.get(k, 0.0) + v
    return {
        "detection": None if det is None else {k: v for k, v in det.items() if k != "switches"},
        "switches": None if det is None else det["switches"],
        # the same scoring with the boxes of held tracks (the filter's prediction on frames
        # the landmark schedule skipped) counted as reported boxes
        "detection_with_held": (
            None if det_held is None else {k: v for k, v in det_held.items() if k != "switches"}
        ),
        "cost_ms_per_person_frame": {
            # per person tracked (visible or held) in the frame; before the landmark schedule
            # every tracked person was visible, so this is the figure of earlier rounds
            "cpu_median": float(np.median(cpu)),
            "cpu_p95": float(np.percentile(cpu, 95)),
            "cpu_amortised": total_cpu / max(person_frames, 1),
            # per person visible (found with fresh keypoints) in the frame
            "cpu_median_per_visible": float(np.median(vis_cpu)) if len(vis_cpu) else 0.0,
            "cpu_p95_per_visible": float(np.percentile(vis_cpu, 95)) if len(vis_cpu) else 0.0,
            "visible_person_frames": visible_frames,
            "wall_median": float(np.median(wall)),
            "wall_p95": float(np.percentile(wall, 95)),
            "frames_with_people": len(cpu),
            "person_frames": person_frames,
            # Stage1.timings summed over the run / person-frames (empty for older runs)
            "phases": {k: v / max(person_frames, 1) for k, v in phases.items()},
        },
        "reprojection_px": {
            "median": float(np.median(rp)),
            "p90": float(np.percentile(rp, 90)),
            "person_frames": len(rp),
        },
        "camera_info_used": run.get("camera_info_used", False),
        "run": {
            "video": run["video"],
            "frames": run["frames"],
            "load_average_at_end": run["load_average"],
            "versions": run.get("versions", {}),  # older run records lack them
        },
    }


def _versions_text(versions: dict[str, str]) -> str:
    if not versions:
        return "not recorded in the run"
    return ", ".join(f"{k} {v}" for k, v in versions.items())


def fit_work_costs(runs: list[dict[str, Any]]) -> dict[str, float]:
    """Least-squares fit of each frame's CPU ms to its work counts (``Stage1.work``, in the
    records' ``work``) and visible people, over saved runs: the numbers behind
    ``stage1.WorkCosts``. Returns frame_ms, landmark_ms, detector_ms, hog_ms_per_kpx,
    person_ms, the median absolute residual (ms per frame) and the frame count."""
    rows, y = [], []
    for run in runs:
        for r in run["records"]:
            w = r.get("work")
            if w is None:
                continue
            n = sum(1 for p in r["people"] if p["visible"])
            rows.append([1.0, w["landmark"], w["detector"], w["hog_kpx"], n])
            y.append(r["cpu_ms"])
    if len(rows) < 5:
        raise InputDataError(
            f"fit_work_costs needs runs with per-frame work counts, got {len(rows)} frames "
            "(runs saved before the counts were recorded have none)"
        )
    a, b = np.asarray(rows), np.asarray(y)
    coef = np.linalg.lstsq(a, b, rcond=None)[0]
    names = ("frame_ms", "landmark_ms", "detector_ms", "hog_ms_per_kpx", "person_ms")
    out = {k: float(v) for k, v in zip(names, coef, strict=True)}
    out["median_abs_residual_ms"] = float(np.median(np.abs(b - a @ coef)))
    out["frames"] = float(len(b))
    return out


SPREAD_KEYS = ("recall_tall", "precision", "id_switches", "id_switches_within_reid_window")


def spread(runs: list[tuple[str, dict[str, Any]]], gt: dict[str, Any]) -> dict[str, Any]:
    """Each run's detection, identity and cost figures against ``gt``, and the min / median /
    max of each over the runs. runs: (name, saved run) pairs of the same video."""
    if not runs:
        raise InputDataError("--spread needs at least one saved run")
    videos = {Path(r["video"]).name for _, r in runs}
    if len(videos) > 1:
        raise InputDataError(f"--spread runs must be of one video, got {sorted(videos)}")
    rows = []
    for name, run in runs:
        s = summarise(run, gt)
        d, c = s["detection"], s["cost_ms_per_person_frame"]
        rows.append(
            {
                "run": name,
                "dither_seed": run.get("dither_seed"),
                **{k: d[k] for k in SPREAD_KEYS},
                "recall_tall_with_held": s["detection_with_held"]["recall_tall"],
                "precision_with_held": s["detection_with_held"]["precision"],
                "tall_found": round(d["recall_tall"] * d["tall_boxes"]),
                "tall_found_with_held": round(
                    s["detection_with_held"]["recall_tall"] * d["tall_boxes"]
                ),
                "held_share": 1.0 - c["visible_person_frames"] / max(c["person_frames"], 1),
                "tall_boxes": d["tall_boxes"],
                "cpu_median": c["cpu_median"],
                "cpu_p95": c["cpu_p95"],
                "load_average_at_end": run["load_average"][0],
                "versions": run.get("versions", {}),
            }
        )
    keys = (*SPREAD_KEYS, "recall_tall_with_held", "precision_with_held", "cpu_median",
            "cpu_p95")  # fmt: skip
    stats = {
        k: {f: float(g([r[k] for r in rows])) for f, g in (("min", np.min), ("median", np.median),
                                                              ("max", np.max))}
        for k in keys
    }  # fmt: skip
    return {"runs": rows, "spread": stats, "video": videos.pop()}


def spread_table(sp: dict[str, Any]) -> str:
    head = ("| run | dither seed | recall >= 80 px | precision | recall, held boxes counted "
            "| precision, held boxes counted | id switches (within window) | held share "
            "| CPU ms / person-frame, median / p95 | load |")  # fmt: skip
    lines = [head, "|---|---|---|---|---|---|---|---|---|---|"]
    for r in sp["runs"]:
        seed = "none" if r["dither_seed"] is None else str(r["dither_seed"])
        lines.append(
            f"| {r['run']} | {seed} | {r['recall_tall']:.3f} ({r['tall_found']}/"
            f"{r['tall_boxes']}) | {r['precision']:.3f} | {r['recall_tall_with_held']:.3f} "
            f"({r['tall_found_with_held']}/{r['tall_boxes']}) | "
            f"{r['precision_with_held']:.3f} | {r['id_switches']} "
            f"({r['id_switches_within_reid_window']}) | {r['held_share']:.2f} | "
            f"{r['cpu_median']:.1f} / {r['cpu_p95']:.1f} | {r['load_average_at_end']:.2f} |"
        )
    st = sp["spread"]
    for f in ("min", "median", "max"):
        lines.append(
            f"| **{f}** | | {st['recall_tall'][f]:.3f} | {st['precision'][f]:.3f} | "
            f"{st['recall_tall_with_held'][f]:.3f} | {st['precision_with_held'][f]:.3f} | "
            f"{st['id_switches'][f]:.0f} ({st['id_switches_within_reid_window'][f]:.0f}) | | "
            f"{st['cpu_median'][f]:.1f} / {st['cpu_p95'][f]:.1f} | |"
        )
    lines += ["", "Person-frames: the people Stage I tracks in a frame, found (visible) or held "
              "by the landmark schedule (reported without fresh keypoints; held share = their "
              "fraction). Held boxes counted: the held tracks' predicted boxes scored as "
              "reported boxes."]  # fmt: skip
    sets = sorted({_versions_text(r["versions"]) for r in sp["runs"]})
    lines += ["", *(f"Software: {v}" for v in sets)]
    return "\n".join(lines)


def table(s: dict[str, Any]) -> str:
    d, c, r = s["detection"], s["cost_ms_per_person_frame"], s["reprojection_px"]
    rows: list[tuple[str, str]] = []
    if d is not None:
        rows += _detection_rows(d)
    dh = s.get("detection_with_held")
    if dh is not None:
        rows += [
            ("recall >= 80 px / precision, held boxes counted",
             f"{dh['recall_tall']:.3f} / {dh['precision']:.3f}"),
        ]  # fmt: skip
    rows += [
        ("CPU ms per person per frame, median / p95",
         f"{c['cpu_median']:.1f} / {c['cpu_p95']:.1f}"),
        ("CPU ms per person-frame, amortised", f"{c['cpu_amortised']:.1f}"),
        ("person-frames (visible + held) / visible",
         f"{c['person_frames']} / {c.get('visible_person_frames', c['person_frames'])}"),
        ("CPU ms per visible person per frame, median / p95",
         f"{c.get('cpu_median_per_visible', c['cpu_median']):.1f} / "
         f"{c.get('cpu_p95_per_visible', c['cpu_p95']):.1f}"),
    ]  # fmt: skip
    if c.get("phases"):
        rows.append(
            ("  of which (per person-frame)",
             ", ".join(f"{k} {v:.1f}" for k, v in c["phases"].items())),
        )  # fmt: skip
    rows += [
        ("wall ms per person per frame, median / p95",
         f"{c['wall_median']:.1f} / {c['wall_p95']:.1f}"),
        ("SMPL limb joints -> keypoints, median / p90 px",
         f"{r['median']:.2f} / {r['p90']:.2f} ({r['person_frames']} person-frames)"),
    ]  # fmt: skip
    w = max(len(a) for a, _ in rows)
    lines = [f"| {'metric'.ljust(w)} | value |", f"|{'-' * (w + 2)}|-------|"]
    lines += [f"| {a.ljust(w)} | {b} |" for a, b in rows]
    return "\n".join(lines)


def _detection_rows(d: dict[str, Any]) -> list[tuple[str, str]]:
    win = f"{d['reid_window_s']:.0f} s"
    return [
        ("detection recall, people >= 80 px (IoU >= 0.5)",
         f"{d['recall_tall']:.3f} ({d['tall_boxes']} boxes)"),
        ("detection recall, all annotated people",
         f"{d['recall_all']:.3f} ({d['all_boxes']} boxes)"),
        ("precision (all reported boxes on GT frames)",
         f"{d['precision']:.3f} ({d['false_positives']} FP)"),
        ("identity switches, GT identities, whole video",
         f"{d['id_switches']} ({d['gt_identities']} identities)"),
        (f"  of which within the re-id window ({win})",
         f"{d['id_switches_within_reid_window']}"),
        ("track ids created over the video", f"{d['track_ids_in_run']}"),
    ]  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", type=Path, default=None, help="a saved run (skips Stage I)")
    parser.add_argument(
        "--bag",
        type=Path,
        default=None,
        help="an image bag instead (no ground truth: cost, 2D fit)",
    )
    parser.add_argument("--video", type=Path, default=None, help="default: shared vtest.avi")
    parser.add_argument("--gt", type=Path, default=repo_root() / "tests" / "data" / "vtest_gt.json")
    parser.add_argument("--save-run", type=Path, default=None)
    parser.add_argument(
        "--out",
        type=Path,
        default=None,
        help="results path without suffix (.md and .json are written); default "
        "docs/results/stage1_vtest, or stage1_vtest_spread with --spread",
    )
    parser.add_argument(
        "--fit-costs",
        type=Path,
        nargs="+",
        default=None,
        metavar="RUN",
        help="fit stage1.WorkCosts to saved runs (frame CPU time against the work counts), "
        "print it and exit",
    )
    parser.add_argument(
        "--spread",
        type=Path,
        nargs="+",
        default=None,
        metavar="RUN",
        help="score several saved runs of the video (e.g. cli run --dither-seed N) against the "
        "ground truth: one row each and their min / median / max, written to --out (default "
        "docs/results/stage1_vtest_spread)",
    )
    parser.add_argument(
        "--ceiling",
        action="store_true",
        help="which ways of finding a person can find each ground-truth person at all, frame "
        "by frame without tracking (about 1 min here); written to --out (default "
        "docs/results/stage1_vtest_ceiling)",
    )
    parser.add_argument(
        "--model-speed",
        action="store_true",
        help="CPU ms per run of each model file (landmarks float / int8mid, detector), one "
        "thread, and the CPU's vector extensions: how this machine compares (seconds); "
        "written to --out (default docs/results/stage1_model_speed)",
    )
    add_landmark_model_argument(parser)
    args = parser.parse_args(argv)
    config = stage1_config(args)
    cmd = "python -m glamr_core.perception.bench " + " ".join(
        sys.argv[1:] if argv is None else argv
    )
    if args.model_speed:
        ms = model_speed(config.model_dir)
        ms["command"] = cmd.strip()
        _write(args.out or "stage1_model_speed", ms, "this machine: model run costs",
               model_speed_table(ms))  # fmt: skip
        return 0
    if args.spread is not None:
        gt_s = json.loads(args.gt.read_text())
        sp = spread([(f.stem, json.loads(f.read_text())) for f in args.spread], gt_s)
        sp["command"] = cmd.strip()
        text = spread_table(sp)
        _write(args.out or "stage1_vtest_spread", sp, f"{sp['video']}: spread over runs", text)
        return 0
    if args.ceiling:
        video = args.video if args.video is not None else data_file("videos/vtest.avi")
        cl = ceiling(video, json.loads(args.gt.read_text()), config)
        cl["landmark_model"] = args.landmark_model
        cl["command"] = cmd.strip()
        title = f"{video.name}: what can be found ({args.landmark_model} landmark model)"
        _write(args.out or "stage1_vtest_ceiling", cl, title,
               ceiling_table(cl))  # fmt: skip
        return 0
    if args.fit_costs is not None:
        fit = fit_work_costs([json.loads(f.read_text()) for f in args.fit_costs])
        print("\n".join(f"{k:24s} {v:10.3f}" for k, v in fit.items()))
        return 0
    gt: dict[str, Any] | None = json.loads(args.gt.read_text())
    if args.run is not None:
        run = json.loads(args.run.read_text())
        if "camera_info_used" in run:
            gt = None
    elif args.bag is not None:
        run = run_bag(args.bag, config=config)
        gt = None
        if args.save_run is not None:
            args.save_run.write_text(json.dumps(run))
    else:
        video = args.video if args.video is not None else data_file("videos/vtest.avi")
        run = run_video(video, 10.0, config=config)
        if args.save_run is not None:
            args.save_run.write_text(json.dumps(run))
    s = summarise(run, gt)
    s["command"] = cmd.strip()
    text = table(s) + (
        f"\n\nIntrinsics from CameraInfo: {s['camera_info_used']}\n\n"
        f"Load average at the end of the run: {s['run']['load_average_at_end']}\n\n"
        f"Software: {_versions_text(s['run']['versions'])}"
    )
    _write(args.out or "stage1_vtest", s, Path(run["video"]).name, text)
    return 0


def ceiling(
    video: Path,
    gt: dict[str, Any],
    config: Stage1Config | None = None,
    grid: tuple[tuple[float, ...], ...] = CEILING_GRID,
    min_height: float = 80.0,
) -> dict[str, Any]:
    """For each ground-truth person at least ``min_height`` tall (not flagged occluded), on
    each annotated frame alone: which ways of finding people (see the module docstring) give
    landmarks (pose flag >= ``min_pose_score``) whose person box matches theirs. Per frame and
    way, all the person boxes the way gave are assigned one-to-one to all the frame's true
    boxes at IoU >= 0.5, as ``gt_tool.score`` does (one skeleton over two people counts for
    one of them only). Returns per-way counts, each person's best IoU per way, and the people
    none of the real ways finds."""
    stage = Stage1(config)
    want = {int(f) for f in gt["frames"]}
    rows: list[dict[str, Any]] = []
    found = dict.fromkeys(CEILING_PATHS, 0)
    for i, bgr in enumerate(iter_frames(video, max(want) + 1)):
        if i not in want:
            continue
        rgb = np.ascontiguousarray(bgr[:, :, ::-1])
        g = gt["frames"][str(i)]
        gb = np.array([p["box"] for p in g], dtype=float).reshape(-1, 4)
        tall = np.array(
            [p["box"][3] - p["box"][1] >= min_height and not p.get("occluded", False) for p in g],
            dtype=bool,
        )
        if not tall.any():
            continue
        coarse, _ = stage.coarse.detect(bgr, None)
        boxes: dict[str, list[FloatArray]] = {k: [] for k in CEILING_PATHS}
        boxes["hog_check"] = _person_boxes(stage, [stage._check_coarse_box(rgb, b, [])[0]
                                                   for b in coarse])  # fmt: skip
        for j in np.flatnonzero(tall):
            for k, v in _ceiling_person(stage, rgb, gb[j], grid).items():
                boxes[k] += v
        boxes["any_of_those"] = boxes["hog_check"] + boxes["detector_crop"] + boxes["box_roi"]
        boxes["roi_grid"] += boxes["box_roi"]
        arrays = {k: np.array(v).reshape(-1, 4) for k, v in boxes.items()}
        matched = {k: set(match_boxes(gb, arrays[k])) for k in CEILING_PATHS}
        for k in CEILING_PATHS:
            found[k] += sum(1 for j in matched[k] if tall[j])
        for j in np.flatnonzero(tall):
            rows.append({
                "frame": i, "id": g[j]["id"], "height": float(gb[j, 3] - gb[j, 1]),
                "best_iou": {k: float(iou_matrix(gb[j][None], a).max(initial=0.0))
                             for k, a in arrays.items()},
                "found": [k for k in CEILING_PATHS if j in matched[k]],
            })  # fmt: skip
    return {
        "video": str(video),
        "people": len(rows),
        "found": found,
        "recall": {k: v / max(len(rows), 1) for k, v in found.items()},
        "grid_rois": len(grid[0]) * len(grid[1]) * len(grid[2]),
        "missed_by_every_real_way": [
            {"frame": r["frame"], "id": r["id"], "best_iou": r["best_iou"]}
            for r in rows
            if "any_of_those" not in r["found"]
        ],
        "rows": rows,
    }


def _person_boxes(stage: Stage1, lms: list[PersonKeypoints | None]) -> list[FloatArray]:
    c = stage.config
    return [person_box(lm, c.box_pad) for lm in lms
            if lm is not None and lm.score >= c.min_pose_score]  # fmt: skip


def _ceiling_person(
    stage: Stage1, rgb: np.ndarray, box: FloatArray, grid: tuple[tuple[float, ...], ...]
) -> dict[str, list[FloatArray]]:
    """The person boxes that the person-centred ways of :func:`ceiling` give around the true
    ``box`` (4,)."""
    h = float(box[3] - box[1])
    cx, cy = float(box[0] + box[2]) / 2, float(box[1] + box[3]) / 2

    model = stage.keypoint_model

    def at(dx: float, dy: float, side: float) -> PersonKeypoints:
        roi = PoseRoi(cx + dx * h, float(box[1]) + (0.5 + dy) * h, side * h, 0.0)
        return model.run(rgb, roi)

    dets = [d for k in CEILING_CROPS for d in model.detect_crop(rgb, cx, cy, k * h)]
    rois = [(dx, dy, side) for dx in grid[0] for dy in grid[1] for side in grid[2]]
    return {
        "detector_crop": _person_boxes(
            stage, [model.run(rgb, model.roi_from_detection(d)) for d in dets]
        ),
        "box_roi": _person_boxes(stage, [stage._landmarks_in_box(rgb, box, loose=False)]),
        "roi_grid": _person_boxes(stage, [at(*r) for r in rois]),
    }


def ceiling_table(cl: dict[str, Any]) -> str:
    what = {
        "hog_check": "a HOG box (whole frame) checked as Stage I checks it",
        "detector_crop": "BlazePose's detector on crops of "
        + " / ".join(f"{s:g}" for s in CEILING_CROPS) + " x height on the true box",
        "box_roi": "the landmark model on one upright ROI on the true box (1.35 x height)",
        "any_of_those": "any of the three above",
        "roi_grid": f"the best of {cl['grid_rois']} ROIs around the true box (needs the truth)",
    }
    lines = ["| way of finding the person (one frame, no tracking) | found | recall |",
             "|---|---|---|"]  # fmt: skip
    for k in CEILING_PATHS:
        lines.append(f"| {what[k]} | {cl['found'][k]} / {cl['people']} | {cl['recall'][k]:.3f} |")
    missed = ", ".join(f"{m['frame']} {m['id']}" for m in cl["missed_by_every_real_way"])
    return "\n".join(lines) + f"\n\nFound by none of the first three: {missed or 'none'}"


def cpu_facts() -> dict[str, Any]:
    """The CPU's name and the vector extensions that decide XNNPACK's kernels (int8 gains
    most with AVX-512 VNNI or AVX-VNNI; with AVX2 alone int8mid is about as fast as float)."""
    name, flags = platform.processor() or platform.machine(), set()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name") and ":" in line:
                name = line.split(":", 1)[1].strip()
            elif line.startswith("flags") and ":" in line:
                flags = set(line.split(":", 1)[1].split())
                break
    except OSError:
        pass
    isa = [f for f in ("avx2", "fma", "avx512f", "avx512_vnni", "avx_vnni", "amx_int8")
           if f in flags]  # fmt: skip
    return {"cpu": name, "isa": isa, "cores": os.cpu_count()}


def model_speed(model_dir: Path | None = None, runs: int = 100) -> dict[str, Any]:
    """CPU ms per ``invoke`` of each model file Stage I runs, one thread, on a fixed input:
    what one landmark or detector run costs on this machine, whatever the video."""
    rng = np.random.default_rng(0)
    files: dict[str, ModelFile | DerivedModelFile] = {
        f"landmarks ({k})": m for k, m in LANDMARK_MODELS.items()
    }
    files.update({f"detector ({k})": m for k, m in POSE_DETECTOR_MODELS.items()})
    rows = []
    for label, model in files.items():
        interp = load_interpreter(model, model_dir, num_threads=1)
        inp = interp.get_input_details()[0]
        interp.set_tensor(inp["index"], rng.random(inp["shape"], dtype=np.float32))
        interp.invoke()  # first run allocates and packs the weights
        times = []
        for _ in range(runs):
            c0 = time.process_time()
            interp.invoke()
            times.append(1000.0 * (time.process_time() - c0))
        rows.append({"model": label, "file": model.name, "runs": runs,
                     "cpu_ms_median": float(np.median(times)),
                     "cpu_ms_p90": float(np.percentile(times, 90))})  # fmt: skip
    return {"models": rows, **cpu_facts(), "load_average_at_end": os.getloadavg()[0]}


def model_speed_table(ms: dict[str, Any]) -> str:
    lines = ["| model file | CPU ms per run, median / p90 |", "|---|---|"]
    lines += [f"| {r['model']}: {r['file']} | {r['cpu_ms_median']:.2f} / {r['cpu_ms_p90']:.2f} |"
              for r in ms["models"]]  # fmt: skip
    isa = ", ".join(ms["isa"]) or "no AVX2"
    cpu = f"CPU: {ms['cpu']} ({ms['cores']} cores; {isa}); load {ms['load_average_at_end']:.2f}"
    return "\n".join([*lines, "", cpu])


def _write(out: Path | str, doc: dict[str, Any], title: str, text: str) -> None:
    """Print ``text``; write ``doc`` to OUT.json and a page with ``text`` to OUT.md (a bare
    name: under docs/results)."""
    print(text)
    path = repo_root() / "docs" / "results" / out if isinstance(out, str) else out
    path.parent.mkdir(parents=True, exist_ok=True)
    path.with_suffix(".json").write_text(json.dumps(doc, indent=1))
    path.with_suffix(".md").write_text(
        f"# Stage I on {title}\n\nCommand: `{doc['command']}`\n\n{text}\n"
    )


if __name__ == "__main__":
    raise SystemExit(main())
