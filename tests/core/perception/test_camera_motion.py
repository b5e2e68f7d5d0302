"""Background camera rotation (glamr_core.perception.camera_motion) on images synthesised by
warping a textured scene with known rotations, with and without independently moving blobs."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from glamr_core.errors import InputDataError
from glamr_core.perception.camera_motion import (
    CameraMotionEstimator,
    WithCameraMotion,
    fit_rotation,
    kabsch,
    people_mask,
)
from glamr_core.types import CameraIntrinsics, FrameObservations

W, H = 384, 288
K = CameraIntrinsics.default_for(W, H)


def texture(seed: int, w: int, h: int) -> np.ndarray:
    """A grey multi-scale noise texture (uint8)."""
    rng = np.random.default_rng(seed)
    img = np.zeros((h, w), np.float32)
    for s in (3, 9, 27):
        n = rng.random((h // s + 2, w // s + 2)).astype(np.float32)
        img += cv2.resize(n, (w, h), interpolation=cv2.INTER_CUBIC)
    return cv2.normalize(img, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)


SRC = texture(0, 2 * W, 2 * H)
K_SRC = np.array([[K.fx, 0.0, W - 0.5], [0.0, K.fy, H - 0.5], [0.0, 0.0, 1.0]])


def rot(aa: np.ndarray) -> np.ndarray:
    return np.asarray(cv2.Rodrigues(np.asarray(aa, np.float64).reshape(3, 1))[0])


def view(R: np.ndarray) -> np.ndarray:
    """The scene seen by a camera with intrinsics K rotated by R (R_src_cam) from the source."""
    Hm = K.matrix() @ R.T @ np.linalg.inv(K_SRC)
    return cv2.warpPerspective(SRC, Hm, (W, H), flags=cv2.INTER_LINEAR)


def angle_deg(A: np.ndarray, B: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip((np.trace(A.T @ B) - 1) / 2, -1.0, 1.0))))


def random_path(n: int, seed: int, max_deg: float = 2.0) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    Rs = [np.eye(3)]
    for _ in range(n - 1):
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        Rs.append(Rs[-1] @ rot(axis * np.radians(rng.uniform(0.1, max_deg))))
    return Rs


def test_rotations_of_a_warped_texture_are_recovered_well_under_0_01_deg() -> None:
    Rs = random_path(12, seed=1)
    est = CameraMotionEstimator()
    assert est.step(view(Rs[0]), 0, K) is None  # no previous image
    errs = []
    for t in range(1, len(Rs)):
        d = est.step(view(Rs[t]), t, K)
        assert d is not None and d.prev_stamp_ns == t - 1
        assert d.inliers >= 100 and d.rms_px < 0.5
        errs.append(angle_deg(Rs[t - 1].T @ Rs[t], d.rotation))
    assert max(errs) < 0.01, errs


def test_moving_blobs_inside_the_given_boxes_do_not_bias_the_estimate() -> None:
    """Four large textured blobs move 3-6 px per frame against a slowly panning background:
    with their boxes masked the rotation stays exact; unmasked they pull it off."""
    Rs = [rot([0.0, np.radians(0.3) * t, 0.0]) for t in range(8)]
    blob = texture(5, 90, 140)
    rng = np.random.default_rng(2)
    starts = rng.uniform([20, 20], [W - 110, H - 160], (4, 2))

    def frame(t: int) -> tuple[np.ndarray, list[np.ndarray]]:
        img = view(Rs[t]).copy()
        boxes = []
        for i, (x, y) in enumerate(starts):
            x0, y0 = int(x + 6 * t * (-1) ** i), int(y + 3 * t)
            img[y0 : y0 + 140, x0 : x0 + 90] = blob
            boxes.append(np.array([x0, y0, x0 + 90, y0 + 140], np.float64))
        return img, boxes

    masked, unmasked = CameraMotionEstimator(), CameraMotionEstimator()
    err_m, err_u = [], []
    for t in range(len(Rs)):
        img, boxes = frame(t)
        dm = masked.step(img, t, K, boxes)
        du = unmasked.step(img, t, K)
        if t == 0:
            continue
        gt = Rs[t - 1].T @ Rs[t]
        assert dm is not None
        err_m.append(angle_deg(gt, dm.rotation))
        err_u.append(np.inf if du is None else angle_deg(gt, du.rotation))
    assert max(err_m) < 0.01, err_m
    # unmasked, the blobs hold most corners and RANSAC locks onto one blob's motion (measured
    # 0.5-1.1 deg): the boxes matter
    assert np.median(err_u) > 0.1, err_u


def test_no_estimate_on_a_blank_image_or_a_size_change_and_bad_input_is_refused() -> None:
    est = CameraMotionEstimator()
    blank = np.full((H, W), 128, np.uint8)
    assert est.step(blank, 0, K) is None
    assert est.step(blank, 1, K) is None  # no corners
    assert est.step(view(np.eye(3)), 2, K) is None  # previous was blank: too few tracks
    small = cv2.resize(view(np.eye(3)), (W // 2, H // 2))
    assert est.step(small, 3, CameraIntrinsics.default_for(W // 2, H // 2)) is None
    # everything masked: nothing to track
    full = [np.array([0.0, 0.0, W, H])]
    est2 = CameraMotionEstimator()
    est2.step(view(np.eye(3)), 0, K, full)
    assert est2.step(view(rot([0.0, 0.01, 0.0])), 1, K, full) is None
    with pytest.raises(InputDataError):
        est.step(np.zeros((H, W, 3), np.float32), 4, K)  # type: ignore[arg-type]


def test_mask_kabsch_and_fit_rotation_basics() -> None:
    m = people_mask((100, 200), [np.array([50.0, 20.0, 70.0, 60.0])], 0.1, 2.0, 4)
    assert m[0, 100] == 0 and m[50, 10] == 255  # border, background
    assert m[40, 60] == 0 and m[40, 46] == 0 and m[40, 40] == 255  # box and its dilation
    rng = np.random.default_rng(0)
    b = rng.normal(size=(50, 3))
    b /= np.linalg.norm(b, axis=1, keepdims=True)
    R = rot([0.1, -0.2, 0.3])
    assert np.allclose(kabsch(b @ R.T, b), R, atol=1e-12)
    # 40 % outliers among pixel correspondences of a pure rotation
    Km = K.matrix()
    uv_cur = rng.uniform([0, 0], [W, H], (200, 2))
    bc = np.c_[uv_cur, np.ones(200)] @ np.linalg.inv(Km).T
    R2 = rot([0.0, 0.02, 0.005])
    pp = bc @ R2.T @ Km.T
    uv_prev = pp[:, :2] / pp[:, 2:]
    uv_prev[:80] += rng.uniform(-30, 30, (80, 2))
    from glamr_core.perception.camera_motion import CameraMotionConfig

    fit = fit_rotation(uv_prev, uv_cur, Km, CameraMotionConfig())
    assert fit is not None
    Rf, inl = fit
    assert angle_deg(Rf, R2) < 1e-6 and inl[80:].all() and inl[:80].sum() < 5


def test_with_camera_motion_wraps_an_image_stage() -> None:
    class Replay:
        def step(self, image: np.ndarray, stamp_ns: int, frame_index: int,
                 intrinsics: CameraIntrinsics | None = None) -> FrameObservations:  # fmt: skip
            return FrameObservations(stamp_ns, frame_index, intrinsics or K)

    stage = WithCameraMotion(Replay())
    R1 = rot([0.0, 0.01, 0.0])
    f0 = stage.step(cv2.cvtColor(view(np.eye(3)), cv2.COLOR_GRAY2RGB), 10, 0, K)
    f1 = stage.step(cv2.cvtColor(view(R1), cv2.COLOR_GRAY2RGB), 20, 1, K)
    assert f0.camera_delta is None and f1.camera_delta is not None
    assert f1.camera_delta.prev_stamp_ns == 10
    assert angle_deg(f1.camera_delta.rotation, R1) < 0.01
