"""Stage I on real frames of vtest.avi (needs the BlazePose files and the shared video)."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from glamr_core.errors import ConfigError, InputDataError
from glamr_core.paths import data_dir, repo_root
from glamr_core.perception.gt_tool import score
from glamr_core.perception.models import FETCH_COMMAND, POSE_LANDMARK_FULL, default_model_dir
from glamr_core.perception.schedule import Schedule, WorkCosts, edge_tiles
from glamr_core.perception.stage1 import Stage1, Stage1Config
from glamr_core.perception.video import iter_frames, run_bag, run_video
from glamr_core.types import CameraIntrinsics, FrameObservations, KeypointFormat

VIDEO = data_dir() / "videos" / "vtest.avi"
pytestmark = [
    pytest.mark.skipif(
        not (default_model_dir() / POSE_LANDMARK_FULL.name).exists(),
        reason=f"BlazePose files not fetched ({FETCH_COMMAND})",
    ),
    pytest.mark.skipif(not VIDEO.exists(), reason=f"{VIDEO} missing"),
]


def test_first_frames_people_keypoints_and_smpl() -> None:
    # every tracked person's keypoints and SMPL on frame 11: the landmark model on every track
    # every frame (landmark_max_period=1, the default); the schedule is the next test
    stage = Stage1(Stage1Config(landmark_max_period=1))
    k = CameraIntrinsics.default_for(768, 576)
    outs = []
    for i, bgr in enumerate(iter_frames(VIDEO, 12)):
        outs.append(stage.step(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), i * 100_000_000, i, k))
    first = [p for p in outs[0].people if p.visible]
    assert len(first) == 3  # the three people of frame 0 (tests/data/vtest_gt.json)
    last = outs[-1]
    ids = {p.track_id for p in last.people if p.visible}
    # same ids 11 frames later; a man walking in at the right edge is found there at frame 11
    assert {p.track_id for p in first} <= ids and len(ids) <= 4
    for p in last.people:
        assert p.keypoint_format == KeypointFormat.COCO17 and p.keypoints_2d.shape == (17, 3)
        x0, y0, x1, _ = p.bbox
        kp = p.keypoints_2d[p.keypoints_2d[:, 2] > 0.5]
        assert np.all((kp[:, 0] > x0 - 5) & (kp[:, 0] < x1 + 5) & (kp[:, 1] > y0 - 5))
        assert 5.0 < p.root_position[2] < 40.0  # people 70-100 px tall, f = 960 px
        assert p.joints_3d.shape == (24, 3) and p.body_pose.shape == (23, 3)
        assert stage.last_reprojection[p.track_id] < 5.0
    with pytest.raises(InputDataError, match="RGB"):
        stage.step(np.zeros((10, 10), np.uint8), 0, 0, k)


def test_parallel_landmark_runs_give_the_same_observations() -> None:
    """landmark_workers 2 runs the tracked people's landmark models in two threads: the same
    people, ids, keypoints and SMPL fits as one after the other, and the same work counts."""
    k = CameraIntrinsics.default_for(768, 576)
    frames = [cv2.cvtColor(b, cv2.COLOR_BGR2RGB) for b in iter_frames(VIDEO, 8)]
    runs = []
    for workers in (1, 2):
        stage = Stage1(Stage1Config(landmark_workers=workers))
        outs = [stage.step(f, i * 100_000_000, i, k) for i, f in enumerate(frames)]
        runs.append((outs, stage.work))
    (a, wa), (b, wb) = runs
    assert wa == wb and wa["landmark"] >= 1
    assert sum(p.visible for p in a[-1].people) >= 3
    for fa, fb in zip(a, b, strict=True):
        assert [p.track_id for p in fa.people] == [p.track_id for p in fb.people]
        for pa, pb in zip(fa.people, fb.people, strict=True):
            np.testing.assert_array_equal(pa.keypoints_2d, pb.keypoints_2d)
            np.testing.assert_array_equal(pa.joints_3d, pb.joints_3d)
    with pytest.raises(ConfigError, match="landmark_workers"):
        Stage1Config(landmark_workers=0)


def test_the_landmark_schedule_holds_people_on_real_frames_and_keeps_their_ids() -> None:
    """The landmark schedule at period 2 (off by default) on vtest frames 0-11: the three people of
    frame 0 keep their ids to frame 11, every frame reporting each of them either visible
    (keypoints, a fit under 5 px) or held (visible=False, no keypoints, the filter's box
    overlapping the one of their last visible frame), and some person-frames held.

    With the default (float) person detector: on frame 3 both detector files leave a duplicate
    of the person at the right (three candidates 0.10-0.17 of their height apart, just over
    ``duplicate_distance``), and which of the two tracks keeps the person on frame 4 is a tie
    that sub-pixel differences decide (the part-int8 detector's give it to the new one;
    docs/stage1.md, round 12). This test is about the schedule, not that tie."""
    assert Stage1Config().landmark_max_period == 1  # off by default (docs/stage1.md, round 10)
    assert Stage1Config().pose_detector_model == "float"
    stage = Stage1(Stage1Config(landmark_max_period=2))
    k = CameraIntrinsics.default_for(768, 576)
    first: set[str] = set()
    last_box: dict[str, np.ndarray] = {}
    held_frames = 0
    for i, bgr in enumerate(iter_frames(VIDEO, 12)):
        obs = stage.step(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), i * 100_000_000, i, k)
        if i == 0:
            first = {p.track_id for p in obs.people if p.visible}
            assert len(first) == 3
        tracked = {p.track_id for p in obs.people if p.visible or p.track_id in stage.last_held}
        assert first <= tracked, i
        for p in obs.people:
            if p.visible:
                assert stage.last_reprojection[p.track_id] < 5.0
                last_box[p.track_id] = p.bbox
            elif p.track_id in stage.last_held:
                held_frames += 1
                assert p.confidence == 0.0 and np.all(p.keypoints_2d[:, 2] == 0.0)
                a, b = p.bbox, last_box[p.track_id]
                assert min(a[2], b[2]) > max(a[0], b[0]) and min(a[3], b[3]) > max(a[1], b[1])
    assert held_frames >= 5


@pytest.mark.slow
def test_whole_video_recall_and_identities_do_not_regress() -> None:
    """Guards the measured level (docs/results/stage1_vtest.md, the default int8mid landmark
    model and float person detector: recall 0.899 for people >= 80 px, precision 0.965, 8
    switches within the re-id window; with the int8mid detector 0.884 / 0.957 / 10,
    docs/stage1.md round 12). Under +-1 grey-level dither (five runs,
    docs/results/stage1_vtest_spread.md) the same code gives recall 0.855-0.899, precision
    0.940-0.965 and 5-15 switches within the window (the int8mid detector 0.855-0.884 /
    0.948-0.965 / 6-10, stage1_vtest_spread_int8_detector.md; the float landmark model,
    earlier, 0.870-0.913 / 0.932-0.965 / 2-9, stage1_vtest_spread_float.md): one run's
    figures are that noisy. The
    issue's target is recall 0.9. With the landmark schedule (``landmark_max_period`` 2, off
    by default) about 30 % of the person-frames are held (reported without fresh keypoints,
    the filter's box), so the boxes are scored with the held ones counted (period 2,
    undithered: 0.884, precision 0.949, 7 switches within the window; visible boxes alone
    0.681, docs/results/stage1_vtest_period2.md); at the default nothing is held and both
    scores are the same."""
    gt = json.loads((repo_root() / "tests" / "data" / "vtest_gt.json").read_text())
    run = run_video(VIDEO, 10.0)
    res = score(run, gt, 80.0, count_held=True)
    assert res["recall_tall"] >= 0.86
    assert res["precision"] >= 0.93
    assert res["id_switches_within_reid_window"] <= 10
    assert score(run, gt, 80.0)["recall_tall"] >= 0.55  # visible boxes only


def test_bag_run_uses_camera_info(tmp_path: Path) -> None:
    from glamr_core.virtual_camera import AxisPath, CameraPath
    from glamr_ros.tools.make_bag import MakeBagConfig, make_bag

    bag = tmp_path / "pan"
    make_bag(
        MakeBagConfig(
            video=VIDEO, out=bag, fps=10.0, max_frames=3, image_format="jpeg",
            path=CameraPath(pan=AxisPath(amplitude_deg=4.0, period_s=10.0)), progress=False,
        )
    )  # fmt: skip
    rec = run_bag(bag)
    assert rec["frames"] == 3 and rec["camera_info_used"]
    # the zoomed virtual view (1.27x) cuts the right-hand person of frame 0 at the border
    assert len([p for p in rec["records"][0]["people"] if p["visible"]]) >= 2
    assert all(
        p["reprojection_px"] < 5.0 for r in rec["records"] for p in r["people"] if p["visible"]
    )


@pytest.mark.parametrize("edge", [24, 48])
def test_hog_strip_boxes_are_in_image_pixels_at_the_right_edge(edge: int) -> None:
    """Frame 117: the woman walking in at the right edge (ground truth [714, 221, 752, 311]) is
    found by the rightmost strip's HOG, in full-image pixels, with either edge padding; the
    full-frame search finds her at the same place."""
    from glamr_core.perception.detector import HogConfig, HogPeopleDetector
    from glamr_core.perception.tracker import iou_matrix

    bgr = list(iter_frames(VIDEO, 118))[117]
    hog = HogPeopleDetector(HogConfig(edge_border=edge))
    woman = np.array([[714.0, 221.0, 752.0, 311.0]])
    for columns in [(584, 768), None]:
        boxes, _ = hog.detect(bgr, columns)
        assert len(boxes) and iou_matrix(woman, boxes).max() >= 0.4, (edge, columns, boxes)


@pytest.mark.parametrize("confirm", [True, False])
def test_person_found_in_a_coarse_box_gets_an_id_in_that_frame(confirm: bool) -> None:
    """Frame 0 of vtest with its right part painted over, then the real frame 0 twice: the man
    at x 637-683 appears in the second image, where the coarse detector (the whole frame,
    ``coarse_every=1``) finds him and BlazePose confirms him. With ``confirm_coarse`` he is
    reported there; without, only one frame later (the tracker's ``min_hits``)."""
    bgr = next(iter_frames(VIDEO, 1))
    rgb = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
    hidden = rgb.copy()
    hidden[:, 600:] = hidden[:, 560:561]  # repeat one column of grass and road
    stage = Stage1(Stage1Config(coarse_every=1, confirm_coarse=confirm))
    k = CameraIntrinsics.default_for(768, 576)

    def right_side(obs: FrameObservations) -> list[str]:
        return [p.track_id for p in obs.people if p.visible and p.bbox[0] > 600]

    assert right_side(stage.step(hidden, 0, 0, k)) == []
    found = right_side(stage.step(rgb, 100_000_000, 1, k))
    later = right_side(stage.step(rgb, 200_000_000, 2, k))
    assert len(later) == 1
    assert found == (later if confirm else [])


def test_edge_tile_finds_a_person_walking_in_from_below_and_rejects_a_flat_object() -> None:
    """vtest 505: a man walking in at the bottom-right corner (HOG proposes nobody there until
    527); the bottom-left tile holds a flat object (about 60 x 25 px) that BlazePose's
    detector and landmark model take for a person, rejected by the shape test and then
    remembered (no landmark run on the next visit)."""
    frames = dict(enumerate(iter_frames(VIDEO, 506)))
    rgb = cv2.cvtColor(frames[505], cv2.COLOR_BGR2RGB)
    stage = Stage1(Stage1Config(edge_tiles_every=1))
    tiles = edge_tiles(768, 576, stage.config.edge_tile_side)
    lm = stage._edge_tile(rgb, *tiles[-1], [], 6)
    assert lm is not None
    x0, y0, x1, y1 = lm.box()
    assert 700 < (x0 + x1) / 2 < 766 and y1 > 540 and y1 - y0 > 80  # the man (GT 705-766)
    assert stage._edge_tile(rgb, *tiles[-1], [lm], 6) is None  # already found: skipped
    assert stage._edge_tile(rgb, *tiles[0], [], 6) is None
    assert len(stage._tile_rejected) == 1  # the flat object at the left
    runs = []
    real = stage._landmarks_at
    stage._landmarks_at = lambda img, roi: runs.append(roi) or real(img, roi)  # type: ignore[method-assign]
    assert stage._edge_tile(rgb, *tiles[0], [], 6) is None and not runs


def test_edge_tile_gate_skips_visits_over_budget_and_keeps_their_turn() -> None:
    """``edge_tile_budget_ms``: a frame whose nominal cost so far (plus the tile and the people)
    per person exceeds the budget gets no tile visit, and the skipped tile is the next one
    visited; with budget 0 every scheduled visit runs."""
    frames = list(iter_frames(VIDEO, 3))
    k = CameraIntrinsics.default_for(768, 576)
    stage = Stage1(Stage1Config(edge_tiles_every=1, edge_tile_budget_ms=1.0))
    for i, bgr in enumerate(frames):
        stage.step(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), i * 100_000_000, i, k)
        assert stage.schedule.tile_k == 0 and stage.timings["edge"] < 1e-4
        assert stage.work["landmark"] >= 2 and stage.work["hog_kpx"] > 50  # 3 people, a strip
    stage.config = Stage1Config(edge_tiles_every=1, edge_tile_budget_ms=0.0)
    stage.step(cv2.cvtColor(frames[0], cv2.COLOR_BGR2RGB), 300_000_000, 3, k)
    assert stage.schedule.tile_k == 1  # the first tile in the schedule, not the fourth
    assert stage.work["detector"] >= 1  # the tile's detector run is counted
    # the gate's arithmetic with the nominal costs
    w = WorkCosts(frame_ms=5, landmark_ms=10, detector_ms=10, hog_ms_per_kpx=0.1, person_ms=2)
    cfg = Stage1Config(edge_tiles_every=1, edge_tile_budget_ms=30.0, work_costs=w)
    work = {"landmark": 3, "detector": 0, "hog_kpx": 200.0}
    assert w.tile_ms == 13.0
    # 5 + 30 + 20 + 2 n + 13 = 68 + 2 n against 30 n
    assert not Schedule.tile_affordable(cfg, work, 2) and Schedule.tile_affordable(cfg, work, 3)
    assert Schedule.tile_affordable(cfg, work, 0)  # nobody found yet: nobody's cost rises
    with pytest.raises(ConfigError):
        Stage1Config(edge_tile_budget_ms=-1.0)
    with pytest.raises(ConfigError):
        WorkCosts(landmark_ms=float("nan"))


