"""Figures a user reads to judge a run on real footage, without ground truth (``glamr run``'s
summary.json, ``world`` section), nothing ROS:

- the camera centre's largest distance from its start (and its path length);
- the final output reprojected into the image against stage I's own 2D keypoints (median / p90
  pixels; keypoints with confidence >= 0.3, shoulders to ankles; people observed in the frame);
- observed person-frames whose committed body sits more than half its box height (median
  keypoint) from its own 2D keypoints, and their tracks (``off_evidence``: typically a track
  seen on one or two frames, cut by the image border, whose depth stage I could not judge);
- the farthest observed person from the camera (pelvis to camera centre);
- a ground plane fit to the observed people's feet (the lowest foot joint of each observed
  person-frame, robust least squares) and the p95 of those joints' distance from it;
- the scene's scale against stage I's: the camera's height above that plane and its pitch
  (positive: looking down) / roll (medians over the frames), beside the same from stage I
  alone (a plane fit to stage I's camera-frame feet: per observed person-frame the foot
  joint lowest in the image), and the committed people's depth in the camera over stage I's
  (observed person-frames; 1 = the world keeps stage I's scale; independent of the camera's
  pose);
- frames without an image rotation measurement (stage I's /glamr/camera_motion ``valid``
  false, the first frame not counted) and bridged measurements;
- the people's speed between consecutive output frames (pelvis, observed or not): p99, the
  fastest step with its track and frame, the steps faster than a person runs (``FAST_MPS``;
  at 10 fps far people's depth noise reaches it) and the jumps: those steps that are also
  longer than ``JUMP_M``, typically a hidden person handed back far away by stage I's
  re-identification, or two commit strides that planned a hidden stretch differently.
"""

from __future__ import annotations

import contextlib
import itertools
from collections.abc import Iterator, Mapping, Sequence
from typing import Any

import numpy as np
import numpy.typing as npt

from glamr_core.keypoints import keypoint_names, smpl_to_keypoints
from glamr_core.types import (
    CameraDelta,
    CameraIntrinsics,
    FrameObservations,
    FrameWorldPoses,
    HumanPose,
    KeypointFormat,
    PersonObservation,
    split_origin,
)

FloatArray = npt.NDArray[np.float64]

SHOULDERS_TO_ANKLES: tuple[str, ...] = tuple(
    f"{s}_{j}" for j in ("shoulder", "elbow", "wrist", "hip", "knee", "ankle")
    for s in ("left", "right")
)  # fmt: skip
"""The keypoints the reprojection figure compares (present in every 2D keypoint set)."""
FOOT_JOINTS: tuple[int, ...] = (7, 8, 10, 11)
"""SMPL-24 ankles and feet: a person-frame's lowest of them is its foot on the ground."""
MIN_CONFIDENCE = 0.3


def camera_centre_travel(frames: Sequence[FrameWorldPoses]) -> dict[str, float]:
    """Largest and final distance of the camera centre from its first position, path length (m)."""
    if not frames:
        return {}
    c = np.array([np.asarray(f.T_world_cam, np.float64)[:3, 3] for f in frames])
    d = np.linalg.norm(c - c[0], axis=1)
    return {"max_from_start_m": float(d.max()), "final_from_start_m": float(d[-1]),
            "path_length_m": float(np.linalg.norm(np.diff(c, axis=0), axis=1).sum())}  # fmt: skip


def _observed_pairs(frames: Sequence[FrameWorldPoses], observations: Sequence[FrameObservations]
                    ) -> Iterator[tuple[FrameWorldPoses, FrameObservations, HumanPose,
                                        PersonObservation]]:  # fmt: skip
    """(frame, its stage I observations, committed person, stage I's person) for every person
    observed in a committed frame and seen by stage I in it."""
    by_stamp = {o.stamp_ns: o for o in observations}
    for f in frames:
        fo = by_stamp.get(f.stamp_ns)
        if fo is None:
            continue
        seen = {q.track_id: q for q in fo.people if q.visible}
        for hp in f.humans:
            q = seen.get(split_origin(hp.track_id))
            if q is not None and hp.observed:
                yield f, fo, hp, q


_SELECTION: dict[KeypointFormat, tuple[list[int], FloatArray | None]] = {}


