"""Retargeting BVH skeletons to SMPL-24 and the cached corpus.

A synthetic CMU-layout BVH (the 31-joint cgspeed skeleton, 120 fps) is written here; the
Bandai Namco checks read a few real files out of the shared archive (skipped without it).
"""

from __future__ import annotations

import tarfile
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from glamr_core import corpus as C
from glamr_core import geometry as geo
from glamr_core.bvh import Bvh, parse_bvh, read_bvh
from glamr_core.corpus.retargeting import _leg_length
from glamr_core.errors import InputDataError
from glamr_core.paths import data_dir
from glamr_core.types import SMPL_JOINT_NAMES, SMPL_PARENTS

# A plain adult SMPL-topology rest skeleton (y up, x left, z forward, metres) for tests that
# must not depend on the body model.
TEST_REST = np.array(
    [
        [0.0, 0.93, 0.0], [0.07, 0.84, 0.0], [-0.07, 0.84, 0.0], [0.0, 1.03, -0.01],
        [0.08, 0.46, 0.0], [-0.08, 0.46, 0.0], [0.0, 1.17, 0.0], [0.08, 0.07, -0.02],
        [-0.08, 0.07, -0.02], [0.0, 1.22, 0.0], [0.09, 0.02, 0.11], [-0.09, 0.02, 0.11],
        [0.0, 1.44, -0.01], [0.07, 1.36, -0.01], [-0.07, 1.36, -0.01], [0.0, 1.52, 0.02],
        [0.17, 1.38, -0.01], [-0.17, 1.38, -0.01], [0.43, 1.38, -0.02], [-0.43, 1.38, -0.02],
        [0.68, 1.38, -0.02], [-0.68, 1.38, -0.02], [0.76, 1.38, -0.02], [-0.76, 1.38, -0.02],
    ]
)  # fmt: skip

# name, parent, offset (CMU units), End Site offset or None
CMU_JOINTS: list[tuple[str, str | None, tuple[float, float, float], tuple[float, ...] | None]] = [
    ("Hips", None, (0, 0, 0), None),
    ("LHipJoint", "Hips", (0, 0, 0), None),
    ("LeftUpLeg", "LHipJoint", (1.6559, -1.73949, 0.84976), None),
    ("LeftLeg", "LeftUpLeg", (2.36836, -6.50702, 0), None),
    ("LeftFoot", "LeftLeg", (2.53268, -6.95849, 0), None),
    ("LeftToeBase", "LeftFoot", (0.15935, -0.43781, 1.94506), (0, 0, 1.00661)),
    ("RHipJoint", "Hips", (0, 0, 0), None),
    ("RightUpLeg", "RHipJoint", (-1.68297, -1.73949, 0.84976), None),
    ("RightLeg", "RightUpLeg", (-2.44709, -6.72334, 0), None),
    ("RightFoot", "RightLeg", (-2.43843, -6.69953, 0), None),
    ("RightToeBase", "RightFoot", (-0.20854, -0.57295, 2.02172), (0, 0, 1.05594)),
    ("LowerBack", "Hips", (0, 0, 0), None),
    ("Spine", "LowerBack", (-0.0156, 2.23971, -0.03712), None),
    ("Spine1", "Spine", (0.0549, 2.19225, -0.19086), None),
    ("Neck", "Spine1", (0, 0, 0), None),
    ("Neck1", "Neck", (-0.12403, 1.43168, 0.27585), None),
    ("Head", "Neck1", (0.17855, 1.46173, -0.32578), (0.07217, 1.5159, -0.14537)),
    ("LeftShoulder", "Spine1", (0, 0, 0), None),
    ("LeftArm", "LeftShoulder", (3.2765, 0.85634, 0.05396), None),
    ("LeftForeArm", "LeftArm", (4.96755, 0, 0), None),
    ("LeftHand", "LeftForeArm", (3.35751, 0, 0), None),
    ("LeftFingerBase", "LeftHand", (0, 0, 0), None),
    ("LeftHandIndex1", "LeftFingerBase", (0.79697, 0, 0), (0.64254, 0, 0)),
    ("LThumb", "LeftHand", (0, 0, 0), (0.65235, 0, 0.65235)),
    ("RightShoulder", "Spine1", (0, 0, 0), None),
    ("RightArm", "RightShoulder", (-3.24434, 1.02034, 0.34688), None),
    ("RightForeArm", "RightArm", (-5.21859, 0, 0), None),
    ("RightHand", "RightForeArm", (-3.36504, 0, 0), None),
    ("RightFingerBase", "RightHand", (0, 0, 0), None),
    ("RightHandIndex1", "RightFingerBase", (-0.62044, 0, 0), (-0.50022, 0, 0)),
    ("RThumb", "RightHand", (0, 0, 0), (-0.50786, 0, 0.50786)),
]
# Joints without degrees of freedom in CMU's ASF skeleton: their BVH channels stay zero.
CMU_FIXED = {"LHipJoint", "RHipJoint", "LeftFingerBase", "RightFingerBase", "LThumb", "RThumb"}


