"""Stage II infiller: network shapes, key padding, seeding, streaming == offline, loading."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from glamr_core.errors import ConfigError, InputDataError, ModelError
from glamr_core.infiller import (
    LEGACY_OPTIONS,
    CvaeInfiller,
    InfillerConfig,
    LastPoseInfiller,
    LinearInterpolationInfiller,
    MotionInfillerNet,
    gap_features,
    interpolation_base,
    load_infiller,
)
from glamr_core.training.train import export_weights


@pytest.fixture(scope="module")
def net() -> MotionInfillerNet:
    torch.manual_seed(0)
    # small widths keep the suite fast; the streaming logic does not depend on them
    n = MotionInfillerNet(
        InfillerConfig(d_model=64, d_ff=128, token_mlp=(128, 64), latent=16, n_heads=4)
    )
    # the output head starts at zero (pure interpolation): give it weights so that the
    # network's own output matters in these tests
    with torch.no_grad():
        for head in (n.out_head, n.prior_head, n.post_head):
            head.weight.normal_(0.0, 0.05)
            head.bias.normal_(0.0, 0.05)
    return n.eval()


def _sequence(T: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    t = np.arange(T)[:, None, None] / 30.0
    pose = 0.3 * np.sin(
        2 * np.pi * rng.uniform(0.3, 1.2, (1, 23, 3)) * t + rng.uniform(0, 6, (1, 23, 3))
    )
    vis = np.ones(T, dtype=bool)
    vis[25:40] = False  # short gap (inside the look-ahead)
    vis[70:150] = False  # long gap (longer than the look-ahead and the window)
    vis[160:163] = False
    vis[-5:] = False  # ends invisible
    return pose, vis


def test_paper_sizes_and_shapes() -> None:
    net = MotionInfillerNet().eval()
    cfg = net.cfg
    assert (cfg.window, cfg.context, cfg.step, cfg.d_model, cfg.n_layers, cfg.n_heads) == (
        50, 10, 30, 256, 2, 8)  # fmt: skip
    assert (cfg.d_ff, cfg.dropout, cfg.latent, cfg.token_mlp) == (512, 0.1, 128, (512, 256))
    pose = torch.randn(3, 50, 69)
    vis = torch.rand(3, 50) > 0.5
    vis[:, 0] = True
    out = net(pose, vis, gt_pose=pose, eps=torch.randn(3, 128))
    assert out.pose.shape == (3, 50, 69)
    assert out.prior_mu.shape == out.post_mu.shape == (3, 128)  # type: ignore[union-attr]
    assert net(pose[:, :20], vis[:, :20]).pose.shape == (3, 20, 69)


def test_invisible_inputs_never_reach_the_output(net: MotionInfillerNet) -> None:
    pose = torch.randn(4, 50, 69) * 0.3
    vis = torch.ones(4, 50, dtype=torch.bool)
    vis[:, 12:37] = False
    vis[1, 40:] = False
    a = net(pose, vis, eps=torch.ones(4, 16)).pose
    changed = pose.clone()
    changed[~vis] = torch.randn(int((~vis).sum()), 69) * 10.0
    b = net(changed, vis, eps=torch.ones(4, 16)).pose
    assert torch.equal(a, b)
    # and a visible frame does matter (the test can fail)
    changed2 = pose.clone()
    changed2[:, 5] += 1.0
    c = net(changed2, vis, eps=torch.ones(4, 16)).pose
    assert not torch.allclose(a[~vis], c[~vis])


def test_window_without_visible_frame_is_rejected(net: MotionInfillerNet) -> None:
    with pytest.raises(InputDataError, match="visible"):
        net(torch.zeros(1, 50, 69), torch.zeros(1, 50, dtype=torch.bool))


def test_interpolation_base_by_hand() -> None:
    pose = torch.zeros(1, 6, 69)
    pose[0, 1] = 1.0
    pose[0, 4] = 4.0
    vis = torch.tensor([[False, True, False, False, True, False]])
    base = interpolation_base(pose, vis)[0, :, 0]
    assert torch.allclose(base, torch.tensor([1.0, 1.0, 2.0, 3.0, 4.0, 4.0]))


def test_gap_features_by_hand() -> None:
    pose = torch.zeros(1, 8, 1)
    pose[0, :, 0] = torch.tensor([0.0, 1.0, 9.0, 9.0, 9.0, 5.0, 7.0, 9.0])
    vis = torch.tensor([[True, True, False, False, False, True, True, False]])
    f = gap_features(pose, vis)[0]  # columns: v_a, v_c, delta, u, 4u(1-u), since, until, ...
    # frame 3: a = 1, c = 5; velocity at a = 10 (1 - 0), at c = 10 (7 - 5); delta = 5 - 1
    assert torch.allclose(f[3, :3], torch.tensor([10.0, 20.0, 4.0]))
    assert torch.allclose(f[3, 3:], torch.tensor([0.5, 1.0, 2 / 30, 2 / 30, 1.0, 1.0, 1.0]))
    # frame 7: no visible frame after it: no end velocity, no delta, u = 0, has-c = 0
    assert torch.allclose(f[7, :5], torch.tensor([10.0 * 2, 0.0, 0.0, 0.0, 0.0]))
    assert f[7, 7:10].tolist() == [1.0, 0.0, 1.0]  # has-a, has-c, invisible
    # frame 0 is visible and has no frame before it: no start velocity
    assert [float(f[0, 0]), float(f[0, 7]), float(f[0, 9])] == [0.0, 1.0, 0.0]


def test_pose_normalisation_is_stored_and_legacy_weights_still_load(tmp_path: Path) -> None:
    torch.manual_seed(1)
    small = {"d_model": 32, "d_ff": 64, "token_mlp": (64, 32), "latent": 8, "n_heads": 4}
    net = MotionInfillerNet(InfillerConfig(**small)).eval()  # type: ignore[arg-type]
    for head in (net.out_head, net.post_head):
        torch.nn.init.normal_(head.weight, 0.0, 0.1)
    net.set_pose_normalisation(torch.full((69,), 0.2), torch.full((69,), 0.5))
    path = tmp_path / "infiller.pt"
    export_weights(net, path, fp16=False, meta={"steps": 0})
    loaded = load_infiller(path)
    assert torch.equal(loaded.pose_std, torch.full((69,), 0.5))
    pose = torch.randn(2, 50, 69) * 0.3
    vis = torch.ones(2, 50, dtype=torch.bool)
    vis[:, 15:35] = False
    assert torch.equal(loaded(pose, vis).pose, net(pose, vis).pose)
    assert not torch.allclose(loaded(pose, vis).pose, net(pose * 1.5, vis).pose)
    # a file written before token_scale / normalise_input / gap_query existed
    old = MotionInfillerNet(InfillerConfig(**small, **LEGACY_OPTIONS)).eval()  # type: ignore[arg-type]
    assert "pose_mean" not in old.state_dict() and old.query_mlp is None
    export_weights(old, path, fp16=False, meta={"steps": 0})
    blob = torch.load(path, weights_only=True)
    for k in LEGACY_OPTIONS:
        del blob["config"][k]
    torch.save(blob, path)
    again = load_infiller(path)
    assert again.cfg == old.cfg
    assert torch.equal(again(pose, vis).pose, old(pose, vis).pose)


def test_seeded_sampling_is_deterministic(net: MotionInfillerNet) -> None:
    inf = CvaeInfiller(net)
    pose, vis = _sequence(200)
    a = inf.infill_batch(pose, vis, seed=3)
    b = inf.infill_batch(pose, vis, seed=3)
    c = inf.infill_batch(pose, vis, seed=4)
    m = inf.infill_batch(pose, vis, seed=None)
    assert np.array_equal(a, b)
    assert not np.allclose(a[~vis], c[~vis])
    assert np.array_equal(m, inf.infill_batch(pose, vis, seed=None))
    assert np.array_equal(a[vis], pose[vis])  # observations are kept
    assert np.isfinite(a).all()


def _run_stream(method, pose, vis, lag, seed):  # type: ignore[no-untyped-def]
    stream = method.new_stream(lag, seed)
    got = []
    for n in range(len(pose)):
        out = stream.step(pose[n], np.full(10, 0.1 * n), bool(vis[n]))
        # exactly frame n - lag becomes final at frame n
        assert [o.index for o in out] == ([n - lag] if n >= lag else [])
        got += out
    got += stream.flush()
    assert [o.index for o in got] == list(range(len(pose)))
    return got


@pytest.mark.parametrize("lag", [10, 3, 0])
@pytest.mark.parametrize("seed", [None, 7])
def test_stream_commits_what_the_offline_lagged_run_gives(
    net: MotionInfillerNet, lag: int, seed: int | None
) -> None:
    inf = CvaeInfiller(net)
    pose, vis = _sequence(220)
    got = _run_stream(inf, pose, vis, lag, seed)
    offline = inf.infill_lagged(pose, vis, lag, seed)
    assert np.array_equal(np.stack([o.body_pose for o in got]), offline)
    assert [o.infilled for o in got] == list(~vis)
    assert np.isfinite(offline).all()


def test_lagged_output_is_causal(net: MotionInfillerNet) -> None:
    """Frame t's output depends only on frames <= t + lag."""
    inf = CvaeInfiller(net)
    pose, vis = _sequence(220)
    lag, cut = 10, 100
    a = inf.infill_lagged(pose, vis, lag, seed=1)
    pose2, vis2 = pose.copy(), vis.copy()
    pose2[cut + lag + 1 :] += 0.5
    vis2[cut + lag + 1 :] = ~vis2[cut + lag + 1 :]
    b = inf.infill_lagged(pose2, vis2, lag, seed=1)
    assert np.array_equal(a[: cut + 1], b[: cut + 1])


