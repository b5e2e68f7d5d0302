"""Stage I's two seams: the person detector that proposes new people, and the keypoint model.

- :class:`PersonDetector` proposes boxes of people on an image or one vertical strip of it
  (today OpenCV's HOG, :class:`~glamr_core.perception.detector.HogPeopleDetector`); Stage I
  checks each box it does not already explain with the keypoint model.
- :class:`KeypointModel` finds one person's keypoints in a rotated square ROI, and has its own
  person finder on square crops that seeds such ROIs (today BlazePose's two networks,
  :class:`~glamr_core.perception.landmarks.BlazePoseKeypointModel`). Its output is
  :class:`PersonKeypoints`: keypoints by name, so that Stage I's association and the
  camera-frame SMPL fit (:meth:`~glamr_core.perception.hmr.CameraFrameHmr.fit`) read
  ``"left_hip"``, not a model's index.

Both are chosen by name (``Stage1Config.detector`` / ``Stage1Config.keypoint_model``) from
:data:`DETECTORS` / :data:`KEYPOINT_MODELS`: name -> ``"module:attribute"`` (imported when
first built, as rosbags' ``STORAGE_PLUGINS``) or the factory itself. A factory is called with
the :class:`~glamr_core.perception.stage1.Stage1Config` and returns the object. A new detector
is one class, one entry here (or :func:`register_detector` from outside the package) and the
name in the config.
"""

from __future__ import annotations

import functools
import importlib
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
import numpy.typing as npt

from glamr_core.errors import ConfigError, InputDataError
from glamr_core.types import FloatArray, KeypointFormat

# name -> "module:attribute" (a factory taking the Stage1Config) or the factory
DETECTORS: dict[str, str | Callable[[Any], PersonDetector]] = {
    "hog": "glamr_core.perception.detector:hog_detector",
}
KEYPOINT_MODELS: dict[str, str | Callable[[Any], KeypointModel]] = {
    "blazepose": "glamr_core.perception.landmarks:blazepose_keypoint_model",
}


@functools.lru_cache(maxsize=256)
def _indices(names: tuple[str, ...], wanted: tuple[str, ...]) -> npt.NDArray[np.intp]:
    pos = {n: i for i, n in enumerate(names)}
    missing = [n for n in wanted if n not in pos]
    if missing:
        raise InputDataError(f"keypoints {missing} missing; the model gives {list(names)}")
    return np.array([pos[n] for n in wanted], dtype=np.intp)


@dataclass
class PersonKeypoints:
    """One person's keypoints from a keypoint model, by name.

    Attributes:
        names: (K,) keypoint names (``glamr_core.keypoints``' vocabulary: ``"left_hip"``,
            ``"right_shoulder"``, ...); at least the 12 limb points (shoulders, elbows, wrists,
            hips, knees, ankles) for Stage I's association and the SMPL fit.
        uv: (K, 2) image pixels.
        confidence: (K,) per keypoint, in [0, 1].
        score: probability that the person is there at all (BlazePose: the pose flag).
        world: (K, 3) metres, hip-centred, camera-like axes (x right, y down, z away), or None
            for a model without 3D keypoints (the camera-frame SMPL fit needs them).
        source: the model's own result (BlazePose: its PoseLandmarks), for the model's use
            only (:meth:`KeypointModel.next_roi`).
    """

    names: tuple[str, ...]
    uv: FloatArray
    confidence: FloatArray
    score: float
    world: FloatArray | None = None
    source: Any = None

    def index(self, wanted: Sequence[str]) -> npt.NDArray[np.intp]:
        """Positions of the keypoints ``wanted`` (InputDataError naming any missing)."""
        return _indices(self.names, tuple(wanted))

    def box(self) -> FloatArray:
        """(4,) tight box xmin, ymin, xmax, ymax around all the keypoints, px."""
        return np.concatenate([self.uv.min(0), self.uv.max(0)])


# OpenPose-18 (REP-155 order) from COCO-17 rows; -1: the neck, between the shoulders
_OPENPOSE18_FROM_COCO17 = (0, -1, 6, 8, 10, 5, 7, 9, 12, 14, 16, 11, 13, 15, 2, 1, 4, 3)


def keypoints_in_format(kp: PersonKeypoints, fmt: KeypointFormat) -> FloatArray:
    """(17, 3) COCO-17 or (18, 3) OpenPose-18 rows u, v px, confidence x score (the message's
    keypoints). OpenPose's neck is the shoulder midpoint with the smaller of their confidences."""
    from glamr_core.keypoints import COCO17_NAMES  # here: keypoints loads torch, the seams not

    idx = kp.index(COCO17_NAMES)
    conf = kp.confidence[idx] * kp.score
    c = np.concatenate([kp.uv[idx], conf[:, None]], axis=1)
    if fmt == KeypointFormat.COCO17:
        return c
    if fmt != KeypointFormat.OPENPOSE18:
        raise ConfigError(f"Stage I gives COCO17 or OPENPOSE18 keypoints, not {fmt}")
    neck = np.concatenate([(c[5, :2] + c[6, :2]) / 2.0, [min(c[5, 2], c[6, 2])]])
    return np.stack([neck if i < 0 else c[i] for i in _OPENPOSE18_FROM_COCO17])


