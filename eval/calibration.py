"""How honest is a covariance? NEES, ANEES with chi-square bounds, coverage, reliability, per-axis z,
sharpness, miscalibration area, and recalibration fits. NEES itself and coverage are ``hybrid_tio.core.nees``.

Errors and covariances share one tangent space and order. For relative-pose measurements that is
GTSAM's ``Pose3`` tangent at the measurement, order [rotation (rad), translation (m)]:
``e = Log(T_meas^-1 T_gt_rel)``, the error ``BetweenFactorPose3`` sees. For fused states it is the
tangent at the estimate: ``e = Log(T_est^-1 T_gt)`` (right perturbation, as GTSAM's marginals).

Statistics assume independent samples: compute ANEES on non-overlapping intervals
(``non_overlapping``); N * ANEES ~ chi2(N d) only holds then.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
from scipy import optimize, stats

from hybrid_tio.core.conventions import R_from_euler, euler_from_R, inv_T, make_T, ns_to_s, relative_pose, se3_log
from hybrid_tio.core.nees import coverage, nees
from hybrid_tio.core.relpose import RelativePose
from hybrid_tio.core.trajectory import Trajectory, interpolate_poses

AXES: tuple[str, ...] = ("rx", "ry", "rz", "tx", "ty", "tz")
"""Names of the GTSAM-ordered tangent axes: rotation (rad), then translation (m)."""

RecalKind = Literal["scale", "per_axis", "log_affine"]


# ------------------------------------------------------------------------------------ errors
def measurement_errors(meas: Sequence[RelativePose], gt: Trajectory) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Errors of relative-pose measurements against interpolated ground truth.

    Returns ``(errors (N,6), covs (N,6,6), intervals_ns (N,2))`` for the measurements whose interval
    lies inside the ground truth's span (the others are dropped). ``e = Log(T_meas^-1 T_gt(t0)^-1 T_gt(t1))``.
    """
    t0 = np.array([m.t0_ns for m in meas], dtype=np.int64)
    t1 = np.array([m.t1_ns for m in meas], dtype=np.int64)
    keep = (ns_to_s(t0) >= gt.stamps_s[0]) & (ns_to_s(t1) <= gt.stamps_s[-1]) if len(meas) else np.zeros(0, bool)
    idx = np.flatnonzero(keep)
    if idx.size == 0:
        return np.zeros((0, 6)), np.zeros((0, 6, 6)), np.zeros((0, 2), dtype=np.int64)
    P0 = interpolate_poses(gt, ns_to_s(t0[idx]))
    P1 = interpolate_poses(gt, ns_to_s(t1[idx]))
    errors = np.array([se3_log(inv_T(meas[i].T) @ relative_pose(a, b)) for i, a, b in zip(idx, P0, P1)])
    covs = np.array([meas[i].cov for i in idx])
    return errors, covs, np.stack([t0[idx], t1[idx]], axis=1)


def first_pose_alignment(T_gt0: np.ndarray, T_est0: np.ndarray, kind: Literal["yaw", "full", "none"]) -> np.ndarray:
    """World-frame correction ``A`` (4x4) so that ``A T_est0`` matches ``T_gt0``: ``"yaw"`` in yaw and
    position only (the gauge an inertial estimator cannot observe), ``"full"`` in all 6 DoF,
    ``"none"`` the identity."""
    if kind == "none":
        return np.eye(4)
    if kind == "full":
        return T_gt0 @ inv_T(T_est0)
    if kind == "yaw":
        dyaw = euler_from_R(T_gt0[:3, :3])[2] - euler_from_R(T_est0[:3, :3])[2]
        R = R_from_euler(np.array([0.0, 0.0, dyaw]))
        return make_T(R, T_gt0[:3, 3] - R @ T_est0[:3, 3])
    raise ValueError(f"alignment must be 'yaw', 'full' or 'none', got {kind!r}")


def state_errors(est: Trajectory, gt: Trajectory, stamps_s: np.ndarray,
                 align: Literal["yaw", "full", "none"] = "yaw") -> tuple[np.ndarray, np.ndarray]:
    """Errors of estimated poses at ``stamps_s`` against ground truth, ``e = Log(T_est^-1 T_gt)``.

    The estimate's world frame is first corrected at the first kept stamp (``first_pose_alignment``),
    because the estimator's own world frame is arbitrary in yaw and position. Stamps outside either
    trajectory are dropped. Returns ``(errors (M,6), kept indices (M,))``.
    """
    stamps_s = np.asarray(stamps_s, dtype=np.float64)
    lo = max(est.stamps_s[0], gt.stamps_s[0])
    hi = min(est.stamps_s[-1], gt.stamps_s[-1])
    idx = np.flatnonzero((stamps_s >= lo) & (stamps_s <= hi))
    if idx.size == 0:
        return np.zeros((0, 6)), idx
    E = interpolate_poses(est, stamps_s[idx])
    G = interpolate_poses(gt, stamps_s[idx])
    E = first_pose_alignment(G[0], E[0], align)[None] @ E
    return np.array([se3_log(inv_T(e) @ g) for e, g in zip(E, G)]), idx