def test_long_gap_is_generated_without_an_end_anchor(net: MotionInfillerNet) -> None:
    inf = CvaeInfiller(net)
    pose, vis = _sequence(220)
    out = inf.infill_lagged(pose, vis, 10, seed=None)
    gap = out[70:150]
    assert np.isfinite(gap).all()
    assert np.abs(np.diff(gap, axis=0)).max() > 0  # not a frozen pose


def test_baseline_streams_match_their_batch_form_when_the_lag_covers_the_gaps() -> None:
    pose, vis = _sequence(220)
    for method in (LinearInterpolationInfiller(), LastPoseInfiller()):
        got = _run_stream(method, pose, vis, 90, None)
        batch = method.infill_batch(pose, vis, None)
        assert np.allclose(np.stack([o.body_pose for o in got]), batch, atol=1e-12)


def test_betas_are_interpolated_across_gaps() -> None:
    pose, vis = _sequence(60)
    got = _run_stream(LastPoseInfiller(), pose, vis, 20, None)
    betas = np.stack([o.betas for o in got])[:, 0]
    # visible frame n has betas 0.1 n; over the gap 25..39 they go linearly from 2.4 to 4.0
    assert np.allclose(betas[25:40], 0.1 * np.arange(25, 40), atol=1e-9)


def test_bad_lag_and_inputs(net: MotionInfillerNet) -> None:
    inf = CvaeInfiller(net)
    with pytest.raises(ConfigError):
        inf.new_stream(40, None)
    with pytest.raises(InputDataError):
        inf.infill_batch(np.zeros((10, 23, 3)), np.zeros(10, bool), None)
    with pytest.raises(InputDataError):
        inf.new_stream(5, None).step(np.zeros((22, 3)), np.zeros(10), True)
    with pytest.raises(ConfigError):
        InfillerConfig(token_mlp=(512, 128))