def _selection(fmt: KeypointFormat) -> tuple[list[int], FloatArray | None]:
    """The :data:`SHOULDERS_TO_ANKLES` rows of keypoint set ``fmt``, and the (n, 24) matrix
    taking SMPL joints to them when keypoints.smpl_to_keypoints is linear in the joints for
    them (checked on random joints; None: call it). 0.2 ms -> microseconds per person-frame:
    stage IV computes this for every observed person it publishes (confidence_fit)."""
    if fmt not in _SELECTION:
        names = keypoint_names(fmt)
        idx = [names.index(n) for n in SHOULDERS_TO_ANKLES if n in names]

        def f(J: FloatArray) -> FloatArray:
            return np.asarray(smpl_to_keypoints(fmt, J), np.float64)[idx]

        M = np.stack([f(np.repeat(np.eye(24)[:, j : j + 1], 3, 1))[:, 0] for j in range(24)], 1)
        J = np.random.default_rng(0).normal(size=(2, 24, 3)) * 5.0 + 3.0
        ok = all(np.allclose(M @ Ji, f(Ji), atol=1e-9) for Ji in J)
        _SELECTION[fmt] = (idx, M if ok else None)
    return _SELECTION[fmt]


def person_errors(joints: FloatArray, obs: PersonObservation, T_world_cam: FloatArray,
                  K: CameraIntrinsics, min_confidence: float = MIN_CONFIDENCE) -> FloatArray:
    """Pixel distances between one committed body's world joints (24, 3) projected through the
    committed camera and stage I's 2D keypoints of the same person and frame (keypoints of
    :data:`SHOULDERS_TO_ANKLES` with confidence >= ``min_confidence``; empty if none)."""
    T = np.asarray(T_world_cam, np.float64)
    fmt = KeypointFormat(obs.keypoint_format)
    idx, M = _selection(fmt)
    J = np.asarray(joints, np.float64)
    kp = M @ J if M is not None else np.asarray(smpl_to_keypoints(fmt, J))[idx]
    xc = (kp - T[:3, 3]) @ T[:3, :3]  # world -> camera: R^T (X - c)
    z = xc[:, 2]
    det = np.asarray(obs.keypoints_2d, np.float64)[idx]
    ok = (det[:, 2] >= min_confidence) & (z > 1e-6)
    u = K.fx * xc[ok, 0] / z[ok] + K.cx
    v = K.fy * xc[ok, 1] / z[ok] + K.cy
    return np.asarray(np.hypot(u - det[ok, 0], v - det[ok, 1]), np.float64)


def off_evidence_share(joints: FloatArray, obs: PersonObservation, T_world_cam: FloatArray,
                       K: CameraIntrinsics) -> float | None:
    """How far one committed body sits from its own 2D keypoints: the median of
    :func:`person_errors` over the height of stage I's box (None without keypoints)."""
    e = person_errors(joints, obs, T_world_cam, K)
    if not len(e):
        return None
    box = np.asarray(obs.bbox, np.float64)
    return float(np.median(e)) / max(float(box[3] - box[1]), 1.0)


def reprojection_errors(frames: Sequence[FrameWorldPoses],
                        observations: Sequence[FrameObservations],
                        min_confidence: float = MIN_CONFIDENCE) -> FloatArray:  # fmt: skip
    """Pixel distances between the committed world bodies projected through the committed
    camera and stage I's 2D keypoints of the same frame and person (observed people only,
    keypoints of :data:`SHOULDERS_TO_ANKLES` with confidence >= ``min_confidence``)."""
    out = [person_errors(h.joints, p, f.T_world_cam, o.intrinsics, min_confidence)
           for f, o, h, p in _observed_pairs(frames, observations)]  # fmt: skip
    out = [e for e in out if len(e)]
    return np.concatenate(out) if out else np.zeros(0)


OFF_EVIDENCE_SHARE = 0.5
"""An observed person-frame whose committed body is farther than this share of its box height
(median keypoint) from its own 2D keypoints is counted in ``world.off_evidence``."""


def off_evidence(frames: Sequence[FrameWorldPoses], observations: Sequence[FrameObservations]
                 ) -> dict[str, Any]:  # fmt: skip
    """Observed person-frames placed off their own evidence (:data:`OFF_EVIDENCE_SHARE`), and
    their tracks."""
    bad: dict[str, int] = {}
    n = 0
    for f, o, h, p in _observed_pairs(frames, observations):
        share = off_evidence_share(h.joints, p, f.T_world_cam, o.intrinsics)
        if share is None:
            continue
        n += 1
        if share > OFF_EVIDENCE_SHARE:
            bad[h.track_id] = bad.get(h.track_id, 0) + 1
    return {"person_frames": sum(bad.values()), "of": n, "share_of_box_height": OFF_EVIDENCE_SHARE,
            "tracks": dict(sorted(bad.items()))}


