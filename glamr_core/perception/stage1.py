"""Stage I, one frame at a time: detect, track (with re-identification), 2D keypoints,
camera-frame SMPL.

Per frame:

1. Known people: the landmark model runs on each track's ROI carried over from its previous
   landmarks (mediapipe's tracking), moved by the track's Kalman velocity. If the pose flag
   says nobody is there, the landmark model runs on an upright ROI built from the tracker's
   predicted box (for up to ``box_roi_s`` after the loss). A stable track, clear of the
   others and of the border, runs only every ``_PersonState.period`` frames (up to
   ``landmark_max_period``); on the frames between it is held: reported ``visible=False``
   with the filter's box and no keypoints (``Stage1.last_held``).
2. New people: the coarse detector (``Stage1Config.detector``, HOG by default) runs on one
   vertical strip of the frame per frame (the border strips more often; the whole frame on
   the first frame and while nobody is tracked; the schedule is :mod:`.schedule`);
   its boxes not covered by a known person are checked by BlazePose's detector on a square
   crop and then given to the landmark model.
   A person found this way gets an id at once (``confirm_coarse``). BlazePose's detector also
   runs on one tile along the bottom edge per frame, for people walking in from below, when
   the frame's nominal cost leaves room (``edge_tile_budget_ms``, priced by :class:`WorkCosts`).
3. Candidates are de-duplicated (landmark distance), turned into :class:`Detection` (box, score =
   pose flag, colour histogram), and associated by :class:`Tracker`.
4. Every track with an id yields a :class:`PersonObservation`: visible ones with keypoints and
   camera-frame SMPL from :class:`~glamr_core.perception.hmr.CameraFrameHmr`, invisible (lost)
   ones with ``visible=False``, the predicted box, zero-confidence keypoints and the last pose.

The coarse detector and the keypoint model are the two seams of :mod:`.seams`, chosen by name
(``Stage1Config.detector``, ``Stage1Config.keypoint_model``); "BlazePose's detector" and "the
landmark model" above are the default keypoint model's two networks. Everything here reads
keypoints by name (:class:`~glamr_core.perception.seams.PersonKeypoints`).
"""

from __future__ import annotations

import itertools
import time
from dataclasses import dataclass, replace

import cv2
import numpy as np
import numpy.typing as npt

from glamr_core.errors import InputDataError
from glamr_core.perception.config import Stage1Config as Stage1Config
from glamr_core.perception.hmr import LIMB_NAMES, CameraFrameHmr, HmrResult, project
from glamr_core.perception.landmarks import PoseRoi
from glamr_core.perception.schedule import Schedule
from glamr_core.perception.seams import (
    PersonKeypoints,
    build_detector,
    build_keypoint_model,
    keypoints_in_format,
)
from glamr_core.perception.tracker import (
    Detection,
    Track,
    Tracker,
    appearance_feature,
    iou_matrix,
)
from glamr_core.types import (
    NUM_BETAS,
    NUM_JOINTS,
    CameraIntrinsics,
    FloatArray,
    FrameObservations,
    KeypointFormat,
    PersonObservation,
)


def person_box(lm: PersonKeypoints, pad: tuple[float, float, float]) -> FloatArray:
    """(4,) person box: extent of the 33 body landmarks, padded (head top is above the eyes)."""
    b = lm.box()
    h = max(b[3] - b[1], 1.0)
    return np.array([b[0] - pad[0] * h, b[1] - pad[1] * h, b[2] + pad[0] * h, b[3] + pad[2] * h])


def appearance_regions(lm: PersonKeypoints) -> tuple[FloatArray, FloatArray]:
    """Torso box (shoulders to hips) and leg box (hips to knees), (4,) each, px."""
    p = lm.uv
    sh, hp, kn = p[lm.index(_SHOULDERS)], p[lm.index(_HIPS)], p[lm.index(_KNEES)]
    w = max(
        float(np.abs(sh[0, 0] - sh[1, 0])), 0.25 * float(np.linalg.norm(sh.mean(0) - hp.mean(0)))
    )
    cx_t, cx_l = float(sh.mean(0)[0] + hp.mean(0)[0]) / 2, float(hp.mean(0)[0] + kn.mean(0)[0]) / 2
    top, mid, bot = float(sh[:, 1].mean()), float(hp[:, 1].mean()), float(kn[:, 1].mean())
    upper = np.array([cx_t - 0.4 * w, top, cx_t + 0.4 * w, mid])
    lower = np.array([cx_l - 0.4 * w, mid, cx_l + 0.4 * w, max(bot, mid + 2.0)])
    return upper, lower


