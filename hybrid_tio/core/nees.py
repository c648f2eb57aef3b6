"""NEES of errors against their covariances, and its two headline numbers: ANEES/d and the 95 % coverage.

The one implementation shared by training validation (``learned/train.py``), model evaluation
(``eval/studies/model_eval.py``) and the calibration maths (``eval/calibration.py``). Errors and
covariances must share one tangent space and axis order (any order, the NEES does not depend on it);
NEES is dimensionless.
"""
from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy import stats

COVERAGE_LEVELS: tuple[float, ...] = (0.68, 0.95, 0.99)
"""Nominal probabilities whose chi-square regions ``coverage`` checks."""
ANEES_GOAL: tuple[float, float] = (0.8, 1.25)
"""Interval that ANEES/d of calibrated relative-pose covariances should fall in (issue [2/5])."""
COVERAGE95_GOAL: tuple[float, float] = (0.90, 0.98)
"""Interval that the 95 % chi-square region's coverage of calibrated covariances should fall in (issue [2/5])."""


def goal_scale(values: np.ndarray, d: int, anees_goal: tuple[float, float] = ANEES_GOAL,
               coverage95_goal: tuple[float, float] = COVERAGE95_GOAL) -> tuple[float, bool]:
    """The covariance multiplier s that puts NEES ``values`` (of d-dof errors, at s = 1) in the middle of both
    goals, and whether any s meets both. ANEES/d falls as 1/s and coverage rises with s, so each goal holds on an
    interval of s; s is the geometric midpoint of their intersection, or, when they do not meet (errors with heavy
    tails), of the gap between them, which balances the two misses in log terms."""
    values = np.asarray(values, dtype=np.float64)
    if len(values) == 0:
        raise ValueError("no NEES values to fit a scale on")
    a = values.mean() / d
    k95 = float(stats.chi2.ppf(0.95, d))
    lo = max(a / anees_goal[1], float(np.quantile(values, coverage95_goal[0])) / k95)
    hi = min(a / anees_goal[0], float(np.quantile(values, coverage95_goal[1])) / k95)
    return float(np.sqrt(lo * hi)), lo <= hi


def positive_definite(covs: np.ndarray) -> np.ndarray:
    """(N,) mask of finite covariances whose symmetric part has all eigenvalues > 0."""
    covs = np.asarray(covs, dtype=np.float64)
    ok = np.all(np.isfinite(covs), axis=(-2, -1))
    lam = np.full(covs.shape[:-1], -1.0)
    lam[ok] = np.linalg.eigvalsh(0.5 * (covs[ok] + np.swapaxes(covs[ok], -1, -2)))
    return ok & np.all(lam > 0, axis=-1)


def nees(errors: np.ndarray, covs: np.ndarray) -> np.ndarray:
    """Normalised estimation error squared ``e^T S^-1 e`` per sample: (N,d) errors, (N,d,d) covs -> (N,).
    Covariances are symmetrised; one that is not positive definite raises ``ValueError`` naming it."""
    errors = np.asarray(errors, dtype=np.float64)
    covs = np.asarray(covs, dtype=np.float64)
    covs = 0.5 * (covs + np.swapaxes(covs, -1, -2))
    bad = np.flatnonzero(~positive_definite(covs))
    if bad.size:
        raise ValueError(f"covariance {int(bad[0])} (of {len(covs)}) is not positive definite")
    L = np.linalg.cholesky(covs)
    y = np.linalg.solve(L, errors[..., None])[..., 0]
    return np.einsum("ni,ni->n", y, y)


def coverage(eps: np.ndarray, d: int, levels: Sequence[float] = COVERAGE_LEVELS) -> dict[float, float]:
    """Empirical fraction of samples inside each nominal chi-square region ``eps <= chi2_d(p)``."""
    eps = np.asarray(eps)
    return {float(p): float(np.mean(eps <= stats.chi2.ppf(p, d))) for p in levels}


def consistency(eps: np.ndarray, d: int) -> dict[str, float | None]:
    """``anees_over_d`` (mean NEES / d: 1 when calibrated, < 1 conservative, > 1 overconfident) and
    ``coverage95`` (fraction with NEES <= chi2_d(0.95): 0.95 when calibrated); both None without samples."""
    eps = np.asarray(eps, dtype=np.float64)
    if eps.size == 0:
        return {"anees_over_d": None, "coverage95": None}
    return {"anees_over_d": float(eps.mean() / d), "coverage95": coverage(eps, d, (0.95,))[0.95]}
