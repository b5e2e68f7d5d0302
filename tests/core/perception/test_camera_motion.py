"""Background camera rotation (glamr_core.perception.camera_motion) on images synthesised by
warping a textured scene with known rotations, with and without independently moving blobs."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from glamr_core.errors import InputDataError
from glamr_core.perception.camera_motion import (
    CameraMotionConfig,
    CameraMotionEstimator,
    WithCameraMotion,
    fit_rotation,
    kabsch,
    people_mask,
)
from glamr_core.types import CameraIntrinsics, FrameObservations
from tests.core.perception import scene3d

W, H = 384, 288
K = CameraIntrinsics.default_for(W, H)


def texture(seed: int, w: int, h: int) -> np.ndarray:
    """A grey multi-scale noise texture (uint8)."""
    return scene3d.texture(seed, w, h, (3, 9, 27)).astype(np.uint8)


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


# -- rotation-only vs general motion, decided from the image (a ray-cast 3D scene) ----------


def _scene_verdicts(poses: list[tuple[np.ndarray, np.ndarray]]) -> list[tuple[str, float]]:
    from tests.core.perception.scene3d import default_scene, render

    scene = default_scene()
    est = CameraMotionEstimator()
    out = []
    for t, (R, c) in enumerate(poses):
        d = est.step(render(scene, K, R, c), t, K)
        if t:
            assert d is not None
            out.append((d.centre, d.parallax_fraction))
    return out


def test_a_camera_that_only_rotates_is_still_and_one_that_translates_has_moved() -> None:
    """A textured 3D scene (ground, far wall, boards at 4-15 m) rendered by ray casting: a
    panning and tilting camera at a fixed centre is 'still' at every frame; a camera that also
    steps 5-15 cm sideways or forward per frame (walking pace at 10 fps) has 'moved' at every
    frame, though the far wall alone would fit a rotation."""
    from tests.core.perception.scene3d import rot as rot3

    still = [(rot3([0.004 * t, np.radians(0.8) * t, 0.0]), np.zeros(3)) for t in range(5)]
    v = _scene_verdicts(still)
    assert all(c == "still" for c, _ in v) and max(s for _, s in v) < 0.05, v
    side = [(rot3([0.0, np.radians(0.5) * t, 0.0]), np.array([0.1 * t, 0.0, 0.0]))
            for t in range(4)]  # fmt: skip
    fwd = [(np.eye(3), np.array([0.0, 0.0, 0.15 * t])) for t in range(3)]
    small = [(np.eye(3), np.array([0.05 * t, 0.0, 0.0])) for t in range(3)]
    for path in (side, fwd, small):
        v = _scene_verdicts(path)
        assert all(c == "moved" for c, _ in v), v


def test_a_frame_without_a_measurement_is_bridged_to_the_last_measured_one() -> None:
    """Frame 2 is blank (no estimate); frame 3 is matched to frame 1 (prev_stamp_ns 1) and its
    rotation is the two steps together; the counters say one frame missing, one bridged."""
    Rs = [rot([0.0, np.radians(0.6) * t, 0.0]) for t in range(6)]
    est = CameraMotionEstimator()
    blank = np.full((H, W), 128, np.uint8)
    out = [est.step(blank if t == 2 else view(R), t, K) for t, R in enumerate(Rs)]
    assert out[0] is None and out[2] is None
    d3 = out[3]
    assert d3 is not None and d3.prev_stamp_ns == 1
    assert angle_deg(Rs[1].T @ Rs[3], d3.rotation) < 0.01
    assert out[4] is not None and out[4].prev_stamp_ns == 3
    assert (est.frames, est.missing, est.bridged) == (6, 1, 1)
    # without bridging the chain breaks: frame 3 has no reference (frame 2 was blank)
    plain = CameraMotionEstimator(CameraMotionConfig(max_bridge=0))
    out0 = [plain.step(blank if t == 2 else view(R), t, K) for t, R in enumerate(Rs)]
    assert out0[3] is None and plain.missing == 2 and plain.bridged == 0
    # a gap longer than max_bridge starts again from the newest image
    short = CameraMotionEstimator(CameraMotionConfig(max_bridge=1))
    seq = [view(Rs[0]), view(Rs[1]), blank, blank, view(Rs[4]), view(Rs[5])]
    res = [short.step(img, t, K) for t, img in enumerate(seq)]
    assert res[4] is None and res[5] is not None and res[5].prev_stamp_ns == 4


def test_a_fast_pan_is_tracked_with_the_predicted_flow() -> None:
    """A pan accelerating by 1.5 deg per frame up to 7 deg per frame (about 60 px at this
    focal): Lucas-Kanade from the corners' old places loses the fast steps; started where the
    last measured rate puts them, every step is measured, exactly."""
    pans = np.cumsum([-12.0, 1.0, 2.5, 4.0, 5.5, 7.0])
    Rs = [rot([0.0, np.radians(p), 0.0]) for p in pans]
    fast = CameraMotionEstimator()
    slow = CameraMotionEstimator(CameraMotionConfig(predict_flow=False, max_bridge=0))
    for est in (fast, slow):
        out = [est.step(view(R), t, K) for t, R in enumerate(Rs)]
        if est is fast:
            assert all(d is not None for d in out[1:])
            errs = [angle_deg(Rs[t - 1].T @ Rs[t], d.rotation) for t, d in enumerate(out) if d]
            assert max(errs) < 0.01, errs
    assert fast.missing == 0 and slow.missing >= 1, (fast.missing, slow.missing)


def test_a_view_with_few_corners_is_still_measured() -> None:
    """Bare pavement keeps a dozen or two trackable corners (the fast-pan bag, docs/stage1.md):
    the default min_inliers (12) measures the rotation; the former 25 gave up."""
    R1 = rot([0.0, np.radians(0.5), 0.0])
    keep = np.zeros((H, W), bool)
    for x, y in [(40 + 70 * i, 50 + 90 * j) for i in range(4) for j in range(2)]:
        keep[y : y + 12, x : x + 12] = True  # 8 small textured patches on a flat grey view

    def sparse(R: np.ndarray) -> np.ndarray:
        # patches fixed in the scene: mask warped with the view
        img = view(R)
        m = cv2.warpPerspective(keep.astype(np.uint8), K.matrix() @ R.T @ np.linalg.inv(K.matrix()),
                                (W, H), flags=cv2.INTER_NEAREST)  # fmt: skip
        return np.where(m > 0, img, 128).astype(np.uint8)

    out = {}
    for n in (12, 25):
        est = CameraMotionEstimator(CameraMotionConfig(min_inliers=n))
        est.step(sparse(np.eye(3)), 0, K)
        out[n] = est.step(sparse(R1), 1, K), est.last_tracked
    d, tracked = out[12]
    assert 12 <= tracked < 25, tracked
    assert d is not None and angle_deg(d.rotation, R1) < 0.02
    assert out[25][0] is None



def dim_view(R: np.ndarray, gain: float) -> np.ndarray:
    """The texture at ``gain`` times its contrast (bare pavement), with one small high-contrast
    3 x 3 checkerboard of 6 px squares fixed in the scene near the view's centre."""
    out = 128.0 + gain * (view(R).astype(np.float64) - 128.0)
    board = np.kron((np.indices((3, 3)).sum(0) % 2) * 255.0, np.ones((6, 6)))
    src = np.full((2 * H, 2 * W), -1.0)
    src[H - 9 : H + 9, W - 9 : W + 9] = board
    Hm = K.matrix() @ R.T @ np.linalg.inv(K_SRC)
    m = cv2.warpPerspective(src, Hm, (W, H), flags=cv2.INTER_NEAREST, borderValue=-1.0)
    return np.clip(np.round(np.where(m >= 0, m, out)), 0, 255).astype(np.uint8)


GAIN = 0.3
"""Contrast of dim_view's texture: the 0.005 bar drops it up to 0.3-0.45, 0.001 keeps it down to
0.2."""


def test_weak_background_corners_are_kept_beside_one_strong_corner() -> None:
    """A low-contrast view (pavement) with one high-contrast checkerboard in it: Shi-Tomasi's
    quality bar is relative to the strongest corner, so at the former quality_level 0.005 only
    the board's few corners pass and the rotation is not measured (the fast-pan bag's frames
    137-141, docs/stage1.md); the default 0.001 keeps the weak corners and measures it."""
    R1 = rot([0.0, np.radians(0.8), 0.0])
    res = {}
    for q in (0.005, 0.001):
        est = CameraMotionEstimator(CameraMotionConfig(quality_level=q))
        est.step(dim_view(np.eye(3), GAIN), 0, K)
        res[q] = est.step(dim_view(R1, GAIN), 1, K), est.last_tracked
    assert CameraMotionConfig().quality_level == 0.001
    assert res[0.005][0] is None, res[0.005]
    d, tracked = res[0.001]
    assert d is not None and tracked >= 50, tracked
    assert angle_deg(d.rotation, R1) < 0.01