def person_distances(frames: Sequence[FrameWorldPoses]) -> FloatArray:
    """Distance (m) from the camera centre to each observed person's pelvis, every frame."""
    d = [np.linalg.norm(np.asarray(h.root_position, np.float64)
                        - np.asarray(f.T_world_cam, np.float64)[:3, 3])
         for f in frames for h in f.humans if h.observed]  # fmt: skip
    return np.asarray(d, np.float64)


FAST_MPS = 12.0
"""A sprinter's top speed (m/s): a pelvis faster than this between two output frames is noise
or a jump, not a motion."""
JUMP_M = 3.0
"""A step faster than ``FAST_MPS`` and longer than this (m) is a jump: far beyond the depth
noise of a person 30 m away (about 1 m per frame on the demo bag)."""


def person_speeds(frames: Sequence[FrameWorldPoses]) -> dict[str, Any]:
    """Pelvis speed (m/s) of each person between consecutive output frames in which it appears
    (by header stamp): p99, the fastest step (its track, the frame it ends on, metres moved,
    seconds), the number of steps faster than ``FAST_MPS`` and of jumps (also longer than
    ``JUMP_M``)."""
    speeds: list[float] = []
    fastest: dict[str, Any] = {"mps": None, "track": None, "frame": None, "step_m": None,
                               "dt_s": None}  # fmt: skip
    fast = jumps = 0
    for a, b in itertools.pairwise(frames):
        dt = (b.stamp_ns - a.stamp_ns) * 1e-9
        if dt <= 0:
            continue
        prev = {h.track_id: np.asarray(h.root_position, np.float64) for h in a.humans}
        for h in b.humans:
            if h.track_id not in prev:
                continue
            step = float(np.linalg.norm(np.asarray(h.root_position, np.float64) - prev[h.track_id]))
            if not np.isfinite(step):
                continue
            v = step / dt
            speeds.append(v)
            fast += v > FAST_MPS
            jumps += v > FAST_MPS and step > JUMP_M
            if fastest["mps"] is None or v > fastest["mps"]:
                fastest = {"mps": v, "track": h.track_id, "frame": int(b.frame_index),
                           "step_m": step, "dt_s": dt}  # fmt: skip
    x = np.asarray(speeds, np.float64)
    return {"p99": _pct(x, 99), "fastest": fastest, "steps_faster_than_limit": int(fast),
            "jumps": int(jumps), "steps": len(x), "limit_mps": FAST_MPS,
            "jump_m": JUMP_M}  # fmt: skip


def lowest_feet(frames: Sequence[FrameWorldPoses]) -> FloatArray:
    """(n, 3): per observed person-frame, its lowest ankle / foot joint (world z up)."""
    pts = []
    for f in frames:
        for h in f.humans:
            if h.observed:
                j = np.asarray(h.joints, np.float64)[list(FOOT_JOINTS)]
                pts.append(j[int(np.argmin(j[:, 2]))])
    return np.asarray(pts, np.float64).reshape(-1, 3)


def fit_ground_plane(points: FloatArray, iterations: int = 10) -> tuple[FloatArray, float]:
    """A plane n . x = d (unit n, n_z > 0) through (n, 3) points, robustly: least squares,
    then repeatedly refit on the points within max(3 x 1.4826 MAD, 2 cm) of it. Needs >= 3
    points (fewer: the level plane z = median)."""
    P = np.asarray(points, np.float64)
    if len(P) < 3:
        z0 = float(np.median(P[:, 2])) if len(P) else 0.0
        return np.array([0.0, 0.0, 1.0]), z0
    keep = np.ones(len(P), bool)
    n, d = np.array([0.0, 0.0, 1.0]), float(np.median(P[:, 2]))
    for _ in range(iterations):
        Q = P[keep]
        if len(Q) < 3:
            break
        m = Q.mean(0)
        _, _, Vt = np.linalg.svd(Q - m, full_matrices=False)
        n = Vt[2] if Vt[2, 2] >= 0 else -Vt[2]
        d = float(n @ m)
        r = P @ n - d
        mad = 1.4826 * float(np.median(np.abs(r - np.median(r))))
        new = np.abs(r) <= max(3.0 * mad, 0.02)
        if (new == keep).all():
            break
        keep = new
    return n, d


