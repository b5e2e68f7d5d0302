"""Tests of glamr_core.body_model and the default self-made body model."""

from __future__ import annotations

import pickle
import sys
import types
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import scipy.sparse
import torch

from glamr_core import geometry as g
from glamr_core.body_model import (
    DEFAULT_MODEL_PATH,
    SMPL_MODEL_ENV,
    BodyModel,
    forward_kinematics,
    load_body_model,
    load_smpl_arrays,
    load_smpl_pickle,
    resolve_model_path,
)
from glamr_core.body_model_builder import DEFAULT_HEIGHT_M, build_default_body_model
from glamr_core.errors import InputDataError, ModelError
from glamr_core.types import SMPL_JOINT_NAMES, SMPL_PARENTS

H = DEFAULT_HEIGHT_M
J = {n: i for i, n in enumerate(SMPL_JOINT_NAMES)}


@pytest.fixture(scope="module")
def model() -> BodyModel:
    return BodyModel.default(dtype=torch.float64)


def random_smpl_like_arrays(n_v: int = 300, seed: int = 0) -> dict[str, np.ndarray]:
    """A random SMPL-format model with non-zero pose blend shapes (exercises posedirs)."""
    rng = np.random.default_rng(seed)
    w = rng.random((n_v, 24)) ** 4
    w /= w.sum(1, keepdims=True)
    jreg = rng.random((24, n_v)) * (rng.random((24, n_v)) < 0.05)
    jreg[:, 0] += 1e-3
    jreg /= jreg.sum(1, keepdims=True)
    kt = np.array([[4294967295, *SMPL_PARENTS[1:]], list(range(24))], dtype=np.uint32)
    return {
        "v_template": rng.normal(0, 0.3, (n_v, 3)),
        "shapedirs": rng.normal(0, 0.01, (n_v, 3, 10)),
        "posedirs": rng.normal(0, 0.01, (n_v, 3, 207)),
        "J_regressor": jreg,
        "weights": w,
        "kintree_table": kt,
        "f": rng.integers(0, n_v, (50, 3)),
    }


# ------------------------------------------------------------------------------ default model


def test_committed_default_model_equals_a_fresh_build() -> None:
    fresh = build_default_body_model()
    with np.load(DEFAULT_MODEL_PATH) as z:
        assert set(fresh) <= set(z.files)
        for k, v in fresh.items():
            assert z[k].shape == v.shape and z[k].dtype == v.dtype, k
            if np.issubdtype(v.dtype, np.floating):
                # to rounding: numpy releases differ in the last bits of the same sums
                np.testing.assert_allclose(z[k], v, rtol=0, atol=1e-12, err_msg=k)
            else:
                np.testing.assert_array_equal(z[k], v, err_msg=k)
    assert DEFAULT_MODEL_PATH.stat().st_size < 2_000_000


def test_default_skeleton_follows_the_cited_proportions(model: BodyModel) -> None:
    rest = model.rest_joints().numpy()
    assert rest.shape == (24, 3)
    np.testing.assert_allclose(rest[0], 0.0, atol=1e-9)  # pelvis at the origin

    def dist(a: str, b: str) -> float:
        return float(np.linalg.norm(rest[J[a]] - rest[J[b]]))

    for side in ("left", "right"):
        # Winter (2009) Fig. 4.1: thigh 0.245 H, shank 0.246 H, upper arm 0.186 H, forearm 0.146 H
        assert dist(f"{side}_hip", f"{side}_knee") == pytest.approx(0.245 * H, rel=0.01)
        assert dist(f"{side}_knee", f"{side}_ankle") == pytest.approx(0.246 * H, rel=0.01)
        assert dist(f"{side}_shoulder", f"{side}_elbow") == pytest.approx(0.186 * H, rel=1e-3)
        assert dist(f"{side}_elbow", f"{side}_wrist") == pytest.approx(0.146 * H, rel=1e-3)
    # left is +x, up is +y, forward is +z (SMPL native frame)
    assert rest[J["left_hip"], 0] > 0 > rest[J["right_hip"], 0]
    assert rest[J["head"], 1] > rest[J["neck"], 1] > rest[J["spine3"], 1] > 0
    assert rest[J["left_foot"], 2] > rest[J["left_ankle"], 2]
    # mesh: stature H, feet on the floor 0.58 H below the pelvis, T-pose span
    v = model.shaped_vertices().numpy()
    assert v[:, 1].max() - v[:, 1].min() == pytest.approx(H, abs=2e-3)
    assert v[:, 1].min() == pytest.approx(-0.58 * H, abs=2e-3)
    assert v[:, 0].max() - v[:, 0].min() == pytest.approx(1.09 * H, rel=0.01)


