"""BlazePose model files: fetching, verification, loading errors; detector/landmark geometry."""

from __future__ import annotations

import hashlib
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from glamr_core.errors import ModelError
from glamr_core.perception.detector import ssd_anchors, weighted_nms
from glamr_core.perception.landmarks import (
    BlazePoseLandmarker,
    PoseRoi,
    refine_from_heatmap,
    roi_affine,
    roi_from_points,
)
from glamr_core.perception.models import (
    FETCH_COMMAND,
    POSE_DETECTOR,
    POSE_LANDMARK_FULL,
    POSE_LANDMARK_FULL_NOSEG,
    default_model_dir,
    extract_from_wheel,
    load_interpreter,
    model_path,
    prune_outputs,
)


def test_missing_model_file_names_file_and_fetch_command(tmp_path: Path) -> None:
    with pytest.raises(ModelError) as err:
        load_interpreter(POSE_DETECTOR, tmp_path)
    msg = str(err.value)
    assert str(tmp_path / "pose_detection.tflite") in msg
    assert FETCH_COMMAND in msg
    with pytest.raises(ModelError, match=r"pose_landmark_full\.tflite"):
        BlazePoseLandmarker(tmp_path)


def test_truncated_model_file_is_rejected(tmp_path: Path) -> None:
    (tmp_path / POSE_LANDMARK_FULL.name).write_bytes(b"not a model")
    with pytest.raises(ModelError, match="expected 6440512"):
        model_path(POSE_LANDMARK_FULL, tmp_path)


def test_wheel_with_wrong_content_is_rejected(tmp_path: Path) -> None:
    wheel = tmp_path / "mediapipe-0.10.14-cp311-cp311-linux_x86_64.whl"
    with zipfile.ZipFile(wheel, "w") as zf:
        zf.writestr(POSE_DETECTOR.wheel_path, b"tampered")
        zf.writestr(POSE_LANDMARK_FULL.wheel_path, b"tampered")
    with pytest.raises(ModelError, match="sha256"):
        extract_from_wheel(wheel, tmp_path / "out")
    assert not (tmp_path / "out" / POSE_DETECTOR.name).exists()
    bad = tmp_path / "empty.whl"
    with zipfile.ZipFile(bad, "w") as zf:
        zf.writestr("x", b"")
    with pytest.raises(ModelError, match="not a mediapipe"):
        extract_from_wheel(bad, tmp_path / "out")


def test_anchor_layout_matches_the_model() -> None:
    a = ssd_anchors()
    assert a.shape == (2254, 2)  # 28^2 * 2 + 14^2 * 2 + 7^2 * 6
    assert np.allclose(a[0], [0.5 / 28, 0.5 / 28]) and np.allclose(a[-1], [6.5 / 7, 6.5 / 7])


def test_weighted_nms_merges_overlaps() -> None:
    boxes = np.array([[0, 0, 10, 10], [1, 0, 11, 10], [50, 50, 60, 60]], float)
    kps = np.zeros((3, 4, 2))
    kps[1] += 2.0
    out = weighted_nms(boxes, kps, np.array([0.9, 0.3, 0.8]), 0.3)
    assert len(out) == 2
    assert out[0].score == 0.9 and np.allclose(out[0].box[0], 0.25)
    assert np.allclose(out[0].keypoints, 0.5)


def test_roi_geometry() -> None:
    upright = roi_from_points(np.array([100.0, 200.0]), np.array([100.0, 150.0]))
    assert upright.angle == pytest.approx(0.0) and upright.side == pytest.approx(125.0)
    tilted = roi_from_points(np.array([0.0, 0.0]), np.array([10.0, 0.0]))  # lying, head right
    assert tilted.angle == pytest.approx(np.pi / 2)
    a = roi_affine(PoseRoi(50, 60, 100, np.pi / 2), 256)
    # crop top-centre (128, 0) is "up" in the ROI: with +90 deg it lies right of the centre
    assert np.allclose(a[:, :2] @ [128, 0] + a[:, 2], [100, 60])


def test_heatmap_refinement_moves_to_the_peak() -> None:
    hm = np.full((64, 64, 2), -10.0)
    hm[20, 30, 0] = 10.0  # landmark 0 peak at col 30, row 20
    uv = np.array([[31.5 / 64, 21.5 / 64], [0.5, 0.5]])
    out, conf = refine_from_heatmap(uv, hm)
    assert np.allclose(out[0], [30 / 64, 20 / 64], atol=1e-3)
    assert np.allclose(out[1], uv[1])  # no confident peak: unchanged
    assert conf[0] > 0.99 and conf[1] < 0.01