@dataclass
class _PersonState:
    """Stage I's own per-track memory (beside the tracker's)."""

    landmarks: PersonKeypoints | None = None
    last_frame: int = -1
    hmr: HmrResult | None = None
    period: int = 1  # the landmark model runs on this track every this many frames


class Stage1:
    """Stage I as one object with per-person state; ``step`` takes one image.

    Thread counts: litert interpreters with one thread, ``cv2.setNumThreads(1)`` (the HMR
    module pins torch to one thread if it uses it).
    """

    def __init__(self, config: Stage1Config | None = None) -> None:
        self.config = Stage1Config() if config is None else config
        cv2.setNumThreads(1)
        # the keypoint model (with its person finder on crops) and the coarse person detector,
        # by name from seams.KEYPOINT_MODELS / seams.DETECTORS
        self.keypoint_model = build_keypoint_model(self.config.keypoint_model, self.config)
        self.coarse = build_detector(self.config.detector, self.config)
        self.tracker = Tracker(self.config.tracker)
        self.hmr = CameraFrameHmr(self.config.hmr)
        self._state: dict[int, _PersonState] = {}
        self._uids = itertools.count()
        self._frames = 0
        self._time_s = 0.0
        self.last_coarse = False
        self._rejected: list[FloatArray] = []
        self._rejected_at: list[tuple[FloatArray, int]] = []
        self._tile_rejected: list[tuple[FloatArray, int]] = []  # edge-tile finds rejected
        self.schedule = Schedule()  # where the next strip and edge tile are
        self.last_reprojection: dict[str, float] = {}
        self.last_joints_uv: dict[str, FloatArray] = {}
        # CPU seconds of the last step's phases: tracked (landmarks on carried-over ROIs),
        # search (lost tracks), hog, coarse_check, split, observe (appearance, tracker, HMR)
        self.timings: dict[str, float] = {}
        # the last step's work: landmark and detector runs, HOG search area (1000 px of the
        # padded, upscaled image)
        self.work = _no_work()
        # the last frame's coarse boxes (4,) and what became of each: covered (by a person
        # found), remembered (nobody there last time), or _check_coarse_box's verdict
        self.coarse_outcomes: list[tuple[FloatArray, str]] = []
        # ids (``id()``) of this frame's candidates found by checking a coarse box
        self._from_coarse: set[int] = set()
        # uids of the tracks whose landmark run was skipped this frame (the schedule), and the
        # track ids of those reported that way (``visible=False``, no fresh keypoints)
        self._held: set[int] = set()
        self.last_held: set[str] = set()

    # ----------------------------------------------------------------------------- helpers
    def _landmarks_at(self, rgb: np.ndarray, roi: PoseRoi) -> PersonKeypoints | None:
        return self._landmarks_many(rgb, [roi])[0]

    def _landmarks_many(self, rgb: np.ndarray, rois: list[PoseRoi]
                        ) -> list[PersonKeypoints | None]:  # fmt: skip
        """The keypoint model on each ROI, in order (its ``run_many`` if it has one: BlazePose
        runs several on ``landmark_workers`` interpreters in parallel); None where the pose
        flag is under ``min_pose_score``."""
        model = self.keypoint_model
        many = getattr(model, "run_many", None)
        found = many(rgb, rois) if many is not None else [model.run(rgb, r) for r in rois]
        self.work["landmark"] += len(rois)
        s = self.config.min_pose_score
        return [lm if lm.score >= s else None for lm in found]

    def _detect_then_landmarks(
        self,
        rgb: np.ndarray,
        cx: float,
        cy: float,
        side: float,
        box: FloatArray | None = None,
        known: list[PersonKeypoints] | None = None,
    ) -> PersonKeypoints | None:
        """BlazePose's detector on the square crop around (cx, cy), then the landmark model on
        the detection nearest the centre. With ``box`` (4,), only a detection whose hip centre
        lies inside the box counts (the crop is larger than the person and may hold someone
        else), and the landmarks must overlap the box. ``known``: people already found in this
        frame; a detection whose hip centre lies on one of theirs is skipped (the crop around a
        lost person or a loose coarse box often holds a found neighbour, who would win and
        then be dropped as a duplicate, hiding the person looked for), and so is a landmark
        result that is the same person as a known one."""
        self.work["detector"] += 1
        dets = self.keypoint_model.detect_crop(rgb, cx, cy, side)
        if box is not None:
            dets = [
                d for d in dets
                if box[0] <= d.keypoints[0][0] <= box[2] and box[1] <= d.keypoints[0][1] <= box[3]
            ]  # fmt: skip
        if known:
            dets = [d for d in dets if not _hip_on_known(d.keypoints[0], known)]
        if not dets:
            return None
        best = min(dets, key=lambda d: float(np.hypot(*(d.keypoints[0] - (cx, cy)))))
        lm = self._landmarks_at(rgb, self.keypoint_model.roi_from_detection(best))
        if lm is not None and box is not None and not _overlaps(lm, box):
            return None
        if lm is not None and known and self._is_known(lm, known):
            return None
        return lm

    def _edge_tile(
        self,
        rgb: np.ndarray,
        cx: float,
        cy: float,
        side: float,
        cands: list[PersonKeypoints],
        cycle: int,
    ) -> PersonKeypoints | None:
        """A new person in the square edge tile of ``side`` px at (cx, cy)? BlazePose's
        detector, then the landmark model on the detection nearest the centre that is not on a
        person found (``cands``) nor where a find was rejected within ``reject_memory`` x
        ``cycle`` frames; a find counts only if its landmarks are taller than wide."""
        now = self._frames
        keep = self.config.reject_memory * cycle
        self._tile_rejected = [(b, f) for b, f in self._tile_rejected if now - f < keep]
        old = [b for b, _ in self._tile_rejected]
        self.work["detector"] += 1
        dets = [
            d for d in self.keypoint_model.detect_crop(rgb, cx, cy, side)
            if not _hip_on_known(d.keypoints[0], cands)
            and not any(iou_matrix(d.box[None], b[None])[0, 0] > 0.5 for b in old)
        ]  # fmt: skip
        if not dets:
            return None
        best = min(dets, key=lambda d: float(np.hypot(*(d.keypoints[0] - (cx, cy)))))
        lm = self._landmarks_at(rgb, self.keypoint_model.roi_from_detection(best))
        if lm is not None and self._is_known(lm, cands):
            return None
        pb = None if lm is None else lm.box()
        if lm is None or pb is None or pb[3] - pb[1] < pb[2] - pb[0]:
            self._tile_rejected.append((best.box, now))
            return None
        return lm

    def _is_known(self, lm: PersonKeypoints, known: list[PersonKeypoints]) -> bool:
        return any(_same_person(lm, k, self.config.duplicate_distance) for k in known)

    def _remember_rejected(self, boxes: list[FloatArray]) -> None:
        """Coarse boxes nobody was found in are skipped for ``reject_memory`` passes over
        their strip (HOG fires on the same background every time)."""
        c = self.config
        now = self._frames
        self._rejected_at = [
            (b, f)
            for b, f in self._rejected_at
            if now - f < c.reject_memory * self.schedule.strip_cycle(c)
        ] + [(b, now) for b in boxes]
        self._rejected = [b for b, _ in self._rejected_at]

    def _landmarks_in_box(
        self, rgb: np.ndarray, box: FloatArray, loose: bool
    ) -> PersonKeypoints | None:
        """Last resort when the detector does not fire (it keys on the face, so people seen
        from behind are often missed): the landmark model on an upright ROI built from the box
        itself, its pose flag deciding. ``loose``: a coarse-detector box (the person fills
        ``HogConfig.person_fraction`` of its height) rather than a person box."""
        h = float(box[3] - box[1])
        frac = self.coarse.person_fraction if loose else 1.0
        person_h = frac * h
        top = float(box[1]) + (1.0 - frac) / 2.0 * h
        roi = PoseRoi(float(box[0] + box[2]) / 2, top + 0.55 * person_h, 1.35 * person_h, 0.0)
        return self._landmarks_at(rgb, roi)

    def _search_track(
        self, rgb: np.ndarray, track: Track, pred: FloatArray, cands: list[PersonKeypoints]
    ) -> PersonKeypoints | None:
        """Look for a lost (or slid) track around its predicted box ``pred`` (4,): for
        ``box_roi_s`` after the loss, the landmark model on an upright ROI built from the box
        (with ``search_with_detector``, BlazePose's detector on a crop of ``track_crop_scale``
        x its height first). People in ``cands`` (found this frame) are skipped."""
        c = self.config
        cx, cy = (pred[0] + pred[2]) / 2, (pred[1] + pred[3]) / 2
        h = max(pred[3] - pred[1], track.height)
        lm = None
        recent = self._time_s - track.last_seen_s <= c.box_roi_s
        if c.search_with_detector:
            guess = np.array([cx - 0.3 * h, cy - 0.6 * h, cx + 0.3 * h, cy + 0.6 * h])
            lm = self._detect_then_landmarks(rgb, cx, cy, c.track_crop_scale * h, guess, cands)
        if lm is None and recent:
            box = np.array([cx - 0.2 * h, cy - h / 2, cx + 0.2 * h, cy + h / 2])
            lm = self._landmarks_in_box(rgb, box, loose=False)
            if lm is not None and self._is_known(lm, cands):
                lm = None
        return lm

    def _check_coarse_box(
        self, rgb: np.ndarray, b: FloatArray, cands: list[PersonKeypoints]
    ) -> tuple[PersonKeypoints | None, str]:
        """Is there a new person in the coarse box ``b`` (4,)? BlazePose's detector on a crop
        of ``crop_scale`` (then ``crop_scale_retry``, unless 0) x its height, and the landmark
        model on the box (first with ``coarse_box_first``). ``cands``: people found so far this
        frame. Returns the landmarks or None and which step decided ("detector",
        "detector_retry", "box", "known", "nobody")."""
        c = self.config
        h = b[3] - b[1]
        cx, cy = (b[0] + b[2]) / 2, (b[1] + b[3]) / 2
        verdict = "nobody"

        def in_box() -> PersonKeypoints | None:
            nonlocal verdict
            lm = self._landmarks_in_box(rgb, b, loose=True)
            if lm is not None and (not _overlaps(lm, b) or self._is_known(lm, cands)):
                verdict = "known"
                return None
            return lm

        if c.coarse_box_first:
            lm = in_box()
            if lm is not None:
                return lm, "box"
        lm = self._detect_then_landmarks(rgb, cx, cy, c.crop_scale * h, b, cands)
        if lm is not None:
            return lm, "detector"
        if c.crop_scale_retry > 0:  # the person may be smaller or larger than the box says
            lm = self._detect_then_landmarks(rgb, cx, cy, c.crop_scale_retry * h, b, cands)
            if lm is not None:
                return lm, "detector_retry"
        if not c.coarse_box_first:
            lm = in_box()
            if lm is not None:
                return lm, "box"
        return None, verdict

    def _skip_landmarks(
        self,
        track: Track,
        pred: FloatArray,
        st: _PersonState,
        predicted: list[tuple[Track, FloatArray]],
        width: int,
        height: int,
    ) -> bool:
        """The landmark schedule: may ``track`` (predicted box ``pred`` (4,)) skip its landmark
        run on this frame? Only an active track with landmarks, within its period
        (``_PersonState.period``, grown by :meth:`_next_period`) since its last run, whose
        predicted box widened by ``landmark_clearance`` x its height lies inside the image
        and overlaps no other track's predicted box (``predicted``; tracks lost for longer
        than ``search_lost_s`` do not count)."""
        c = self.config
        if (
            st.period <= 1
            or st.landmarks is None
            or track.state != "active"
            or self._frames - st.last_frame >= st.period
        ):
            return False
        m = c.landmark_clearance * max(float(pred[3] - pred[1]), 1.0)
        wide = pred + np.array([-m, -m, m, m])
        if wide[0] < 0 or wide[1] < 0 or wide[2] > width or wide[3] > height:
            return False  # near the border: people walk in and out there
        # the others: every track but those lost for longer than ``search_lost_s`` (no longer
        # searched; their boxes drift where the filter last expected them)
        others = [
            b for t, b in predicted
            if t is not track
            and (t.state != "lost" or self._time_s - t.last_seen_s <= c.search_lost_s)
        ]  # fmt: skip
        if not others:
            return True
        return not bool(np.any(_intersects(wide, np.array(others))))

    def _next_period(self, t: Track, st: _PersonState) -> int:
        """The track's landmark period after a run that found it (``st.landmarks``): one frame
        more, up to ``landmark_max_period``, if it is stable (a confident pose flag, observed
        ``landmark_stable_hits`` frames in a row, usual motion, not a possible pair of people);
        otherwise 1 (every frame)."""
        c = self.config
        lm = st.landmarks
        if c.landmark_max_period <= 1 or lm is None or t.state != "active":
            return 1
        b = person_box(lm, c.box_pad)
        stable = (
            lm.score >= c.landmark_stable_score
            and t.hits >= c.landmark_stable_hits
            and t.innovation <= c.landmark_max_innovation
            and (b[2] - b[0]) < c.split_aspect * (b[3] - b[1])
        )
        return min(st.period + 1, c.landmark_max_period) if stable else 1

    def _candidates(
        self, rgb: np.ndarray, bgr: np.ndarray, frame_index: int
    ) -> list[PersonKeypoints]:
        c = self.config
        cands: list[PersonKeypoints] = []
        t0 = time.process_time()
        # 1a. known people: the ROI carried over from the last landmarks (mediapipe's tracking)
        time_s = self._time_s
        search: list[tuple[Track, FloatArray]] = []
        hgt, wid = rgb.shape[:2]
        predicted = self.tracker.predicted_boxes()
        # the schedule: stable tracks skip their landmark run on this frame; their landmarks,
        # moved by the filter's velocity, stand in for them in the checks for known people
        # below (never reported: their observation says visible=False)
        self._held = set()
        held: list[PersonKeypoints] = []
        for track, pred in predicted:
            st = self._state.get(_uid(track))
            if st is not None and self._skip_landmarks(track, pred, st, predicted, wid, hgt):
                assert st.landmarks is not None
                self._held.add(_uid(track))
                shift = track.kf.x[4:6] * (self._frames - st.last_frame)
                held.append(replace(st.landmarks, uv=st.landmarks.uv + shift))
        # the ROIs first, then all landmark runs at once (in parallel where the model can),
        # then each track in order as if run one by one
        todo: list[tuple[Track, FloatArray, PoseRoi | None]] = []
        for track, pred in predicted:
            st = self._state.get(_uid(track))
            if st is None or _uid(track) in self._held:
                continue
            if st.landmarks is not None and (
                st.last_frame == self._frames - 1 or (track.held and track.state == "active")
            ):
                # the ROI carried over from the last landmarks, moved by the filter's velocity
                # over the frames since (more than one after skipped frames)
                roi = self.keypoint_model.next_roi(st.landmarks)
                v = track.kf.x[4:6] * (self._frames - st.last_frame)
                todo.append((track, pred, PoseRoi(roi.cx + float(v[0]), roi.cy + float(v[1]),
                                                  roi.side, roi.angle)))  # fmt: skip
            elif time_s - track.last_seen_s <= c.search_lost_s:
                todo.append((track, pred, None))
        found = iter(self._landmarks_many(rgb, [r for _, _, r in todo if r is not None]))
        for track, pred, roi in todo:
            lm = None if roi is None else next(found)
            if lm is None or self._is_known(lm, cands + held):
                search.append((track, pred))  # lost, or its ROI slid onto someone found
            else:
                cands.append(lm)
        t1 = time.process_time()
        first = self._frames == 0 or not self.tracker.tracks
        # 1b. the others: the detector around the predicted box, skipping people found in 1a
        for track, pred in search:
            cx, cy = (pred[0] + pred[2]) / 2, (pred[1] + pred[3]) / 2
            if not (0.0 <= cx <= wid and 0.0 <= cy <= hgt):
                continue  # predicted to have left the view: nobody to find there
            gap = self._frames - self._state[_uid(track)].last_frame
            if gap > 1 and (self._frames + _uid(track)) % c.search_every:
                continue  # lost for more than a frame: searched every ``search_every`` frames
            lm = self._search_track(rgb, track, pred, cands + held)
            if lm is not None:
                cands.append(lm)
        t2 = time.process_time()
        # 2. new people: the coarse detector on one vertical strip of the frame per frame,
        # round robin (every part of the frame is searched every ``coarse_every`` frames)
        self.last_coarse = first
        if first:
            boxes, _ = self.coarse.detect(bgr, None)
        else:
            boxes, _ = self.coarse.detect(bgr, self.schedule.next_strip(c, bgr.shape[1]))
        self.work["hog_kpx"] += self.coarse.last_area_px / 1000.0
        t3 = time.process_time()
        known = np.array([person_box(lm, c.box_pad) for lm in cands + held]).reshape(-1, 4)
        rejected: list[FloatArray] = []
        self.coarse_outcomes = []
        self._from_coarse = set()
        for b in boxes:
            if len(known) and _covered(b, known, self.coarse.person_fraction, c.covered_height_tol):
                self.coarse_outcomes.append((b, "covered"))
                continue
            if any(iou_matrix(b[None], r[None])[0, 0] > 0.8 for r in self._rejected):
                self.coarse_outcomes.append((b, "remembered"))
                continue  # nobody there at the last pass: skip (the memory expires)
            lm, how = self._check_coarse_box(rgb, b, cands + held)
            self.coarse_outcomes.append((b, how))
            if lm is None:
                rejected.append(b)
                continue
            cands.append(lm)
            self._from_coarse.add(id(lm))
            known = np.concatenate([known, person_box(lm, c.box_pad)[None]])
        self._remember_rejected(rejected)
        t4 = time.process_time()
        if (
            c.edge_tiles_every > 0
            and self._frames % c.edge_tiles_every == 0
            and self.schedule.tile_affordable(c, self.work, len(cands) + len(held))
        ):
            tcx, tcy, side, visits = self.schedule.next_tile(c, wid, hgt)
            lm = self._edge_tile(rgb, tcx, tcy, side, cands + held, visits * c.edge_tiles_every)
            if lm is not None:
                cands.append(lm)
        t4e = time.process_time()
        # 3. de-duplicate: same person if the limb landmarks coincide (boxes alone would merge
        # two people walking side by side); keep the higher pose score
        cands.sort(key=lambda lm: -lm.score)
        kept: list[PersonKeypoints] = []
        for lm in cands:
            if any(_same_person(lm, other, c.duplicate_distance) for other in kept):
                continue
            kept.append(lm)
        if c.split_every > 0 and self._frames % c.split_every == 0:
            kept = self._split_pairs(rgb, kept, held)
        t5 = time.process_time()
        self.timings = {
            "tracked": t1 - t0, "search": t2 - t1, "hog": t3 - t2, "coarse_check": t4 - t3,
            "split": t5 - t4e, "edge": t4e - t4,
        }  # fmt: skip
        return kept[: c.max_people]

    def _split_pairs(
        self, rgb: np.ndarray, people: list[PersonKeypoints], held: list[PersonKeypoints]
    ) -> list[PersonKeypoints]:
        """Two people side by side often give one skeleton over both (a box too wide for one
        person). For such a box the landmark model is run on an upright ROI at its left and at
        its right end; when both hold a person, and they are two different people, they
        replace the wide one (the other of the pair then gets a track of its own)."""
        c = self.config
        out: list[PersonKeypoints] = []
        for i, lm in enumerate(people):
            b = person_box(lm, c.box_pad)
            h = float(b[3] - b[1])
            if (b[2] - b[0]) < c.split_aspect * h:
                out.append(lm)
                continue
            others = out + people[i + 1 :] + held
            halves = []
            for cx in (float(b[0]) + 0.2 * h, float(b[2]) - 0.2 * h):
                box = np.array([cx - 0.2 * h, b[1], cx + 0.2 * h, b[3]])
                half = self._landmarks_in_box(rgb, box, loose=False)
                if half is not None and _overlaps(half, box) and not self._is_known(half, others):
                    halves.append(half)
            if len(halves) == 2 and not _same_person(
                halves[0], halves[1], 2 * c.duplicate_distance
            ):
                out += halves
            else:
                out.append(lm)
        return out

    # ----------------------------------------------------------------------------- step
    def step(
        self,
        image: np.ndarray,
        stamp_ns: int,
        frame_index: int,
        intrinsics: CameraIntrinsics | None = None,
    ) -> FrameObservations:
        """One frame. image: (H, W, 3) uint8 RGB; intrinsics None: CameraIntrinsics.default_for."""
        if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
            raise InputDataError(
                f"Stage1.step needs an (H, W, 3) uint8 RGB image, got {image.shape} {image.dtype}; "
                "convert with glamr_core.imageconv"
            )
        h, w = image.shape[:2]
        k = CameraIntrinsics.default_for(w, h) if intrinsics is None else intrinsics
        self.work = _no_work()
        bgr = cv2.cvtColor(image, cv2.COLOR_RGB2BGR)
        self._time_s = stamp_ns * 1e-9
        cands = self._candidates(image, bgr, frame_index)
        t_obs = time.process_time()
        dets = []
        for i, lm in enumerate(cands):
            upper, lower = appearance_regions(lm)
            feat = appearance_feature(bgr, upper, lower)
            confirmed = self.config.confirm_coarse and id(lm) in self._from_coarse
            box = person_box(lm, self.config.box_pad)
            dets.append(Detection(box, lm.score, feat, i, confirmed))
        tracks = self.tracker.update(dets, stamp_ns * 1e-9, frozenset(self._held))
        for t in self.tracker.tracks:
            if _uid(t) not in self._state:
                self._state[_uid(t)] = _PersonState()
            st = self._state[_uid(t)]
            if t.visible:
                st.landmarks = cands[t.payload_index]
                st.last_frame = self._frames
                st.period = self._next_period(t, st)
            elif not t.held:
                st.period = 1
        self.last_held = {t.track_id for t in tracks if t.held}
        live = {_uid(t) for t in self.tracker.tracks}
        self._state = {u: s for u, s in self._state.items() if u in live}
        self.last_reprojection = {}
        self.last_joints_uv = {}
        out = FrameObservations(stamp_ns, frame_index, k)
        for t in tracks:
            out.people.append(self._observation(t, cands, k))
        self.timings["observe"] = time.process_time() - t_obs
        self._frames += 1
        return out

    def _observation(
        self, t: Track, cands: list[PersonKeypoints], k: CameraIntrinsics
    ) -> PersonObservation:
        c = self.config
        st = self._state[_uid(t)]
        n_kp = 17 if c.keypoint_format == KeypointFormat.COCO17 else 18
        if t.visible:
            lm = cands[t.payload_index]
            kp = keypoints_in_format(lm, c.keypoint_format)
            st.hmr = self.hmr.fit(t.track_id, lm, k)
            res = st.hmr
            self.last_reprojection[t.track_id] = res.reprojection_px
            self.last_joints_uv[t.track_id] = project(res.joints, k)
            return PersonObservation(
                track_id=t.track_id, visible=True, confidence=float(lm.score),
                bbox=t.last_box.copy(), keypoint_format=c.keypoint_format, keypoints_2d=kp,
                body_pose=res.body_pose, root_orient=res.root_orient,
                root_position=res.root_position, betas=res.betas, joints_3d=res.joints,
            )  # fmt: skip
        last = st.hmr
        return PersonObservation(
            track_id=t.track_id, visible=False, confidence=0.0, bbox=_unseen_box(t),
            keypoint_format=c.keypoint_format, keypoints_2d=np.zeros((n_kp, 3)),
            body_pose=np.zeros((23, 3)) if last is None else last.body_pose.copy(),
            root_orient=np.zeros(3) if last is None else last.root_orient.copy(),
            root_position=np.zeros(3) if last is None else last.root_position.copy(),
            betas=np.zeros(NUM_BETAS) if last is None else last.betas.copy(),
            joints_3d=np.zeros((NUM_JOINTS, 3)) if last is None else last.joints.copy(),
        )  # fmt: skip