def test_default_model_arrays_are_well_formed(model: BodyModel) -> None:
    w = model.lbs_weights.numpy()
    np.testing.assert_allclose(w.sum(1), 1.0, atol=1e-6)
    assert (w >= 0).all()
    jr = model.J_regressor.numpy()
    np.testing.assert_allclose(jr.sum(1), 1.0, atol=1e-6)
    assert (jr > 0).sum(1).max() <= 12  # sparse, like SMPL's
    assert not model.pose_dependent  # posedirs are zeros, on purpose
    faces = model.faces
    assert faces.min() >= 0 and faces.max() < model.num_vertices
    # closed capsules: every edge is shared by exactly two faces
    edges = np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), 1)
    _, counts = np.unique(edges, axis=0, return_counts=True)
    assert (counts == 2).all()
    for name in ("nose", "left_eye", "right_ear", "left_heel", "right_big_toe", "left_pinky"):
        assert 0 <= model.landmarks[name] < model.num_vertices


def test_shape_directions(model: BodyModel) -> None:
    lm = model.landmarks

    def stature(b: np.ndarray) -> float:
        v = model.shaped_vertices(b)
        return float(v[lm["head_top"], 1] - v[:, 1].min())

    zero = np.zeros(10)
    e = np.eye(10)
    assert stature(e[0]) == pytest.approx(1.04 * stature(zero), rel=1e-3)
    # build: thicker limbs, same skeleton
    np.testing.assert_allclose(model.rest_joints(e[1]), model.rest_joints(zero), atol=1e-9)
    v0, v1 = model.shaped_vertices(zero), model.shaped_vertices(e[1])
    knee = model.rest_joints(zero)[J["left_knee"]]
    thigh = model.lbs_weights.numpy()[:, J["left_hip"]] == 1.0
    r0 = np.linalg.norm((v0 - knee)[thigh][:, [0, 2]], axis=1).mean()
    r1 = np.linalg.norm((v1 - knee)[thigh][:, [0, 2]], axis=1).mean()
    assert r1 > r0 * 1.05
    # leg length: longer legs, same upper body lengths
    r0j, r2j = model.rest_joints(zero), model.rest_joints(e[2])
    assert np.linalg.norm(r2j[J["left_ankle"]] - r2j[J["left_hip"]]) > 1.04 * np.linalg.norm(
        r0j[J["left_ankle"]] - r0j[J["left_hip"]]
    )
    np.testing.assert_allclose(
        r2j[J["head"]] - r2j[J["pelvis"]], r0j[J["head"]] - r0j[J["pelvis"]], atol=1e-9
    )
    # shoulder breadth, arm length, hip breadth
    r3j, r4j, r5j = model.rest_joints(e[3]), model.rest_joints(e[4]), model.rest_joints(e[5])
    assert r3j[J["left_shoulder"], 0] - r0j[J["left_shoulder"], 0] == pytest.approx(0.015, abs=1e-6)
    assert r4j[J["left_wrist"], 0] > r0j[J["left_wrist"], 0] + 0.015
    assert r5j[J["left_hip"], 0] - r0j[J["left_hip"], 0] == pytest.approx(0.01, abs=1e-6)
    np.testing.assert_allclose(model.rest_joints(e[7]), model.rest_joints(zero))  # padding


# ------------------------------------------------------------------------------ kinematics


