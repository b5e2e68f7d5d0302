"""glamr_core.perception.quantize: the part-int8 landmark model and person detector derived from
the fetched ones."""

from __future__ import annotations

import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

from glamr_core.errors import ModelError
from glamr_core.paths import data_dir
from glamr_core.perception import quantize
from glamr_core.perception.config import Stage1Config
from glamr_core.perception.detector import BlazePoseDetector
from glamr_core.perception.landmarks import BlazePoseLandmarker, PoseRoi
from glamr_core.perception.models import (
    FETCH_COMMAND,
    POSE_DETECTOR,
    POSE_DETECTOR_INT8MID,
    POSE_LANDMARK_FULL,
    POSE_LANDMARK_FULL_NOSEG,
    POSE_LANDMARK_INT8MID,
    DerivedModelFile,
    default_model_dir,
    derive_model,
    model_path,
)
from glamr_core.perception.video import iter_frames

VIDEO = data_dir() / "videos" / "vtest.avi"
pytestmark = pytest.mark.skipif(
    not (default_model_dir() / POSE_LANDMARK_FULL.name).exists(),
    reason=f"BlazePose files not fetched ({FETCH_COMMAND})",
)


def _outputs(model: bytes, x: np.ndarray) -> list[np.ndarray]:
    from ai_edge_litert.interpreter import Interpreter

    it = Interpreter(model_content=model, num_threads=1)
    it.allocate_tensors()
    it.set_tensor(it.get_input_details()[0]["index"], x)
    it.invoke()
    outs = sorted(it.get_output_details(), key=lambda d: str(d["name"]))
    return [np.array(it.get_tensor(d["index"])) for d in outs]


def test_folding_the_weights_changes_no_output() -> None:
    src = model_path(POSE_LANDMARK_FULL_NOSEG).read_bytes()
    folded = quantize.fold_weights(src)
    x = np.random.default_rng(0).uniform(0, 1, (1, 256, 256, 3)).astype(np.float32)
    for a, b in zip(_outputs(src, x), _outputs(folded, x), strict=True):
        assert np.array_equal(a, b)
    with pytest.raises(ModelError, match="single-graph"):
        quantize.fold_weights(_two_subgraphs(src))


def _two_subgraphs(model: bytes) -> bytes:
    from ai_edge_litert.tools import flatbuffer_utils as fu

    m = fu.read_model_from_bytearray(bytearray(model))
    m.subgraphs.append(m.subgraphs[0])
    return bytes(fu.convert_object_to_bytearray(m))


@pytest.mark.parametrize("model", [POSE_LANDMARK_INT8MID, POSE_DETECTOR_INT8MID])
def test_derivation_reproduces_the_pinned_file(tmp_path: Path, model: DerivedModelFile) -> None:
    """The set-up derives each int8 file from the fetched one and the committed ranges; the
    result is byte-identical to the pinned digest (derive_model raises otherwise), and it really
    holds int8 tensors."""
    shutil.copy(model_path(model.source), tmp_path / model.source.name)
    path = derive_model(model, tmp_path)
    from ai_edge_litert.interpreter import Interpreter

    kinds = {d["dtype"] for d in Interpreter(model_path=str(path)).get_tensor_details()}
    assert np.int8 in kinds and np.float32 in kinds  # part int8, part float


def test_mismatched_ranges_are_refused(tmp_path: Path) -> None:
    spans, ranges = quantize.load_ranges()
    assert spans == list(POSE_LANDMARK_INT8MID.int8_ops)
    det_spans, _ = quantize.load_ranges(quantize.ranges_path(POSE_DETECTOR_INT8MID))
    assert det_spans == list(POSE_DETECTOR_INT8MID.int8_ops)
    assert quantize.ranges_path(POSE_LANDMARK_INT8MID) == quantize.LANDMARK_RANGES
    assert quantize.ranges_path(POSE_DETECTOR_INT8MID) == quantize.DETECTOR_RANGES
    folded = quantize.fold_weights(model_path(POSE_LANDMARK_FULL_NOSEG).read_bytes())
    with pytest.raises(ModelError, match="first <= last"):
        quantize.quantize_ops(folded, [(20, 10)], ranges)
    bad = tmp_path / "ranges.json"
    bad.write_text("{}")
    with pytest.raises(ModelError, match="cannot read"):
        quantize.load_ranges(bad)


@pytest.mark.skipif(not VIDEO.exists(), reason=f"{VIDEO} missing")
def test_int8_landmarks_stay_close_to_the_float_ones() -> None:
    """vtest frame 0, the three people's upright ROIs (tests/data/vtest_gt.json boxes): the
    part-int8 model's limb landmarks lie within 1.5 px (image) median of the float model's, the
    pose flag agrees, and a crop with nobody in it is rejected by both."""
    rgb = cv2.cvtColor(next(iter(iter_frames(VIDEO, 1))), cv2.COLOR_BGR2RGB)
    boxes = [(253, 219, 283, 309), (499, 157, 530, 232), (637, 241, 683, 321)]
    f32 = BlazePoseLandmarker(model=POSE_LANDMARK_FULL_NOSEG)
    i8 = BlazePoseLandmarker(model=POSE_LANDMARK_INT8MID)
    errs = []
    for x0, y0, x1, y1 in boxes:
        roi = PoseRoi((x0 + x1) / 2, (y0 + y1) / 2, 1.3 * (y1 - y0), 0.0)
        a, b = f32.run(rgb, roi), i8.run(rgb, roi)
        assert a.pose_score > 0.5 and b.pose_score > 0.5
        errs += list(np.linalg.norm(a.image_xyz[11:29, :2] - b.image_xyz[11:29, :2], axis=1))
    assert np.median(errs) < 1.5
    empty = PoseRoi(700, 60, 100, 0.0)  # the wall at the top right
    assert f32.run(rgb, empty).pose_score < 0.5 and i8.run(rgb, empty).pose_score < 0.5


@pytest.mark.skipif(not VIDEO.exists(), reason=f"{VIDEO} missing")
def test_int8_detector_finds_the_same_people_as_the_float_one() -> None:
    """vtest frame 0, square crops around the three people (tests/data/vtest_gt.json boxes) at
    Stage I's crop scales: the part-int8 detector finds a person in each crop as the float one
    does, its best box within 2 px (image) of the float one's and its score within 0.05; in a
    crop with nobody in it neither finds anyone. The default Stage I runs the float file
    (docs/stage1.md, round 12)."""
    assert Stage1Config().pose_detector_model == "float"
    rgb = cv2.cvtColor(next(iter(iter_frames(VIDEO, 1))), cv2.COLOR_BGR2RGB)
    boxes = [(253, 219, 283, 309), (499, 157, 530, 232), (637, 241, 683, 321)]
    f32 = BlazePoseDetector(model=POSE_DETECTOR)
    i8 = BlazePoseDetector(model=POSE_DETECTOR_INT8MID)
    for x0, y0, x1, y1 in boxes:
        for scale in (Stage1Config().crop_scale, Stage1Config().track_crop_scale):
            args = ((x0 + x1) / 2, (y0 + y1) / 2, scale * (y1 - y0))
            a, b = f32.detect_crop(rgb, *args), i8.detect_crop(rgb, *args)
            assert len(a) >= 1 and len(b) == len(a)
            best_a, best_b = max(a, key=lambda d: d.score), max(b, key=lambda d: d.score)
            assert np.abs(best_a.box - best_b.box).max() < 2.0
            assert abs(best_a.score - best_b.score) < 0.05
    assert f32.detect_crop(rgb, 700, 60, 110) == [] and i8.detect_crop(rgb, 700, 60, 110) == []
