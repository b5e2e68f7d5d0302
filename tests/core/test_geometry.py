"""Property and hand-computed tests of glamr_core.geometry."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy.spatial.transform import Rotation

from glamr_core import geometry as g
from glamr_core.errors import InputDataError

finite = st.floats(-1.0, 1.0, allow_nan=False, allow_infinity=False)


@st.composite
def axis_angles(draw: st.DrawFn, min_angle: float = 0.0, max_angle: float = math.pi) -> np.ndarray:
    axis = draw(arrays(np.float64, (3,), elements=finite))
    n = np.linalg.norm(axis)
    axis = np.array([0.0, 0.0, 1.0]) if n < 1e-3 else axis / n
    angle = draw(st.floats(min_angle, max_angle))
    return axis * angle


def random_rotations(n: int, seed: int = 0) -> np.ndarray:
    return Rotation.random(n, random_state=seed).as_matrix()


# ------------------------------------------------------------------------------ rotations


@settings(max_examples=200, deadline=None)
@given(axis_angles())
def test_axis_angle_matrix_matches_scipy_and_round_trips(aa: np.ndarray) -> None:
    m = g.axis_angle_to_matrix(aa)
    np.testing.assert_allclose(m, Rotation.from_rotvec(aa).as_matrix(), atol=1e-12)
    back = g.matrix_to_axis_angle(m)
    # same rotation (the axis-angle itself may flip sign exactly at pi)
    np.testing.assert_allclose(g.axis_angle_to_matrix(back), m, atol=1e-9)
    if np.linalg.norm(aa) < math.pi - 1e-6:
        np.testing.assert_allclose(back, aa, atol=1e-7)


@settings(max_examples=200, deadline=None)
@given(arrays(np.float64, (4,), elements=finite))
def test_quaternion_matrix_matches_scipy(q: np.ndarray) -> None:
    if np.linalg.norm(q) < 1e-2:
        q = np.array([0.0, 0.0, 0.0, 1.0])
    m = g.quaternion_to_matrix(q)
    np.testing.assert_allclose(m, Rotation.from_quat(q).as_matrix(), atol=1e-12)
    q2 = g.matrix_to_quaternion(m)
    qn = q / np.linalg.norm(q) * np.sign(q[3] if q[3] != 0 else 1.0)
    assert q2[3] >= 0
    np.testing.assert_allclose(g.quaternion_to_matrix(q2), m, atol=1e-12)
    if abs(qn[3]) > 1e-6:
        np.testing.assert_allclose(q2, qn, atol=1e-9)


@settings(max_examples=100, deadline=None)
@given(axis_angles())
def test_axis_angle_quaternion_and_6d_round_trips(aa: np.ndarray) -> None:
    q = g.axis_angle_to_quaternion(aa)
    np.testing.assert_allclose(g.quaternion_to_matrix(q), g.axis_angle_to_matrix(aa), atol=1e-12)
    np.testing.assert_allclose(
        g.axis_angle_to_matrix(g.quaternion_to_axis_angle(q)), g.axis_angle_to_matrix(aa), atol=1e-9
    )
    d6 = g.axis_angle_to_rot6d(aa)
    m = g.axis_angle_to_matrix(aa)
    np.testing.assert_allclose(d6, np.concatenate([m[:, 0], m[:, 1]]), atol=0)
    np.testing.assert_allclose(g.rot6d_to_matrix(d6), m, atol=1e-12)
    np.testing.assert_allclose(g.axis_angle_to_matrix(g.rot6d_to_axis_angle(d6)), m, atol=1e-9)


@pytest.mark.parametrize(
    "angle", [0.0, 1e-12, 1e-8, 1e-4, 0.5, math.pi - 1e-3, math.pi - 1e-7, math.pi]
)
def test_special_angles(angle: float) -> None:
    for axis in [*np.eye(3).tolist(), [1 / math.sqrt(3)] * 3, [0.6, 0.0, -0.8]]:
        aa = np.array(axis) * angle
        m = g.axis_angle_to_matrix(aa)
        np.testing.assert_allclose(m, Rotation.from_rotvec(aa).as_matrix(), atol=1e-12)
        np.testing.assert_allclose(m @ m.T, np.eye(3), atol=1e-12)
        back = g.matrix_to_axis_angle(m)
        np.testing.assert_allclose(g.axis_angle_to_matrix(back), m, atol=1e-9)
        np.testing.assert_allclose(np.linalg.norm(back), angle, atol=1e-7)
        np.testing.assert_allclose(g.rotation_angle(m), angle, atol=1e-7)


def test_6d_layout_and_gram_schmidt_of_noisy_input() -> None:
    m = random_rotations(50, seed=1)
    d6 = g.matrix_to_rot6d(m)
    assert d6.shape == (50, 6)
    np.testing.assert_array_equal(d6[:, [0, 1, 2]], m[:, :, 0])
    np.testing.assert_array_equal(d6[:, [3, 4, 5]], m[:, :, 1])
    noisy = g.rot6d_to_matrix(d6 * 3.0 + 0.01 * np.random.default_rng(0).normal(size=d6.shape))
    np.testing.assert_allclose(
        noisy @ np.swapaxes(noisy, -1, -2), np.broadcast_to(np.eye(3), (50, 3, 3)), atol=1e-12
    )
    np.testing.assert_allclose(np.linalg.det(noisy), 1.0, atol=1e-12)
    assert g.relative_angle(noisy, m).max() < 0.05


def test_quaternion_multiply_matches_matrix_product() -> None:
    r1, r2 = random_rotations(20, 2), random_rotations(20, 3)
    q = g.quaternion_multiply(g.matrix_to_quaternion(r1), g.matrix_to_quaternion(r2))
    np.testing.assert_allclose(g.quaternion_to_matrix(q), r1 @ r2, atol=1e-12)


def test_batched_leading_dims_and_torch_dtype_kept() -> None:
    aa = torch.randn(2, 5, 7, 3, dtype=torch.float32)
    m = g.axis_angle_to_matrix(aa)
    assert m.shape == (2, 5, 7, 3, 3) and m.dtype == torch.float32
    np.testing.assert_allclose(m.numpy(), g.axis_angle_to_matrix(aa.double().numpy()), atol=1e-5)
    assert g.matrix_to_quaternion(m).shape == (2, 5, 7, 4)
    assert g.heading(m).shape == (2, 5, 7)


def test_bad_shapes_raise_input_data_error() -> None:
    with pytest.raises(InputDataError, match=r"\(\.\.\., 3\)"):
        g.axis_angle_to_matrix(np.zeros((4, 2)))
    with pytest.raises(InputDataError):
        g.matrix_to_quaternion(np.zeros((3, 4)))
    with pytest.raises(InputDataError):
        g.global_to_ego(np.zeros((5, 3)), np.zeros((4, 3, 3)))
    with pytest.raises(InputDataError, match="numpy"):
        g.compose(np.eye(4), torch.eye(4, dtype=torch.float64))


# ------------------------------------------------------------------------------ gradients


def _near_angles() -> torch.Tensor:
    axes = torch.tensor(
        [[1.0, 0, 0], [0, 1.0, 0], [0.6, 0, 0.8], [0.48, 0.6, 0.64]], dtype=torch.float64
    )
    angles = torch.tensor(
        [0.0, 1e-9, 1e-4, 1.0, math.pi - 1e-4, math.pi - 1e-9, math.pi], dtype=torch.float64
    )
    return (axes[:, None, :] * angles[None, :, None]).reshape(-1, 3)


@pytest.mark.parametrize(
    "fn",
    [
        g.axis_angle_to_matrix,
        g.axis_angle_to_quaternion,
        g.axis_angle_to_rot6d,
        lambda a: g.matrix_to_axis_angle(g.axis_angle_to_matrix(a)),
        lambda a: g.quaternion_to_axis_angle(g.axis_angle_to_quaternion(a)),
        lambda a: g.rotation_angle(g.axis_angle_to_matrix(a)),
        lambda a: g.rot6d_to_matrix(g.axis_angle_to_rot6d(a)),
    ],
)
def test_gradients_finite_near_zero_and_pi(fn: object) -> None:
    aa = _near_angles().requires_grad_(True)
    out = fn(aa)  # type: ignore[operator]
    (grad,) = torch.autograd.grad(
        (out * torch.linspace(0.3, 1.7, out.numel(), dtype=out.dtype).reshape(out.shape)).sum(), aa
    )
    assert torch.isfinite(grad).all()


def test_gradcheck_smooth_region() -> None:
    aa = torch.tensor(
        [[0.3, -0.2, 0.5], [1e-5, 2e-5, -1e-5], [2.0, 0.5, -1.0]],
        dtype=torch.float64,
        requires_grad=True,
    )
    assert torch.autograd.gradcheck(g.axis_angle_to_matrix, (aa,))
    assert torch.autograd.gradcheck(
        lambda a: g.matrix_to_axis_angle(g.axis_angle_to_matrix(a)), (aa,)
    )
    assert torch.autograd.gradcheck(
        lambda a: g.quaternion_to_axis_angle(g.axis_angle_to_quaternion(a)), (aa,)
    )
    d6 = torch.randn(4, 6, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(g.rot6d_to_matrix, (d6,))
    m = g.axis_angle_to_matrix(aa.detach()).requires_grad_(True)
    assert torch.autograd.gradcheck(g.heading, (m,))


def test_identity_derivative_of_matrix_to_axis_angle() -> None:
    # d log(exp(a)) / da = I at a = 0
    aa = torch.zeros(3, dtype=torch.float64, requires_grad=True)
    jac = torch.autograd.functional.jacobian(
        lambda a: g.matrix_to_axis_angle(g.axis_angle_to_matrix(a)), aa
    )
    np.testing.assert_allclose(jac.numpy(), np.eye(3), atol=1e-9)


# ------------------------------------------------------------------------------ SE(3), projection


def test_se3_compose_invert_apply() -> None:
    rng = np.random.default_rng(4)
    r = random_rotations(10, 4)
    t = rng.normal(size=(10, 3))
    T = g.make_transform(r, t)
    assert T.shape == (10, 4, 4)
    np.testing.assert_allclose(T[:, 3], np.broadcast_to([0, 0, 0, 1.0], (10, 4)))
    np.testing.assert_allclose(
        g.compose(T, g.invert_transform(T)), np.broadcast_to(np.eye(4), (10, 4, 4)), atol=1e-12
    )
    p = rng.normal(size=(10, 3))
    np.testing.assert_allclose(
        g.transform_points(T, p), np.einsum("nij,nj->ni", r, p) + t, atol=1e-12
    )
    # N points under one transform
    pts = rng.normal(size=(10, 6, 3))
    out = g.transform_points(T[:, None], pts)
    np.testing.assert_allclose(out[3, 2], r[3] @ pts[3, 2] + t[3], atol=1e-12)
    # T_a_c = T_a_b T_b_c applied = applying T_b_c then T_a_b
    T2 = g.make_transform(random_rotations(10, 5), rng.normal(size=(10, 3)))
    np.testing.assert_allclose(
        g.transform_points(g.compose(T, T2), p),
        g.transform_points(T, g.transform_points(T2, p)),
        atol=1e-12,
    )


def test_projection_onto_so3_and_se3() -> None:
    r = random_rotations(20, 6)
    np.testing.assert_allclose(g.project_to_so3(r), r, atol=1e-12)
    noisy = r + 0.05 * np.random.default_rng(6).normal(size=r.shape)
    p = g.project_to_so3(noisy)
    np.testing.assert_allclose(np.linalg.det(p), 1.0, atol=1e-12)
    assert g.relative_angle(p, r).max() < 0.2
    # a reflection projects to a proper rotation
    assert np.linalg.det(g.project_to_so3(np.diag([1.0, 1.0, -1.0]))) == pytest.approx(1.0)
    # the mean of two rotations about z by +-a is the identity rotation
    mean = 0.5 * (
        g.make_transform(g.rotation_z(np.array(0.4)), np.array([1.0, 0, 0]))
        + g.make_transform(g.rotation_z(np.array(-0.4)), np.array([3.0, 0, 0]))
    )
    np.testing.assert_allclose(
        g.project_to_se3(mean), g.make_transform(np.eye(3), np.array([2.0, 0, 0])), atol=1e-12
    )


def test_project_points_hand_computed() -> None:
    K = np.array([[1000.0, 0, 320], [0, 1000.0, 240], [0, 0, 1]])
    uv = g.project_points(np.array([[0.5, -0.25, 2.0], [0.0, 0.0, 4.0]]), K)
    np.testing.assert_allclose(uv, [[570.0, 115.0], [320.0, 240.0]])


# ------------------------------------------------------------------------------ heading


def _heading_by_swing(r: np.ndarray) -> float:
    """Reference: minimal rotation taking the up axis R[:,1] onto z, then yaw of forward."""
    up, fwd = r[:, 1], r[:, 2]
    z = np.array([0.0, 0.0, 1.0])
    axis = np.cross(up, z)
    s, c = np.linalg.norm(axis), float(up @ z)
    swing = (
        np.eye(3) if s < 1e-12 else Rotation.from_rotvec(axis / s * math.atan2(s, c)).as_matrix()
    )
    f = swing @ fwd
    return math.atan2(f[1], f[0])


def test_heading_hand_cases() -> None:
    c = g.SMPL_CANONICAL_ROT
    np.testing.assert_allclose(c @ [0, 1.0, 0], [0, 0, 1.0])  # up -> world z
    np.testing.assert_allclose(c @ [0, 0, 1.0], [1.0, 0, 0])  # forward -> world x
    np.testing.assert_allclose(c @ [1.0, 0, 0], [0, 1.0, 0])  # left -> world y
    assert g.heading(c) == pytest.approx(0.0)
    assert g.heading(g.rotation_z(np.array(math.pi / 2)) @ c) == pytest.approx(math.pi / 2)
    assert abs(g.heading(g.rotation_z(np.array(math.pi)) @ c)) == pytest.approx(math.pi)
    # leaning forward (about the body's left axis) keeps the heading
    lean = Rotation.from_rotvec([0, 1.2, 0]).as_matrix()  # world y = body left at heading 0
    assert g.heading(lean @ c) == pytest.approx(0.0, abs=1e-12)
    # lying on the back with feet towards -x (up axis = -x... body forward = +z)
    lying = Rotation.from_rotvec([0, -math.pi / 2 + 0.1, 0]).as_matrix() @ c
    assert g.heading(lying) == pytest.approx(_heading_by_swing(lying))


def test_heading_is_not_an_euler_yaw() -> None:
    # a body turned 0.5 rad after a 57 deg swing about a diagonal horizontal axis
    c = g.SMPL_CANONICAL_ROT
    swing = Rotation.from_rotvec([0.7, 0.7, 0.0]).as_matrix()
    r = g.rotation_z(np.array(0.5)) @ swing @ c
    assert g.heading(r) == pytest.approx(0.5, abs=1e-12)
    q = r @ c.T
    euler_yaw = Rotation.from_matrix(q).as_euler("ZYX")[0]
    assert abs(euler_yaw - 0.5) > 0.05


@settings(max_examples=200, deadline=None)
@given(axis_angles(), st.floats(-math.pi, math.pi))
def test_heading_matches_swing_twist_and_composes(aa: np.ndarray, yaw: float) -> None:
    r = g.axis_angle_to_matrix(aa)
    if r[2, 1] < -0.999:  # up axis almost exactly down: heading undefined
        return
    h = g.heading(r)
    assert h == pytest.approx(_heading_by_swing(r), abs=1e-6)
    h2 = g.heading(g.rotation_z(np.array(yaw)) @ r)
    assert g.wrap_angle(np.array(h2 - h - yaw)) == pytest.approx(0.0, abs=1e-6)
    local = g.remove_heading(r)
    assert g.heading(local) == pytest.approx(0.0, abs=1e-9)
    np.testing.assert_allclose(g.heading_matrix(r) @ local, r, atol=1e-12)


# ------------------------------------------------------------------------- egocentric trajectory


def smooth_trajectory(
    t: int, seed: int, batch: tuple[int, ...] = ()
) -> tuple[np.ndarray, np.ndarray]:
    """Random smooth walk: positions (*batch, T, 3), SMPL root rotations (*batch, T, 3, 3)."""
    rng = np.random.default_rng(seed)
    k = np.ones(9) / 9.0

    def smooth(x: np.ndarray) -> np.ndarray:
        return np.apply_along_axis(lambda v: np.convolve(v, k, mode="same"), -1, x)

    yaw_rate = smooth(rng.normal(0, 0.15, size=(*batch, t)))
    h = rng.uniform(-math.pi, math.pi, size=(*batch, 1)) + np.cumsum(yaw_rate, -1)
    speed = 0.04 + 0.02 * smooth(rng.normal(size=(*batch, t)))
    side = 0.01 * smooth(rng.normal(size=(*batch, t)))
    vel = np.stack([speed * np.cos(h) - side * np.sin(h), speed * np.sin(h) + side * np.cos(h)], -1)
    xy = rng.normal(0, 3, size=(*batch, 1, 2)) + np.cumsum(vel, -2)
    z = 0.9 + 0.03 * smooth(rng.normal(size=(*batch, t)))
    pos = np.concatenate([xy, z[..., None]], -1)
    tilt = np.stack([smooth(rng.normal(0, 0.2, size=(*batch, t))) for _ in range(3)], -1)
    rot = g.rotation_z(h) @ g.SMPL_CANONICAL_ROT @ g.axis_angle_to_matrix(tilt)
    return pos, rot


@pytest.mark.parametrize("seed", range(5))
def test_global_ego_global_identity(seed: int) -> None:
    pos, rot = smooth_trajectory(120, seed)
    psi = g.global_to_ego(pos, rot)
    assert psi.shape == (120, 11)
    pos2, rot2 = g.ego_to_global(psi)
    np.testing.assert_allclose(pos2, pos, atol=1e-10)
    np.testing.assert_allclose(rot2, rot, atol=1e-10)
    psi2 = g.global_to_ego(pos2, rot2)
    np.testing.assert_allclose(psi2, psi, atol=1e-10)
    # eta has zero heading, (cos, sin) unit
    assert np.abs(g.heading(g.rot6d_to_matrix(psi[:, g.EGO_ETA]))).max() < 1e-9
    np.testing.assert_allclose(np.linalg.norm(psi[:, g.EGO_DHEADING], axis=-1), 1.0)


def test_ego_global_ego_identity_from_ego_side() -> None:
    # ego trajectories whose eta has zero heading (the space GlobalToEgo produces)
    rng = np.random.default_rng(7)
    t = 80
    dh = rng.normal(0, 0.1, size=t)
    eta = g.matrix_to_rot6d(
        g.remove_heading(
            g.SMPL_CANONICAL_ROT @ g.axis_angle_to_matrix(rng.normal(0, 0.3, size=(t, 3)))
        )
    )
    psi = np.concatenate(
        [
            rng.normal(0, 0.05, size=(t, 2)),
            rng.uniform(0.7, 1.0, size=(t, 1)),
            eta,
            np.cos(dh)[:, None],
            np.sin(dh)[:, None],
        ],
        -1,
    )
    psi2 = g.global_to_ego(*g.ego_to_global(psi))
    np.testing.assert_allclose(psi2, psi, atol=1e-10)


def test_ego_hand_computed_walks() -> None:
    c = g.SMPL_CANONICAL_ROT
    # walking along +y facing +y (heading pi/2), 0.1 m per frame: each step is forward,
    # i.e. +x in the heading frame
    t = 4
    pos = np.stack([np.full(t, 2.0), 1.0 + 0.1 * np.arange(t), np.full(t, 0.95)], -1)
    rot = np.broadcast_to(g.rotation_z(np.array(math.pi / 2)) @ c, (t, 3, 3))
    psi = g.global_to_ego(pos, rot)
    np.testing.assert_allclose(psi[0, :3], [2.0, 1.0, 0.95])
    np.testing.assert_allclose(psi[1:, :2], np.broadcast_to([0.1, 0.0], (t - 1, 2)), atol=1e-12)
    np.testing.assert_allclose(psi[0, 9:], [0.0, 1.0], atol=1e-12)  # absolute heading pi/2
    np.testing.assert_allclose(psi[1:, 9:], np.broadcast_to([1.0, 0.0], (t - 1, 2)), atol=1e-12)
    np.testing.assert_allclose(
        psi[:, 3:9], np.broadcast_to(g.matrix_to_rot6d(c), (t, 6)), atol=1e-12
    )
    # side step to the body's left while facing +x: +dy
    psi = g.global_to_ego(np.array([[0, 0, 1.0], [0, 0.2, 1.0]]), np.broadcast_to(c, (2, 3, 3)))
    np.testing.assert_allclose(psi[1, :2], [0.0, 0.2], atol=1e-12)
    # turning 90 deg left in one frame: step expressed in the PREVIOUS frame's heading
    rot = np.stack([c, g.rotation_z(np.array(math.pi / 2)) @ c])
    psi = g.global_to_ego(np.array([[0, 0, 1.0], [0.3, 0, 1.0]]), rot)
    np.testing.assert_allclose(psi[1, :2], [0.3, 0.0], atol=1e-12)
    np.testing.assert_allclose(psi[1, 9:], [0.0, 1.0], atol=1e-12)


def test_ego_batched_torch_and_gradients() -> None:
    pos, rot = smooth_trajectory(30, 11, batch=(2, 3))
    psi_np = g.global_to_ego(pos, rot)
    assert psi_np.shape == (2, 3, 30, 11)
    np.testing.assert_allclose(psi_np[1, 2], g.global_to_ego(pos[1, 2], rot[1, 2]), atol=1e-12)
    pt = torch.tensor(pos, requires_grad=True)
    rt = torch.tensor(rot, requires_grad=True)
    psi = g.global_to_ego(pt, rt)
    np.testing.assert_allclose(psi.detach().numpy(), psi_np, atol=1e-12)
    psi.sum().backward()
    assert pt.grad is not None and rt.grad is not None
    assert torch.isfinite(pt.grad).all() and torch.isfinite(rt.grad).all()
    e = torch.tensor(psi_np, requires_grad=True)
    p2, r2 = g.ego_to_global(e)
    (p2.sum() + r2.sum()).backward()
    assert e.grad is not None and torch.isfinite(e.grad).all()
    small = torch.tensor(psi_np[0, 0, :6], requires_grad=True)
    assert torch.autograd.gradcheck(lambda x: g.ego_to_global(x)[0], (small,))


# ------------------------------------------------------------------------- real mocap

MOCAP_FILES = {
    "dataset-1_walk_normal_001.bvh": "forward",
    "dataset-1_walk-back_normal_001.bvh": "backward",
    "dataset-1_walk-left_normal_001.bvh": "forward",  # walks towards its left, facing there
    "dataset-1_walk-right_normal_001.bvh": "forward",
    "dataset-1_dash_normal_001.bvh": "forward",
    "dataset-1_bow_normal_001.bvh": "in_place",
}
# dataset-2 lies late in the archive: used only when the corpus cache has it unpacked
MOCAP_OPTIONAL = {
    "dataset-2_walk-turn-left_normal_003.bvh": "turn_left",
    "dataset-2_walk-turn-right_normal_008.bvh": "turn_right",
}


@pytest.fixture(scope="module")
def mocap(tmp_path_factory: pytest.TempPathFactory) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Real Bandai Namco clips retargeted to SMPL by glamr_core.corpus: name -> (pos, rot)."""
    import tarfile

    from glamr_core import corpus
    from glamr_core.bvh import read_bvh
    from glamr_core.paths import data_dir

    paths = {
        n: next(iter((corpus.cache_dir() / "bandai-namco").rglob(n)), None) for n in MOCAP_FILES
    }
    if any(p is None for p in paths.values()):
        archive = data_dir() / corpus.ARCHIVE_RELATIVE
        if not archive.is_file():
            pytest.skip(f"shared Bandai archive not found at {archive}")
        out = tmp_path_factory.mktemp("bandai")
        want = set(MOCAP_FILES)
        with tarfile.open(archive, "r:xz") as tar:
            for member in tar:  # dataset-1 comes first in the archive
                name = Path(member.name).name
                if name in want:
                    tar.extract(member, out, filter="data")
                    paths[name] = next(out.rglob(name))
                    want.discard(name)
                    if not want:
                        break
    for n in MOCAP_OPTIONAL:
        found = next(iter((corpus.cache_dir() / "bandai-namco").rglob(n)), None)
        if found is not None:
            paths[n] = found
    rest = corpus.default_rest_joints()
    clips = {}
    for name, p in paths.items():
        assert p is not None
        m = corpus.retarget(read_bvh(p), corpus.BANDAI_MAPPING, rest)
        clips[name] = (
            m.root_position.astype(np.float64),
            g.axis_angle_to_matrix(m.root_orient.astype(np.float64)),
        )
    return clips


