"""glamr_core.figures: the ground-truth-free figures of glamr run's summary (camera centre
travel, reprojection vs stage I's 2D keypoints, farthest person, feet vs a fitted ground plane,
frames without a camera rotation measurement)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from glamr_core import figures as F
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

K = CameraIntrinsics.default_for(384, 288)
# the camera looks along world +y (z up), from 1.5 m height, moving along x
R_WC = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])


def _scene(n: int = 10, shift_px: float = 0.0
           ) -> tuple[list[FrameWorldPoses], list[FrameObservations]]:  # fmt: skip
    rng = np.random.default_rng(0)
    frames, obs = [], []
    for t in range(n):
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = R_WC, [0.3 * t, 0.0, 1.5]
        humans, people = [], []
        for k, dist in enumerate((6.0, 12.0 + t)):
            j = rng.normal(0, 0.3, (24, 3)) + np.array([k * 2.0 - 1.0, dist, 0.9])
            j[[7, 8, 10, 11], 2] = 0.05 * np.array([1, 2, 0, 3])
            j[0] = [k * 2.0 - 1.0, dist, 0.9]
            pid = f"p{k}"
            humans.append(HumanPose(pid, True, 1.0, np.zeros((23, 3)), np.zeros(3), j[0].copy(),
                                    np.zeros(10), j))  # fmt: skip
            xc = (j - T[:3, 3]) @ T[:3, :3]
            uv = np.c_[K.fx * xc[:, 0] / xc[:, 2] + K.cx + shift_px,
                       K.fy * xc[:, 1] / xc[:, 2] + K.cy]
            kp = np.c_[uv, np.full(24, 0.9)]
            kp[0, 2] = 0.1  # a low-confidence point (and not shoulders-to-ankles anyway)
            people.append(PersonObservation(pid, True, 0.9, np.zeros(4), KeypointFormat.SMPL24,
                                            kp, np.zeros((23, 3)), np.zeros(3), np.zeros(3),
                                            np.zeros(10), np.zeros((24, 3))))  # fmt: skip
        frames.append(FrameWorldPoses(1000 + t, t, True, T, humans))
        obs.append(FrameObservations(1000 + t, t, K, people))
    return frames, obs


def test_camera_travel_reprojection_and_farthest_person() -> None:
    frames, obs = _scene()
    w = F.world_figures(frames, obs)
    assert abs(w["camera_centre"]["max_from_start_m"] - 2.7) < 1e-9
    assert abs(w["camera_centre"]["path_length_m"] - 2.7) < 1e-9
    assert w["reprojection_px"]["median"] < 1e-6
    assert w["reprojection_px"]["keypoints"] == 10 * 2 * 12
    shifted = F.world_figures(*_scene(shift_px=7.0))
    assert abs(shifted["reprojection_px"]["median"] - 7.0) < 1e-6
    assert abs(shifted["reprojection_px"]["p90"] - 7.0) < 1e-6
    far = np.linalg.norm(np.array([1.0, 21.0, 0.9]) - [2.7, 0.0, 1.5])
    assert abs(w["person_distance_m"]["max"] - far) < 1e-9


def test_a_person_stage_iv_split_off_is_still_paired_with_stage_ones_track() -> None:
    """Stage IV's id ``X#k`` (a re-entry too far from where X was last seen) is stage I's X:
    its keypoints still count in the reprojection figures (10 frames x 2 people x 12 joints)."""
    frames, obs = _scene(shift_px=3.0)
    for f in frames[5:]:
        f.humans[1] = dataclasses.replace(f.humans[1], track_id="p1#1")
    w = F.world_figures(frames, obs)
    assert w["reprojection_px"]["keypoints"] == 10 * 2 * 12
    assert abs(w["reprojection_px"]["median"] - 3.0) < 1e-6
    assert [split_origin(t) for t in ("p1#1", "12#3", "7", "a#b", "#2", "x#")] == [
        "p1", "12", "7", "a#b", "#2", "x#"]


def test_the_ground_plane_is_fit_to_the_feet_robustly() -> None:
    rng = np.random.default_rng(1)
    xy = rng.uniform(-10, 10, (300, 2))
    n_true = np.array([0.05, -0.03, 1.0]) / np.linalg.norm([0.05, -0.03, 1.0])
    z = (0.2 - n_true[0] * xy[:, 0] - n_true[1] * xy[:, 1]) / n_true[2]
    P = np.c_[xy, z + rng.normal(0, 0.01, 300)]
    P[:20, 2] += 1.5  # 20 floating feet
    n, d = F.fit_ground_plane(P)
    assert np.degrees(np.arccos(n @ n_true)) < 0.2 and abs(d - 0.2) < 0.01
    h = np.abs(P @ n - d)
    assert np.percentile(h[20:], 95) < 0.03 and h[:20].min() > 1.4


def test_camera_motion_counts() -> None:
    R = np.eye(3)
    deltas = {0: None, 1: CameraDelta(R, 0, 50, 0.1, "still"), 2: None,
              3: CameraDelta(R, 1, 50, 0.1, "still"),
              4: CameraDelta(R, 3, 50, 0.1, "moved")}  # fmt: skip
    c = F.camera_motion_counts(deltas)
    assert c == {"frames": 5, "frames_without_measurement": 1, "bridged": 1, "centre_still": 2,
                 "centre_moved": 1, "centre_unknown": 0}  # fmt: skip
    frames, obs = _scene(3)
    line = F.figures_line(F.world_figures(frames, obs, deltas))
    assert "1 frames without a rotation" in line and "camera centre max 0.60 m" in line


def test_top_down_plot_skips_a_frame_without_a_camera_pose(tmp_path: Path) -> None:
    """A frame whose camera pose is missing (all NaN, as read_poses and an interrupted run's
    summary make it) is left out of the plot's limits instead of raising (matplotlib refuses
    NaN axis limits: a traceback at the end of an interrupted run in CI)."""
    from glamr_core.report import plot_top_down

    frames, _ = _scene(5)
    frames[0].T_world_cam = np.full((4, 4), np.nan)
    out = plot_top_down(frames, tmp_path / "top_down.png", "t")
    assert out.exists() and out.stat().st_size > 1000


def test_top_down_plot_keeps_its_legend_for_a_crowd(tmp_path: Path) -> None:
    """With more people than fit inside the axes (the demo bag has 11-15 track ids) the legend
    goes beside the plot instead of being dropped: the image grows to the right by its width,
    and its top-right holds drawn text (a dropped legend leaves the canvas as wide as before)."""
    import cv2

    from glamr_core.report import plot_top_down

    few, _ = _scene(5)
    crowd, _ = _scene(5)
    for f in crowd:
        base = f.humans[0]
        f.humans = [
            dataclasses.replace(base, track_id=str(i), root_position=base.root_position + i)
            for i in range(15)
        ]
    a = cv2.imread(str(plot_top_down(few, tmp_path / "few.png", "t")))
    b = cv2.imread(str(plot_top_down(crowd, tmp_path / "crowd.png", "t")))
    assert b.shape[1] > a.shape[1] + 60
    legend = b[: b.shape[0] // 2, a.shape[1] :]
    assert (legend < 128).any()  # dark text / line samples, not a blank margin


def _walk(steps: list[float], dt: float = 0.1) -> list[FrameWorldPoses]:
    """One person walking along x, steps (m) between consecutive frames dt s apart."""
    x = np.concatenate([[0.0], np.cumsum(steps)])
    return [
        FrameWorldPoses(round(k * dt * 1e9), k, True, np.eye(4), [
            HumanPose("7", True, 1.0, np.zeros((23, 3)), np.zeros(3), np.array([xk, 0, 0.9]),
                      np.zeros(10), np.zeros((24, 3)))])
        for k, xk in enumerate(x)
    ]  # fmt: skip


def test_person_speeds_flag_a_jump_and_not_a_walk_or_depth_noise() -> None:
    """A walk at 1.4 m/s: nothing fast, no warning. A 1.5 m step in 0.1 s (a far person's depth
    noise on the demo bag): faster than a sprinter but no jump, no warning. A 9.3 m step (the
    int8 demo draw's hidden person handed back 15 m away): one jump, named by track and frame
    in summary.json's warnings."""
    walk = F.person_speeds(_walk([0.14] * 20))
    assert walk["steps"] == 20 and walk["steps_faster_than_limit"] == 0 and walk["jumps"] == 0
    assert abs(walk["fastest"]["mps"] - 1.4) < 1e-9
    assert F.warnings({"person_speed_mps": walk}) == []
    noisy = F.person_speeds(_walk([0.14] * 5 + [1.5] + [0.14] * 5))
    assert noisy["steps_faster_than_limit"] == 1 and noisy["jumps"] == 0
    assert F.warnings({"person_speed_mps": noisy}) == []
    jump = F.person_speeds(_walk([0.14] * 5 + [9.3] + [0.14] * 5))
    assert jump["jumps"] == 1 and jump["fastest"]["track"] == "7"
    assert jump["fastest"]["frame"] == 6 and abs(jump["fastest"]["step_m"] - 9.3) < 1e-9
    (text,) = F.warnings({"person_speed_mps": jump})
    assert "person 7 jumps 9.3 m in 0.10 s before frame 6" in text
    slow = F.person_speeds(_walk([4.0] * 3, dt=1.0))  # 4 m in 1 s: a run, not a jump
    assert slow["jumps"] == 0
    frames, obs = _scene(5)
    assert F.world_figures(frames, obs)["person_speed_mps"]["steps"] == 8


def test_scene_scale_compares_the_camera_and_depth_with_stage_one() -> None:
    """A camera 4 m up, pitched 20 deg down; stage I's camera-frame feet from the same camera
    (so its plane gives 4 m / 20 deg), the committed people at 0.8x stage I's depth."""
    th = np.radians(20.0)
    R = np.array([[1.0, 0.0, 0.0], [0.0, -np.sin(th), np.cos(th)], [0.0, -np.cos(th), -np.sin(th)]])
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, [0.0, 0.0, 4.0]
    rng = np.random.default_rng(2)
    frames, obs = [], []
    for t in range(20):
        humans, people = [], []
        for k in range(3):
            root = np.array([rng.uniform(-4, 4), rng.uniform(8, 20), 0.95])
            j = np.tile(root, (24, 1))
            j[list(F.FOOT_JOINTS)] = root + np.array([0.0, 0.0, -0.85])
            jc = (j - T[:3, 3]) @ T[:3, :3]  # stage I: the same body in the camera frame
            scale = 0.8  # the committed person at 0.8x the depth, on the same ray
            jw = scale * (j - T[:3, 3]) + T[:3, 3]
            pid = f"p{k}"
            humans.append(HumanPose(pid, True, 1.0, np.zeros((23, 3)), np.zeros(3), jw[0].copy(),
                                    np.zeros(10), jw))  # fmt: skip
            people.append(PersonObservation(pid, True, 0.9, np.zeros(4), KeypointFormat.SMPL24,
                                            np.zeros((24, 3)), np.zeros((23, 3)), np.zeros(3),
                                            jc[0].copy(), np.zeros(10), jc))  # fmt: skip
        frames.append(FrameWorldPoses(1000 + t, t, True, T.copy(), humans))
        obs.append(FrameObservations(1000 + t, t, K, people))
    sc = F.scene_scale(frames, obs)
    assert abs(sc["stage1"]["camera_height_m"] - 3.9) < 1e-6  # above the feet (z = 0.1)
    assert abs(sc["stage1"]["camera_pitch_deg"] - 20.0) < 1e-6
    assert abs(sc["stage1"]["camera_roll_deg"]) < 1e-6
    assert abs(sc["committed"]["camera_pitch_deg"] - 20.0) < 1e-6
    assert abs(sc["committed"]["camera_height_m"] - 0.8 * 3.9) < 1e-6
    assert abs(sc["depth_vs_stage1"]["median"] - 0.8) < 1e-9
    assert sc["depth_vs_stage1"]["person_frames"] == 60
    w = F.world_figures(frames, obs)
    assert w["scene_scale"] == sc and "pitched down 20.0 deg" in F.figures_line(w)
    # 0.8x the height, the same pitch: consistent enough, no warning (this scene's people are
    # drawn anew each frame, a cloud of feet for the plane, which the jump check flags rightly)
    assert F.person_speeds(frames)["jumps"] > 0
    assert F.warnings({**w, "person_speed_mps": None}) == []


def test_warnings_name_a_camera_the_people_contradict() -> None:
    """A make-bag TF that called vtest's camera level at 1.2 m (it looks down from about 3.4
    m): 84 px from the keypoints, and the summary said nothing."""

    def world(h: float, pitch: float, px: float) -> dict:
        return {"reprojection_px": {"median": px},
                "scene_scale": {"committed": {"camera_height_m": h, "camera_pitch_deg": pitch},
                                "stage1": {"camera_height_m": 3.4, "camera_pitch_deg": 21.2}}}

    assert F.warnings(world(3.2, 17.2, 5.6)) == []
    assert F.warnings(world(3.6, 12.2, 5.6)) == []  # 9 deg (s20_roll: 7.0)
    assert F.warnings(world(1.8, 21.0, 5.6)) == []  # a factor 1.9
    tilted = F.warnings(world(3.2, 10.0, 5.6), tf=True)
    assert len(tilted) == 1 and "10.0 deg" in tilted[0] and "--tf-pitch" in tilted[0]
    assert "TF" not in F.warnings(world(1.1, 21.0, 5.6))[0]  # too low; no TF: no mount hint
    both = F.warnings(world(1.1, -0.2, 84.0), tf=True)
    assert len(both) == 2 and "84 px" in both[1] and "--tf-height" in both[0]
    assert F.warnings({"reprojection_px": {"median": None}}) == []


def test_overlay_labels_of_people_standing_together_do_not_cover_each_other() -> None:
    """The demo's group at the sign drew four "(infilled)" labels on top of each other."""
    from glamr_core.report import place_label

    taken: list[tuple[int, int, int, int]] = []
    boxes = []
    for _ in range(5):  # five heads within a few pixels
        place_label((300, 200), (90, 12), taken, (640, 480))
        boxes.append(taken[-1])
    for i, a in enumerate(boxes):
        assert min(a[0], a[1]) >= 0 and a[2] <= 640 and a[3] <= 480
        for b in boxes[i + 1:]:
            assert a[2] <= b[0] or b[2] <= a[0] or a[3] <= b[1] or b[3] <= a[1], (a, b)
    # the first label goes where it always went: right of and above the head
    assert boxes[0][0] == 304 and boxes[0][3] == 200 - 8 + 3
    # at the image's top edge the label moves below the head instead of leaving the image
    edge: list[tuple[int, int, int, int]] = []
    place_label((300, 5), (90, 12), edge, (640, 480))
    assert edge[0][1] >= 0


def test_top_down_legend_lists_track_ids_in_numeric_order() -> None:
    from glamr_core.report import _natural_key

    assert sorted(["10", "2", "1", "p10", "p2"], key=_natural_key) == ["1", "2", "10", "p2", "p10"]


def test_a_label_at_the_image_edge_beside_others_finds_a_free_spot() -> None:
    """Demo frame 60 (384 px wide): "3 (infilled)" at x 307 did not fit on the right, every
    left spot tried covered another label, and it was drawn over track 5's label."""
    from glamr_core.report import place_label

    taken: list[tuple[int, int, int, int]] = []
    for anchor, size in (((219, 84), (10, 10)), ((220, 86), (10, 10)), ((282, 101), (10, 10)),
                         ((309, 103), (10, 10)), ((204, 78), (75, 10)),
                         ((307, 97), (75, 10))):  # fmt: skip
        place_label(anchor, size, taken, (384, 288))
    last = taken[-1]
    assert last[2] <= 384
    for b in taken[:-1]:
        assert last[2] <= b[0] or b[2] <= last[0] or last[3] <= b[1] or b[3] <= last[1], (last, b)


def test_bodies_far_off_their_own_keypoints_are_counted_per_track() -> None:
    """off_evidence: a person-frame counts when its body's median keypoint is more than half the
    box height from stage I's keypoints; the figure counts them per track."""
    from dataclasses import replace

    frames, obs = _scene(n=4)
    boxed = []
    for o in obs:
        people = []
        for p in o.people:
            uv = p.keypoints_2d[:, :2]
            box = np.r_[uv.min(0), uv.max(0)]
            people.append(replace(p, bbox=box))
        boxed.append(replace(o, people=people))
    w = F.world_figures(frames, boxed)
    assert w["off_evidence"] == {"person_frames": 0, "of": 8, "share_of_box_height": 0.5,
                                 "tracks": {}}  # fmt: skip
    # person p1 of frame 2 placed 3 m to the side: far more than its height in the image away
    moved = [FrameWorldPoses(f.stamp_ns, f.frame_index, True, f.T_world_cam,
                             [replace(h, joints=h.joints + np.array([3.0, 0.0, 0.0]))
                              if (f.frame_index, h.track_id) == (2, "p1") else h
                              for h in f.humans])
             for f in frames]  # fmt: skip
    h = next(p for p in boxed[2].people if p.track_id == "p1")
    share = F.off_evidence_share(moved[2].humans[1].joints, h, moved[2].T_world_cam, K)
    assert share is not None and share > 0.5
    assert F.world_figures(moved, boxed)["off_evidence"]["tracks"] == {"p1": 1}
