"""Frame-level streaming stages II-IV: what each ROS stage node (and the in-process chain) steps.

The per-person streams of glamr_core.infiller / glamr_core.trajectory and the fixed-lag
smoother of glamr_core.optimizer.causal work on one person or on arrays; a node gets one
*frame* (all people of one image) at a time. Each class here turns frames into frames:

- :class:`InfillerStage` (II): FrameObservations -> FrameBodyMotion, lag ``lag`` frames.
- :class:`TrajectoryStage` (III): FrameBodyMotion -> FrameTrajectories, lag = the stream's.
- :class:`OptimizerStage` (IV): FrameTrajectories -> FrameWorldPoses (committed), lag L + S.
- :class:`StreamingChain`: II -> III -> IV in one process (the reference the node graph over
  DDS must reproduce exactly, tested).

Common contract: ``step(frame)`` takes frames in time order and returns the frames that became
final (each input frame comes out exactly once, in order, with its stamp and frame index);
``flush()`` ends the stream and returns the rest. Per-person state is bounded (ring buffers of
the streams). A person is a stage's *live track* while the input lists them; when a person
disappears from the input their stream is flushed at once (their pending frames are committed
with the look-ahead that exists). A gap in the input's frame indices (frames lost upstream, e.g.
a node restarted) is a stream discontinuity: stages II and III flush every pending frame first
and restart their per-person streams; stage IV keeps its world frame and smooths across; the
gap is recorded in ``gaps``.

Frame rate: stage III runs at the trajectory network's rate (:data:`INTERNAL_FPS`). Input at a
lower rate (the demo bag is 10 fps) is upsampled by an integer factor ``r = round(30 / fps)``
(the input rate estimated from the first two stamps): between two input frames ``r - 1`` frames
of linearly interpolated joint positions are fed, so the output for input frame k is internal
frame ``k r`` and its egocentric step is recomputed between consecutive input frames. Stage II
works at the input rate (its baselines are rate-independent; the CVAE was trained at 30 fps).
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import numpy.typing as npt

from glamr_core import geometry as geo
from glamr_core import kinematics
from glamr_core.body_model import BodyModel
from glamr_core.config import (
    GlamrConfig,
    InfillerStageConfig,
    OptimizerStageConfig,
    TrajectoryStageConfig,
)
from glamr_core.errors import InputDataError, ModelError
from glamr_core.figures import off_evidence_share
from glamr_core.infiller import (
    CvaeInfiller,
    Infiller,
    InfillerStream,
    LastPoseInfiller,
    LinearInterpolationInfiller,
    smooth_observed_poses,
)
from glamr_core.keypoints import joint_keypoints, keypoint_names, keypoint_weights
from glamr_core.optimizer.causal import CausalOptimizer, CommittedFrame, PersonFrameInput
from glamr_core.optimizer.evidence import (
    CameraEvidence,
    CentreHold,
    FrameEvidence,
    RelativeRotation,
)
from glamr_core.optimizer.problem import SPHERE_JOINTS
from glamr_core.optimizer.solver import blas_limit
from glamr_core.optimizer.uncertainty import central_velocity, root_position_covariances
from glamr_core.paths import repo_root
from glamr_core.trajectory import (
    CommittedTrajectory,
    TrajectoryPredictor,
    TrajectoryStream,
    step_streams,
    trajectory_input,
)
from glamr_core.types import (
    INTERNAL_FPS,
    NUM_BETAS,
    BodyMotion,
    CameraDelta,
    CameraIntrinsics,
    FrameBodyMotion,
    FrameObservations,
    FrameTrajectories,
    FrameWorldPoses,
    HumanPose,
    KeypointFormat,
    PersonObservation,
    PersonTrajectory,
)

FloatArray = npt.NDArray[np.float64]

WEIGHTS_DIR = repo_root() / "glamr_core" / "weights"
"""Where trained stage II / III weights are looked for by default."""


def preload(opencv: bool = False, attention: bool = False) -> None:
    """Import what a stage's first frame would otherwise import: ``opencv`` for the Rodrigues
    conversions below (stages III and IV), ``attention`` for torch.fx's symbolic shapes, which
    torch's attention key-padding-mask check imports on its first call (stage II's CVAE; with
    sympy about 0.3 s of CPU and 480 modules). The stage constructors call it with what they
    use, so a node pays for these at start and not in its first window."""
    if opencv:
        import cv2  # noqa: F401
    if attention:
        import torch.fx.experimental.symbolic_shapes  # noqa: F401


def rotation_to_axis_angle(R: FloatArray) -> FloatArray:
    """One rotation (3, 3) -> axis-angle (3,) by OpenCV's Rodrigues (equal to
    glamr_core.geometry.matrix_to_axis_angle to 1e-12, microseconds instead of the batched torch
    path's per-call overhead; at exactly 180 degrees either axis sign may come out)."""
    import cv2

    aa, _ = cv2.Rodrigues(np.asarray(R, np.float64))
    return np.asarray(aa, np.float64).reshape(3)


def axis_angle_to_rotation(aa: FloatArray) -> FloatArray:
    """One axis-angle (3,) -> rotation (3, 3) by OpenCV's Rodrigues (see above)."""
    import cv2

    R, _ = cv2.Rodrigues(np.asarray(aa, np.float64).reshape(3, 1))
    return np.asarray(R, np.float64)


def measured_rotation(delta: CameraDelta | None, hold_centre: bool = True) -> FrameEvidence:
    """Stage I's measured camera motion of a frame (FrameObservations.camera_delta, or the
    /glamr/camera_motion message) as stage IV camera evidence: the rotation, and a held centre
    where the image says the centre did not move (``delta.centre == "still"``; not with
    ``hold_centre`` false, the paper's free camera: ``camera_dof: free``)."""
    if delta is None:
        return ()
    out: list[CameraEvidence] = [
        RelativeRotation(np.asarray(delta.rotation, np.float64), delta.prev_stamp_ns)
    ]
    if hold_centre and delta.centre == "still":
        out.append(CentreHold(prev_stamp_ns=delta.prev_stamp_ns))
    return tuple(out)


def _rotation_power(R: FloatArray, k: float) -> FloatArray:
    """R^k: the same axis, k times the angle."""
    return axis_angle_to_rotation(rotation_to_axis_angle(R) * k)


BRIDGE_FRAMES = 8
"""How many frames back stage IV looks for the frame a bridged measurement is relative to."""


def _resolve(path: str, default_name: str) -> Path:
    return Path(path) if path else WEIGHTS_DIR / default_name


def make_infiller(cfg: InfillerStageConfig) -> Infiller:
    """The stage II method of ``cfg`` (ModelError naming the file if 'cvae' lacks weights)."""
    path = _resolve(cfg.weights, "infiller.pt")
    method = cfg.method
    if method == "auto":
        method = "cvae" if path.is_file() else "linear"
    if method == "cvae":
        if not path.is_file():
            raise ModelError(
                f"infiller weights {path} not found: train them (glamr train infiller) or use "
                "method linear"
            )
        return CvaeInfiller.from_file(path)
    if method == "last_pose":
        return LastPoseInfiller()
    return LinearInterpolationInfiller()


