"""Stage I's command-line tools that are not the benchmark: record a run, calibrate the int8 model.

``python -m glamr_core.perception.cli run VIDEO --out RUN.json`` runs Stage I over a video file
(or a recorded image bag) and writes, per frame, every track's id, visibility, box, keypoints,
camera-frame root position, the HMR reprojection error, the frame's processing time (one
thread) per phase, and its work (``Stage1.work``: landmark and detector runs, HOG area), from
which ``WorkCosts`` can be refitted (:func:`glamr_core.perception.video.run_video`).
``--dither-seed N`` adds integer noise in [-1, 1] grey levels (seed N) to every decoded frame
(:func:`glamr_core.perception.video.dither`); runs with a few seeds, scored by
``bench --spread``, show how far the detection and identity figures move under it.

``python -m glamr_core.perception.cli calibrate VIDEO [--model detector]`` recomputes the
activation ranges of the part-int8 landmark model (:data:`glamr_core.perception.quantize.
LANDMARK_RANGES`) or person detector (``DETECTOR_RANGES``) from the inputs Stage I (float
models) gives that model on VIDEO.

Library modules of ``glamr_core.perception`` never import this one (it sits on top of them).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import cv2
import numpy as np

from glamr_core.errors import ConfigError
from glamr_core.perception import detector as dmod
from glamr_core.perception import landmarks as lmod
from glamr_core.perception.landmarks import LANDMARK_MODELS
from glamr_core.perception.stage1 import Stage1, Stage1Config
from glamr_core.perception.video import iter_frames, run_bag, run_video
from glamr_core.types import CameraIntrinsics


def add_landmark_model_argument(parser: argparse.ArgumentParser) -> None:
    """``--landmark-model``, for the commands that run Stage I."""
    parser.add_argument(
        "--landmark-model",
        choices=sorted(LANDMARK_MODELS),
        default=Stage1Config.landmark_model,
        help="Stage1Config.landmark_model (default %(default)s)",
    )
    parser.add_argument(
        "--pose-detector-model",
        choices=sorted(dmod.POSE_DETECTOR_MODELS),
        default=Stage1Config.pose_detector_model,
        help="Stage1Config.pose_detector_model: BlazePose's person detector on crops "
        "(default %(default)s)",
    )
    parser.add_argument(
        "--landmark-max-period",
        type=int,
        default=Stage1Config.landmark_max_period,
        metavar="N",
        help="Stage1Config.landmark_max_period: a stable track's landmark run at least every N "
        "frames (1: every frame; default %(default)s)",
    )


def stage1_config(args: argparse.Namespace) -> Stage1Config:
    """The Stage1Config of ``--landmark-model``, ``--pose-detector-model`` and
    ``--landmark-max-period``."""
    return Stage1Config(
        landmark_model=args.landmark_model,
        pose_detector_model=args.pose_detector_model,
        landmark_max_period=args.landmark_max_period,
    )


def model_inputs(
    video: Path, kind: str = "landmarks", every: int = 40, stop: int | None = None
) -> list[np.ndarray]:
    """Every ``every``-th input that Stage I, all float, gives one of its models on ``video``:
    ``kind`` "landmarks" (1, 256, 256, 3) float in [0, 1], "detector" (1, 224, 224, 3) float in
    [-1, 1] (BlazePose's person detector on square crops)."""
    crops: list[np.ndarray] = []
    # the models being calibrated, and the ones that choose their inputs, all float
    stage = Stage1(Stage1Config(landmark_model="float", pose_detector_model="float"))
    model = stage.keypoint_model
    if not isinstance(model, lmod.BlazePoseKeypointModel):
        raise ConfigError("calibrating needs the BlazePose keypoint model")
    n = 0
    if kind == "landmarks":
        landmarker = model.landmarker
        run = landmarker.run

        def capture(rgb: np.ndarray, roi: lmod.PoseRoi) -> lmod.PoseLandmarks:
            nonlocal n
            if n % every == 0:
                crop, _ = lmod.roi_crop(rgb, roi)
                # / 255 where the landmarker multiplies by 1 / 255: up to an ulp apart, and the
                # committed ranges were made this way (changing it changes the derived file)
                crops.append((crop.astype(np.float32) / 255.0)[None])
            n += 1
            return run(rgb, roi)

        landmarker.run = capture  # type: ignore[method-assign]
    elif kind == "detector":
        det = model.detector
        detect = det.detect_crop

        def capture_det(
            rgb: np.ndarray, cx: float, cy: float, side: float
        ) -> list[dmod.PoseDetection]:
            nonlocal n
            if n % every == 0:
                crop, _ = dmod.square_crop(rgb, cx, cy, side, dmod.DETECTOR_INPUT)
                crops.append((crop.astype(np.float32) * (2.0 / 255.0) - 1.0)[None])
            n += 1
            return detect(rgb, cx, cy, side)

        det.detect_crop = capture_det  # type: ignore[method-assign]
    else:
        raise ConfigError(f"model_inputs: kind must be 'landmarks' or 'detector', got {kind!r}")
    k = None
    for i, bgr in enumerate(iter_frames(video, stop)):
        k = k or CameraIntrinsics.default_for(bgr.shape[1], bgr.shape[0])
        stage.step(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), round(i * 1e8), i, k)
    return crops