def cmu_bvh_text(num_frames: int = 121, seed: int = 0) -> str:
    """A CMU-layout BVH at 120 fps: smooth random rotations, the root walking along +z."""
    lines = ["HIERARCHY"]

    def emit(index: int, depth: int) -> None:
        name, parent, offset, end = CMU_JOINTS[index]
        pad = "  " * depth
        lines.append(f"{pad}{'ROOT' if parent is None else 'JOINT'} {name}")
        lines.append(pad + "{")
        lines.append(f"{pad}  OFFSET {offset[0]} {offset[1]} {offset[2]}")
        if parent is None:
            lines.append(
                f"{pad}  CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation"
            )
        else:
            lines.append(f"{pad}  CHANNELS 3 Zrotation Yrotation Xrotation")
        for k, (_n, p, _o, _e) in enumerate(CMU_JOINTS):
            if p == name:
                emit(k, depth + 1)
        if end is not None:
            lines.extend(
                [
                    f"{pad}  End Site",
                    pad + "  {",
                    f"{pad}    OFFSET {end[0]} {end[1]} {end[2]}",
                    pad + "  }",
                ]
            )
        lines.append(pad + "}")

    emit(0, 0)
    rng = np.random.default_rng(seed)
    t = np.arange(num_frames) / 120.0
    cols = []
    root = np.stack([0.3 * np.sin(t), 17.0 + 0.2 * np.sin(6 * t), 25.0 * t], axis=1)
    cols.append(root)
    # Depth-first order of the written hierarchy.
    order: list[str] = []

    def walk(name: str) -> None:
        order.append(name)
        for n, p, _o, _e in CMU_JOINTS:
            if p == name:
                walk(n)

    walk("Hips")
    for name in order:
        if name in CMU_FIXED:
            cols.append(np.zeros((num_frames, 3)))
            continue
        amp = rng.uniform(5, 35, 3)
        freq = rng.uniform(0.5, 2.0, 3)
        phase = rng.uniform(0, 2 * np.pi, 3)
        cols.append(amp * np.sin(2 * np.pi * freq * t[:, None] + phase) * (t[:, None] > 0))
    data = np.concatenate(cols, axis=1)
    lines += ["MOTION", f"Frames: {num_frames}", "Frame Time: 0.00833333333333"]
    lines += [" ".join(f"{v:.6f}" for v in row) for row in data]
    return "\n".join(lines) + "\n"


@pytest.fixture(scope="module")
def cmu() -> Bvh:
    bvh = parse_bvh(cmu_bvh_text())
    assert bvh.skeleton.num_joints == 31
    return bvh


def _mapped(motion: C.RetargetedMotion) -> np.ndarray:
    return np.all(np.isfinite(motion.source_joints), axis=(0, 2))


def test_cmu_fk_reproduces_bvh_joints(cmu: Bvh) -> None:
    """FK of the retargeted SMPL with the BVH's own bone vectors gives back the BVH joints."""
    first = C.retarget(cmu, C.CMU_MAPPING, TEST_REST, scale_to_body=False)
    err, _joints = C.retargeting_error(
        first, first.source_rest_joints, root_position=first.source_joints[:, 0]
    )
    mapped = _mapped(first)
    assert mapped.sum() == 22  # all but the two SMPL hand joints
    assert np.nanmax(err[:, mapped]) < 1e-6
    # And bone directions after FK with the test skeleton agree with the BVH's, except the
    # pelvis -> hip bones (fitted jointly with the spine, so a compromise).
    bone = C.bone_direction_error(first, TEST_REST)
    hips = [SMPL_JOINT_NAMES.index("left_hip"), SMPL_JOINT_NAMES.index("right_hip")]
    others = [j for j in range(1, 24) if j not in hips]
    assert np.nanmax(bone[:, others]) < 1e-6
    assert np.nanmax(bone[:, hips]) < np.deg2rad(20)


