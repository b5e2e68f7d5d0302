"""glamr export: each format read back by an independent reader, on a small synthetic run.

The run folder is written as `glamr run` writes its outputs bag (glamr_core.synth.bags
.write_result_bag: /humans/global_poses + /glamr/camera_pose): two people, one with infilled
frames and a shape that changes per frame, one who appears late, leaves the frame for two frames
and has a constant shape. Joints are the body model's forward kinematics of the parameters, as
stage IV publishes them.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from glamr_core import geometry
from glamr_core.body_model import load_body_model
from glamr_core.bvh import bvh_forward_kinematics, read_bvh
from glamr_core.errors import InputDataError
from glamr_core.export import FORMATS, export_run, load_run
from glamr_core.export.axes import (
    Y_UP_FROM_Z_UP,
    from_y_up,
    matrix_to_euler_zxy,
    to_y_up,
)
from glamr_core.export.csv_table import COLUMNS
from glamr_core.export.npz import AMASS_KEYS
from glamr_core.synth.bags import write_result_bag
from glamr_core.types import SMPL_JOINT_NAMES, SMPL_PARENTS, FrameWorldPoses, HumanPose

N, FPS, T0 = 40, 30.0, 1_700_000_000_000_000_000
VEL_A = np.array([1.0, 0.5, 0.0])  # m/s
# upright, facing +x: SMPL's body z (forward) -> world x, body y (up) -> world z
STAND_UP = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
B_FRAMES = [i for i in range(5, 31) if i not in (12, 13)]


def _person(rng: np.random.Generator, model: Any, i: int, pid: str) -> HumanPose:
    yaw = 0.3 + 0.02 * i if pid == "a" else -1.0
    r = geometry.rotation_z(np.array(yaw)) @ STAND_UP
    root = np.array([0.0, 0.0, 0.9]) + (VEL_A * i / FPS if pid == "a" else np.array([2.0, -1, 0]))
    pose = rng.normal(0.0, 0.3, (23, 3))
    betas = (np.full(10, 0.5) + (rng.normal(0, 0.5, 10) if pid == "a" else 0.0)).astype(np.float32)
    ro = geometry.matrix_to_axis_angle(r)
    # published precision: parameters as float32, joints the FK of those
    pose, ro, root = (x.astype(np.float32).astype(np.float64) for x in (pose, ro, root))
    joints = model.joints(pose, ro, root, betas.astype(np.float64))
    return HumanPose(
        pid,
        not (pid == "a" and 10 <= i < 15),
        0.9,
        pose,
        ro,
        root,
        betas.astype(np.float64),
        np.asarray(joints),
    )


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    rng = np.random.default_rng(5)
    model = load_body_model(None)
    frames = []
    for i in range(N):
        humans = [_person(rng, model, i, "a")]
        if i in B_FRAMES:
            humans.append(_person(rng, model, i, "b"))
        cam = np.eye(4)
        cam[:3, :3] = geometry.rotation_z(np.array(0.01 * i)) @ geometry.axis_angle_to_matrix(
            np.array([-np.pi / 2, 0.0, 0.0])
        )
        cam[:3, 3] = [-3.0, 0.1 * i, 1.5]
        frames.append(FrameWorldPoses(T0 + round(i * 1e9 / FPS), i, True, cam, humans))
    out = tmp_path_factory.mktemp("run")
    write_result_bag(frames, out / "outputs")
    (out / "summary.json").write_text(json.dumps({"frames_out": N}))
    return out


def test_load_run_tracks_span_first_to_last_appearance(run_dir: Path) -> None:
    run = load_run(run_dir)
    assert list(run.people) == ["a", "b"]
    assert run.frame_time_s == pytest.approx(1 / FPS, abs=1e-9)
    a, b = run.people["a"], run.people["b"]
    assert a.num_frames == N and a.present.all()
    assert list(np.flatnonzero(~a.observed)) == [10, 11, 12, 13, 14]
    assert b.num_frames == 26 and list(b.frame_index[~b.present]) == [12, 13]
    np.testing.assert_array_equal(b.body_pose[7], b.body_pose[6])  # held through the gap
    assert not b.observed[~b.present].any()


def test_euler_zxy_inverts_the_bvh_readers_rotation() -> None:
    from glamr_core.bvh import euler_to_matrix

    rng = np.random.default_rng(0)
    r = geometry.axis_angle_to_matrix(rng.normal(0, 1.5, (500, 3)))
    r[0] = euler_to_matrix(np.array([0.3, np.pi / 2, 0.4]), "ZXY")  # gimbal lock
    r[1] = euler_to_matrix(np.array([0.3, -np.pi / 2, -0.4]), "ZXY")
    back = euler_to_matrix(matrix_to_euler_zxy(r), "ZXY")
    np.testing.assert_allclose(back, r, atol=1e-9)
    p = rng.normal(size=(7, 3))
    np.testing.assert_allclose(from_y_up(to_y_up(p)), p)
    assert np.linalg.det(Y_UP_FROM_Z_UP) == pytest.approx(1.0)  # a rotation, not a mirror
    np.testing.assert_allclose(to_y_up(np.array([0.0, 0.0, 1.0])), [0.0, 1.0, 0.0])  # up is up


def _bvh_world_joints(path: Path) -> tuple[Any, np.ndarray]:
    bvh = read_bvh(path)
    _, pos = bvh_forward_kinematics(bvh)
    idx = [bvh.skeleton.index(n) for n in SMPL_JOINT_NAMES]
    return bvh, from_y_up(pos[:, idx])


def test_bvh_round_trips_through_the_projects_reader_to_the_published_joints(
    run_dir: Path, tmp_path: Path
) -> None:
    res = export_run(run_dir, "bvh", out=tmp_path)
    assert [f.name for f in res.files] == ["person_a.bvh", "person_b.bvh"]
    run = load_run(run_dir)
    text = res.files[0].read_text()
    assert text.startswith("HIERARCHY\nROOT pelvis\n")
    assert text.count("End Site") == 5  # head, two hands, two feet
    for pid, f in zip(res.people, res.files, strict=True):
        bvh, joints = _bvh_world_joints(f)
        tr = run.people[pid]
        sk = bvh.skeleton
        assert set(sk.names) == set(SMPL_JOINT_NAMES) and sk.names[0] == "pelvis"
        for n, p in zip(sk.names[1:], sk.parents[1:], strict=True):
            assert sk.names[p] == SMPL_JOINT_NAMES[SMPL_PARENTS[SMPL_JOINT_NAMES.index(n)]]
        assert sk.rotation_orders == ("ZXY",) * 24
        assert bvh.num_frames == tr.num_frames
        assert bvh.frame_time == pytest.approx(1 / FPS, abs=1e-8)
        err = np.linalg.norm(joints - tr.joints, axis=-1)
        assert err.max() < 1e-3, (pid, err.max())
        # y up: the root's Y position channel is the world height
        np.testing.assert_allclose(bvh.channels[:, 1], tr.root_position[:, 2], atol=1e-6)


def test_bvh_fixed_skeleton_has_rotation_channels_on_the_mean_shapes_bones(
    run_dir: Path, tmp_path: Path
) -> None:
    res = export_run(run_dir, "bvh", people=["a"], out=tmp_path / "a.bvh", fixed_skeleton=True)
    bvh, joints = _bvh_world_joints(res.files[0])
    assert bvh.skeleton.num_channels == 6 + 23 * 3
    tr = load_run(run_dir).people["a"]
    model = load_body_model(None)
    ref = model.joints(tr.body_pose, tr.root_orient, tr.root_position, tr.mean_betas())
    assert np.linalg.norm(joints - ref, axis=-1).max() < 1e-3
    rest = np.asarray(model.rest_joints(tr.mean_betas()))
    np.testing.assert_allclose(bvh.skeleton.offsets[1], rest[1] - rest[0], atol=1e-6)


def test_npz_has_amass_keys_and_rebuilds_the_joints(run_dir: Path, tmp_path: Path) -> None:
    res = export_run(run_dir, "npz", out=tmp_path)
    run = load_run(run_dir)
    model = load_body_model(None)
    for pid, f in zip(res.people, res.files, strict=True):
        tr = run.people[pid]
        t = tr.num_frames
        with np.load(f, allow_pickle=False) as z:
            d = {k: z[k] for k in z.files}
        assert set(AMASS_KEYS) <= set(d)
        shapes = {
            k: d[k].shape
            for k in (
                "trans",
                "root_orient",
                "pose_body",
                "pose_hand",
                "poses",
                "betas",
                "observed",
                "stamps_ns",
                "joints",
            )
        }
        assert shapes == {
            "trans": (t, 3),
            "root_orient": (t, 3),
            "pose_body": (t, 63),
            "pose_hand": (t, 6),
            "poses": (t, 72),
            "betas": (10,),
            "observed": (t,),
            "stamps_ns": (t,),
            "joints": (t, 24, 3),
        }
        assert float(d["mocap_framerate"]) == pytest.approx(FPS)
        assert str(d["gender"]) == "neutral" and str(d["track_id"]) == pid
        np.testing.assert_array_equal(d["observed"], tr.observed)
        np.testing.assert_array_equal(d["stamps_ns"], tr.stamps_ns)
        # SMPL transl convention: pelvis = J_0(betas) + trans
        j0 = np.asarray(model.rest_joints(d["betas"]))[0]
        np.testing.assert_allclose(d["trans"] + j0, tr.root_position, atol=1e-9)
        # an SMPL forward pass of the file's parameters gives the published joints
        joints = model.joints(
            d["poses"][:, 3:].reshape(t, 23, 3), d["root_orient"], d["trans"] + j0, d["betas"]
        )
        err = np.linalg.norm(np.asarray(joints) - tr.joints, axis=-1)
        if pid == "b":  # constant shape: exact; "a" changes shape per frame (mean betas here)
            assert err.max() < 1e-3


def _decode(gltf: Any, blob: bytes, index: int) -> np.ndarray:
    acc = gltf.accessors[index]
    view = gltf.bufferViews[acc.bufferView]
    dtype = {5126: np.float32, 5125: np.uint32, 5123: np.uint16, 5121: np.uint8}[acc.componentType]
    width = {"SCALAR": 1, "VEC3": 3, "VEC4": 4, "MAT4": 16}[acc.type]
    start = (view.byteOffset or 0) + (acc.byteOffset or 0)
    a = np.frombuffer(blob, dtype=dtype, count=acc.count * width, offset=start)
    return a.reshape(acc.count, width) if width > 1 else a


def test_gltf_loads_with_pygltflib_and_its_animation_replays_the_joints(
    run_dir: Path, tmp_path: Path
) -> None:
    from pygltflib import GLTF2

    res = export_run(run_dir, "gltf", out=tmp_path)
    assert res.files == [tmp_path / "people.glb"]
    gltf = GLTF2().load(str(res.files[0]))
    blob = gltf.binary_blob()
    run = load_run(run_dir)
    assert len(gltf.animations) == 1 and len(gltf.skins) == 2
    names = [n.name for n in gltf.nodes]
    anim = gltf.animations[0]
    by_target: dict[tuple[int, str], tuple[np.ndarray, np.ndarray]] = {}
    for ch in anim.channels:
        s = anim.samplers[ch.sampler]
        by_target[(ch.target.node, ch.target.path)] = (
            _decode(gltf, blob, s.input),
            _decode(gltf, blob, s.output),
        )
    for pid in ("a", "b"):
        tr = run.people[pid]
        skin = gltf.skins[[s.name for s in gltf.skins].index(f"{pid}_skin")]
        nodes = skin.joints
        assert [names[n] for n in nodes] == [f"{pid}_{j}" for j in SMPL_JOINT_NAMES]
        times, _ = by_target[(nodes[5], "rotation")]
        assert len(times) == tr.num_frames  # the animation's frame count
        np.testing.assert_allclose(times, (tr.stamps_ns - run.stamps_ns[0]) / 1e9, atol=1e-5)
        parent = {c: i for i, n in enumerate(gltf.nodes) for c in (n.children or [])}
        # forward kinematics of the node hierarchy, key by key
        glob_r = np.zeros((tr.num_frames, 24, 3, 3))
        glob_p = np.zeros((tr.num_frames, 24, 3))
        for j, node in enumerate(nodes):
            q = by_target[(node, "rotation")][1].astype(np.float64)
            r = geometry.quaternion_to_matrix(q)
            t = by_target[(node, "translation")][1].astype(np.float64)
            if j == 0:
                assert names[parent[node]] == f"person_{pid}"
                glob_r[:, 0], glob_p[:, 0] = r, t
            else:
                pj = nodes.index(parent[node])
                glob_r[:, j] = glob_r[:, pj] @ r
                glob_p[:, j] = glob_p[:, pj] + np.einsum("tab,tb->ta", glob_r[:, pj], t)
        err = np.linalg.norm(from_y_up(glob_p) - tr.joints, axis=-1)
        assert err.max() < 1e-3, (pid, err.max())
        # skinning data: inverse bind matrices undo the rest pose, 4 weights summing to 1
        ibm = _decode(gltf, blob, skin.inverseBindMatrices).reshape(24, 4, 4).transpose(0, 2, 1)
        prim = gltf.meshes[gltf.nodes[names.index(f"{pid}_body")].mesh].primitives[0]
        w = _decode(gltf, blob, prim.attributes.WEIGHTS_0)
        np.testing.assert_allclose(w.sum(axis=1), 1.0, atol=1e-6)
        assert _decode(gltf, blob, prim.attributes.JOINTS_0).max() < 24
        assert np.allclose(ibm[:, 3], [0, 0, 0, 1]) and np.allclose(ibm[:, :3, :3], np.eye(3))
        # visibility: scale 1 while in the frame, 0 before / after / in the gap
        t_scale, scale = by_target[(nodes[0], "scale")]
        assert len(t_scale) == N
        shown = np.zeros(N, bool)
        shown[tr.frame_index[tr.present]] = True
        np.testing.assert_array_equal(scale[:, 0] == 1.0, shown)
    cam = names.index("camera")
    _, centres = by_target[(cam, "translation")]
    np.testing.assert_allclose(
        from_y_up(centres.astype(np.float64)), run.T_world_cam[:, :3, 3], atol=1e-5
    )


def test_csv_has_one_row_per_person_frame(run_dir: Path, tmp_path: Path) -> None:
    res = export_run(run_dir, "csv", out=tmp_path / "t.csv")
    run = load_run(run_dir)
    with res.files[0].open() as f:
        rows = list(csv.DictReader(f))
    assert tuple(rows[0]) == COLUMNS
    assert len(rows) == res.rows == sum(tr.num_frames for tr in run.people.values()) == N + 26
    a = [r for r in rows if r["id"] == "a"]
    assert [int(r["frame_index"]) for r in a] == list(range(N))
    assert [int(r["observed"]) for r in a[8:16]] == [1, 1, 0, 0, 0, 0, 0, 1]
    np.testing.assert_allclose([float(a[20][k]) for k in ("vx", "vy", "vz")], VEL_A, atol=1e-3)
    assert float(a[20]["speed"]) == pytest.approx(float(np.linalg.norm(VEL_A)), abs=1e-3)
    assert float(a[0]["heading_deg"]) == pytest.approx(np.rad2deg(0.3), abs=0.01)
    b = [r for r in rows if r["id"] == "b"]
    assert [r["present"] for r in b[6:9]] == ["1", "0", "0"]
    assert float(a[0]["stamp_s"]) == pytest.approx(T0 / 1e9)
    assert float(a[0]["z"]) == pytest.approx(0.9, abs=1e-5)


def test_errors_say_what_is_wrong(run_dir: Path, tmp_path: Path) -> None:
    with pytest.raises(InputDataError, match="does not exist"):
        export_run(tmp_path / "nope", "csv")
    with pytest.raises(InputDataError, match="not a glamr run folder"):
        export_run(tmp_path, "csv")
    with pytest.raises(InputDataError, match="no person 'zz'; the run has a, b"):
        export_run(run_dir, "bvh", people=["zz"], out=tmp_path)
    with pytest.raises(InputDataError, match="one file per person"):
        export_run(run_dir, "npz", out=tmp_path / "x.npz")
    with pytest.raises(InputDataError, match="unknown export format"):
        export_run(run_dir, "fbx")
    empty = tmp_path / "empty"
    empty.mkdir()
    write_result_bag([FrameWorldPoses(T0, 0, True, np.eye(4), [])], empty / "outputs")
    with pytest.raises(InputDataError, match="nobody in the run"):
        export_run(empty, "csv")
    from glamr_core import bagio

    other = tmp_path / "other"
    with bagio.BagWriter(other) as bag:
        bag.add_topic("/chatter", "std_msgs/msg/String")
        bag.write_msg("/chatter", T0, bagio.typestore().types["std_msgs/msg/String"](data="hi"))
    with pytest.raises(InputDataError, match="has no /humans/global_poses"):
        export_run(other, "csv")


def test_cli_export_default_folder_and_error_exit(
    run_dir: Path, capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    from glamr_ros.tools.cli import main

    assert set(FORMATS) == {"bvh", "npz", "gltf", "csv"}
    assert main(["export", str(run_dir), "--format", "csv"]) == 0
    assert (run_dir / "export" / "people.csv").exists()
    assert "2 people, 66 person-frames" in capsys.readouterr().out
    assert main(["export", str(tmp_path), "--format", "bvh"]) == 1
    assert "not a glamr run folder" in capsys.readouterr().err
