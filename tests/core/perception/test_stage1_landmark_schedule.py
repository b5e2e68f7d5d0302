"""The per-track landmark schedule (``Stage1Config.landmark_max_period``) on synthetic people:
a fake keypoint model that 'sees' the people of a scripted scene (no model files needed) and a
fake coarse detector that proposes their boxes."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pytest

from glamr_core.errors import ConfigError
from glamr_core.perception import seams
from glamr_core.perception.hmr import _rodrigues, default_joint_model, project
from glamr_core.perception.landmarks import PoseLandmarks, PoseRoi, blazepose_keypoints
from glamr_core.perception.seams import PersonKeypoints
from glamr_core.perception.stage1 import Stage1, Stage1Config, person_box
from glamr_core.perception.tracker import Detection, Tracker, iou_matrix
from glamr_core.types import CameraIntrinsics, FrameObservations
from tests.core.perception.test_hmr import landmark_points

K = CameraIntrinsics.default_for(640, 480)
IMAGE = np.full((480, 640, 3), 120, np.uint8)
_FLIP = _rodrigues(np.array([np.pi, 0.0, 0.0]))  # SMPL y-up -> camera y-down
_REST = default_joint_model(None).rest_joints(np.zeros(10)) @ _FLIP.T
for _s, _e, _w, _h in ((16, 18, 20, 22), (17, 19, 21, 23)):  # arms down, not the T pose
    _REST[_e] = _REST[_s] + (0.0, 0.28, 0.0)
    _REST[_w] = _REST[_e] + (0.0, 0.25, 0.0)
    _REST[_h] = _REST[_w] + (0.0, 0.08, 0.0)


@dataclass
class Scene:
    """People as camera-frame pelvis positions (m) per frame, and the pose flag the fake model
    gives each (1.0 unless scripted)."""

    paths: dict[str, np.ndarray]  # name -> (T, 3)
    scores: dict[tuple[str, int], float] = field(default_factory=dict)
    frame: int = 0
    runs: list[tuple[int, str]] = field(default_factory=list)  # (frame, person) per model run

    def landmarks(self, name: str) -> PoseLandmarks:
        joints = _REST - _REST[0] + self.paths[name][self.frame]
        pts = landmark_points(joints)
        pts[21], pts[22], pts[29], pts[30] = pts[15], pts[16], pts[27], pts[28]
        pts[1] = pts[2] = pts[3] = pts[4] = pts[5] = pts[6] = joints[15]
        pts[9] = pts[10] = joints[15] + (0, 0.05, 0)
        mid_hip = (pts[23] + pts[24]) / 2
        pts[33] = mid_hip
        pts[34] = mid_hip + np.array([0.0, -0.9, 0.0])  # the full-body scale point, above
        uv = project(pts, K)
        return PoseLandmarks(
            image_xyz=np.concatenate([uv, np.zeros((39, 1))], axis=1),
            visibility=np.full(39, 0.95), presence=np.full(39, 0.99), world=pts - mid_hip,
            pose_score=self.scores.get((name, self.frame), 1.0), roi=PoseRoi(0, 0, 100, 0),
        )  # fmt: skip

    def box(self, name: str) -> np.ndarray:
        b = blazepose_keypoints(self.landmarks(name)).box()
        return np.asarray(b, dtype=float)


class FakeKeypointModel:
    """Finds the scene person whose hip centre lies nearest the ROI centre, within a quarter of
    its side; nobody (pose flag 0) otherwise. Its detector finds nobody (the checks fall back to
    the landmark model on the box)."""

    def __init__(self, scene: Scene) -> None:
        self.scene = scene

    def detect_crop(self, rgb: np.ndarray, cx: float, cy: float, side: float) -> list[Any]:
        return []

    def roi_from_detection(self, det: Any) -> Any:
        raise AssertionError("the fake detector finds nobody")

    def run(self, rgb: np.ndarray, roi: PoseRoi) -> PersonKeypoints:
        best, dist = None, 0.25 * roi.side
        for name in self.scene.paths:
            lm = self.scene.landmarks(name)
            d = float(np.hypot(*(lm.image_xyz[33, :2] - (roi.cx, roi.cy))))
            if d < dist:
                best, dist = name, d
        if best is None:
            lm = self.scene.landmarks(next(iter(self.scene.paths)))
            lm.pose_score = 0.0
            return blazepose_keypoints(lm)
        self.scene.runs.append((self.scene.frame, best))
        return blazepose_keypoints(self.scene.landmarks(best))

    def next_roi(self, person: PersonKeypoints) -> Any:
        return person.source.next_roi()


class FakeBoxes:
    """Proposes every scene person's box (tight) in the columns asked for."""

    person_fraction = 1.0
    last_area_px = 0

    def __init__(self, scene: Scene) -> None:
        self.scene = scene

    def detect(self, image: np.ndarray, columns: tuple[int, int] | None = None) -> Any:
        boxes = np.array([self.scene.box(n) for n in self.scene.paths]).reshape(-1, 4)
        if columns is not None:
            cx = (boxes[:, 0] + boxes[:, 2]) / 2
            boxes = boxes[(cx >= columns[0]) & (cx < columns[1])]
        return boxes, np.ones(len(boxes))


