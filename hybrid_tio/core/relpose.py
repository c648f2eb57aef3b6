"""Relative-pose measurements: what every measurement source yields and ``measurements.csv`` stores.

``measurements.csv`` columns: ``t0_ns,t1_ns,rx,ry,rz,tx,ty,tz`` then the 21 row-major upper-triangle
entries of the 6x6 covariance. The pose is the body motion ``T_body(t0)^-1 T_body(t1)``; rotation
is a rotation vector (rad), translation in m; the covariance is in GTSAM's tangent space at that
pose, order [rotation, translation], so ``BetweenFactorPose3`` uses it as is.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hybrid_tio.core import atomic
from hybrid_tio.core.conventions import adjoint, inv_T, make_T, so3_exp, so3_log
from hybrid_tio.core.errors import DataError

MEASUREMENTS_HEADER = "t0_ns,t1_ns,rx,ry,rz,tx,ty,tz," + ",".join(f"c{i}{j}" for i in range(6) for j in range(i, 6))
_IU = np.triu_indices(6)


@dataclass
class RelativePose:
    """Body motion between two times with its covariance (GTSAM order, tangent at ``T``)."""

    t0_ns: int
    t1_ns: int
    T: np.ndarray
    cov: np.ndarray


def cov_to_upper(cov: np.ndarray) -> np.ndarray:
    """6x6 symmetric -> 21 row-major upper-triangle entries."""
    return np.asarray(cov)[_IU]


def upper_to_cov(v: np.ndarray) -> np.ndarray:
    """21 row-major upper-triangle entries -> symmetric 6x6."""
    C = np.zeros((6, 6))
    C[_IU] = v
    return C + np.triu(C, 1).T


def is_positive_definite(cov: np.ndarray) -> bool:
    """True when ``cov`` is finite, symmetric and has a Cholesky factor."""
    if not np.all(np.isfinite(cov)) or not np.allclose(cov, cov.T, rtol=1e-6, atol=1e-12):
        return False
    try:
        np.linalg.cholesky(cov)
    except np.linalg.LinAlgError:
        return False
    return True


def compose(a: RelativePose, b: RelativePose) -> RelativePose:
    """The motion over ``a`` then ``b`` (``a.t1_ns == b.t0_ns``): ``T = T_a T_b``, with the first-order covariance
    of independent errors, ``Ad(T_b^-1) C_a Ad(T_b^-1)^T + C_b`` (right perturbations ``T Exp(xi)``, GTSAM order:
    the Jacobians of ``Pose3.compose``)."""
    if a.t1_ns != b.t0_ns:
        raise ValueError(f"relative poses do not chain: {a.t0_ns}-{a.t1_ns} ns then {b.t0_ns}-{b.t1_ns} ns")
    A = adjoint(inv_T(b.T))
    return RelativePose(a.t0_ns, b.t1_ns, a.T @ b.T, A @ a.cov @ A.T + b.cov)


def compose_runs(meas: list[RelativePose], n: int) -> list[RelativePose]:
    """Every ``n`` consecutive relative poses that chain (each starts where the one before ends) composed into one
    (``compose``), in order. A run of chained poses is cut into groups of ``n`` from its start; a break in the chain
    (a dropped or gated pair, a gap) ends a group early, so no motion is lost or counted twice."""
    if n < 1:
        raise ValueError(f"compose_runs needs n >= 1, got {n}")
    out: list[RelativePose] = []
    count = 0
    for m in meas:
        if count and count < n and out[-1].t1_ns == m.t0_ns:
            out[-1] = compose(out[-1], m)
            count += 1
        else:
            out.append(m)
            count = 1
    return out


def write_measurements(path: str | Path, meas: list[RelativePose]) -> None:
    """Write ``measurements.csv`` atomically."""
    lines = [MEASUREMENTS_HEADER]
    for m in meas:
        r = so3_log(m.T[:3, :3])
        vals = list(r) + list(m.T[:3, 3]) + list(cov_to_upper(m.cov))
        lines.append(f"{m.t0_ns},{m.t1_ns}," + ",".join(f"{v:.10g}" for v in vals))
    atomic.write_text(path, "\n".join(lines) + "\n")


def read_measurements(path: str | Path) -> tuple[list[RelativePose], list[str]]:
    """Read ``measurements.csv``. Rows with NaN, t1 <= t0 or a non-PD covariance are skipped and
    reported (second return value); a structurally broken file raises ``DataError``."""
    path = Path(path)
    if not path.is_file():
        raise DataError(path, "file not found")
    out: list[RelativePose] = []
    skipped: list[str] = []
    for lineno, raw in enumerate(path.read_text().splitlines(), start=1):
        s = raw.strip()
        if not s or s.startswith("t0_ns") or s.startswith("#"):
            continue
        parts = s.split(",")
        if len(parts) != 29:
            raise DataError(path, f"expected 29 columns, got {len(parts)}", line=lineno)
        try:
            t0, t1 = int(parts[0]), int(parts[1])
            v = np.array([float(p) for p in parts[2:]])
        except ValueError:
            raise DataError(path, "unparsable row", line=lineno) from None
        if not np.all(np.isfinite(v)):
            skipped.append(f"{path}:{lineno} (t0={t0} ns): NaN in measurement, skipped")
            continue
        if t1 <= t0:
            skipped.append(f"{path}:{lineno} (t0={t0} ns): t1 <= t0, skipped")
            continue
        cov = upper_to_cov(v[6:])
        if not is_positive_definite(cov):
            skipped.append(f"{path}:{lineno} (t0={t0} ns): covariance not positive definite, skipped")
            continue
        out.append(RelativePose(t0, t1, make_T(so3_exp(v[0:3]), v[3:6]), cov))
    return out, skipped