def naive_fk(rot: np.ndarray, rest: np.ndarray) -> np.ndarray:
    """Reference chain with 4x4 homogeneous matrices."""
    out = []
    glob: list[np.ndarray] = []
    for j, p in enumerate(SMPL_PARENTS):
        local = np.eye(4)
        local[:3, :3] = rot[j]
        local[:3, 3] = rest[j] - (rest[p] if p >= 0 else 0.0)
        glob.append(local if p < 0 else glob[p] @ local)
        out.append(glob[j][:3, 3])
    return np.array(out)


def test_forward_kinematics_matches_naive_chain(model: BodyModel) -> None:
    rng = np.random.default_rng(0)
    rest = model.rest_joints(rng.normal(size=10))
    rot = g.axis_angle_to_matrix(rng.normal(0, 0.5, (24, 3)))
    joints, grot = forward_kinematics(torch.tensor(rot), torch.tensor(rest), SMPL_PARENTS)
    np.testing.assert_allclose(joints.numpy(), naive_fk(rot, rest), atol=1e-12)
    np.testing.assert_allclose(
        grot[J["left_elbow"]].numpy(),
        rot[0] @ rot[3] @ rot[6] @ rot[9] @ rot[13] @ rot[16] @ rot[18],
        atol=1e-12,
    )


def test_fk_hand_cases(model: BodyModel) -> None:
    rest = model.rest_joints().numpy()
    zero = np.zeros((23, 3))
    np.testing.assert_allclose(model.joints(zero), rest, atol=1e-12)
    root = np.array([1.0, 2.0, 0.9])
    np.testing.assert_allclose(model.joints(zero, None, root), rest + root, atol=1e-12)
    # bend the left elbow 90 deg about the body's up axis (y): the forearm swings forward (+z)
    pose = zero.copy()
    pose[J["left_elbow"] - 1] = [0.0, -np.pi / 2, 0.0]
    jts = model.joints(pose)
    forearm = jts[J["left_wrist"]] - jts[J["left_elbow"]]
    np.testing.assert_allclose(forearm, [0, 0, 0.146 * H], atol=1e-9)
    np.testing.assert_allclose(jts[: J["left_elbow"]], rest[: J["left_elbow"]], atol=1e-12)
    # a root rotation rotates every joint about the pelvis
    ro = np.array([0.3, -1.2, 0.5])
    np.testing.assert_allclose(
        model.joints(zero, ro, root), rest @ g.axis_angle_to_matrix(ro).T + root, atol=1e-12
    )
    # a standing person in the z-up world: SMPL canonical orientation puts the head above the pelvis
    up = model.joints(zero, g.matrix_to_axis_angle(g.SMPL_CANONICAL_ROT))
    assert up[J["head"], 2] > 0.5 and abs(up[J["head"], 0]) < 0.05
    assert up[J["left_hip"], 1] > 0  # left = +y when facing +x


def test_vertices_skin_rigidly_and_match_joints(model: BodyModel) -> None:
    rng = np.random.default_rng(1)
    pose = torch.tensor(rng.normal(0, 0.4, (5, 23, 3)))
    ro = torch.tensor(rng.normal(0, 1.0, (5, 3)))
    rp = torch.tensor(rng.normal(0, 1.0, (5, 3)))
    betas = torch.tensor(rng.normal(0, 1.0, (5, 10)))
    out = model(pose, ro, rp, betas)
    assert out.vertices is not None and out.vertices.shape == (5, model.num_vertices, 3)
    np.testing.assert_allclose(
        out.joints.numpy(), model.joints(pose, ro, rp, betas).numpy(), atol=1e-12
    )
    np.testing.assert_allclose(out.joints[:, 0].numpy(), rp.numpy(), atol=1e-12)
    # the joint regressor applied to the posed mesh lands near the FK joints (rings are rigid
    # at their joint: blend weights 50/50 there, so it is exact only at zero pose)
    zero = model(torch.zeros(23, 3, dtype=torch.float64), betas=betas[0])
    assert zero.vertices is not None
    np.testing.assert_allclose(
        (model.J_regressor @ zero.vertices).numpy(), zero.joints.numpy(), atol=1e-6
    )
    # vertices weighted 1.0 to a joint move rigidly with it
    w = model.lbs_weights.numpy()
    rigid = np.where(w[:, J["left_knee"]] == 1.0)[0]
    v0 = model.shaped_vertices(betas[0])[rigid]
    j0 = model.rest_joints(betas[0])
    rel0 = (v0 - j0[J["left_knee"]]).norm(dim=-1)
    rel1 = (out.vertices[0, rigid] - out.joints[0, J["left_knee"]]).norm(dim=-1)
    np.testing.assert_allclose(rel1.numpy(), rel0.numpy(), atol=1e-9)


