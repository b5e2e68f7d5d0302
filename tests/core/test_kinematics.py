"""glamr_core.kinematics: the numpy SMPL-24 chain against the body model's torch chain and the
other numpy chains it replaces."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from glamr_core import geometry as geo
from glamr_core import kinematics as K
from glamr_core.body_model import BodyModel
from glamr_core.errors import InputDataError


@pytest.fixture(scope="module")
def model() -> BodyModel:
    return BodyModel.default(dtype=torch.float64)


def _random(rng: np.random.Generator, n: int, model: BodyModel) -> dict[str, np.ndarray]:
    return {
        "body_pose": rng.normal(0, 0.6, (n, 23, 3)),
        "root_orient": rng.normal(0, 1.5, (n, 3)),
        "root_position": rng.normal(0, 2.0, (n, 3)),
        "betas": rng.normal(0, 1.5, (n, model.num_betas)),
    }


def test_equals_body_model_fk_on_random_poses_and_shapes(model: BodyModel) -> None:
    rng = np.random.default_rng(0)
    r = _random(rng, 50, model)
    want = model.joints(r["body_pose"], r["root_orient"], r["root_position"], r["betas"])
    rest = model.rest_joints(r["betas"])  # (50, 24, 3)
    got = K.joints(rest, r["body_pose"], r["root_orient"], r["root_position"])
    assert got.shape == (50, 24, 3)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-10)
    # rest pelvis as root position, one shape for all frames, as the body model does
    want0 = model.joints(r["body_pose"], r["root_orient"])
    got0 = K.joints(model.rest_joints().numpy(), r["body_pose"], r["root_orient"])
    np.testing.assert_allclose(got0, want0, rtol=0, atol=1e-10)


def test_global_rotations_equal_body_model(model: BodyModel) -> None:
    from glamr_core.body_model import forward_kinematics as torch_fk
    from glamr_core.types import SMPL_PARENTS

    rng = np.random.default_rng(1)
    r = _random(rng, 9, model)
    rest = model.rest_joints(r["betas"])
    local = K.local_rotations(r["body_pose"], r["root_orient"])
    want_j, want_g = torch_fk(torch.tensor(local), torch.tensor(rest), SMPL_PARENTS)
    got = K.forward_kinematics(rest, local)
    np.testing.assert_allclose(got.rotations, want_g.numpy(), rtol=0, atol=1e-12)
    np.testing.assert_allclose(got.joints, want_j.numpy(), rtol=0, atol=1e-12)


def test_pose_forms_agree(model: BodyModel) -> None:
    """Axis-angle or matrices, 23 joints + root rotation or 24 joints, batched or not."""
    rng = np.random.default_rng(2)
    r = _random(rng, 4, model)
    rest = model.rest_joints().numpy()
    ref = K.joints(rest, r["body_pose"], r["root_orient"], r["root_position"])
    aa24 = np.concatenate([r["root_orient"][:, None], r["body_pose"]], axis=1)
    forms = [
        K.joints(rest, aa24, root_position=r["root_position"]),
        K.joints(rest, geo.axis_angle_to_matrix(aa24), root_position=r["root_position"]),
        K.joints(
            rest,
            geo.axis_angle_to_matrix(r["body_pose"]),
            geo.axis_angle_to_matrix(r["root_orient"]),
            r["root_position"],
        ),
        np.stack(
            [
                K.joints(rest, r["body_pose"][i], r["root_orient"][i], r["root_position"][i])
                for i in range(4)
            ]
        ),
    ]
    for got in forms:
        np.testing.assert_allclose(got, ref, rtol=0, atol=1e-12)


def test_axis_angle_to_matrix_matches_geometry_including_tiny_angles() -> None:
    rng = np.random.default_rng(5)
    aa = np.concatenate(
        [rng.normal(0, 2.0, (100, 3)), rng.normal(0, 1e-9, (5, 3)), np.zeros((1, 3))]
    )
    np.testing.assert_allclose(
        K.axis_angle_to_matrix(aa), geo.axis_angle_to_matrix(aa), rtol=0, atol=1e-13
    )


@pytest.mark.parametrize(
    ("rest", "pose", "root"),
    [
        (np.zeros((23, 3)), np.zeros((23, 3)), None),
        (np.zeros((24, 3)), np.zeros((22, 3)), None),
        (np.zeros((24, 3)), np.zeros((24, 3)), np.zeros(3)),
        (np.zeros((24, 3)), np.zeros((23, 3)), np.zeros(4)),
    ],
)
def test_bad_shapes_raise_input_data_error(
    rest: np.ndarray, pose: np.ndarray, root: np.ndarray | None
) -> None:
    with pytest.raises(InputDataError):
        K.forward_kinematics(rest, pose, root)