class PersonDetector(Protocol):
    """Proposes person boxes for Stage I's search for new people (one strip per frame).

    Attributes:
        person_fraction: height of the person / height of a box (a box's margin above and
            below the person; 1.0 for tight boxes).
        last_area_px: the size of the last search, for ``Stage1.work["hog_kpx"]`` and the cost
            model (``WorkCosts.hog_ms_per_kpx``); 0 if the detector does not report one.
    """

    @property
    def person_fraction(self) -> float: ...

    @property
    def last_area_px(self) -> int: ...

    def detect(
        self, image: np.ndarray, columns: tuple[int, int] | None = None
    ) -> tuple[FloatArray, FloatArray]:
        """Boxes (N, 4) xmin, ymin, xmax, ymax in full-image px and scores (N,) on an (H, W, 3)
        uint8 BGR image; ``columns`` (x0, x1): only people in that vertical strip (None: the
        whole image)."""
        ...


class KeypointModel(Protocol):
    """A top-down keypoint model on rotated square ROIs, with its own person finder on square
    crops (what seeds an ROI), as Stage I uses it."""

    def detect_crop(self, rgb: np.ndarray, cx: float, cy: float, side: float) -> list[Any]:
        """People in the square crop of ``side`` px centred at (cx, cy) of an RGB image, as
        :class:`~glamr_core.perception.detector.PoseDetection` (image px; ``keypoints[0]``: the
        person's hip centre, ``box`` for remembering rejected finds)."""
        ...

    def roi_from_detection(self, det: Any) -> Any:
        """The :class:`~glamr_core.perception.landmarks.PoseRoi` to run the model on for one
        of :meth:`detect_crop`'s detections."""
        ...

    def run(self, rgb: np.ndarray, roi: Any) -> PersonKeypoints:
        """The keypoints of the person in ``roi`` (a PoseRoi) of an RGB image. A model may also
        have ``run_many(rgb, rois) -> list[PersonKeypoints]``, the same for several ROIs of one
        image (in parallel); Stage I uses it where present."""
        ...

    def next_roi(self, person: PersonKeypoints) -> Any:
        """Where to look for the same person in the next frame (a PoseRoi; BlazePose: its
        auxiliary landmarks)."""
        ...


def _resolve(kind: str, table: dict[str, Any], name: str) -> Callable[[Any], Any]:
    if name not in table:
        raise ConfigError(f"unknown {kind} {name!r}; registered: {sorted(table)}")
    target = table[name]
    if not isinstance(target, str):
        return target  # type: ignore[no-any-return]
    module, _, attr = target.partition(":")
    try:
        obj: Any = importlib.import_module(module)
        for part in attr.split("."):
            obj = getattr(obj, part)
    except (ImportError, AttributeError) as err:
        raise ConfigError(f"{kind} {name!r}: cannot load {target!r}: {err}") from err
    return obj  # type: ignore[no-any-return]


def check_name(kind: str, name: str) -> None:
    """ConfigError unless ``name`` is registered; ``kind``: "detector" or "keypoint_model"."""
    table = DETECTORS if kind == "detector" else KEYPOINT_MODELS
    if name not in table:
        raise ConfigError(
            f"Stage1Config.{kind} must be one of the registered {sorted(table)}, got {name!r}"
        )


def build_detector(name: str, config: Any) -> PersonDetector:
    """The person detector registered as ``name``, built for ``config`` (a Stage1Config)."""
    return _resolve("detector", DETECTORS, name)(config)  # type: ignore[no-any-return]


def build_keypoint_model(name: str, config: Any) -> KeypointModel:
    """The keypoint model registered as ``name``, built for ``config`` (a Stage1Config)."""
    return _resolve("keypoint model", KEYPOINT_MODELS, name)(config)  # type: ignore[no-any-return]


def register_detector(name: str, factory: str | Callable[[Any], PersonDetector]) -> None:
    """Add (or replace) a person detector: ``factory`` takes the Stage1Config."""
    DETECTORS[name] = factory


def register_keypoint_model(name: str, factory: str | Callable[[Any], KeypointModel]) -> None:
    """Add (or replace) a keypoint model: ``factory`` takes the Stage1Config."""
    KEYPOINT_MODELS[name] = factory
