"""BlazePose landmark model (pose_landmark_full.tflite, by default without its segmentation
output: ``models.POSE_LANDMARK_FULL_NOSEG``) on rotated square regions of interest.

The ROI is mediapipe's: centre at the hip centre, rotation from the hip centre to the full-body
scale point (target angle 90 degrees, i.e. the person is made upright), side = 2 x that distance
x 1.25. The model returns 39 landmarks (33 BlazePose body points + 6 auxiliary: 33 hip centre,
34 full-body scale point used to track the ROI into the next frame), a pose-presence flag, a
64x64 heatmap per landmark (used to refine the 2D positions, as mediapipe does) and 3D "world"
landmarks in metres, hip-centred, in the ROI's axes (rotated back here by the ROI angle, so
x right, y down, z away from the camera, like the camera frame).
"""

from __future__ import annotations

import math
import queue
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from glamr_core.errors import InputDataError
from glamr_core.keypoints import BLAZEPOSE33_NAMES
from glamr_core.perception.config import LANDMARK_MODEL_NAMES
from glamr_core.perception.detector import (
    POSE_DETECTOR_MODELS,
    BlazePoseDetector,
    PoseDetection,
)
from glamr_core.perception.models import (
    POSE_DETECTOR,
    POSE_LANDMARK_FULL_NOSEG,
    POSE_LANDMARK_INT8MID,
    DerivedModelFile,
    ModelFile,
    load_interpreter,
)
from glamr_core.perception.seams import PersonKeypoints, keypoints_in_format
from glamr_core.types import FloatArray, KeypointFormat

# the landmark model files by the name Stage1Config.landmark_model / the node parameter use
LANDMARK_MODELS: dict[str, DerivedModelFile] = {
    "float": POSE_LANDMARK_FULL_NOSEG,
    "int8mid": POSE_LANDMARK_INT8MID,
}
if sorted(LANDMARK_MODELS) != sorted(LANDMARK_MODEL_NAMES):  # the names the config accepts
    raise ImportError("landmarks.LANDMARK_MODELS and config.LANDMARK_MODEL_NAMES differ")

LANDMARK_INPUT = 256
NUM_BODY_LANDMARKS = 33
NUM_LANDMARKS = 39
ROI_SCALE = 1.25

# The 33 BlazePose body points in the landmark model's output order (one definition, in
# glamr_core.keypoints).
BLAZEPOSE_NAMES = BLAZEPOSE33_NAMES


@dataclass(frozen=True)
class PoseRoi:
    """A rotated square region in image pixels.

    Attributes:
        cx, cy: centre.
        side: side length.
        angle: rotation in radians; an ROI point q (crop axes) maps to the image as
            c + R(angle) q with R = [[cos, -sin], [sin, cos]] (v down, so positive = clockwise
            on screen).
    """

    cx: float
    cy: float
    side: float
    angle: float

    def box(self) -> FloatArray:
        """(4,) axis-aligned bounds of the rotated square."""
        h = self.side / 2.0 * (abs(math.cos(self.angle)) + abs(math.sin(self.angle)))
        return np.array([self.cx - h, self.cy - h, self.cx + h, self.cy + h])


def roi_from_points(start: FloatArray, end: FloatArray, scale: float = ROI_SCALE) -> PoseRoi:
    """mediapipe's AlignmentPointsRects + RectTransformation: start (2,) hip centre, end (2,)
    full-body scale point."""
    dx, dy = float(end[0] - start[0]), float(end[1] - start[1])
    angle = math.pi / 2.0 - math.atan2(-dy, dx)
    angle = (angle + math.pi) % (2.0 * math.pi) - math.pi
    side = 2.0 * math.hypot(dx, dy) * scale
    return PoseRoi(float(start[0]), float(start[1]), side, angle)


def roi_from_detection(det: PoseDetection) -> PoseRoi:
    return roi_from_points(det.keypoints[0], det.keypoints[1])


def _rot(angle: float) -> FloatArray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s], [s, c]])


