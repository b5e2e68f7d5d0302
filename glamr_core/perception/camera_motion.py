"""Frame-to-frame camera rotation from the image background (an extension beyond the paper).

GLAMR's stage IV sees only people, so on a video with a few small, noisily estimated people its
camera drifts. Later work (SLAHMR, TRAM, WHAM) takes the camera motion from the image instead.
This module measures the camera's *rotation* between consecutive images from the static
background, for stage IV's optional E_vo term (glamr_core.optimizer.energy.res_vo):

1. Shi-Tomasi corners (``cv2.goodFeaturesToTrack``) on the previous image, outside the tracked
   people's boxes (dilated) and the image border;
2. pyramidal Lucas-Kanade tracking into the current image and back (forward-backward check: a
   point must return within ``fb_max_px``), and the tracked point must also lie outside the
   current frame's (dilated) people boxes;
3. a rotation-only model x_{t-1} ~ K R K^-1 x_t on the bearing vectors: RANSAC over minimal
   2-point rotations (Kabsch / Wahba by SVD, all hypotheses in one batched SVD), inliers by
   reprojection error in pixels, then a least-squares refit on the inliers and a second inlier
   pass.

Result: :class:`glamr_core.types.CameraDelta` (R_{cam t-1 <- cam t}, inlier count, rms), or None
when the background gives too few consistent correspondences (first frame, blank or dark
image, almost everything covered by people, a cut). A camera that translates violates the
model for near points; the RANSAC threshold keeps the far background, and stage IV's robust
kernel downweights what remains.

Cost at 384x288 with the defaults: see docs/stage1.md (a few ms per frame).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np
import numpy.typing as npt

from glamr_core.errors import ConfigError, InputDataError
from glamr_core.types import (
    CameraDelta,
    CameraIntrinsics,
    CentreMotion,
    FloatArray,
    FrameObservations,
)

U8Array = npt.NDArray[np.uint8]


@dataclass(frozen=True)
class CameraMotionConfig:
    """Background rotation estimator settings (defaults chosen at 384x288, docs/stage1.md)."""

    max_corners: int = 250
    """At most this many corners per image."""
    quality_level: float = 0.001
    """Shi-Tomasi quality relative to the strongest corner. (0.005 until the fast-pan bag of
    docs/stage1.md: one strong corner in view set a bar that dropped the weak pavement corners
    of a crowded, zoomed view, and frames 137-141 of that bag had no estimate: 10 tracked
    points, then 2, 1, 0; at 0.001 every frame has one, per-frame error max 0.12 -> 0.05 deg.
    ``max_corners`` caps the count, so a textured view (the demo bag) is unchanged.)"""
    min_distance: int = 7
    """Minimum distance between corners (px)."""
    block_size: int = 7
    """Corner detector window (px)."""
    lk_window: int = 11
    """Lucas-Kanade window side (px)."""
    lk_levels: int = 3
    """Pyramid levels above the image (handles motions up to about lk_window * 2^levels px)."""
    fb_max_px: float = 0.5
    """Forward-backward check: a track must come back within this distance (px)."""
    border_px: int = 4
    """Corners this close to the image border are not used."""
    box_margin: float = 0.1
    """People's boxes are dilated by this fraction of their size on every side ..."""
    box_margin_px: float = 6.0
    """... plus this many pixels."""
    ransac_px: float = 1.0
    """Inlier threshold of the rotation model (reprojection error in pixels)."""
    ransac_iters: int = 128
    """RANSAC hypotheses (2-point rotations), evaluated in one batch."""
    min_inliers: int = 12
    """Fewer inliers than this: no estimate (None). (25 until the fast-pan bag of
    docs/stage1.md: zoomed onto bare pavement a view keeps 12-25 trackable corners; at 25, 60
    of its 199 frames had no estimate, at 12, 5, per-frame error median 0.006 deg, max 0.12.)"""
    min_inlier_ratio: float = 0.3
    """Or fewer than this fraction of the tracked points: no estimate."""
    seed: int = 0
    """RANSAC sampling seed (the estimate is deterministic for a given input)."""
    still_max_parallax: float = 0.1
    """Centre verdict (:func:`centre_verdict`): the camera centre is 'still' when at most this
    share of the rigid background (inliers of the general two-view model) leaves the rotation
    model by more than ``ransac_px`` ..."""
    moved_min_parallax: float = 0.2
    """... and 'moved' when at least this share does (in between: 'unknown', no claim)."""
    min_parallax_points: int = 10
    """'moved' also needs at least this many such points (not one small unmasked mover)."""
    min_verdict_points: int = 25
    """A verdict needs at least this many correspondences consistent with the general model
    (fewer: 'unknown', the centre is not held on thin evidence)."""
    max_bridge: int = 5
    """A frame without a measurement is bridged: the next image is matched to the last image
    that had one (its features kept), up to this many frames back; 0 = never bridge."""
    predict_flow: bool = True
    """Start the Lucas-Kanade search where the last measured rotation rate predicts each corner
    (fast pans; across a bridged gap the rate times the gap)."""

    def __post_init__(self) -> None:
        if self.max_corners < 8 or self.min_inliers < 3:
            raise ConfigError("CameraMotionConfig: max_corners >= 8 and min_inliers >= 3 needed")
        if self.ransac_px <= 0 or self.fb_max_px <= 0:
            raise ConfigError("CameraMotionConfig: ransac_px and fb_max_px must be > 0")
        if not 0.0 <= self.min_inlier_ratio <= 1.0:
            raise ConfigError("CameraMotionConfig.min_inlier_ratio must lie in [0, 1]")
        if not 0.0 <= self.still_max_parallax <= self.moved_min_parallax <= 1.0:
            raise ConfigError(
                "CameraMotionConfig: 0 <= still_max_parallax <= moved_min_parallax <= 1 needed"
            )
        if self.max_bridge < 0:
            raise ConfigError("CameraMotionConfig.max_bridge must be >= 0")


