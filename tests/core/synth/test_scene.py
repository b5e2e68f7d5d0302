"""Scene generation: visibility rules, stitching, determinism, noise statistics, bag round trip."""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import pytest

from glamr_core import geometry as geo
from glamr_core import metrics as M
from glamr_core.errors import ConfigError
from glamr_core.synth.bags import read_sequence_bag, write_sequence_bag
from glamr_core.synth.bodyfns import joints_fn
from glamr_core.synth.camera import CameraPathConfig
from glamr_core.synth.noise import NoiseConfig, dropped_mask, noisy_hmr, noisy_keypoints
from glamr_core.synth.scene import (
    SceneConfig,
    SequenceSpec,
    Visibility,
    compute_visibility,
    generate_sequence,
    stitch_motion,
)
from tests.core.synth.helpers import arc_clip, pool, walk_clip

W, H = 1280, 720


def _vis(
    boxes: np.ndarray, depth: np.ndarray, occ: np.ndarray | None = None, **kw: float
) -> Visibility:
    cfg = SceneConfig(**kw)  # type: ignore[arg-type]
    occ = np.zeros(depth.shape, bool) if occ is None else occ
    return compute_visibility(boxes, depth, W, H, occ, cfg)


def test_visibility_rules_hand_cases() -> None:
    box = np.array([500.0, 200.0, 600.0, 500.0])  # 100 x 300 px, inside
    right = box + np.array([800.0, 0, 800, 0])
    boxes = np.array([[box, right, box, box]])  # (1, 4, 4)
    depth = np.array([[5.0, 5.0, -1.0, 5.0]])
    occ = np.array([[False, False, False, True]])
    v = _vis(boxes, depth, occ)
    # frame 0 visible; 1 out of the image (x 1300-1400 > 1279); 2 behind the camera; 3 occluded
    np.testing.assert_array_equal(v.visible[0], [True, False, False, False])
    np.testing.assert_array_equal(v.in_view[0], [True, False, False, True])
    # Half out of view: 50 % inside passes at min_inside_frac 0.5, fails at 0.6.
    half = np.array([[[1179.0, 200.0, 1379.0, 500.0]]])  # 100 of 200 px inside
    assert _vis(half, np.array([[5.0]]), min_inside_frac=0.5).in_view[0, 0]
    assert not _vis(half, np.array([[5.0]]), min_inside_frac=0.6).in_view[0, 0]
    # Area rule: 40 x 90 = 3600 px^2 is below the default 4000.
    small = np.array([[[500.0, 200.0, 540.0, 290.0]]])
    v2 = _vis(small, np.array([[5.0]]))
    assert v2.in_view[0, 0] and not v2.large_enough[0, 0] and not v2.visible[0, 0]


def test_mutual_occlusion_hides_only_the_farther_person() -> None:
    a = np.array([500.0, 200.0, 600.0, 500.0])
    b = a + np.array([10.0, 0.0, 10.0, 0.0])  # 90 % overlap
    boxes = np.stack([a[None], b[None]])  # (2, 1, 4)
    depth = np.array([[4.0], [6.0]])
    v = _vis(boxes, depth)
    assert v.visible[0, 0] and not v.visible[1, 0]
    assert v.occluded[1, 0]
    # Far apart: both visible.
    boxes2 = np.stack([a[None], (a + np.array([300.0, 0, 300, 0]))[None]])
    assert _vis(boxes2, depth).visible.all()


def test_stitch_is_continuous_and_turns_back() -> None:
    clips = [walk_clip("w", T=90, speed=1.5)]
    cfg = SceneConfig(area_radius=3.0, blend_frames=10, turn_rate_deg_s=180.0)
    body, root_aa, pos, names = stitch_motion(
        clips, 900, lambda k: 0, np.zeros(2), 0.0, np.zeros(2), cfg, np.random.default_rng(0), 30.0
    )
    assert body.shape == (900, 23, 3) and pos.shape == (900, 3) and len(names) == 10
    steps = np.linalg.norm(np.diff(pos[:, :2], axis=0), axis=1)
    assert steps.max() < 1.5 * 1.5 / 30.0 + 1e-6  # no jump at the clip boundaries
    # A clip that would end outside the area is steered at a goal inside it, so the walker
    # stays near (a 4.5 m clip aimed at a goal can pass it by up to about 2 m).
    dist = np.linalg.norm(pos[:, :2], axis=1)
    assert dist.max() < 3.0 + 2.0
    assert (dist < 3.0).mean() > 0.7
    R = geo.axis_angle_to_matrix(root_aa)
    dh = np.abs(geo.wrap_angle(np.diff(geo.heading(R))))
    assert dh.max() < np.radians(180.0) / 30.0 + 1e-6  # turns no faster than 180 deg/s


