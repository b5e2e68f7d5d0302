"""Read video frames, and run Stage I over a video file or bag keeping what it saw (for the
benchmark and the ground-truth tool).

:func:`run_video` / :func:`run_bag` return, per frame, every track's id, visibility, box,
keypoints, camera-frame root position, the HMR reprojection error, the frame's processing time
(one thread) per phase, and its work (``Stage1.work``: landmark and detector runs, HOG area),
from which ``WorkCosts`` can be refitted. Their command line is
``python -m glamr_core.perception.cli run VIDEO --out RUN.json`` (:mod:`.cli`).

:func:`dither` adds integer noise in [-1, 1] grey levels to every decoded frame: a perturbation
the size of another video decoder's rounding. Runs with a few seeds, scored by
``bench --spread``, show how far the detection and identity figures move under it.
"""

from __future__ import annotations

import os
import platform
import time
from collections.abc import Iterator
from importlib import metadata
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from glamr_core.errors import InputDataError
from glamr_core.perception.stage1 import Stage1, Stage1Config
from glamr_core.types import CameraIntrinsics


def read_frames(path: Path, stop: int | None = None) -> list[np.ndarray]:
    """BGR frames (H, W, 3) uint8 of a video file."""
    cap = cv2.VideoCapture(str(path))
    if not cap.isOpened():
        raise InputDataError(f"cannot open video {path}")
    frames: list[np.ndarray] = []
    while stop is None or len(frames) < stop:
        ok, f = cap.read()
        if not ok:
            break
        frames.append(f)
    if not frames:
        raise InputDataError(f"video {path} has no frames")
    return frames


def iter_frames(path: Path, stop: int | None = None) -> Iterator[np.ndarray]:
    """BGR frames (H, W, 3) uint8 of a video file, one at a time."""
    cap = cv2.VideoCapture(str(path))
    if not cap.isOpened():
        raise InputDataError(f"cannot open video {path}")
    n = 0
    while stop is None or n < stop:
        ok, f = cap.read()
        if not ok:
            break
        n += 1
        yield f
    if n == 0:
        raise InputDataError(f"video {path} has no frames")


def dither(frames: Iterator[np.ndarray], seed: int, amplitude: int = 1) -> Iterator[np.ndarray]:
    """``frames`` (uint8) with integer noise uniform in [-amplitude, amplitude] added (clipped
    to 0..255), from ``numpy.random.default_rng(seed)``: the same seed, the same frames."""
    if amplitude < 0:
        raise InputDataError(f"dither amplitude must be >= 0, got {amplitude}")
    rng = np.random.default_rng(seed)
    for f in frames:
        noise = rng.integers(-amplitude, amplitude + 1, f.shape)
        yield np.clip(f.astype(np.int16) + noise, 0, 255).astype(np.uint8)


#: the packages whose version can move Stage I's figures (decoding, HOG, the landmark runtime,
#: numpy's rounding): the same code's undithered run found 62 of 69 under one set-up and 60
#: under the next, whose packages and CPU both differed
_VERSIONED = ("numpy", "opencv-python-headless", "ai-edge-litert", "scipy")


def software_versions() -> dict[str, str]:
    """Python's and the versions of the packages that move Stage I's figures."""
    out = {"python": platform.python_version()}
    for name in _VERSIONED:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "not installed"
    return out


def run_video(
    path: Path,
    fps: float,
    stop: int | None = None,
    config: Stage1Config | None = None,
    dither_seed: int | None = None,
) -> dict[str, Any]:
    """Stage I over a video; returns a JSON-able record (see the module docstring).

    Each frame's cost is recorded twice: ``ms`` wall clock and ``cpu_ms`` the process's CPU
    time, all threads (what the frame costs on one core, whatever else the machine runs).
    ``dither_seed``: add :func:`dither` noise with this seed to every frame (None: none).
    """
    stage = Stage1(config)
    k: CameraIntrinsics | None = None
    out: list[dict[str, Any]] = []
    frames = iter_frames(path, stop)
    if dither_seed is not None:
        frames = dither(frames, dither_seed)
    for i, bgr in enumerate(frames):
        if k is None:
            k = CameraIntrinsics.default_for(bgr.shape[1], bgr.shape[0])
        rgb = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
        t0, c0 = time.perf_counter(), time.process_time()
        obs = stage.step(rgb, round(i * 1e9 / fps), i, k)
        dt, dc = time.perf_counter() - t0, time.process_time() - c0
        out.append(_record(stage, obs, i, dt, dc))
    return {
        "video": str(path),
        "fps": fps,
        "frames": len(out),
        "dither_seed": dither_seed,
        "load_average": os.getloadavg(),
        "versions": software_versions(),
        "records": out,
    }