def test_transl_mapping_and_broadcasting(model: BodyModel) -> None:
    betas = torch.randn(4, 10, dtype=torch.float64)
    rp = torch.randn(4, 3, dtype=torch.float64)
    tr = model.transl_from_root_position(rp, betas)
    np.testing.assert_allclose(
        model.root_position_from_transl(tr, betas).numpy(), rp.numpy(), atol=1e-12
    )
    np.testing.assert_allclose(
        (tr + model.rest_joints(betas)[:, 0]).numpy(), rp.numpy(), atol=1e-12
    )
    # (T, 23, 3) poses with one shape, one root orientation per frame
    pose = torch.randn(7, 23, 3, dtype=torch.float64) * 0.2
    jts = model.joints(pose, torch.zeros(7, 3, dtype=torch.float64), None, betas[0, :4])
    assert jts.shape == (7, 24, 3)
    # numpy in, numpy out
    assert isinstance(model.joints(pose.numpy()), np.ndarray)
    with pytest.raises(InputDataError, match="23, 3"):
        model.joints(torch.zeros(24, 3))
    with pytest.raises(InputDataError, match="betas"):
        model.joints(torch.zeros(23, 3), betas=torch.ones(12))


def test_gradients_through_fk_and_skinning(model: BodyModel) -> None:
    pose = (torch.randn(2, 23, 3, dtype=torch.float64) * 0.3).requires_grad_(True)
    ro = torch.zeros(2, 3, dtype=torch.float64, requires_grad=True)  # exactly 0: Taylor branch
    betas = torch.zeros(2, 10, dtype=torch.float64, requires_grad=True)
    out = model(pose, ro, None, betas)
    assert out.vertices is not None
    (out.joints.square().sum() + out.vertices.square().sum()).backward()
    for t in (pose, ro, betas):
        assert t.grad is not None and torch.isfinite(t.grad).all() and t.grad.abs().sum() > 0
    small = torch.randn(1, 23, 3, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda p: model.joints(p), (small,))


# ------------------------------------------------------------------------------ smplx agreement


def _smplx_model(arrays: dict[str, np.ndarray], landmarks: dict[str, int]) -> Any:
    smplx = pytest.importorskip("smplx")
    vid = {
        k: landmarks.get(n, 0)
        for k, n in [
            ("nose", "nose"),
            ("reye", "right_eye"),
            ("leye", "left_eye"),
            ("rear", "right_ear"),
            ("lear", "left_ear"),
        ]
    }
    return smplx.SMPL(
        model_path="",
        data_struct=smplx.utils.Struct(**arrays),
        vertex_ids=vid,
        use_feet_keypoints=False,
        use_hands=False,
        num_betas=arrays["shapedirs"].shape[-1],
        dtype=torch.float64,
    )