def test_cmu_units_axes_and_rate(cmu: Bvh) -> None:
    m = C.retarget(cmu, C.CMU_MAPPING, TEST_REST, scale_to_body=False)
    assert m.fps == 30.0
    assert m.num_frames == 31  # 121 frames at 120 fps = 1 s -> 31 frames at 30 fps
    assert m.body_pose.shape == (31, 23, 3) and m.root_orient.shape == (31, 3)
    # Frame 0 is the T-pose: upright (SMPL y -> world z), facing the file's +z = world +x.
    r0 = geo.axis_angle_to_matrix(m.root_orient[0])
    assert r0[2, 1] > 0.99
    assert abs(float(geo.heading(r0))) < 0.05
    # The root walks along the file's +z (25 units/s) = world +x in metres, at hip height.
    speed = (m.root_position[-1, 0] - m.root_position[0, 0]) / 1.0
    assert speed == pytest.approx(25.0 * C.CMU_MAPPING.metres_per_unit, rel=0.02)
    assert 0.7 < m.source_joints[0, 0, 2] < 1.2
    # Resampling picks every 4th frame exactly (slerp weights 0 at 30 fps multiples).
    full = C.retarget(cmu, C.CMU_MAPPING, TEST_REST, fps=120.0, scale_to_body=False)
    assert full.num_frames == 121
    np.testing.assert_allclose(
        geo.axis_angle_to_matrix(full.body_pose[::4]),
        geo.axis_angle_to_matrix(m.body_pose),
        atol=1e-9,
    )
    np.testing.assert_allclose(full.root_position[::4], m.root_position, atol=1e-9)


def test_cmu_resampling_interpolates_between_frames(cmu: Bvh) -> None:
    m = C.retarget(cmu, C.CMU_MAPPING, TEST_REST, fps=60.0, scale_to_body=False)
    full = C.retarget(cmu, C.CMU_MAPPING, TEST_REST, fps=120.0, scale_to_body=False)
    assert m.num_frames == 61
    # A 60 fps frame lies on the 120 fps sample (even frames) exactly.
    np.testing.assert_allclose(m.root_position, full.root_position[::2], atol=1e-9)
    # And 25 fps (not a divisor): between its two neighbours.
    m25 = C.retarget(cmu, C.CMU_MAPPING, TEST_REST, fps=25.0, scale_to_body=False)
    assert m25.num_frames == 26
    x = full.root_position[:, 0]
    k = 7  # t = 0.28 s = 33.6 source frames
    lo, hi = sorted((x[33], x[34]))
    assert lo - 1e-12 <= m25.root_position[k, 0] <= hi + 1e-12


def test_scale_to_body(cmu: Bvh) -> None:
    raw = C.retarget(cmu, C.CMU_MAPPING, TEST_REST, scale_to_body=False)
    scaled = C.retarget(cmu, C.CMU_MAPPING, TEST_REST, scale_to_body=True)
    assert raw.scale == 1.0
    leg = _leg_length(raw.source_rest_joints)
    assert scaled.scale == pytest.approx(_leg_length(TEST_REST) / leg)
    np.testing.assert_allclose(scaled.source_joints, raw.source_joints * scaled.scale)
    np.testing.assert_allclose(scaled.body_pose, raw.body_pose)


def test_mapping_mismatch_is_a_clear_error(cmu: Bvh) -> None:
    with pytest.raises(InputDataError, match="mapping 'bandai-namco' does not fit"):
        C.retarget(cmu, C.BANDAI_MAPPING, TEST_REST)
    with pytest.raises(InputDataError, match="rest_joints"):
        C.retarget(cmu, C.CMU_MAPPING, TEST_REST[:5])


def test_split_and_tags() -> None:
    tags = C.clip_tags("dataset-2_walk-turn-left_normal_012.bvh")
    assert tags == {
        "dataset": "dataset-2", "content": "walk-turn-left", "style": "normal", "take": "012",
        "category": "locomotion",
    }  # fmt: skip
    assert C.clip_tags("dataset-1_bow_not-confident_001")["category"] == "gesture"
    assert C.clip_tags("whatever")["category"] == "unknown"
    # Deterministic, by name only, roughly 80/10/10.
    names = [f"dataset-2_walk_normal_{i:03d}" for i in range(2000)]
    splits = [C.split_of(n) for n in names]
    assert splits == [C.split_of(n + ".bvh") for n in names]
    frac = {s: splits.count(s) / len(splits) for s in C.SPLITS}
    assert 0.77 < frac["train"] < 0.83 and 0.08 < frac["val"] < 0.12 and 0.08 < frac["test"] < 0.12
    with pytest.raises(InputDataError, match="unknown split"):
        C.load_split("training")


# --------------------------------------------------------------------------------------------
# real Bandai Namco files

