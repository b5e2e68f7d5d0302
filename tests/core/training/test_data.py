"""Training windows and augmentation: mirroring, time warping, canonicalisation, occlusion,
and the training loop's checkpoint / resume / export on a small synthetic corpus."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from glamr_core import geometry as geo
from glamr_core.infiller import load_infiller
from glamr_core.kinematics import joints as fk_joints
from glamr_core.training.data import (
    MIRROR_PERM,
    AugmentConfig,
    ClipBank,
    InfillerSampler,
    TrajectorySampler,
    canonicalise,
    mirror_body_pose_aa,
    mirror_root,
    occlusion_mask,
)
from glamr_core.training.train import TrainConfig, evaluate, publish_weights, train
from glamr_core.trajectory import load_trajectory_net
from tests.core.training.synthetic import synthetic_dataset

NO_AUG = AugmentConfig(max_warp=1.0, mirror=False, bone_scale=0.0, random_heading_position=False)


def test_mirror_perm_swaps_sides() -> None:
    assert MIRROR_PERM[1] == 2 and MIRROR_PERM[2] == 1 and MIRROR_PERM[0] == 0
    assert all(MIRROR_PERM[MIRROR_PERM[j]] == j for j in range(24))


def test_mirroring_reflects_the_world_motion() -> None:
    """FK of the mirrored motion = the reflected joints of the original, sides swapped
    (on a left/right symmetric skeleton, which the mirror assumes)."""
    ds = synthetic_dataset("train", n_clips=1, frames=20)
    rest = ds.rest_joints.copy()
    rest_m = rest[list(MIRROR_PERM)] * np.array([-1.0, 1.0, 1.0])
    rest = 0.5 * (rest + rest_m)
    bp = torch.from_numpy(ds.body_pose.astype(np.float64))
    R = geo.axis_angle_to_matrix(torch.from_numpy(ds.root_orient.astype(np.float64)))
    p = torch.from_numpy(ds.root_position.astype(np.float64))

    def fk(bp: torch.Tensor, R: torch.Tensor, p: torch.Tensor) -> np.ndarray:
        loc = np.asarray(geo.axis_angle_to_matrix(bp.numpy()))
        loc = np.concatenate([R.numpy()[:, None], loc], 1)
        return fk_joints(rest, loc, root_position=p.numpy())

    j = fk(bp, R, p)
    mR, mp = mirror_root(R, p)
    jm = fk(mirror_body_pose_aa(bp), mR, mp)
    expect = j[:, list(MIRROR_PERM)] * np.array([1.0, -1.0, 1.0])
    assert np.allclose(jm, expect, atol=1e-9)
    assert np.allclose(np.linalg.det(mR.numpy()), 1.0)
    assert torch.allclose(mirror_body_pose_aa(mirror_body_pose_aa(bp)), bp)


def test_unwarped_windows_reproduce_the_clip() -> None:
    ds = synthetic_dataset("train", n_clips=2, frames=120)
    bank = ClipBank(ds, with_joints=False, min_len=50)
    b = InfillerSampler(bank, 50, 10, NO_AUG).sample(4, torch.Generator().manual_seed(0))
    gt = b.gt.reshape(4, 50, 23, 3).numpy()
    allp = ds.body_pose
    for w in gt:  # each window is a contiguous run of some clip's frames
        d = np.abs(allp[:, None] - w[None, :1]).reshape(len(allp), -1).max(1)
        i = int(d.argmin())
        assert d[i] < 1e-4
        assert np.abs(allp[i : i + 50] - w).max() < 1e-4


def test_canonicalise_cancels_a_random_start_heading_and_position() -> None:
    ds = synthetic_dataset("train", n_clips=1, frames=30)
    R = geo.axis_angle_to_matrix(torch.from_numpy(ds.root_orient[None]).double())
    p = torch.from_numpy(ds.root_position[None]).double()
    pos, rot = canonicalise(p, R)
    assert torch.allclose(pos[0, 0, :2], torch.zeros(2, dtype=torch.float64), atol=1e-12)
    assert abs(float(geo.heading(rot[0, 0]))) < 1e-9
    Rz = geo.rotation_z(torch.tensor([1.3], dtype=torch.float64))
    pos2, rot2 = canonicalise(
        p @ Rz.transpose(-1, -2) + torch.tensor([4.0, -2.0, 0.0]), Rz[:, None] @ R
    )
    assert torch.allclose(pos, pos2, atol=1e-9) and torch.allclose(rot, rot2, atol=1e-9)


def test_occlusion_mask_follows_the_paper_scheme() -> None:
    g = torch.Generator().manual_seed(0)
    vis = occlusion_mask(2000, 50, 10, g, p_late_gap=0.0, p_unseen_tail=0.0)
    assert vis[:, :10].all()
    gap = (~vis).sum(1)
    assert gap.min() >= 10 and gap.max() <= 40
    assert (~vis[:, 10]).all()  # starts right after the context
    assert gap.float().std() > 5  # lengths vary


def test_trajectory_windows_and_augmentation() -> None:
    ds = synthetic_dataset("train", n_clips=3, frames=200)
    bank = ClipBank(ds, with_joints=True, min_len=110)
    s = TrajectorySampler(bank, 100, 10, AugmentConfig())
    b = s.sample(8, torch.Generator().manual_seed(1))
    assert b.joints.shape == (8, 110, 69)
    assert b.position.shape == (8, 100, 3) and b.rotation.shape == (8, 100, 3, 3)
    assert torch.allclose(b.position[:, 0, :2], torch.zeros(8, 2), atol=1e-5)
    assert torch.allclose(geo.heading(b.rotation[:, 0]), torch.zeros(8), atol=1e-4)


def test_training_checkpoints_resumes_and_exports(tmp_path: Path) -> None:
    def load(split: str):  # type: ignore[no-untyped-def]
        return synthetic_dataset(split, n_clips=3, frames=160)

    for model, loader in (("infiller", load_infiller), ("traj-causal", load_trajectory_net)):
        out = tmp_path / model
        cfg = TrainConfig(model=model, out=out, steps=3, batch=4, log_every=1, val_every=2,
                          val_windows=8, seq_len=40)  # fmt: skip
        path = train(cfg, load)
        lines = [json.loads(x) for x in (out / "log.jsonl").read_text().splitlines()]
        assert lines[-1]["final"] is True and lines[-1]["step"] == 3
        net = loader(path)
        assert not net.training
        pub = publish_weights(path, tmp_path / "pub" / path.name)
        assert "CC BY-NC 4.0" in torch.load(pub, weights_only=True)["meta"]["licence"]
        # a longer schedule in the same folder resumes at step 3
        cfg2 = TrainConfig(model=model, out=out, steps=5, batch=4, log_every=1, val_every=100,
                           val_windows=8, seq_len=40)  # fmt: skip
        train(cfg2, load)
        lines = [json.loads(x) for x in (out / "log.jsonl").read_text().splitlines()]
        steps = [x["step"] for x in lines if "loss" in x]
        assert steps == [1, 2, 3, 4, 5]


def test_evaluate_reproduces_the_training_validation_of_exported_weights(tmp_path: Path) -> None:
    def load(split: str):  # type: ignore[no-untyped-def]
        return synthetic_dataset(split, n_clips=3, frames=160)

    for model, key in (("infiller", "val_sse_prior_mean"), ("trajectory", "val_root_err_mm")):
        cfg = TrainConfig(model=model, out=tmp_path / model, steps=3, batch=4, val_every=100,
                          val_windows=8, seq_len=40, fp16_export=False)  # fmt: skip
        path = train(cfg, load)
        final = torch.load(path, weights_only=True)["meta"]["val"]
        got = evaluate(cfg, [path], "val", load)[str(path)]
        assert got[key] == pytest.approx(final[key], rel=1e-5)
        # other windows (another split) give other figures
        other = evaluate(cfg, [path], "test", load)[str(path)]
        assert other[key] != pytest.approx(final[key], rel=1e-3)