def _record(stage: Stage1, obs: Any, i: int, dt: float, dc: float) -> dict[str, Any]:
    people = []
    for p in obs.people:
        vis = bool(p.visible)
        people.append(
            {
                "id": p.track_id,
                "visible": vis,
                # not looked for on this frame (the landmark schedule), not lost: the box is
                # the filter's prediction, there are no keypoints
                "held": p.track_id in stage.last_held,
                "box": [round(float(v), 1) for v in p.bbox],
                "keypoints": np.round(p.keypoints_2d, 2).tolist(),
                "root_position": np.round(p.root_position, 3).tolist(),
                "reprojection_px": round(stage.last_reprojection[p.track_id], 2) if vis else None,
                "joints_uv": (
                    np.round(stage.last_joints_uv[p.track_id], 1).tolist() if vis else None
                ),
            }
        )
    return {
        "frame": i,
        "ms": round(dt * 1000, 2),
        "cpu_ms": round(dc * 1000, 2),
        "coarse": stage.last_coarse,
        "phase_cpu_ms": {k: round(v * 1000, 2) for k, v in stage.timings.items()},
        "work": dict(stage.work),
        "people": people,
    }


def run_bag(
    path: Path, stop: int | None = None, config: Stage1Config | None = None
) -> dict[str, Any]:
    """Stage I over a recorded image bag (/camera/image_raw or /camera/image_raw/compressed),
    with the intrinsics of /camera/camera_info when the bag has it (else the default)."""
    from glamr_core.bagio import BagReader
    from glamr_core.imageconv import compressed_to_array, convert_color, image_to_array

    stage = Stage1(config)
    out: list[dict[str, Any]] = []
    k_info: CameraIntrinsics | None = None
    used_info = False
    with BagReader(path) as bag:
        topics = [
            t for t in ("/camera/image_raw", "/camera/image_raw/compressed") if t in bag.topics
        ]
        if not topics:
            raise InputDataError(f"{path} has no /camera/image_raw(/compressed) topic")
        want = topics + (["/camera/camera_info"] if "/camera/camera_info" in bag.topics else [])
        i = 0
        for m in bag.messages(want):
            msg = bag.deserialize(m)
            if m.topic == "/camera/camera_info":
                kk = np.asarray(msg.k, dtype=np.float64).reshape(3, 3)
                k_info = CameraIntrinsics(
                    float(kk[0, 0]), float(kk[1, 1]), float(kk[0, 2]), float(kk[1, 2]),
                    int(msg.width), int(msg.height),
                )  # fmt: skip
                continue
            if m.topic.endswith("compressed"):
                rgb = compressed_to_array(msg, "rgb8")
            else:
                rgb = convert_color(image_to_array(msg), msg.encoding, "rgb8")
            k = k_info
            if k is None or (k.width, k.height) != (rgb.shape[1], rgb.shape[0]):
                k = CameraIntrinsics.default_for(rgb.shape[1], rgb.shape[0])
            else:
                used_info = True
            stamp = int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)
            t0, c0 = time.perf_counter(), time.process_time()
            obs = stage.step(np.ascontiguousarray(rgb), stamp, i, k)
            out.append(_record(stage, obs, i, time.perf_counter() - t0, time.process_time() - c0))
            i += 1
            if stop is not None and i >= stop:
                break
    return {
        "video": str(path),
        "fps": 10.0,
        "frames": len(out),
        "camera_info_used": used_info,
        "load_average": os.getloadavg(),
        "versions": software_versions(),
        "records": out,
    }