def walk(start: tuple[float, float, float], step: tuple[float, float, float], n: int) -> np.ndarray:
    return np.asarray(start) + np.arange(n)[:, None] * np.asarray(step)


def run_scene(
    monkeypatch: pytest.MonkeyPatch, scene: Scene, frames: int, **config: Any
) -> tuple[Stage1, list[FrameObservations], list[int], list[set[str]]]:
    """Stage I over the scene; returns the stage, the observations, the landmark runs per frame
    and the held track ids per frame."""
    monkeypatch.setitem(seams.KEYPOINT_MODELS, "fake", lambda c: FakeKeypointModel(scene))
    monkeypatch.setitem(seams.DETECTORS, "fake", lambda c: FakeBoxes(scene))
    cfg = {"edge_tiles_every": 0, "split_every": 0, "coarse_every": 1, **config}
    stage = Stage1(Stage1Config(detector="fake", keypoint_model="fake", **cfg))
    obs, runs, held = [], [], []
    for f in range(frames):
        scene.frame = f
        obs.append(stage.step(IMAGE, f * 100_000_000, f, K))
        runs.append(sum(1 for fr, _ in scene.runs if fr == f))
        held.append(set(stage.last_held))
    return stage, obs, runs, held


def one_walker(n: int = 20) -> Scene:
    return Scene({"a": walk((0.0, 0.0, 10.0), (0.02, 0.0, 0.0), n)})  # 1.9 px per frame