@dataclass
class _Pending:
    """A frame waiting for its people to be committed by their streams."""

    frame: FrameObservations
    done: dict[str, BodyMotion] = field(default_factory=dict)


def _check_order(last: int, index: int, stage: str) -> bool:
    """True when ``index`` follows ``last`` with a gap (frames lost upstream)."""
    if last >= 0 and index <= last:
        raise InputDataError(
            f"{stage}: frame {index} after frame {last}: frames must come in increasing order"
        )
    return last >= 0 and index > last + 1


class InfillerStage:
    """Stage II over frames (module docstring). ``method`` names what runs."""

    def __init__(self, config: InfillerStageConfig | None = None) -> None:
        preload(attention=True)
        self.config = config or InfillerStageConfig()
        self.infiller = make_infiller(self.config)
        self.method = self.infiller.name
        self.lag = self.config.lag
        self._streams: dict[str, tuple[InfillerStream, int]] = {}  # id -> (stream, first frame)
        # id -> stage I's recent (frame index, stamp, visible, body pose), for
        # InfillerStageConfig.pose_smoothing_s: the last 2 lag + 1 frames the person was listed in
        self._raw: dict[str, deque[tuple[int, int, bool, FloatArray]]] = {}
        self._pending: deque[_Pending] = deque()
        self._last = -1
        self.gaps: list[tuple[int, int]] = []
        """(last frame before, first frame after) of each gap in the input indices."""

    def _commit_person(self, pid: str, idx0: int, frames: list[Any]) -> None:
        by_index = {p.frame.frame_index: p for p in self._pending}
        for c in frames:
            pend = by_index.get(idx0 + c.index)
            if pend is None:
                continue
            obs = next(o for o in pend.frame.people if o.track_id == pid)
            pose = c.body_pose
            if not c.infilled and obs.visible:
                pose = self._smoothed(pid, pend.frame.frame_index, pose)
            pend.done[pid] = BodyMotion(obs, bool(c.infilled), pose, c.betas)

    def _smoothed(self, pid: str, index: int, pose: FloatArray) -> FloatArray:
        """Frame ``index``'s observed pose smoothed over the person's frames around it that
        have been seen (InfillerStageConfig.pose_smoothing_s, at most ``lag`` frames either
        side: the same function as :meth:`infill_track` on the whole track)."""
        raw = self._raw.get(pid)
        sigma = self.config.pose_smoothing_s
        if sigma <= 0 or not raw:
            return pose
        near = [r for r in raw if abs(r[0] - index) <= self.lag]
        k = next((i for i, r in enumerate(near) if r[0] == index), None)
        if k is None:
            return pose
        out = smooth_observed_poses([r[1] for r in near], np.stack([r[3] for r in near]),
                                    np.array([r[2] for r in near]), sigma, self.lag,
                                    [k])  # fmt: skip
        return np.asarray(out[k])

    def _ready(self, upto: int) -> list[FrameBodyMotion]:
        out = []
        while self._pending and self._pending[0].frame.frame_index <= upto:
            p = self._pending.popleft()
            f = p.frame
            people = [p.done[o.track_id] for o in f.people if o.track_id in p.done]
            if len(people) != len(f.people):  # a stream must have committed everybody
                missing = [o.track_id for o in f.people if o.track_id not in p.done]
                raise RuntimeError(f"stage II: frame {f.frame_index} lacks {missing}")
            out.append(FrameBodyMotion(f.stamp_ns, f.frame_index, f.intrinsics, people))
        return out

    def step(self, frame: FrameObservations) -> list[FrameBodyMotion]:
        """One frame of stage I output -> the frames committed by it (oldest first)."""
        out: list[FrameBodyMotion] = []
        if _check_order(self._last, frame.frame_index, "stage II"):
            self.gaps.append((self._last, frame.frame_index))
            out.extend(self.flush())
        self._last = frame.frame_index
        self._pending.append(_Pending(frame))
        present = {o.track_id for o in frame.people}
        for pid in [p for p in self._streams if p not in present]:
            stream, idx0 = self._streams.pop(pid)
            self._commit_person(pid, idx0, stream.flush())
        for pid in [p for p, r in self._raw.items()
                    if p not in present and r[-1][0] < frame.frame_index - 2 * self.lag]:
            del self._raw[pid]  # gone for longer than any commit looks back
        for o in frame.people:
            if self.config.pose_smoothing_s > 0:
                raw = self._raw.setdefault(o.track_id, deque(maxlen=2 * self.lag + 1))
                raw.append((frame.frame_index, frame.stamp_ns, bool(o.visible),
                            np.asarray(o.body_pose, np.float64)))  # fmt: skip
            if o.track_id not in self._streams:
                s = self.infiller.new_stream(self.lag, self.config.seed, NUM_BETAS)
                self._streams[o.track_id] = (s, frame.frame_index)
            stream, idx0 = self._streams[o.track_id]
            self._commit_person(o.track_id, idx0, stream.step(o.body_pose, o.betas, o.visible))
        out.extend(self._ready(frame.frame_index - self.lag))
        return out

    def flush(self) -> list[FrameBodyMotion]:
        """End of stream: commit every pending frame; the streams start afresh afterwards."""
        for pid, (stream, idx0) in list(self._streams.items()):
            self._commit_person(pid, idx0, stream.flush())
        self._streams.clear()
        self._raw.clear()
        return self._ready(self._last)

    def state_size(self) -> int:
        """Frames held (bounded by lag + 1)."""
        return len(self._pending)

    def infill_track(self, observations: list[PersonObservation],
                     stamps_ns: Sequence[int] | None = None) -> list[BodyMotion]:  # fmt: skip
        """Stage II over one whole track at once (the batch reference, non-causal): the
        method's ``infill_batch`` of the body pose, shapes interpolated over hidden frames, the
        observed frames' poses smoothed as the stream does (``stamps_ns``: the frames' stamps,
        None = 30 fps)."""
        from glamr_core.infiller import lerp_fill

        vis = np.array([o.visible for o in observations], bool)
        raw = np.stack([o.body_pose for o in observations])
        pose = self.infiller.infill_batch(raw, vis, self.config.seed)
        if self.config.pose_smoothing_s > 0:
            stamps = (np.arange(len(raw)) * round(1e9 / INTERNAL_FPS) if stamps_ns is None
                      else np.asarray(stamps_ns, np.int64))  # fmt: skip
            smooth = smooth_observed_poses(stamps, raw, vis, self.config.pose_smoothing_s,
                                           self.lag)  # fmt: skip
            pose = np.where(vis[:, None, None], smooth, pose)
        betas = lerp_fill(np.stack([o.betas for o in observations]).astype(np.float64), vis)
        return [BodyMotion(o, not bool(vis[k]), pose[k], betas[k])
                for k, o in enumerate(observations)]  # fmt: skip


