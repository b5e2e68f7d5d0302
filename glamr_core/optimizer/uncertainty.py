"""What a planner needs from stage IV besides the pose: the root position's covariance and the
person's velocity.

Covariance (from the normal equations, not a learned proxy): Levenberg-Marquardt
(glamr_core.optimizer.solver.solve_lm) keeps its last Gauss-Newton normal matrix
H = J^T J of the window (undamped, IRLS-weighted residuals, LAPACK lower band) in
:class:`NormalEquations`. The covariance of the free variables is ``sigma2 * H^-1`` with the
residual variance ``sigma2 = E / (m - n)`` (E the robust energy, m the residuals with a
non-zero weight, n the unknowns); the root position of person p at window frame t is the 3 x 3
block of the translation part of its variable (the solver's retraction moves translations in
world coordinates, so the block is in the world / fixed frame). Frozen frames before a causal
window are conditioned on (their error is not propagated), and the energy's weights are not
noise variances, so the raw figure is scaled by one calibration factor
(``optimizer.covariance_scale``, fitted on part of the synthetic suite:
``glamr bench-uncertainty``, docs/results/uncertainty_calibration.md).

Velocity: a central finite difference of the root positions over their stamps, +-``k`` frames
about the frame, shortened at the ends of what is available (see :func:`central_velocity`).

:func:`ellipse_shares` is the calibration check: the share of 2D errors inside the 1-sigma and
2-sigma ellipses of their covariances (ideal 1 - exp(-1/2) = 39.3 % and 1 - exp(-2) = 86.5 %).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import scipy.linalg

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

ONE_SIGMA_2D = float(1.0 - np.exp(-0.5))
"""Probability mass of a 2D Gaussian inside its 1-sigma ellipse (0.393)."""
TWO_SIGMA_2D = float(1.0 - np.exp(-2.0))
"""Probability mass of a 2D Gaussian inside its 2-sigma ellipse (0.865)."""
VELOCITY_HALF_SPAN = 3
"""Frames either side of a frame in its velocity's finite difference."""
_CHUNK = 192  # right-hand sides per banded solve (bounds the memory of a batch window)


@dataclass
class NormalEquations:
    """The last linearisation of one LM solve (glamr_core.optimizer.solver.solve_lm).

    ``band``: (bw + 1, 6 n) lower band of H = J^T J (LAPACK ``solveh_banded`` layout, no
    damping); ``root_id``: (P, T) variable id of each person's root per window frame (-1 =
    frozen / absent); variable v occupies rows 6 v .. 6 v + 5 (rotation tangent, then
    translation); ``energy``: robust energy at the solution; ``residuals``: residuals with a
    non-zero weight."""

    band: FloatArray
    root_id: IntArray
    energy: float
    residuals: int

    @property
    def unknowns(self) -> int:
        return int(self.band.shape[1])

    def residual_variance(self) -> float:
        """E / (m - n), the Gauss-Newton estimate of the (weighted) residuals' variance; with
        fewer residuals than unknowns, E / m."""
        dof = self.residuals - self.unknowns
        return float(self.energy / (dof if dof > 0 else max(self.residuals, 1)))