def test_ceiling_tells_what_each_way_of_finding_people_can_find(tmp_path: Path) -> None:
    """bench --ceiling on vtest frames 0 and 39: the five people who stand clear are found by
    the real ways; the paper talker of frame 39 (half behind the sign he holds, beside the
    jeans talker) by none of them, only by an ROI placed with the true box's help."""
    from glamr_core.perception.bench import main

    gt = json.loads((repo_root() / "tests" / "data" / "vtest_gt.json").read_text())
    sub = tmp_path / "gt.json"
    sub.write_text(json.dumps({"frames": {k: gt["frames"][k] for k in ("0", "39")}}))
    out = tmp_path / "ceiling"
    assert main(["--ceiling", "--gt", str(sub), "--out", str(out)]) == 0
    cl = json.loads(out.with_suffix(".json").read_text())
    assert cl["people"] == 6  # >= 80 px: 2 in frame 0, 4 in frame 39 (?39_A2? is 79 px)
    assert [(m["frame"], m["id"]) for m in cl["missed_by_every_real_way"]] == [
        (39, "paper_talker")
    ]
    assert cl["found"]["any_of_those"] == 5 and cl["found"]["roi_grid"] == 6
    for r in cl["rows"]:
        b = r["best_iou"]
        assert b["any_of_those"] == max(b["hog_check"], b["detector_crop"], b["box_roi"])
        assert b["roi_grid"] >= b["box_roi"]
        assert ("any_of_those" in r["found"]) == (r["id"] != "paper_talker")
        assert "roi_grid" in r["found"]
    assert "Found by none of the first three: 39 paper_talker" in out.with_suffix(".md").read_text()