# --------------------------------------------------------------------------------------------
# Stage III
# --------------------------------------------------------------------------------------------


class TrajectoryTrackStream(Protocol):
    """A per-person stage III stream fed whole body motions (a source's stream): ``step`` /
    ``flush`` return the committed frames (``index`` 0 = the segment's first frame)."""

    def step(self, motion: BodyMotion) -> list[CommittedTrajectory]: ...
    def flush(self) -> list[CommittedTrajectory]: ...


class TrajectorySource(Protocol):
    """Where stage III's per-person trajectories come from when not a network: the built-in
    :class:`CameraFrameTrajectorySource`, or one a benchmark injects (an oracle). Input at the
    network rate (no resampling); ``lag`` = the most frames a stream holds back."""

    name: str
    lag: int

    def new_stream(self, track_id: str, start: int) -> TrajectoryTrackStream:
        """A causal stream for a track segment whose first frame is frame index ``start``."""
        ...

    def batch(self, track_id: str, start: int, motions: list[BodyMotion]) -> FloatArray:
        """psi (T, 11) of a whole track segment (non-causal allowed)."""
        ...


def static_ego(pelvis_height: float) -> FloatArray:
    """psi of an upright person standing still: (0, 0, z, eta_upright, 1, 0)."""
    ego = np.zeros(11)
    ego[2] = pelvis_height
    ego[3:9] = geo.matrix_to_rot6d(geo.SMPL_CANONICAL_ROT)
    ego[9] = 1.0
    return ego


class _StaticStream:
    """No-predictor baseline stream: an upright person standing still (lag 0), z the standing
    pelvis height of the mean shape (BodyModel.standing_pelvis_height)."""

    def __init__(self, pelvis_height: float) -> None:
        self.lag = 0
        self.n = 0
        self.ego = static_ego(pelvis_height)

    def step(self, joints: FloatArray) -> list[CommittedTrajectory]:
        del joints
        t = self.n
        self.n += 1
        return [CommittedTrajectory(t, self.ego.copy(), np.array([0.0, 0.0, self.ego[2]]),
                                    geo.SMPL_CANONICAL_ROT.copy())]  # fmt: skip

    def flush(self) -> list[CommittedTrajectory]:
        return []


#: R_world_cam of a level camera (optical axes -> z-up world, looking along +x): the
#: camera-frame trajectory source's static-camera assumption.
LEVEL_CAMERA_ROT: FloatArray = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


class _CameraFrameStream:
    def __init__(self, height: float) -> None:
        self.height = height
        self.prev: tuple[FloatArray, FloatArray] | None = None
        self.last_vis: tuple[FloatArray, FloatArray] | None = None
        self.n = 0

    def _pose(self, motion: BodyMotion) -> tuple[FloatArray, FloatArray]:
        ob = motion.observation
        if ob.visible or self.last_vis is None:
            R = LEVEL_CAMERA_ROT @ axis_angle_to_rotation(ob.root_orient)
            p = LEVEL_CAMERA_ROT @ np.asarray(ob.root_position, np.float64)
            self.last_vis = (R, np.array([p[0], p[1], self.height]))
        return self.last_vis

    def step(self, motion: BodyMotion) -> list[CommittedTrajectory]:
        R, p = self._pose(motion)
        if self.prev is None:
            psi = geo.global_to_ego(p[None], R[None])[0]
        else:
            psi = geo.global_to_ego(np.stack([self.prev[1], p]), np.stack([self.prev[0], R]))[1]
        self.prev = (R, p)
        out = [CommittedTrajectory(self.n, np.asarray(psi, np.float64), p, R)]
        self.n += 1
        return out

    def flush(self) -> list[CommittedTrajectory]:
        return []


class CameraFrameTrajectorySource:
    """Stage III method 'camera_frame' (the "without trajectory predictor" ablation): the
    person's egocentric trajectory is that of stage I's camera-frame root under a static, level
    camera (R_world_cam = LEVEL_CAMERA_ROT), root height fixed to the standing pelvis height,
    the last detection held over gaps. Under a moving camera its steps contain the camera's
    motion: that is the point of the ablation."""

    name = "camera_frame"
    lag = 0

    def __init__(self, pelvis_height: float) -> None:
        self.height = pelvis_height

    def new_stream(self, track_id: str, start: int) -> TrajectoryTrackStream:
        return _CameraFrameStream(self.height)

    def batch(self, track_id: str, start: int, motions: list[BodyMotion]) -> FloatArray:
        s = _CameraFrameStream(self.height)
        return np.stack([s.step(m)[0].ego for m in motions])


@dataclass
class _Person3:
    stream: Any  # TrajectoryStream | _StaticStream
    first: int  # global frame index of the person's first frame
    n_in: int = 0  # input frames fed
    last_joints: FloatArray | None = None
    prev_out: tuple[FloatArray, FloatArray] | None = None  # (p, R) of the last output frame
    n_out: int = 0