def root_position_covariances(
    ne: NormalEquations, entries: Sequence[tuple[int, int]], scale: float = 1.0
) -> dict[tuple[int, int], FloatArray]:
    """(person, window frame) -> the (3, 3) covariance of that root position (m^2):
    ``scale * sigma2 * (H^-1)`` restricted to the root's translation rows. Entries whose root is
    not a variable are left out; all are left out when H is not positive definite."""
    ids = [(e, int(ne.root_id[e])) for e in entries if int(ne.root_id[e]) >= 0]
    if not ids:
        return {}
    band = ne.band.copy()
    band[0] = band[0] * (1.0 + 1e-9) + 1e-12  # regularise flat directions, as the solver does
    # H^-1 = (P H P)^-1 permuted back, P reversing the variable order; with P H P = L L^T,
    # e^T H^-1 e = |L^-1 P e|^2. The roots asked for are the oldest free frames of a causal
    # window (the ones about to be committed), the last rows after the reversal, so L^-1 P e is
    # zero above them and only the trailing block of L is solved against.
    N = ne.unknowns
    rev = np.zeros_like(band)
    for k in range(band.shape[0]):
        rev[k, : N - k] = band[k, : N - k][::-1]
    try:
        chol = scipy.linalg.cholesky_banded(rev, lower=True, check_finite=False)
    except np.linalg.LinAlgError:
        return {}
    s = scale * ne.residual_variance()
    out: dict[tuple[int, int], FloatArray] = {}
    per = max(1, _CHUNK // 3)
    for k0 in range(0, len(ids), per):
        part = ids[k0 : k0 + per]
        rows = N - 1 - np.array([6 * v + 3 + j for _, v in part for j in range(3)])
        lo = int(rows.min())
        rhs = np.zeros((N - lo, rows.size))
        rhs[rows - lo, np.arange(rows.size)] = 1.0
        x, info = scipy.linalg.lapack.dtbtrs(chol[:, lo:], rhs, uplo="L")
        if info != 0:
            return {}
        for m, (e, _v) in enumerate(part):
            xm = x[:, 3 * m : 3 * m + 3]
            c = xm.T @ xm
            out[e] = s * 0.5 * (c + c.T)
    return out


def central_velocity(positions: FloatArray, stamps_ns: Sequence[int] | npt.NDArray[np.int64],
                     i: int, k: int = VELOCITY_HALF_SPAN) -> FloatArray:  # fmt: skip
    """Velocity (m/s) at ``positions[i]`` from ``positions[i + a] - positions[i - b]`` over
    their stamps, a = min(k, frames after i), b = min(k, frames before i): central inside a
    track, one-sided at its ends, zero for a single frame. The caller passes only what it may
    use (the causal smoother: committed and in-window frames of the person's current
    segment)."""
    p = np.asarray(positions, np.float64)
    n = p.shape[0]
    a, b = min(k, n - 1 - i), min(k, i)
    if a + b == 0:
        return np.zeros(3)
    dt = (int(stamps_ns[i + a]) - int(stamps_ns[i - b])) * 1e-9
    if dt <= 0:
        return np.zeros(3)
    v: FloatArray = (p[i + a] - p[i - b]) / dt
    return v


def mahalanobis2(errors: FloatArray, covariances: FloatArray) -> FloatArray:
    """Squared Mahalanobis distance of each error (n, d) under its covariance (n, d, d)."""
    e = np.asarray(errors, np.float64)
    c = np.asarray(covariances, np.float64)
    sol = np.linalg.solve(c, e[..., None])[..., 0]
    d2: FloatArray = np.einsum("nd,nd->n", e, sol)
    return d2


def ellipse_shares(errors: FloatArray, covariances: FloatArray) -> tuple[float, float]:
    """Shares of 2D errors (n, 2) inside the 1-sigma and 2-sigma ellipses of their (n, 2, 2)
    covariances (d^2 <= 1 and d^2 <= 4; ideal :data:`ONE_SIGMA_2D`, :data:`TWO_SIGMA_2D`)."""
    d2 = mahalanobis2(errors, covariances)
    if d2.size == 0:
        return float("nan"), float("nan")
    return float(np.mean(d2 <= 1.0)), float(np.mean(d2 <= 4.0))


def fit_scale(errors: FloatArray, covariances: FloatArray) -> float:
    """The one factor c that makes ``c * covariances`` calibrated for 2D errors: the median of
    d^2 under c * C is 2 ln 2 (the chi-square(2) median), so c = median(d^2) / (2 ln 2)."""
    d2 = mahalanobis2(errors, covariances)
    return float(np.median(d2) / (2.0 * np.log(2.0)))


__all__ = [
    "ONE_SIGMA_2D",
    "TWO_SIGMA_2D",
    "VELOCITY_HALF_SPAN",
    "NormalEquations",
    "central_velocity",
    "ellipse_shares",
    "fit_scale",
    "mahalanobis2",
    "root_position_covariances",
]