def _no_work() -> dict[str, float]:
    """``Stage1.work`` at the start of a step: landmark and detector runs, HOG area (kpx)."""
    return {"landmark": 0, "detector": 0, "hog_kpx": 0.0}


def _unseen_box(t: Track) -> FloatArray:
    """Where an unseen person is expected: the filter's centre, the last observed size."""
    lb = t.last_box
    aspect = float(lb[2] - lb[0]) / max(float(lb[3] - lb[1]), 1.0)
    return t.kf.box_with_height(max(t.height, 1.0), aspect)


def _intersects(box: FloatArray, boxes: FloatArray) -> npt.NDArray[np.bool_]:
    """Which of ``boxes`` (N, 4) overlap ``box`` (4,) at all."""
    return np.asarray(
        (boxes[:, 0] < box[2]) & (box[0] < boxes[:, 2])
        & (boxes[:, 1] < box[3]) & (box[1] < boxes[:, 3])
    )  # fmt: skip


def _uid(t: Track) -> int:
    return t.uid


def _same_person(a: PersonKeypoints, b: PersonKeypoints, frac: float) -> bool:
    """Median distance of the 12 limb landmarks below ``frac`` x a's box height."""
    d = np.linalg.norm(a.uv[a.index(LIMB_NAMES)] - b.uv[b.index(LIMB_NAMES)], axis=1)
    box = a.box()
    return bool(np.median(d) < frac * max(float(box[3] - box[1]), 1.0))


