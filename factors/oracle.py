"""Oracle relative-pose source for tests and studies: ground truth plus noise from a known covariance.

The measurement is ``T_meas = T_true Exp(d)``, ``d ~ N(0, diag(s_r^2 I3, s_t^2 I3))`` (GTSAM order), so
the ``BetweenFactorPose3`` error at the truth is ``-d``: exactly the covariance the factor is given.
"""
from __future__ import annotations

import numpy as np

from hybrid_tio.core.conventions import ns_to_s, relative_pose, se3_exp
from hybrid_tio.core.errors import ConfigError
from hybrid_tio.core.relpose import RelativePose
from hybrid_tio.core.trajectory import Trajectory, interpolate_poses


def parse_oracle_sigmas(text: str) -> tuple[float, float]:
    """``"sigma_rot_rad,sigma_trans_m"`` -> (sigma_rot, sigma_trans); both must be positive and finite."""
    try:
        r, t = (float(x) for x in str(text).split(","))
    except ValueError:
        raise ConfigError(f"oracle sigmas must be 'sigma_rot_rad,sigma_trans_m', got {text!r}") from None
    if not (np.isfinite(r) and np.isfinite(t) and r > 0 and t > 0):
        raise ConfigError(f"oracle sigmas must be positive and finite, got {text!r}")
    return r, t


def oracle_relative_poses(gt: Trajectory, stamps_ns: np.ndarray, sigma_rot: float, sigma_trans: float,
                          rng: np.random.Generator) -> list[RelativePose]:
    """Noisy body relative poses between consecutive ``stamps_ns`` (those inside the ground truth's span)."""
    t = np.asarray(stamps_ns, dtype=np.int64)
    ts = ns_to_s(t)
    keep = (ts >= gt.stamps_s[0] - 1e-9) & (ts <= gt.stamps_s[-1] + 1e-9)
    t, ts = t[keep], ts[keep]
    if len(t) < 2:
        return []
    poses = interpolate_poses(gt, ts)
    cov = np.diag([sigma_rot**2] * 3 + [sigma_trans**2] * 3)
    noise = rng.standard_normal((len(t) - 1, 6)) * np.sqrt(np.diag(cov))
    return [
        RelativePose(int(t[k]), int(t[k + 1]), relative_pose(poses[k], poses[k + 1]) @ se3_exp(noise[k]), cov.copy())
        for k in range(len(t) - 1)
    ]