def test_strict_loading(net: MotionInfillerNet, tmp_path: Path) -> None:
    missing = tmp_path / "nope" / "infiller.pt"
    with pytest.raises(ModelError, match=str(missing)):
        load_infiller(missing)
    path = tmp_path / "infiller.pt"
    export_weights(net, path, fp16=False, meta={"steps": 0})
    loaded = load_infiller(path)
    pose = torch.randn(2, 50, 69)
    vis = torch.ones(2, 50, dtype=torch.bool)
    vis[:, 20:30] = False
    assert torch.equal(loaded(pose, vis).pose, net(pose, vis).pose)
    blob = torch.load(path, weights_only=True)
    del blob["state_dict"]["out_head.bias"]
    torch.save(blob, path)
    with pytest.raises(ModelError, match="do not match"):
        load_infiller(path)


def test_the_smoothings_quaternion_helpers_equal_the_geometry_modules() -> None:
    """infiller's numpy axis-angle <-> quaternion pair (stage II's per-person-frame path) gives
    what glamr_core.geometry's does, small angles and near pi included."""
    from glamr_core import geometry as geo
    from glamr_core.infiller import _aa_to_quat, _quat_to_aa

    rng = np.random.default_rng(0)
    aa = rng.normal(size=(200, 3)) * 0.8
    aa[:5] *= 1e-9
    aa[5:10] *= (np.pi - 1e-6) / np.linalg.norm(aa[5:10], axis=1, keepdims=True)
    q = _aa_to_quat(aa)
    same_sign = np.where(q[:, 3:] < 0, -q, q)  # geometry's keeps w >= 0 (angles over pi)
    np.testing.assert_allclose(same_sign, geo.axis_angle_to_quaternion(aa), atol=1e-12)
    np.testing.assert_allclose(_quat_to_aa(q * 1.7), geo.quaternion_to_axis_angle(q * 1.7),
                               atol=1e-9)  # fmt: skip