def test_a_stable_track_runs_the_landmark_model_every_period_frames(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """One person walking steadily in the middle: the period grows 1, 2, 3 (hits >= 3 from
    frame 1: a first-frame track starts at min_hits=2) and stays at 3, so the tracked ROI runs
    on frames 0, 1, 3, 6, 9, ...; the other frames report the track held, with the filter's
    box, no keypoints and visible=False, under the same id."""
    scene = one_walker(20)
    stage, obs, runs, held = run_scene(monkeypatch, scene, 20, landmark_max_period=3)
    cfg = stage.config
    ran = [f for f in range(20) if runs[f]]
    assert ran == [0, 1, 3, 6, 9, 12, 15, 18]
    assert all(runs[f] == 1 for f in ran)  # the coarse boxes on her are covered
    ids = {p.track_id for o in obs for p in o.people}
    assert ids == {"0"}
    for f, o in enumerate(obs):
        (p,) = o.people
        assert p.visible == (f in ran)
        assert held[f] == (set() if f in ran else {"0"})
        if not p.visible:
            assert p.confidence == 0.0 and np.all(p.keypoints_2d[:, 2] == 0.0)
            scene.frame = f
            true = person_box(blazepose_keypoints(scene.landmarks("a")), cfg.box_pad)[None]
            assert iou_matrix(true, p.bbox[None])[0, 0] > 0.7  # the filter's prediction


def test_period_one_runs_every_frame_as_before(monkeypatch: pytest.MonkeyPatch) -> None:
    _, obs, runs, held = run_scene(monkeypatch, one_walker(12), 12, landmark_max_period=1)
    assert runs == [1] * 12 and held == [set()] * 12
    assert all(p.visible for o in obs for p in o.people)


def test_a_lower_pose_flag_resets_the_period(monkeypatch: pytest.MonkeyPatch) -> None:
    """A run at frame 6 with a pose flag of 0.8 (a person, but below landmark_stable_score 0.9)
    sends the track back to every frame: runs at 6, 7, then 9 (period 2), 12 (3), ..."""
    scene = one_walker(16)
    scene.scores[("a", 6)] = 0.8
    _, _, runs, _ = run_scene(monkeypatch, scene, 16, landmark_max_period=3)
    assert [f for f in range(16) if runs[f]] == [0, 1, 3, 6, 7, 9, 12, 15]


def test_unusual_motion_resets_the_period(monkeypatch: pytest.MonkeyPatch) -> None:
    """The person jumps sideways by a third of her height between frames 8 and 9 (observed at
    9, a run of period 3 from 6): the filter's innovation is over landmark_max_innovation, so
    the next run is at once (10)."""
    path = walk((0.0, 0.0, 10.0), (0.02, 0.0, 0.0), 16)
    path[9:, 0] += 0.5
    scene = Scene({"a": path})
    _, obs, runs, _ = run_scene(monkeypatch, scene, 16, landmark_max_period=3)
    ran = [f for f in range(16) if runs[f]]
    assert ran[:6] == [0, 1, 3, 6, 9, 10]
    assert {p.track_id for o in obs for p in o.people} == {"0"}


def test_people_near_each_other_run_every_frame(monkeypatch: pytest.MonkeyPatch) -> None:
    """Two people walking towards each other: held while far apart, every frame once their
    boxes (widened by landmark_clearance) overlap."""
    n = 36
    scene = Scene({
        "a": walk((-1.6, 0.0, 10.0), (0.05, 0.0, 0.0), n),
        "b": walk((1.6, 0.0, 10.0), (-0.05, 0.0, 0.0), n),
    })  # fmt: skip
    _, _, runs, held = run_scene(
        monkeypatch, scene, n, landmark_max_period=3, landmark_clearance=0.25
    )
    assert any(held[f] for f in range(2, 10))  # apart: the schedule skips runs
    near = 0
    for f in range(n):
        scene.frame = f
        a, b = scene.box("a"), scene.box("b")
        h = a[3] - a[1]
        gap = max(a[0], b[0]) - min(a[2], b[2])  # < 0: the boxes overlap
        if gap < 0.15 * h:  # well inside the clearance (the filter's boxes lag a bit)
            near += 1
            assert held[f] == set(), f
            assert runs[f] >= 2, f  # both people's own runs (plus any search)
    assert near >= 5


def test_people_near_the_border_run_every_frame(monkeypatch: pytest.MonkeyPatch) -> None:
    """A person standing at the left border is never held."""
    scene = Scene({"a": walk((-4.0, 0.0, 10.0), (0.0, 0.0, 0.0), 12)})
    assert scene.box("a")[0] < 40  # within the clearance of the border
    _, _, runs, held = run_scene(monkeypatch, scene, 12, landmark_max_period=3)
    assert runs == [1] * 12 and held == [set()] * 12


def test_the_schedule_is_deterministic(monkeypatch: pytest.MonkeyPatch) -> None:
    """The schedule reads no clock: the same input twice gives the same observations."""
    outs = []
    for _ in range(2):
        scene = Scene({
            "a": walk((-1.6, 0.0, 10.0), (0.05, 0.0, 0.0), 25),
            "b": walk((1.6, 0.2, 12.0), (-0.05, 0.0, 0.0), 25),
        })  # fmt: skip
        _, obs, runs, held = run_scene(monkeypatch, scene, 25, landmark_max_period=4)
        outs.append((obs, runs, held))
    (o1, r1, h1), (o2, r2, h2) = outs
    assert r1 == r2 and h1 == h2 and any(h1)
    for a, b in zip(o1, o2, strict=True):
        assert [p.track_id for p in a.people] == [p.track_id for p in b.people]
        for p, q in zip(a.people, b.people, strict=True):
            assert p.visible == q.visible
            np.testing.assert_array_equal(p.bbox, q.bbox)
            np.testing.assert_array_equal(p.keypoints_2d, q.keypoints_2d)
            np.testing.assert_array_equal(p.root_position, q.root_position)


def test_config_rejects_a_bad_schedule() -> None:
    with pytest.raises(ConfigError, match="landmark_max_period"):
        Stage1Config(landmark_max_period=0)
    with pytest.raises(ConfigError, match="landmark_max_period"):
        Stage1Config(landmark_clearance=-1.0)


def _dx(x: float) -> np.ndarray:
    return np.array([x, 0.0, x, 0.0])


def test_tracker_holds_a_track_it_was_told_not_to_look_for() -> None:
    """``update(..., hold)``: an unmatched held track stays active (not lost), its hits
    unchanged, its filter predicting; one not held is lost. The innovation measures how far
    an observation lands from the prediction."""
    tr = Tracker()
    box = np.array([100.0, 100.0, 140.0, 200.0])
    feat = np.full(256, 1.0 / 256)
    for f in range(3):
        tr.update([Detection(box + _dx(2.0 * f), 0.95, feat, 0)], 0.1 * f)
    (t,) = tr.tracks
    assert t.state == "active" and t.hits == 4 and t.innovation < 0.02
    out = tr.update([], 0.3, frozenset({t.uid}))
    assert out == [t] and t.state == "active" and t.held and not t.visible and t.hits == 4
    tr.update([Detection(box + _dx(8.0), 0.95, feat, 0)], 0.4)
    assert t.visible and not t.held and t.hits == 5 and t.innovation < 0.02
    tr.update([Detection(box + _dx(30.0), 0.95, feat, 0)], 0.5)
    assert t.visible and t.innovation > 0.15  # 20 px (0.2 heights) off the prediction
    tr.update([], 0.6)
    assert t.state == "lost" and not t.held
