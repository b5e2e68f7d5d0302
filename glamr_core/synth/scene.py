"""Scenes of the synthetic benchmark: people playing mocap motions in a world, seen by a camera.

A :class:`SequenceSpec` (what to generate) plus a pool of :class:`MotionClip` (held-out motions)
and a body model give a :class:`SynthSequence` (the in-memory form: ground truth and simulated
stage I observations, as glamr_core.types dataclasses). Steps, each drawing from its own
generator seeded from the spec's seed, so that changing one part leaves the others unchanged:

1. **People**: each person plays clips from the pool back to back until the sequence is long
   enough. A clip is placed so that it starts where the previous one ended (root xy continuous,
   the previous step carried over) and keeps the heading; if it would then end further than
   ``area_radius`` from the scene centre, it is steered back towards a random goal in the
   inner area (people stay around the scene): ``steering="rotate"`` (suite v1) turns the clip
   about its start so that its displacement points at the goal, a heading change the body
   pose does not show; ``steering="choose"`` (suite v2) plays instead a pool clip, placed
   without any turn, that ends near the goal, so every turn is one the mocap performed.
   The first frames of a clip cross-fade from the previous clip's last pose (spherical
   linear interpolation of every joint and the root) over ``blend_frames`` or longer, so
   that a steering turn is no faster than ``turn_rate_deg_s``. Each person gets a start
   position in the area, a start heading, and betas drawn from N(0, ``betas_sigma``).
2. **Camera**: a :class:`~glamr_core.synth.camera.CameraPathConfig` path around the scene
   centre (handheld paths follow the people's centroid).
3. **Projection and visibility**: the 24 joints are projected with the pinhole intrinsics; the
   bounding box is the keypoints' box widened by ``box_pad`` (plus ``head_pad`` upwards). A
   person is *visible* on a frame when all of: the pelvis is at least ``near_m`` in front of the
   camera; at least ``min_inside_frac`` of the box lies inside the image (leaving the view);
   the part of the box inside the image has at least ``min_box_area_px`` square pixels (too
   small / too far); no occluder interval covers the frame (occluders: per person, intervals
   starting with rate ``occluder_rate_hz``, lasting ``occluder_min_s``-``occluder_max_s``);
   no nearer person's box covers more than ``mutual_occlusion_frac`` of its box.
4. **Stage I**: visible people may still be missed (dropped detections); detected ones get noisy
   2D keypoints and noisy camera-frame SMPL (glamr_core.synth.noise).

Observations are emitted for every person on every frame from the first frame the person is
detected on (a tracker only knows a track once it has seen it): ``visible=False`` when not
detected. Ground truth covers every person on every frame.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field, fields
from typing import Any, Protocol

import numpy as np
import numpy.typing as npt

from glamr_core import geometry as geo
from glamr_core.errors import ConfigError, InputDataError
from glamr_core.keypoints import smpl_to_keypoints
from glamr_core.synth.camera import CameraPathConfig, make_camera_path
from glamr_core.synth.noise import JointsFn, NoiseConfig, dropped_mask, noisy_hmr, noisy_keypoints
from glamr_core.types import (
    INTERNAL_FPS,
    NUM_BETAS,
    CameraIntrinsics,
    FrameObservations,
    FrameWorldPoses,
    HumanPose,
    KeypointFormat,
    PersonObservation,
)

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]
IntArray = npt.NDArray[np.int64]

STAMP_BASE_NS = 1_700_000_000 * 1_000_000_000
"""Stamp of frame 0 (a fixed date, so that sequences and their bags are identical for a seed)."""

#: Keypoints of a body from its 24 joints: (N, 24, 3) -> (N, K, 3), same frame.
KeypointsFn = Callable[[FloatArray], FloatArray]


class MotionClip(Protocol):
    """One mocap motion in the world frame (z up, metres) at the sequence's frame rate:
    what :class:`glamr_core.corpus.MotionClip` provides."""

    @property
    def name(self) -> str:
        """Where it came from (e.g. the BVH file's stem)."""

    @property
    def body_pose(self) -> npt.NDArray[Any]:
        """(T, 23, 3) local joint rotations, axis-angle."""

    @property
    def root_orient(self) -> npt.NDArray[Any]:
        """(T, 3) root rotation, axis-angle, world."""

    @property
    def root_position(self) -> npt.NDArray[Any]:
        """(T, 3) pelvis position, world, metres (ground at z = 0)."""


def check_clip(clip: MotionClip) -> None:
    """Raise InputDataError unless ``clip`` has consistent shapes and T >= 2."""
    T = clip.body_pose.shape[0]
    if (
        clip.body_pose.shape != (T, 23, 3)
        or clip.root_orient.shape != (T, 3)
        or clip.root_position.shape != (T, 3)
        or T < 2
    ):
        raise InputDataError(
            f"motion clip {clip.name!r}: need body_pose (T, 23, 3), root_orient (T, 3), "
            f"root_position (T, 3) with T >= 2; got {clip.body_pose.shape}, "
            f"{clip.root_orient.shape}, {clip.root_position.shape}"
        )


STEERING_MODES = ("rotate", "choose")
"""Values of :attr:`SceneConfig.steering`."""


@dataclass(frozen=True)
class SceneConfig:
    """Where people are and how they become invisible (see the module docstring)."""

    area_radius: float = 3.0
    """People start within this radius of the scene centre and turn back beyond it, metres."""
    blend_frames: int = 10
    """Shortest cross-fade between consecutive clips, frames."""
    turn_rate_deg_s: float = 180.0
    """Steering turns are spread over the cross-fade at this rate at most, degrees / s."""
    steering: str = "rotate"
    """How a person who would leave the area is brought back: ``"rotate"`` (suite v1) turns
    the drawn clip about its start towards a goal, a turn the body pose does not show;
    ``"choose"`` (suite v2) keeps every clip's own trajectory and instead plays, of all clips
    in the pool placed where the person stands and as they face, one of the
    ``steer_candidates`` whose end lies nearest the goal (turns then come from the mocap
    itself: walk-turn clips, sidesteps, standing still)."""
    steer_candidates: int = 5
    """``"choose"`` steering draws uniformly among this many best clips (variety)."""
    min_separation: float = 1.0
    """Minimum distance between people's start positions, metres."""
    betas_sigma: float = 1.0
    """Std of the people's true betas."""
    box_pad: float = 0.1
    """Bounding box: keypoint box widened by this fraction of its size on each side."""
    head_pad: float = 0.12
    """Extra box height above the top keypoint, as a fraction of the box height."""
    near_m: float = 0.5
    """Minimum pelvis depth in front of the camera, metres."""
    min_inside_frac: float = 0.5
    """Minimum fraction of the box inside the image."""
    min_box_area_px: float = 4000.0
    """Minimum box area inside the image, square pixels (about a 100 x 40 px person, the
    smallest the project's CPU detectors find)."""
    occluder_rate_hz: float = 0.05
    """Rate at which occluder intervals start per person, per second."""
    occluder_min_s: float = 0.7
    """Shortest occluder interval, seconds."""
    occluder_max_s: float = 3.0
    """Longest occluder interval, seconds."""
    mutual_occlusion_frac: float = 0.7
    """A person is hidden when a nearer person's box covers this fraction of its box."""

    @staticmethod
    def from_dict(d: dict[str, Any]) -> SceneConfig:
        """Build from a mapping; unknown keys raise ConfigError naming the valid ones."""
        names = {f.name for f in fields(SceneConfig)}
        unknown = sorted(set(d) - names)
        if unknown:
            raise ConfigError(f"unknown scene keys {unknown}; valid keys: {sorted(names)}")
        return SceneConfig(**d)

    def __post_init__(self) -> None:
        if self.steering not in STEERING_MODES:
            raise ConfigError(
                f"scene steering must be one of {STEERING_MODES}, got {self.steering!r}"
            )
        if self.steer_candidates < 1:
            raise ConfigError(f"steer_candidates must be >= 1, got {self.steer_candidates}")

    def to_dict(self) -> dict[str, Any]:
        """Plain mapping."""
        return asdict(self)


@dataclass(frozen=True)
class SequenceSpec:
    """Everything that defines one synthetic sequence (with the clip pool and body model)."""

    name: str
    """Sequence name (also the bag folder name)."""
    seed: int
    """Master seed; every random draw of the sequence derives from it."""
    duration_s: float
    """Length, seconds."""
    num_people: int
    """1-4 people (more works, the suite uses 1-4)."""
    camera: CameraPathConfig = field(default_factory=CameraPathConfig)
    """Camera path."""
    scene: SceneConfig = field(default_factory=SceneConfig)
    """Placement and visibility rules."""
    noise: NoiseConfig = field(default_factory=NoiseConfig)
    """Stage I noise."""
    clips: tuple[str, ...] = ()
    """Clip names to use (in this order, cycled per person); empty = draw from the pool."""
    fps: float = INTERNAL_FPS
    """Frame rate."""
    width: int = 1280
    """Image width, pixels."""
    height: int = 720
    """Image height, pixels."""
    hfov_deg: float = 60.0
    """Horizontal field of view, degrees (fx = fy = W / (2 tan(hfov / 2)), centred)."""
    keypoint_format: KeypointFormat = KeypointFormat.COCO17
    """2D keypoint set the simulated detector outputs (from the joints with
    glamr_core.keypoints.smpl_to_keypoints; skin points by its joint-only approximation)."""
    locomotion_frac: float = 0.7
    """Probability that a randomly drawn clip is a locomotion clip (when the pool says which
    clips are locomotion); 1 = walking / running only, 0 = gestures only."""

    def __post_init__(self) -> None:
        if self.duration_s <= 0 or self.num_people < 1:
            raise ConfigError(f"sequence {self.name!r}: duration_s must be > 0 and num_people >= 1")
        if not 0.0 <= self.locomotion_frac <= 1.0:
            raise ConfigError(f"locomotion_frac must be in [0, 1], got {self.locomotion_frac}")
        if not 1.0 <= self.hfov_deg <= 170.0:
            raise ConfigError(f"hfov_deg must be in [1, 170], got {self.hfov_deg}")

    @property
    def num_frames(self) -> int:
        """T = round(duration_s * fps)."""
        return round(self.duration_s * self.fps)

    def intrinsics(self) -> CameraIntrinsics:
        """The pinhole intrinsics of the sequence."""
        f = self.width / (2.0 * np.tan(np.radians(self.hfov_deg) / 2.0))
        return CameraIntrinsics(
            f, f, (self.width - 1) / 2.0, (self.height - 1) / 2.0, self.width, self.height
        )

    def to_dict(self) -> dict[str, Any]:
        """Plain mapping (JSON / YAML)."""
        d = asdict(self)
        d["keypoint_format"] = self.keypoint_format.name
        d["clips"] = list(self.clips)
        return d

    @staticmethod
    def from_dict(d: dict[str, Any]) -> SequenceSpec:
        """Inverse of :meth:`to_dict`; unknown keys raise ConfigError."""
        names = {f.name for f in fields(SequenceSpec)}
        unknown = sorted(set(d) - names)
        if unknown:
            raise ConfigError(f"unknown sequence keys {unknown}; valid keys: {sorted(names)}")
        d = dict(d)
        if "camera" in d:
            d["camera"] = CameraPathConfig.from_dict(dict(d["camera"]))
        if "scene" in d:
            d["scene"] = SceneConfig.from_dict(dict(d["scene"]))
        if "noise" in d:
            d["noise"] = NoiseConfig.from_dict(dict(d["noise"]))
        if "keypoint_format" in d and isinstance(d["keypoint_format"], str):
            try:
                d["keypoint_format"] = KeypointFormat[d["keypoint_format"]]
            except KeyError as err:
                raise ConfigError(
                    f"keypoint_format {d['keypoint_format']!r} unknown; use one of "
                    f"{[k.name for k in KeypointFormat]}"
                ) from err
        if "clips" in d:
            d["clips"] = tuple(d["clips"])
        return SequenceSpec(**d)


@dataclass
class PersonGroundTruth:
    """One person's true motion and what stage I made of it."""

    track_id: str
    """Stable id (``p0``, ``p1``, ...)."""
    clips: list[str]
    """Names of the clips played, in order."""
    betas: FloatArray
    """(NUM_BETAS,) true shape."""
    body_pose: FloatArray
    """(T, 23, 3) world-independent local joint rotations."""
    root_orient: FloatArray
    """(T, 3) root rotation, world, axis-angle."""
    root_position: FloatArray
    """(T, 3) pelvis, world."""
    joints: FloatArray
    """(T, 24, 3) joints, world."""
    visible: BoolArray
    """(T,) truly visible (in view, large enough, not occluded)."""
    detected: BoolArray
    """(T,) visible and not dropped: what stage I reports as visible."""
    in_view: BoolArray
    """(T,) in front of the camera and mostly inside the image."""
    occluded: BoolArray
    """(T,) hidden by an occluder interval or a nearer person."""
    flipped: BoolArray
    """(T,) frames whose simulated HMR orientation is flipped."""


@dataclass
class SynthSequence:
    """A generated sequence: ground truth plus simulated stage I output (in-memory form)."""

    spec: SequenceSpec
    """What it was generated from."""
    suite_version: str
    """Version string of the generator that made it."""
    intrinsics: CameraIntrinsics
    """Camera intrinsics (constant)."""
    stamps_ns: IntArray
    """(T,) frame stamps, ns (frame i at STAMP_BASE_NS + i / fps seconds)."""
    T_world_cam: FloatArray
    """(T, 4, 4) true camera poses."""
    people: list[PersonGroundTruth]
    """Ground truth per person."""
    observations: list[FrameObservations]
    """Simulated stage I output, one entry per frame."""

    @property
    def num_frames(self) -> int:
        """T."""
        return len(self.stamps_ns)

    def ground_truth_frames(self) -> list[FrameWorldPoses]:
        """Ground truth per frame in the stage IV output type (every person, world frame;
        ``observed`` = detected by stage I)."""
        out = []
        for t in range(self.num_frames):
            humans = [
                HumanPose(
                    track_id=p.track_id,
                    observed=bool(p.detected[t]),
                    confidence=1.0,
                    body_pose=p.body_pose[t],
                    root_orient=p.root_orient[t],
                    root_position=p.root_position[t],
                    betas=p.betas,
                    joints=p.joints[t],
                )
                for p in self.people
            ]
            out.append(
                FrameWorldPoses(int(self.stamps_ns[t]), t, True, self.T_world_cam[t], humans)
            )
        return out


# --------------------------------------------------------------------------------------------
# Motion: stitching clips into long per-person motions


def _slerp(q0: FloatArray, q1: FloatArray, w: float) -> FloatArray:
    """Spherical linear interpolation of unit quaternions (..., 4), shortest path."""
    dot = np.sum(q0 * q1, axis=-1, keepdims=True)
    q1 = np.where(dot < 0, -q1, q1)
    dot = np.clip(np.abs(dot), 0.0, 1.0)
    theta = np.arccos(dot)
    sin = np.sin(theta)
    small = sin < 1e-6
    safe = np.where(small, 1.0, sin)
    a = np.where(small, 1.0 - w, np.sin((1.0 - w) * theta) / safe)
    b = np.where(small, w, np.sin(w * theta) / safe)
    q = a * q0 + b * q1
    return np.asarray(q / np.linalg.norm(q, axis=-1, keepdims=True))


def place_clip(
    clip: MotionClip, start_xy: FloatArray, start_heading: float
) -> tuple[FloatArray, FloatArray]:
    """Turn and move a clip so that its first frame has root xy ``start_xy`` and heading
    ``start_heading``.

    Returns:
        root_rotmat (T, 3, 3), root_position (T, 3) in the world.
    """
    check_clip(clip)
    R = geo.axis_angle_to_matrix(np.asarray(clip.root_orient, dtype=np.float64))
    h0 = float(geo.heading(R[0]))
    Rz = geo.rotation_z(np.array(start_heading - h0))
    pos = np.asarray(clip.root_position, dtype=np.float64).copy()
    xy0 = pos[0].copy()
    xy0[2] = 0.0
    pos = (pos - xy0) @ Rz.T
    pos[:, :2] += start_xy
    return np.asarray(Rz @ R), np.asarray(pos)


def _goal(centre: FloatArray, cfg: SceneConfig, rng: np.random.Generator) -> FloatArray:
    """A random point of the inner area (0.7 x ``area_radius``), uniform over the disc."""
    r = 0.7 * cfg.area_radius * np.sqrt(rng.random())
    a = rng.uniform(-np.pi, np.pi)
    return np.asarray(centre + r * np.array([np.cos(a), np.sin(a)]))


def _moves(clip: MotionClip) -> bool:
    """Whether the clip's root ends more than 0.5 m from where it starts (locomotion)."""
    p = np.asarray(clip.root_position)
    return bool(np.linalg.norm(p[-1, :2] - p[0, :2]) > 0.5)


def _choose_clip(
    clips: Sequence[MotionClip],
    drawn: MotionClip,
    start_xy: FloatArray,
    heading: float,
    centre: FloatArray,
    cfg: SceneConfig,
    rng: np.random.Generator,
) -> tuple[MotionClip, FloatArray, FloatArray]:
    """``"choose"`` steering: of the pool's clips of the drawn clip's kind (moving or in
    place, :func:`_moves`, so the sequence's share of locomotion stays as drawn), placed at
    ``start_xy`` facing ``heading`` (no added turn), one of the ``cfg.steer_candidates``
    whose last root xy is nearest a random goal.

    Returns:
        the clip, its placed root rotations (T, 3, 3) and root positions (T, 3).
    """
    goal = _goal(centre, cfg, rng)
    kind = _moves(drawn)
    pool = [c for c in clips if _moves(c) == kind]
    placed = [place_clip(c, start_xy, heading) for c in pool]
    dist = np.array([np.linalg.norm(pos[-1, :2] - goal) for _R, pos in placed])
    best = np.argsort(dist, kind="stable")[: cfg.steer_candidates]
    i = int(best[rng.integers(len(best))])
    return pool[i], placed[i][0], placed[i][1]


def stitch_motion(
    clips: Sequence[MotionClip],
    num_frames: int,
    next_index: Callable[[int], int],
    start_xy: FloatArray,
    start_heading: float,
    centre: FloatArray,
    cfg: SceneConfig,
    rng: np.random.Generator,
    fps: float,
) -> tuple[FloatArray, FloatArray, FloatArray, list[str]]:
    """Play clips back to back (see the module docstring, step 1).

    Args:
        clips: the pool.
        num_frames: T to produce.
        next_index: k -> index into ``clips`` of the k-th clip to play.
        start_xy: (2,) where the person starts.
        start_heading: radians.
        centre: (2,) scene centre.
        cfg: scene rules.
        rng: generator for the steering goals.
        fps: frame rate (turn-rate limit of the cross-fade).

    Returns:
        body_pose (T, 23, 3), root_orient (T, 3), root_position (T, 3), clip names played.
    """
    if not clips:
        raise InputDataError("no motion clips to play; give BVH files or a corpus test split")
    poses: list[FloatArray] = []
    rots: list[FloatArray] = []
    positions: list[FloatArray] = []
    names: list[str] = []
    have = 0
    xy = np.asarray(start_xy, dtype=np.float64)
    heading = float(start_heading)
    step = np.zeros(2)
    k = 0
    while have < num_frames:
        clip = clips[next_index(k)]
        k += 1
        R, pos = place_clip(clip, xy + step, heading)
        turn = 0.0
        leaving = bool(np.linalg.norm(pos[-1, :2] - centre) > cfg.area_radius)
        if leaving and cfg.steering == "choose":
            clip, R, pos = _choose_clip(clips, clip, xy + step, heading, centre, cfg, rng)
        elif leaving:
            # Steer: turn the clip about its start so that it heads for a random point of the
            # inner area (for in-place clips this changes little, which is fine).
            disp = pos[-1, :2] - pos[0, :2]
            goal = _goal(centre, cfg, rng) - pos[0, :2]
            if np.linalg.norm(disp) > 0.3:
                turn = float(geo.wrap_angle(np.array(
                    np.arctan2(goal[1], goal[0]) - np.arctan2(disp[1], disp[0]))))  # fmt: skip
            R, pos = place_clip(clip, xy + step, heading + turn)
        pose = np.asarray(clip.body_pose, dtype=np.float64).copy()
        if poses and cfg.blend_frames > 0:
            rate = np.radians(max(cfg.turn_rate_deg_s, 1e-3)) / fps
            nb = min(max(cfg.blend_frames, int(np.ceil(abs(turn) / rate))), len(pose))
            q_prev_pose = geo.axis_angle_to_quaternion(poses[-1][-1])
            q_prev_root = geo.matrix_to_quaternion(rots[-1][-1])
            q_pose = geo.axis_angle_to_quaternion(pose[:nb])
            q_root = geo.matrix_to_quaternion(R[:nb])
            for i in range(nb):
                w = (i + 1) / (nb + 1)
                pose[i] = geo.quaternion_to_axis_angle(_slerp(q_prev_pose, q_pose[i], w))
                R[i] = geo.quaternion_to_matrix(_slerp(q_prev_root, q_root[i], w))
        poses.append(pose)
        rots.append(R)
        positions.append(pos)
        names.append(clip.name)
        have += len(pose)
        xy = pos[-1, :2].copy()
        step = pos[-1, :2] - pos[-2, :2]
        heading = float(geo.heading(R[-1]))
    body = np.concatenate(poses)[:num_frames]
    root_R = np.concatenate(rots)[:num_frames]
    root_p = np.concatenate(positions)[:num_frames]
    return body, np.asarray(geo.matrix_to_axis_angle(root_R)), root_p, names


# --------------------------------------------------------------------------------------------
# Visibility


def boxes_from_keypoints(uv: FloatArray, cfg: SceneConfig) -> FloatArray:
    """Bounding boxes (..., 4) xmin, ymin, xmax, ymax from projected keypoints (..., K, 2)."""
    lo = uv.min(axis=-2)
    hi = uv.max(axis=-2)
    size = hi - lo
    lo = lo - cfg.box_pad * size
    hi = hi + cfg.box_pad * size
    lo[..., 1] -= cfg.head_pad * size[..., 1]
    return np.concatenate([lo, hi], axis=-1)


def _box_area(b: FloatArray) -> FloatArray:
    return np.asarray(
        np.clip(b[..., 2] - b[..., 0], 0, None) * np.clip(b[..., 3] - b[..., 1], 0, None)
    )


def _intersect(a: FloatArray, b: FloatArray) -> FloatArray:
    return np.concatenate(
        [np.maximum(a[..., :2], b[..., :2]), np.minimum(a[..., 2:], b[..., 2:])], axis=-1
    )


def occluder_mask(rng: np.random.Generator, T: int, fps: float, cfg: SceneConfig) -> BoolArray:
    """(T,) True inside the occluder intervals of one person."""
    mask = np.zeros(T, dtype=bool)
    starts = np.flatnonzero(rng.random(T) < cfg.occluder_rate_hz / fps)
    lengths = rng.uniform(cfg.occluder_min_s, cfg.occluder_max_s, size=len(starts)) * fps
    for s, n in zip(starts, lengths, strict=True):
        mask[s : s + round(n)] = True
    return mask


@dataclass
class Visibility:
    """Visibility of P people over T frames (each (P, T) bool)."""

    in_view: BoolArray
    large_enough: BoolArray
    occluded: BoolArray
    visible: BoolArray


def compute_visibility(
    boxes: FloatArray,
    root_depth: FloatArray,
    width: int,
    height: int,
    occluders: BoolArray,
    cfg: SceneConfig,
) -> Visibility:
    """Apply the visibility rules (module docstring, step 3).

    Args:
        boxes: (P, T, 4) bounding boxes, pixels (may extend outside the image).
        root_depth: (P, T) pelvis depth in the camera frame, metres.
        width, height: image size.
        occluders: (P, T) occluder intervals.
        cfg: the rules.
    """
    image = np.array([0.0, 0.0, width - 1.0, height - 1.0])
    inside = _intersect(boxes, np.broadcast_to(image, boxes.shape))
    area = _box_area(boxes)
    inside_area = _box_area(inside)
    frac = inside_area / np.maximum(area, 1e-9)
    in_view = (root_depth > cfg.near_m) & (frac >= cfg.min_inside_frac)
    large = inside_area >= cfg.min_box_area_px
    P = boxes.shape[0]
    mutual = np.zeros_like(in_view)
    for i in range(P):
        for j in range(P):
            if i == j:
                continue
            cover = _box_area(_intersect(boxes[i], boxes[j])) / np.maximum(area[i], 1e-9)
            nearer = (root_depth[j] < root_depth[i]) & in_view[j]
            mutual[i] |= nearer & (cover >= cfg.mutual_occlusion_frac)
    occluded = occluders | mutual
    visible = in_view & large & ~occluded
    return Visibility(in_view, large, occluded, visible)


# --------------------------------------------------------------------------------------------
# The whole sequence


def _clip_drawer(
    n: int,
    order: Sequence[int] | None,
    person: int,
    rng: np.random.Generator,
    locomotion: Sequence[bool] | None,
    locomotion_frac: float,
) -> Callable[[int], int]:
    """k -> clip index: the fixed order (shifted per person) or random draws."""
    if order:
        fixed = list(order)
        return lambda k: fixed[(k + person) % len(fixed)]
    loco = [i for i in range(n) if locomotion and locomotion[i]]
    other = [i for i in range(n) if locomotion and not locomotion[i]]

    def draw(_k: int) -> int:
        if locomotion is None or not loco or not other:
            return int(rng.integers(n))
        group = loco if rng.random() < locomotion_frac else other
        return group[int(rng.integers(len(group)))]

    return draw


def _rngs(seed: int) -> dict[str, np.random.Generator]:
    names = ("people", "camera", "occluders", "hmr", "keypoints", "drops")
    children = np.random.SeedSequence(seed).spawn(len(names))
    return {n: np.random.default_rng(c) for n, c in zip(names, children, strict=True)}


def generate_sequence(
    spec: SequenceSpec,
    clips: Sequence[MotionClip],
    joints_fn: JointsFn,
    suite_version: str,
    keypoints_fn: KeypointsFn | None = None,
    locomotion: Sequence[bool] | None = None,
) -> SynthSequence:
    """Generate one sequence (module docstring steps 1-4).

    Args:
        spec: what to generate.
        clips: the motion pool (``spec.clips`` names select from it, else random draws).
        joints_fn: forward kinematics (glamr_core.synth.noise.JointsFn).
        suite_version: recorded in the result.
        keypoints_fn: maps camera-frame joints (N, 24, 3) to the spec's keypoint set
            (N, K, 3); None = glamr_core.keypoints.smpl_to_keypoints for spec.keypoint_format.
        locomotion: per clip of the pool, whether it is a locomotion clip (for
            ``spec.locomotion_frac``); None = draw uniformly.
    """
    T = spec.num_frames
    P = spec.num_people
    rng = _rngs(spec.seed)
    by_name = {c.name: i for i, c in enumerate(clips)}
    order: list[int] | None = None
    if spec.clips:
        missing = [n for n in spec.clips if n not in by_name]
        if missing:
            raise InputDataError(
                f"sequence {spec.name!r} names clips {missing} that are not in the pool "
                f"({len(clips)} clips); check the BVH files / corpus split"
            )
        order = [by_name[n] for n in spec.clips]
    sc = spec.scene
    centre = np.zeros(2)
    # -- people --------------------------------------------------------------------------
    starts: list[FloatArray] = []
    for _ in range(P):
        for _attempt in range(100):
            r = sc.area_radius * np.sqrt(rng["people"].random())
            a = rng["people"].uniform(-np.pi, np.pi)
            xy = centre + r * np.array([np.cos(a), np.sin(a)])
            if all(np.linalg.norm(xy - s) >= sc.min_separation for s in starts):
                break
        starts.append(xy)
    people_motion = []
    for p in range(P):
        heading0 = float(rng["people"].uniform(-np.pi, np.pi))
        betas = rng["people"].normal(size=NUM_BETAS) * sc.betas_sigma
        draw = _clip_drawer(len(clips), order, p, rng["people"], locomotion, spec.locomotion_frac)
        body, root_aa, root_p, names = stitch_motion(
            clips, T, draw, starts[p], heading0, centre, sc, rng["people"], spec.fps
        )
        people_motion.append((body, root_aa, root_p, names, betas))
    joints_world = np.stack(
        [
            joints_fn(b, geo.axis_angle_to_matrix(ra), rp, np.repeat(be[None], T, 0))
            for b, ra, rp, _n, be in people_motion
        ]
    )  # (P, T, 24, 3)
    # -- camera --------------------------------------------------------------------------
    focus = joints_world[:, :, 0].mean(axis=0)
    T_wc = make_camera_path(
        spec.camera, T, spec.fps, rng["camera"], np.array([*centre, 0.0]), focus
    )
    T_cw = geo.invert_transform(T_wc)
    K = spec.intrinsics()
    Kmat = K.matrix()
    joints_cam = (
        np.einsum("tij,ptkj->ptki", T_cw[:, :3, :3], joints_world) + T_cw[None, :, None, :3, 3]
    )
    uv_joints = geo.project_points(joints_cam, Kmat)
    boxes = boxes_from_keypoints(uv_joints, sc)
    depth = joints_cam[:, :, 0, 2]
    occl = np.stack([occluder_mask(rng["occluders"], T, spec.fps, sc) for _ in range(P)])
    vis = compute_visibility(boxes, depth, spec.width, spec.height, occl, sc)
    # -- stage I ---------------------------------------------------------------------------
    people: list[PersonGroundTruth] = []
    per_person_obs: list[list[PersonObservation | None]] = []
    for p in range(P):
        body, root_aa, root_p, names, betas = people_motion[p]
        tid = f"p{p}"
        dropped = dropped_mask(rng["drops"], T, spec.noise)
        detected = vis.visible[p] & ~dropped
        R_cam = T_cw[:, :3, :3] @ geo.axis_angle_to_matrix(root_aa)
        pos_cam = joints_cam[p, :, 0]
        hmr = noisy_hmr(rng["hmr"], body, R_cam, pos_cam, betas, spec.fps, spec.noise, joints_fn)
        if keypoints_fn is not None:
            kp_true_cam = keypoints_fn(joints_cam[p])
        else:
            kp_true_cam = np.asarray(smpl_to_keypoints(spec.keypoint_format, joints_cam[p]))
        kp_uv = geo.project_points(kp_true_cam, Kmat)
        box_h = boxes[p, :, 3] - boxes[p, :, 1]
        kps = noisy_keypoints(
            rng["keypoints"], kp_uv, kp_true_cam[..., 2], box_h, spec.width, spec.height, spec.noise
        )
        obs: list[PersonObservation | None] = []
        seen = False
        for t in range(T):
            seen = seen or bool(detected[t])
            if not seen:
                obs.append(None)
                continue
            d = bool(detected[t])
            obs.append(
                PersonObservation(
                    track_id=tid,
                    visible=d,
                    confidence=float(np.mean(kps[t, :, 2])) if d else 0.0,
                    bbox=boxes[p, t].copy() if d else np.zeros(4),
                    keypoint_format=spec.keypoint_format,
                    keypoints_2d=kps[t] if d else np.zeros_like(kps[t]),
                    body_pose=hmr.body_pose[t] if d else np.zeros((23, 3)),
                    root_orient=hmr.root_orient[t] if d else np.zeros(3),
                    root_position=hmr.root_position[t] if d else np.zeros(3),
                    betas=hmr.betas[t] if d else np.zeros(NUM_BETAS),
                    joints_3d=hmr.joints[t] if d else np.zeros((24, 3)),
                )
            )
        per_person_obs.append(obs)
        people.append(
            PersonGroundTruth(
                track_id=tid,
                clips=names,
                betas=betas,
                body_pose=body,
                root_orient=root_aa,
                root_position=joints_world[p, :, 0],
                joints=joints_world[p],
                visible=vis.visible[p],
                detected=detected,
                in_view=vis.in_view[p],
                occluded=vis.occluded[p],
                flipped=hmr.flipped & detected,
            )
        )
    stamps = STAMP_BASE_NS + np.round(np.arange(T) * (1e9 / spec.fps)).astype(np.int64)
    frames = [
        FrameObservations(
            stamp_ns=int(stamps[t]),
            frame_index=t,
            intrinsics=K,
            people=[o for o in (per_person_obs[p][t] for p in range(P)) if o is not None],
        )
        for t in range(T)
    ]
    return SynthSequence(spec, suite_version, K, stamps, np.asarray(T_wc), people, frames)