def non_overlapping(intervals: np.ndarray) -> np.ndarray:
    """Indices of a maximal greedy set of non-overlapping intervals ``[t0, t1)`` (touching is allowed),
    scanning in order of start time. Use it so that NEES samples are independent."""
    intervals = np.asarray(intervals)
    order = np.argsort(intervals[:, 0], kind="stable")
    kept: list[int] = []
    end = None
    for i in order:
        if end is None or intervals[i, 0] >= end:
            kept.append(int(i))
            end = intervals[i, 1]
    return np.array(kept, dtype=np.int64)


# -------------------------------------------------------------------------------------- NEES
def anees_bounds(n: int, d: int, confidence: float = 0.95) -> tuple[float, float]:
    """Two-sided bounds on ANEES (mean NEES) for ``n`` independent d-dof samples: N*ANEES ~ chi2(N d)."""
    if n < 1:
        raise ValueError("need at least one sample")
    a = (1.0 - confidence) / 2.0
    return float(stats.chi2.ppf(a, n * d) / n), float(stats.chi2.ppf(1.0 - a, n * d) / n)


def reliability_curve(eps: np.ndarray, d: int, n_bins: int = 20) -> tuple[np.ndarray, np.ndarray]:
    """Reliability-diagram data: nominal p on a grid 0..1 (n_bins+1 points) and the empirical
    fraction with ``eps <= chi2_d(p)``. A calibrated covariance gives the diagonal."""
    p = np.linspace(0.0, 1.0, n_bins + 1)
    u = stats.chi2.cdf(np.asarray(eps), d)
    return p, np.array([np.mean(u <= q) for q in p])


def miscalibration_area(p: np.ndarray, empirical: np.ndarray) -> float:
    """Area between the reliability curve and the diagonal, ``int |F(p) - p| dp`` (trapezoid rule)."""
    return float(np.trapezoid(np.abs(np.asarray(empirical) - np.asarray(p)), np.asarray(p)))


def per_axis_z(errors: np.ndarray, covs: np.ndarray) -> np.ndarray:
    """Per-axis standardised errors ``z_i = e_i / sqrt(S_ii)``, (N,d); ~N(0,1) per axis if calibrated."""
    return np.asarray(errors) / np.sqrt(np.einsum("nii->ni", np.asarray(covs)))


def sharpness(covs: np.ndarray) -> float:
    """Mean over samples of ``|S|^(1/(2d))``: the geometric-mean standard deviation (mixed units for
    a full pose covariance; compare blocks with ``block_sharpness``)."""
    covs = np.asarray(covs)
    _, logdet = np.linalg.slogdet(covs)
    return float(np.mean(np.exp(logdet / (2 * covs.shape[-1]))))


def block_sharpness(covs: np.ndarray) -> dict[str, float]:
    """Sharpness of the rotation block (rad) and the translation block (m) of GTSAM-ordered covariances."""
    covs = np.asarray(covs)
    return {"rot_rad": sharpness(covs[:, :3, :3]), "trans_m": sharpness(covs[:, 3:, 3:])}


def gaussian_nll(errors: np.ndarray, covs: np.ndarray) -> float:
    """Mean Gaussian negative log-likelihood ``0.5 (eps + log|S| + d log 2 pi)`` per sample."""
    covs = np.asarray(covs)
    _, logdet = np.linalg.slogdet(covs)
    d = covs.shape[-1]
    return float(np.mean(0.5 * (nees(errors, covs) + logdet + d * np.log(2 * np.pi))))


def summarize(errors: np.ndarray, covs: np.ndarray, confidence: float = 0.95, n_bins: int = 20) -> dict:
    """All calibration numbers for one set of (assumed independent) samples, JSON-ready."""
    errors = np.asarray(errors)
    n, d = errors.shape
    if n == 0:
        return {"n": 0, "d": d}
    eps = nees(errors, covs)
    lo, hi = anees_bounds(n, d, confidence)
    a = float(eps.mean())
    p, emp = reliability_curve(eps, d, n_bins)
    z = per_axis_z(errors, covs)
    out = {
        "n": int(n),
        "d": int(d),
        "anees": a,
        "anees_over_d": a / d,
        "anees_bounds": [lo, hi],
        "anees_consistent": bool(lo <= a <= hi),
        "coverage": {f"{k:g}": v for k, v in coverage(eps, d).items()},
        "reliability": {"p": p.tolist(), "empirical": emp.tolist()},
        "miscalibration_area": miscalibration_area(p, emp),
        "sharpness": sharpness(covs),
        "nll": gaussian_nll(errors, covs),
        "z_mean": dict(zip(AXES, z.mean(axis=0).tolist())) if d == 6 else z.mean(axis=0).tolist(),
        "z_std": dict(zip(AXES, z.std(axis=0, ddof=1 if n > 1 else 0).tolist())) if d == 6 else z.std(axis=0).tolist(),
    }
    if d == 6:
        out["block_sharpness"] = block_sharpness(covs)
    return out


