"""Simulated stage I (tracking + HMR) errors for the synthetic benchmark.

The noise model, with the defaults of :class:`NoiseConfig` (docs/synthetic_benchmark.md lists
the measured statistics):

- **2D keypoints**: the projected ground-truth keypoints plus isotropic Gaussian pixel noise of
  ``kp_sigma_frac`` x the person's bounding-box height (2 %: about 4 px on a 200 px person, the
  level of HRNet/ViTPose on clean crops); with probability ``kp_outlier_prob`` a keypoint is an
  outlier displaced uniformly by up to ``kp_outlier_frac`` x the box height. Confidence
  ``clip(0.95 - 4 * err / box_height + N(0, 0.05), 0.05, 1)`` (lower for larger errors, so a
  confidence-weighted reprojection term is informative); keypoints outside the image or behind
  the camera get confidence 0.
- **Body pose** (23 local joint rotations): each joint rotation is multiplied by a random
  rotation whose axis-angle is Gaussian, ``pose_sigma_deg`` per component, made of a slowly
  varying part (AR(1), correlation ``pose_rho`` per frame, as HMR's per-person bias) and a
  white part (``pose_white_frac`` of the variance, per-frame jitter). Calibrated so that
  PA-MPJPE of the camera-frame joints is about 50 mm (real HMR on 3DPW/H36M).
- **Root orientation** (camera frame): Gaussian axis-angle noise ``root_sigma_deg``; in
  addition an orientation *flip* (the front/back confusion of HMR: a rotation by pi about the
  body's up axis) starts with rate ``flip_rate_hz`` and lasts ``flip_frames`` frames.
- **Root position** (camera frame): depth is scaled by ``1 + e`` with ``e`` an AR(1) process
  (std ``depth_sigma_rel``, correlation ``depth_rho``) plus white noise ``depth_white_rel``:
  the point slides along its viewing ray, so its projection stays put; then lateral Gaussian
  noise of ``lateral_sigma_m`` in the camera's x and y. Depth noise is therefore about 10-20x
  the lateral noise, as with real monocular HMR.
- **Betas**: the person's true betas plus a per-person offset (std ``betas_bias_sigma``) and
  per-frame white noise (std ``betas_sigma``).
- **The real detector's front / back confusion** (not in :class:`NoiseConfig`; added by
  ``glamr_core.bench.pipeline.with_stage1_flips`` for robustness checks):
  :func:`reflect_in_depth` is the other reading of a person that projects where they do, as
  the single-frame keypoint model reads someone seen from behind as facing the camera: 2D
  sides swapped, the body reflected in depth about its pelvis and relabelled. The flips above
  turn the root alone and leave the 2D keypoints right.
- **Dropped detections**: a visible person is missed on a frame with probability
  ``drop_prob``, and missed bursts (mean length ``drop_burst_frames``) start with probability
  ``drop_burst_prob`` per frame.

All draws come from the generator passed in, in a fixed order: same seed, same noise.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass, fields, replace
from typing import Any

import numpy as np
import numpy.typing as npt

from glamr_core import geometry as geo
from glamr_core.errors import ConfigError
from glamr_core.keypoints import keypoint_names
from glamr_core.types import SMPL_JOINT_NAMES, KeypointFormat, PersonObservation

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]

#: Forward kinematics: (body_pose (N, 23, 3), root_rotmat (N, 3, 3), root_position (N, 3),
#: betas (N, B)) -> joints (N, 24, 3), root_position being the pelvis joint.
JointsFn = Callable[[FloatArray, FloatArray, FloatArray, FloatArray], FloatArray]


@dataclass(frozen=True)
class NoiseConfig:
    """Stage I noise levels (see the module docstring)."""

    kp_sigma_frac: float = 0.02
    """2D keypoint noise std as a fraction of the bounding-box height."""
    kp_min_sigma_px: float = 1.0
    """Lower bound of the 2D keypoint noise std, pixels."""
    kp_outlier_prob: float = 0.02
    """Probability that a keypoint is an outlier."""
    kp_outlier_frac: float = 0.25
    """Largest outlier displacement as a fraction of the box height."""
    pose_sigma_deg: float = 4.5
    """Std of the body-pose noise per axis-angle component, degrees."""
    pose_rho: float = 0.9
    """Per-frame correlation of the slowly varying part of the body-pose noise."""
    pose_white_frac: float = 0.5
    """Fraction of the body-pose noise variance that is white (per frame)."""
    root_sigma_deg: float = 5.0
    """Std of the root-orientation noise per axis-angle component, degrees."""
    flip_rate_hz: float = 0.05
    """Rate at which front/back orientation flips start, per second of visible track."""
    flip_frames: int = 8
    """Length of a flip, frames."""
    depth_sigma_rel: float = 0.10
    """Std of the slowly varying relative depth error."""
    depth_rho: float = 0.98
    """Per-frame correlation of the relative depth error."""
    depth_white_rel: float = 0.02
    """Std of the white relative depth error."""
    lateral_sigma_m: float = 0.015
    """Std of the lateral (camera x, y) root-position error, metres."""
    betas_sigma: float = 0.2
    """Std of the per-frame betas noise."""
    betas_bias_sigma: float = 0.3
    """Std of the per-person betas offset."""
    drop_prob: float = 0.02
    """Probability that a visible person is not detected on a frame."""
    drop_burst_prob: float = 0.003
    """Probability per frame that a burst of missed detections starts."""
    drop_burst_frames: float = 12.0
    """Mean length of a burst of missed detections, frames."""

    def __post_init__(self) -> None:
        for f in fields(self):
            if float(getattr(self, f.name)) < 0:
                raise ConfigError(f"noise.{f.name} must be >= 0, got {getattr(self, f.name)}")
        for name in ("pose_rho", "depth_rho", "pose_white_frac", "kp_outlier_prob", "drop_prob"):
            if float(getattr(self, name)) > 1:
                raise ConfigError(f"noise.{name} must be <= 1")

    @staticmethod
    def from_dict(d: dict[str, Any]) -> NoiseConfig:
        """Build from a mapping; unknown keys raise ConfigError naming the valid ones."""
        names = {f.name for f in fields(NoiseConfig)}
        unknown = sorted(set(d) - names)
        if unknown:
            raise ConfigError(f"unknown noise keys {unknown}; valid keys: {sorted(names)}")
        return NoiseConfig(**d)

    def to_dict(self) -> dict[str, Any]:
        """Plain mapping."""
        return asdict(self)

    @staticmethod
    def clean() -> NoiseConfig:
        """No noise and no drops (ground truth passed through), for tests and upper bounds."""
        zero = {f.name: 0.0 for f in fields(NoiseConfig)}
        zero["flip_frames"] = 0
        return NoiseConfig(**zero)  # type: ignore[arg-type]


def ar1(rng: np.random.Generator, shape: tuple[int, ...], rho: float, std: float) -> FloatArray:
    """AR(1) process along axis 0 with stationary std ``std``: (T, ...) of ``shape``."""
    out = np.empty(shape)
    if shape[0] == 0:
        return out
    innov = rng.normal(size=shape) * std * np.sqrt(max(1.0 - rho * rho, 0.0))
    out[0] = rng.normal(size=shape[1:]) * std
    for t in range(1, shape[0]):
        out[t] = rho * out[t - 1] + innov[t]
    return out


def rotation_noise(
    rng: np.random.Generator, T: int, n: int, sigma_deg: float, rho: float, white_frac: float
) -> FloatArray:
    """Axis-angle noise (T, n, 3): a correlated AR(1) part plus a white part, total std
    ``sigma_deg`` per component."""
    s = np.radians(sigma_deg)
    slow = ar1(rng, (T, n, 3), rho, s * np.sqrt(1.0 - white_frac))
    white = rng.normal(size=(T, n, 3)) * s * np.sqrt(white_frac)
    return np.asarray(slow + white)


def dropped_mask(rng: np.random.Generator, T: int, cfg: NoiseConfig) -> BoolArray:
    """(T,) True on frames whose detection is dropped (independent drops and bursts)."""
    drop = rng.random(T) < cfg.drop_prob
    starts = np.flatnonzero(rng.random(T) < cfg.drop_burst_prob)
    lengths = rng.geometric(1.0 / max(cfg.drop_burst_frames, 1.0), size=len(starts))
    for s, n in zip(starts, lengths, strict=True):
        drop[s : s + n] = True
    return drop


def flip_mask(rng: np.random.Generator, T: int, fps: float, cfg: NoiseConfig) -> BoolArray:
    """(T,) True on frames with a front/back orientation flip."""
    flip = np.zeros(T, dtype=bool)
    starts = np.flatnonzero(rng.random(T) < cfg.flip_rate_hz / fps)
    for s in starts:
        flip[s : s + cfg.flip_frames] = True
    return flip


@dataclass
class NoisyHmr:
    """Simulated camera-frame HMR output for one person over T frames."""

    body_pose: FloatArray
    """(T, 23, 3) axis-angle."""
    root_orient: FloatArray
    """(T, 3) axis-angle, camera frame."""
    root_position: FloatArray
    """(T, 3) pelvis, camera frame, metres."""
    betas: FloatArray
    """(T, B)."""
    joints: FloatArray
    """(T, 24, 3) camera frame."""
    flipped: BoolArray
    """(T,) frames with an orientation flip."""


def noisy_hmr(
    rng: np.random.Generator,
    body_pose: FloatArray,
    root_rotmat_cam: FloatArray,
    root_position_cam: FloatArray,
    betas: FloatArray,
    fps: float,
    cfg: NoiseConfig,
    joints_fn: JointsFn,
) -> NoisyHmr:
    """Camera-frame SMPL estimates with HMR-like errors.

    Args:
        rng: generator (consumed in a fixed order).
        body_pose: (T, 23, 3) true local joint rotations.
        root_rotmat_cam: (T, 3, 3) true root rotation in the camera frame.
        root_position_cam: (T, 3) true pelvis position in the camera frame.
        betas: (B,) true shape.
        fps: frame rate.
        cfg: noise levels.
        joints_fn: forward kinematics for the noisy joints.
    """
    T = body_pose.shape[0]
    nb = len(betas)
    pose_noise = rotation_noise(rng, T, 23, cfg.pose_sigma_deg, cfg.pose_rho, cfg.pose_white_frac)
    R_body = geo.axis_angle_to_matrix(body_pose) @ geo.axis_angle_to_matrix(pose_noise)
    noisy_pose = geo.matrix_to_axis_angle(R_body)
    root_noise = rng.normal(size=(T, 3)) * np.radians(cfg.root_sigma_deg)
    R_root = geo.axis_angle_to_matrix(root_noise) @ root_rotmat_cam
    flipped = flip_mask(rng, T, fps, cfg)
    if flipped.any():
        # pi about the body's own up axis (SMPL y): right-multiply in the body frame.
        flip = geo.axis_angle_to_matrix(np.array([0.0, np.pi, 0.0]))
        R_root[flipped] = R_root[flipped] @ flip
    depth_err = ar1(rng, (T,), cfg.depth_rho, cfg.depth_sigma_rel)
    depth_err = depth_err + rng.normal(size=T) * cfg.depth_white_rel
    scale = np.clip(1.0 + depth_err, 0.3, 3.0)
    pos = root_position_cam * scale[:, None]
    pos[:, :2] += rng.normal(size=(T, 2)) * cfg.lateral_sigma_m
    bias = rng.normal(size=nb) * cfg.betas_bias_sigma
    noisy_betas = betas[None] + bias[None] + rng.normal(size=(T, nb)) * cfg.betas_sigma
    joints = joints_fn(noisy_pose, R_root, pos, noisy_betas)
    return NoisyHmr(noisy_pose, geo.matrix_to_axis_angle(R_root), pos, noisy_betas, joints, flipped)


def noisy_keypoints(
    rng: np.random.Generator,
    uv: FloatArray,
    depth: FloatArray,
    box_height: FloatArray,
    width: int,
    height: int,
    cfg: NoiseConfig,
) -> FloatArray:
    """Detected 2D keypoints with confidences.

    Args:
        rng: generator.
        uv: (T, K, 2) true projected keypoints, pixels.
        depth: (T, K) their camera-frame depths (keypoints with depth <= 0 get confidence 0).
        box_height: (T,) bounding-box heights, pixels.
        width, height: image size.
        cfg: noise levels.

    Returns:
        (T, K, 3): u, v, confidence.
    """
    T, K, _ = uv.shape
    sigma = np.maximum(cfg.kp_sigma_frac * box_height, cfg.kp_min_sigma_px)  # (T,)
    err = rng.normal(size=(T, K, 2)) * sigma[:, None, None]
    outlier = rng.random((T, K)) < cfg.kp_outlier_prob
    out_mag = (
        rng.uniform(-1.0, 1.0, size=(T, K, 2)) * (cfg.kp_outlier_frac * box_height)[:, None, None]
    )
    err = np.where(outlier[..., None], out_mag, err)
    det = uv + err
    enorm = np.linalg.norm(err, axis=-1) / np.maximum(box_height, 1.0)[:, None]
    conf = np.clip(0.95 - 4.0 * enorm + rng.normal(size=(T, K)) * 0.05, 0.05, 1.0)
    inside = (
        (depth > 0) & (uv[..., 0] >= 0) & (uv[..., 0] <= width - 1)
        & (uv[..., 1] >= 0) & (uv[..., 1] <= height - 1)
    )  # fmt: skip
    conf = np.where(inside, conf, 0.0)
    return np.concatenate([det, conf[..., None]], axis=-1)


def _other_side(name: str) -> str:
    return name.replace("left", "@").replace("right", "left").replace("@", "right")


def side_swap(names: tuple[str, ...]) -> list[int]:
    """index -> the index of the same point on the other side (left <-> right; others kept)."""
    return [names.index(_other_side(n)) for n in names]


_S_DEPTH = np.diag([1.0, 1.0, -1.0])  # reflection in depth (camera frame)
_M_BODY = np.diag([-1.0, 1.0, 1.0])  # the SMPL body-frame mirror (x: the body's left-right axis)
_JOINT_SWAP = side_swap(SMPL_JOINT_NAMES)
_BODY_SWAP = [j - 1 for j in _JOINT_SWAP[1:]]  # over the 23 body joints
_POSE_SIGN = np.array([1.0, -1.0, -1.0])  # a mirrored local rotation: (x, y, z) -> (x, -y, -z)


def forward_axis(p: PersonObservation) -> FloatArray:
    """(3,) the body's forward axis (SMPL z) in the camera frame."""
    R = np.asarray(geo.axis_angle_to_matrix(np.asarray(p.root_orient, np.float64)))
    return np.asarray(R[:, 2], np.float64)


