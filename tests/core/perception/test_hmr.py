"""Camera-frame SMPL from landmarks: IK, betas, PnP root and refinement on synthetic people."""

from __future__ import annotations

import numpy as np

from glamr_core.perception.hmr import (
    LIMB_JOINTS,
    CameraFrameHmr,
    HmrConfig,
    _rodrigues,
    default_joint_model,
    forward_kinematics,
    project,
    swing_ik,
)
from glamr_core.perception.landmarks import PoseLandmarks, PoseRoi, blazepose_keypoints
from glamr_core.perception.seams import PersonKeypoints
from glamr_core.types import CameraIntrinsics


def _random_pose(rng: np.random.Generator, scale: float = 0.4) -> np.ndarray:
    loc = np.stack([_rodrigues(rng.normal(0, scale, 3)) for _ in range(24)])
    for j in (13, 14, 10, 11, 15, 22, 23):  # not observable from joint positions
        loc[j] = np.eye(3)
    for j, ax in ((4, (1, 0, 0)), (5, (1, 0, 0)), (18, (0, -1, 0)), (19, (0, 1, 0))):
        loc[j] = _rodrigues(np.array(ax, float) * rng.uniform(0.5, 1.5))  # knees/elbows: hinges
    return loc


def test_swing_ik_recovers_joint_positions_and_hinge_rotations() -> None:
    rng = np.random.default_rng(0)
    rest = default_joint_model(None).rest_joints(np.zeros(10))
    for _ in range(20):
        loc = _random_pose(rng)
        _, p = forward_kinematics(loc, rest)
        loc2 = swing_ik(p, rest)
        _, p2 = forward_kinematics(loc2, rest)
        assert np.abs(p2 - p).max() < 1e-6
        for j in (0, 1, 2, 4, 5, 16, 17, 18, 19):  # root, hips, shoulders (twist), knees, elbows
            assert np.allclose(loc2[j], loc[j], atol=1e-3), j


def test_betas_recovered_from_bone_lengths() -> None:
    model = default_joint_model(None)
    hmr = CameraFrameHmr(HmrConfig(shape_ridge=1e-6, shape_momentum=0.0), joint_model=model)
    true = np.array([1.5, -0.8, 0.5] + [0.0] * 7)
    joints = model.rest_joints(true) - model.rest_joints(true)[0]
    betas = hmr.update_betas("a", joints, np.ones(24))
    # bone lengths pin down the shape directions that change them (here: all but the ones
    # that only move the skin); compare the skeletons, not the coefficients
    fit = model.rest_joints(betas) - model.rest_joints(betas)[0]
    assert np.abs(fit - joints).max() < 0.01


def landmark_points(joints_cam: np.ndarray) -> np.ndarray:
    """(39, 3) BlazePose landmark positions of SMPL joints (24, 3): limbs, feet, hands, the
    nose at the head joint and the ears 7 cm either side of it; the rest zero."""
    from glamr_core.perception.hmr import LIMB_LANDMARKS

    pts = np.zeros((39, 3))
    for j, li in zip(LIMB_JOINTS, LIMB_LANDMARKS, strict=True):
        pts[li] = joints_cam[j]
    pts[31], pts[32] = joints_cam[10], joints_cam[11]
    pts[17] = pts[19] = joints_cam[22]
    pts[18] = pts[20] = joints_cam[23]
    pts[7] = joints_cam[15] + np.array([0.07, 0, 0])
    pts[8] = joints_cam[15] - np.array([0.07, 0, 0])
    pts[0] = joints_cam[15]
    return pts


def _synthetic_landmarks(
    joints_cam: np.ndarray, k: CameraIntrinsics, rng: np.random.Generator, noise_px: float
) -> PoseLandmarks:
    """BlazePose-like landmarks of a person whose SMPL joints (24, 3) are in the camera frame."""
    pts = landmark_points(joints_cam)
    uv = project(pts, k) + rng.normal(0, noise_px, (39, 2))
    mid_hip = (pts[23] + pts[24]) / 2
    return PoseLandmarks(
        image_xyz=np.concatenate([uv, np.zeros((39, 1))], axis=1),
        visibility=np.full(39, 0.95),
        presence=np.full(39, 0.99),
        world=pts - mid_hip,
        pose_score=1.0,
        roi=PoseRoi(0, 0, 100, 0),
    )


def test_fit_recovers_camera_frame_body() -> None:
    rng = np.random.default_rng(1)
    model = default_joint_model(None)
    k = CameraIntrinsics.default_for(768, 576)
    hmr = CameraFrameHmr(joint_model=model)
    rest = model.rest_joints(np.zeros(10))
    flip = _rodrigues(np.array([np.pi, 0, 0]))  # SMPL y-up -> camera y-down
    for trial in range(5):
        loc = _random_pose(rng, 0.25)
        loc[0] = _rodrigues(np.array([0, rng.uniform(-np.pi, np.pi), 0])) @ np.eye(3)
        loc[0] = flip @ loc[0]
        _, p = forward_kinematics(loc, rest)
        t = np.array([rng.uniform(-2, 2), rng.uniform(-0.5, 0.5), rng.uniform(8, 14)])
        joints_cam = p + t
        lm = _synthetic_landmarks(joints_cam, k, rng, noise_px=0.5)
        res = hmr.fit(f"p{trial}", blazepose_keypoints(lm), k)
        limbs = list(LIMB_JOINTS)
        err3d = np.linalg.norm(res.joints[limbs] - joints_cam[limbs], axis=1)
        assert res.reprojection_px < 2.0
        assert np.median(err3d) < 0.15, err3d  # depth from a 1.7 m skeleton at 8-14 m
        assert abs(res.root_position[2] - joints_cam[0, 2]) < 0.5
        assert res.body_pose.shape == (23, 3) and res.betas.shape == (10,)