def _run(args: argparse.Namespace, parser: argparse.ArgumentParser) -> int:
    config = stage1_config(args)
    is_bag = args.video.is_dir() or args.video.suffix == ".mcap"
    if is_bag and args.dither_seed is not None:
        parser.error("--dither-seed applies to video files, not bags")
    rec = (
        run_bag(args.video, args.stop, config)
        if is_bag
        else run_video(args.video, args.fps, args.stop, config, args.dither_seed)
    )
    rec["landmark_model"] = args.landmark_model
    rec["pose_detector_model"] = args.pose_detector_model
    rec["landmark_max_period"] = args.landmark_max_period
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(rec))
    ms = np.array([r["ms"] for r in rec["records"]])
    cpu = np.array([r["cpu_ms"] for r in rec["records"]])
    print(
        f"{rec['frames']} frames, median {np.median(ms):.1f} ms/frame wall, "
        f"{np.median(cpu):.1f} ms CPU -> {args.out}"
    )
    return 0


def _calibrate(args: argparse.Namespace) -> int:
    from glamr_core.perception import quantize
    from glamr_core.perception.models import (
        POSE_DETECTOR_INT8MID,
        POSE_LANDMARK_INT8MID,
        pruned_source,
    )

    target, every = (
        (POSE_LANDMARK_INT8MID, args.every or 40)
        if args.model == "landmarks"
        else (POSE_DETECTOR_INT8MID, args.every or 4)
    )
    spans = list(target.int8_ops)
    folded = quantize.fold_weights(pruned_source(target))  # the graph derive_model quantizes
    crops = model_inputs(args.video, args.model, every, args.stop)
    ranges = quantize.calibrate(folded, spans, crops)
    doc = {
        "model": target.name,
        "spans": [list(s) for s in spans],
        "calibration": f"{args.video.name}: every {every}th of Stage I's {args.model} "
        f"inputs ({len(crops)} crops)",
        "ranges": ranges,
    }
    out = args.out or quantize.ranges_path(target)
    out.write_text(json.dumps(doc, indent=1) + "\n")
    print(f"{len(ranges)} activation ranges from {len(crops)} crops -> {out}")
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="run Stage I over a video file or an image bag, save it")
    run.add_argument("video", type=Path, help="a video file or a recorded image bag")
    run.add_argument("--out", type=Path, required=True)
    run.add_argument("--fps", type=float, default=10.0)
    run.add_argument("--stop", type=int, default=None, help="only the first N frames")
    run.add_argument(
        "--dither-seed",
        type=int,
        default=None,
        metavar="N",
        help="add noise in [-1, 1] grey levels (seed N) to every frame of a video file, to "
        "measure how far the figures move under a perturbation that size (bench --spread)",
    )
    add_landmark_model_argument(run)
    cal = sub.add_parser(
        "calibrate",
        help="run Stage I (float models) over VIDEO and store the activation ranges of a "
        "part-int8 model's int8 ops, from every Nth input Stage I gives that model, in --out",
    )
    cal.add_argument("video", type=Path, metavar="VIDEO")
    cal.add_argument(
        "--model",
        choices=("landmarks", "detector"),
        default="landmarks",
        help="the landmark model (models.POSE_LANDMARK_INT8MID) or the person detector "
        "(models.POSE_DETECTOR_INT8MID); default %(default)s",
    )
    cal.add_argument(
        "--every",
        type=int,
        default=None,
        help="keep every Nth input (default 40 for landmarks, 4 for the detector: the "
        "committed ranges were made so)",
    )
    cal.add_argument("--stop", type=int, default=None, help="only the first N frames")
    cal.add_argument(
        "--out",
        type=Path,
        default=None,
        help="default: the committed file (glamr_core/data/pose_landmark_int8_ranges.json or "
        "pose_detection_int8_ranges.json)",
    )
    args = parser.parse_args(argv)
    if args.command == "run":
        return _run(args, run)
    return _calibrate(args)


if __name__ == "__main__":
    raise SystemExit(main())