def people_mask(shape: tuple[int, int], boxes: Sequence[FloatArray], margin: float,
                margin_px: float, border_px: int) -> U8Array:  # fmt: skip
    """(H, W) uint8 mask, 255 where background corners may be taken: outside every box (4,)
    (xmin, ymin, xmax, ymax px) dilated by ``margin`` x its size + ``margin_px``, and at least
    ``border_px`` from the image border."""
    h, w = shape
    mask = np.zeros((h, w), np.uint8)
    mask[border_px : h - border_px, border_px : w - border_px] = 255
    for b in boxes:
        b = np.asarray(b, np.float64)
        if b.shape != (4,) or not np.all(np.isfinite(b)):
            continue
        bw, bh = b[2] - b[0], b[3] - b[1]
        x0 = int(np.floor(b[0] - margin * bw - margin_px))
        y0 = int(np.floor(b[1] - margin * bh - margin_px))
        x1 = int(np.ceil(b[2] + margin * bw + margin_px))
        y1 = int(np.ceil(b[3] + margin * bh + margin_px))
        mask[max(y0, 0) : max(min(y1, h), 0), max(x0, 0) : max(min(x1, w), 0)] = 0
    return mask


def _bearings(uv: FloatArray, K: FloatArray) -> FloatArray:
    """Unit bearing vectors (n, 3) of pixels uv (n, 2)."""
    x = (uv[:, 0] - K[0, 2]) / K[0, 0]
    y = (uv[:, 1] - K[1, 2]) / K[1, 1]
    b = np.stack([x, y, np.ones_like(x)], 1)
    out: FloatArray = b / np.linalg.norm(b, axis=1, keepdims=True)
    return out


def kabsch(a: FloatArray, b: FloatArray, w: FloatArray | None = None) -> FloatArray:
    """Rotation(s) R minimising sum w |a - R b|^2 for direction sets a, b (..., n, 3) -> (..., 3, 3)
    (Wahba's problem by SVD, det +1)."""
    bw = b if w is None else b * w[..., None]
    M = np.swapaxes(a, -1, -2) @ bw  # sum a b^T  (..., 3, 3)
    U, _, Vt = np.linalg.svd(M)
    d = np.sign(np.linalg.det(U @ Vt))
    D = np.zeros(M.shape)
    D[..., 0, 0] = 1.0
    D[..., 1, 1] = 1.0
    D[..., 2, 2] = d
    out: FloatArray = U @ D @ Vt
    return out