class _FixedBoxes:
    """A stand-in for a new person detector: it 'sees' fixed boxes (tight, person_fraction 1),
    those whose centre lies in the strip asked for."""

    person_fraction = 1.0

    def __init__(self, boxes: np.ndarray) -> None:
        self.boxes = np.asarray(boxes, dtype=float).reshape(-1, 4)
        self.last_area_px = 0
        self.calls: list[tuple[int, int] | None] = []

    def detect(
        self, image: np.ndarray, columns: tuple[int, int] | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        assert image.ndim == 3 and image.dtype == np.uint8
        self.calls.append(columns)
        b = self.boxes
        if columns is not None:
            cx = (b[:, 0] + b[:, 2]) / 2
            b = b[(cx >= columns[0]) & (cx < columns[1])]
        return b.copy(), np.ones(len(b))


def test_a_person_detector_registered_by_name_drives_stage1(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """The detector seam: a new detector is one class plus one DETECTORS entry, and Stage I
    built with its name proposes new people from its boxes alone. On vtest frame 0 (edge tiles
    off, so nothing else proposes anyone), the three people's true boxes (tests/data/vtest_gt)
    give those three people, with ids at once; no boxes give nobody."""
    from glamr_core.perception import seams
    from glamr_core.perception.tracker import iou_matrix

    gt = json.loads((repo_root() / "tests" / "data" / "vtest_gt.json").read_text())
    true = np.array([p["box"] for p in gt["frames"]["0"]], dtype=float)
    monkeypatch.setitem(seams.DETECTORS, "fixed", lambda config: _FixedBoxes(true))
    monkeypatch.setitem(seams.DETECTORS, "blind", lambda config: _FixedBoxes(np.zeros((0, 4))))
    frames = [cv2.cvtColor(f, cv2.COLOR_BGR2RGB) for f in iter_frames(VIDEO, 2)]
    k = CameraIntrinsics.default_for(768, 576)
    for name, want in (("fixed", 3), ("blind", 0)):
        stage = Stage1(Stage1Config(detector=name, edge_tiles_every=0))
        assert isinstance(stage.coarse, _FixedBoxes)
        seen = [p.bbox for p in stage.step(frames[0], 0, 0, k).people if p.visible]
        assert len(seen) == want, (name, seen)
        if want:
            assert (iou_matrix(true, np.array(seen)).max(axis=1) >= 0.5).all()
        stage.step(frames[1], 100_000_000, 1, k)
        assert stage.coarse.calls[0] is None  # the first frame: the whole frame
        # frame 1: a strip while people are tracked, else the whole frame again
        assert len(stage.coarse.calls) == 2 and (stage.coarse.calls[1] is None) == (want == 0)
