"""The batch (non-causal) stage IV: the whole sequence optimised at once (the paper's method).

Inputs are :class:`SequenceInput` (intrinsics + one :class:`PersonSeries` per person); the
result is the camera pose per frame and each person's world root per frame. The same window /
energy / solver code serves the causal smoother (glamr_core.optimizer.causal); the batch is the
special case "one window, nothing frozen".
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import get_args

import numpy as np
import numpy.typing as npt
import torch

from glamr_core.errors import InputDataError
from glamr_core.geometry import project_to_so3
from glamr_core.optimizer.causal import CausalOptimizer, CommittedFrame, PersonFrameInput
from glamr_core.optimizer.config import BatchInit, CausalConfig, EnergyWeights, SolverConfig
from glamr_core.optimizer.evidence import FrameEvidence, absolute_pose, relative_rotation
from glamr_core.optimizer.init import (
    DEFAULT_T_WORLD_CAM,
    align_to,
    extend_root,
    initial_camera,
    own_frame_trajectory,
    pose,
)
from glamr_core.optimizer.problem import PersonSeries, Window, empty_window
from glamr_core.optimizer.solver import SolveStats, solve_window
from glamr_core.types import CameraIntrinsics

FloatArray = npt.NDArray[np.float64]


@dataclass
class SequenceInput:
    """Everything stage IV needs for a sequence of ``num_frames`` frames."""

    intrinsics: CameraIntrinsics
    num_frames: int
    persons: list[PersonSeries]
    camera_evidence: list[FrameEvidence] | None = None
    """Per frame, the camera evidence items (glamr_core.optimizer.evidence: e.g. the measured
    rotation since the previous frame, for E_vo and the camera initialisation); None = none."""
    stamps_ns: list[int] | None = None
    """Per frame, the image stamp (ns): the times of the causal initialisation (its hidden
    people move at a velocity in m/s). None = frames 1/30 s apart."""

    def stamp_ns(self, t: int) -> int:
        """Frame ``t``'s stamp (ns)."""
        return round(t * 1e9 / 30.0) if self.stamps_ns is None else int(self.stamps_ns[t])

    def evidence(self, t: int) -> FrameEvidence:
        """Frame ``t``'s camera evidence (empty when there is none)."""
        return () if self.camera_evidence is None else self.camera_evidence[t]

    def has_fixed_frame(self) -> bool:
        """Whether any frame has a camera pose from TF (AbsolutePose): the world is then the
        fixed frame (no gauge, no alignment to the first person)."""
        return any(absolute_pose(self.evidence(t)) is not None for t in range(self.num_frames))

    def validate(self) -> None:
        if self.stamps_ns is not None and len(self.stamps_ns) != self.num_frames:
            raise InputDataError(f"SequenceInput: stamps_ns must have one stamp per frame "
                                 f"({self.num_frames}), got {len(self.stamps_ns)}")  # fmt: skip
        if self.camera_evidence is not None and len(self.camera_evidence) != self.num_frames:
            raise InputDataError(
                f"SequenceInput: camera_evidence must have one entry per frame "
                f"({self.num_frames}), got {len(self.camera_evidence)}"
            )
        for p in self.persons:
            p.validate()
            if p.start < 0 or p.start + p.n > self.num_frames:
                raise InputDataError(
                    f"person {p.track_id!r} spans frames {p.start}..{p.start + p.n - 1}, "
                    f"outside 0..{self.num_frames - 1}"
                )
            if not p.visible[0]:
                raise InputDataError(
                    f"person {p.track_id!r} is not visible in its first frame: start the series "
                    "at the first observation"
                )
        ks = {p.points_local.shape[1] for p in self.persons}
        if len(ks) > 1:
            raise InputDataError(f"all persons must use one keypoint set, got sizes {ks}")


@dataclass
class PersonSolution:
    """One person's world root over their frames ``start .. start + n - 1``."""

    track_id: str
    start: int
    root_R: FloatArray  # (n, 3, 3)
    root_p: FloatArray  # (n, 3)