def roi_affine(roi: PoseRoi, size: int) -> FloatArray:
    """A (2, 3): crop pixel (0..size) -> image pixel."""
    r = _rot(roi.angle) * (roi.side / size)
    t = np.array([roi.cx, roi.cy]) - r @ np.array([size / 2.0, size / 2.0])
    return np.concatenate([r, t[:, None]], axis=1)


@dataclass
class PoseLandmarks:
    """Landmark model output for one ROI.

    Attributes:
        image_xyz: (39, 3) u, v in image px (heatmap-refined), z relative depth in px.
        visibility: (39,) in [0, 1].
        presence: (39,) in [0, 1].
        world: (39, 3) metres, hip-centred, camera-like axes (x right, y down, z away).
        pose_score: probability that the ROI holds a person.
        roi: the ROI the model ran on.
    """

    image_xyz: FloatArray
    visibility: FloatArray
    presence: FloatArray
    world: FloatArray
    pose_score: float
    roi: PoseRoi

    def next_roi(self) -> PoseRoi:
        """ROI for the next frame from the auxiliary landmarks 33 (hip) and 34 (scale point)."""
        return roi_from_points(self.image_xyz[33, :2], self.image_xyz[34, :2])

    def body_box(self, min_visibility: float = 0.0) -> FloatArray:
        """(4,) tight box around the 33 body landmarks (ROI-clipped), px."""
        pts = self.image_xyz[:NUM_BODY_LANDMARKS, :2]
        keep = self.visibility[:NUM_BODY_LANDMARKS] >= min_visibility
        if keep.sum() >= 4:
            pts = pts[keep]
        return np.concatenate([pts.min(0), pts.max(0)])


def _sigmoid(x: FloatArray) -> FloatArray:
    return np.asarray(1.0 / (1.0 + np.exp(-np.clip(x, -60.0, 60.0))), dtype=np.float64)


def refine_from_heatmap(
    uv: FloatArray, heatmap: FloatArray, kernel: int = 7, min_confidence: float = 0.5
) -> tuple[FloatArray, FloatArray]:
    """mediapipe's RefineLandmarksFromHeatmap: replace each landmark by the sigmoid-weighted mean
    position inside a kernel x kernel window of its heatmap, when the window's max >= threshold.

    uv (N, 2) normalised [0, 1] ROI coords; heatmap (Hh, Wh, N) logits.
    Returns refined uv (N, 2) and the window max confidence (N,).
    """
    hh, wh, n = heatmap.shape
    out = uv.copy()
    conf = np.zeros(n)
    off = (kernel - 1) // 2
    col = (uv[:, 0] * wh).astype(np.int64)  # truncation, as int() in mediapipe
    row = (uv[:, 1] * hh).astype(np.int64)
    inside = np.flatnonzero((col >= 0) & (col < wh) & (row >= 0) & (row < hh))
    if inside.size == 0:
        return out, conf
    # all windows at once: rows (m, k, 1), cols (m, 1, k); cells outside the map weigh 0
    d = np.arange(-off, off + 1)
    rows = row[inside, None] + d[None, :]
    cols = col[inside, None] + d[None, :]
    rv, cv = (rows >= 0) & (rows < hh), (cols >= 0) & (cols < wh)
    vals = heatmap[
        np.clip(rows, 0, hh - 1)[:, :, None], np.clip(cols, 0, wh - 1)[:, None, :],
        inside[:, None, None],
    ].astype(np.float64)  # fmt: skip
    w = _sigmoid(vals) * (rv[:, :, None] & cv[:, None, :])
    s = w.sum(axis=(1, 2))
    conf[inside] = w.max(axis=(1, 2))
    ok = (conf[inside] >= min_confidence) & (s > 0)
    s_safe = np.where(s > 0, s, 1.0)
    mean_col = (w * cols[:, None, :]).sum(axis=(1, 2)) / s_safe
    mean_row = (w * rows[:, :, None]).sum(axis=(1, 2)) / s_safe
    out[inside[ok], 0] = mean_col[ok] / wh
    out[inside[ok], 1] = mean_row[ok] / hh
    return out, conf