def _tilt_deg(up_cam: FloatArray) -> tuple[float, float]:
    """Pitch (positive: looking down) and roll of a camera, degrees, from the world's up
    direction in its frame (x right, y down, z forward)."""
    fwd, right, up = float(up_cam[2]), float(up_cam[0]), -float(up_cam[1])
    return float(np.degrees(np.arctan2(-fwd, up))), float(np.degrees(np.arctan2(right, up)))


def scene_scale(frames: Sequence[FrameWorldPoses], observations: Sequence[FrameObservations],
                ground: tuple[FloatArray, float] | None = None) -> dict[str, Any]:  # fmt: skip
    """The committed camera's height / pitch / roll over the people's ground, the same from
    stage I's camera-frame feet alone, and the committed depth over stage I's (module doc).
    ``ground``: the people's ground plane (n, d) when the caller has fitted it already
    (:func:`fit_ground_plane` of :func:`lowest_feet`, 3 points or more)."""
    feet = []
    for o in observations:
        for p in o.people:
            j = np.asarray(p.joints_3d, np.float64)[list(FOOT_JOINTS)]
            if p.visible and np.isfinite(j).all() and np.abs(j).sum() > 0:
                feet.append(j[int(np.argmax(j[:, 1]))])
    stage1: dict[str, float | None] = {"camera_height_m": None, "camera_pitch_deg": None,
                                       "camera_roll_deg": None}  # fmt: skip
    if len(feet) >= 3:
        Fc = np.asarray(feet)
        n_q, d = fit_ground_plane(np.c_[Fc[:, 0], Fc[:, 2], -Fc[:, 1]])  # (x, forward, up)
        up = np.array([n_q[0], -n_q[2], n_q[1]])  # back to camera axes
        pitch, roll = _tilt_deg(up)
        stage1 = {"camera_height_m": float(-d), "camera_pitch_deg": pitch,
                  "camera_roll_deg": roll}  # fmt: skip
    if ground is None:
        wf = lowest_feet(frames)
        ground = fit_ground_plane(wf) if len(wf) >= 3 else None
    committed: dict[str, float | None] = {"camera_height_m": None, "camera_pitch_deg": None,
                                          "camera_roll_deg": None}  # fmt: skip
    if ground is not None and frames:
        n_w, d_w = ground
        Ts = np.array([np.asarray(f.T_world_cam, np.float64) for f in frames])
        h = Ts[:, :3, 3] @ n_w - d_w
        tilts = np.array([_tilt_deg(T[:3, :3].T @ n_w) for T in Ts])
        committed = {"camera_height_m": float(np.median(h)),
                     "camera_pitch_deg": float(np.median(tilts[:, 0])),
                     "camera_roll_deg": float(np.median(tilts[:, 1]))}  # fmt: skip
    ratio = []
    for f, _, hp, q in _observed_pairs(frames, observations):
        if float(q.root_position[2]) > 0:
            T = np.asarray(f.T_world_cam, np.float64)
            z = float((np.asarray(hp.root_position, np.float64) - T[:3, 3]) @ T[:3, 2])
            ratio.append(z / float(q.root_position[2]))
    r = np.asarray(ratio, np.float64)
    return {"committed": committed, "stage1": stage1,
            "depth_vs_stage1": {"median": _pct(r, 50), "p10": _pct(r, 10), "p90": _pct(r, 90),
                                "person_frames": len(r)}}  # fmt: skip


def _pct(x: FloatArray, q: float) -> float | None:
    return float(np.percentile(x, q)) if len(x) else None


def camera_motion_counts(deltas: Mapping[int, CameraDelta | None]) -> dict[str, int]:
    """From stage I's measurements by stamp: frames without one (the first frame not counted),
    measurements across a gap (relative to an image before the previous one), verdicts."""
    stamps = sorted(deltas)
    missing = sum(1 for s in stamps[1:] if deltas[s] is None)
    bridged = sum(1 for i, s in enumerate(stamps) if i > 0 and (d := deltas[s]) is not None
                  and d.prev_stamp_ns != stamps[i - 1])  # fmt: skip
    verdicts = [d.centre for d in deltas.values() if d is not None]
    return {"frames": len(stamps), "frames_without_measurement": missing, "bridged": bridged,
            "centre_still": verdicts.count("still"), "centre_moved": verdicts.count("moved"),
            "centre_unknown": verdicts.count("unknown")}  # fmt: skip


