"""Tests of glamr_core.keypoints: SMPL -> 2D keypoint sets and BlazePose -> SMPL targets."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from glamr_core import geometry as g
from glamr_core import keypoints as kp
from glamr_core.body_model import BodyModel
from glamr_core.errors import InputDataError
from glamr_core.types import SMPL_JOINT_NAMES, KeypointFormat

J = {n: i for i, n in enumerate(SMPL_JOINT_NAMES)}
SETS = (
    KeypointFormat.COCO17,
    KeypointFormat.OPENPOSE18,
    KeypointFormat.BLAZEPOSE33,
    KeypointFormat.SMPL24,
)


@pytest.fixture(scope="module")
def model() -> BodyModel:
    return BodyModel.default(dtype=torch.float64)


def test_names_and_orders() -> None:
    assert [len(kp.keypoint_names(f)) for f in SETS] == [17, 18, 33, 24]
    rep155 = (
        "NOSE NECK R_SHOULDER R_ELBOW R_WRIST L_SHOULDER L_ELBOW L_WRIST R_HIP R_KNEE R_ANKLE "
        "L_HIP L_KNEE L_ANKLE R_EYE L_EYE R_EAR L_EAR"
    )
    expect = [n.replace("R_", "right_").replace("L_", "left_").lower() for n in rep155.split()]
    assert list(kp.OPENPOSE18_NAMES) == expect
    from glamr_core.perception.landmarks import BLAZEPOSE_NAMES

    assert kp.BLAZEPOSE33_NAMES == BLAZEPOSE_NAMES
    for f in SETS:
        assert len(kp.KEYPOINT_SOURCES[f]) == len(kp.keypoint_names(f))


def test_weights(model: BodyModel) -> None:
    for f in SETS:
        w_v = kp.keypoint_weights(f, model.landmarks)
        w_j = kp.keypoint_weights(f)
        assert w_v.shape == (len(kp.keypoint_names(f)),)
        assert ((w_j > 0) & (w_j <= w_v) & (w_v <= 1)).all()
    coco = dict(
        zip(
            kp.COCO17_NAMES,
            kp.keypoint_weights(KeypointFormat.COCO17, model.landmarks),
            strict=True,
        )
    )
    assert coco["left_wrist"] == 1.0 and coco["left_hip"] < coco["left_knee"]
    assert (
        coco["nose"]
        > dict(zip(kp.COCO17_NAMES, kp.keypoint_weights(KeypointFormat.COCO17), strict=True))[
            "nose"
        ]
    )
    # the SMPL topology has no mouth landmarks: the mouth falls back to the approximation weight
    smpl_like = {"nose": 332, "left_eye": 2800}
    bp = dict(
        zip(
            kp.BLAZEPOSE33_NAMES,
            kp.keypoint_weights(KeypointFormat.BLAZEPOSE33, smpl_like),
            strict=True,
        )
    )
    assert bp["nose"] == 0.8 and bp["mouth_left"] == 0.4


def test_keypoints_from_vertices_and_joints(model: BodyModel) -> None:
    rng = np.random.default_rng(0)
    pose = torch.tensor(rng.normal(0, 0.3, (4, 23, 3)))
    ro = torch.tensor(rng.normal(0, 1.0, (4, 3)))
    out = model(pose, ro, torch.tensor(rng.normal(size=(4, 3))))
    assert out.vertices is not None
    lm = model.landmarks
    coco = kp.smpl_to_keypoints(KeypointFormat.COCO17, out.joints, out.vertices, lm)
    assert coco.shape == (4, 17, 3)
    np.testing.assert_allclose(coco[:, 0].numpy(), out.vertices[:, lm["nose"]].numpy())
    np.testing.assert_allclose(coco[:, 9].numpy(), out.joints[:, J["left_wrist"]].numpy())
    op = kp.smpl_to_keypoints(KeypointFormat.OPENPOSE18, out.joints, out.vertices, lm)
    np.testing.assert_allclose(
        op[:, 1].numpy(), ((out.joints[:, 16] + out.joints[:, 17]) / 2).numpy()
    )
    np.testing.assert_allclose(op[:, 2].numpy(), out.joints[:, J["right_shoulder"]].numpy())
    bp = kp.smpl_to_keypoints(KeypointFormat.BLAZEPOSE33, out.joints, out.vertices, lm)
    np.testing.assert_allclose(bp[:, 31].numpy(), out.vertices[:, lm["left_big_toe"]].numpy())
    np.testing.assert_allclose(bp[:, 29].numpy(), out.vertices[:, lm["left_heel"]].numpy())
    # inner eye lies between the eyes, outer eye outside
    le, li, lo, re = bp[:, 2], bp[:, 1], bp[:, 3], bp[:, 5]
    assert ((li - re).norm(dim=-1) < (le - re).norm(dim=-1)).all()
    assert ((lo - re).norm(dim=-1) > (le - re).norm(dim=-1)).all()
    smpl = kp.smpl_to_keypoints(KeypointFormat.SMPL24, out.joints)
    assert torch.equal(smpl, out.joints)


def test_joint_only_approximations_are_close(model: BodyModel) -> None:
    """Joints-only approximations vs the landmark vertices, on mild random poses."""
    rng = np.random.default_rng(1)
    pose = rng.normal(0, 0.15, (20, 23, 3))
    pose[:, [J["neck"] - 1, J["head"] - 1]] = (
        0.0  # the approximation assumes the head follows the torso
    )
    out = model(torch.tensor(pose), torch.tensor(rng.normal(0, 1.0, (20, 3))))
    assert out.vertices is not None
    with_v = kp.smpl_to_keypoints(
        KeypointFormat.BLAZEPOSE33, out.joints, out.vertices, model.landmarks
    )
    joints_only = kp.smpl_to_keypoints(KeypointFormat.BLAZEPOSE33, out.joints)
    err = (with_v - joints_only).norm(dim=-1).max(0).values.numpy()
    names = kp.BLAZEPOSE33_NAMES
    face = [names.index(n) for n in ("nose", "left_eye", "right_ear", "mouth_left")]
    feet = [names.index(n) for n in ("left_heel", "right_foot_index")]
    hands = [names.index(n) for n in ("left_index", "right_pinky", "left_thumb")]
    assert err[face].max() < 0.05, err[face]  # head frame from shoulders: spine twist shows
    assert err[feet].max() < 0.05, err[feet]
    assert err[hands].max() == 0.0  # knuckles come from joints either way
    assert err[[names.index("left_knee")]].max() == 0.0


def test_joint_only_skin_points_are_exact_at_rest(model: BodyModel) -> None:
    ro = torch.tensor(np.random.default_rng(5).normal(0, 1.0, (6, 3)))
    out = model(torch.zeros(6, 23, 3, dtype=torch.float64), ro)
    assert out.vertices is not None
    a = kp.smpl_to_keypoints(KeypointFormat.COCO17, out.joints, out.vertices, model.landmarks)
    b = kp.smpl_to_keypoints(KeypointFormat.COCO17, out.joints)
    assert (a - b)[:, :5].norm(dim=-1).max() < 1e-6
    c = kp.smpl_to_keypoints(KeypointFormat.BLAZEPOSE33, out.joints, out.vertices, model.landmarks)
    d = kp.smpl_to_keypoints(KeypointFormat.BLAZEPOSE33, out.joints)
    assert (c - d).norm(dim=-1).max() < 1e-6


def test_left_right_in_the_world(model: BodyModel) -> None:
    # upright, facing +x: the body's left is world +y
    ro = g.matrix_to_axis_angle(g.SMPL_CANONICAL_ROT)
    out = model(np.zeros((23, 3)), ro)
    assert out.vertices is not None
    coco = kp.smpl_to_keypoints(KeypointFormat.COCO17, out.joints, out.vertices, model.landmarks)
    names = kp.COCO17_NAMES
    for n in ("eye", "ear", "shoulder", "wrist", "hip", "ankle"):
        assert coco[names.index(f"left_{n}"), 1] > coco[names.index(f"right_{n}"), 1]
    assert coco[0, 0] > out.joints[J["head"], 0]  # nose in front of the head joint
    assert coco[0, 2] > coco[names.index("left_shoulder"), 2]


def test_numpy_torch_and_gradients(model: BodyModel) -> None:
    j = model.joints(np.random.default_rng(2).normal(0, 0.3, (3, 23, 3)))
    a = kp.smpl_to_keypoints(KeypointFormat.BLAZEPOSE33, j)
    assert isinstance(a, np.ndarray) and a.shape == (3, 33, 3)
    jt = torch.tensor(j, requires_grad=True)
    b = kp.smpl_to_keypoints(KeypointFormat.BLAZEPOSE33, jt)
    np.testing.assert_allclose(b.detach().numpy(), a)
    b.square().sum().backward()
    assert jt.grad is not None and torch.isfinite(jt.grad).all()
    fn = kp.smpl_keypoint_function(KeypointFormat.COCO17)
    assert fn(jt, None).shape == (3, 17, 3)
    with pytest.raises(InputDataError):
        kp.smpl_to_keypoints(KeypointFormat.COCO17, np.zeros((23, 3)))
    with pytest.raises(InputDataError, match="landmarks"):
        kp.smpl_to_keypoints(KeypointFormat.COCO17, j, np.zeros((3, 10, 3)))


# ------------------------------------------------------------------------------ reverse mapping


def test_blazepose_to_smpl_targets_recovers_the_skeleton(model: BodyModel) -> None:
    rng = np.random.default_rng(3)
    n = 16
    pose = np.zeros((n, 23, 3))
    limbs = [
        J[x] - 1
        for x in (
            "left_hip",
            "right_hip",
            "left_knee",
            "right_knee",
            "left_shoulder",
            "right_shoulder",
            "left_elbow",
            "right_elbow",
        )
    ]
    pose[:, limbs] = rng.normal(0, 0.4, (n, len(limbs), 3))
    ro = rng.normal(0, 1.5, (n, 3))
    out = model(torch.tensor(pose), torch.tensor(ro), torch.tensor(rng.normal(size=(n, 3))))
    assert out.vertices is not None
    world = kp.smpl_to_keypoints(
        KeypointFormat.BLAZEPOSE33, out.joints, out.vertices, model.landmarks
    ).numpy()
    rest = model.rest_joints().numpy()
    t = kp.smpl_targets_from_blazepose(world, rest)
    assert t.shape == (n, 24, 3)
    truth = (out.joints - out.joints[:, :1]).numpy()
    err = np.linalg.norm(t - truth, axis=-1)  # (n, 24)
    direct = [
        J[x]
        for x in (
            "left_hip",
            "right_knee",
            "left_ankle",
            "right_shoulder",
            "left_elbow",
            "right_wrist",
        )
    ]
    assert err[:, direct].max() < 1e-9
    # the torso is rigid here: pelvis / neck / collars exact, spine within 2 cm, head within 3 cm
    assert err[:, [0, J["neck"], J["left_collar"], J["right_collar"]]].max() < 1e-6
    assert err[:, [J["spine1"], J["spine2"], J["spine3"]]].max() < 0.02
    # head target = ear midpoint, about 0.03 H (5 cm) above SMPL's head joint (as stage I)
    assert err[:, J["head"]].max() == pytest.approx(0.03 * 1.7, abs=0.005)
    # documented offsets: foot target = toe tip (a few cm ahead of the ball), hand = knuckles
    assert 0.01 < err[:, J["left_foot"]].max() < 0.08
    assert err[:, J["left_hand"]].max() < 1e-9
    with pytest.raises(InputDataError):
        kp.smpl_targets_from_blazepose(world[:, :20], rest)


def test_reverse_mapping_agrees_with_stage_one(model: BodyModel) -> None:
    hmr = pytest.importorskip("glamr_core.perception.hmr")
    rng = np.random.default_rng(4)
    world = rng.normal(0, 0.4, (5, 33, 3))
    rest = model.rest_joints().numpy()
    ours = kp.smpl_targets_from_blazepose(world, rest)
    for i in range(5):
        np.testing.assert_allclose(ours[i], hmr.smpl_targets(world[i], rest), atol=1e-9)


def test_docs_tables_match_the_code(model: BodyModel) -> None:
    from glamr_core.paths import repo_root

    text = (repo_root() / "docs" / "body_model.md").read_text()
    for f in (KeypointFormat.COCO17, KeypointFormat.OPENPOSE18, KeypointFormat.BLAZEPOSE33):
        wv, wj = kp.keypoint_weights(f, model.landmarks), kp.keypoint_weights(f)
        for i, ((n, a, b), x, y) in enumerate(zip(kp.KEYPOINT_SOURCES[f], wv, wj, strict=True)):
            assert f"| {i} | {n} | {a} | {x:.1f} | {b} | {y:.1f} |" in text, (f.name, n)


@pytest.mark.parametrize("fmt", list(KeypointFormat))
def test_numpy_joint_keypoints_equal_the_torch_ones(model: BodyModel, fmt: KeypointFormat) -> None:
    """joint_keypoints (numpy, stage IV's per person-frame path) gives smpl_to_keypoints'
    joints-only points, on posed bodies one at a time and batched."""
    rng = np.random.default_rng(5)
    pose = rng.normal(scale=0.4, size=(6, 23, 3))
    joints = np.asarray(model.joints(pose), np.float64)
    want = np.asarray(kp.smpl_to_keypoints(fmt, joints), np.float64)
    assert np.abs(kp.joint_keypoints(fmt, joints) - want).max() < 1e-12
    assert np.abs(kp.joint_keypoints(fmt, joints[2]) - want[2]).max() < 1e-12
    with pytest.raises(InputDataError, match="24, 3"):
        kp.joint_keypoints(fmt, joints[:, :23])