def _hip_on_known(hip: FloatArray, known: list[PersonKeypoints], frac: float = 0.15) -> bool:
    """A detection's hip centre (2,) lies within ``frac`` x height of a known person's."""
    for k in known:
        b = k.box()
        kh = k.uv[k.index(_HIPS)].mean(0)
        if float(np.hypot(*(hip - kh))) < frac * max(float(b[3] - b[1]), 1.0):
            return True
    return False


def _overlaps(lm: PersonKeypoints, box: FloatArray) -> bool:
    """The landmarks' hip centre lies inside ``box`` (4,)."""
    hip = lm.uv[lm.index(_HIPS)].mean(0)
    return bool(box[0] <= hip[0] <= box[2] and box[1] <= hip[1] <= box[3])


def _covered(
    box: FloatArray,
    known: FloatArray,
    person_fraction: float,
    height_tol: float,
    max_dx: float = 0.12,
) -> bool:
    """True if the coarse ``box`` (4,), loose, is most likely a person already found (``known``
    (K, 4), tight person boxes): IoU > 0.5 with one, or its centre inside one, within
    ``max_dx`` x that one's height of its centre line, and that one's height within a factor
    ``height_tol`` of the person height the box implies (``person_fraction`` x its height).
    A Daimler box on a found person has an IoU of only 0.2-0.5 with the tight box (the
    window's margins), and checking it costs two detector crops and a landmark run; a box on
    the partner of a pair found as one skeleton lies off that skeleton's centre line (vtest:
    the boxes on found people within 0.09 of the height but one, the partners 0.18-0.21)."""
    if iou_matrix(box[None], known).max() > 0.5:
        return True
    if height_tol <= 0:
        return False
    cx, cy = (box[0] + box[2]) / 2, (box[1] + box[3]) / 2
    kh = known[:, 3] - known[:, 1]
    inside = (known[:, 0] <= cx) & (cx <= known[:, 2]) & (known[:, 1] <= cy) & (cy <= known[:, 3])
    inside &= np.abs(cx - (known[:, 0] + known[:, 2]) / 2) <= max_dx * kh
    ratio = kh / max(person_fraction * float(box[3] - box[1]), 1.0)
    return bool(np.any(inside & (ratio <= height_tol) & (ratio >= 1.0 / height_tol)))


_SHOULDERS = ("left_shoulder", "right_shoulder")
_HIPS = ("left_hip", "right_hip")
_KNEES = ("left_knee", "right_knee")