@dataclass
class BatchSolution:
    """Stage IV result: T_world_cam (T, 4, 4) and every person's world root."""

    T_world_cam: FloatArray
    persons: list[PersonSolution]
    stats: SolveStats | None = None
    priors: list[PersonSolution] = field(default_factory=list)
    """Each person's stage III trajectory aligned into the world at their start (the
    initialisation, before optimisation)."""


def initialise(seq: SequenceInput, use_camera_deltas: bool = True) -> BatchSolution:
    """Paper initialisation: align each person's stage III trajectory at their start, then the
    camera per frame from the visible people (held when nobody is visible). With measured
    camera rotations (``seq.camera_deltas``, ``use_camera_deltas``) the camera's rotation is
    instead the previous frame's turned by the measurement (its centre still from the people),
    and people starting later are aligned with that camera."""
    T = seq.num_frames
    own = [own_frame_trajectory(p.ego) for p in seq.persons]
    aligned: dict[int, tuple[FloatArray, FloatArray]] = {}
    cams: list[FloatArray | None] = [None] * T
    last: FloatArray | None = None
    starts: dict[int, list[int]] = {}
    for i, p in enumerate(seq.persons):
        starts.setdefault(p.start, []).append(i)

    def visible_people(t: int) -> list[tuple[FloatArray, FloatArray, FloatArray, FloatArray]]:
        out = []
        for i, (R, pp) in aligned.items():
            s = seq.persons[i]
            k = t - s.start
            if 0 <= k < s.n and s.visible[k]:
                out.append((R[k], pp[k], s.cam_rot[k], s.cam_pos[k]))
        return out

    def camera(t: int) -> FloatArray | None:
        fixed = absolute_pose(seq.evidence(t))
        if fixed is not None:
            return fixed
        cam = initial_camera(t, visible_people(t), last)
        vo = relative_rotation(seq.evidence(t)) if use_camera_deltas and t > 0 else None
        if vo is not None and last is not None:
            centre = (cam if cam is not None else last)[:3, 3]
            cam = pose(project_to_so3(last[:3, :3] @ vo), centre)
        return cam

    for t in range(T):
        cam = camera(t)
        for i in starts.get(t, []):
            R, pp = own[i]
            s = seq.persons[i]
            if cam is None:  # the first person ever seen defines the world
                aligned[i] = (R, pp)
            else:
                W = cam @ pose(s.cam_rot[0], s.cam_pos[0])
                aligned[i] = align_to(R, pp, W[:3, :3], W[:3, 3])
            cam = camera(t)
        cams[t] = cam
        if cam is not None:
            last = cam
    first = next((c for c in cams if c is not None), DEFAULT_T_WORLD_CAM)
    filled = [first if c is None else c for c in cams]
    priors = [
        PersonSolution(p.track_id, p.start, aligned[i][0].copy(), aligned[i][1].copy())
        for i, p in enumerate(seq.persons)
    ]
    return BatchSolution(np.stack(filled) if T else np.zeros((0, 4, 4)), priors, None, priors)


def fill_window(
    w: Window, seq_persons: list[PersonSeries], frame0: int, intr: CameraIntrinsics,
    weights: EnergyWeights,
) -> None:  # fmt: skip
    """Copy observations of frames ``frame0 .. frame0 + Tw - 1`` of each person into ``w``."""
    dt = torch.float64
    w.intr = torch.tensor([intr.fx, intr.fy, intr.cx, intr.cy], dtype=dt)
    Tw = w.num_frames
    for i, s in enumerate(seq_persons):
        a, b = max(frame0, s.start), min(frame0 + Tw, s.start + s.n)
        if a >= b:
            continue
        wa, wb, ka, kb = a - frame0, b - frame0, a - s.start, b - s.start
        w.present[i, wa:wb] = True
        vis = torch.from_numpy(s.visible[ka:kb].astype(bool))
        w.visible[i, wa:wb] = vis
        if s.start >= frame0:
            w.is_start[i, s.start - frame0] = True
        w.pts[i, wa:wb] = torch.from_numpy(s.points_local[ka:kb]).to(dt)
        w.kp[i, wa:wb] = torch.from_numpy(s.kp2d[ka:kb]).to(dt)
        conf = torch.from_numpy(s.kp_conf[ka:kb]).to(dt)
        conf = torch.where(conf >= weights.kp_min_conf, conf, torch.zeros_like(conf))
        w.conf[i, wa:wb] = conf * vis[:, None].to(dt)
        w.hmr_R[i, wa:wb] = torch.from_numpy(s.cam_rot[ka:kb]).to(dt)
        w.hmr_p[i, wa:wb] = torch.from_numpy(s.cam_pos[ka:kb]).to(dt)
        w.ego[i, wa:wb] = torch.from_numpy(s.ego[ka:kb]).to(dt)
        w.spheres[i, wa:wb] = torch.from_numpy(s.spheres_local[ka:kb]).to(dt)


