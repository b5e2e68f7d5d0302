"""Stages II-IV in-process: a streaming (causal) pipeline and the batch (reference) pipeline.

Both take stage I output (:class:`glamr_core.types.FrameObservations`, one per frame, in order)
and return :class:`glamr_core.types.FrameWorldPoses` (one committed output per input frame).

:class:`StreamingPipeline` is a thin composition of the frame stages of glamr_core.stages
(InfillerStage II, TrajectoryStage III, OptimizerStage IV): the classes the ROS stage nodes
wrap, so the benchmarks measure what the node graph runs (their commit rules, lag and gap
handling are documented there). This module adds what is not a frame stage:

- stage III sources: :class:`LearnedTrajectorySource` (glamr_core.trajectory's net, streaming
  and whole segments) and the documented fallback :class:`CameraFrameTrajectorySource` (no
  network: the egocentric trajectory of stage I's camera-frame root under a static, level
  camera, used until trained weights exist and as the "without trajectory predictor"
  ablation); a source is injected into glamr_core.stages.TrajectoryStage;
- :class:`BodyPoints` (root-frame FK), :class:`PipelineConfig` (one configuration mapped onto
  the stages' by :func:`stage_configs`), stage I from images (pass
  ``stage1=glamr_core.perception.stage1.Stage1()`` and call ``StreamingPipeline.step_image``);
- :class:`BatchPipeline`, the non-causal reference (whole tracks, glamr_core.optimizer's
  solve_batch): a track spans its first detection to the last frame listing it.

Runs are deterministic for a given seed (infiller / trajectory sampling seeds; the optimiser
has no randomness). Streaming input is resampled to 30 fps by stage III's own network only;
injected sources take it as it comes.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal, Protocol

import cv2
import numpy as np
import numpy.typing as npt
import torch

from glamr_core.body_model import BodyModel
from glamr_core.errors import ConfigError
from glamr_core.geometry import (
    global_to_ego,
)
from glamr_core.infiller import (
    CvaeInfiller,
    Infiller,
    LastPoseInfiller,
    LinearInterpolationInfiller,
)
from glamr_core.keypoints import keypoint_weights, smpl_to_keypoints
from glamr_core.optimizer import (
    SPHERE_JOINTS,
    BatchInit,
    CausalConfig,
    EnergyWeights,
    PersonFrameInput,
    PersonSeries,
    SequenceInput,
    SolverConfig,
    solve_batch,
)
from glamr_core.optimizer.config import batch_solver_config
from glamr_core.stages import (
    ChainConfig,
    InfillerMethod,
    InfillerStage,
    InfillerStageConfig,
    OptimizerStage,
    OptimizerStageConfig,
    TrajectoryStage,
    TrajectoryStageConfig,
    camera_delta_series,
    fk_identity_root,
)
from glamr_core.trajectory import (
    CommittedTrajectory,
    TrajectoryPredictor,
    TrajectoryStream,
    trajectory_input,
)
from glamr_core.types import (
    BodyMotion,
    CameraIntrinsics,
    FrameBodyMotion,
    FrameObservations,
    FrameWorldPoses,
    HumanPose,
    PersonObservation,
    PersonTrajectory,
)

FloatArray = npt.NDArray[np.float64]


def _aa_to_R(aa: FloatArray) -> FloatArray:
    """One axis-angle (3,) -> (3, 3) (OpenCV's Rodrigues: microseconds, vs the batched
    torch geometry functions whose per-call overhead dominates for a single rotation)."""
    R, _ = cv2.Rodrigues(np.asarray(aa, np.float64).reshape(3, 1))
    return np.asarray(R, np.float64)


def _R_to_aa(R: FloatArray) -> FloatArray:
    """One rotation (3, 3) -> axis-angle (3,)."""
    aa, _ = cv2.Rodrigues(np.asarray(R, np.float64))
    return np.asarray(aa, np.float64).reshape(3)


#: R_world_cam of a level camera (optical axes -> z-up world, looking along +x): the fallback
#: trajectory source's static-camera assumption.
LEVEL_CAMERA_ROT: FloatArray = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


# --------------------------------------------------------------------------------------------
# body points (stage IV sees a body as rigid point sets in the root frame)


class BodyPoints:
    """Root-frame points of a body from its pose: FK with identity root, pelvis at 0."""

    def __init__(self, body_model: BodyModel) -> None:
        self.model = body_model
        rest = np.asarray(body_model.rest_joints(np.zeros(body_model.num_betas)), np.float64)
        self.rest0 = rest
        #: pelvis height above the lower ankle of the rest pose (m), the fallback root height
        self.standing_height = float(rest[0, 1] - min(rest[7, 1], rest[8, 1]) + 0.08)

    def joints_local(self, body_pose: FloatArray, betas: FloatArray) -> FloatArray:
        """(N, 24, 3) joints for body_pose (N, 23, 3), betas (N, B), root frame, pelvis 0."""
        b = np.asarray(betas, np.float64)[..., : self.model.num_betas]
        j = np.asarray(self.model.joints(np.asarray(body_pose, np.float64), None, None, b))
        return np.asarray(j - j[:, :1], np.float64)

    def trajectory_joints(self, body_pose: FloatArray) -> FloatArray:
        """(N, 23, 3) the stage III input (zero betas). Single frames (the streaming case) use
        a numpy kinematic chain (equal to the body model's FK to 1e-15, 8x cheaper per call);
        batches use the body model."""
        pose = np.asarray(body_pose, np.float64)
        if len(pose) > 4:
            return trajectory_input(np.asarray(self.model.joints(pose), np.float64))
        return trajectory_input(np.stack([self._fk_rest0(p) for p in pose]))

    def _fk_rest0(self, pose: FloatArray) -> FloatArray:
        """Joints (24, 3) of the zero-beta body for one pose (23, 3), identity root."""
        return fk_identity_root(self.rest0, pose)


# --------------------------------------------------------------------------------------------
# stage II


def _invisible_copy(ob: PersonObservation, tid: str) -> PersonObservation:
    return PersonObservation(tid, False, 0.0, ob.bbox, ob.keypoint_format,
                             np.zeros_like(ob.keypoints_2d), ob.body_pose, ob.root_orient,
                             ob.root_position, ob.betas, ob.joints_3d)  # fmt: skip


# --------------------------------------------------------------------------------------------
# stage III


@dataclass(frozen=True)
class TrajectoryFrame:
    """One committed frame of a person's trajectory (own trajectory frame)."""

    index: int
    ego: FloatArray  # (11,)
    root_rotmat: FloatArray  # (3, 3)
    root_position: FloatArray  # (3,)


class TrajectoryTrackStream(Protocol):
    def step(self, motion: BodyMotion) -> list[TrajectoryFrame]: ...
    def flush(self) -> list[TrajectoryFrame]: ...


class TrajectorySource(Protocol):
    """Where stage III's per-person trajectories come from (a glamr_core.stages
    TrajectorySource that can also do whole segments)."""

    name: str
    lag: int
    """Most frames a stream holds back (0 = one committed frame per step)."""

    def new_stream(self, track_id: str, start: int) -> TrajectoryTrackStream:
        """A causal stream for a track segment starting at frame ``start``."""
        ...

    def batch(self, track_id: str, start: int, motions: list[BodyMotion]) -> FloatArray:
        """psi (T, 11) for a whole track segment (non-causal allowed)."""
        ...


class _LearnedStream:
    def __init__(self, stream: TrajectoryStream, points: BodyPoints) -> None:
        self.stream, self.points = stream, points

    def _conv(self, cs: list[CommittedTrajectory]) -> list[TrajectoryFrame]:
        return [TrajectoryFrame(c.index, c.ego, c.root_rotmat, c.root_position) for c in cs]

    def step(self, motion: BodyMotion) -> list[TrajectoryFrame]:
        x = self.points.trajectory_joints(motion.body_pose[None])[0]
        return self._conv(list(self.stream.step(x)))

    def flush(self) -> list[TrajectoryFrame]:
        return self._conv(list(self.stream.flush()))


class LearnedTrajectorySource:
    """Stage III network (glamr_core.trajectory); causal nets stream, any net does batch."""

    name = "learned"

    def __init__(self, predictor: TrajectoryPredictor, points: BodyPoints, seed: int | None
                 ) -> None:  # fmt: skip
        self.predictor, self.points, self.seed = predictor, points, seed
        self.lag = int(predictor.net.cfg.delay)

    @classmethod
    def from_file(cls, path: str | Path, points: BodyPoints, seed: int | None = None
                  ) -> LearnedTrajectorySource:  # fmt: skip
        return cls(TrajectoryPredictor.from_file(path), points, seed)

    def new_stream(self, track_id: str, start: int) -> TrajectoryTrackStream:
        return _LearnedStream(self.predictor.new_stream(self.seed), self.points)

    def batch(self, track_id: str, start: int, motions: list[BodyMotion]) -> FloatArray:
        pose = np.stack([m.body_pose for m in motions])
        x = self.points.trajectory_joints(pose)
        return np.asarray(self.predictor.predict(x, self.seed).ego)


class _CameraFrameStream:
    def __init__(self, height: float) -> None:
        self.height = height
        self.prev: tuple[FloatArray, FloatArray] | None = None
        self.last_vis: tuple[FloatArray, FloatArray] | None = None
        self.n = 0

    def _pose(self, motion: BodyMotion) -> tuple[FloatArray, FloatArray]:
        ob = motion.observation
        if ob.visible or self.last_vis is None:
            R = LEVEL_CAMERA_ROT @ _aa_to_R(ob.root_orient)
            p = LEVEL_CAMERA_ROT @ np.asarray(ob.root_position, np.float64)
            p = np.array([p[0], p[1], self.height])
            self.last_vis = (R, p)
        return self.last_vis

    def step(self, motion: BodyMotion) -> list[TrajectoryFrame]:
        R, p = self._pose(motion)
        if self.prev is None:
            psi = global_to_ego(p[None], R[None])[0]
        else:
            psi = global_to_ego(np.stack([self.prev[1], p]), np.stack([self.prev[0], R]))[1]
        self.prev = (R, p)
        out = [TrajectoryFrame(self.n, psi, R, p)]
        self.n += 1
        return out

    def flush(self) -> list[TrajectoryFrame]:
        return []


class CameraFrameTrajectorySource:
    """Fallback stage III without a network (documented; the "without trajectory predictor"
    ablation): the person's egocentric trajectory is that of stage I's camera-frame root under
    the assumption of a static, level camera (R_world_cam = LEVEL_CAMERA_ROT), root height fixed
    to the body's standing pelvis height, the last detection held over gaps. Under a moving
    camera its steps contain the camera's motion: that is the point of the ablation."""

    name = "camera-frame"
    lag = 0

    def __init__(self, points: BodyPoints) -> None:
        self.height = points.standing_height

    def new_stream(self, track_id: str, start: int) -> TrajectoryTrackStream:
        return _CameraFrameStream(self.height)

    def batch(self, track_id: str, start: int, motions: list[BodyMotion]) -> FloatArray:
        s = _CameraFrameStream(self.height)
        return np.stack([s.step(m)[0].ego for m in motions])


# --------------------------------------------------------------------------------------------
# stage IV


@dataclass
class _Payload:
    motion: BodyMotion
    joints_local: FloatArray


def person_frame_inputs(pts: list[PersonTrajectory], points: BodyPoints,
                        kp_w: dict[int, FloatArray]) -> list[PersonFrameInput]:  # fmt: skip
    """Stage IV inputs of several person-frames from their stage III output (one batched FK)."""
    if not pts:
        return []
    pose = np.stack([pt.motion.body_pose for pt in pts])
    betas = np.stack([pt.motion.betas for pt in pts])
    jl_all = points.joints_local(pose, betas)
    fmts = {int(pt.motion.observation.keypoint_format) for pt in pts}
    kl_all = (
        np.asarray(smpl_to_keypoints(pts[0].motion.observation.keypoint_format, jl_all))
        if len(fmts) == 1
        else None
    )
    out = []
    for k, (pt, jl) in enumerate(zip(pts, jl_all, strict=True)):
        m = pt.motion
        ob = m.observation
        fmt = ob.keypoint_format
        if int(fmt) not in kp_w:
            kp_w[int(fmt)] = keypoint_weights(fmt)
        kl = kl_all[k] if kl_all is not None else np.asarray(smpl_to_keypoints(fmt, jl))
        kp = np.asarray(ob.keypoints_2d, np.float64)
        if ob.visible and kp.shape == (len(kl), 3):
            uv, conf = kp[:, :2], kp[:, 2] * kp_w[int(fmt)]
        else:
            uv, conf = np.zeros((len(kl), 2)), np.zeros(len(kl))
        out.append(PersonFrameInput(
            ob.track_id, kl, uv, conf, bool(ob.visible), _aa_to_R(ob.root_orient),
            np.asarray(ob.root_position, np.float64), np.asarray(pt.ego_trajectory, np.float64),
            jl[list(SPHERE_JOINTS)], _Payload(m, jl),
        ))  # fmt: skip
    return out


def world_pose(track_id: str, R: FloatArray, p: FloatArray, pay: _Payload) -> HumanPose:
    ob = pay.motion.observation
    return HumanPose(
        track_id, bool(ob.visible and not pay.motion.infilled), float(ob.confidence),
        np.asarray(pay.motion.body_pose), _R_to_aa(R), p.copy(),
        np.asarray(pay.motion.betas), pay.joints_local @ R.T + p,
    )  # fmt: skip


# --------------------------------------------------------------------------------------------
# pipelines


@dataclass(frozen=True)
class PipelineConfig:
    """Stages II-IV configuration (one place; the ROS parameters map onto it)."""

    infiller: Literal["linear", "last", "cvae"] = "linear"
    """Stage II method; "cvae" needs ``infiller_weights``."""
    infiller_weights: str | None = None
    """Path of the trained infiller (glamr train); loaded strictly."""
    trajectory: Literal["learned", "camera-frame"] = "camera-frame"
    """Stage III source; "learned" needs ``trajectory_weights`` (a causal net for streaming)."""
    trajectory_weights: str | None = None
    """Path of the trained trajectory predictor."""
    infill_lag: int = 10
    """Stage II fixed lag (frames)."""
    seed: int | None = None
    """Sampling seed of stages II / III (None = prior means, deterministic)."""
    causal: CausalConfig = field(default_factory=CausalConfig)
    """Stage IV fixed-lag smoother."""
    weights: EnergyWeights = field(default_factory=EnergyWeights)
    """Stage IV energy weights."""
    batch_solver: SolverConfig = field(default_factory=batch_solver_config)
    """Solver of the batch pipeline (glamr_core.optimizer.config.batch_solver_config: 200 LM
    iterations, and why)."""
    batch_init: BatchInit = "best"
    """Where the batch pipeline's LM starts (glamr_core.optimizer.batch.BatchInit): the
    paper's initialisation ("paper"), the fixed-lag smoother's result ("causal", with
    ``causal`` above), or LM from both keeping the lower final energy ("best", the default:
    from the paper's initialisation alone LM stops in a worse basin on several suite
    sequences, e.g. orbit_2p with the oracle stage III ends at energy 8.3e6 and 5.9 / 3.3 m
    root error where LM started at the ground truth reaches 6.0e6 and 0.3 / 0.2 m; chosen on
    two validation draws of suite v2, seeds 7 and 8: G-MPJPE 2076 -> 1172 and 1073 -> 805 mm;
    docs/optimizer.md). Costs one causal pass and a second LM."""


def stage_configs(cfg: PipelineConfig) -> ChainConfig:
    """The glamr_core.stages configuration of the streaming pipeline (what the nodes take).

    The stage III method is "cvae" for ``trajectory="learned"`` (else "static", which the
    pipeline replaces by an injected source)."""
    methods: dict[str, InfillerMethod] = {"linear": "linear", "last": "last_pose", "cvae": "cvae"}
    if cfg.infiller not in methods:
        raise ConfigError(f"unknown infiller {cfg.infiller!r}: use linear, last or cvae")
    if cfg.infiller == "cvae" and not cfg.infiller_weights:
        raise ConfigError("infiller 'cvae' needs infiller_weights (a glamr train output)")
    if cfg.trajectory not in ("learned", "camera-frame"):
        raise ConfigError(f"unknown trajectory source {cfg.trajectory!r}: learned or camera-frame")
    method = methods[cfg.infiller]
    learned = cfg.trajectory == "learned"
    if learned and not cfg.trajectory_weights:
        raise ConfigError("trajectory 'learned' needs trajectory_weights (glamr train)")
    return ChainConfig(
        InfillerStageConfig(method, cfg.infiller_weights or "", cfg.infill_lag, cfg.seed),
        TrajectoryStageConfig("cvae" if learned else "static",
                              cfg.trajectory_weights or "" if learned else "", cfg.seed),
        OptimizerStageConfig(cfg.causal, cfg.weights, batch_solver=cfg.batch_solver,
                             batch_init=cfg.batch_init),
    )  # fmt: skip


def make_infiller(cfg: PipelineConfig) -> Infiller:
    if cfg.infiller == "linear":
        return LinearInterpolationInfiller()
    if cfg.infiller == "last":
        return LastPoseInfiller()
    if cfg.infiller == "cvae":
        if not cfg.infiller_weights:
            raise ConfigError("infiller 'cvae' needs infiller_weights (a glamr train output)")
        return CvaeInfiller.from_file(cfg.infiller_weights)
    raise ConfigError(f"unknown infiller {cfg.infiller!r}: use linear, last or cvae")


def make_trajectory_source(cfg: PipelineConfig, points: BodyPoints) -> TrajectorySource:
    if cfg.trajectory == "camera-frame":
        return CameraFrameTrajectorySource(points)
    if cfg.trajectory == "learned":
        if not cfg.trajectory_weights:
            raise ConfigError("trajectory 'learned' needs trajectory_weights (glamr train)")
        return LearnedTrajectorySource.from_file(cfg.trajectory_weights, points, cfg.seed)
    raise ConfigError(f"unknown trajectory source {cfg.trajectory!r}: learned or camera-frame")


class ImageStage(Protocol):
    """Stage I on images (glamr_core.perception.stage1.Stage1 has this ``step``)."""

    def step(self, image: npt.NDArray[np.uint8], stamp_ns: int, frame_index: int,
             intrinsics: CameraIntrinsics | None = None) -> FrameObservations: ...  # fmt: skip


class StreamingPipeline:
    """Causal stages II-IV as a thin composition of the frame stages the ROS nodes wrap
    (glamr_core.stages.InfillerStage / TrajectoryStage / OptimizerStage, the same classes
    and semantics as glamr_core.stages.StreamingChain, plus per-stage timing):
    ``step(FrameObservations)`` -> committed FrameWorldPoses; with a ``stage1`` (e.g.
    ``glamr_core.perception.stage1.Stage1()``) also stages I-IV from images:
    ``step_image(rgb, stamp_ns, intrinsics)``.

    Stage III: ``trajectory_source`` if given (e.g. a benchmark's oracle), else
    ``config.trajectory``: "learned" = the stage's own causal network (method cvae with
    ``trajectory_weights``), "camera-frame" = :class:`CameraFrameTrajectorySource`."""

    def __init__(self, config: PipelineConfig | None = None, body_model: BodyModel | None = None,
                 trajectory_source: TrajectorySource | None = None,
                 stage1: ImageStage | None = None) -> None:  # fmt: skip
        self.config = cfg = config or PipelineConfig()
        bm = body_model or BodyModel.default(dtype=torch.float64)
        self.points = BodyPoints(bm)
        sc = stage_configs(cfg)
        self.stage2 = InfillerStage(sc.infiller)
        source = trajectory_source
        if source is None and cfg.trajectory == "camera-frame":
            source = CameraFrameTrajectorySource(self.points)
        self.stage3 = TrajectoryStage(sc.trajectory, bm, source)
        self.stage4 = OptimizerStage(sc.optimizer, bm)
        self.stage1 = stage1
        self.n_images = 0
        self.timing_s = {"stage1": 0.0, "stage2": 0.0, "stage3": 0.0, "stage4": 0.0}

    def step_image(
        self,
        image: npt.NDArray[np.uint8],
        stamp_ns: int,
        intrinsics: CameraIntrinsics | None = None,
    ) -> list[FrameWorldPoses]:
        """Stages I-IV on one RGB image (H, W, 3) uint8; frames are numbered in call order."""
        if self.stage1 is None:
            raise ConfigError("step_image needs a stage1 (glamr_core.perception.stage1.Stage1)")
        t0 = time.perf_counter()
        obs = self.stage1.step(image, stamp_ns, self.n_images, intrinsics)
        self.timing_s["stage1"] += time.perf_counter() - t0
        self.n_images += 1
        return self.step(obs)

    def _down(self, bm: list[FrameBodyMotion], flush: bool = False) -> list[FrameWorldPoses]:
        out: list[FrameWorldPoses] = []
        for f in bm:
            t0 = time.perf_counter()
            trs = self.stage3.step(f)
            t1 = time.perf_counter()
            self.timing_s["stage3"] += t1 - t0
            for tr in trs:
                out.extend(self.stage4.step(tr))
            self.timing_s["stage4"] += time.perf_counter() - t1
        if flush:
            t0 = time.perf_counter()
            trs = self.stage3.flush()
            t1 = time.perf_counter()
            self.timing_s["stage3"] += t1 - t0
            for tr in trs:
                out.extend(self.stage4.step(tr))
            out.extend(self.stage4.flush())
            self.timing_s["stage4"] += time.perf_counter() - t1
        return out

    def step(self, frame: FrameObservations) -> list[FrameWorldPoses]:
        """One frame of stage I output -> the world poses it made final (oldest first)."""
        t0 = time.perf_counter()
        bm = self.stage2.step(frame)
        self.timing_s["stage2"] += time.perf_counter() - t0
        return self._down(bm)

    def finish(self) -> list[FrameWorldPoses]:
        """End of stream: every pending frame, committed."""
        t0 = time.perf_counter()
        bm = self.stage2.flush()
        self.timing_s["stage2"] += time.perf_counter() - t0
        return self._down(bm, flush=True)

    def run(self, frames: list[FrameObservations]) -> list[FrameWorldPoses]:
        """A whole observation stream -> one committed FrameWorldPoses per frame."""
        out: list[FrameWorldPoses] = []
        for f in frames:
            out.extend(self.step(f))
        out.extend(self.finish())
        return out


class BatchPipeline:
    """The non-causal reference: stage II / III over whole tracks, stage IV over the whole
    sequence (glamr_core.optimizer.solve_batch). Same inputs and outputs as the streaming one."""

    def __init__(self, config: PipelineConfig | None = None, body_model: BodyModel | None = None,
                 trajectory_source: TrajectorySource | None = None) -> None:  # fmt: skip
        self.config = cfg = config or PipelineConfig()
        self.points = BodyPoints(body_model or BodyModel.default(dtype=torch.float64))  # type: ignore[arg-type]
        self.infiller = make_infiller(cfg)
        self.source = trajectory_source or make_trajectory_source(cfg, self.points)
        self.last_stats: object = None

    def run(self, frames: list[FrameObservations]) -> list[FrameWorldPoses]:
        cfg = self.config
        if not frames:
            return []
        T = len(frames)
        f0 = frames[0].frame_index
        tracks: dict[str, list[tuple[int, PersonObservation]]] = {}
        for f in frames:
            for ob in f.people:
                if ob.track_id in tracks or ob.visible:
                    tracks.setdefault(ob.track_id, []).append((f.frame_index - f0, ob))
        series: list[PersonSeries] = []
        payloads: list[list[_Payload]] = []
        kp_w: dict[int, FloatArray] = {}
        for tid, obs in tracks.items():
            # contiguous span from the first detection to the last listed frame
            start, end = obs[0][0], obs[-1][0]
            by_t = dict(obs)
            last = obs[0][1]
            seq_obs = []
            for t in range(start, end + 1):
                got = by_t.get(t)
                ob = _invisible_copy(last, tid) if got is None else got
                last = ob
                seq_obs.append(ob)
            vis = np.array([o.visible for o in seq_obs])
            pose = self.infiller.infill_batch(np.stack([o.body_pose for o in seq_obs]), vis,
                                              cfg.seed)  # fmt: skip
            betas = np.stack([o.betas for o in seq_obs]).astype(np.float64)
            betas = _lerp_rows(betas, vis)
            motions = [BodyMotion(o, not o.visible, pose[k], betas[k])
                       for k, o in enumerate(seq_obs)]  # fmt: skip
            ego = self.source.batch(tid, start, motions)
            inps = person_frame_inputs(
                [PersonTrajectory(m, ego[k], np.zeros(3), np.zeros(3))
                 for k, m in enumerate(motions)], self.points, kp_w)  # fmt: skip  # fmt: skip
            series.append(PersonSeries(
                tid, start, np.stack([i.points_local for i in inps]),
                np.stack([i.kp2d for i in inps]), np.stack([i.kp_conf for i in inps]), vis,
                np.stack([i.cam_rot for i in inps]), np.stack([i.cam_pos for i in inps]),
                ego, np.stack([i.spheres_local for i in inps]),
            ))  # fmt: skip
            payloads.append([i.payload for i in inps])
        intr: CameraIntrinsics = frames[0].intrinsics
        seq = SequenceInput(intr, T, series)
        vo = camera_delta_series(frames)
        if vo is not None:  # image input: measured camera rotations (E_vo)
            seq.camera_deltas, seq.camera_delta_ok = vo
        sol = solve_batch(seq, cfg.weights, cfg.batch_solver, init=cfg.batch_init,
                          causal=cfg.causal)  # fmt: skip
        self.last_stats = sol.stats
        out = []
        for t, f in enumerate(frames):
            humans = []
            for s, ps, pay in zip(series, sol.persons, payloads, strict=True):
                k = t - s.start
                if 0 <= k < s.n:
                    humans.append(world_pose(s.track_id, ps.root_R[k], ps.root_p[k], pay[k]))
            out.append(FrameWorldPoses(f.stamp_ns, f.frame_index, True, sol.T_world_cam[t],
                                       humans))  # fmt: skip
        return out


def _lerp_rows(x: FloatArray, known: npt.NDArray[np.bool_]) -> FloatArray:
    idx = np.flatnonzero(known)
    if len(idx) == 0:
        return x
    t = np.arange(len(x))
    return np.stack([np.interp(t, idx, x[idx, j]) for j in range(x.shape[1])], 1)
