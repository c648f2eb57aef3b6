"""Trajectories of body poses in the world, and TUM-format I/O (``t tx ty tz qx qy qz qw``, t in s)."""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from hybrid_tio.core import atomic
from hybrid_tio.core.conventions import R_from_quat_xyzw, make_T, quat_xyzw_from_R
from hybrid_tio.core.errors import DataError


@dataclass
class Trajectory:
    """Time-stamped poses ``T_world_body``.

    Attributes:
        stamps_s: (N,) float64 seconds, strictly increasing.
        poses: (N, 4, 4) float64 homogeneous transforms ``T_world_body``.
        covariances: optional (N, 6, 6) pose marginals in GTSAM order [rot, trans] (tangent at the pose).
        lost: list of ``(t_start_s, t_end_s)`` intervals where the estimator reported itself lost.
    """

    stamps_s: np.ndarray
    poses: np.ndarray
    covariances: np.ndarray | None = None
    lost: list[tuple[float, float]] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.stamps_s = np.asarray(self.stamps_s, dtype=np.float64).reshape(-1)
        self.poses = np.asarray(self.poses, dtype=np.float64).reshape(-1, 4, 4)
        if len(self.stamps_s) != len(self.poses):
            raise ValueError(f"{len(self.stamps_s)} stamps but {len(self.poses)} poses")

    def __len__(self) -> int:
        return len(self.stamps_s)

    @property
    def positions(self) -> np.ndarray:
        """(N, 3) positions of the body in the world, m."""
        return self.poses[:, :3, 3]

    def path_length(self) -> float:
        """Sum of distances between consecutive positions, m."""
        if len(self) < 2:
            return 0.0
        return float(np.linalg.norm(np.diff(self.positions, axis=0), axis=1).sum())


def read_tum(path: str | Path) -> Trajectory:
    """Read a TUM file. Raises ``DataError`` naming the line for malformed or non-monotonic rows."""
    path = Path(path)
    if not path.is_file():
        raise DataError(path, "file not found")
    rows, linenos = [], []
    for lineno, raw in enumerate(path.read_text(encoding="utf-8-sig").splitlines(), start=1):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        parts = line.replace(",", " ").split()
        if len(parts) != 8:
            raise DataError(path, f"expected 8 columns 't tx ty tz qx qy qz qw', got {len(parts)}", line=lineno)
        rows.append(parts)
        linenos.append(lineno)
    if not rows:
        raise DataError(path, "no poses")
    try:
        vals = np.array(rows, dtype=np.float64)
    except ValueError:  # name the first row that does not parse
        for parts, lineno in zip(rows, linenos):
            try:
                [float(p) for p in parts]
            except ValueError as exc:
                raise DataError(path, f"not a number: {exc}", line=lineno) from None
        raise
    bad = ~np.isfinite(vals).all(axis=1)
    if bad.any():
        raise DataError(path, "NaN or infinite value", line=linenos[int(np.argmax(bad))])
    qnorm = np.linalg.norm(vals[:, 4:8], axis=1)
    bad = np.abs(qnorm - 1.0) > 1e-3
    if bad.any():
        i = int(np.argmax(bad))
        raise DataError(path, f"quaternion norm {qnorm[i]:.4f} is not 1", line=linenos[i])
    bad = np.diff(vals[:, 0]) <= 0
    if bad.any():
        i = int(np.argmax(bad)) + 1
        raise DataError(path, f"timestamp {vals[i, 0]} not after {vals[i - 1, 0]}", line=linenos[i])
    return Trajectory(vals[:, 0].copy(), make_T(R_from_quat_xyzw(vals[:, 4:8]), vals[:, 1:4]))


def format_tum(traj: Trajectory) -> str:
    """TUM text for a trajectory (9 decimals for time, 6 for positions, 9 for quaternions)."""
    lines = ["# t tx ty tz qx qy qz qw"]
    for t, T in zip(traj.stamps_s, traj.poses):
        q = quat_xyzw_from_R(T[:3, :3])
        p = T[:3, 3]
        lines.append(f"{t:.9f} {p[0]:.6f} {p[1]:.6f} {p[2]:.6f} {q[0]:.9f} {q[1]:.9f} {q[2]:.9f} {q[3]:.9f}")
    return "\n".join(lines) + "\n"


def write_tum(path: str | Path, traj: Trajectory) -> None:
    """Write a trajectory as TUM, atomically."""
    atomic.write_text(path, format_tum(traj))


def interpolate_poses(traj: Trajectory, t_s: np.ndarray) -> np.ndarray:
    """Poses at times ``t_s`` (inside the trajectory's span): linear position, SLERP rotation."""
    from hybrid_tio.core.conventions import so3_exp, so3_log

    t_s = np.asarray(t_s, dtype=np.float64)
    if np.any(t_s < traj.stamps_s[0] - 1e-9) or np.any(t_s > traj.stamps_s[-1] + 1e-9):
        raise ValueError("interpolation time outside the trajectory")
    idx = np.clip(np.searchsorted(traj.stamps_s, t_s, side="right") - 1, 0, len(traj) - 2)
    out = np.empty((len(t_s), 4, 4))
    for k, (i, t) in enumerate(zip(idx, t_s)):
        t0, t1 = traj.stamps_s[i], traj.stamps_s[i + 1]
        a = 0.0 if t1 == t0 else (t - t0) / (t1 - t0)
        T0, T1 = traj.poses[i], traj.poses[i + 1]
        R = T0[:3, :3] @ so3_exp(a * so3_log(T0[:3, :3].T @ T1[:3, :3]))
        out[k] = make_T(R, (1 - a) * T0[:3, 3] + a * T1[:3, 3])
    return out