def reflect_in_depth(p: PersonObservation) -> PersonObservation:
    """The other reading of a visible person, the one a single-frame keypoint model gives for
    someone seen from behind (or the reverse): the camera-frame body reflected in depth about
    its pelvis (z -> -z) with its sides relabelled, a proper body that projects where ``p``'s
    does up to perspective: root ``S R M_b`` (S = diag(1, 1, -1), M_b the body-frame mirror),
    body pose mirrored (sides swapped, (x, y, z) -> (x, -y, -z)), joints reflected, the 2D
    keypoints' sides swapped. Applied twice it gives ``p`` back."""
    R = np.asarray(geo.axis_angle_to_matrix(np.asarray(p.root_orient, np.float64)))
    r = np.asarray(p.root_position, np.float64)
    J = np.asarray(p.joints_3d, np.float64)
    kp_swap = side_swap(keypoint_names(KeypointFormat(p.keypoint_format)))
    return replace(
        p,
        root_orient=np.asarray(geo.matrix_to_axis_angle(_S_DEPTH @ R @ _M_BODY), np.float64),
        body_pose=np.asarray(p.body_pose, np.float64)[_BODY_SWAP] * _POSE_SIGN,
        joints_3d=r + (J[_JOINT_SWAP] - r) @ _S_DEPTH,
        keypoints_2d=np.asarray(p.keypoints_2d, np.float64)[kp_swap],
    )