def _heading_vs_velocity_deg(root_aa: np.ndarray, pos: np.ndarray) -> np.ndarray:
    """Per moving frame, the angle between where the body faces and where the pelvis goes."""
    h = geo.heading(geo.axis_angle_to_matrix(root_aa))[:-1]
    v = np.diff(pos[:, :2], axis=0)
    moving = np.linalg.norm(v, axis=1) > 0.2 / 30.0
    dv = np.arctan2(v[:, 1], v[:, 0])
    return np.asarray(np.degrees(np.abs(geo.wrap_angle(dv - h)))[moving])


@pytest.mark.parametrize("steering", ["rotate", "choose"])
def test_choose_steering_keeps_every_turn_in_the_motion(steering: str) -> None:
    # Suite v2's rule: a walker who would leave the area plays a clip that brings them back
    # (here arcs turning 90 deg either way) placed without any added turn, so the body always
    # faces where it goes; v1's rule rotates the clip, so the path changes direction while the
    # body's heading only catches up during the cross-fade.
    clips = [walk_clip("w", T=90, speed=1.5), arc_clip("l", 90.0), arc_clip("r", -90.0)]
    cfg = SceneConfig(area_radius=3.0, steering=steering, steer_candidates=1)
    _body, root_aa, pos, names = stitch_motion(
        clips, 900, lambda k: 0, np.zeros(2), 0.0, np.zeros(2), cfg, np.random.default_rng(0), 30.0
    )
    off = _heading_vs_velocity_deg(root_aa, pos)
    dist = np.linalg.norm(pos[:, :2], axis=1)
    assert dist.max() < 3.0 + 4.0  # both keep the walker around the scene
    if steering == "choose":
        assert {"l", "r"} & set(names)  # it turned by playing the arcs
        assert off.max() < 3.0
    else:
        assert off.max() > 30.0


def test_unknown_steering_is_a_config_error() -> None:
    with pytest.raises(ConfigError, match="steering"):
        SceneConfig(steering="teleport")


def _spec(**kw: object) -> SequenceSpec:
    base: dict[str, object] = {"name": "t", "seed": 3, "duration_s": 4.0, "num_people": 2}
    base.update(kw)
    return SequenceSpec(**base)  # type: ignore[arg-type]


def test_same_seed_same_arrays_and_bytes(tmp_path: Path) -> None:
    jf = joints_fn()
    spec = _spec(camera=CameraPathConfig("orbit", jitter_deg=1.0))
    a = generate_sequence(spec, pool(), jf, "test")
    b = generate_sequence(spec, pool(), jf, "test")
    np.testing.assert_array_equal(a.T_world_cam, b.T_world_cam)
    for pa, pb in zip(a.people, b.people, strict=True):
        np.testing.assert_array_equal(pa.joints, pb.joints)
        np.testing.assert_array_equal(pa.detected, pb.detected)
    for d, seq in (("x", a), ("y", b)):
        (tmp_path / d).mkdir()
        write_sequence_bag(seq, tmp_path / d / "seq")
    digest = [
        hashlib.sha256((tmp_path / d / "seq" / "seq.mcap").read_bytes()).hexdigest()
        for d in ("x", "y")
    ]
    assert digest[0] == digest[1]
    c = generate_sequence(_spec(seed=4, camera=spec.camera), pool(), jf, "test")
    assert not np.array_equal(a.people[0].joints, c.people[0].joints)


def test_bag_round_trip(tmp_path: Path) -> None:
    seq = generate_sequence(_spec(), pool(), joints_fn(), "test")
    write_sequence_bag(seq, tmp_path / "seq")
    back = read_sequence_bag(tmp_path / "seq")
    assert back.info["suite_version"] == "test"
    assert back.intrinsics == seq.intrinsics
    assert len(back.observations) == len(back.ground_truth) == seq.num_frames
    np.testing.assert_allclose(back.ground_truth[7].T_world_cam, seq.T_world_cam[7], atol=1e-6)
    g = back.ground_truth[7].humans[1]
    np.testing.assert_allclose(g.joints, seq.people[1].joints[7], atol=1e-5)  # float32
    for t in range(seq.num_frames):
        assert [p.track_id for p in back.observations[t].people] == [
            p.track_id for p in seq.observations[t].people
        ]
        for p, q in zip(back.observations[t].people, seq.observations[t].people, strict=True):
            assert p.visible == q.visible
            np.testing.assert_allclose(p.root_position, q.root_position, atol=1e-5)


