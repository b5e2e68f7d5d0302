"""Stage I's settings (the dataclasses of ``GlamrConfig.tracker_hmr``), in a module that imports
neither OpenCV nor the models: glamr_core.config, and with it every stage node, reads them
without loading stage I (about 0.3 s of start-up per node). The classes are re-exported where
they are used: ``stage1.Stage1Config``, ``detector.HogConfig``, ``tracker.TrackerConfig``,
``hmr.HmrConfig``."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from glamr_core.errors import ConfigError
from glamr_core.perception.schedule import WorkCosts
from glamr_core.perception.seams import check_name
from glamr_core.types import KeypointFormat

LANDMARK_MODEL_NAMES = ("float", "int8mid")
"""Values of ``Stage1Config.landmark_model``: the keys of ``landmarks.LANDMARK_MODELS``."""
POSE_DETECTOR_MODEL_NAMES = ("float", "int8mid")
"""Values of ``Stage1Config.pose_detector_model``: the keys of ``detector.POSE_DETECTOR_MODELS``."""


@dataclass(frozen=True)
class HogConfig:
    """Coarse HOG people detector settings.

    Attributes:
        window: which of OpenCV's two trained linear SVMs: ``"daimler"`` (48x96 window, trained
            on the Daimler pedestrian set; the person is about 80 % of the window height, so
            people from about 77 / upscale px tall are found) or ``"inria"`` (64x128 window,
            ``getDefaultPeopleDetector``, INRIA set; person about 75 % of the window, found
            from about 96 / upscale px). On the vtest ground truth (people >= 80 px, one full
            frame each) daimler at 1.0x finds 0.83 of the people in about 54 ms and inria at
            1.5x 0.84 in about 213 ms (grey input, one thread; docs/stage1.md).
        upscale: the frame is resized by this factor first (small people need it with the
            larger window).
        win_stride: window stride in px of the upscaled image.
        scale: pyramid scale step.
        hit_threshold: SVM margin threshold (higher: fewer false positives).
        min_height: drop boxes shorter than this (original px).
        border: a strip is searched with this many px of its neighbouring columns on each side.
        edge_border: where the search area meets the image border, the image is padded by this
            many px (edge pixels repeated), so that windows centred on people at (or cut by) the
            border fit: a Daimler window's margin is about 10 px at its smallest scale and
            grows with the scale (on vtest, 48 px instead of 24 found the people walking in
            at the right edge one frame earlier, at about 8 % more HOG area).
        gray: run on the grey image (one gradient channel instead of the max over three:
            about a quarter cheaper, as many people found on vtest).
    """

    window: str = "daimler"
    upscale: float = 1.2
    win_stride: int = 8
    scale: float = 1.15
    hit_threshold: float = 1.0
    min_height: float = 50.0
    border: int = 24
    edge_border: int = 48
    gray: bool = True

    def __post_init__(self) -> None:
        if self.window not in ("daimler", "inria"):
            raise ConfigError(f"HogConfig.window must be 'daimler' or 'inria', got {self.window!r}")

    @property
    def person_fraction(self) -> float:
        """Height of the person / height of a detection box (the window has a margin)."""
        return 0.8 if self.window == "daimler" else 0.75


@dataclass(frozen=True)
class TrackerConfig:
    """Association and re-identification settings.

    Attributes:
        high_score: detections at or above this take part in stages 1, 3, 4.
        low_score: detections between this and ``high_score`` only in stage 2.
        new_track_score: minimum score to start a track.
        min_iou: IoU gate for stages 1 and 2.
        appearance_weight: weight of (1 - similarity) in the stage-1 cost.
        reid_min_similarity: minimum appearance similarity to revive a lost track.
        reid_speed: allowed displacement of a lost person, in body heights per second (the
            reach is 0.5 + reid_speed x gap body heights from the motion-extrapolated box).
        reid_distance_weight: weight of the displacement / reach in the re-id cost.
        reid_max_cost: re-id cost (1 - similarity + weighted displacement) must be below this.
        max_lost_s: a track unseen longer than this (seconds) is dropped for good.
        min_hits: consecutive frames before a tentative track gets an id.
        feature_momentum: EMA momentum of the track's appearance feature.
    """

    high_score: float = 0.6
    low_score: float = 0.3
    new_track_score: float = 0.7
    min_iou: float = 0.2
    appearance_weight: float = 0.2
    reid_min_similarity: float = 0.45
    reid_speed: float = 1.2
    reid_distance_weight: float = 0.5
    reid_max_cost: float = 0.8
    max_lost_s: float = 5.0
    min_hits: int = 2
    feature_momentum: float = 0.8

    def __post_init__(self) -> None:
        if not 0.0 <= self.low_score <= self.high_score <= 1.0:
            raise ConfigError("need 0 <= low_score <= high_score <= 1")
        if self.max_lost_s < 0 or self.min_hits < 1:
            raise ConfigError("max_lost_s must be >= 0 and min_hits >= 1")


@dataclass(frozen=True)
class HmrConfig:
    """Camera-frame SMPL settings.

    Attributes:
        body_model_path: SMPL-format .npz or official .pkl; None: $GLAMR_SMPL_MODEL, else the
            project's default self-made model.
        refine_iterations: Gauss-Newton iterations of the 2D refinement (0: none; 2 by default:
            on vtest 4 gave the same median limb reprojection to 0.001 px at 0.4 ms more).
        refine_prior: weight (px per radian) of the prior to the IK limb rotations.
        min_keypoint_confidence: keypoints below this are ignored by PnP and refinement.
        shape_momentum: per-track EMA momentum of the bone lengths.
        shape_ridge: ridge weight of the betas fit (residuals are relative bone-length errors,
            so this is about (relative length noise / prior beta std)^2).
    """

    body_model_path: Path | None = None
    refine_iterations: int = 2
    refine_prior: float = 40.0
    min_keypoint_confidence: float = 0.3
    shape_momentum: float = 0.9
    shape_ridge: float = 2e-3


@dataclass(frozen=True)
class Stage1Config:
    """Stage I settings.

    Attributes:
        coarse_every: the coarse (HOG) detector covers the frame in this many vertical strips,
            one per frame, so that every frame costs about the same; each place is searched
            every ``len(strip_order(coarse_every, border_visits))`` frames or, at the two
            border strips, ``border_visits`` times as often.
        border_visits: the two border strips (where people enter the view) are visited this
            many times per cycle, the others once (see ``strip_order``).
        strip_overlap: strips overlap their neighbours by this many px on each side (people
            up to twice this wide always lie inside one strip).
        reject_memory: a coarse box in which nobody was found is skipped for this many cycles
            of the strips.
        covered_height_tol: a coarse box whose centre lies in a person already found, whose
            height matches within this factor, is that person and is not checked (0: only
            boxes with IoU > 0.5 count as found).
        box_roi_s: for this long after a person is lost, the landmark model is also tried on
            an ROI built from the predicted box (when the detector does not fire).
        duplicate_distance: two candidates are the same person when their limb landmarks lie
            within this fraction of the person's height of each other (median).
        crop_scale: side of the detector's square crop / coarse box height.
        crop_scale_retry: second try when the first crop finds nobody (0: none).
        coarse_box_first: a coarse box is checked with the landmark model on the box before
            the detector crops (False: after them). With ``crop_scale_retry=0`` it halved the
            cost of the checks on vtest and lowered the p95 by 2-4 ms, but found 1-2 fewer
            boxes and gave 2 more false positives (docs/stage1.md, runs Fb / F); not default.
        track_crop_scale: side of the detector's crop / predicted box height (known people).
        min_pose_score: landmark pose flag needed to accept a person.
        landmark_model: which landmark model file (``landmarks.LANDMARK_MODELS``): "int8mid"
            (the default: the full model without its segmentation output, its middle stages in
            int8; about 30 % less time per run, landmarks a median 0.6 px of the 256-px ROI
            from the float ones) or "float" (that model all float). On vtest, over five runs
            each: the same recall, a p95 cost 5-9 ms lower, a few more identity switches
            (docs/stage1.md, round 7). ``work_costs`` were fitted with "float".
        pose_detector_model: which file BlazePose's person detector on square crops runs
            (``detector.POSE_DETECTOR_MODELS``): "float" (the default: the fetched file) or
            "int8mid" (its 28x28 to 7x7 backbone stages and its feature pyramid, ops 15-84, in
            int8). On an AVX-512 VNNI CPU an int8mid run costs 3.8 instead of 7.1 ms: stage I
            on the demo bag 14.7-15.1 / 22.5-25.0 ms per person-frame (median / p95) against
            15.8-16.7 / 25.2-30.1, and live at 10 Hz 2 instead of 13-14 of 800 frames dropped,
            latency p95 3.14-3.18 instead of 3.31-3.44 s; on an AVX2-only CPU int8 is no
            faster. Its detections move less than +-1 grey level of input noise moves the
            float model's, and vtest's recall is the same (five runs each), but over 26 pairs
            of bag runs its outputs put the farthest person farther in 19 and jump more often
            (docs/stage1.md, round 12), so it is not the default: a robot that needs the
            latency can choose it. ``work_costs`` (a model of the cost, not a clock) were
            fitted with the float files, so the edge-tile gate visits the same tiles with
            either.
        keypoint_format: COCO17 or OPENPOSE18.
        max_people: at most this many people are processed per frame.
        search_lost_s: a lost track is searched for around its predicted box for this long
            (s), at most ``box_roi_s`` without the detector; after that only the coarse
            detector can bring it back.
        search_with_detector: that search starts with BlazePose's detector (False, the
            default: only the ROI built from the predicted box, within ``box_roi_s``; the
            detector found the lost person in 11 of 247 tries on vtest frames 0-399 and cost
            as much as a landmark run; without it the p95 cost was 7 ms lower, with the same
            recall, docs/stage1.md).
        search_every: after the first frame of a loss, a lost track is searched on every
            this many frames only (spreads the cost; on vtest 2 gave a 2.6 ms lower p95 and
            4 fewer boxes of all people found, docs/stage1.md).
        box_pad: person box = landmark extent padded by (left/right, top, bottom) x height.
        split_aspect: a person box at least this wide (x its height) may hold two people side
            by side (one person walking is up to about 0.45); the landmark model is then tried
            on its two ends.
        split_every: that split is tried every this many frames (0: never); it costs two
            landmark runs per wide box.
        confirm_coarse: a new person found by checking a coarse (HOG) box with BlazePose (two
            independent detectors agree) gets an id in the frame where it is found, instead of
            after ``TrackerConfig.min_hits`` frames (other new tracks still wait).
        edge_tiles_every: BlazePose's detector runs on one square tile along the bottom edge
            every this many frames (0: never), the tiles in ``strip_order`` (the two corner
            tiles ``border_visits`` times per cycle); a find counts only if its landmarks are
            taller than wide, and where a find was rejected the tile skips the landmark run
            for ``reject_memory`` cycles. People walking in from below the image are cut off
            at first, and HOG, which needs the whole body in its window, does not propose
            them; the detector keys on the face and upper body.
        edge_tile_side: side of those tiles / image height (the tiles cover the bottom edge
            side by side, overlapping evenly).
        edge_tile_budget_ms: a scheduled tile visit runs only when this frame's work so far
            plus the visit and the people's share of the rest of the frame, priced by
            ``work_costs``, comes to at most this many ms per person found so far (with
            nobody found the visit runs); 0: every scheduled visit runs. A tile skipped this
            way keeps its turn. The price is a model, not a clock, so a run stays
            reproducible: the same input gives the same visits on any machine.
        work_costs: nominal CPU cost of each kind of work, for that gate.
        landmark_max_period: the landmark model runs on a stable track's carried-over ROI at
            least every this many frames (1: every frame, as before this setting). A track's
            period starts at 1, grows by one after each run that finds it stable (pose flag
            at least ``landmark_stable_score``, ``landmark_stable_hits`` observed frames in a
            row, the filter's innovation at most ``landmark_max_innovation``, a box narrower
            than ``split_aspect``) up to this, and drops back to 1 after any run that does
            not. Each skipped frame also needs the track's predicted box, widened by
            ``landmark_clearance``, inside the image and clear of every other track's. On a
            skipped frame the person is reported ``visible=False`` with the filter's box and
            zero-confidence keypoints (no fresh evidence: stage II fills the frame), and the
            tracker holds the track (``Track.held``) instead of losing it. 1 (off) by
            default: on the demo bag 4 held 32 % of the person-frames and cut the median cost
            22 %, but stage IV, without evidence on those frames, let the camera centre drift
            23 % further and the bodies reproject 14 % worse; 2 held 25 %, cut the median 7 %
            and the p95 not at all, and moved those figures 5 % and 1 % (docs/stage1.md,
            round 10).
        landmark_workers: the landmark runs on the tracked people's carried-over ROIs (the
            first and largest part of a frame's work) run on this many interpreters in as many
            threads (litert releases the GIL while it runs); the results are the same as one
            after the other (1, the default). On this 2-core machine, 2 made stage I's wall
            time per person-frame 7 % shorter in process (median 28.5 -> 26.4 ms) for 9 % more
            CPU (28.5 -> 31.2 ms), and did not speed up the node graph, whose processes already
            keep both cores busy (real-time factor 0.63 with 1, 0.61 with 2, one run each;
            docs/stage1.md, round 11); on a robot with idle cores it shortens stage I's latency.
        landmark_stable_score: pose flag a run must give for the track's period to grow.
        landmark_stable_hits: observed frames in a row (``Track.hits``; a new or recovered
            track starts at 1, skipped frames do not count) before a track may be skipped.
        landmark_max_innovation: the distance between the last observed box centre and the
            filter's prediction (box heights, ``Track.innovation``) above which the motion is
            unusual and the period drops to 1.
        landmark_clearance: a track is skipped only if its predicted box, widened by this x
            its height on every side, lies inside the image and overlaps no other track's
            predicted box (people near each other or the border run every frame; tracks
            lost for longer than ``search_lost_s``, whose boxes drift, do not count).
        detector: which person detector proposes new people on the strips, by its name in
            ``seams.DETECTORS`` ("hog", the default: OpenCV's HOG people detector with
            ``hog``); a :class:`~glamr_core.perception.seams.PersonDetector`.
        keypoint_model: which keypoint model finds each person's keypoints, by its name in
            ``seams.KEYPOINT_MODELS`` ("blazepose", the default: BlazePose's detector on
            crops and its landmark model ``landmark_model``); a
            :class:`~glamr_core.perception.seams.KeypointModel`. The camera-frame SMPL fit
            needs its 3D keypoints.
        model_dir: BlazePose model folder (None: the default cache).
        hog: coarse detector settings (``detector="hog"``).
        tracker: association settings.
        hmr: camera-frame SMPL settings.
    """

    coarse_every: int = 6
    border_visits: int = 2
    strip_overlap: int = 56
    reject_memory: int = 2
    covered_height_tol: float = 1.3
    box_roi_s: float = 0.5
    duplicate_distance: float = 0.1
    crop_scale: float = 1.3
    crop_scale_retry: float = 1.8
    coarse_box_first: bool = False
    track_crop_scale: float = 1.6
    min_pose_score: float = 0.5
    landmark_model: str = "int8mid"
    pose_detector_model: str = "float"
    landmark_workers: int = 1
    keypoint_format: KeypointFormat = KeypointFormat.COCO17
    max_people: int = 20
    search_lost_s: float = 0.5
    search_with_detector: bool = False
    search_every: int = 1
    box_pad: tuple[float, float, float] = (0.03, 0.12, 0.04)
    split_aspect: float = 0.5
    split_every: int = 2
    confirm_coarse: bool = True
    edge_tiles_every: int = 1
    edge_tile_side: float = 0.4
    edge_tile_budget_ms: float = 45.0
    work_costs: WorkCosts = field(default_factory=WorkCosts)
    landmark_max_period: int = 1
    landmark_stable_score: float = 0.9
    landmark_stable_hits: int = 3
    landmark_max_innovation: float = 0.1
    landmark_clearance: float = 0.1
    detector: str = "hog"
    keypoint_model: str = "blazepose"
    model_dir: Path | None = None
    hog: HogConfig = field(default_factory=HogConfig)
    tracker: TrackerConfig = field(default_factory=TrackerConfig)
    hmr: HmrConfig = field(default_factory=HmrConfig)

    def __post_init__(self) -> None:
        check_name("detector", self.detector)
        check_name("keypoint_model", self.keypoint_model)
        if self.landmark_model not in LANDMARK_MODEL_NAMES:
            raise ConfigError(
                f"Stage1Config.landmark_model must be one of {sorted(LANDMARK_MODEL_NAMES)}, got "
                f"{self.landmark_model!r}"
            )
        if self.pose_detector_model not in POSE_DETECTOR_MODEL_NAMES:
            raise ConfigError(
                "Stage1Config.pose_detector_model must be one of "
                f"{sorted(POSE_DETECTOR_MODEL_NAMES)}, got {self.pose_detector_model!r}"
            )
        if self.landmark_workers < 1:
            raise ConfigError(
                f"Stage1Config.landmark_workers must be >= 1, got {self.landmark_workers}"
            )
        if (
            self.edge_tiles_every < 0
            or not 0.05 <= self.edge_tile_side <= 1.0
            or not self.edge_tile_budget_ms >= 0.0
        ):
            raise ConfigError(
                "Stage1Config.edge_tiles_every and edge_tile_budget_ms must be >= 0 and "
                "edge_tile_side in [0.05, 1], got "
                f"{self.edge_tiles_every}, {self.edge_tile_budget_ms}, {self.edge_tile_side}"
            )
        if (
            self.landmark_max_period < 1
            or self.landmark_stable_hits < 1
            or not self.landmark_max_innovation >= 0.0
            or not self.landmark_clearance >= 0.0
        ):
            raise ConfigError(
                "Stage1Config.landmark_max_period and landmark_stable_hits must be >= 1, "
                "landmark_max_innovation and landmark_clearance >= 0, got "
                f"{self.landmark_max_period}, {self.landmark_stable_hits}, "
                f"{self.landmark_max_innovation}, {self.landmark_clearance}"
            )
        if self.coarse_every < 1 or self.border_visits < 1 or self.search_every < 1:
            raise ConfigError(
                "Stage1Config.coarse_every, border_visits and search_every must be >= 1, got "
                f"{self.coarse_every}, {self.border_visits}, {self.search_every}"
            )