@pytest.mark.parametrize("which", ["default", "random_with_posedirs"])
def test_matches_smplx(which: str, tmp_path: Path) -> None:
    default = dict(np.load(DEFAULT_MODEL_PATH))
    arrays = default if which == "default" else random_smpl_like_arrays()
    ours = BodyModel(arrays, which, dtype=torch.float64)
    ref = _smplx_model(arrays, ours.landmarks)
    rng = np.random.default_rng(3)
    n = 6
    pose = torch.tensor(rng.normal(0, 0.5, (n, 23, 3)))
    ro = torch.tensor(rng.normal(0, 1.0, (n, 3)))
    betas = torch.tensor(rng.normal(0, 1.0, (n, 10)))
    transl = torch.tensor(rng.normal(0, 1.0, (n, 3)))
    r = ref(betas=betas, body_pose=pose.reshape(n, 69), global_orient=ro, transl=transl)
    rp = ours.root_position_from_transl(transl, betas)
    out = ours(pose, ro, rp, betas)
    assert out.vertices is not None
    # 1e-7 m: smplx's Rodrigues adds 1e-8 to every rotation vector before taking its norm
    np.testing.assert_allclose(out.joints.numpy(), r.joints[:, :24].detach().numpy(), atol=1e-7)
    np.testing.assert_allclose(out.vertices.numpy(), r.vertices.detach().numpy(), atol=1e-7)


# ------------------------------------------------------------------------------ files


