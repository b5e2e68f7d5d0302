"""Scoring world-frame results against ground truth: per person, per sequence, per suite.

Inputs are lists of :class:`glamr_core.types.FrameWorldPoses` (what a result bag's
/humans/global_poses + /glamr/camera_pose hold, or an in-process pipeline returns) and the
ground truth in the same type (a sequence bag's /gt/humans + /gt/camera_pose; ``observed`` =
the person was detected by stage I on that frame, which splits PA-MPJPE into visible and
invisible frames).

Matching: frames by header stamp (only committed result frames count; a stamp the ground truth
does not have is ignored), people by id. Metrics are computed per person on the frames where
both a prediction and the ground truth exist ("scored frames"; coverage = scored / ground-truth
frames, reported). Several result runs of the same sequence are samples: the invisible-frame
PA-MPJPE is then best-of-k (glamr_core.metrics.pa_mpjpe_split); all other metrics use the first.

Aggregation: a sequence's value of a metric is the mean over its people weighted by their
scored frames (visible / invisible frame counts for the PA split); the suite's the same over all
people of all sequences. Camera metrics are per sequence, weighted by frames.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from glamr_core import geometry as geo
from glamr_core import metrics as M
from glamr_core.errors import InputDataError
from glamr_core.types import FrameWorldPoses, split_origin

FloatArray = npt.NDArray[np.float64]

#: Mesh vertices of SMPL bodies for G-PVE: (body_pose (N, 23, 3), root_orient (N, 3),
#: root_position (N, 3) pelvis, betas (N, B)) -> vertices (N, V, 3), world.
VerticesFn = Callable[[FloatArray, FloatArray, FloatArray, FloatArray], FloatArray]

#: Metric keys, their column titles and units, in table order.
METRICS: tuple[tuple[str, str, str], ...] = (
    ("g_mpjpe", "G-MPJPE", "mm"),
    ("g_pve", "G-PVE", "mm"),
    ("w_mpjpe", "W-MPJPE-100", "mm"),
    ("wa_mpjpe", "WA-MPJPE-100", "mm"),
    ("pa_mpjpe_vis", "PA-MPJPE vis", "mm"),
    ("pa_mpjpe_inv", "PA-MPJPE inv", "mm"),
    ("accel", "Accel", "mm/f^2"),
    ("jitter", "Jitter", "10m/s^3"),
    ("foot_sliding", "FootSlide", "mm"),
    ("rte", "RTE", "%"),
    ("cam_rot", "Cam rot", "deg"),
    ("cam_trans", "Cam trans", "mm"),
    ("coverage", "Coverage", "%"),
    ("ms_per_frame", "Time", "ms/frame"),
)
_SEQUENCE_KEYS = ("cam_rot", "cam_trans", "ms_per_frame")
_PERSON_KEYS = tuple(k for k, _t, _u in METRICS if k not in _SEQUENCE_KEYS)


@dataclass
class PersonArrays:
    """One person's poses over the frames it is scored on (S frames)."""

    joints: FloatArray
    """(S, 24, 3) world."""
    root_position: FloatArray
    """(S, 3) pelvis, world."""
    root_orient: FloatArray
    """(S, 3) axis-angle, world."""
    body_pose: FloatArray
    """(S, 23, 3)."""
    betas: FloatArray
    """(S, B)."""
    observed: npt.NDArray[np.bool_]
    """(S,)."""


@dataclass
class Score:
    """Metric values with the weights they aggregate with."""

    values: dict[str, float] = field(default_factory=dict)
    weights: dict[str, float] = field(default_factory=dict)

    def to_dict(self) -> dict[str, float | None]:
        """key -> value (None for NaN, JSON-friendly)."""
        return {k: (None if not np.isfinite(v) else float(v)) for k, v in self.values.items()}


@dataclass
class SequenceScore:
    """The score of one sequence."""

    name: str
    people: dict[str, Score]
    """Per person id."""
    missing_people: list[str]
    """Ground-truth ids the result never mentions (scored as coverage 0)."""
    extra_people: list[str]
    """Result ids with no ground truth (ignored)."""
    total: Score
    """People aggregated plus the camera metrics."""
    num_frames: int


def _index_frames(
    frames: Sequence[FrameWorldPoses], committed_only: bool
) -> dict[int, FrameWorldPoses]:
    out: dict[int, FrameWorldPoses] = {}
    for f in frames:
        if committed_only and not f.committed:
            continue
        out[int(f.stamp_ns)] = f
    return out


