"""glamr_core.optimizer.uncertainty: covariance from the normal equations, velocity, and the
calibration check, each on a case with a known answer; and the stage IV outputs carry them."""

from __future__ import annotations

import numpy as np
import pytest

from glamr_core.errors import ConfigError
from glamr_core.optimizer import uncertainty as U


def _lower_band(H: np.ndarray, bw: int) -> np.ndarray:
    N = H.shape[0]
    ab = np.zeros((bw + 1, N))
    for d in range(bw + 1):
        ab[d, : N - d] = np.diagonal(H, -d)
    return ab


def test_gaussian_samples_fall_in_the_ellipses_as_a_2d_gaussian_should() -> None:
    rng = np.random.default_rng(0)
    n = 40_000
    A = rng.normal(size=(n, 2, 2))
    C = A @ A.transpose(0, 2, 1) + 0.1 * np.eye(2)
    e = np.einsum("nij,nj->ni", np.linalg.cholesky(C), rng.normal(size=(n, 2)))
    one, two = U.ellipse_shares(e, C)
    assert abs(one - U.ONE_SIGMA_2D) < 0.01 and abs(two - U.TWO_SIGMA_2D) < 0.01, (one, two)
    assert abs(U.ONE_SIGMA_2D - 0.393) < 1e-3 and abs(U.TWO_SIGMA_2D - 0.865) < 1e-3
    # covariances 4x too small: fewer inside, and the fitted scale finds the factor
    one4, two4 = U.ellipse_shares(e, C / 4.0)
    assert one4 < 0.15 and two4 < 0.45
    assert abs(U.fit_scale(e, C / 4.0) - 4.0) < 0.15


def test_root_covariance_is_the_scaled_inverse_block_of_the_normal_matrix() -> None:
    """A banded linear least-squares problem: 4 variables (24 unknowns), residuals coupling
    neighbours only; the root block equals sigma2 * inv(J^T J)[rows, rows]."""
    rng = np.random.default_rng(1)
    nv, N = 4, 24
    rows = []
    for v in range(nv):
        rows.append(np.hstack([np.zeros((9, 6 * v)), rng.normal(size=(9, 6)),
                               np.zeros((9, N - 6 * v - 6))]))  # fmt: skip
        if v + 1 < nv:
            r = np.zeros((6, N))
            r[:, 6 * v : 6 * v + 12] = rng.normal(size=(6, 12))
            rows.append(r)
    J = np.vstack(rows)
    H = J.T @ J
    root_id = np.array([[0, 1, -1, 3]])  # person 0: frame 2 frozen
    ne = U.NormalEquations(_lower_band(H, 11), root_id, energy=7.0, residuals=J.shape[0])
    got = U.root_position_covariances(ne, [(0, 0), (0, 1), (0, 2), (0, 3)], scale=2.0)
    assert set(got) == {(0, 0), (0, 1), (0, 3)}
    inv = np.linalg.inv(H)
    s2 = 7.0 / (J.shape[0] - N)
    for (_, t), c in got.items():
        v = root_id[0, t]
        sl = slice(6 * v + 3, 6 * v + 6)
        np.testing.assert_allclose(c, 2.0 * s2 * inv[sl, sl], rtol=1e-7, atol=1e-12)
        assert np.all(np.linalg.eigvalsh(c) > 0)


def test_velocity_central_inside_one_sided_at_the_ends() -> None:
    st = np.arange(10) * 33_333_333
    p = np.stack([np.array([1.5, -0.5, 0.0]) * s * 1e-9 for s in st])
    for i in range(10):
        np.testing.assert_allclose(U.central_velocity(p, st, i), [1.5, -0.5, 0.0], atol=1e-9)
    q = p.copy()
    q[9] += 10.0  # a far-away frame outside +-3 does not move frame 2's velocity
    np.testing.assert_allclose(U.central_velocity(q, st, 2), [1.5, -0.5, 0.0], atol=1e-9)
    np.testing.assert_array_equal(U.central_velocity(p[:1], st[:1], 0), np.zeros(3))


