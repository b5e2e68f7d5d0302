"""Hand-checked person boxes on video frames: seed, draw, check, score.

Workflow used for ``tests/data/vtest_gt.json`` (see docs/stage1.md):

1. ``seed VIDEO --frames 0:795:30 --out draft.json``: draft boxes that do not depend on the
   tracker (HOG at 2x upscale, refined by BlazePose where it fires).
2. ``draw VIDEO GT.json --outdir DIR``: each frame as a PNG with the draft boxes, their index and
   id, and pixel rulers every 50 px on the borders; ``--zoom x0,y0,x1,y1`` writes a 3x crop with a
   10 px grid for reading coordinates off the image.
3. A person edits the JSON by eye: deletes wrong boxes, fixes loose ones, adds missed people,
   gives each person one id for the whole video; then draws again to check.
4. ``score RUN.json GT.json``: recall / precision at IoU >= 0.5 (people >= ``--min-height`` px)
   and identity switches between consecutive ground-truth frames.

Box: [xmin, ymin, xmax, ymax] px, from the top of the head to the soles, arms included.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from scipy.optimize import linear_sum_assignment

from glamr_core.perception.detector import HogConfig, HogPeopleDetector
from glamr_core.perception.tracker import iou_matrix
from glamr_core.perception.video import iter_frames, read_frames
from glamr_core.types import FloatArray


def parse_frames(spec: str) -> list[int]:
    """ "a:b:s" or "1,5,9"."""
    if ":" in spec:
        a, b, s = (int(x) for x in spec.split(":"))
        return list(range(a, b, s))
    return [int(x) for x in spec.split(",")]


def seed(frames: list[int], video: Path) -> dict[str, Any]:
    """Draft boxes, independent of the tracker: HOG at 2x upscale, each box checked by
    BlazePose's detector on a crop and replaced by the landmark extent when that succeeds
    (``"id": "lm"``), else kept as the raw HOG box (``"id": "hog"``)."""
    from glamr_core.perception.stage1 import Stage1, person_box

    stage = Stage1()
    hog = HogPeopleDetector(
        HogConfig(window="inria", upscale=2.0, scale=1.05, hit_threshold=0.0, gray=False)
    )
    wanted = set(frames)
    out: dict[str, Any] = {"video": video.name, "frames": {}}
    for i, bgr in enumerate(iter_frames(video, max(frames) + 1)):
        if i not in wanted:
            continue
        rgb = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
        people: list[dict[str, Any]] = []
        boxes, _ = hog.detect(bgr)
        for b in boxes:
            h = b[3] - b[1]
            lm = stage._detect_then_landmarks(rgb, (b[0] + b[2]) / 2, (b[1] + b[3]) / 2, 1.3 * h)
            box = person_box(lm, stage.config.box_pad) if lm is not None else b
            known = np.array([p["box"] for p in people], dtype=float).reshape(-1, 4)
            if len(known) and iou_matrix(box[None], known).max() > 0.4:
                continue
            people.append(
                {"id": "lm" if lm is not None else "hog", "box": [round(float(v)) for v in box]}
            )
        out["frames"][str(i)] = people
    return out


def draw(
    video: Path, gt: dict[str, Any], outdir: Path, zoom: list[int] | None, scale: int = 3
) -> list[Path]:
    frames_needed = [int(f) for f in gt["frames"]]
    all_frames = read_frames(video, max(frames_needed) + 1)
    outdir.mkdir(parents=True, exist_ok=True)
    written = []
    for fs, people in gt["frames"].items():
        img = all_frames[int(fs)].copy()
        h, w = img.shape[:2]
        for x in range(0, w, 50):
            cv2.line(img, (x, 0), (x, 6), (255, 255, 255), 1)
            cv2.putText(img, str(x), (x + 1, 16), cv2.FONT_HERSHEY_PLAIN, 0.7, (255, 255, 255), 1)
        for y in range(0, h, 50):
            cv2.line(img, (0, y), (6, y), (255, 255, 255), 1)
            cv2.putText(img, str(y), (8, y + 4), cv2.FONT_HERSHEY_PLAIN, 0.7, (255, 255, 255), 1)
        for i, p in enumerate(people):
            b = [int(v) for v in p["box"]]
            col = (0, 0, 255) if p["id"] == "hog" else (0, 255, 0)
            cv2.rectangle(img, (b[0], b[1]), (b[2], b[3]), col, 1)
            cv2.putText(
                img, f"{i}:{p['id']}", (b[0], b[1] - 3), cv2.FONT_HERSHEY_PLAIN, 0.8, col, 1
            )
        if zoom is not None:
            x0, y0, x1, y1 = zoom
            crop = cv2.resize(
                img[y0:y1, x0:x1], None, fx=scale, fy=scale, interpolation=cv2.INTER_LINEAR
            )
            for x in range((x0 // 10 + 1) * 10, x1, 10):
                c = (255, 255, 0) if x % 50 == 0 else (90, 90, 90)
                cv2.line(crop, (scale * (x - x0), 0), (scale * (x - x0), crop.shape[0]), c, 1)
            for y in range((y0 // 10 + 1) * 10, y1, 10):
                c = (255, 255, 0) if y % 50 == 0 else (90, 90, 90)
                cv2.line(crop, (0, scale * (y - y0)), (crop.shape[1], scale * (y - y0)), c, 1)
            img = crop
        p = outdir / f"frame_{int(fs):04d}.png"
        cv2.imwrite(str(p), img)
        written.append(p)
    return written


def match_boxes(gt_boxes: FloatArray, boxes: FloatArray, iou: float = 0.5) -> dict[int, int]:
    """One-to-one assignment of ``boxes`` (M, 4) to ``gt_boxes`` (N, 4) that maximises the
    total IoU (Hungarian); the pairs at IoU >= ``iou``, as {gt row: box row}."""
    m = iou_matrix(gt_boxes, boxes)
    rows, cols = linear_sum_assignment(-m) if m.size else ([], [])
    return {int(r): int(c) for r, c in zip(rows, cols, strict=True) if m[r, c] >= iou}


def score(
    run: dict[str, Any],
    gt: dict[str, Any],
    min_height: float,
    iou: float = 0.5,
    reid_window_s: float = 5.0,
    count_held: bool = False,
) -> dict[str, Any]:
    """Recall / precision of visible boxes at IoU >= iou, and identity switches.
    ``count_held``: also score the boxes of tracks held by the landmark schedule (reported
    without fresh keypoints, the box the tracker's prediction; the records' ``"held"``).

    Recall counts GT people at least ``min_height`` tall and not flagged ``occluded``;
    a reported box matching no GT box (of any height, occluded or not) is a false positive.
    Identity switches: for each GT identity (ids not starting with "?"), each time it is matched
    to a different track id than at its previous match. Switches across a gap longer than
    ``reid_window_s`` (the person was away longer than the tracker is asked to remember) are
    counted apart.
    """
    fps = float(run["fps"])
    tp = fp = 0
    matched_tall = total_tall = matched_all = total_all = 0
    last: dict[str, tuple[str, int]] = {}
    switches: list[dict[str, Any]] = []
    for fs in sorted(gt["frames"], key=int):
        g = gt["frames"][fs]
        pred = [
            p for p in run["records"][int(fs)]["people"]
            if p["visible"] or (count_held and p.get("held", False))
        ]  # fmt: skip
        gb = np.array([p["box"] for p in g], dtype=float).reshape(-1, 4)
        pb = np.array([p["box"] for p in pred], dtype=float).reshape(-1, 4)
        pairs = match_boxes(gb, pb, iou)
        counted = np.array([not p.get("occluded", False) for p in g], dtype=bool)
        tall = ((gb[:, 3] - gb[:, 1]) >= min_height) & counted
        total_tall += int(tall.sum())
        matched_tall += sum(1 for r in pairs if tall[r])
        total_all += int(counted.sum())
        matched_all += sum(1 for r in pairs if counted[r])
        tp += len(pairs)
        fp += len(pred) - len(pairs)
        for r, c in pairs.items():
            gid, pid = g[r]["id"], pred[c]["id"]
            if gid.startswith("?"):
                continue
            if gid in last and last[gid][0] != pid:
                gap_s = (int(fs) - last[gid][1]) / fps
                switches.append(
                    {"frame": int(fs), "gt": gid, "from": last[gid][0], "to": pid, "gap_s": gap_s}
                )
            last[gid] = (pid, int(fs))
    within = [s for s in switches if s["gap_s"] <= reid_window_s]
    return {
        "gt_frames": len(gt["frames"]),
        "gt_boxes": sum(len(v) for v in gt["frames"].values()),
        "gt_identities": len(
            {p["id"] for ps in gt["frames"].values() for p in ps if not p["id"].startswith("?")}
        ),
        "min_height_px": min_height,
        "recall_tall": matched_tall / max(total_tall, 1),
        "tall_boxes": total_tall,
        "recall_all": matched_all / max(total_all, 1),
        "all_boxes": total_all,
        "precision": tp / max(tp + fp, 1),
        "false_positives": fp,
        "id_switches": len(switches),
        "id_switches_within_reid_window": len(within),
        "reid_window_s": reid_window_s,
        "switches": switches,
        "track_ids_in_run": len(
            {p["id"] for r in run["records"] for p in r["people"] if p["visible"]}
        ),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="cmd", required=True)
    s = sub.add_parser("seed")
    s.add_argument("video", type=Path)
    s.add_argument("--frames", required=True)
    s.add_argument("--out", type=Path, required=True)
    d = sub.add_parser("draw")
    d.add_argument("video", type=Path)
    d.add_argument("gt", type=Path)
    d.add_argument("--outdir", type=Path, required=True)
    d.add_argument("--only", default=None, help="frames to draw, e.g. 30,60")
    d.add_argument("--zoom", default=None, help="x0,y0,x1,y1")
    d.add_argument("--scale", type=int, default=3, help="zoom factor")
    c = sub.add_parser("score")
    c.add_argument("run", type=Path)
    c.add_argument("gt", type=Path)
    c.add_argument("--min-height", type=float, default=80.0)
    args = parser.parse_args(argv)
    if args.cmd == "seed":
        args.out.write_text(json.dumps(seed(parse_frames(args.frames), args.video), indent=1))
    elif args.cmd == "draw":
        gt = json.loads(args.gt.read_text())
        if args.only:
            keep = set(args.only.split(","))
            gt["frames"] = {k: v for k, v in gt["frames"].items() if k in keep}
        zoom = [int(v) for v in args.zoom.split(",")] if args.zoom else None
        for p in draw(args.video, gt, args.outdir, zoom, args.scale):
            print(p)
    else:
        res = score(
            json.loads(args.run.read_text()), json.loads(args.gt.read_text()), args.min_height
        )
        print(json.dumps(res, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