def _person_arrays(frames: Sequence[FrameWorldPoses], pid: str) -> tuple[list[int], PersonArrays]:
    stamps: list[int] = []
    rows = []
    for f in frames:
        for h in f.humans:
            if split_origin(h.track_id) == pid:  # a person stage IV split off is still theirs
                stamps.append(int(f.stamp_ns))
                rows.append(h)
                break
    if not rows:
        empty = np.zeros((0, 3))
        return [], PersonArrays(np.zeros((0, 24, 3)), empty, empty, np.zeros((0, 23, 3)),
                                np.zeros((0, 10)), np.zeros(0, dtype=bool))  # fmt: skip
    return stamps, PersonArrays(
        joints=np.stack([h.joints for h in rows]).astype(np.float64),
        root_position=np.stack([h.root_position for h in rows]).astype(np.float64),
        root_orient=np.stack([h.root_orient for h in rows]).astype(np.float64),
        body_pose=np.stack([h.body_pose for h in rows]).astype(np.float64),
        betas=np.stack([h.betas for h in rows]).astype(np.float64),
        observed=np.array([h.observed for h in rows], dtype=bool),
    )


def _take(a: PersonArrays, idx: npt.NDArray[np.int64]) -> PersonArrays:
    return PersonArrays(a.joints[idx], a.root_position[idx], a.root_orient[idx],
                        a.body_pose[idx], a.betas[idx], a.observed[idx])  # fmt: skip


def score_person(
    pred: PersonArrays,
    gt: PersonArrays,
    fps: float,
    samples: Sequence[PersonArrays] = (),
    vertices_fn: VerticesFn | None = None,
) -> Score:
    """All person metrics on aligned arrays (same S frames; ``gt.observed`` = visible).

    Args:
        pred: the prediction (first sample).
        gt: the ground truth.
        fps: frame rate.
        samples: further samples of the prediction (best-of-k for invisible frames).
        vertices_fn: mesh vertices for G-PVE (None: G-PVE is NaN).
    """
    S = len(gt.joints)
    v: dict[str, float] = {}
    w: dict[str, float] = {}
    nan = float("nan")
    if S == 0:
        return Score({k: nan for k in _PERSON_KEYS}, dict.fromkeys(_PERSON_KEYS, 0.0))
    h_pred = geo.heading(geo.axis_angle_to_matrix(pred.root_orient))
    h_gt = geo.heading(geo.axis_angle_to_matrix(gt.root_orient))
    v["g_mpjpe"] = M.g_mpjpe(pred.joints, gt.joints, pred.root_position, gt.root_position,
                             h_pred, h_gt, fps)  # fmt: skip
    if vertices_fn is not None:
        vp = vertices_fn(pred.body_pose, pred.root_orient, pred.root_position, pred.betas)
        vg = vertices_fn(gt.body_pose, gt.root_orient, gt.root_position, gt.betas)
        v["g_pve"] = M.g_mpjpe(vp, vg, pred.root_position, gt.root_position, h_pred, h_gt, fps)
    else:
        v["g_pve"] = nan
    v["w_mpjpe"] = M.w_mpjpe(pred.joints, gt.joints) if S >= 2 else nan
    v["wa_mpjpe"] = M.wa_mpjpe(pred.joints, gt.joints) if S >= 2 else nan
    stack = np.stack([pred.joints] + [s.joints for s in samples])
    vis, inv = M.pa_mpjpe_split(stack, gt.joints, gt.observed)
    v["pa_mpjpe_vis"], v["pa_mpjpe_inv"] = vis, inv
    v["accel"] = M.accel_error(pred.joints, gt.joints)
    v["jitter"] = M.jitter(pred.joints, fps)
    v["foot_sliding"] = M.foot_sliding(pred.joints, gt.joints)
    v["rte"] = M.rte(pred.root_position, gt.root_position) if S >= 2 else nan
    for k in v:
        w[k] = float(S)
    w["pa_mpjpe_vis"] = float(gt.observed.sum())
    w["pa_mpjpe_inv"] = float((~gt.observed).sum())
    return Score(v, w)


def _aggregate(scores: Sequence[Score], keys: Sequence[str]) -> Score:
    out = Score()
    for k in keys:
        vals = np.array([s.values.get(k, np.nan) for s in scores], dtype=np.float64)
        wts = np.array([s.weights.get(k, 0.0) for s in scores], dtype=np.float64)
        ok = np.isfinite(vals) & (wts > 0)
        out.values[k] = float(np.sum(vals[ok] * wts[ok]) / np.sum(wts[ok])) if ok.any() else np.nan
        out.weights[k] = float(np.sum(wts[ok]))
    return out