class TrajectoryStage:
    """Stage III over frames (module docstring); :meth:`predict_track` is its batch form."""

    def __init__(
        self,
        config: TrajectoryStageConfig | None = None,
        body_model: BodyModel | None = None,
        source: TrajectorySource | None = None,
    ) -> None:
        """``source``: take the per-person streams from it instead of ``config.method`` (fed
        the stage II motions; no resampling; ``method`` = the source's name)."""
        preload(opencv=True)
        self.config = config or TrajectoryStageConfig()
        self.body_model = body_model or BodyModel.default(dtype=_f64())
        self._rest0: FloatArray | None = None
        self.pelvis_height = self.body_model.standing_pelvis_height()
        path = _resolve(self.config.weights, "traj_causal.pt")
        method = self.config.method
        if method == "auto":
            method = "cvae" if path.is_file() else "static"
        if source is None and method == "camera_frame":
            source = CameraFrameTrajectorySource(self.pelvis_height)
        self.source = source
        self.predictor: TrajectoryPredictor | None = None
        self._batch_predictor: TrajectoryPredictor | None = None
        if source is None and method == "cvae":
            if not path.is_file():
                raise ModelError(
                    f"trajectory weights {path} not found: train them (glamr train traj-causal) "
                    "or use method static"
                )
            self.predictor = TrajectoryPredictor.from_file(path)
        self.method = method if source is None else source.name
        self.lag = 0 if self.predictor is None else int(self.predictor.net.cfg.delay)
        if source is not None:
            self.lag = int(source.lag)
        self.ratio = 1
        self._first_stamp: int | None = None
        self._people: dict[str, _Person3] = {}
        self._pending: deque[tuple[FrameBodyMotion, dict[str, PersonTrajectory]]] = deque()
        self._last = -1
        self._ratio_open = True
        self._f0 = 0
        self.gaps: list[tuple[int, int]] = []

    def batch_predictor(self) -> TrajectoryPredictor | None:
        """The network of the batch reference: ``batch_weights`` (default trajectory.pt, the
        bidirectional net) if that file exists, else the causal net; None for the baselines."""
        if self.predictor is None:
            return None
        if self._batch_predictor is None:
            path = _resolve(self.config.batch_weights, "trajectory.pt")
            if self.config.batch_weights and not path.is_file():
                raise ModelError(f"batch trajectory weights {path} not found")
            self._batch_predictor = (TrajectoryPredictor.from_file(path) if path.is_file()
                                     else self.predictor)  # fmt: skip
        return self._batch_predictor

    def predict_track(self, track_id: str, start: int, motions: list[BodyMotion]) -> FloatArray:
        """Stage III over a whole track segment at once (the batch reference): psi (T, 11)."""
        if self.source is not None:
            return np.asarray(self.source.batch(track_id, start, motions), np.float64)
        net = self.batch_predictor()
        if net is None:
            return np.stack([static_ego(self.pelvis_height)] * len(motions))
        pose = np.stack([m.body_pose for m in motions])
        joints = trajectory_input(np.asarray(self.body_model.joints(pose), np.float64))
        return np.asarray(net.predict(joints, self.config.seed).ego, np.float64)

    def _new_stream(self, pid: str, start: int) -> Any:
        if self.source is not None:
            return self.source.new_stream(pid, start)
        if self.predictor is None:
            return _StaticStream(self.pelvis_height)
        s: TrajectoryStream = self.predictor.new_stream(self.config.seed)
        return s

    def _joints(self, body_pose: FloatArray) -> FloatArray:
        """Stage III input of one pose (23, 3): the mean shape's joints (glamr_core.kinematics)."""
        if self._rest0 is None:
            self._rest0 = np.asarray(self.body_model.rest_joints(), np.float64)
        j = kinematics.joints(self._rest0, body_pose)[None]
        out: FloatArray = trajectory_input(j)[0].reshape(-1)
        return out

    def _emit(self, pid: str, st: _Person3, outs: list[Any]) -> None:
        by_index = {f.frame_index: d for f, d in self._pending}
        motions = {f.frame_index: f for f, _ in self._pending}
        for c in outs:
            if c.index % self.ratio:
                continue
            k = st.first + c.index // self.ratio
            p, R = np.asarray(c.root_position), np.asarray(c.root_rotmat)
            if st.prev_out is None or self.source is not None:  # a source's ego as given
                ego = np.asarray(c.ego, dtype=np.float64).copy()
            else:
                ego = geo.global_to_ego_step(st.prev_out[0], st.prev_out[1], p, R)
            st.prev_out = (p, R)
            st.n_out += 1
            if k not in by_index:
                continue
            m = next(x for x in motions[k].people if x.observation.track_id == pid)
            by_index[k][pid] = PersonTrajectory(m, ego, rotation_to_axis_angle(R), p.copy())

    def _feed(self, items: list[tuple[str, _Person3, FloatArray]]) -> None:
        """Feed one input frame of several people (pid, state, joints (69,)): the upsampling's
        interpolated frames first, then the frame itself; at each of these internal frames the
        people's network streams step as one batch (glamr_core.trajectory.step_streams)."""
        outs: dict[str, list[Any]] = {pid: [] for pid, _, _ in items}
        with blas_limit(1):  # the nets' small products: threaded OpenBLAS only spins here
            for j in range(1, self.ratio):
                a = j / self.ratio
                self._step_batch(
                    [(pid, st, (1 - a) * st.last_joints + a * x)
                     for pid, st, x in items if st.last_joints is not None],
                    outs,
                )  # fmt: skip
            self._step_batch(items, outs)
        for pid, st, x in items:
            st.last_joints = x
            st.n_in += 1
            self._emit(pid, st, outs[pid])

    @staticmethod
    def _step_batch(batch: list[tuple[str, _Person3, FloatArray]], outs: dict[str, list[Any]]
                    ) -> None:  # fmt: skip
        nets = [(pid, st, x) for pid, st, x in batch if isinstance(st.stream, TrajectoryStream)]
        if nets:
            res = step_streams([st.stream for _, st, _ in nets], [x for _, _, x in nets])
            for (pid, _, _), r in zip(nets, res, strict=True):
                outs[pid].extend(r)
        for pid, st, x in batch:
            if not isinstance(st.stream, TrajectoryStream):
                outs[pid].extend(st.stream.step(x))

    def _end_person(self, pid: str) -> None:
        st = self._people.pop(pid)
        with blas_limit(1):
            outs = st.stream.flush()
        self._emit(pid, st, outs)

    def _ready(self, upto: int) -> list[FrameTrajectories]:
        out = []
        while self._pending and self._pending[0][0].frame_index <= upto:
            f, done = self._pending.popleft()
            people = [done[m.observation.track_id] for m in f.people
                      if m.observation.track_id in done]  # fmt: skip
            if len(people) != len(f.people):
                raise RuntimeError(f"stage III: frame {f.frame_index} incomplete")
            out.append(FrameTrajectories(f.stamp_ns, f.frame_index, f.intrinsics, people))
        return out

    def step(self, frame: FrameBodyMotion) -> list[FrameTrajectories]:
        """One frame of stage II output -> the frames committed by it."""
        out: list[FrameTrajectories] = []
        if _check_order(self._last, frame.frame_index, "stage III"):
            self.gaps.append((self._last, frame.frame_index))
            out.extend(self.flush())
        if self._first_stamp is None:
            self._f0 = frame.frame_index
        self._estimate_rate(frame)
        self._last = frame.frame_index
        self._pending.append((frame, {}))
        present = {m.observation.track_id for m in frame.people}
        for pid in [p for p in self._people if p not in present]:
            self._end_person(pid)
        feed: list[tuple[str, _Person3, FloatArray]] = []
        for m in frame.people:
            pid = m.observation.track_id
            if pid not in self._people:
                st3 = _Person3(self._new_stream(pid, frame.frame_index), frame.frame_index)
                self._people[pid] = st3
            if self.source is not None:
                self._emit(pid, self._people[pid], self._people[pid].stream.step(m))
            else:
                feed.append((pid, self._people[pid], self._joints(m.body_pose)))
        if feed:
            self._feed(feed)
        lag_frames = -(-self.lag // self.ratio)  # ceil
        out.extend(self._ready(frame.frame_index - lag_frames))
        return out

    def _estimate_rate(self, frame: FrameBodyMotion) -> None:
        """Fix the upsampling ratio from the first two frames' stamps (before anyone is fed
        twice); later frames keep it."""
        if not self.config.resample or self.predictor is None:
            return
        if self._first_stamp is None:
            self._first_stamp = frame.stamp_ns
            return
        if self._ratio_open:
            self._ratio_open = False
            dn = max(frame.frame_index - self._f0, 1)
            dt = (frame.stamp_ns - self._first_stamp) / 1e9 / dn
            if dt > 0:
                ratio = max(1, round(INTERNAL_FPS * dt))
                if ratio != self.ratio and any(s.n_in > 1 for s in self._people.values()):
                    return
                self.ratio = ratio

    def flush(self) -> list[FrameTrajectories]:
        """End of stream: flush every person, commit every pending frame."""
        for pid in list(self._people):
            self._end_person(pid)
        return self._ready(self._last)

    def state_size(self) -> int:
        return len(self._pending)


def _f64() -> Any:
    import torch

    return torch.float64


# --------------------------------------------------------------------------------------------
# Stage IV
# --------------------------------------------------------------------------------------------


@dataclass
class _Payload:
    motion: BodyMotion
    joints_local: FloatArray  # (24, 3) root frame, pelvis at 0
    since_visible: int


class OptimizerStage:
    """Stage IV over frames: builds :class:`PersonFrameInput` (keypoints' 3D points and the
    penetration spheres from FK of the infilled pose in the root frame), steps
    :class:`CausalOptimizer`, and turns committed frames into world poses (joints = the root
    pose applied to the root-frame FK joints)."""

    def __init__(
        self, config: OptimizerStageConfig | None = None, body_model: BodyModel | None = None
    ) -> None:
        preload(opencv=True)
        self.config = config or OptimizerStageConfig()
        self.body_model = body_model or BodyModel.default(dtype=_f64())
        self.optimizer: CausalOptimizer | None = None
        self.lag = self.config.causal.lag + self.config.causal.stride - 1
        """Most frames an input waits before it is committed."""
        self._n = 0  # contiguous index for the optimiser
        self._index: dict[int, int] = {}  # optimiser index -> input frame index
        self._since: dict[str, int] = {}
        self._format: KeypointFormat | None = None
        self._kp_w: FloatArray | None = None
        self._shape: tuple[FloatArray, FloatArray] | None = None  # J_template, J_shapedirs
        self._last = -1
        self._last_stamp = -1
        self.camera_deltas = 0
        """Frames whose measured camera rotation (RelativeRotation evidence) stage IV used."""
        self.bridged = 0
        """Measurements across a gap (relative to a frame before the previous one), split."""
        self.centre_holds = 0
        """Frames whose camera centre was held (CentreHold evidence)."""
        self.gaps: list[tuple[int, int]] = []
        self._recent: deque[tuple[int, bool]] = deque(maxlen=BRIDGE_FRAMES)
        """(stamp, had a rotation) of the last frames seen, newest last."""
        self.amend: list[tuple[int, FrameEvidence]] = []
        """Set by :meth:`frame_evidence`: evidence for earlier frames (frames back, items)."""
        self._seen_ns: dict[str, int] = {}
        """Stamp of each person's last observed committed frame (:meth:`human`)."""
        self._fit: dict[str, float] = {}
        """Each person's ``confidence_fit`` factor at their last observed frame (:meth:`human`)."""
        self.off_evidence = 0
        """Observed person-frames published with confidence 0 (``confidence_fit``)."""

    def joints_local(self, body_pose: FloatArray, betas: FloatArray) -> FloatArray:
        """Joints (24, 3) of one pose (23, 3) and shape betas (B,) in the root frame, pelvis at 0
        (identity root): the rest joints of the shape by the model's joint regressor, then the
        numpy kinematic chain (glamr_core.kinematics; equal to BodyModel.joints to 1e-15, several
        times cheaper for one frame)."""
        if self._shape is None:
            self._shape = (self.body_model.J_template.detach().cpu().double().numpy(),
                           self.body_model.J_shapedirs.detach().cpu().double().numpy())  # fmt: skip
        jt, js = self._shape
        nb = js.shape[-1]
        b = np.zeros(nb)
        given = np.asarray(betas, np.float64).reshape(-1)
        if given.size > nb and np.any(given[nb:] != 0):
            raise InputDataError(
                f"betas have {given.size} entries but the body model has {nb} shape directions"
            )
        b[: min(nb, given.size)] = given[:nb]
        rest = jt + js @ b
        out: FloatArray = kinematics.joints(rest, body_pose) - rest[0]
        return out

    def person_inputs(self, pts: list[PersonTrajectory]) -> list[PersonFrameInput]:
        """Stage IV inputs of person-frames (their keypoint points in one batched call); the
        streaming step gives one frame's people, the batch reference a whole track in order."""
        if not pts:
            return []
        js = np.stack([self.joints_local(pt.motion.body_pose, pt.motion.betas) for pt in pts])
        fmt = self._format
        if fmt is None:
            fmt = pts[0].motion.observation.keypoint_format
        kps = joint_keypoints(fmt, js)
        return [self._person(pt, j, kp) for pt, j, kp in zip(pts, js, kps, strict=True)]

    def _person(self, pt: PersonTrajectory, joints: FloatArray | None = None,
                points: FloatArray | None = None) -> PersonFrameInput:  # fmt: skip
        """One person's stage IV input; ``joints`` (24, 3) and ``points`` (K, 3) as
        :meth:`person_inputs` computes them (else computed here)."""
        m = pt.motion
        obs = m.observation
        pid = obs.track_id
        j = self.joints_local(m.body_pose, m.betas) if joints is None else joints
        fmt = self._format if self._format is not None else obs.keypoint_format
        self._format = fmt
        K = len(keypoint_names(fmt))
        pts = (joint_keypoints(fmt, j) if points is None
               else points)  # fmt: skip
        kp = np.asarray(obs.keypoints_2d, dtype=np.float64).reshape(-1, 3)
        visible = bool(obs.visible and not m.infilled)
        if kp.shape != (K, 3) or obs.keypoint_format != fmt:
            kp = np.zeros((K, 3))
            visible = False
        conf = kp[:, 2].copy()
        if self.config.keypoint_weights:
            if self._kp_w is None:
                self._kp_w = np.asarray(keypoint_weights(fmt), dtype=np.float64)
            conf = conf * self._kp_w
        self._since[pid] = 0 if visible else self._since.get(pid, 0) + 1
        return PersonFrameInput(
            track_id=pid, points_local=pts, kp2d=kp[:, :2].copy(), kp_conf=conf,
            visible=visible, cam_rot=axis_angle_to_rotation(obs.root_orient),
            cam_pos=np.asarray(obs.root_position, dtype=np.float64),
            ego=np.asarray(pt.ego_trajectory, dtype=np.float64),
            spheres_local=j[list(SPHERE_JOINTS)].copy(),
            payload=_Payload(m, j, self._since[pid]),
        )  # fmt: skip

    def human(self, track_id: str, visible: bool, R: FloatArray, p: FloatArray,
              pay: _Payload, stamp_ns: int | None = None, velocity: FloatArray | None = None,
              covariance: FloatArray | None = None, T_world_cam: FloatArray | None = None,
              intrinsics: CameraIntrinsics | None = None) -> HumanPose:  # fmt: skip
        """The output of one committed person-frame (streaming and batch alike): ``observed`` =
        seen by stage I and not infilled; confidence = stage I's when observed, else 0.5
        decaying by ``confidence_decay`` per frame since the person was last seen. For
        planners: ``velocity`` as given; ``covariance`` (unscaled, glamr_core.optimizer.
        uncertainty) times ``covariance_scale`` plus ``covariance_floor_m``^2 I, plus
        (``covariance_hidden_growth_mps`` x ``time_since_seen``)^2 on the horizontal (x, y)
        diagonal while the person is hidden; ``time_since_seen`` from the stamps of this
        person's committed frames so far (call in time order per person; needs ``stamp_ns``).
        With the frame's committed camera ``T_world_cam`` and ``intrinsics``, the confidence is
        scaled by ``confidence_fit``'s factor (an observed frame's own, a hidden one's that of
        the person's last observed frame)."""
        obs = pay.motion.observation
        joints = pay.joints_local @ R.T + p
        fit = self._fit.get(track_id, 1.0)
        if visible and T_world_cam is not None and intrinsics is not None:
            share = off_evidence_share(joints, obs, T_world_cam, intrinsics)
            lo, hi = self.config.confidence_fit
            fit = 1.0 if share is None else float(np.clip((hi - share) / (hi - lo), 0.0, 1.0))
            self._fit[track_id] = fit
            self.off_evidence += int(fit == 0.0)
        conf = fit * (float(obs.confidence) if visible
                      else 0.5 * self.config.confidence_decay ** pay.since_visible)  # fmt: skip
        seen: float | None = None
        if stamp_ns is not None:
            if visible:
                self._seen_ns[track_id] = stamp_ns
            last = self._seen_ns.get(track_id)
            seen = None if last is None else (stamp_ns - last) * 1e-9
        c = self.config
        cov = (None if covariance is None else covariance * c.covariance_scale
               + c.covariance_floor_m**2 * np.eye(3))  # fmt: skip
        if cov is not None and seen:  # hidden: extrapolated, drifting
            cov[[0, 1], [0, 1]] += (c.covariance_hidden_growth_mps * seen) ** 2
        return HumanPose(
            track_id=track_id, observed=bool(visible), confidence=conf,
            body_pose=pay.motion.body_pose.copy(), root_orient=rotation_to_axis_angle(R),
            root_position=np.asarray(p, np.float64).copy(), betas=pay.motion.betas.copy(),
            joints=joints, velocity=velocity, position_covariance=cov,
            time_since_seen=seen,
        )  # fmt: skip

    def _world(self, frames: list[CommittedFrame]) -> list[FrameWorldPoses]:
        out = []
        for c in frames:
            intr = None if self.optimizer is None else self.optimizer.intrinsics
            humans = [self.human(p.track_id, p.visible, p.root_R, p.root_p, p.payload,
                                 c.stamp_ns, p.velocity, p.position_covariance, c.T_world_cam,
                                 intr)
                      for p in c.people]  # fmt: skip
            out.append(FrameWorldPoses(c.stamp_ns, self._index.pop(c.index), True,
                                       c.T_world_cam.copy(), humans))  # fmt: skip
        return out

    def frame_evidence(self, given: Sequence[CameraEvidence]) -> FrameEvidence:
        """The camera evidence stage IV uses for the next frame: ``given``, where relative items
        (RelativeRotation, CentreHold with a ``prev_stamp_ns``) count only when measured from
        the last frame it saw, plus a held centre when ``camera_dof`` is 'rotation_only'.

        A gap bridged by stage I (a rotation measured from the last frame that had one, k > 1
        frames back, every frame since without one) is split into k equal steps (constant
        rotation rate across the gap): this frame gets one, and :attr:`amend` lists the
        others for the k - 1 frames of the gap (with the centre hold, if any). Relative items
        from any other frame (a frame lost between the stages) are dropped."""
        self.amend = []
        out: list[CameraEvidence] = []
        recent = list(self._recent)
        for e in given:
            ps = getattr(e, "prev_stamp_ns", None)
            if ps is None or ps == self._last_stamp:
                out.append(e)
                continue
            back = next((len(recent) - i for i, (st, _) in enumerate(recent) if st == ps), None)
            if back is None or back < 2 or any(had for _, had in recent[len(recent) - back + 1:]):
                continue  # not the frame before a gap of frames without a measurement
            if isinstance(e, RelativeRotation):
                step = _rotation_power(np.asarray(e.rotation, np.float64), 1.0 / back)
                e = RelativeRotation(step, None)
            elif isinstance(e, CentreHold):
                e = CentreHold(e.weight, None)
            else:
                continue
            out.append(e)
            if isinstance(e, CentreHold) and self.config.camera_dof == "rotation_only":
                continue  # every frame holds already
            for k in range(1, back):
                self.amend.append((k, (e,)))
        if self.config.camera_dof == "rotation_only" and not any(
                isinstance(e, CentreHold) for e in out):  # fmt: skip
            out.append(CentreHold())
        if self.amend and any(isinstance(e, RelativeRotation) for e in out):
            self.bridged += 1
        return tuple(out)

    def seen(self, stamp_ns: int, evidence: Sequence[CameraEvidence], amended: int = 0) -> None:
        """Note a frame as the last one seen (the reference of the next frame's evidence);
        ``amended``: earlier frames that got a rotation of :attr:`amend`."""
        had = any(isinstance(e, RelativeRotation) for e in evidence)
        self.camera_deltas += amended
        if self.amend and had:  # the bridged gap now has its rotations
            n = len(self._recent)
            for k, _ in self.amend:
                if k <= n:
                    self._recent[n - k] = (self._recent[n - k][0], True)
        self._recent.append((int(stamp_ns), had))
        self._last_stamp = int(stamp_ns)
        self.camera_deltas += int(had)
        self.centre_holds += int(any(isinstance(e, CentreHold) for e in evidence))

    def step(self, frame: FrameTrajectories, camera: Sequence[CameraEvidence] = ()
             ) -> list[FrameWorldPoses]:  # fmt: skip
        """One frame of stage III output and its camera evidence (glamr_core.optimizer.evidence,
        e.g. :func:`measured_rotation` of stage I's CameraDelta) -> the committed world poses it
        made final."""
        if _check_order(self._last, frame.frame_index, "stage IV"):
            self.gaps.append((self._last, frame.frame_index))
        self._last = frame.frame_index
        evidence = self.frame_evidence(camera)
        if self.optimizer is None:
            self.optimizer = CausalOptimizer(frame.intrinsics, self.config.causal,
                                             self.config.weights)  # fmt: skip
        amended = 0
        for back, items in self.amend:
            ok = self.optimizer.amend_evidence(self._n - back, items)
            amended += int(ok and any(isinstance(e, RelativeRotation) for e in items))
        self.seen(frame.stamp_ns, evidence, amended)
        people = self.person_inputs(frame.people)
        present = {p.track_id for p in people}
        self._since = {k: v for k, v in self._since.items() if k in present}
        self._index[self._n] = frame.frame_index
        committed = self.optimizer.step(self._n, frame.stamp_ns, people, evidence)
        self._n += 1
        return self._world(committed)

    def flush(self) -> list[FrameWorldPoses]:
        """End of stream: solve and commit everything pending."""
        if self.optimizer is None:
            return []
        return self._world(self.optimizer.finish())

    def state_size(self) -> int:
        return 0 if self.optimizer is None else self.optimizer.state_size()

    @property
    def reentry_splits(self) -> int:
        """People seen again too far from where their id was last seen, given a new id
        (CausalConfig.reentry_reach_mps)."""
        return 0 if self.optimizer is None else self.optimizer.reentry_splits

    @property
    def reentry_reanchors(self) -> int:
        """People seen again off their invented path and moved onto the observation
        (CausalConfig.reentry_reanchor_deg)."""
        return 0 if self.optimizer is None else self.optimizer.reentry_reanchors


# --------------------------------------------------------------------------------------------
# In-process chain
# --------------------------------------------------------------------------------------------


class StreamingChain:
    """Stages II -> III -> IV in one process, frame by frame: the node graph minus the
    transport, with the same stage classes and configuration (:class:`GlamrConfig`; its
    ``tracker_hmr`` section is not used here). Benchmarks measure this.

    ``message_precision``: pass every frame between two stages through its message
    conversion (glamr_core.msgconv: float32 fields), as the node graph does; then the chain's
    output equals the graph's bit for bit. Off, the stages exchange float64 arrays.
    ``trajectory_source``: stage III from this source instead of ``traj_pred.method`` (an
    oracle, for measuring stage IV alone). ``cpu_s``: CPU seconds spent in each stage (the
    process's CPU time, so a BLAS library's worker threads count and waiting for a core does
    not; torch runs on one thread here).
    ``camera_evidence``: more stage IV camera evidence per frame stamp (e.g. the camera from a
    robot's TF, glamr_core.odometry.tf_camera_evidence), as the optimizer node adds from /tf.
    """

    def __init__(self, config: GlamrConfig | None = None, message_precision: bool = False,
                 trajectory_source: TrajectorySource | None = None,
                 body_model: BodyModel | None = None,
                 camera_evidence: Mapping[int, Sequence[CameraEvidence]] | None = None,
                 ) -> None:  # fmt: skip
        self.config = config or GlamrConfig()
        self.message_precision = message_precision
        bm = body_model or BodyModel.default(dtype=_f64())
        self.stage2 = InfillerStage(self.config.infiller)
        self.stage3 = TrajectoryStage(self.config.traj_pred, bm, trajectory_source)
        self.stage4 = OptimizerStage(self.config.optimizer, bm)
        self.cpu_s = {"stage2": 0.0, "stage3": 0.0, "stage4": 0.0}
        self._deltas: dict[int, CameraDelta] = {}  # stage I's measured rotations by stamp
        self._extra = camera_evidence or {}

    def _m(self, f: FrameBodyMotion) -> FrameBodyMotion:
        if not self.message_precision:
            return f
        from glamr_core import msgconv

        return msgconv.msg_to_body_motion(msgconv.body_motion_to_msg(f))

    def _t(self, f: FrameTrajectories) -> FrameTrajectories:
        if not self.message_precision:
            return f
        from glamr_core import msgconv

        return msgconv.msg_to_trajectories(msgconv.trajectories_to_msg(f))

    def _camera(self, f: FrameObservations) -> None:
        """Keep stage I's measured rotation of a frame for stage IV (the graph sends it from
        tracker_hmr to the optimizer directly, on /glamr/camera_motion)."""
        cd = f.camera_delta
        if cd is not None and self.message_precision:
            from glamr_core import msgconv

            cd = msgconv.msg_to_camera_delta(msgconv.camera_motion_to_msg(f))
        if cd is not None:
            self._deltas[f.stamp_ns] = cd

    def _w(self, frames: list[FrameWorldPoses]) -> list[FrameWorldPoses]:
        if not self.message_precision:
            return frames
        from glamr_core import msgconv

        return [msgconv.msgs_to_world_poses(msgconv.humans_to_msg(f),
                                            msgconv.pose_stamped_msg(f.T_world_cam, f.stamp_ns))
                for f in frames]  # fmt: skip

    def _four(self, trs: list[FrameTrajectories]) -> list[FrameWorldPoses]:
        t0 = time.process_time()
        out: list[FrameWorldPoses] = []
        for t in trs:
            ev = measured_rotation(self._deltas.pop(t.stamp_ns, None),
                                   self.stage4.config.camera_dof != "free")  # fmt: skip
            ev += tuple(self._extra.get(t.stamp_ns, ()))
            out.extend(self.stage4.step(self._t(t), ev))
        self.cpu_s["stage4"] += time.process_time() - t0
        return out

    def _down(self, motions: list[FrameBodyMotion]) -> list[FrameWorldPoses]:
        out = []
        for m in motions:
            t0 = time.process_time()
            trs = self.stage3.step(self._m(m))
            self.cpu_s["stage3"] += time.process_time() - t0
            out.extend(self._four(trs))
        return self._w(out)

    def step(self, frame: FrameObservations) -> list[FrameWorldPoses]:
        """One frame of observations -> committed world poses."""
        self._camera(frame)
        t0 = time.process_time()
        motions = self.stage2.step(frame)
        self.cpu_s["stage2"] += time.process_time() - t0
        return self._down(motions)

    def flush(self) -> list[FrameWorldPoses]:
        """End of stream: every pending frame, committed."""
        t0 = time.process_time()
        motions = self.stage2.flush()
        self.cpu_s["stage2"] += time.process_time() - t0
        out = self._down(motions)
        t0 = time.process_time()
        trs = self.stage3.flush()
        self.cpu_s["stage3"] += time.process_time() - t0
        out.extend(self._w(self._four(trs)))
        t0 = time.process_time()
        last = self.stage4.flush()
        self.cpu_s["stage4"] += time.process_time() - t0
        return out + self._w(last)

    def run(self, frames: list[FrameObservations]) -> list[FrameWorldPoses]:
        """A whole observation stream -> one committed FrameWorldPoses per frame."""
        out: list[FrameWorldPoses] = []
        for f in frames:
            out.extend(self.step(f))
        return out + self.flush()


# --------------------------------------------------------------------------------------------
# Batch reference
# --------------------------------------------------------------------------------------------


def camera_evidence_series(frames: list[FrameObservations], stage4: OptimizerStage,
                           extra: Mapping[int, Sequence[CameraEvidence]] | None = None,
                           ) -> list[FrameEvidence]:  # fmt: skip
    """Per frame, the camera evidence of the batch reference, as the streaming stage IV makes
    it (:meth:`OptimizerStage.frame_evidence`): stage I's measured rotation where it is relative
    to the previous frame, a held centre with ``camera_dof: rotation_only`` (or where stage I
    saw the centre still, ``auto``), plus ``extra``'s items of the frame's stamp
    (StreamingChain's ``camera_evidence``: e.g. TF)."""
    out: list[FrameEvidence] = []
    hold = stage4.config.camera_dof != "free"
    extra = extra or {}
    for f in frames:
        given = measured_rotation(f.camera_delta, hold) + tuple(extra.get(f.stamp_ns, ()))
        ev = stage4.frame_evidence(given)
        amended = 0
        for back, items in stage4.amend:
            if back <= len(out):
                out[-back] = out[-back] + items
                amended += int(any(isinstance(e, RelativeRotation) for e in items))
        out.append(ev)
        stage4.seen(f.stamp_ns, ev, amended)
    return out


def _invisible_copy(ob: PersonObservation) -> PersonObservation:
    """A frame where stage I did not list a tracked person: nothing observed (its pose is the
    last one, which stage II replaces)."""
    return PersonObservation(ob.track_id, False, 0.0, ob.bbox, ob.keypoint_format,
                             np.zeros_like(ob.keypoints_2d), ob.body_pose, ob.root_orient,
                             ob.root_position, ob.betas, ob.joints_3d)  # fmt: skip


def batch_tracks(frames: list[FrameObservations]) -> dict[str, tuple[int, list[PersonObservation]]]:
    """Each person's track for the batch reference: ``{id: (first frame, observations)}``,
    one contiguous span from the person's first visible frame to the last frame that lists
    them; frames in between where stage I did not list them are invisible (stage II infills
    them: the non-causal reference sees that the person comes back)."""
    spans: dict[str, dict[int, PersonObservation]] = {}
    for t, f in enumerate(frames):
        for ob in f.people:
            if ob.track_id in spans or ob.visible:
                spans.setdefault(ob.track_id, {})[t] = ob
    out: dict[str, tuple[int, list[PersonObservation]]] = {}
    for tid, by_t in spans.items():
        start, end = min(by_t), max(by_t)
        seq: list[PersonObservation] = []
        for t in range(start, end + 1):
            got = by_t.get(t)
            seq.append(_invisible_copy(seq[-1]) if got is None else got)
        out[tid] = (start, seq)
    return out


@dataclass
class BatchResult:
    """The batch reference's output: one FrameWorldPoses per input frame, and the solve's
    statistics (glamr_core.optimizer.solver.SolveStats)."""

    frames: list[FrameWorldPoses]
    stats: Any = None


def run_batch(frames: list[FrameObservations], config: GlamrConfig | None = None,
              trajectory_source: TrajectorySource | None = None,
              body_model: BodyModel | None = None,
              camera_evidence: Mapping[int, Sequence[CameraEvidence]] | None = None,
              ) -> BatchResult:  # fmt: skip
    """The non-causal reference over a whole observation stream, with the same stage objects
    and configuration as the streaming chain: each person's track (:func:`batch_tracks`) is
    infilled at once (:meth:`InfillerStage.infill_track`), its trajectory predicted at once
    (:meth:`TrajectoryStage.predict_track`: the bidirectional net), then stage IV solves the
    whole sequence (glamr_core.optimizer.batch.solve_batch with ``optimizer.batch_solver`` /
    ``batch_init``). Outputs are made as the streaming stage IV makes them
    (:meth:`OptimizerStage.human`). ``camera_evidence``: as :class:`StreamingChain`'s."""
    from glamr_core.optimizer.batch import SequenceInput, solve_batch
    from glamr_core.optimizer.problem import PersonSeries

    cfg = config or GlamrConfig()
    if not frames:
        return BatchResult([])
    bm = body_model or BodyModel.default(dtype=_f64())
    stage2 = InfillerStage(cfg.infiller)
    stage3 = TrajectoryStage(cfg.traj_pred, bm, trajectory_source)
    stage4 = OptimizerStage(cfg.optimizer, bm)
    persons: list[PersonSeries] = []
    payloads: list[list[PersonFrameInput]] = []
    for tid, (start, obs) in batch_tracks(frames).items():
        motions = stage2.infill_track(obs, [f.stamp_ns for f in frames[start:start + len(obs)]])
        ego = stage3.predict_track(tid, start, motions)
        inputs = stage4.person_inputs(
            [PersonTrajectory(m, ego[k], np.zeros(3), np.zeros(3)) for k, m in enumerate(motions)]
        )
        persons.append(PersonSeries(
            track_id=tid, start=start,
            points_local=np.stack([i.points_local for i in inputs]),
            kp2d=np.stack([i.kp2d for i in inputs]), kp_conf=np.stack([i.kp_conf for i in inputs]),
            visible=np.array([i.visible for i in inputs]),
            cam_rot=np.stack([i.cam_rot for i in inputs]),
            cam_pos=np.stack([i.cam_pos for i in inputs]), ego=np.asarray(ego),
            spheres_local=np.stack([i.spheres_local for i in inputs]),
        ))  # fmt: skip
        payloads.append(inputs)
    seq = SequenceInput(frames[0].intrinsics, len(frames), persons,
                        camera_evidence_series(frames, stage4, camera_evidence),
                        [f.stamp_ns for f in frames])  # fmt: skip
    oc = cfg.optimizer
    sol = solve_batch(seq, oc.weights, oc.batch_solver, init=oc.batch_init, causal=oc.causal)
    out = [FrameWorldPoses(f.stamp_ns, f.frame_index, True, sol.T_world_cam[t].copy(), [])
           for t, f in enumerate(frames)]  # fmt: skip
    normal = sol.stats.normal if sol.stats is not None else None
    with blas_limit(oc.batch_solver.blas_threads):
        cov = {} if normal is None else root_position_covariances(normal, [
            (i, ps.start + k) for i, ps in enumerate(sol.persons) for k in range(len(ps.root_p))])
    for i, (ps, inputs) in enumerate(zip(sol.persons, payloads, strict=True)):
        stamps = [frames[ps.start + k].stamp_ns for k in range(len(inputs))]
        for k, inp in enumerate(inputs):
            out[ps.start + k].humans.append(
                stage4.human(inp.track_id, inp.visible, ps.root_R[k], ps.root_p[k], inp.payload,
                             stamps[k], central_velocity(ps.root_p, stamps, k),
                             cov.get((i, ps.start + k)), sol.T_world_cam[ps.start + k],
                             frames[ps.start + k].intrinsics)
            )
    return BatchResult(out, sol.stats)
