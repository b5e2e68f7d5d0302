"""Stage I's front / back flips as the real keypoint model makes them: the reflected reading
and the benchmark's flip model (bench.pipeline.with_stage1_flips)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from glamr_core.bench.pipeline import with_stage1_flips
from glamr_core.body_model import BodyModel
from glamr_core.geometry import axis_angle_to_matrix, matrix_to_axis_angle
from glamr_core.keypoints import smpl_to_keypoints
from glamr_core.synth.bags import SequenceBag
from glamr_core.synth.noise import forward_axis, reflect_in_depth
from glamr_core.types import CameraIntrinsics, FrameObservations, KeypointFormat, PersonObservation

INTR = CameraIntrinsics.default_for(640, 480)
BM = BodyModel.default(torch.float64)
FACING_CAMERA = np.diag([1.0, -1.0, -1.0])  # body up = image up, forward = towards the camera


def _turn(deg: float) -> np.ndarray:
    """Rotation about the camera's vertical axis (the upright body's up)."""
    a = np.radians(deg)
    return np.array([[np.cos(a), 0.0, np.sin(a)], [0.0, 1.0, 0.0], [-np.sin(a), 0.0, np.cos(a)]])


def _person(R: np.ndarray, t: int = 0, tid: str = "a", depth: float = 6.0) -> PersonObservation:
    """A walking-like body ``depth`` m away, its 2D keypoints its own projection."""
    pose = np.zeros((23, 3))
    pose[0, 0], pose[1, 0] = 0.4 * np.sin(0.3 * t), -0.4 * np.sin(0.3 * t)  # hips swing
    pose[15, 2], pose[16, 2] = -1.2, 1.2  # arms down, asymmetric elbows below
    pose[18, 1] = 0.5
    root = np.array([0.5, 0.2, depth])
    aa = np.asarray(matrix_to_axis_angle(R), np.float64)
    J = np.asarray(BM.joints(pose, aa, root, np.zeros(10)), np.float64)
    kp3 = np.asarray(smpl_to_keypoints(KeypointFormat.COCO17, J), np.float64)
    uv = np.stack([INTR.fx * kp3[:, 0] / kp3[:, 2] + INTR.cx,
                   INTR.fy * kp3[:, 1] / kp3[:, 2] + INTR.cy, np.full(17, 0.9)], 1)  # fmt: skip
    return PersonObservation(
        track_id=tid, visible=True, confidence=0.9, bbox=np.array([300.0, 150.0, 360.0, 330.0]),
        keypoint_format=KeypointFormat.COCO17, keypoints_2d=uv, body_pose=pose, root_orient=aa,
        root_position=root, betas=np.zeros(10), joints_3d=J,
    )  # fmt: skip


def _same(a: PersonObservation, b: PersonObservation) -> bool:
    return bool(np.allclose(a.keypoints_2d, b.keypoints_2d)
                and np.allclose(a.joints_3d, b.joints_3d, atol=1e-9)
                and np.allclose(axis_angle_to_matrix(a.root_orient),
                                axis_angle_to_matrix(b.root_orient), atol=1e-9))  # fmt: skip


def test_the_reflected_reading_is_a_proper_body_that_projects_where_the_real_one_does() -> None:
    p = _person(_turn(20.0) @ FACING_CAMERA, t=3, depth=15.0)
    q = reflect_in_depth(p)
    # the body model's own forward kinematics of the reflected parameters give its joints
    J = np.asarray(BM.joints(q.body_pose, q.root_orient, q.root_position, q.betas), np.float64)
    assert np.allclose(J, q.joints_3d, atol=1e-9)
    # it faces away from the camera: forward reflected in depth
    f, g = forward_axis(p), forward_axis(q)
    assert f[2] < -0.9 and g[2] > 0.9 and np.allclose(g, f * [1, 1, -1])
    # its keypoints, sides swapped back, project within a few pixels of the real ones
    kp3 = np.asarray(smpl_to_keypoints(KeypointFormat.COCO17, J), np.float64)
    uv = np.stack([INTR.fx * kp3[:, 0] / kp3[:, 2] + INTR.cx,
                   INTR.fy * kp3[:, 1] / kp3[:, 2] + INTR.cy], 1)  # fmt: skip
    assert np.abs(uv - q.keypoints_2d[:, :2]).max() < 4.0  # perspective alone (100 px tall)
    assert np.abs(q.keypoints_2d[5, :2] - p.keypoints_2d[6, :2]).max() == 0.0  # sides swapped
    assert _same(reflect_in_depth(q), p)


def _track(R: np.ndarray, n: int, fps: float = 30.0) -> SequenceBag:
    p = _person(R, 3)
    obs = [FrameObservations(1_000_000_000 + round(t * 1e9 / fps), t, INTR, [p])
           for t in range(n)]  # fmt: skip
    return SequenceBag({}, INTR, obs, [])


def _flipped(a: PersonObservation, b: PersonObservation) -> bool:
    return not np.allclose(a.keypoints_2d, b.keypoints_2d)


@pytest.mark.parametrize(
    ("facing", "lo", "hi"), [(FACING_CAMERA, 0.0, 0.25), (_turn(180.0) @ FACING_CAMERA, 0.35, 0.65)]
)
def test_the_flips_come_as_measured_on_real_footage_mostly_for_people_seen_from_behind(
    facing: np.ndarray, lo: float, hi: float
) -> None:
    """Expected flipped share 0.5 x 2 / (1 + 0.5 x 2) = 0.5 facing away, 0.09 facing the
    camera (a tenth of the rate); runs exponential with mean 2 s (median 2 ln 2)."""
    s = _track(facing, 4500)  # 150 s of one person
    f = with_stage1_flips(s, rate_hz=0.5, mean_s=2.0, toward_factor=0.1, seed=3)
    flags = [_flipped(a.people[0], b.people[0]) for a, b in zip(s.observations, f.observations,
                                                               strict=True)]  # fmt: skip
    assert lo <= np.mean(flags) <= hi
    runs = np.diff(np.flatnonzero(np.diff(np.r_[0, np.asarray(flags, int), 0])))[::2]
    assert np.median(runs) / 30.0 == pytest.approx(2.0 * np.log(2), rel=0.5)  # exponential
    p, q = s.observations[0].people[0], reflect_in_depth(s.observations[0].people[0])
    for b, fl in zip(f.observations, flags, strict=True):  # the flipped frames: the other reading
        want = q if fl else p
        assert np.array_equal(b.people[0].root_orient, want.root_orient)
        assert np.array_equal(b.people[0].body_pose, want.body_pose)
    g = with_stage1_flips(s, rate_hz=0.5, mean_s=2.0, toward_factor=0.1, seed=3)
    assert all(np.array_equal(x.people[0].keypoints_2d, y.people[0].keypoints_2d)
               for x, y in zip(f.observations, g.observations, strict=True))  # fmt: skip
