"""The committed stage II / III weights load strictly, have the paper's sizes and run."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import torch

from glamr_core.infiller import LEGACY_OPTIONS, CvaeInfiller, InfillerConfig, load_infiller
from glamr_core.paths import repo_root
from glamr_core.trajectory import TrajectoryConfig, TrajectoryPredictor, load_trajectory_net

WEIGHTS = repo_root() / "glamr_core" / "weights"


def test_infiller_weights() -> None:
    path = WEIGHTS / "infiller.pt"
    assert path.stat().st_size < 30e6
    net = load_infiller(path)
    # the paper's sizes (the input options may be those of an older file, see LEGACY_OPTIONS)
    assert replace(net.cfg, **{k: getattr(InfillerConfig(), k) for k in LEGACY_OPTIONS}) == (
        InfillerConfig()
    )
    meta = torch.load(path, weights_only=True)["meta"]
    assert meta["steps"] > 0 and "CC BY-NC 4.0" in meta["licence"]
    pose = np.zeros((60, 23, 3))
    vis = np.ones(60, dtype=bool)
    vis[20:45] = False
    out = CvaeInfiller(net).infill_batch(pose, vis, seed=0)
    assert np.isfinite(out).all()


@pytest.mark.parametrize(
    ("name", "cfg"),
    [
        ("trajectory.pt", TrajectoryConfig()),
        ("traj_causal.pt", TrajectoryConfig(causal=True)),
        ("traj_transformer.pt", TrajectoryConfig(context="transformer")),
        ("traj_global.pt", TrajectoryConfig(output="global")),
    ],
)
def test_trajectory_weights(name: str, cfg: TrajectoryConfig) -> None:
    path = WEIGHTS / name
    assert path.stat().st_size < 30e6
    net = load_trajectory_net(path)
    assert net.cfg == cfg
    assert "CC BY-NC 4.0" in torch.load(path, weights_only=True)["meta"]["licence"]
    res = TrajectoryPredictor(net).predict(np.random.default_rng(0).normal(0, 0.2, (40, 23, 3)))
    assert np.isfinite(res.root_position).all()