def roi_crop(rgb: np.ndarray, roi: PoseRoi) -> tuple[np.ndarray, FloatArray]:
    """The landmark model's (256, 256, 3) uint8 input crop of ``roi`` (black outside the
    image) and its (2, 3) affine (crop px -> image px)."""
    a = roi_affine(roi, LANDMARK_INPUT)
    crop = cv2.warpAffine(
        rgb, a, (LANDMARK_INPUT, LANDMARK_INPUT),
        flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP, borderMode=cv2.BORDER_CONSTANT,
    )  # fmt: skip
    return crop, a


class BlazePoseLandmarker:
    """The BlazePose full landmark model on rotated ROIs of an RGB image.

    Args:
        model_dir: folder with the model files.
        refine_with_heatmap: refine the 2D landmarks with the heatmap (mediapipe does).
        num_threads: litert threads.
        model: which file: by default the full landmark model without its segmentation output
            (the other outputs are the same numbers, at about 10 instead of 16 ms per run);
            ``models.POSE_LANDMARK_FULL`` runs the file as shipped, and
            ``models.POSE_LANDMARK_INT8MID`` the part-int8 one (glamr_core.perception.quantize).
    """

    def __init__(
        self,
        model_dir: Path | None = None,
        refine_with_heatmap: bool = True,
        num_threads: int = 1,
        model: ModelFile | DerivedModelFile = POSE_LANDMARK_FULL_NOSEG,
    ) -> None:
        self._interp: Any = load_interpreter(model, model_dir, num_threads)
        self._in = self._interp.get_input_details()[0]["index"]
        idx = {int(np.prod(d["shape"])): d["index"] for d in self._interp.get_output_details()}
        self._lm = idx[NUM_LANDMARKS * 5]
        self._flag = idx[1]
        self._hm = idx[64 * 64 * NUM_LANDMARKS]
        self._world = idx[NUM_LANDMARKS * 3]
        self.refine_with_heatmap = refine_with_heatmap

    def run(self, rgb: np.ndarray, roi: PoseRoi) -> PoseLandmarks:
        """Landmarks of the person in ``roi``. rgb: (H, W, 3) uint8 RGB."""
        if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
            raise InputDataError(f"expected an (H, W, 3) uint8 RGB image, got {rgb.shape}")
        crop, a = roi_crop(rgb, roi)
        self._interp.set_tensor(self._in, (crop.astype(np.float32) * (1.0 / 255.0))[None])
        self._interp.invoke()
        raw = self._interp.get_tensor(self._lm).reshape(NUM_LANDMARKS, 5).astype(np.float64)
        flag = float(self._interp.get_tensor(self._flag).reshape(-1)[0])  # already a probability
        world = self._interp.get_tensor(self._world).reshape(NUM_LANDMARKS, 3).astype(np.float64)
        uv = raw[:, :2] / LANDMARK_INPUT
        if self.refine_with_heatmap:
            hm = self._interp.get_tensor(self._hm)[0]
            uv, _ = refine_from_heatmap(uv, hm)
        img_uv = (uv * LANDMARK_INPUT) @ a[:, :2].T + a[:, 2]
        z = raw[:, 2] / LANDMARK_INPUT * roi.side
        r = _rot(roi.angle)
        world_rot = world.copy()
        world_rot[:, :2] = world[:, :2] @ r.T
        return PoseLandmarks(
            image_xyz=np.concatenate([img_uv, z[:, None]], axis=1),
            visibility=_sigmoid(raw[:, 3]),
            presence=_sigmoid(raw[:, 4]),
            world=world_rot,
            pose_score=flag,
            roi=roi,
        )


def blazepose_keypoints(lm: PoseLandmarks) -> PersonKeypoints:
    """The BlazePose adapter: the 33 body landmarks by name (``BLAZEPOSE_NAMES``), image u, v,
    confidence = min(visibility, presence), the pose flag as score, the world landmarks; ``lm``
    itself as the source (its auxiliary landmarks track the ROI)."""
    n = NUM_BODY_LANDMARKS
    return PersonKeypoints(
        names=BLAZEPOSE_NAMES,
        uv=lm.image_xyz[:n, :2],
        confidence=np.minimum(lm.visibility[:n], lm.presence[:n]),
        score=lm.pose_score,
        world=lm.world[:n],
        source=lm,
    )