def world_figures(frames: Sequence[FrameWorldPoses], observations: Sequence[FrameObservations],
                  deltas: Mapping[int, CameraDelta | None] | None = None
                  ) -> dict[str, Any]:  # fmt: skip
    """The figures of the module docstring as a JSON-ready dict."""
    err = reprojection_errors(frames, observations)
    dist = person_distances(frames)
    feet = lowest_feet(frames)
    n, d = fit_ground_plane(feet)
    h = np.abs(feet @ n - d) if len(feet) else np.zeros(0)
    out: dict[str, Any] = {
        "camera_centre": camera_centre_travel(frames),
        "reprojection_px": {"median": _pct(err, 50), "p90": _pct(err, 90),
                            "keypoints": len(err),
                            "min_confidence": MIN_CONFIDENCE,
                            "joints": "shoulders to ankles"},
        "person_distance_m": {"max": float(dist.max()) if len(dist) else None,
                              "p95": _pct(dist, 95), "median": _pct(dist, 50)},
        "ground": {"normal": [float(x) for x in n], "offset_m": d,
                   "lowest_foot_distance_m": {"median": _pct(h, 50), "p95": _pct(h, 95),
                                              "person_frames": len(h)}},
    }  # fmt: skip
    out["off_evidence"] = off_evidence(frames, observations)
    out["person_speed_mps"] = person_speeds(frames)
    out["scene_scale"] = scene_scale(frames, observations, (n, d) if len(feet) >= 3 else None)
    if deltas is not None:
        out["camera_motion"] = camera_motion_counts(deltas)
    return out


Stage1Record = tuple[list[FrameObservations], dict[int, CameraDelta | None]]
"""Stage I's observations and its camera measurements by stamp."""


def stage1_from_bag(path: Any) -> Stage1Record | None:
    """Stage I's observations and camera measurements recorded in a bag (a ``glamr run``
    outputs bag, or an observation-level bag); None when it has no /glamr/observations.
    Messages that do not decode (a corrupt input, which the stages rejected and counted) are
    left out: these figures describe what was usable."""
    from glamr_core import bagio
    from glamr_core.errors import GlamrError

    with bagio.opened(path) as r:
        if "/glamr/observations" not in r.topics:
            return None

        def decoded(topic: str) -> list[Any]:
            out = []
            for m in r.messages([topic]) if topic in r.topics else ():
                with contextlib.suppress(GlamrError):
                    out.append(r.deserialize(m))
            return out

        return stage1_from_msgs(decoded("/glamr/observations"), decoded("/glamr/camera_motion"))


def stage1_from_msgs(obs_msgs: Sequence[Any], camera_motion_msgs: Sequence[Any]) -> Stage1Record:
    """:data:`Stage1Record` from PersonObservationArray and CameraMotion messages; messages
    that do not convert are left out (see :func:`stage1_from_bag`)."""
    from glamr_core import msgconv
    from glamr_core.errors import GlamrError

    obs = []
    for msg in obs_msgs:
        with contextlib.suppress(GlamrError):
            obs.append(msgconv.msg_to_observations(msg))
    deltas: dict[int, CameraDelta | None] = {}
    for msg in camera_motion_msgs:
        with contextlib.suppress(GlamrError):
            deltas[msgconv.stamp_ns_of(msg)] = msgconv.msg_to_camera_delta(msg)
    return obs, deltas


def figures_from_bags(frames: Sequence[FrameWorldPoses], bags: Sequence[Any]) -> dict[str, Any]:
    """:func:`world_figures` with stage I's output from the first of ``bags`` that has it
    (without any: the camera and ground figures only)."""
    from pathlib import Path

    from glamr_core.bagio import BagReader

    for b in bags:
        if not isinstance(b, BagReader) and not Path(b).exists():
            continue
        if (got := stage1_from_bag(b)) is not None:
            obs, deltas = got
            return world_figures(frames, obs, deltas or None)
    return world_figures(frames, [], None)


PITCH_WARN_DEG = 10.0
"""The committed camera's pitch over the people's ground and stage I's estimate from its
people's feet may differ by this much before :func:`warnings` calls the world inconsistent with
the image (the bags of docs/optimizer.md, session 20, differ by 0.1-7.0 deg)."""
HEIGHT_WARN_RATIO = 2.0
"""The same for the camera's height (a factor either way; those bags: 1.0-1.6)."""
REPROJECTION_WARN_PX = 20.0
"""And for the final bodies' median reprojection against stage I's keypoints (those bags:
3.9-12 px)."""


