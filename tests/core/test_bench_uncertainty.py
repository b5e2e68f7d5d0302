"""glamr bench-uncertainty's fit of the covariance model (scale x C + floor^2 I, + a growth with
the time since seen) on errors drawn from a known model recovers it; person_frames matches
estimates to the truth by id."""

from __future__ import annotations

import numpy as np

from glamr_core.bench.uncertainty import (
    _model,
    fit_scale_floor,
    fit_scale_floor_growth,
    person_frames,
)
from glamr_core.optimizer.uncertainty import ONE_SIGMA_2D, TWO_SIGMA_2D, ellipse_shares
from glamr_core.types import FrameWorldPoses, HumanPose


def test_fit_recovers_a_known_scale_and_floor() -> None:
    rng = np.random.default_rng(2)
    n = 6000
    A = rng.normal(size=(n, 2, 2)) * 0.2
    raw = A @ A.transpose(0, 2, 1) + 1e-4 * np.eye(2)
    true = _model(raw, 2.0, 0.2)
    err = np.einsum("nij,nj->ni", np.linalg.cholesky(true), rng.normal(size=(n, 2)))
    scale, floor = fit_scale_floor(err, raw)
    one, two = ellipse_shares(err, _model(raw, scale, floor))
    assert abs(one - ONE_SIGMA_2D) < 0.02 and abs(two - TWO_SIGMA_2D) < 0.02
    assert abs(floor - 0.2) <= 0.05 and 1.3 < scale < 3.0, (scale, floor)


def test_fit_recovers_a_known_growth_with_the_time_since_seen() -> None:
    rng = np.random.default_rng(3)
    n = 4000
    A = rng.normal(size=(n, 2, 2)) * 0.1
    raw = A @ A.transpose(0, 2, 1) + 1e-4 * np.eye(2)
    seen = np.where(rng.random(n) < 0.5, 0.0, rng.uniform(0.1, 6.0, n))
    true = _model(raw, 1.0, 0.1, 0.3, seen)
    err = np.einsum("nij,nj->ni", np.linalg.cholesky(true), rng.normal(size=(n, 2)))
    scale, floor, growth = fit_scale_floor_growth(err, raw, seen)
    assert abs(growth - 0.3) <= 0.05, (scale, floor, growth)
    one, two = ellipse_shares(err, _model(raw, scale, floor, growth, seen))
    assert abs(one - ONE_SIGMA_2D) < 0.02 and abs(two - TWO_SIGMA_2D) < 0.02
    # without the growth term no scale and floor calibrate the hidden frames
    s2, f2 = fit_scale_floor(err, raw)
    hidden = seen > 2.0
    _, two_hidden = ellipse_shares(err[hidden], _model(raw[hidden], s2, f2))
    assert two_hidden < 0.75


def test_person_frames_pairs_by_id_and_velocity() -> None:
    z = (np.zeros((23, 3)), np.zeros(3))
    rest = (np.zeros(10), np.zeros((24, 3)))

    def h(tid: str, x: float, cov: bool) -> HumanPose:
        return HumanPose(tid, True, 1.0, *z, np.array([x, 0.0, 0.9]), *rest,
                         velocity=np.array([1.0, 0.0, 0.0]),
                         position_covariance=np.eye(3) if cov else None)  # fmt: skip

    st = [0, 100_000_000, 200_000_000]
    gt = [FrameWorldPoses(s, k, True, np.eye(4), [h("a", 0.1 * k, False)])
          for k, s in enumerate(st)]  # fmt: skip
    est = [FrameWorldPoses(s, k, True, np.eye(4), [h("a#1", 0.1 * k + 0.5, True),
                                                     h("zz", 0.0, True)])
           for k, s in enumerate(st)]  # fmt: skip
    pf = person_frames(est, gt, align=False)
    assert pf["err"].shape == (3, 2)
    np.testing.assert_allclose(pf["err"][:, 0], 0.5)
    np.testing.assert_allclose(pf["v_true"], [[1.0, 0.0]] * 3, atol=1e-9)
    aligned = person_frames(est, gt, align=True)  # the first person's start pose matches
    np.testing.assert_allclose(aligned["err"], 0.0, atol=1e-9)
