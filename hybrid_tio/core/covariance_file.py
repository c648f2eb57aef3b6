"""``covariance.csv``: per keyframe, ``t_s``, the 6x6 pose marginal (36 entries, row-major, GTSAM order
[rotation, translation], tangent at the pose) and the 3x3 velocity marginal (9 entries)."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from hybrid_tio.core import atomic
from hybrid_tio.core.errors import DataError

COVARIANCE_COLUMNS = 1 + 36 + 9
"""t_s, 36 pose entries, 9 velocity entries."""


def write_covariance_csv(path: str | Path, stamps: np.ndarray, pose_cov: np.ndarray, vel_cov: np.ndarray) -> None:
    """``covariance.csv``: t_s, 36 pose-covariance entries (row-major, GTSAM order), 9 velocity entries."""
    header = ("t_s," + ",".join(f"P{i}{j}" for i in range(6) for j in range(6)) + ","
              + ",".join(f"V{i}{j}" for i in range(3) for j in range(3)))
    rows = [header]
    for t, P, V in zip(stamps, pose_cov, vel_cov):
        rows.append(f"{t:.9f}," + ",".join(f"{x:.10g}" for x in np.ravel(P)) + ","
                    + ",".join(f"{x:.10g}" for x in np.ravel(V)))
    atomic.write_text(path, "\n".join(rows) + "\n")


def read_covariance_csv(path: str | Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``covariance.csv`` -> (stamps_s (N,), pose covariances (N,6,6) GTSAM order [rot, trans],
    velocity covariances (N,3,3)). Malformed rows raise ``DataError`` naming the line."""
    path = Path(path)
    if not path.is_file():
        raise DataError(path, "file not found")
    rows = []
    for lineno, raw in enumerate(path.read_text().splitlines(), start=1):
        s = raw.strip()
        if not s or s.startswith("t_s") or s.startswith("#"):
            continue
        parts = s.split(",")
        if len(parts) != COVARIANCE_COLUMNS:
            raise DataError(path, f"expected {COVARIANCE_COLUMNS} columns, got {len(parts)}", line=lineno)
        try:
            v = np.array([float(x) for x in parts])
        except ValueError:
            raise DataError(path, "unparsable row", line=lineno) from None
        if not np.all(np.isfinite(v)):
            raise DataError(path, "NaN or infinite value", line=lineno)
        rows.append(v)
    a = np.array(rows).reshape(-1, COVARIANCE_COLUMNS)
    return a[:, 0], a[:, 1:37].reshape(-1, 6, 6), a[:, 37:].reshape(-1, 3, 3)