def frame_inputs(seq: SequenceInput, t: int) -> list[PersonFrameInput]:
    """The causal optimiser's inputs at frame ``t``: every person of ``seq`` present then."""
    return [
        PersonFrameInput(s.track_id, s.points_local[k], s.kp2d[k], s.kp_conf[k],
                         bool(s.visible[k]), s.cam_rot[k], s.cam_pos[k], s.ego[k],
                         s.spheres_local[k])
        for s in seq.persons if 0 <= (k := t - s.start) < s.n
    ]  # fmt: skip


def initialise_causal(
    seq: SequenceInput,
    weights: EnergyWeights,
    causal: CausalConfig | None = None,
    paper: BatchSolution | None = None,
) -> BatchSolution:
    """Initialisation from the fixed-lag smoother run over the sequence with the same inputs
    (the batch stage III priors, so no information is lost): its committed cameras and roots,
    turned / shifted about z so that the first person starts where :func:`initialise` puts
    them (the batch gauge). Where the paper's per-frame camera initialisation jumps (stage I's
    depth noise) and several people pull it apart, LM from it can stop in a worse basin; the
    smoother solves short windows from warm starts and gets past that (measured in
    docs/optimizer.md). ``paper``: :func:`initialise`'s result when the caller has it (its
    priors and gauge are reused; computed here otherwise)."""
    paper = paper or initialise(seq, weights.lambda_vo > 0)
    opt = CausalOptimizer(seq.intrinsics, causal or CausalConfig(), weights)
    committed = []
    for t in range(seq.num_frames):
        committed += opt.step(t, seq.stamp_ns(t), frame_inputs(seq, t), seq.evidence(t))
    committed += opt.finish()
    by_t = {f.index: f for f in committed}
    if seq.has_fixed_frame():  # both are in the fixed frame already: no alignment
        return BatchSolution(
            np.stack([by_t[t].T_world_cam if t in by_t else paper.T_world_cam[t]
                      for t in range(seq.num_frames)]),
            [PersonSolution(p.track_id, p.start, *_committed_roots(by_t, p, paper.priors[i]))
             for i, p in enumerate(seq.persons)],
            None, paper.priors,
        )  # fmt: skip
    gi = int(np.argmin([p.start for p in seq.persons]))
    g = seq.persons[gi]
    first = next((q for q in by_t[g.start].people if q.track_id == g.track_id), None)
    if first is None:
        return paper
    target = paper.priors[gi]
    Rz, shift = _z_alignment(first.root_R, first.root_p, target.root_R[0], target.root_p[0])
    A = np.eye(4)
    A[:3, :3], A[:3, 3] = Rz, shift
    cams = [A @ by_t[t].T_world_cam if t in by_t else paper.T_world_cam[t]
            for t in range(seq.num_frames)]  # fmt: skip
    persons = []
    for i, p in enumerate(seq.persons):
        R = paper.priors[i].root_R.copy()
        P = paper.priors[i].root_p.copy()
        for k in range(p.n):
            f = by_t.get(p.start + k)
            q = None if f is None else next((q for q in f.people if q.track_id == p.track_id), None)
            if q is not None:
                R[k], P[k] = Rz @ q.root_R, Rz @ q.root_p + shift
        persons.append(PersonSolution(p.track_id, p.start, R, P))
    return BatchSolution(np.stack(cams), persons, None, paper.priors)