def warnings(w: Mapping[str, Any], tf: bool = False) -> list[str]:
    """What a user should check before trusting a run's world (:func:`world_figures`' dict):
    the committed camera's height or pitch far from what stage I's people say, or the bodies
    far from their keypoints. ``tf``: the camera came from TF (stage IV trusts it over the
    people), so the hint names the camera mount."""
    out = []
    hint = (" The camera came from TF, which stage IV trusts over the image: check the camera's "
            "mount in the TF tree (its height and pitch above the floor; for `glamr make-bag "
            "--tf` bags, --tf-height and --tf-pitch)." if tf else "")  # fmt: skip
    sc = w.get("scene_scale") or {}
    c, s1 = sc.get("committed") or {}, sc.get("stage1") or {}
    got = [c.get("camera_height_m"), s1.get("camera_height_m"), c.get("camera_pitch_deg"),
           s1.get("camera_pitch_deg")]
    vals = [float(v) for v in got if v is not None]
    if len(vals) == 4:
        ch, sh, cp, sp = vals
        ratio = max(ch, 1e-3) / max(sh, 1e-3)
        if abs(cp - sp) > PITCH_WARN_DEG or not 1 / HEIGHT_WARN_RATIO <= ratio <= HEIGHT_WARN_RATIO:
            out.append(f"the committed camera is {ch:.1f} m above the people's ground, pitched "
                       f"down {cp:.1f} deg, but stage I's people put it at {sh:.1f} m, "
                       f"{sp:.1f} deg." + hint)  # fmt: skip
    rp = (w.get("reprojection_px") or {}).get("median")
    if rp is not None and rp > REPROJECTION_WARN_PX:
        out.append(f"the final bodies are {rp:.0f} px (median) from stage I's keypoints: the "
                   "world does not match the image." + ("" if out else hint))  # fmt: skip
    speed = w.get("person_speed_mps") or {}
    if speed.get("jumps"):
        f = speed["fastest"]
        out.append(f"person {f['track']} jumps {f['step_m']:.1f} m in {f['dt_s']:.2f} s before "
                   f"frame {f['frame']} ({speed['jumps']} jumps over {speed['jump_m']:.0f} m "
                   f"faster than {speed['limit_mps']:.0f} m/s in the output): usually a hidden "
                   "person handed back far away by stage I's re-identification; do not trust "
                   "that track's path there.")  # fmt: skip
    return out


def figures_line(w: Mapping[str, Any]) -> str:
    """One line of the main figures for a terminal."""
    def f(x: Any, fmt: str = ".2f") -> str:
        return "-" if x is None else format(x, fmt)

    cc, rp = w.get("camera_centre", {}), w["reprojection_px"]
    s = (f"camera centre max {f(cc.get('max_from_start_m'))} m from start; reprojection vs "
         f"stage I median {f(rp['median'], '.1f')} / p90 {f(rp['p90'], '.1f')} px; farthest "
         f"person {f(w['person_distance_m']['max'], '.1f')} m; feet p95 "
         f"{f(w['ground']['lowest_foot_distance_m']['p95'])} m from the ground plane")  # fmt: skip
    sc = w.get("scene_scale")
    if sc is not None and sc["depth_vs_stage1"]["median"] is not None:
        c, s1 = sc["committed"], sc["stage1"]
        s += (f"; camera {f(c['camera_height_m'], '.1f')} m high, pitched down "
              f"{f(c['camera_pitch_deg'], '.1f')} deg (stage I: {f(s1['camera_height_m'], '.1f')}"
              f" m, {f(s1['camera_pitch_deg'], '.1f')} deg); depth "
              f"{f(sc['depth_vs_stage1']['median'])}x stage I's")  # fmt: skip
    if "camera_motion" in w:
        s += f"; {w['camera_motion']['frames_without_measurement']} frames without a rotation"
    off = w.get("off_evidence")
    if off and off["person_frames"]:
        s += (f"; {off['person_frames']} observed person-frames more than half their height off "
              f"their keypoints (tracks {', '.join(off['tracks'])}: their published confidence "
              "cut, optimizer.confidence_fit)")
    return s