def test_observations_follow_detection() -> None:
    seq = generate_sequence(_spec(duration_s=10.0, num_people=3), pool(), joints_fn(), "test")
    for i, person in enumerate(seq.people):
        first = int(np.argmax(person.detected)) if person.detected.any() else seq.num_frames
        for t, frame in enumerate(seq.observations):
            obs = [o for o in frame.people if o.track_id == person.track_id]
            assert (len(obs) == 1) == (t >= first), (i, t)
            if obs:
                assert obs[0].visible == bool(person.detected[t])
        assert not (person.detected & ~person.visible).any()


def test_noise_statistics_match_the_documented_levels() -> None:
    jf = joints_fn()
    rng = np.random.default_rng(0)
    clip = walk_clip("w", T=600)
    T = clip.num_frames
    bp = np.asarray(clip.body_pose, dtype=np.float64)
    R = geo.axis_angle_to_matrix(np.asarray(clip.root_orient, dtype=np.float64))
    pos = np.asarray(clip.root_position, dtype=np.float64) + np.array([0.0, 0.0, 6.0])
    cfg = NoiseConfig()
    gt = jf(bp, R, pos, np.zeros((T, 10)))
    pa, depth_rel, lateral = [], [], []
    for _ in range(6):
        h = noisy_hmr(rng, bp, R, pos, np.zeros(10), 30.0, cfg, jf)
        pa.append(M.pa_mpjpe_per_frame(h.joints, gt).mean())
        depth_rel.append(h.root_position[:, 2] / pos[:, 2] - 1.0)
        lateral.append(h.root_position[:, :2] - pos[:, :2] * (h.root_position[:, 2:] / pos[:, 2:]))
    assert 40.0 < np.mean(pa) < 62.0  # "about 50 mm PA-MPJPE"
    expected_depth = np.hypot(cfg.depth_sigma_rel, cfg.depth_white_rel)
    assert np.std(np.concatenate(depth_rel)) == pytest.approx(expected_depth, rel=0.35)
    lat = np.concatenate(lateral)
    assert np.std(lat) == pytest.approx(cfg.lateral_sigma_m, rel=0.15)
    # Depth error (metres at 6 m) is far larger than lateral.
    assert np.std(np.concatenate(depth_rel)) * 6.0 > 10 * np.std(lat)
    # Keypoints: pixel error about kp_sigma_frac x box height (without outliers).
    uv = rng.uniform(100, 600, size=(2000, 24, 2))
    box_h = np.full(2000, 300.0)
    kp = noisy_keypoints(rng, uv, np.ones((2000, 24)), box_h, W, H,
                         NoiseConfig(kp_outlier_prob=0.0))  # fmt: skip
    err = kp[..., :2] - uv
    assert err.std() == pytest.approx(0.02 * 300.0, rel=0.05)
    conf = kp[..., 2]
    big = np.linalg.norm(err, axis=-1) > 12
    assert conf[big].mean() < conf[~big].mean()  # confidence tells larger errors
    # Keypoints outside the image have confidence 0.
    out = noisy_keypoints(rng, np.full((1, 1, 2), -50.0), np.ones((1, 1)), np.array([300.0]), W,
                          H, cfg)  # fmt: skip
    assert out[0, 0, 2] == 0.0
    # Drops: independent ones plus bursts of about drop_burst_frames.
    d = dropped_mask(np.random.default_rng(1), 100_000, cfg)
    expected = cfg.drop_prob + cfg.drop_burst_prob * cfg.drop_burst_frames
    assert d.mean() == pytest.approx(expected, rel=0.3)


def test_flips_are_pi_about_the_body_up_axis() -> None:
    jf = joints_fn()
    clip = walk_clip("w", T=300)
    T = clip.num_frames
    bp = np.asarray(clip.body_pose, dtype=np.float64)
    R = geo.axis_angle_to_matrix(np.asarray(clip.root_orient, dtype=np.float64))
    pos = np.asarray(clip.root_position, dtype=np.float64) + np.array([0.0, 0.0, 6.0])
    cfg = NoiseConfig(**{**NoiseConfig.clean().to_dict(), "flip_rate_hz": 1.0, "flip_frames": 5})
    h = noisy_hmr(np.random.default_rng(2), bp, R, pos, np.zeros(10), 30.0, cfg, jf)
    assert 0 < h.flipped.sum() < T
    ang = np.degrees(geo.relative_angle(geo.axis_angle_to_matrix(h.root_orient), R))
    np.testing.assert_allclose(ang[h.flipped], 180.0, atol=1e-3)
    np.testing.assert_allclose(ang[~h.flipped], 0.0, atol=1e-3)