ARCHIVE = data_dir() / C.ARCHIVE_RELATIVE
BANDAI_FILES = (
    "dataset-1_walk_normal_001.bvh",
    "dataset-1_dash_normal_001.bvh",
    "dataset-1_bow_normal_001.bvh",
    "dataset-1_walk-left_normal_001.bvh",
)


@pytest.fixture(scope="session")
def bandai_dir(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Path]:
    if not ARCHIVE.is_file():
        pytest.skip(f"shared Bandai archive not found at {ARCHIVE}")
    out = tmp_path_factory.mktemp("bandai")
    want = set(BANDAI_FILES)
    with tarfile.open(ARCHIVE, "r:xz") as tar:
        for member in tar:  # dataset-1 comes first in the archive: stop once all are found
            name = Path(member.name).name
            if name in want:
                tar.extract(member, out, filter="data")
                want.discard(name)
                if not want:
                    break
    assert not want, f"files missing from the archive: {want}"
    yield out


def _bandai(bandai_dir: Path, name: str) -> Bvh:
    return read_bvh(next(bandai_dir.rglob(name)))


def test_bandai_bone_lengths_and_feet(bandai_dir: Path) -> None:
    n = SMPL_JOINT_NAMES.index
    for name in BANDAI_FILES:
        m = C.retarget(_bandai(bandai_dir, name), C.BANDAI_MAPPING, TEST_REST, scale_to_body=False)
        src = m.source_joints

        for a, b, lo, hi in [
            ("left_hip", "left_knee", 0.33, 0.50), ("right_knee", "right_ankle", 0.33, 0.50),
            ("left_shoulder", "left_elbow", 0.20, 0.35), ("right_elbow", "right_wrist", 0.18, 0.32),
            ("left_hip", "right_hip", 0.08, 0.25),
        ]:  # fmt: skip
            bone = np.linalg.norm(src[:, n(a)] - src[:, n(b)], axis=-1)
            assert lo < bone.mean() < hi, (name, a, b, bone.mean())
            assert np.ptp(bone) < 1e-3  # rigid skeleton
        # Feet on the floor (z = 0 is the mocap floor): toes touch it, never far below.
        toes = np.minimum(src[:, n("left_foot"), 2], src[:, n("right_foot"), 2])
        assert -0.02 < toes.min() < 0.08, (name, toes.min())
        assert 0.05 < src[:, n("left_ankle"), 2].min() < 0.16
        assert 1.2 < np.max(src[:, n("head"), 2]) < 1.6  # the head joint (skull base)


def test_bandai_fk_matches_and_body_upright(bandai_dir: Path) -> None:
    bvh = _bandai(bandai_dir, "dataset-1_walk_normal_001.bvh")
    first = C.retarget(bvh, C.BANDAI_MAPPING, TEST_REST, scale_to_body=False)
    err, _ = C.retargeting_error(
        first, first.source_rest_joints, root_position=first.source_joints[:, 0]
    )
    assert np.nanmax(err[:, _mapped(first)]) < 1e-6  # metres: FK reproduces every mapped joint
    # Walking: upright, the root moves several metres, heading follows the walking direction.
    r = geo.axis_angle_to_matrix(first.root_orient)
    assert np.mean(r[:, 2, 1]) > 0.95
    step = first.root_position[-1, :2] - first.root_position[0, :2]
    assert np.linalg.norm(step) > 4.0
    forward = r[:, :, 2]  # SMPL z = the body's forward
    walk_dir = step / np.linalg.norm(step)
    assert np.mean(forward[:, :2] @ walk_dir) > 0.9
    # Left is left: SMPL's left hip is on the body's left (its x axis).
    left = first.source_joints[:, SMPL_JOINT_NAMES.index("left_hip")] - first.source_joints[:, 0]
    assert np.mean(np.sum(left * r[:, :, 0], axis=-1)) > 0.03


def test_bandai_spine3_interpolated(bandai_dir: Path) -> None:
    m = C.retarget(_bandai(bandai_dir, "dataset-1_bow_normal_001.bvh"), C.BANDAI_MAPPING, TEST_REST)
    n = SMPL_JOINT_NAMES.index
    s2, s3, nk = (m.source_joints[:, n(k)] for k in ("spine2", "spine3", "neck"))
    # On the chest -> neck segment, at the test skeleton's fraction (spine3 projected on the
    # spine2 -> neck segment).
    seg = TEST_REST[n("neck")] - TEST_REST[n("spine2")]
    want = np.dot(TEST_REST[n("spine3")] - TEST_REST[n("spine2")], seg) / np.dot(seg, seg)
    frac = np.linalg.norm(s3 - s2, axis=-1) / np.linalg.norm(nk - s2, axis=-1)
    np.testing.assert_allclose(frac, want, atol=1e-9)
    cross = np.linalg.norm(np.cross(s3 - s2, nk - s2), axis=-1)
    assert cross.max() < 1e-9
    assert SMPL_PARENTS[n("spine3")] == n("spine2")