def score_sequence(
    name: str,
    results: Sequence[Sequence[FrameWorldPoses]],
    ground_truth: Sequence[FrameWorldPoses],
    fps: float,
    vertices_fn: VerticesFn | None = None,
) -> SequenceScore:
    """Score one sequence (module docstring).

    Args:
        name: sequence name for the table.
        results: one or more runs (samples) of the method, each a list of frames.
        ground_truth: the ground-truth frames.
        fps: frame rate.
        vertices_fn: for G-PVE.
    """
    if not results:
        raise InputDataError("score_sequence: give at least one result run")
    gt_by_stamp = _index_frames(ground_truth, committed_only=False)
    runs = [_index_frames(r, committed_only=True) for r in results]
    gt_stamps = sorted(gt_by_stamp)
    gt_frames = [gt_by_stamp[s] for s in gt_stamps]
    gt_ids = sorted({h.track_id for f in gt_frames for h in f.humans})
    res_ids = sorted({h.track_id for r in runs for f in r.values() for h in f.humans})
    people: dict[str, Score] = {}
    for pid in gt_ids:
        g_stamps, g = _person_arrays(gt_frames, pid)
        pred_lists = []
        for r in runs:
            frames = [r[s] for s in g_stamps if s in r]
            pred_lists.append(_person_arrays(frames, pid))
        common = set(g_stamps)
        for st, _a in pred_lists:
            common &= set(st)
        idx_g = np.array([i for i, s in enumerate(g_stamps) if s in common], dtype=np.int64)
        preds = []
        for st, a in pred_lists:
            pos = {s: i for i, s in enumerate(st)}
            preds.append(_take(a, np.array([pos[g_stamps[i]] for i in idx_g], dtype=np.int64)))
        sc = score_person(preds[0], _take(g, idx_g), fps, preds[1:], vertices_fn)
        sc.values["coverage"] = 100.0 * len(idx_g) / max(len(g_stamps), 1)
        sc.weights["coverage"] = float(len(g_stamps))
        people[pid] = sc
    total = _aggregate(list(people.values()), _PERSON_KEYS)
    first = runs[0]
    cam_stamps = [s for s in gt_stamps if s in first and np.isfinite(first[s].T_world_cam).all()]
    if cam_stamps:
        ce = M.camera_errors(
            np.stack([first[s].T_world_cam for s in cam_stamps]),
            np.stack([gt_by_stamp[s].T_world_cam for s in cam_stamps]),
        )
        total.values["cam_rot"], total.values["cam_trans"] = ce.rotation_deg, ce.translation_mm
    else:
        total.values["cam_rot"] = total.values["cam_trans"] = float("nan")
    total.weights["cam_rot"] = total.weights["cam_trans"] = float(len(cam_stamps))
    total.values["ms_per_frame"] = float("nan")  # set by whoever timed the method
    total.weights["ms_per_frame"] = float(len(gt_stamps))
    return SequenceScore(
        name=name,
        people=people,
        missing_people=[p for p in gt_ids if p not in res_ids],
        extra_people=[p for p in res_ids if p not in gt_ids],
        total=total,
        num_frames=len(gt_stamps),
    )


def aggregate_suite(scores: Sequence[SequenceScore]) -> Score:
    """Suite-level metrics: people of all sequences pooled; camera and timing per sequence,
    weighted by frames."""
    all_people = [p for s in scores for p in s.people.values()]
    total = _aggregate(all_people, _PERSON_KEYS)
    cam = _aggregate([s.total for s in scores], _SEQUENCE_KEYS)
    total.values.update(cam.values)
    total.weights.update(cam.weights)
    return total


def _fmt(v: float) -> str:
    if not np.isfinite(v):
        return "-"
    return f"{v:.1f}" if abs(v) >= 10 else f"{v:.2f}"


def table_markdown(rows: Sequence[tuple[str, Score]]) -> str:
    """A Markdown table: one row per (label, score), one column per metric."""
    head = "| sequence | " + " | ".join(f"{t} ({u})" for _k, t, u in METRICS) + " |"
    sep = "|---|" + "---:|" * len(METRICS)
    lines = [head, sep]
    for label, sc in rows:
        vals = [_fmt(sc.values.get(k, float("nan"))) for k, _t, _u in METRICS]
        lines.append(f"| {label} | " + " | ".join(vals) + " |")
    return "\n".join(lines)


def table_text(rows: Sequence[tuple[str, Score]]) -> str:
    """A plain-text table for the terminal."""
    titles = ["sequence"] + [t for _k, t, _u in METRICS]
    units = [""] + [u for _k, _t, u in METRICS]
    body = [[label] + [_fmt(sc.values.get(k, float("nan"))) for k, _t, _u in METRICS]
            for label, sc in rows]  # fmt: skip
    widths = [max(len(r[i]) for r in [titles, units, *body]) for i in range(len(titles))]

    def fmt_row(r: list[str]) -> str:
        cells = zip(r, widths, strict=True)
        return "  ".join(c.ljust(w) if i == 0 else c.rjust(w) for i, (c, w) in enumerate(cells))

    return "\n".join([fmt_row(titles), fmt_row(units)] + [fmt_row(r) for r in body])


def scores_to_json(scores: Sequence[SequenceScore], suite: Score | None) -> dict[str, Any]:
    """JSON-able report of sequence scores (+ the suite aggregate)."""
    return {
        "metrics": {k: {"title": t, "unit": u} for k, t, u in METRICS},
        "sequences": {
            s.name: {
                "num_frames": s.num_frames,
                "total": s.total.to_dict(),
                "people": {pid: sc.to_dict() for pid, sc in s.people.items()},
                "missing_people": s.missing_people,
                "extra_people": s.extra_people,
            }
            for s in scores
        },
        "suite": None if suite is None else suite.to_dict(),
    }