def _reproj_err(R: FloatArray, b_cur: FloatArray, uv_prev: FloatArray, K: FloatArray
                ) -> FloatArray:  # fmt: skip
    """Pixel distance between K R b_cur and uv_prev; R (..., 3, 3) -> (..., n)."""
    d = b_cur @ np.swapaxes(R, -1, -2)  # (..., n, 3)
    z = np.maximum(d[..., 2], 1e-9)
    u = K[0, 0] * d[..., 0] / z + K[0, 2]
    v = K[1, 1] * d[..., 1] / z + K[1, 2]
    out: FloatArray = np.hypot(u - uv_prev[..., 0], v - uv_prev[..., 1])
    return out


BoolArray = npt.NDArray[np.bool_]


def fit_rotation(uv_prev: FloatArray, uv_cur: FloatArray, K: FloatArray,
                 cfg: CameraMotionConfig) -> tuple[FloatArray, BoolArray] | None:  # fmt: skip
    """Robust rotation-only fit: R (3, 3) with uv_prev ~ K R K^-1 uv_cur and the inlier mask
    (n,), or None with fewer than ``cfg.min_inliers`` inliers. uv_prev, uv_cur (n, 2) pixels."""
    n = len(uv_prev)
    if n < max(cfg.min_inliers, 2):
        return None
    a, b = _bearings(uv_prev, K), _bearings(uv_cur, K)
    rng = np.random.default_rng(cfg.seed)
    i = rng.integers(0, n, (cfg.ransac_iters, 2))
    i[:, 1] = np.where(i[:, 1] == i[:, 0], (i[:, 0] + 1) % n, i[:, 1])
    Rh = kabsch(a[i], b[i])  # (iters, 3, 3)
    # hypotheses scored by the angle between a and R b: a^T R b for every (hypothesis, point)
    # in one (iters, 9) x (9, n) product; the pixel threshold as 1 - cos(angle) at the focal
    ab = (a[:, :, None] * b[:, None, :]).reshape(n, 9)
    cos = Rh.reshape(-1, 9) @ ab.T  # (iters, n)
    inl = 1.0 - cos < 0.5 * (cfg.ransac_px / max(K[0, 0], K[1, 1])) ** 2
    best = int(np.argmax(inl.sum(1)))
    mask = inl[best]
    for _ in range(2):  # refit on the inliers, re-select
        if mask.sum() < 3:
            return None
        R = kabsch(a[mask], b[mask])
        mask = _reproj_err(R, b, uv_prev, K) < cfg.ransac_px
    if mask.sum() < cfg.min_inliers:
        return None
    R = kabsch(a[mask], b[mask])
    return R, mask


def centre_verdict(uv_prev: FloatArray, uv_cur: FloatArray, K: FloatArray, R: FloatArray,
                   cfg: CameraMotionConfig) -> tuple[CentreMotion, float]:  # fmt: skip
    """Did the camera centre move between two images? Rotation-only vs general two-view model
    selection on background correspondences uv_prev, uv_cur (n, 2) px, given the fitted
    rotation R (uv_prev ~ K R K^-1 uv_cur).

    The general model is an essential matrix (RANSAC, threshold ``ransac_px``): its inliers are
    the correspondences consistent with *some* rigid camera motion (independently moving
    things mostly fall out). A translating camera shows parallax: near background points leave
    the rotation model. The verdict compares the share of the essential model's inliers the
    rotation misses (by more than ``ransac_px``) with ``still_max_parallax`` /
    ``moved_min_parallax``. (GRIC was tried first: its capped outlier cost prefers the rotation
    whenever a far background dominates; on a rendered scene a 0.15 m sideways step tied.)
    Returns the verdict and the share (NaN when undecided for lack of points)."""
    n = len(uv_prev)
    if n < max(cfg.min_verdict_points, 8):
        return "unknown", float("nan")
    f = float(max(K[0, 0], K[1, 1]))
    n0 = np.column_stack([(uv_prev[:, 0] - K[0, 2]) / K[0, 0], (uv_prev[:, 1] - K[1, 2]) / K[1, 1]])
    n1 = np.column_stack([(uv_cur[:, 0] - K[0, 2]) / K[0, 0], (uv_cur[:, 1] - K[1, 2]) / K[1, 1]])
    cv2.setRNGSeed(cfg.seed)
    E, em = cv2.findEssentialMat(n1, n0, 1.0, (0.0, 0.0), cv2.RANSAC, 0.999,
                                 cfg.ransac_px / f)  # fmt: skip
    if E is None or em is None:
        return "unknown", float("nan")
    rigid = em.ravel() > 0
    if rigid.sum() < cfg.min_verdict_points:
        return "unknown", float("nan")
    off = _reproj_err(R, _bearings(uv_cur, K), uv_prev, K) > cfg.ransac_px
    share = float((off & rigid).sum() / rigid.sum())
    if share <= cfg.still_max_parallax:
        return "still", share
    if share >= cfg.moved_min_parallax and (off & rigid).sum() >= cfg.min_parallax_points:
        return "moved", share
    return "unknown", share


