"""Trajectories with known shape for metric tests: a non-degenerate curve, noisy copies, a fixed similarity."""
from __future__ import annotations

import numpy as np

from hybrid_tio.core.conventions import R_from_euler, make_T, se3_exp
from hybrid_tio.core.trajectory import Trajectory
from hybrid_tio.eval.metrics import Alignment

SIMILARITY = Alignment(R_from_euler(np.array([0.3, -0.2, 1.1])), np.array([5.0, -2.0, 0.7]), 1.7)
"""A similarity transform (rotation, translation in m, scale 1.7) far from the identity."""


def figure_eight(n: int = 120, rate: float = 10.0, t0: float = 100.0) -> Trajectory:
    """A 3-D figure-of-eight (m) with changing attitude, ``n`` poses at ``rate`` Hz from ``t0`` s;
    non-degenerate for SE(3) and Sim(3) alignment."""
    t = t0 + np.arange(n) / rate
    u = (t - t0) * 0.4
    p = np.stack([3 * np.sin(u), 1.5 * np.sin(2 * u), 0.3 * np.cos(0.7 * u)], axis=1)
    poses = [make_T(R_from_euler(np.array([0.1 * np.sin(a), 0.05 * np.cos(a), a])), x)
             for a, x in zip(u, p, strict=True)]
    return Trajectory(t, np.array(poses))


def perturbed(traj: Trajectory, sigma_t: float, sigma_r: float, rng: np.random.Generator) -> Trajectory:
    """``traj`` with each pose right-multiplied by Exp of Gaussian noise: ``sigma_r`` rad, ``sigma_t`` m."""
    poses = np.array([T @ se3_exp(np.concatenate([sigma_r * rng.standard_normal(3), sigma_t * rng.standard_normal(3)]))
                      for T in traj.poses])
    return Trajectory(traj.stamps_s.copy(), poses)