def test_model_path_resolution(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv(SMPL_MODEL_ENV, raising=False)
    assert resolve_model_path() == DEFAULT_MODEL_PATH
    p = tmp_path / "mine.npz"
    np.savez(p, **random_smpl_like_arrays(n_v=100))
    monkeypatch.setenv(SMPL_MODEL_ENV, str(p))
    assert resolve_model_path() == p
    assert load_body_model().num_vertices == 100
    assert resolve_model_path(DEFAULT_MODEL_PATH) == DEFAULT_MODEL_PATH  # explicit path wins
    monkeypatch.setenv(SMPL_MODEL_ENV, str(tmp_path / "nope.npz"))
    with pytest.raises(ModelError, match=SMPL_MODEL_ENV):
        load_body_model()
    bad = tmp_path / "bad.npz"
    arrays = random_smpl_like_arrays(n_v=100)
    del arrays["weights"]
    np.savez(bad, **arrays)
    with pytest.raises(ModelError, match="weights"):
        load_body_model(bad)
    arrays = random_smpl_like_arrays(n_v=100)
    arrays["kintree_table"] = arrays["kintree_table"][:, ::-1].copy()
    with pytest.raises(ModelError):
        BodyModel(arrays, "shuffled")


def _old_style_csc(a: np.ndarray) -> scipy.sparse.csc_matrix:
    """A csc_matrix whose pickled state carries 'format' as old scipy versions wrote it."""
    m = scipy.sparse.csc_matrix(a)
    m.__dict__["format"] = "csc"
    return m


def _fake_chumpy_pickle(arrays: dict[str, np.ndarray], path: Path, derived: bool = False) -> None:
    """Write a pickle laid out like the official SMPL v1.x files: a dict whose v_template,
    shapedirs, posedirs, J (and weights) are chumpy.ch.Ch objects (state = __dict__ with 'x'),
    J_regressor a scipy.sparse.csc_matrix, kintree_table uint32 with 4294967295 as root parent,
    module names as old numpy / scipy versions wrote them."""
    ch_mod = types.ModuleType("chumpy.ch")
    pkg = types.ModuleType("chumpy")

    class Ch:
        def __init__(self, x: np.ndarray) -> None:
            self.__dict__.update(
                {
                    "x": np.asarray(x),
                    "_dirty_vars": set(),
                    "_itr": None,
                    "_depends_on_deps": {},
                    "_make_dense": False,
                    "_make_sparse": False,
                }
            )

        def __getstate__(self) -> dict[str, Any]:
            return dict(self.__dict__)

    class add:  # a derived expression: state has terms a, b but no 'x'
        def __init__(self, a: Ch, b: Ch) -> None:
            self.a, self.b = a, b

    Ch.__module__ = "chumpy.ch"
    Ch.__qualname__ = "Ch"
    add.__module__ = "chumpy.ch_ops"
    add.__qualname__ = "add"
    ch_mod.Ch = Ch  # type: ignore[attr-defined]
    ops = types.ModuleType("chumpy.ch_ops")
    ops.add = add  # type: ignore[attr-defined]
    sys.modules.update({"chumpy": pkg, "chumpy.ch": ch_mod, "chumpy.ch_ops": ops})
    try:
        d: dict[str, Any] = {
            "v_template": Ch(arrays["v_template"]),
            "shapedirs": Ch(arrays["shapedirs"]),
            "posedirs": arrays["posedirs"],  # a plain array in the v1.0 files
            "weights": Ch(arrays["weights"]),
            "J": Ch(arrays["J_regressor"] @ arrays["v_template"]),
            "J_regressor": _old_style_csc(arrays["J_regressor"]),
            "J_regressor_prior": scipy.sparse.csc_matrix(arrays["J_regressor"]),
            "kintree_table": np.asarray(arrays["kintree_table"]).astype(np.uint32),
            "f": np.asarray(arrays["f"]).astype(np.uint32),
            "bs_type": "lrotmin",
            "bs_style": "lbs",
        }
        if derived:
            d["shapedirs"] = add(Ch(arrays["shapedirs"]), Ch(arrays["shapedirs"]))
        raw = pickle.dumps(d, protocol=2)
    finally:
        for k in ("chumpy", "chumpy.ch", "chumpy.ch_ops"):
            del sys.modules[k]
    raw = raw.replace(b"numpy._core", b"numpy.core").replace(
        b"scipy.sparse._csc", b"scipy.sparse.csc"
    )
    assert b"chumpy.ch" in raw and b"scipy.sparse.csc" in raw and b"numpy.core" in raw
    path.write_bytes(raw)


def test_official_pickle_layout_loads_without_chumpy(tmp_path: Path) -> None:
    arrays = random_smpl_like_arrays(n_v=200, seed=5)
    arrays["kintree_table"] = arrays["kintree_table"].astype(np.uint32)
    p = tmp_path / "SMPL_FAKE.pkl"
    _fake_chumpy_pickle(arrays, p)
    assert "chumpy" not in sys.modules
    got = load_smpl_pickle(p)
    for k in ("v_template", "shapedirs", "posedirs", "weights", "J_regressor", "f"):
        np.testing.assert_array_equal(got[k], arrays[k], err_msg=k)
    assert got["kintree_table"][0, 0] == -1
    assert "chumpy" not in sys.modules
    # same bodies as the arrays it was made from
    a = BodyModel(arrays, "arrays", dtype=torch.float64)
    b = BodyModel.from_file(p, dtype=torch.float64)
    pose = torch.randn(3, 23, 3, dtype=torch.float64) * 0.4
    np.testing.assert_allclose(a(pose).vertices.numpy(), b(pose).vertices.numpy(), atol=0)  # type: ignore[union-attr]
    # a derived chumpy expression gives a clear error
    _fake_chumpy_pickle(arrays, tmp_path / "derived.pkl", derived=True)
    with pytest.raises(ModelError, match="shapedirs"):
        load_smpl_arrays(tmp_path / "derived.pkl")
    (tmp_path / "junk.pkl").write_bytes(b"not a pickle")
    with pytest.raises(ModelError, match="junk"):
        load_smpl_arrays(tmp_path / "junk.pkl")


def test_import_smpl_command(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from glamr_ros.tools.cli import main

    arrays = random_smpl_like_arrays(n_v=150, seed=6)
    p = tmp_path / "SMPL_FAKE.pkl"
    _fake_chumpy_pickle(arrays, p)
    dst = tmp_path / "smpl.npz"
    assert main(["import-smpl", str(p), str(dst)]) == 0
    assert "GLAMR_SMPL_MODEL" in capsys.readouterr().out
    with np.load(dst, allow_pickle=False) as z:  # pickle-free
        np.testing.assert_array_equal(z["J_regressor"], arrays["J_regressor"].astype(np.float32))
    m = load_body_model(dst)
    assert m.num_vertices == 150 and m.pose_dependent
    assert main(["import-smpl", str(tmp_path / "missing.pkl"), str(dst)]) == 1