def _refine_one_by_one(
    uv: np.ndarray, hm: np.ndarray, kernel: int = 7, thr: float = 0.5
) -> tuple[np.ndarray, np.ndarray]:
    """mediapipe's loop, landmark by landmark (int() truncation, clipped windows)."""
    hh, wh, n = hm.shape
    out, conf, off = uv.copy(), np.zeros(n), (kernel - 1) // 2
    for i in range(n):
        col, row = int(uv[i, 0] * wh), int(uv[i, 1] * hh)
        if not (0 <= col < wh and 0 <= row < hh):
            continue
        r0, r1, c0, c1 = (
            max(0, row - off),
            min(hh, row + off + 1),
            max(0, col - off),
            min(wh, col + off + 1),
        )
        w = 1.0 / (1.0 + np.exp(-hm[r0:r1, c0:c1, i].astype(np.float64)))
        conf[i] = w.max()
        if conf[i] >= thr:
            rows, cols = np.mgrid[r0:r1, c0:c1]
            out[i] = [(w * cols).sum() / w.sum() / wh, (w * rows).sum() / w.sum() / hh]
    return out, conf


def test_vectorised_heatmap_refinement_equals_the_loop() -> None:
    rng = np.random.default_rng(0)
    for _ in range(50):  # landmarks near and beyond the borders, peaks of all strengths
        hm = (3.0 * rng.normal(size=(64, 64, 39))).astype(np.float32)
        uv = rng.uniform(-0.1, 1.1, size=(39, 2))
        out, conf = refine_from_heatmap(uv, hm)
        ref_out, ref_conf = _refine_one_by_one(uv, hm)
        assert np.allclose(out, ref_out, atol=1e-12) and np.allclose(conf, ref_conf, atol=1e-12)


@pytest.mark.skipif(
    not (default_model_dir() / POSE_DETECTOR.name).exists(),
    reason=f"BlazePose files not fetched ({FETCH_COMMAND})",
)
def test_real_models_load_with_expected_signatures() -> None:
    det = load_interpreter(POSE_DETECTOR)
    assert [tuple(d["shape"]) for d in det.get_input_details()] == [(1, 224, 224, 3)]
    lm = load_interpreter(POSE_LANDMARK_FULL)
    sizes = sorted(int(np.prod(d["shape"])) for d in lm.get_output_details())
    assert sizes == [1, 117, 195, 256 * 256, 64 * 64 * 39]
    pruned = load_interpreter(POSE_LANDMARK_FULL_NOSEG)
    sizes = sorted(int(np.prod(d["shape"])) for d in pruned.get_output_details())
    assert sizes == [1, 117, 195, 64 * 64 * 39]


_needs_models = pytest.mark.skipif(
    not (default_model_dir() / POSE_LANDMARK_FULL.name).exists(),
    reason=f"BlazePose files not fetched ({FETCH_COMMAND})",
)


def _outputs(interp: object, x: np.ndarray) -> dict[str, np.ndarray]:
    it: Any = interp
    it.set_tensor(it.get_input_details()[0]["index"], x)
    it.invoke()
    return {d["name"]: it.get_tensor(d["index"]).copy() for d in it.get_output_details()}


@_needs_models
def test_pruned_landmark_model_gives_the_same_outputs_without_the_mask() -> None:
    full = load_interpreter(POSE_LANDMARK_FULL)
    pruned = load_interpreter(POSE_LANDMARK_FULL_NOSEG)
    assert len(pruned._get_ops_details()) < len(full._get_ops_details())
    rng = np.random.default_rng(3)
    for _ in range(2):
        x = rng.random((1, 256, 256, 3), dtype=np.float32)
        a, b = _outputs(full, x), _outputs(pruned, x)
        assert sorted(a) == ["Identity", "Identity_1", "Identity_2", "Identity_3", "Identity_4"]
        assert sorted(b) == ["Identity", "Identity_1", "Identity_3", "Identity_4"]
        for name, value in b.items():
            assert np.array_equal(value, a[name]), name


@_needs_models
def test_pruned_file_is_made_from_the_source_when_missing(tmp_path: Path) -> None:
    src = default_model_dir() / POSE_LANDMARK_FULL.name
    (tmp_path / POSE_LANDMARK_FULL.name).write_bytes(src.read_bytes())
    path = model_path(POSE_LANDMARK_FULL_NOSEG, tmp_path)
    data = path.read_bytes()
    assert len(data) == POSE_LANDMARK_FULL_NOSEG.size
    assert hashlib.sha256(data).hexdigest() == POSE_LANDMARK_FULL_NOSEG.sha256
    with pytest.raises(ModelError, match="not in the model"):
        prune_outputs(src.read_bytes(), ("no_such_output",))


def test_pruned_file_without_source_names_the_fetch_command(tmp_path: Path) -> None:
    with pytest.raises(ModelError) as err:
        model_path(POSE_LANDMARK_FULL_NOSEG, tmp_path)
    assert POSE_LANDMARK_FULL.name in str(err.value) and FETCH_COMMAND in str(err.value)
