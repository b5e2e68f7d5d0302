"""Stage III trajectory predictor: shapes, causality, streaming == offline, loading, FK input."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from glamr_core import geometry as geo
from glamr_core.body_model import BodyModel
from glamr_core.errors import ConfigError, InputDataError, ModelError
from glamr_core.training.train import export_weights
from glamr_core.trajectory import (
    TrajectoryConfig,
    TrajectoryNet,
    TrajectoryPredictor,
    load_trajectory_net,
    target_features,
    trajectory_input_from_pose,
)

SMALL = {"hidden": 32, "in_mlp": 32, "latent": 8, "dec_mlp": (32,), "d_ff": 64, "n_heads": 4}


def _net(**kw: object) -> TrajectoryNet:
    torch.manual_seed(0)
    return TrajectoryNet(TrajectoryConfig(**{**SMALL, **kw})).eval()  # type: ignore[arg-type]


def _joints(T: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return rng.normal(0, 0.3, (T, 23, 3))


def test_paper_sizes() -> None:
    cfg = TrajectoryConfig()
    net = TrajectoryNet(cfg)
    lstm = net.context_net.lstm
    assert (lstm.hidden_size, lstm.num_layers, lstm.bidirectional) == (128, 2, True)
    assert cfg.latent == 128 and cfg.out_dim == 11
    causal = TrajectoryNet(TrajectoryConfig(causal=True)).context_net.lstm
    assert (causal.hidden_size, causal.bidirectional) == (256, False)


@pytest.mark.parametrize(
    "kw", [{}, {"context": "transformer"}, {"output": "global"}, {"causal": True}]
)
def test_shapes_and_trajectory_frame(kw: dict[str, object]) -> None:
    net = _net(**kw)
    T = 40
    x = torch.randn(2, T + (net.cfg.delay if net.cfg.causal else 0), 69)
    pos = torch.randn(2, T, 3)
    rot = geo.axis_angle_to_matrix(torch.randn(2, T, 3))
    out = net(x, target=target_features(pos, rot, net.cfg.output), eps=torch.randn(2, 8))
    assert out.raw.shape == (2, T, net.cfg.out_dim)
    assert out.position.shape == (2, T, 3) and out.rotation.shape == (2, T, 3, 3)
    assert out.post_mu is not None and out.post_mu.shape == (2, 8)
    if net.cfg.output == "ego":  # frame 0 at xy = 0, heading 0 by construction
        assert torch.allclose(out.position[:, 0, :2], torch.zeros(2, 2))
        assert torch.allclose(geo.heading(out.rotation[:, 0]), torch.zeros(2), atol=1e-6)


def test_causal_net_uses_only_frames_up_to_t_plus_delay() -> None:
    net = _net(causal=True)
    pred = TrajectoryPredictor(net)
    j = _joints(80)
    a = pred.predict(j).ego
    j2 = j.copy()
    cut = 30
    j2[cut + net.cfg.delay + 1 :] += 1.0
    b = pred.predict(j2).ego
    assert np.allclose(a[: cut + 1], b[: cut + 1], atol=1e-6)
    assert not np.allclose(a[cut + 1 :], b[cut + 1 :], atol=1e-3)
    # while the bidirectional net is not causal (the check above can fail)
    bi = TrajectoryPredictor(_net())
    assert not np.allclose(bi.predict(j).ego[:cut], bi.predict(j2).ego[:cut], atol=1e-8)


@pytest.mark.parametrize("seed", [None, 5])
@pytest.mark.parametrize("T", [57, 6])
def test_stream_commits_what_the_offline_causal_net_gives(seed: int | None, T: int) -> None:
    net = _net(causal=True)
    pred = TrajectoryPredictor(net)
    j = _joints(T)
    stream = pred.new_stream(seed)
    got = []
    for n in range(T):
        out = stream.step(j[n])
        assert [o.index for o in out] == ([n - net.cfg.delay] if n >= net.cfg.delay else [])
        got += out
    got += stream.flush()
    assert [o.index for o in got] == list(range(T))
    off = pred.predict(j, seed=seed)
    assert np.allclose(np.stack([o.ego for o in got]), off.ego, atol=1e-5)
    assert np.allclose(np.stack([o.root_position for o in got]), off.root_position, atol=1e-5)
    assert np.allclose(np.stack([o.root_rotmat for o in got]), off.root_rotmat, atol=1e-5)


def test_stream_equals_offline_in_float64_to_rounding() -> None:
    """With float64 weights the step-by-step stream and the whole-sequence LSTM agree to
    rounding: the float32 tolerance above is arithmetic, not a difference of method."""
    pred = TrajectoryPredictor(_net(causal=True).double())
    j = _joints(40)
    stream = pred.new_stream(3)
    got = [o for n in range(40) for o in stream.step(j[n])] + stream.flush()
    off = pred.predict(j, seed=3)
    assert np.allclose(np.stack([o.ego for o in got]), off.ego, atol=1e-12, rtol=0)
    assert np.allclose(np.stack([o.root_position for o in got]), off.root_position, atol=1e-12)


def test_seeded_samples() -> None:
    pred = TrajectoryPredictor(_net())
    j = _joints(30)
    a = pred.predict_samples(j, [1, 2, None])
    b = pred.predict_samples(j, [1, 2, None])
    for x, y in zip(a, b, strict=True):
        assert np.array_equal(x.root_position, y.root_position)
    assert not np.allclose(a[0].root_position, a[1].root_position)


def test_global_ablation_reports_ego_too() -> None:
    res = TrajectoryPredictor(_net(output="global")).predict(_joints(20))
    pos, _rot = geo.ego_to_global(res.ego)
    assert np.allclose(pos, res.root_position, atol=1e-6)


def test_stream_needs_a_causal_net_and_bad_inputs() -> None:
    with pytest.raises(ConfigError):
        TrajectoryPredictor(_net()).new_stream()
    with pytest.raises(ConfigError):
        TrajectoryConfig(causal=True, context="transformer")
    with pytest.raises(InputDataError):
        TrajectoryPredictor(_net()).predict(np.zeros((10, 22, 3)))


def test_input_from_pose_is_zero_root_fk() -> None:
    bm = BodyModel.default()
    pose = np.random.default_rng(0).normal(0, 0.3, (5, 23, 3))
    x = trajectory_input_from_pose(bm, pose)
    assert x.shape == (5, 23, 3)
    j = np.asarray(bm.joints(pose))
    assert np.allclose(x, j[:, 1:] - j[:, :1])
    # independent of the root: the same with a rotated, translated root
    j2 = np.asarray(bm.joints(pose, np.full((5, 3), 0.7), np.ones((5, 3))))
    R = np.asarray(geo.axis_angle_to_matrix(np.full(3, 0.7)))
    assert np.allclose((j2[:, 1:] - j2[:, :1]) @ R, x, atol=1e-6)


def test_strict_loading(tmp_path: Path) -> None:
    missing = tmp_path / "traj.pt"
    with pytest.raises(ModelError, match=str(missing)):
        load_trajectory_net(missing)
    net = _net(causal=True)
    export_weights(net, missing, fp16=True, meta={})
    loaded = load_trajectory_net(missing)
    assert loaded.cfg == net.cfg
    x = torch.randn(1, 30, 69)
    assert torch.allclose(loaded(x).position, net(x).position, atol=2e-2)
    blob = torch.load(missing, weights_only=True)
    blob["config"]["hidden"] = 64
    torch.save(blob, missing)
    with pytest.raises(ModelError, match="do not match"):
        load_trajectory_net(missing)


@pytest.mark.parametrize("double", [False, True])
def test_batched_streams_equal_streams_stepped_one_by_one(double: bool) -> None:
    """step_streams (the people of a frame as one batch, joining and ending at different
    frames) commits what each stream gives alone: to rounding in float64, to float32 noise."""
    from glamr_core.trajectory import CommittedTrajectory, step_streams

    net = _net(causal=True)
    pred = TrajectoryPredictor(net.double() if double else net)
    js = [_joints(30, seed=k).reshape(30, 69) for k in range(3)]
    starts = [0, 4, 9]
    alone = []
    for k in range(3):
        s = pred.new_stream(k)
        alone.append([o for n in range(starts[k], 30) for o in s.step(js[k][n])] + s.flush())
    streams = [pred.new_stream(k) for k in range(3)]
    got: list[list[CommittedTrajectory]] = [[], [], []]
    for n in range(30):
        live = [k for k in range(3) if n >= starts[k]]
        for k, out in zip(live, step_streams([streams[k] for k in live], [js[k][n] for k in live]),
                          strict=True):  # fmt: skip
            got[k] += out
    tol = 1e-12 if double else 1e-5
    for k in range(3):
        got[k] += streams[k].flush()
        assert [o.index for o in got[k]] == [o.index for o in alone[k]]
        for a, b in zip(got[k], alone[k], strict=True):
            assert np.abs(a.ego - b.ego).max() < tol
            assert np.abs(a.root_position - b.root_position).max() < tol
    with pytest.raises(ConfigError, match="one net"):
        step_streams([streams[0], TrajectoryPredictor(_net(causal=True)).new_stream(None)],
                     [js[0][0], js[0][0]])  # fmt: skip


def test_numpy_ego_step_equals_ego_to_global() -> None:
    g = np.random.default_rng(4)
    psi, prev_p, prev_h = g.normal(size=(6, 11)), g.normal(size=(6, 3)), g.normal(0, 4, 6)
    prev = np.zeros((6, 11))
    prev[:, :2], prev[:, 9], prev[:, 10] = prev_p[:, :2], np.cos(prev_h), np.sin(prev_h)
    pos2, rot2 = geo.ego_to_global(np.stack([prev, psi], 1))
    pos, rot = geo.ego_to_global_step(prev_p, prev_h, psi)
    assert np.abs(pos - pos2[:, 1]).max() < 1e-13
    assert np.abs(rot - rot2[:, 1]).max() < 1e-13
