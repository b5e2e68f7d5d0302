"""The causal stage IV: a fixed-lag smoother over a sliding window (DESIGN.md, causal variant).

Frames arrive in time order (:meth:`CausalOptimizer.step`). Every ``stride`` (S) frames the last
``window`` (W) frames are re-optimised together, warm-started from the last solution (a new
frame's roots by one EgoToGlobal step from the previous root, its camera by constant-velocity
extrapolation of the last two cameras, or from the visible people at the very start); then
every frame with index <= newest - ``lag`` (L) is committed and returned (but for the frames
before the first person: those still uncommitted when the world is defined wait for its first
frame, at most L + S frames, once; :meth:`CausalOptimizer._commit_upto`). A committed output
never changes: it has been handed out. Inside the window a committed frame stays a variable
(later evidence still refines the state the new frames hang on), pulled towards its committed
value by the anchor prior (``anchor_weight``); the two frames just before the window are frozen
and enter through the residuals that couple them to the window (egocentric steps, camera
smoothness), so the world frame never jumps at a window boundary. State and cost per frame
are bounded by W, independent of the sequence length.

Why not freeze every committed frame (free = the L + S uncommitted frames only)? Measured on
the synthetic scene with 3 degree rotation noise on stage I, that estimator lets the joint
camera-yaw / person-heading mode random-walk (the observations only fix relative poses):
0.2-0.6 m root error after 5 s against 0.02 m for a lagged re-solve of the whole past. Keeping
the recent committed frames free within W removes most of that (see docs/optimizer.md).

Hidden people: after a person was seen, frames without an observation move them at the
velocity fitted to their visible roots before (``CausalConfig.hidden_motion``, on frames with a
TF camera pose), not along stage II / III's extrapolated walk; the window has no later
observation to interpolate to, as the batch method has.

People: a person seen for the first time (or again after having been absent from the input)
starts a new segment whose start xy / heading are free (aligned from the camera at that frame
for the initial value); the first person ever seen defines the world frame.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
import numpy.typing as npt
import torch

from glamr_core.geometry import heading, matrix_to_rot6d, project_to_so3, rotation_z
from glamr_core.optimizer.config import CausalConfig, EnergyWeights
from glamr_core.optimizer.evidence import (
    CameraEvidence,
    FrameEvidence,
    absolute_pose,
    holds_centre,
    relative_rotation,
)
from glamr_core.optimizer.init import (
    DEFAULT_T_WORLD_CAM,
    align_to,
    extend_roots,
    initial_camera,
    own_frame_trajectory,
    pose,
)
from glamr_core.optimizer.problem import SPHERE_JOINTS, empty_window
from glamr_core.optimizer.solver import SolveStats, blas_limit, solve_window
from glamr_core.optimizer.uncertainty import (
    VELOCITY_HALF_SPAN,
    central_velocity,
    root_position_covariances,
)
from glamr_core.types import SPLIT_SEPARATOR, CameraIntrinsics, split_origin

FloatArray = npt.NDArray[np.float64]


@dataclass
class PersonFrameInput:
    """One person's stage IV input in one frame (see problem.PersonSeries for the fields).

    Attributes:
        track_id: stable id.
        points_local: (K, 3); kp2d: (K, 2); kp_conf: (K,); visible: observed this frame.
        cam_rot: (3, 3), cam_pos: (3,) stage I camera-frame root.
        ego: (11,) stage III psi_t (at a segment's first frame only z and eta are used).
        spheres_local: (S, 3).
        payload: anything the caller wants back with the committed frame (body pose, ...).
    """

    track_id: str
    points_local: FloatArray
    kp2d: FloatArray
    kp_conf: FloatArray
    visible: bool
    cam_rot: FloatArray
    cam_pos: FloatArray
    ego: FloatArray
    spheres_local: FloatArray
    payload: Any = None


@dataclass
class _PersonFrame:
    inp: PersonFrameInput
    is_start: bool
    R: FloatArray
    p: FloatArray
    prior_R: FloatArray
    prior_p: FloatArray
    committed_R: FloatArray | None = None
    committed_p: FloatArray | None = None
    cov: FloatArray | None = None  # (3, 3) root position, from the latest solve
    reg_scale: float = 1.0  # multiplier of E_reg's step into this frame (re-anchored gaps)
    # CausalConfig.hidden_motion "constant_velocity", hidden frames only: the world xy velocity
    # (m/s) and heading held since the last visible frame, and the psi the window uses instead
    # of stage III's
    hold_v: FloatArray | None = None
    hold_h: float = 0.0
    ego_model: FloatArray | None = None

    @property
    def ego(self) -> FloatArray:
        """The psi of this frame's E_reg step and warm start."""
        return self.inp.ego if self.ego_model is None else self.ego_model


@dataclass
class _Frame:
    index: int
    stamp_ns: int
    cam_R: FloatArray
    cam_t: FloatArray
    people: dict[str, _PersonFrame] = field(default_factory=dict)
    committed_T: FloatArray | None = None
    evidence: FrameEvidence = ()  # camera evidence of this frame (optimizer.evidence)


@dataclass
class CommittedPerson:
    """A committed person in a committed frame: world root pose and the caller's payload."""

    track_id: str
    visible: bool
    root_R: FloatArray  # (3, 3)
    root_p: FloatArray  # (3,)
    payload: Any
    velocity: FloatArray | None = None
    """(3,) m/s: :func:`~glamr_core.optimizer.uncertainty.central_velocity` over the committed
    and in-window frames of the person's segment at the commit."""
    position_covariance: FloatArray | None = None
    """(3, 3) m^2, unscaled (glamr_core.optimizer.uncertainty) from the last solve that had
    this frame in its window."""


@dataclass
class CommittedFrame:
    """A frame whose stage IV output is final."""

    index: int
    stamp_ns: int
    T_world_cam: FloatArray  # (4, 4)
    people: list[CommittedPerson]


STATS_KEPT = 1000
"""How many solves' statistics a CausalOptimizer keeps (``stats``, the newest)."""


def held_motion_psi(ego: FloatArray, v: FloatArray, h: float, dt: float) -> FloatArray:
    """Stage III's psi ``ego`` (11,) with its planar step replaced by the world xy velocity ``v``
    (m/s) over ``dt`` seconds (none for ``dt`` <= 0: equal or unordered stamps), seen from
    heading ``h`` (rad), and no heading change."""
    psi = np.array(ego, dtype=np.float64)
    dt = max(dt, 0.0)
    sx, sy = float(v[0]) * dt, float(v[1]) * dt
    c, s = float(np.cos(h)), float(np.sin(h))
    psi[0], psi[1] = c * sx + s * sy, -s * sx + c * sy
    psi[9], psi[10] = 1.0, 0.0
    return psi


def _start_at(inp: PersonFrameInput, W: FloatArray) -> tuple[FloatArray, FloatArray]:
    """A segment's first root (R, p) placed at ``W``, stage I's camera-frame root seen through
    the frame's camera: its xy and heading, the height and tilt of stage III's own frame."""
    R0, p0 = own_frame_trajectory(inp.ego[None])
    Ra, pa = align_to(R0, p0, W[:3, :3], W[:3, 3])
    return Ra[0], pa[0]


_LastSeen = tuple[FloatArray, int, float, tuple[FloatArray, FloatArray]]
"""(root position, stamp, root depth in that frame's camera, (kp2d, conf))."""


def _size_ratio(before: tuple[FloatArray, FloatArray], now: tuple[FloatArray, FloatArray]
                ) -> float | None:  # fmt: skip
    """How many times farther a person is now than before, from the RMS spread of their 2D
    keypoints (pixels) over the keypoints confident in both (kp2d (K, 2), conf (K,)): a
    distance judged against their own earlier appearance, not stage I's monocular depth. None
    with fewer than 4 such keypoints."""
    ok = (np.asarray(before[1]) > 0) & (np.asarray(now[1]) > 0)
    if ok.sum() < 4:
        return None
    a, b = np.asarray(before[0])[ok], np.asarray(now[0])[ok]
    sa = float(np.sqrt(((a - a.mean(0)) ** 2).sum(1).mean()))
    sb = float(np.sqrt(((b - b.mean(0)) ** 2).sum(1).mean()))
    return sa / sb if sa > 1.0 and sb > 1.0 else None


class CausalOptimizer:
    """Fixed-lag stage IV smoother with explicit bounded state.

    ``step(index, stamp_ns, people)`` takes one frame (indices strictly increasing by one) and
    returns the frames that became final; ``finish()`` solves and commits the rest.
    """

    def __init__(
        self,
        intrinsics: CameraIntrinsics,
        config: CausalConfig | None = None,
        weights: EnergyWeights | None = None,
    ) -> None:
        self.intrinsics = intrinsics
        self.config = config or CausalConfig()
        self.weights = replace(
            weights or EnergyWeights(), reg_hidden_factor=self.config.reg_hidden_factor,
            lambda_2d_centre=self.config.lambda_2d_centre,
            lambda_2d_size=self.config.lambda_2d_size,
        )
        posed = self.config.lambda_2d_centre_with_pose
        self._weights_posed = (None if posed is None
                               else replace(self.weights, lambda_2d_centre=posed))  # fmt: skip
        """The weights of a window with an absolute camera pose on every frame."""
        self.frames: deque[_Frame] = deque()
        self.last_committed = -1
        self.newest = -1
        self.since_solve = 0
        self.world_defined = False
        self.gauge_id: str | None = None
        self.gauge_frame = -1
        self.world_frame0 = -1
        self.reentry_reanchors = 0
        """People re-anchored on re-entry (CausalConfig.reentry_reanchor_deg), in all."""
        self.reentry_splits = 0
        """Of those, the ones too far from where they were last seen to be the same person
        (CausalConfig.reentry_reach_mps): given a new id."""
        self.alias: dict[str, str] = {}
        """Input track id -> the id stage IV goes on with after a split (its outputs')."""
        self._reentry_pending: set[str] = set()
        """People seen again on a frame whose camera was not known without the people (e.g. one
        frame where the image could not decide that the centre held): their re-entry is checked
        on the next frame whose camera is, while they stay visible."""
        # the last solves' statistics (bounded: a live stream solves every stride frames for
        # as long as it runs)
        self.stats: deque[SolveStats] = deque(maxlen=STATS_KEPT)

    # ------------------------------------------------------------------ initialisation
    def _visible(self, fr: _Frame, ids: list[str]
                 ) -> list[tuple[FloatArray, FloatArray, FloatArray, FloatArray]]:  # fmt: skip
        return [
            (q.R, q.p, q.inp.cam_rot, q.inp.cam_pos) for i in ids if (q := fr.people[i]).inp.visible
        ]

    def _append(self, index: int, stamp_ns: int, people: list[PersonFrameInput],
                evidence: FrameEvidence = ()) -> None:  # fmt: skip
        prev = self.frames[-1] if self.frames else None
        last_cam = pose(prev.cam_R, prev.cam_t) if prev is not None else None
        fr = _Frame(index, stamp_ns, np.eye(3), np.zeros(3), evidence=evidence)
        vo = relative_rotation(evidence)
        fixed = absolute_pose(evidence)  # a TF camera pose: the world is the fixed frame
        cont, new = [], []
        ext: list[tuple[PersonFrameInput, _PersonFrame]] = []
        for inp in people:
            if prev is not None and inp.track_id in prev.people:
                ext.append((inp, prev.people[inp.track_id]))
                cont.append(inp.track_id)
            else:
                new.append(inp)
        if ext:  # every continuing root and its prior by one EgoToGlobal step, in one call
            n = len(ext)
            held = [self._held_motion(inp, q, stamp_ns, evidence) for inp, q in ext]
            egos = [inp.ego if m is None else m[2] for (inp, _), m in zip(ext, held, strict=True)]
            R2, p2 = extend_roots(
                np.stack([q.R for _, q in ext] + [q.prior_R for _, q in ext]),
                np.stack([q.p for _, q in ext] + [q.prior_p for _, q in ext]),
                np.stack(egos * 2),
            )
            for k, (inp, _) in enumerate(ext):
                q = _PersonFrame(inp, False, R2[k], p2[k], R2[n + k], p2[n + k])
                if (m := held[k]) is not None:
                    q.hold_v, q.hold_h, q.ego_model = m
                fr.people[inp.track_id] = q
        cam: FloatArray | None
        anyone = any(inp.visible for inp in people)
        vo_rot = vo if vo is not None and self.weights.lambda_vo > 0 else None
        if fixed is not None:
            cam = fixed.copy()
        elif not anyone and prev is not None and self.world_frame0 >= 0:
            cam = last_cam  # nobody visible: hold (paper), turned by a measured rotation
            if vo_rot is not None and cam is not None and prev is not None:
                cam = pose(project_to_so3(prev.cam_R @ vo_rot), prev.cam_t.copy())
        elif len(self.frames) >= 2 and self.frames[-2].index >= self.world_frame0 >= 0:
            f1, f2 = self.frames[-2], self.frames[-1]
            rot = f2.cam_R @ (vo_rot if vo_rot is not None else f1.cam_R.T @ f2.cam_R)
            still = holds_centre(evidence)
            cam = pose(rot, f2.cam_t.copy() if still else 2 * f2.cam_t - f1.cam_t)
            cam[:3, :3] = project_to_so3(cam[:3, :3])
        else:
            cam = initial_camera(index, self._visible(fr, cont), last_cam)
        done = list(cont)
        for inp in new:
            recompute = len(self.frames) < 2 and fixed is None
            if fixed is not None and not self.world_defined:  # the fixed frame is the world
                self.world_defined = True
                self.world_frame0 = index
            if cam is None or not self.world_defined:
                R0, p0 = own_frame_trajectory(inp.ego[None])
                R, p = R0[0], p0[0]
                self.world_defined = True
                self.world_frame0 = index
                self.gauge_id = inp.track_id
                self.gauge_frame = index
                recompute = True
            else:
                R, p = _start_at(inp, cam @ pose(inp.cam_rot, inp.cam_pos))
            fr.people[inp.track_id] = _PersonFrame(inp, True, R, p, R.copy(), p.copy())
            done.append(inp.track_id)
            if recompute:
                cam = initial_camera(index, self._visible(fr, done), None)
        if cam is None:
            cam = DEFAULT_T_WORLD_CAM
        elif prev is not None and self.config.reentry_reanchor_deg > 0:
            # only where the camera is known without the people (a TF pose, or a measured
            # rotation about a held centre): otherwise the camera is itself a guess made from
            # them, and one person's camera-frame root through it says nothing new. A re-entry
            # on a frame without that waits for the next frame with it (while still visible).
            seen_again = {t for t in cont
                          if fr.people[t].inp.visible and not prev.people[t].inp.visible}
            self._reentry_pending = {t for t in self._reentry_pending | seen_again
                                     if t in fr.people and fr.people[t].inp.visible}
            if fixed is not None or (vo is not None and holds_centre(evidence)):
                self._reanchor_reentries(fr, [t for t in cont if t in self._reentry_pending],
                                         cam)
                self._reentry_pending = set()
        fr.cam_R, fr.cam_t = cam[:3, :3].copy(), cam[:3, 3].copy()
        self.frames.append(fr)
        if self.world_frame0 == index:
            self._backfill_before_world()

    # ------------------------------------------------------------------ hidden frames
    def _fit_velocity(self, k: int, track_id: str) -> FloatArray:
        """World xy velocity (m/s) of ``track_id`` at ``self.frames[k]``: the line fit of its
        current roots on the frames it was visible in over the ``hidden_velocity_span_s``
        before, within its segment, capped at ``hidden_max_speed``; zero with fewer than two.
        Hidden frames are left out: a re-anchored stretch (reentry_reanchor_deg) is bent onto
        the next observation and read 2.5 m/s against the walk's 0.8 on suite v2's orbit."""
        frames, span = self.frames, self.config.hidden_velocity_span_s
        t0 = frames[k].stamp_ns
        ts: list[float] = []
        xs: list[FloatArray] = []
        for j in range(k, -1, -1):
            q = frames[j].people.get(track_id)
            dt = (t0 - frames[j].stamp_ns) * 1e-9
            if q is None or dt > span + 1e-6:
                break
            if q.inp.visible:
                ts.append(-dt)
                xs.append(q.p[:2])
            if q.is_start:
                break
        v = np.zeros(2)
        if len(ts) >= 2:
            t = np.asarray(ts) - np.mean(ts)
            den = float(t @ t)
            if den > 0:
                v = t @ (np.stack(xs) - np.mean(xs, axis=0)) / den
        speed, cap = float(np.linalg.norm(v)), self.config.hidden_max_speed
        return v * (cap / speed) if speed > cap else v

    def _holds_motion(self, evidence: FrameEvidence) -> bool:
        """Whether CausalConfig.hidden_motion's held velocity applies on a frame with this camera
        evidence ("constant_velocity", and an absolute pose where hidden_motion_needs_pose)."""
        c = self.config
        return c.hidden_motion == "constant_velocity" and (
            not c.hidden_motion_needs_pose or absolute_pose(evidence) is not None)

    def _held_motion(
        self, inp: PersonFrameInput, prev_q: _PersonFrame, stamp_ns: int, evidence: FrameEvidence
    ) -> tuple[FloatArray, float, FloatArray] | None:
        """For a continuing person hidden in the frame being appended (camera ``evidence``),
        where :meth:`_holds_motion`: (velocity, heading, psi) carried from the frame before
        (hidden) or fitted at it (visible, or hidden with nothing carried); None to use stage
        III's."""
        if inp.visible or not self._holds_motion(evidence):
            return None
        if prev_q.hold_v is not None and not prev_q.inp.visible:
            v, h = prev_q.hold_v, prev_q.hold_h
        else:
            v, h = self._fit_velocity(len(self.frames) - 1, inp.track_id), float(heading(prev_q.R))
        dt = (stamp_ns - self.frames[-1].stamp_ns) * 1e-9
        return v, h, held_motion_psi(inp.ego, v, h, dt)

    def _refit_held_motion(self) -> None:
        """Before a solve: the uncommitted hidden frames' held motion from the current solution
        of the person's last visible frame, where it is still held (the windows refine it);
        a stretch whose last visible frame has left keeps what it carries."""
        if self.config.hidden_motion != "constant_velocity":
            return
        state: dict[str, int | tuple[FloatArray, float]] = {}  # last visible k, or the motion
        frames = self.frames
        for k, f in enumerate(frames):
            for tid, q in f.people.items():
                if q.inp.visible or q.is_start:
                    state[tid] = k
                    continue
                st = state.get(tid)
                if isinstance(st, int):
                    st = (self._fit_velocity(st, tid), float(heading(frames[st].people[tid].R)))
                elif st is None:  # its last visible frame has left: keep what it carries
                    if q.hold_v is not None:
                        state[tid] = (q.hold_v, q.hold_h)
                    continue
                if f.index > self.last_committed and k > 0 and self._holds_motion(f.evidence):
                    dt = (f.stamp_ns - frames[k - 1].stamp_ns) * 1e-9
                    q.hold_v, q.hold_h = st
                    q.ego_model = held_motion_psi(q.inp.ego, st[0], st[1], dt)
                elif q.hold_v is not None:
                    st = (q.hold_v, q.hold_h)
                state[tid] = st

    def _reanchor_reentries(self, fr: _Frame, ids: list[str], cam: FloatArray) -> None:
        """CausalConfig.reentry_reanchor_deg: a continuing person of ``ids`` (seen again after
        hidden frames, in this frame or in the uncommitted frames just before it, and visible
        since), whose extrapolated root is off stage I's ray by more than the angle, is
        moved onto stage I's camera-frame root (xy and heading), with the frames they have
        been visible in since; the uncommitted hidden frames before that move by the same
        correction ramped from 0 after the last committed or visible frame, and E_reg's steps
        into them and into the first frame seen again weigh ``reentry_gap_reg_factor``, so the
        window bends the invented stretch into the observation. With no such hidden frame (lag
        0) the person starts a new segment here instead. Called only on frames whose camera
        comes from camera evidence."""
        cos_max = float(np.cos(np.radians(self.config.reentry_reanchor_deg)))
        c = cam[:3, 3]
        for tid in ids:
            q = fr.people[tid]
            W = cam @ pose(q.inp.cam_rot, q.inp.cam_pos)
            a, b = q.p - c, W[:3, 3] - c
            na, nb = float(np.linalg.norm(a)), float(np.linalg.norm(b))
            if na <= 0 or nb <= 0 or float(a @ b) >= cos_max * na * nb:
                continue
            self.reentry_reanchors += 1
            seen: list[_PersonFrame] = [q]  # since the re-entry, newest first
            gap: list[_PersonFrame] = []  # the hidden stretch before it, newest first
            for f in reversed(self.frames):
                g = f.people.get(tid)
                if g is None or f.index <= self.last_committed or g.is_start:
                    break
                if g.inp.visible and gap:
                    break
                (seen if g.inp.visible else gap).append(g)
            if not gap:
                R, p = _start_at(q.inp, W)
                fr.people[tid] = _PersonFrame(q.inp, True, R, p, R.copy(), p.copy())
                continue
            if self._out_of_reach(tid, q, W, cam, len(seen) + len(gap), fr.stamp_ns):
                self._split(fr, tid, W)
                continue
            d = np.array([W[0, 3] - q.p[0], W[1, 3] - q.p[1], 0.0])
            dphi = float(heading(W[:3, :3]) - heading(q.R))
            dphi = (dphi + np.pi) % (2.0 * np.pi) - np.pi  # geometry.wrap_angle's atan2 moves the
            # last bits, and the fast-pan figures with them (7.84 -> 7.80 px median)
            n = len(gap) + 1
            factor = self.config.reentry_gap_reg_factor
            for k, g in enumerate(gap):
                u = (n - 1 - k) / n
                g.p = g.p + d * u
                g.R = np.asarray(rotation_z(np.asarray(dphi * u))) @ g.R
                g.reg_scale = factor
            turn = np.asarray(rotation_z(np.asarray(dphi)))
            for g in seen:
                g.p = g.p + d
                g.R = turn @ g.R
            seen[-1].reg_scale = factor

    def _out_of_reach(self, tid: str, q: _PersonFrame, W: FloatArray, cam: FloatArray,
                      back: int, stamp_ns: int) -> bool:  # fmt: skip
        """CausalConfig.reentry_reach_mps: whether ``tid``, seen again at ``stamp_ns`` (stage I's
        root through the camera ``cam``: ``W``), is out of walking reach of where they were
        last seen (:meth:`_last_seen`): no point of stage I's ray is in reach, or neither stage
        I's root nor the ray's point at the distance their image size gives is."""
        last = self._last_seen(tid, back)
        if last is None:
            return False
        L, t_last, z_last, kp_last = last
        reach = (self.config.reentry_reach_m
                 + self.config.reentry_reach_mps * max(stamp_ns - t_last, 0) * 1e-9)  # fmt: skip
        c = cam[:3, 3]
        ray = (W[:3, 3] - c) / np.linalg.norm(W[:3, 3] - c)

        def far(x: FloatArray) -> bool:
            return float(np.hypot(*(x[:2] - L[:2]))) > reach

        if far(c + ray * max(float((L - c) @ ray), 0.0)):  # the ray's point nearest L
            return True
        ratio = _size_ratio(kp_last, (q.inp.kp2d, q.inp.kp_conf))  # its size against L's
        return far(W[:3, 3]) and ratio is not None and far(
            c + ray * z_last * ratio / max(float(ray @ cam[:3, 2]), 0.05))

    def _split(self, fr: _Frame, tid: str, W: FloatArray) -> None:
        """CausalConfig.reentry_reach_mps: from this frame on, ``tid``'s inputs are a new person
        (id ``<stage I id>#<k>``, glamr_core.types.split_origin), placed at stage I's
        camera-frame root ``W`` like anyone seen for the first time; the old id's hidden stretch
        keeps its own path and ends before this frame."""
        orig = split_origin(tid)
        k = int(self.alias[orig].rpartition(SPLIT_SEPARATOR)[2]) + 1 if orig in self.alias else 1
        nid = f"{orig}{SPLIT_SEPARATOR}{k}"
        q = fr.people.pop(tid)
        inp = replace(q.inp, track_id=nid)
        R, p = _start_at(inp, W)
        fr.people[nid] = _PersonFrame(inp, True, R, p, R.copy(), p.copy())
        self.alias[orig] = nid
        self._reentry_pending.discard(tid)
        self.reentry_splits += 1

    def _last_seen(self, tid: str, back: int) -> _LastSeen | None:
        """Of the newest window frame ``back`` or more frames before the newest that ``tid`` was
        visible in (a re-entry's frames since and its hidden stretch come first;
        CausalConfig.reentry_reach_mps): the root position, the stamp, the root's depth in that
        frame's camera and the keypoints (2D, confidences). None if there is none in the
        window, or with the limit off."""
        if self.config.reentry_reach_mps <= 0:
            return None
        frames = list(self.frames)
        for f in reversed(frames[: max(len(frames) - back + 1, 0)]):
            g = f.people.get(tid)
            if g is not None and g.inp.visible:
                z = float((g.p - f.cam_t) @ f.cam_R[:, 2])
                return g.p.copy(), f.stamp_ns, z, (g.inp.kp2d, np.asarray(g.inp.kp_conf))
        return None

    # ------------------------------------------------------------------ solving
    def _solve(self, commit_upto: int | None = None) -> None:
        """Re-optimise the window; the root covariances are made for the frames the following
        commit hands out (index <= ``commit_upto``; None: every uncommitted frame)."""
        frames = list(self.frames)
        if not frames or frames[-1].index <= self.last_committed:
            return
        if self.world_frame0 < 0:
            return  # nobody seen yet: the camera keeps its default pose
        self._refit_held_motion()
        # frames before the world was defined: only while uncommitted (chained back from it by
        # _backfill_before_world, they follow its camera); once handed out they must not pull
        # it: their rotation was committed from the first few frames of people (kept as
        # anchors, tried: they froze the world's tilt there; a vtest bag without people on its
        # first 15 frames, 2.9 deg of pitch against 21, 212 px)
        frames = [f for f in frames
                  if f.index >= self.world_frame0 or f.index > self.last_committed]
        W = self.config.window
        n_fixed = 0 if len(frames) <= W else 2
        frames = frames[-(W + n_fixed) :]
        ids: list[str] = []
        for f in frames:
            ids.extend(i for i in f.people if i not in ids)
        P, T = len(ids), len(frames)
        if P == 0:
            return
        K = next(iter(frames[-1].people.values()), None)
        K_pts = (
            K.inp.points_local.shape[0]
            if K is not None
            else next(q for f in frames for q in f.people.values()).inp.points_local.shape[0]
        )
        S = len(SPHERE_JOINTS)
        col = {i: k for k, i in enumerate(ids)}
        cam_R = np.stack([f.cam_R for f in frames])
        cam_t = np.stack([f.cam_t for f in frames])
        anchored = np.array([f.committed_T is not None for f in frames], bool)
        a_cR, a_ct = cam_R.copy(), cam_t.copy()
        for ta in np.flatnonzero(anchored).tolist():
            cT = frames[ta].committed_T
            assert cT is not None
            a_cR[ta], a_ct[ta] = cT[:3, :3], cT[:3, 3]
        # every (person, frame) entry at once: one fancy assignment per array
        entries = [(col[i], t, i, q) for t, f in enumerate(frames) for i, q in f.people.items()]
        cs = np.array([e[0] for e in entries], np.int64)
        ts = np.array([e[1] for e in entries], np.int64)
        qs = [e[3] for e in entries]

        def dense(values: list[FloatArray], fill: FloatArray) -> FloatArray:
            out = np.broadcast_to(fill, (P, T, *fill.shape)).copy()
            if values:
                out[cs, ts] = np.stack(values)
            return out

        eye, z3 = np.eye(3), np.zeros(3)
        present = np.zeros((P, T), bool)
        present[cs, ts] = True
        visible = np.zeros((P, T), bool)
        visible[cs, ts] = [q.inp.visible for q in qs]
        is_start = np.zeros((P, T), bool)
        is_start[cs, ts] = [q.is_start for q in qs]
        reg_scale = np.ones((P, T))
        reg_scale[cs, ts] = [q.reg_scale for q in qs]
        root_R = dense([q.R for q in qs], eye)
        root_p = dense([q.p for q in qs], z3)
        prior_R = dense([q.prior_R for q in qs], eye)
        prior_p = dense([q.prior_p for q in qs], z3)
        pts = dense([q.inp.points_local for q in qs], np.zeros((K_pts, 3)))
        kp = dense([q.inp.kp2d for q in qs], np.zeros((K_pts, 2)))
        cf = dense([np.asarray(q.inp.kp_conf, dtype=np.float64) for q in qs], np.zeros(K_pts))
        conf = np.where(cf >= self.weights.kp_min_conf, cf, 0.0) * visible[..., None]
        hmr_R = dense([q.inp.cam_rot for q in qs], eye)
        hmr_p = dense([q.inp.cam_pos for q in qs], z3)
        ego = dense([q.ego for q in qs], np.zeros(11))
        sph = dense([q.inp.spheres_local for q in qs], np.zeros((S, 3)))
        gauge = np.zeros(P, bool)
        a_rR, a_rp = dense([], eye), dense([], z3)
        for c, t, i, q in entries:
            if q.is_start and i == self.gauge_id and frames[t].index == self.gauge_frame:
                gauge[c] = True
            if q.committed_R is not None and q.committed_p is not None:
                a_rR[c, t], a_rp[c, t] = q.committed_R, q.committed_p
        w = empty_window(P, T, K_pts)
        tt = torch.from_numpy
        w.intr = torch.tensor(
            [self.intrinsics.fx, self.intrinsics.fy, self.intrinsics.cx, self.intrinsics.cy],
            dtype=torch.float64,
        )
        w.cam_R, w.cam_t, w.root_R, w.root_p = tt(cam_R), tt(cam_t), tt(root_R), tt(root_p)
        w.prior_R, w.prior_p = tt(prior_R), tt(prior_p)
        w.present, w.visible, w.is_start = tt(present), tt(visible), tt(is_start)
        if (reg_scale != 1.0).any():
            w.reg_scale = tt(reg_scale)
        w.pts, w.kp, w.conf = tt(pts), tt(kp), tt(conf)
        w.hmr_R, w.hmr_p, w.ego, w.spheres = tt(hmr_R), tt(hmr_p), tt(ego), tt(sph)
        w.gauge = tt(gauge)
        w.n_fixed = n_fixed
        w.anchored = tt(anchored)
        w.anchor_cam_R, w.anchor_cam_t = tt(a_cR), tt(a_ct)
        w.anchor_root_R, w.anchor_root_p = tt(a_rR), tt(a_rp)
        w.camera_evidence = [f.evidence for f in frames]  # frames are consecutive
        weights = self.weights
        if self._weights_posed is not None and all(
                absolute_pose(f.evidence) is not None for f in frames):  # fmt: skip
            weights = self._weights_posed
        stats = solve_window(w, weights, self.config.solver, self.config.anchor_weight)
        self.stats.append(stats)
        cov: dict[tuple[int, int], FloatArray] = {}
        upto = frames[-1].index if commit_upto is None else commit_upto
        if stats.normal is not None:  # the frames about to be committed (outputs never change)
            with blas_limit(self.config.solver.blas_threads):
                cov = root_position_covariances(stats.normal, [
                    (col[i], t) for t in range(n_fixed, T)
                    if self.last_committed < frames[t].index <= upto
                    for i in frames[t].people])  # fmt: skip
            stats.normal = None  # the band is not kept with the statistics
        cR, ct, rR, rp = w.cam_R.numpy(), w.cam_t.numpy(), w.root_R.numpy(), w.root_p.numpy()
        for t in range(n_fixed, T):
            f = frames[t]
            f.cam_R, f.cam_t = cR[t].copy(), ct[t].copy()
            for i, q in f.people.items():
                q.R, q.p = rR[col[i], t].copy(), rp[col[i], t].copy()
                q.cov = cov.get((col[i], t), q.cov)

    def _velocity(self, k: int, track_id: str) -> FloatArray:
        """Velocity of ``track_id`` at ``self.frames[k]`` from what the smoother holds now:
        committed positions before it, the current solution after it (up to the newest frame),
        within the person's current segment (central_velocity)."""
        n = VELOCITY_HALF_SPAN
        frames = self.frames
        lo = k
        while lo > k - n and lo > 0 and track_id in frames[lo - 1].people \
                and not frames[lo].people[track_id].is_start:  # fmt: skip
            lo -= 1
        hi = k
        while hi < k + n and hi + 1 < len(frames) and track_id in frames[hi + 1].people \
                and not frames[hi + 1].people[track_id].is_start:  # fmt: skip
            hi += 1
        qs = [frames[j].people[track_id] for j in range(lo, hi + 1)]
        p = np.stack([q.committed_p if q.committed_p is not None else q.p for q in qs])
        return central_velocity(p, [frames[j].stamp_ns for j in range(lo, hi + 1)], k - lo, n)

    def _measured_rotation(self, k: int, prev_solved_R: FloatArray | None) -> FloatArray | None:
        """The committed rotation of ``self.frames[k]`` by its measured rotation
        (CausalConfig.commit_measured_rotation), or None to keep the solve's: no measurement,
        the previous frame not committed, an absolute pose, or the solve kept the relative
        rotation more than ``vo_sigma`` (6D) off the measurement (the robust kernel's call).
        ``prev_solved_R``: the previous frame's solved rotation, where this commit replaced it."""
        f = self.frames[k]
        D = relative_rotation(f.evidence)
        off_switch = not self.config.commit_measured_rotation or self.weights.lambda_vo <= 0
        if off_switch or D is None or k == 0 or absolute_pose(f.evidence) is not None:
            return None
        prev = self.frames[k - 1]
        if prev.committed_T is None or prev.index != f.index - 1 or f.index == self.world_frame0:
            return None  # (nor from a frame before the world: that chain was nobody's)
        R_prev = prev.cam_R if prev_solved_R is None else prev_solved_R
        off = matrix_to_rot6d(R_prev.T @ f.cam_R) - matrix_to_rot6d(D)
        sigma = self.weights.vo_sigma
        if sigma is not None and float(np.abs(off).max()) > sigma:
            return None
        return project_to_so3(prev.committed_T[:3, :3] @ D)

    def _backfill_before_world(self) -> None:
        """When the world has just been defined (at the newest frame, ``world_frame0``): the
        cameras of the uncommitted frames before it (nobody seen yet, so nothing placed them)
        are chained back from its camera through each frame's measured rotation (held where
        there is none), the centre held; until committed the windows solve them with the rest
        (E_vo ties them to the world). Without this they kept the default pose turned by the
        measurements, and the camera jumped by the first person's placement (54 deg and 9 m
        on a vtest bag whose first person appears on frame 6)."""
        R, c = self.frames[-1].cam_R, self.frames[-1].cam_t
        for k in range(len(self.frames) - 2, -1, -1):
            f = self.frames[k]
            if f.index <= self.last_committed:
                break
            vo = relative_rotation(self.frames[k + 1].evidence)
            R = np.asarray(project_to_so3(R @ vo.T)) if vo is not None else R
            f.cam_R, f.cam_t = R.copy(), c.copy()

    def _commit(self, upto: int) -> list[CommittedFrame]:
        out = []
        solved: FloatArray | None = None  # the previous frame's solved rotation, if replaced
        for k, f in enumerate(self.frames):
            if self.last_committed < f.index <= upto:
                R_m = self._measured_rotation(k, solved)
                solved = None
                if R_m is not None:
                    solved, f.cam_R = f.cam_R, R_m
                f.committed_T = pose(f.cam_R, f.cam_t)
                for q in f.people.values():
                    q.committed_R, q.committed_p = q.R.copy(), q.p.copy()
                out.append(
                    CommittedFrame(
                        f.index, f.stamp_ns, pose(f.cam_R, f.cam_t),
                        [CommittedPerson(i, q.inp.visible, q.R.copy(), q.p.copy(), q.inp.payload,
                                         self._velocity(k, i), q.cov)
                         for i, q in f.people.items()],
                    )
                )  # fmt: skip
        if out:
            self.last_committed = out[-1].index
        keep = self.config.window + 2
        while len(self.frames) > keep and self.frames[0].index <= self.last_committed:
            self.frames.popleft()
        return out

    # ------------------------------------------------------------------ public API
    def amend_evidence(self, index: int, items: FrameEvidence) -> bool:
        """Add camera evidence to frame ``index`` after its step, while it is in the window and
        not committed (e.g. the rotation of a bridged gap, known one or more frames later).
        Returns whether it was added (committed frames never change)."""
        if index <= self.last_committed:
            return False
        for f in self.frames:
            if f.index == index:
                f.evidence = tuple(f.evidence) + tuple(items)
                return True
        return False

    def step(self, index: int, stamp_ns: int, people: list[PersonFrameInput],
             evidence: Sequence[CameraEvidence] = ()) -> list[CommittedFrame]:  # fmt: skip
        """Add frame ``index`` (must be newest + 1); return the frames committed by it.

        ``evidence``: the frame's camera evidence (glamr_core.optimizer.evidence, e.g. the
        measured rotation since frame ``index - 1``), for its energy terms and the warm
        start."""
        if self.newest >= 0 and index != self.newest + 1:
            from glamr_core.errors import InputDataError

            raise InputDataError(
                f"CausalOptimizer.step expects frame {self.newest + 1}, got {index}: feed every "
                "frame in order (an empty people list for frames without anyone)"
            )
        if self.alias:
            people = [replace(p, track_id=self.alias[p.track_id]) if p.track_id in self.alias
                      else p for p in people]  # fmt: skip
        self._append(index, stamp_ns, people, tuple(evidence))
        self.newest = index
        self.since_solve += 1
        if self.since_solve >= self.config.stride:
            self.since_solve = 0
            upto = self._commit_upto(index - self.config.lag)
            self._solve(upto)
            return self._commit(upto)
        return []

    def _commit_upto(self, upto: int) -> int:
        """The last frame to commit now, normally ``upto`` (newest - lag). Frames before the
        world was defined that are still uncommitted wait for the world's first frame to be
        due (at most lag + stride frames longer, once, at the start of a stream): committed
        earlier, from the first few frames of people, they fixed a camera the next solves
        refined, and the path jumped there (a vtest bag with nobody on its first 6 frames:
        4.3 deg and 0.7 m between frames 4 and 5)."""
        w = self.world_frame0
        if w > 0 and upto < w and self.last_committed < w - 1:
            return self.last_committed
        return upto

    def finish(self) -> list[CommittedFrame]:
        """End of stream: solve the uncommitted frames once more and commit them all."""
        if self.newest > self.last_committed:
            self._solve()
        self.since_solve = 0
        return self._commit(self.newest)

    def frames_until_solve(self) -> int:
        """How many more step() calls until the next solve (>= 1)."""
        return self.config.stride - self.since_solve

    def state_size(self) -> int:
        """Frames currently held (bounded by max(window, L + S + ...))."""
        return len(self.frames)