class BlazePoseKeypointModel:
    """``seams.KEYPOINT_MODELS["blazepose"]``: BlazePose's detector on square crops (seeds an
    ROI from its hip centre and scale point) and its landmark model on the ROI, with mediapipe's
    ROI tracking from the auxiliary landmarks.

    Args:
        model_dir: folder with the model files (None: the default cache).
        model: which landmark model file (``LANDMARK_MODELS``' values).
        num_threads: litert threads of each interpreter.
        detector_model: which person detector file (``detector.POSE_DETECTOR_MODELS``'
            values).
        workers: landmark interpreters for :meth:`run_many` (each in its own thread; 1: one
            after the other).
    """

    def __init__(
        self,
        model_dir: Path | None = None,
        model: ModelFile | DerivedModelFile = POSE_LANDMARK_FULL_NOSEG,
        num_threads: int = 1,
        workers: int = 1,
        detector_model: ModelFile | DerivedModelFile = POSE_DETECTOR,
    ) -> None:
        self.detector = BlazePoseDetector(model_dir, num_threads=num_threads, model=detector_model)
        self.landmarker = BlazePoseLandmarker(model_dir, num_threads=num_threads, model=model)
        self._free: queue.SimpleQueue[BlazePoseLandmarker] = queue.SimpleQueue()
        self._free.put(self.landmarker)
        for _ in range(workers - 1):
            self._free.put(BlazePoseLandmarker(model_dir, num_threads=num_threads, model=model))
        self._pool = ThreadPoolExecutor(workers, "landmarks") if workers > 1 else None

    def _run_free(self, rgb: np.ndarray, roi: PoseRoi) -> PersonKeypoints:
        lmk = self._free.get()  # an interpreter no other thread is using
        try:
            return blazepose_keypoints(lmk.run(rgb, roi))
        finally:
            self._free.put(lmk)

    def run_many(self, rgb: np.ndarray, rois: list[PoseRoi]) -> list[PersonKeypoints]:
        """:meth:`run` on each ROI, in order; on ``workers`` interpreters in parallel."""
        if self._pool is None or len(rois) < 2:
            return [self.run(rgb, r) for r in rois]
        return list(self._pool.map(lambda r: self._run_free(rgb, r), rois))

    def detect_crop(
        self, rgb: np.ndarray, cx: float, cy: float, side: float
    ) -> list[PoseDetection]:
        return self.detector.detect_crop(rgb, cx, cy, side)

    def roi_from_detection(self, det: PoseDetection) -> PoseRoi:
        return roi_from_detection(det)

    def run(self, rgb: np.ndarray, roi: PoseRoi) -> PersonKeypoints:
        return blazepose_keypoints(self.landmarker.run(rgb, roi))

    def next_roi(self, person: PersonKeypoints) -> PoseRoi:
        lm: PoseLandmarks = person.source
        return lm.next_roi()


def blazepose_keypoint_model(config: Any) -> BlazePoseKeypointModel:
    """The factory of ``seams.KEYPOINT_MODELS["blazepose"]``: ``config`` a Stage1Config
    (its ``model_dir``, ``landmark_model`` and ``pose_detector_model``)."""
    return BlazePoseKeypointModel(
        config.model_dir, LANDMARK_MODELS[config.landmark_model],
        workers=config.landmark_workers,
        detector_model=POSE_DETECTOR_MODELS[config.pose_detector_model],
    )  # fmt: skip


def keypoints_coco17(lm: PoseLandmarks) -> FloatArray:
    """(17, 3) u, v px and confidence = min(visibility, presence) x pose score."""
    return keypoints_in_format(blazepose_keypoints(lm), KeypointFormat.COCO17)


def keypoints_openpose18(lm: PoseLandmarks) -> FloatArray:
    """(18, 3) OpenPose-COCO order (see ``seams.keypoints_in_format``)."""
    return keypoints_in_format(blazepose_keypoints(lm), KeypointFormat.OPENPOSE18)