# ----------------------------------------------------------------------------- recalibration
@dataclass(frozen=True)
class Recalibration:
    """A fitted map from predicted to recalibrated covariances.

    * ``scale``: ``S' = s S``; ``params = (s,)``.
    * ``per_axis``: ``S' = D S D`` with ``D = diag(exp(a))``; ``params = a`` (log std multipliers, d).
    * ``log_affine``: ``S' = exp(beta) S^alpha`` (matrix power, i.e. log-eigenvalues mapped affinely);
      ``params = (alpha, beta)``. With mixed units (rad, m) alpha != 1 is unit-dependent: fit and
      apply it in the same units.
    """

    kind: RecalKind
    params: tuple[float, ...]

    def apply(self, covs: np.ndarray) -> np.ndarray:
        """Recalibrated covariances, same shape as ``covs`` (N,d,d)."""
        covs = np.asarray(covs, dtype=np.float64)
        if self.kind == "scale":
            return self.params[0] * covs
        if self.kind == "per_axis":
            D = np.exp(np.asarray(self.params))
            return covs * D[:, None] * D[None, :]
        if self.kind == "log_affine":
            alpha, beta = self.params
            lam, V = np.linalg.eigh(covs)
            return np.einsum("nij,nj,nkj->nik", V, np.exp(beta) * lam**alpha, V)
        raise ValueError(f"unknown recalibration kind {self.kind!r}")

    def to_dict(self) -> dict:
        return {"kind": self.kind, "params": [float(x) for x in self.params]}

    @classmethod
    def from_dict(cls, d: dict) -> Recalibration:
        return cls(d["kind"], tuple(float(x) for x in d["params"]))


def fit_recalibration(errors: np.ndarray, covs: np.ndarray, kind: RecalKind = "scale") -> Recalibration:
    """Fit a recalibration by maximum likelihood on a *calibration* split (never the test split).

    ``scale`` is closed form: ``s = ANEES / d`` (the Gaussian MLE of a global factor); the others
    minimise the mean NLL with L-BFGS from the ``scale`` solution.
    """
    errors = np.asarray(errors, dtype=np.float64)
    covs = np.asarray(covs, dtype=np.float64)
    n, d = errors.shape
    if n < 2:
        raise ValueError(f"need at least 2 samples to fit a recalibration, got {n}")
    s = float(nees(errors, covs).mean() / d)
    if kind == "scale":
        return Recalibration("scale", (s,))
    if kind == "per_axis":
        P = np.linalg.inv(covs)

        def f(a: np.ndarray) -> tuple[float, np.ndarray]:
            u = errors * np.exp(-a)
            Pu = np.einsum("nij,nj->ni", P, u)
            val = 0.5 * np.mean(np.einsum("ni,ni->n", u, Pu)) + a.sum()
            return float(val), -np.mean(u * Pu, axis=0) + 1.0

        res = optimize.minimize(f, np.full(d, 0.5 * np.log(s)), jac=True, method="L-BFGS-B")
        return Recalibration("per_axis", tuple(float(x) for x in res.x))
    if kind == "log_affine":
        lam, V = np.linalg.eigh(covs)
        w2 = np.einsum("nji,nj->ni", V, errors) ** 2
        loglam = np.log(lam)
        sum_loglam = loglam.sum(axis=1)

        def g(x: np.ndarray) -> tuple[float, np.ndarray]:
            alpha, beta = x
            q = w2 * np.exp(-alpha * loglam)
            S = q.sum(axis=1)
            val = 0.5 * np.mean(np.exp(-beta) * S + d * beta + alpha * sum_loglam)
            da = 0.5 * np.mean(-np.exp(-beta) * (q * loglam).sum(axis=1) + sum_loglam)
            db = 0.5 * np.mean(-np.exp(-beta) * S + d)
            return float(val), np.array([da, db])

        res = optimize.minimize(g, np.array([1.0, np.log(s)]), jac=True, method="L-BFGS-B")
        return Recalibration("log_affine", (float(res.x[0]), float(res.x[1])))
    raise ValueError(f"unknown recalibration kind {kind!r}; choose scale, per_axis or log_affine")
