"""Multi-person tracking with re-identification (ByteTrack / OC-SORT style, numpy + scipy).

Each frame gets a list of :class:`Detection` (box, score, appearance feature). Association, in
this order (Hungarian assignment, ``scipy.optimize.linear_sum_assignment``):

1. high-score detections <-> active tracks: cost = 1 - IoU(predicted box, detection) plus an
   appearance term, gated by a minimum IoU (ByteTrack's first stage);
2. low-score detections <-> the active tracks still unmatched, IoU only (ByteTrack's second
   stage: recovers people whose detection score dropped under partial occlusion);
3. remaining high-score detections <-> lost tracks (unseen for at most ``max_lost_s``):
   appearance similarity gated by a distance that grows with the time lost, measured from the
   last *observed* box moved by the last observed velocity (OC-SORT's observation-centric
   recovery); a match revives the track under its old id (re-identification);
4. remaining high-score detections start tentative tracks, which get an id once confirmed
   (``min_hits`` consecutive frames), so clutter does not burn ids.

The Kalman filter is constant-velocity on (cx, cy, w, h). Appearance is a colour histogram
(see :func:`appearance_feature`), compared by the Bhattacharyya coefficient and averaged over
time per track with an exponential moving average.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field

import cv2
import numpy as np
from scipy.optimize import linear_sum_assignment

from glamr_core.perception.config import TrackerConfig as TrackerConfig
from glamr_core.types import FloatArray

_UIDS = itertools.count()


@dataclass
class Detection:
    """One person detection.

    Attributes:
        box: (4,) xmin, ymin, xmax, ymax px.
        score: in [0, 1].
        feature: (F,) L1-normalised appearance histogram, or empty if unknown.
        payload_index: index of the caller's object this detection came from.
        confirmed: already confirmed by a second, independent detector (e.g. a coarse
            detector's box checked by the landmark model): a new track started from it gets
            its id at once instead of after ``TrackerConfig.min_hits`` frames.
    """

    box: FloatArray
    score: float
    feature: FloatArray
    payload_index: int
    confirmed: bool = False


def box_to_state(box: FloatArray) -> FloatArray:
    return np.array(
        [(box[0] + box[2]) / 2, (box[1] + box[3]) / 2, box[2] - box[0], box[3] - box[1]]
    )


def state_to_box(s: FloatArray) -> FloatArray:
    return np.array([s[0] - s[2] / 2, s[1] - s[3] / 2, s[0] + s[2] / 2, s[1] + s[3] / 2])


def iou_matrix(a: FloatArray, b: FloatArray) -> FloatArray:
    """IoU (N, M) of boxes a (N, 4) and b (M, 4)."""
    if len(a) == 0 or len(b) == 0:
        return np.zeros((len(a), len(b)))
    x0 = np.maximum(a[:, None, 0], b[None, :, 0])
    y0 = np.maximum(a[:, None, 1], b[None, :, 1])
    x1 = np.minimum(a[:, None, 2], b[None, :, 2])
    y1 = np.minimum(a[:, None, 3], b[None, :, 3])
    inter = np.clip(x1 - x0, 0, None) * np.clip(y1 - y0, 0, None)
    aa = (a[:, 2] - a[:, 0]) * (a[:, 3] - a[:, 1])
    ab = (b[:, 2] - b[:, 0]) * (b[:, 3] - b[:, 1])
    return np.asarray(inter / np.maximum(aa[:, None] + ab[None, :] - inter, 1e-9))


def similarity(f: FloatArray, g: FloatArray) -> float:
    """Bhattacharyya coefficient of two L1-normalised histograms (1 = identical); 0.5 if either
    is unknown (empty)."""
    if f.size == 0 or g.size == 0:
        return 0.5
    return float(np.sum(np.sqrt(np.clip(f, 0, None) * np.clip(g, 0, None))))


def appearance_feature(
    bgr: np.ndarray, upper: FloatArray, lower: FloatArray, bins: tuple[int, int, int] = (8, 4, 4)
) -> FloatArray:
    """Colour histogram of a person: HSV histograms of the torso box ``upper`` (4,) and the leg
    box ``lower`` (4,) (px), each L1-normalised, concatenated and halved (sum 1).

    Returns (2 * prod(bins),), or an empty array if both regions are empty.
    """
    h, w = bgr.shape[:2]
    parts = []
    for box in (upper, lower):
        x0, y0 = int(max(0, np.floor(box[0]))), int(max(0, np.floor(box[1])))
        x1, y1 = int(min(w, np.ceil(box[2]))), int(min(h, np.ceil(box[3])))
        n = int(np.prod(bins))
        if x1 - x0 < 2 or y1 - y0 < 2:
            parts.append(np.full(n, 1.0 / n))
            continue
        hsv = cv2.cvtColor(bgr[y0:y1, x0:x1], cv2.COLOR_BGR2HSV)
        hist = cv2.calcHist([hsv], [0, 1, 2], None, list(bins), [0, 180, 0, 256, 0, 256])
        v = hist.reshape(-1).astype(np.float64)
        parts.append(v / max(v.sum(), 1e-9))
    out: FloatArray = np.concatenate(parts) / 2.0
    return out


class KalmanBox:
    """Constant-velocity Kalman filter on (cx, cy, w, h), time step = one frame."""

    def __init__(self, box: FloatArray) -> None:
        s = box_to_state(box)
        self.x = np.concatenate([s, np.zeros(4)])
        h = max(s[3], 1.0)
        self.P = np.diag([0.1 * h, 0.1 * h, 0.1 * h, 0.1 * h, h, h, 0.3 * h, 0.3 * h]) ** 2
        self.F = np.eye(8)
        self.F[:4, 4:] = np.eye(4)
        self.H = np.eye(4, 8)

    def _q(self) -> FloatArray:
        h = max(self.x[3], 1.0)
        return (
            np.diag(
                [0.05 * h, 0.05 * h, 0.05 * h, 0.05 * h, 0.03 * h, 0.03 * h, 0.01 * h, 0.01 * h]
            )
            ** 2
        )

    def predict(self) -> FloatArray:
        self.x = self.F @ self.x
        self.x[2:4] = np.maximum(self.x[2:4], 2.0)
        self.P = self.F @ self.P @ self.F.T + self._q()
        return state_to_box(self.x[:4])

    def update(self, box: FloatArray) -> None:
        z = box_to_state(box)
        h = max(z[3], 1.0)
        r = np.diag([0.05 * h, 0.05 * h, 0.08 * h, 0.05 * h]) ** 2
        s = self.H @ self.P @ self.H.T + r
        k = self.P @ self.H.T @ np.linalg.inv(s)
        self.x = self.x + k @ (z - self.H @ self.x)
        self.P = (np.eye(8) - k @ self.H) @ self.P

    def box(self) -> FloatArray:
        return state_to_box(self.x[:4])

    def box_with_height(self, height: float, aspect: float) -> FloatArray:
        """Predicted centre with a given height and width/height ratio (for unseen people)."""
        return state_to_box(np.array([self.x[0], self.x[1], aspect * height, height]))


@dataclass
class Track:
    """Per-person tracker state.

    Attributes:
        track_id: stable id ("" while tentative).
        kf: box filter.
        feature: (F,) appearance EMA.
        last_box: (4,) last observed box.
        last_velocity: (2,) last observed centre velocity, px per second.
        last_seen_s: time of the last observation (s).
        hits: consecutive observed frames.
        state: "tentative", "active", "lost" (or "dead": merged into another, being removed).
        visible: observed in the current frame.
        payload_index: index of the detection matched this frame (-1 if none).
        height: smoothed observed box height (px), robust to one bad box.
        uid: unique object number (also for tentative tracks), for callers' per-track state.
        held: active but not observed in the current frame because the caller did not look
            (``update(..., hold=...)``: a scheduled skip of a stable track), not because the
            person was missed; the track stays active and its filter only predicts.
        innovation: at the last observation, the distance between the observed box centre and
            the filter's prediction, in box heights (0 for a track's first box, and after a
            loss, whose filter restarts): how unusual the last motion was.
    """

    track_id: str
    kf: KalmanBox
    feature: FloatArray
    last_box: FloatArray
    last_velocity: FloatArray
    last_seen_s: float
    hits: int = 1
    state: str = "tentative"
    visible: bool = True
    payload_index: int = -1
    height: float = 0.0
    uid: int = field(default_factory=lambda: next(_UIDS))
    held: bool = False
    innovation: float = 0.0


class Tracker:
    """ByteTrack / OC-SORT style tracker with appearance re-identification.

    ``update(detections, time_s, hold)`` returns the tracks that have an id (active: visible
    this frame, or held, or lost: not visible but still remembered), each with ``visible``,
    ``held`` and ``payload_index`` set for this frame.
    """

    def __init__(self, config: TrackerConfig | None = None) -> None:
        self.config = TrackerConfig() if config is None else config
        self.tracks: list[Track] = []
        self._next_id = 0
        self._last_time: float | None = None
        self._dt = 0.1
        self._updates = 0

    def cut(self) -> None:
        """A discontinuity of the stream (a stamp jump): forget every track, so nobody is
        tracked across it; ids go on from where they were (a new person gets a new id)."""
        self.tracks = []
        self._last_time = None

    def predicted_boxes(self) -> list[tuple[Track, FloatArray]]:
        """Boxes where the known (active or lost-but-recent) tracks are expected next frame,
        without advancing the filters."""
        out = []
        for t in self.tracks:
            x = t.kf.F @ t.kf.x
            out.append((t, state_to_box(x[:4])))
        return out

    def _match(self, cost: FloatArray, max_cost: float) -> list[tuple[int, int]]:
        if cost.size == 0:
            return []
        rows, cols = linear_sum_assignment(np.where(cost > max_cost, 1e6, cost))
        return [(int(r), int(c)) for r, c in zip(rows, cols, strict=True) if cost[r, c] <= max_cost]

    def _observe(self, t: Track, d: Detection, time_s: float) -> None:
        c = self.config
        dt = max(time_s - t.last_seen_s, 1e-3)
        centre_new = box_to_state(d.box)[:2]
        centre_old = box_to_state(t.last_box)[:2]
        t.last_velocity = (centre_new - centre_old) / dt
        if t.state == "lost":  # OC-SORT: re-start the filter from the new observation
            t.kf = KalmanBox(d.box)
            t.kf.x[4:6] = t.last_velocity * self._dt
            t.innovation = 0.0
        else:
            pred = t.kf.x[:2]
            t.innovation = float(np.hypot(*(centre_new - pred))) / max(float(t.kf.x[3]), 1.0)
            t.kf.update(d.box)
        t.last_box = d.box.copy()
        hb = float(d.box[3] - d.box[1])
        t.height = hb if t.height <= 0 else 0.7 * t.height + 0.3 * hb
        t.last_seen_s = time_s
        if d.feature.size:
            if t.feature.size == 0:
                t.feature = d.feature.copy()
            else:
                t.feature = c.feature_momentum * t.feature + (1 - c.feature_momentum) * d.feature
        t.hits = 1 if t.state == "lost" else t.hits + 1
        t.visible = True
        t.payload_index = d.payload_index

    def _reid_cost(self, t: Track, box: FloatArray, feature: FloatArray, time_s: float) -> float:
        """Stage-3 cost of giving lost track ``t`` the detection (box, feature) at ``time_s``;
        1e6 when a gate fails."""
        c = self.config
        gap = time_s - t.last_seen_s
        old = box_to_state(t.last_box)
        guess = old[:2] + t.last_velocity * min(gap, 1.0)
        h = max(t.height, 1.0)
        reach = 0.5 + c.reid_speed * gap
        new = box_to_state(box)
        dist = float(np.hypot(*(new[:2] - guess))) / h / reach
        size_ratio = max(new[3], 1.0) / h
        sim = similarity(t.feature, feature)
        score = (1.0 - sim) + c.reid_distance_weight * dist
        ok = dist <= 1.0 and 0.6 <= size_ratio <= 1.6 and sim >= c.reid_min_similarity
        return score if ok and score <= c.reid_max_cost else 1e6

    def _late_reid(self, t: Track, time_s: float) -> str:
        """Id for a tentative track being confirmed: a lost track's if its first detection
        already matches one (its first frames may have failed the gates, e.g. half hidden),
        else a new one. The lost track is dropped."""
        best, best_cost = None, 1e5
        for lt in self.tracks:
            if lt.state != "lost" or lt is t:
                continue
            cost = self._reid_cost(lt, t.last_box, t.feature, time_s)
            if cost < best_cost:
                best, best_cost = lt, cost
        if best is not None:
            best.state = "dead"
            return best.track_id
        self._next_id += 1
        return str(self._next_id - 1)

    def update(
        self, detections: list[Detection], time_s: float, hold: frozenset[int] = frozenset()
    ) -> list[Track]:
        """Associate this frame's ``detections`` at ``time_s``. ``hold``: uids of active tracks
        the caller did not look for in this frame (a scheduled skip): unmatched, they stay
        active with ``held`` set instead of becoming lost, their hit count unchanged."""
        c = self.config
        self._dt = 0.1 if self._last_time is None else max(time_s - self._last_time, 1e-3)
        self._last_time = time_s
        for t in self.tracks:
            t.kf.predict()
            t.visible = False
            t.held = False
            t.payload_index = -1
        high = [d for d in detections if d.score >= c.high_score]
        low = [d for d in detections if c.low_score <= d.score < c.high_score]

        # stage 1: high-score detections <-> active and tentative tracks
        live = [t for t in self.tracks if t.state in ("active", "tentative")]
        unmatched_high = list(range(len(high)))
        if live and high:
            ious = iou_matrix(np.array([t.kf.box() for t in live]), np.array([d.box for d in high]))
            app = np.array([[1.0 - similarity(t.feature, d.feature) for d in high] for t in live])
            cost = (1.0 - ious) + c.appearance_weight * app
            cost[ious < c.min_iou] = 1e6
            matches = self._match(cost, 1e5)
            for ti, di in matches:
                self._observe(live[ti], high[di], time_s)
            used = {di for _, di in matches}
            unmatched_high = [i for i in range(len(high)) if i not in used]
        # stage 2: low-score detections <-> still unmatched active tracks (IoU only)
        rest = [t for t in live if not t.visible and t.state == "active"]
        if rest and low:
            ious = iou_matrix(np.array([t.kf.box() for t in rest]), np.array([d.box for d in low]))
            for ti, di in self._match(1.0 - ious, 1.0 - c.min_iou):
                self._observe(rest[ti], low[di], time_s)
        # stage 3: remaining high-score detections <-> lost tracks (re-identification)
        lost = [t for t in self.tracks if t.state == "lost"]
        cand = [high[i] for i in unmatched_high]
        if lost and cand:
            cost = np.array(
                [[self._reid_cost(t, d.box, d.feature, time_s) for d in cand] for t in lost]
            )
            matches = self._match(cost, 1e5)
            for ti, di in matches:
                self._observe(lost[ti], cand[di], time_s)
                lost[ti].state = "active"
            used = {di for _, di in matches}
            cand = [d for j, d in enumerate(cand) if j not in used]
        # stage 4: new tentative tracks (on the very first frame they start confirmed, as in
        # ByteTrack, so that the people present from the start are reported at once)
        first = self._updates == 0
        self._updates += 1
        for d in cand:
            if d.score >= c.new_track_score:
                t = Track("", KalmanBox(d.box), d.feature.copy(), d.box.copy(), np.zeros(2), time_s)
                t.payload_index = d.payload_index
                t.height = float(d.box[3] - d.box[1])
                if first or d.confirmed:
                    t.hits = c.min_hits
                self.tracks.append(t)
        # bookkeeping
        kept = []
        for t in self.tracks:
            if t.state == "tentative":
                if not t.visible:
                    continue  # tentative tracks die on their first miss
                if t.hits >= c.min_hits:
                    t.state = "active"
                    t.track_id = self._late_reid(t, time_s)
            elif t.state == "active" and not t.visible and t.uid in hold:
                t.held = True  # not looked for: still active, the filter only predicts
            elif t.state == "active" and not t.visible:
                t.state = "lost"
                t.hits = 0
                t.kf.x[6:8] = 0.0  # an unseen person keeps its size
            if t.state == "dead" or (t.state == "lost" and time_s - t.last_seen_s > c.max_lost_s):
                continue
            kept.append(t)
        self.tracks = [t for t in kept if t.state != "dead"]
        return [t for t in self.tracks if t.track_id]