def test_ego_round_trips_and_semantics_on_real_mocap(
    mocap: dict[str, tuple[np.ndarray, np.ndarray]],
) -> None:
    for name, (pos, rot) in mocap.items():
        psi = g.global_to_ego(pos, rot)
        pos2, rot2 = g.ego_to_global(psi)
        np.testing.assert_allclose(pos2, pos, atol=1e-9, err_msg=name)
        np.testing.assert_allclose(rot2, rot, atol=1e-9, err_msg=name)
        np.testing.assert_allclose(g.global_to_ego(pos2, rot2), psi, atol=1e-9, err_msg=name)
        # torch, float32, batched windows of 100 frames as the trajectory predictor uses them
        win = min(100, len(pos))
        t = (len(pos) // win) * win
        pw = torch.tensor(pos[:t].reshape(-1, win, 3), dtype=torch.float32)
        rw = torch.tensor(rot[:t].reshape(-1, win, 3, 3), dtype=torch.float32)
        p3, r3 = g.ego_to_global(g.global_to_ego(pw, rw))
        assert (p3 - pw).abs().max() < 1e-3 and (r3 - rw).abs().max() < 1e-4
        # semantics of the convention on real motion
        kind = {**MOCAP_FILES, **MOCAP_OPTIONAL}[name]
        z = psi[:, g.EGO_Z]
        assert 0.6 < np.median(z) < 1.2, name  # pelvis height
        local_up = g.rot6d_to_matrix(psi[:, g.EGO_ETA])[:, :, 1]  # body up axis, heading removed
        assert np.median(local_up[:, 2]) > 0.9, name  # upright
        dx, dy = psi[1:, 0], psi[1:, 1]
        dh = np.arctan2(psi[1:, 10], psi[1:, 9])
        travel = np.abs(dx).sum() + np.abs(dy).sum()
        if kind == "forward":
            assert dx.sum() > 0.8 * travel, name  # steps along the facing direction
            # heading 0 = world +x: the heading is the direction the pelvis travels
            net = pos[-1, :2] - pos[0, :2]
            mean_h = np.angle(np.exp(1j * g.heading(rot)).mean())
            assert abs(g.wrap_angle(np.array(mean_h - math.atan2(net[1], net[0])))) < 0.3, name
        elif kind == "backward":
            assert dx.sum() < -0.6 * travel, name
        elif kind == "turn_left":
            assert dh.sum() > 0.5, name  # counter-clockwise seen from above = +heading
        elif kind == "turn_right":
            assert dh.sum() < -0.5, name
        else:
            assert np.linalg.norm(pos[-1, :2] - pos[0, :2]) < 1.0, name


def test_global_to_ego_step_is_frame_one_of_global_to_ego() -> None:
    """The streaming step (numpy, one frame) gives what the batch GlobalToEgo gives for the
    second of two frames, across headings that wrap past +-pi."""
    rng = np.random.default_rng(3)
    for _ in range(20):
        pos = rng.normal(size=(2, 3))
        aa = rng.normal(size=(2, 3)) * 2.0
        rot = np.asarray(g.axis_angle_to_matrix(aa), np.float64)
        want = np.asarray(g.global_to_ego(pos, rot), np.float64)[1]
        got = g.global_to_ego_step(pos[0], rot[0], pos[1], rot[1])
        assert np.abs(got - want).max() < 1e-9