def test_build_and_load_small_corpus(bandai_dir: Path, tmp_path: Path) -> None:
    """The whole make-corpus path on an archive of four real files: build, load, rebuild."""
    archive = tmp_path / "small.tar.gz"
    with tarfile.open(archive, "w:gz") as tar:
        for name in BANDAI_FILES:
            tar.add(next(bandai_dir.rglob(name)), arcname=f"data/{name}")
    cache = tmp_path / "cache"
    meta = C.build_corpus(cache, archive=archive, rest_joints=TEST_REST, progress=False)
    assert meta["rebuilt"] is True and meta["files"] == 4
    splits = {s: C.load_split(s, cache) for s in C.SPLITS}
    names = sorted(n for ds in splits.values() for n in ds.names)
    assert names == sorted(Path(n).stem for n in BANDAI_FILES)
    for s, ds in splits.items():
        assert all(C.split_of(n) == s for n in ds.names)
        assert ds.body_pose.dtype == np.float32 and ds.body_pose.shape == (ds.num_frames, 23, 3)
        for clip in ds:
            direct = C.retarget(
                read_bvh(next(bandai_dir.rglob(clip.name + ".bvh"))), C.BANDAI_MAPPING, TEST_REST
            )
            assert clip.num_frames == direct.num_frames and clip.fps == 30.0
            np.testing.assert_allclose(clip.root_position, direct.root_position, atol=1e-5)
            np.testing.assert_allclose(clip.body_pose, direct.body_pose, atol=1e-5)
            assert clip.tags == C.clip_tags(clip.name)
            joints = clip.joints()
            assert joints.shape == (clip.num_frames, 24, 3)
            np.testing.assert_allclose(clip.rest_joints, TEST_REST)
    loco = [i for ds in splits.values() for i in ds.indices(category="locomotion")]
    assert len(loco) == 3  # walk, dash, walk-left; bow is a gesture
    # Quick when run again; rebuilt when the body model changes.
    again = C.build_corpus(cache, archive=archive, rest_joints=TEST_REST, progress=False)
    assert again["rebuilt"] is False
    other = C.build_corpus(cache, archive=archive, rest_joints=TEST_REST * 1.1, progress=False)
    assert other["rebuilt"] is True
    with pytest.raises(InputDataError, match="make-corpus"):
        C.load_split("train", tmp_path / "empty")


def test_fk_matches_body_model() -> None:
    """The corpus's FK (MotionClip.joints) is the body model's forward kinematics."""
    from glamr_core.body_model import BodyModel

    model = BodyModel.default()
    rest = C.default_rest_joints()
    rng = np.random.default_rng(1)
    body_pose = rng.normal(0, 0.4, (7, 23, 3))
    root_orient = rng.normal(0, 1.0, (7, 3))
    root_position = rng.normal(0, 1.0, (7, 3))
    want = model.joints(body_pose, root_orient, root_position)
    clip = C.MotionClip(
        name="random",
        tags={},
        fps=30.0,
        body_pose=body_pose,
        root_orient=root_orient,
        root_position=root_position,
        rest_joints=rest,
    )
    got = clip.joints()
    np.testing.assert_allclose(got, want, atol=1e-5)


@pytest.mark.slow
def test_full_corpus_split() -> None:
    """The built corpus (glamr make-corpus): all files, every split has locomotion with root
    motion, and the splits are disjoint."""
    if not ARCHIVE.is_file():
        pytest.skip(f"shared Bandai archive not found at {ARCHIVE}")
    meta = C.build_corpus(progress=False)
    assert meta["files"] == 3076
    splits = {s: C.load_split(s) for s in C.SPLITS}
    all_names = [n for ds in splits.values() for n in ds.names]
    assert len(set(all_names)) == len(all_names) == 3076
    for ds in splits.values():
        stats = C.split_stats(ds)
        assert stats["locomotion_minutes"] > 5.0
        assert stats["locomotion_travel_m"] > 500.0
        assert np.all(np.isfinite(ds.body_pose)) and np.all(np.isfinite(ds.root_position))
        # Upright and on the floor: pelvis between 0.5 and 1.3 m.
        z = ds.root_position[:, 2]
        assert np.percentile(z, 1) > 0.4 and np.percentile(z, 99) < 1.3
    total = sum(ds.num_frames for ds in splits.values())
    assert 410_000 < total < 420_000  # 416,845 frames at 30 fps in the release
