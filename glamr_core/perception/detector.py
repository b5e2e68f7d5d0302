"""Person detection: BlazePose's SSD detector on square crops, and a coarse HOG detector.

BlazePose's detector (input 224x224, 2254 anchors) only fires when the person fills most of its
input, so it is run on square crops around candidate boxes: the coarse detector's boxes for new
people and the tracker's predicted boxes for known ones. The coarse detector is OpenCV's HOG
people detector (Daimler 48x96 window by default, so that people down to about 77 px tall are
found without upscaling the frame; the INRIA 64x128 one on an upscaled frame on request).

Coordinates are image pixels (u right, v down) unless stated otherwise.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from glamr_core.errors import InputDataError
from glamr_core.perception.config import POSE_DETECTOR_MODEL_NAMES
from glamr_core.perception.config import HogConfig as HogConfig
from glamr_core.perception.models import (
    POSE_DETECTOR,
    POSE_DETECTOR_INT8MID,
    DerivedModelFile,
    ModelFile,
    load_interpreter,
)
from glamr_core.types import FloatArray

DETECTOR_INPUT = 224
# the person detector files by the name Stage1Config.pose_detector_model / the node parameter use
POSE_DETECTOR_MODELS: dict[str, ModelFile | DerivedModelFile] = {
    "float": POSE_DETECTOR,
    "int8mid": POSE_DETECTOR_INT8MID,
}
if sorted(POSE_DETECTOR_MODELS) != sorted(POSE_DETECTOR_MODEL_NAMES):
    raise ImportError("detector.POSE_DETECTOR_MODELS and config.POSE_DETECTOR_MODEL_NAMES differ")


@dataclass(frozen=True)
class PoseDetection:
    """One BlazePose detection in image pixels.

    Attributes:
        box: (4,) xmin, ymin, xmax, ymax (the detector's face-centred box, not the body box).
        keypoints: (4, 2) hip centre, full-body scale/rotation point, shoulder centre,
            upper-body scale point.
        score: in [0, 1].
    """

    box: FloatArray
    keypoints: FloatArray
    score: float


def ssd_anchors() -> FloatArray:
    """BlazePose detector anchors (2254, 2) centres in [0, 1] (all of size 1).

    Options of mediapipe's pose_detection graph: 5 layers, strides 8, 16, 32, 32, 32, one
    aspect ratio plus one interpolated scale per layer (2 anchors per cell and layer), layers of
    equal stride merged, fixed anchor size.
    """
    strides = (8, 16, 32, 32, 32)
    out: list[FloatArray] = []
    layer = 0
    while layer < len(strides):
        n_same = 0
        while layer + n_same < len(strides) and strides[layer + n_same] == strides[layer]:
            n_same += 1
        fm = int(np.ceil(DETECTOR_INPUT / strides[layer]))
        per_cell = 2 * n_same
        ys, xs = np.meshgrid(np.arange(fm), np.arange(fm), indexing="ij")
        centres = np.stack([(xs + 0.5) / fm, (ys + 0.5) / fm], axis=-1).reshape(-1, 1, 2)
        out.append(np.repeat(centres, per_cell, axis=1).reshape(-1, 2))
        layer += n_same
    return np.concatenate(out, axis=0).astype(np.float64)


def _iou_one_to_many(box: FloatArray, boxes: FloatArray) -> FloatArray:
    x0 = np.maximum(box[0], boxes[:, 0])
    y0 = np.maximum(box[1], boxes[:, 1])
    x1 = np.minimum(box[2], boxes[:, 2])
    y1 = np.minimum(box[3], boxes[:, 3])
    inter = np.clip(x1 - x0, 0, None) * np.clip(y1 - y0, 0, None)
    area = (box[2] - box[0]) * (box[3] - box[1])
    areas = (boxes[:, 2] - boxes[:, 0]) * (boxes[:, 3] - boxes[:, 1])
    return np.asarray(inter / np.maximum(area + areas - inter, 1e-9), dtype=np.float64)


def weighted_nms(
    boxes: FloatArray, keypoints: FloatArray, scores: FloatArray, iou_threshold: float
) -> list[PoseDetection]:
    """mediapipe's weighted NMS: each cluster (IoU > threshold with its best member) is averaged,
    weighted by score. boxes (N, 4), keypoints (N, 4, 2), scores (N,)."""
    order = np.argsort(-scores)
    remaining = order.copy()
    out = []
    while remaining.size:
        best = remaining[0]
        ious = _iou_one_to_many(boxes[best], boxes[remaining])
        members = remaining[ious > iou_threshold]
        w = scores[members] / scores[members].sum()
        box = (boxes[members] * w[:, None]).sum(0)
        kps = (keypoints[members] * w[:, None, None]).sum(0)
        out.append(PoseDetection(box, kps, float(scores[best])))
        remaining = remaining[ious <= iou_threshold]
    return out


def square_crop(
    image: np.ndarray, cx: float, cy: float, side: float, size: int
) -> tuple[np.ndarray, FloatArray]:
    """Axis-aligned square crop of ``side`` px around (cx, cy), resized to size x size, zero
    padded outside the image. Returns the crop (size, size, 3) uint8 and the affine A (2, 3) that
    maps crop pixels to image pixels."""
    s = side / size
    a = np.array([[s, 0.0, cx - side / 2.0], [0.0, s, cy - side / 2.0]])
    crop = cv2.warpAffine(
        image, a, (size, size), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
        borderMode=cv2.BORDER_CONSTANT, borderValue=(0, 0, 0),
    )  # fmt: skip
    return crop, a


class BlazePoseDetector:
    """BlazePose person detector (pose_detection.tflite) on square crops of an RGB image.

    Args:
        model_dir: folder with the model files (default: see glamr_core.perception.models).
        score_threshold: minimum detection score (mediapipe's default 0.5).
        iou_threshold: weighted-NMS IoU (mediapipe: 0.3).
        num_threads: litert threads (1: one core per node).
        model: which file (``POSE_DETECTOR_MODELS``' values): the fetched float one, or
            ``models.POSE_DETECTOR_INT8MID``, its middle stages in int8.
    """

    def __init__(
        self,
        model_dir: Path | None = None,
        score_threshold: float = 0.5,
        iou_threshold: float = 0.3,
        num_threads: int = 1,
        model: ModelFile | DerivedModelFile = POSE_DETECTOR,
    ) -> None:
        self._interp: Any = load_interpreter(model, model_dir, num_threads)
        self._in = self._interp.get_input_details()[0]["index"]
        outs = self._interp.get_output_details()
        self._reg = next(d["index"] for d in outs if int(d["shape"][-1]) == 12)
        self._cls = next(d["index"] for d in outs if int(d["shape"][-1]) == 1)
        self._anchors = ssd_anchors()
        self.score_threshold = score_threshold
        self.iou_threshold = iou_threshold

    def detect_crop(
        self, rgb: np.ndarray, cx: float, cy: float, side: float
    ) -> list[PoseDetection]:
        """Detections in the square crop of ``side`` px centred at (cx, cy), in image pixels.

        rgb: (H, W, 3) uint8 RGB image.
        """
        if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
            raise InputDataError(f"expected an (H, W, 3) uint8 RGB image, got {rgb.shape}")
        crop, a = square_crop(rgb, cx, cy, side, DETECTOR_INPUT)
        x = crop.astype(np.float32) * (2.0 / 255.0) - 1.0
        self._interp.set_tensor(self._in, x[None])
        self._interp.invoke()
        reg = self._interp.get_tensor(self._reg)[0].astype(np.float64)
        logits = self._interp.get_tensor(self._cls)[0, :, 0].astype(np.float64)
        scores = 1.0 / (1.0 + np.exp(-np.clip(logits, -100.0, 100.0)))
        keep = scores >= self.score_threshold
        if not keep.any():
            return []
        reg, scores, anc = reg[keep] / DETECTOR_INPUT, scores[keep], self._anchors[keep]
        cxy = reg[:, 0:2] + anc
        wh = reg[:, 2:4]
        boxes = np.concatenate([cxy - wh / 2, cxy + wh / 2], axis=1)
        kps = reg[:, 4:12].reshape(-1, 4, 2) + anc[:, None, :]
        dets = weighted_nms(boxes, kps, scores, self.iou_threshold)
        out = []
        for d in dets:
            box_px = d.box * DETECTOR_INPUT
            kp_px = d.keypoints * DETECTOR_INPUT
            box_img = np.concatenate([_affine(a, box_px[:2]), _affine(a, box_px[2:])])
            out.append(PoseDetection(box_img, _affine(a, kp_px), d.score))
        return out


def _affine(a: FloatArray, pts: FloatArray) -> FloatArray:
    p = np.asarray(pts, dtype=np.float64)
    return np.asarray(p @ a[:, :2].T + a[:, 2], dtype=np.float64)


class HogPeopleDetector:
    """OpenCV's HOG + linear SVM people detector (Dalal-Triggs), boxes in original pixels."""

    def __init__(self, config: HogConfig | None = None) -> None:
        self.config = HogConfig() if config is None else config
        if self.config.window == "daimler":
            self._hog = cv2.HOGDescriptor((48, 96), (16, 16), (8, 8), (8, 8), 9)
            svm = cv2.HOGDescriptor.getDaimlerPeopleDetector()
        else:
            self._hog = cv2.HOGDescriptor()
            svm = cv2.HOGDescriptor.getDefaultPeopleDetector()
        self._hog.setSVMDetector(np.asarray(svm, dtype=np.float32))
        self.last_area_px = 0  # px of the last search's padded, resized image (its cost)

    @property
    def person_fraction(self) -> float:
        """Height of the person / height of a box (``HogConfig.person_fraction``)."""
        return self.config.person_fraction

    def detect(
        self, image: np.ndarray, columns: tuple[int, int] | None = None
    ) -> tuple[FloatArray, FloatArray]:
        """Boxes (N, 4) xmin, ymin, xmax, ymax and SVM weights (N,) on an (H, W, 3) BGR image
        (or an (H, W) grey one);
        ``columns`` (x0, x1): only that vertical strip (boxes in full-image pixels)."""
        c = self.config
        pad, edge = int(c.border), int(c.edge_border)
        w = image.shape[1]
        x0, x1 = (0, w) if columns is None else (max(0, columns[0]), min(w, columns[1]))
        # real neighbouring pixels inside the image, ``edge`` repeated edge pixels beyond it:
        # the padded area spans columns [left, right) and rows [-edge, H + edge)
        left = x0 - pad if x0 - pad >= 0 else -max(edge, pad - x0)
        right = x1 + pad if x1 + pad <= w else w + max(edge, x1 + pad - w)
        a, b = max(0, left), min(w, right)
        part = image[:, a:b]
        if c.gray and part.ndim == 3:
            part = cv2.cvtColor(part, cv2.COLOR_BGR2GRAY)
        padded = cv2.copyMakeBorder(part, edge, edge, a - left, right - b, cv2.BORDER_REPLICATE)
        im = (
            padded
            if c.upscale == 1.0
            else cv2.resize(
                padded, None, fx=c.upscale, fy=c.upscale, interpolation=cv2.INTER_LINEAR
            )
        )
        self.last_area_px = im.shape[0] * im.shape[1]
        rects, weights = self._hog.detectMultiScale(
            im, hitThreshold=c.hit_threshold, winStride=(c.win_stride, c.win_stride),
            padding=(8, 8), scale=c.scale,
        )  # fmt: skip
        if len(rects) == 0:
            return np.zeros((0, 4)), np.zeros(0)
        r = np.asarray(rects, dtype=np.float64) / c.upscale
        r[:, 0] += left
        r[:, 1] -= edge
        boxes = np.stack([r[:, 0], r[:, 1], r[:, 0] + r[:, 2], r[:, 1] + r[:, 3]], axis=1)
        w = np.asarray(weights, dtype=np.float64).reshape(-1)
        keep = (boxes[:, 3] - boxes[:, 1]) >= c.min_height
        return boxes[keep], w[keep]


def hog_detector(config: Any) -> HogPeopleDetector:
    """``seams.DETECTORS["hog"]``: the HOG detector with ``config.hog`` (a Stage1Config)."""
    return HogPeopleDetector(config.hog)
