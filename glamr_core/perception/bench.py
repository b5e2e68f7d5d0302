"""Stage I benchmark on a video with hand-checked boxes: detection, identities, cost, 2D fit.

``python -m glamr_core.perception.bench [--run RUN.json] [--video V] [--gt GT.json]`` runs
Stage I over the video (or reads a run saved by ``glamr_core.perception.video``), prints one
table and writes ``docs/results/stage1_vtest.md`` and ``.json``:

- detection recall (IoU >= 0.5) for people >= 80 px tall and for all, precision;
- identity switches on the ground-truth identities over the whole video;
- CPU cost per person per frame (frame CPU time / visible people; one thread), median and
  p95, plus the wall-clock figures and the machine's load average during the run;
- median distance between the camera-frame SMPL's projected limb joints and the detected
  keypoints (the HMR's 2D fit).

``--spread RUN.json ...`` scores several saved runs of the same video (for example made with
``video --dither-seed N``) and writes one row per run with the spread over them
(``docs/results/stage1_vtest_spread.md``): how far the figures move under a perturbation the
size of a decoder's rounding.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
from pathlib import Path
from typing import Any

import numpy as np

from glamr_core.errors import InputDataError
from glamr_core.paths import data_file, repo_root
from glamr_core.perception.gt_tool import score
from glamr_core.perception.video import run_bag, run_video


def summarise(run: dict[str, Any], gt: dict[str, Any] | None) -> dict[str, Any]:
    det = score(run, gt, 80.0) if gt is not None else None
    per_person_cpu, per_person_wall, reproj = [], [], []
    for r in run["records"]:
        n = sum(1 for p in r["people"] if p["visible"])
        if n:
            per_person_cpu.append(r["cpu_ms"] / n)
            per_person_wall.append(r["ms"] / n)
        reproj += [p["reprojection_px"] for p in r["people"] if p["visible"]]
    cpu = np.array(per_person_cpu)
    wall = np.array(per_person_wall)
    total_cpu = sum(r["cpu_ms"] for r in run["records"])
    person_frames = sum(1 for r in run["records"] for p in r["people"] if p["visible"])
    rp = np.array(reproj)
    phases: dict[str, float] = {}
    for r in run["records"]:
        for k, v in r.get("phase_cpu_ms", {}).items():
            phases[k] = phases.get(k, 0.0) + v
    return {
        "detection": None if det is None else {k: v for k, v in det.items() if k != "switches"},
        "switches": None if det is None else det["switches"],
        "cost_ms_per_person_frame": {
            "cpu_median": float(np.median(cpu)),
            "cpu_p95": float(np.percentile(cpu, 95)),
            "cpu_amortised": total_cpu / max(person_frames, 1),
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
            "python": platform.python_version(),
        },
    }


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
                "tall_found": round(d["recall_tall"] * d["tall_boxes"]),
                "tall_boxes": d["tall_boxes"],
                "cpu_median": c["cpu_median"],
                "cpu_p95": c["cpu_p95"],
                "load_average_at_end": run["load_average"][0],
            }
        )
    keys = (*SPREAD_KEYS, "cpu_median", "cpu_p95")
    stats = {
        k: {f: float(g([r[k] for r in rows])) for f, g in (("min", np.min), ("median", np.median),
                                                              ("max", np.max))}
        for k in keys
    }  # fmt: skip
    return {"runs": rows, "spread": stats, "video": videos.pop()}


def spread_table(sp: dict[str, Any]) -> str:
    head = ("| run | dither seed | recall >= 80 px | precision | id switches (within window) "
            "| CPU ms / person-frame, median / p95 | load |")  # fmt: skip
    lines = [head, "|---|---|---|---|---|---|---|"]
    for r in sp["runs"]:
        seed = "none" if r["dither_seed"] is None else str(r["dither_seed"])
        lines.append(
            f"| {r['run']} | {seed} | {r['recall_tall']:.3f} ({r['tall_found']}/"
            f"{r['tall_boxes']}) | {r['precision']:.3f} | {r['id_switches']} "
            f"({r['id_switches_within_reid_window']}) | {r['cpu_median']:.1f} / "
            f"{r['cpu_p95']:.1f} | {r['load_average_at_end']:.2f} |"
        )
    st = sp["spread"]
    for f in ("min", "median", "max"):
        lines.append(
            f"| **{f}** | | {st['recall_tall'][f]:.3f} | {st['precision'][f]:.3f} | "
            f"{st['id_switches'][f]:.0f} ({st['id_switches_within_reid_window'][f]:.0f}) | "
            f"{st['cpu_median'][f]:.1f} / {st['cpu_p95'][f]:.1f} | |"
        )
    return "\n".join(lines)


def table(s: dict[str, Any]) -> str:
    d, c, r = s["detection"], s["cost_ms_per_person_frame"], s["reprojection_px"]
    rows: list[tuple[str, str]] = []
    if d is not None:
        rows += _detection_rows(d)
    rows += [
        ("CPU ms per person per frame, median / p95",
         f"{c['cpu_median']:.1f} / {c['cpu_p95']:.1f}"),
        ("CPU ms per person-frame, amortised", f"{c['cpu_amortised']:.1f}"),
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
        help="score several saved runs of the video (e.g. video --dither-seed N) against the "
        "ground truth: one row each and their min / median / max, written to --out (default "
        "docs/results/stage1_vtest_spread)",
    )
    args = parser.parse_args(argv)
    cmd = "python -m glamr_core.perception.bench " + " ".join(
        sys.argv[1:] if argv is None else argv
    )
    if args.spread is not None:
        gt_s = json.loads(args.gt.read_text())
        sp = spread([(f.stem, json.loads(f.read_text())) for f in args.spread], gt_s)
        sp["command"] = cmd.strip()
        text = spread_table(sp)
        _write(args.out or "stage1_vtest_spread", sp, f"{sp['video']}: spread over runs", text)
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
        run = run_bag(args.bag)
        gt = None
        if args.save_run is not None:
            args.save_run.write_text(json.dumps(run))
    else:
        video = args.video if args.video is not None else data_file("videos/vtest.avi")
        run = run_video(video, 10.0)
        if args.save_run is not None:
            args.save_run.write_text(json.dumps(run))
    s = summarise(run, gt)
    s["command"] = cmd.strip()
    text = table(s) + (
        f"\n\nIntrinsics from CameraInfo: {s['camera_info_used']}\n\n"
        f"Load average at the end of the run: {s['run']['load_average_at_end']}"
    )
    _write(args.out or "stage1_vtest", s, Path(run["video"]).name, text)
    return 0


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