def test_fast_pieces_match_the_general_ones() -> None:
    """The single-person targets, level-batched FK, batched Rodrigues / log and the IK's own
    joints equal the general or per-item versions."""
    import cv2

    from glamr_core.keypoints import smpl_targets_from_blazepose
    from glamr_core.perception.hmr import (
        _log_many,
        _rodrigues_many,
        _swing_ik,
        smpl_targets,
    )
    from glamr_core.types import SMPL_PARENTS

    rng = np.random.default_rng(3)
    model = default_joint_model(None)
    for _ in range(10):
        rest = model.rest_joints(rng.normal(0, 1, 10))
        world = rng.normal(0, 0.4, (33, 3))
        assert (
            np.abs(smpl_targets(world, rest) - smpl_targets_from_blazepose(world, rest)).max()
            < 1e-12
        )
        loc = _random_pose(rng)
        g, p = forward_kinematics(loc, rest)
        g_ref, p_ref = np.empty_like(g), np.zeros_like(p)
        g_ref[0] = loc[0]
        for j in range(1, 24):
            q = SMPL_PARENTS[j]
            g_ref[j] = g_ref[q] @ loc[j]
            p_ref[j] = p_ref[q] + g_ref[q] @ (rest[j] - rest[q])
        assert np.abs(g - g_ref).max() < 1e-12 and np.abs(p - p_ref).max() < 1e-12
        local, g_ik, joints = _swing_ik(p, rest)
        g_fk, p_fk = forward_kinematics(local, rest)
        assert np.abs(p_fk - joints).max() < 1e-12 and np.abs(g_fk - g_ik).max() < 1e-12
    v = rng.normal(0, 1.0, (50, 3))
    v[0] = 0.0
    v[1] = [0.0, 0.0, 1e-9]
    v[2] = [np.pi - 1e-5, 0.0, 0.0]
    rots = _rodrigues_many(v)
    assert np.abs(rots - np.stack([_rodrigues(x) for x in v])).max() < 1e-12
    ref = np.stack([cv2.Rodrigues(r)[0].reshape(3) for r in rots])
    assert np.abs(_log_many(rots) - ref).max() < 1e-7


def test_fit_reads_keypoints_by_name_not_by_position() -> None:
    """The same person's keypoints in another order (and with extra points) give the same
    camera-frame SMPL to the bit; no 3D keypoints, or a missing limb point: InputDataError."""
    import dataclasses

    import pytest

    from glamr_core.errors import InputDataError

    rng = np.random.default_rng(5)
    model = default_joint_model(None)
    k = CameraIntrinsics.default_for(768, 576)
    _, p = forward_kinematics(_random_pose(rng, 0.25), model.rest_joints(np.zeros(10)))
    flip = _rodrigues(np.array([np.pi, 0, 0]))
    kp = blazepose_keypoints(_synthetic_landmarks(p @ flip.T + [0.3, 0.1, 10.0], k, rng, 0.5))
    order = rng.permutation(len(kp.names))
    extra = np.array([[1.0, 2.0]])
    shuffled = PersonKeypoints(
        names=(*[kp.names[i] for i in order], "something_else"),
        uv=np.concatenate([kp.uv[order], extra]),
        confidence=np.concatenate([kp.confidence[order], [0.5]]),
        score=kp.score,
        world=np.concatenate([kp.world[order], np.zeros((1, 3))]),  # type: ignore[index]
    )
    a = CameraFrameHmr(joint_model=model).fit("a", kp, k)
    b = CameraFrameHmr(joint_model=model).fit("a", shuffled, k)
    for field in ("body_pose", "root_orient", "root_position", "betas", "joints"):
        np.testing.assert_array_equal(getattr(a, field), getattr(b, field))
    assert a.reprojection_px == b.reprojection_px
    hmr = CameraFrameHmr(joint_model=model)
    with pytest.raises(InputDataError, match="3D keypoints"):
        hmr.fit("a", dataclasses.replace(kp, world=None), k)
    keep = [i for i, n in enumerate(kp.names) if n != "left_knee"]
    no_knee = PersonKeypoints(
        tuple(kp.names[i] for i in keep), kp.uv[keep], kp.confidence[keep], kp.score,
        kp.world[keep],  # type: ignore[index]
    )  # fmt: skip
    with pytest.raises(InputDataError, match="left_knee"):
        hmr.fit("a", no_knee, k)