def _committed_roots(by_t: dict[int, CommittedFrame], p: PersonSeries, prior: PersonSolution
                     ) -> tuple[FloatArray, FloatArray]:  # fmt: skip
    """A person's committed roots (R (n, 3, 3), p (n, 3)) where the smoother committed them,
    else the prior's."""
    R, P = prior.root_R.copy(), prior.root_p.copy()
    for k in range(p.n):
        f = by_t.get(p.start + k)
        q = None if f is None else next((q for q in f.people if q.track_id == p.track_id), None)
        if q is not None:
            R[k], P[k] = q.root_R, q.root_p
    return R, P


def _z_alignment(
    R: FloatArray, p: FloatArray, R_target: FloatArray, p_target: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """(Rz (3, 3), shift (3,)) with Rz R's heading = R_target's and Rz p + shift = p_target
    in xy (shift z = 0)."""
    Rz, p_new = align_to(R[None], p[None], R_target, p_target)
    rot = Rz[0] @ R.T
    return np.asarray(project_to_so3(rot)), np.asarray(p_new[0] - rot @ p)


def solve_batch(
    seq: SequenceInput,
    weights: EnergyWeights | None = None,
    solver: SolverConfig | None = None,
    optimise: bool = True,
    init: BatchInit = "paper",
    causal: CausalConfig | None = None,
) -> BatchSolution:
    """Initialise (``init``, see glamr_core.optimizer.config.BatchInit; ``causal`` configures
    the smoother of the causal initialisation) and, if ``optimise``, minimise the energy over
    the whole sequence."""
    seq.validate()
    weights = weights or EnergyWeights()
    solver = solver or SolverConfig()
    if init not in get_args(BatchInit):
        raise InputDataError(f"batch init must be one of {', '.join(get_args(BatchInit))}, "
                             f"got {init!r}")  # fmt: skip
    if init == "auto":
        init = "causal" if seq.has_fixed_frame() else "best"
    paper = initialise(seq, weights.lambda_vo > 0)
    if not optimise or not seq.persons or seq.num_frames == 0:
        return paper
    starts = [] if init == "causal" else [paper]
    if init != "paper":
        starts.append(initialise_causal(seq, weights, causal, paper))
    sols = [_solve_from(seq, weights, solver, s) for s in starts]
    return min(sols, key=lambda s: s.stats.energy_final if s.stats else float("inf"))


def _solve_from(
    seq: SequenceInput, weights: EnergyWeights, solver: SolverConfig, init: BatchSolution
) -> BatchSolution:
    """LM over the whole sequence from ``init`` (its priors are stage III's trajectories)."""
    K = seq.persons[0].points_local.shape[1]
    w = empty_window(len(seq.persons), seq.num_frames, K)
    fill_window(w, seq.persons, 0, seq.intrinsics, weights)
    w.camera_evidence = [seq.evidence(t) for t in range(seq.num_frames)]
    w.cam_R = torch.from_numpy(init.T_world_cam[:, :3, :3].copy())
    w.cam_t = torch.from_numpy(init.T_world_cam[:, :3, 3].copy())
    for i, (pr, prior) in enumerate(zip(init.persons, init.priors, strict=True)):
        sl = slice(pr.start, pr.start + len(pr.root_p))
        w.root_R[i, sl] = torch.from_numpy(pr.root_R.copy())
        w.root_p[i, sl] = torch.from_numpy(pr.root_p.copy())
        w.prior_R[i, sl] = torch.from_numpy(prior.root_R)
        w.prior_p[i, sl] = torch.from_numpy(prior.root_p)
    if not seq.has_fixed_frame():
        w.gauge[int(np.argmin([p.start for p in seq.persons]))] = True
    stats = solve_window(w, weights, solver)
    T_wc = pose(w.cam_R.numpy(), w.cam_t.numpy())
    persons = [
        PersonSolution(
            s.track_id, s.start,
            w.root_R[i, s.start : s.start + s.n].numpy().copy(),
            w.root_p[i, s.start : s.start + s.n].numpy().copy(),
        )
        for i, s in enumerate(seq.persons)
    ]  # fmt: skip
    return BatchSolution(T_wc, persons, stats, init.priors)


__all__ = [
    "BatchInit",
    "BatchSolution",
    "PersonSolution",
    "SequenceInput",
    "extend_root",
    "fill_window",
    "frame_inputs",
    "initialise",
    "initialise_causal",
    "solve_batch",
]