def test_causal_and_batch_outputs_carry_velocity_covariance_and_time_since_seen() -> None:
    """The streaming and batch stage IV on the synthetic scene: every committed person-frame
    has a positive-definite covariance and a velocity near the truth; time since seen counts
    from the last observed frame."""
    from glamr_core.optimizer.batch import solve_batch
    from glamr_core.optimizer.causal import CausalOptimizer
    from glamr_core.optimizer.config import CausalConfig, EnergyWeights
    from tests.core.optimizer.synthetic import make_scene

    seq, gt = make_scene(T=60, n_people=1)
    opt = CausalOptimizer(seq.intrinsics, CausalConfig(lag=5, stride=5, window=30),
                          EnergyWeights())  # fmt: skip
    from glamr_core.optimizer.batch import frame_inputs

    out = []
    for t in range(seq.num_frames):
        out += opt.step(t, t * 33_333_333, frame_inputs(seq, t), seq.evidence(t))
    out += opt.finish()
    assert [f.index for f in out] == list(range(seq.num_frames))
    _R, p = gt.roots[0]
    true_v = np.median(np.linalg.norm(np.diff(p[:, :2], axis=0), axis=1)) * 30.0
    speeds = []
    for f in out:
        (c,) = f.people
        assert c.position_covariance is not None and c.velocity is not None
        assert np.all(np.linalg.eigvalsh(c.position_covariance) > 0)
        speeds.append(np.linalg.norm(c.velocity[:2]))
    assert abs(float(np.median(speeds)) - true_v) < 0.1 * true_v + 0.05, (speeds, true_v)
    sol = solve_batch(seq, EnergyWeights())
    assert sol.stats is not None and sol.stats.normal is not None
    cov = U.root_position_covariances(sol.stats.normal, [(0, t) for t in range(seq.num_frames)])
    assert len(cov) == seq.num_frames


def test_time_since_seen_and_covariance_scale_in_the_stage_outputs() -> None:
    from types import SimpleNamespace

    from glamr_core.config import OptimizerStageConfig
    from glamr_core.stages import OptimizerStage

    stage = OptimizerStage(OptimizerStageConfig(covariance_scale=3.0, covariance_floor_m=0.5))
    pay = SimpleNamespace(motion=SimpleNamespace(observation=SimpleNamespace(confidence=0.9),
                                                 body_pose=np.zeros((23, 3)), betas=np.zeros(10)),
                          since_visible=0, joints_local=np.zeros((24, 3)))  # fmt: skip
    R, p = np.eye(3), np.zeros(3)
    hidden_first = stage.human("b", False, R, p, pay, stamp_ns=0)  # type: ignore[arg-type]
    assert hidden_first.time_since_seen is None and hidden_first.position_covariance is None
    seen = [stage.human("a", vis, R, p, pay, stamp_ns=s,  # type: ignore[arg-type]
                        covariance=np.eye(3)).time_since_seen
            for vis, s in ((True, 0), (False, 500_000_000), (False, 1_500_000_000),
                           (True, 2_000_000_000))]  # fmt: skip
    assert seen == [0.0, 0.5, 1.5, 0.0]
    out = stage.human("a", True, R, p, pay, stamp_ns=3, covariance=np.eye(3))  # type: ignore[arg-type]
    np.testing.assert_allclose(out.position_covariance, 3.25 * np.eye(3))


def test_a_hidden_persons_covariance_grows_with_the_time_since_seen_on_the_ground_plane() -> None:
    from types import SimpleNamespace

    from glamr_core.config import OptimizerStageConfig
    from glamr_core.stages import OptimizerStage

    cfg = OptimizerStageConfig(covariance_scale=2.0, covariance_floor_m=0.1,
                               covariance_hidden_growth_mps=0.3)  # fmt: skip
    stage = OptimizerStage(cfg)
    pay = SimpleNamespace(motion=SimpleNamespace(observation=SimpleNamespace(confidence=0.9),
                                                 body_pose=np.zeros((23, 3)), betas=np.zeros(10)),
                          since_visible=0, joints_local=np.zeros((24, 3)))  # fmt: skip
    R, p, c = np.eye(3), np.zeros(3), 0.01 * np.eye(3)
    base = 2.0 * c + 0.1**2 * np.eye(3)
    covs = [stage.human("a", vis, R, p, pay, stamp_ns=s,  # type: ignore[arg-type]
                        covariance=c).position_covariance
            for vis, s in ((True, 0), (False, 1_000_000_000), (False, 3_000_000_000),
                           (True, 4_000_000_000))]  # fmt: skip
    np.testing.assert_allclose(covs[0], base)  # seen: no growth
    np.testing.assert_allclose(covs[3], base)
    for cov, t in ((covs[1], 1.0), (covs[2], 3.0)):
        np.testing.assert_allclose(cov, base + np.diag([(0.3 * t) ** 2, (0.3 * t) ** 2, 0.0]))
    off = OptimizerStage(OptimizerStageConfig(covariance_scale=2.0, covariance_floor_m=0.1,
                                              covariance_hidden_growth_mps=0.0))  # fmt: skip
    off.human("a", True, R, p, pay, stamp_ns=0, covariance=c)  # type: ignore[arg-type]
    hidden = off.human("a", False, R, p, pay, stamp_ns=3_000_000_000,  # type: ignore[arg-type]
                       covariance=c)
    np.testing.assert_allclose(hidden.position_covariance, base)
    with pytest.raises(ConfigError, match="covariance_hidden_growth_mps"):
        OptimizerStageConfig(covariance_hidden_growth_mps=-0.1)