def _power(R: FloatArray, k: float) -> FloatArray:
    """R^k (the same axis, k times the angle)."""
    aa, _ = cv2.Rodrigues(np.asarray(R, np.float64))
    out, _ = cv2.Rodrigues(aa * k)
    return np.asarray(out, np.float64)


@dataclass
class _Reference:
    """The image the next one is matched to: the last one with a measurement (or the first)."""

    gray: U8Array
    boxes: list[FloatArray]
    stamp_ns: int
    age: int = 0
    """Images since it (1 = the previous image)."""


class CameraMotionEstimator:
    """Per-stream state: the reference image (the last one with a measurement), its stamp and
    its people boxes, and the last measured rotation rate.

    ``step(image, stamp_ns, intrinsics, boxes)`` returns the camera rotation since the
    reference image (None on the first call or when no estimate is possible). Normally the
    reference is the previous image; after images without a measurement it stays the last
    measured one (up to ``max_bridge`` images back), so the rotation chain does not break: the
    result's ``prev_stamp_ns`` names it. Counters: ``frames`` (images seen), ``missing``
    (images after the first without a measurement), ``bridged`` (measurements across a gap).
    """

    def __init__(self, config: CameraMotionConfig | None = None) -> None:
        self.config = config or CameraMotionConfig()
        self._ref: _Reference | None = None
        self._rate: FloatArray | None = None  # last measured rotation per image
        self.last_tracked = 0
        """Background points tracked (forward-backward consistent) at the last step."""
        self.frames = 0
        self.missing = 0
        self.bridged = 0

    def reset(self) -> None:
        """Forget the reference image (the next step returns None)."""
        self._ref = None
        self._rate = None

    def step(self, image: npt.NDArray[np.uint8], stamp_ns: int, intrinsics: CameraIntrinsics,
             boxes: Sequence[FloatArray] = ()) -> CameraDelta | None:  # fmt: skip
        """One image (H, W, 3) RGB or (H, W) grey uint8, its stamp, the pinhole intrinsics and
        the people boxes (4,) (xmin, ymin, xmax, ymax px) to keep out of the estimate."""
        if image.dtype != np.uint8 or image.ndim not in (2, 3):
            raise InputDataError(
                f"CameraMotionEstimator.step needs an (H, W[, 3]) uint8 image, got "
                f"{image.shape} {image.dtype}"
            )
        gray: U8Array = np.ascontiguousarray(
            cv2.cvtColor(image, cv2.COLOR_RGB2GRAY) if image.ndim == 3 else image, np.uint8
        )
        cur = _Reference(gray, [np.asarray(b, np.float64) for b in boxes], int(stamp_ns))
        ref = self._ref
        first = ref is None
        self.frames += 1
        self.last_tracked = 0
        delta = None
        if ref is not None and ref.gray.shape == gray.shape:
            ref.age += 1
            delta = self._measure(ref, cur, intrinsics)
        if delta is not None:
            if ref is not None and ref.age > 1:
                self.bridged += 1
            self._rate = _power(delta.rotation, 1.0 / max(ref.age if ref else 1, 1))
            self._ref = cur
        else:
            self.missing += int(not first)
            if ref is None or ref.gray.shape != gray.shape or ref.age >= self.config.max_bridge:
                self._ref, self._rate = cur, None  # start again from this image
        return delta

    def _measure(self, ref: _Reference, cur: _Reference, intrinsics: CameraIntrinsics
                 ) -> CameraDelta | None:  # fmt: skip
        c = self.config
        prev, gray = ref.gray, cur.gray
        shape = (gray.shape[0], gray.shape[1])
        m_prev = people_mask(shape, ref.boxes, c.box_margin, c.box_margin_px, c.border_px)
        p0 = cv2.goodFeaturesToTrack(prev, c.max_corners, c.quality_level, c.min_distance,
                                     mask=m_prev, blockSize=c.block_size)  # fmt: skip
        if p0 is None or len(p0) < c.min_inliers:
            return None
        p0 = p0.astype(np.float32)
        K = intrinsics.matrix()
        win = (c.lk_window, c.lk_window)
        crit = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 20, 0.03)
        flags, guess = 0, None
        if c.predict_flow and self._rate is not None:
            # the reference's pixels where the rotation rate (times the gap) puts them now:
            # x_cur ~ K R^T K^-1 x_ref with R = R_{ref <- cur}
            R_pred = _power(self._rate, float(ref.age))
            d = _bearings(p0.reshape(-1, 2).astype(np.float64), K) @ R_pred  # rows R^T b
            z = np.maximum(d[:, 2], 1e-9)
            g = np.column_stack([K[0, 0] * d[:, 0] / z + K[0, 2], K[1, 1] * d[:, 1] / z + K[1, 2]])
            inside = (g[:, 0] >= 0) & (g[:, 0] < shape[1]) & (g[:, 1] >= 0) & (g[:, 1] < shape[0])
            if inside.sum() >= c.min_inliers:
                p0 = p0[inside]
                guess = g[inside].astype(np.float32).reshape(-1, 1, 2)
                flags = cv2.OPTFLOW_USE_INITIAL_FLOW
        p1, st1, _ = cv2.calcOpticalFlowPyrLK(prev, gray, p0, guess, winSize=win,  # type: ignore[call-overload, arg-type]
                                              maxLevel=c.lk_levels, criteria=crit,
                                              flags=flags)  # fmt: skip
        p0r, st2, _ = cv2.calcOpticalFlowPyrLK(gray, prev, p1, None, winSize=win,  # type: ignore[call-overload]
                                               maxLevel=c.lk_levels, criteria=crit)  # fmt: skip
        fb = np.linalg.norm((p0 - p0r).reshape(-1, 2), axis=1)
        ok = (st1.ravel() == 1) & (st2.ravel() == 1) & (fb < c.fb_max_px)
        uv0 = p0.reshape(-1, 2).astype(np.float64)[ok]
        uv1 = p1.reshape(-1, 2).astype(np.float64)[ok]
        m_cur = people_mask(shape, cur.boxes, c.box_margin, c.box_margin_px, c.border_px)
        ui = np.clip(np.round(uv1).astype(int), 0, [shape[1] - 1, shape[0] - 1])
        bg = m_cur[ui[:, 1], ui[:, 0]] > 0
        uv0, uv1 = uv0[bg], uv1[bg]
        self.last_tracked = len(uv0)
        fit = fit_rotation(uv0, uv1, K, c)
        if fit is None:
            return None
        R, mask = fit
        if mask.sum() < c.min_inlier_ratio * len(uv0):
            return None
        rms = float(np.sqrt(np.mean(_reproj_err(R, _bearings(uv1[mask], K), uv0[mask], K) ** 2)))
        centre, share = centre_verdict(uv0, uv1, K, R, c)
        return CameraDelta(R, ref.stamp_ns, int(mask.sum()), rms, centre, share)

    def step_frame(self, image: npt.NDArray[np.uint8], frame: FrameObservations
                   ) -> CameraDelta | None:  # fmt: skip
        """:meth:`step` with a stage I frame's stamp, intrinsics and every listed person's box
        (visible or predicted)."""
        return self.step(image, frame.stamp_ns, frame.intrinsics, [p.bbox for p in frame.people])


class WithCameraMotion:
    """An image stage (e.g. glamr_core.perception.stage1.Stage1) whose frames also carry the
    camera rotation from the background (``FrameObservations.camera_delta``), as the
    tracker_hmr node publishes it; its frames fed to glamr_core.stages.StreamingChain run
    stages I-IV in process with E_vo."""

    def __init__(self, inner: object, config: CameraMotionConfig | None = None) -> None:
        self.inner = inner
        self.estimator = CameraMotionEstimator(config)

    def step(self, image: npt.NDArray[np.uint8], stamp_ns: int, frame_index: int,
             intrinsics: CameraIntrinsics | None = None) -> FrameObservations:  # fmt: skip
        frame: FrameObservations = self.inner.step(  # type: ignore[attr-defined]
            image, stamp_ns, frame_index, intrinsics
        )
        frame.camera_delta = self.estimator.step_frame(image, frame)
        return frame
