"""Body-foot separation factors: the stance foot's position ``f`` (world, m) against the body pose ``X``.

Anchor centre (where the stance foot sits relative to the body): ``c(X) = t + P_h R o - [0, 0, h]``, with ``t, R``
the body position and rotation, ``o = [o_x, o_y, 0]`` the foot's mean horizontal offset along the body's axes,
``P_h = diag(1, 1, 0)`` (the offset stays horizontal whatever the body's tilt) and ``h`` the body's height above the
stance foot. The separation is ``d = f - c(X)``.

- ``anchor``: the Gaussian ``e = d`` (3-dof; sigmas from the truth's spread, ``benchmarks/foot_separation.py``);
- ``bound``: the range constraint of the dual foot-mounted INS literature, ``e = max(0, |d| - r_max)`` (1-dof):
  zero inside the ball of radius ``r_max``, growing linearly outside.

Between two foot points, ``displacement``: ``e = f_j - f_i - Rz(psi) d`` (3-dof), the foot ZUPT-INS displacement
``d`` (its own frame) rotated into the world by that frame's heading ``psi``, a ``Rot2`` state of the graph: the
ZUPT-INS yaw drifts (the foot gyro's z bias is unobservable to it), so its heading is estimated with the body's
states, not fed in as a measurement. ``de/df_j = I``, ``de/df_i = -I``, ``de/dpsi = -Rz(psi) [-d_y, d_x, 0]``.

Jacobians (GTSAM right perturbation ``X Exp([w, v])``: ``t -> t + R v``, ``R -> R Exp(w)``):
``dd/df = I``, ``dd/dw = P_h R [o]x``, ``dd/dv = -R``; for the bound ``de/d. = (d / |d|)^T dd/d.`` outside, 0 inside.
"""
from __future__ import annotations

from collections.abc import Callable

import gtsam
import numpy as np

from hybrid_tio.core.conventions import ROT, TRANS, skew
from hybrid_tio.factors.noise_models import gaussian_noise

P_H = np.diag([1.0, 1.0, 0.0])
"""Projection onto the horizontal plane (world)."""


def separation(T_world_body: np.ndarray, foot: np.ndarray, offset_xy: np.ndarray,
               height: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``d = f - c(X)`` (m) and its Jacobians with respect to the body pose (3x6, GTSAM tangent) and the foot (3x3)."""
    R, t = T_world_body[:3, :3], T_world_body[:3, 3]
    o = np.array([offset_xy[0], offset_xy[1], 0.0])
    d = np.asarray(foot, float) - (t + P_H @ R @ o - np.array([0.0, 0.0, height]))
    H_x = np.zeros((3, 6))
    H_x[:, ROT] = P_H @ R @ skew(o)
    H_x[:, TRANS] = -R
    return d, H_x, np.eye(3)


def bound_error(d: np.ndarray, r_max: float) -> tuple[float, np.ndarray]:
    """``max(0, |d| - r_max)`` (m) and its gradient with respect to ``d`` (zero inside the ball)."""
    n = float(np.linalg.norm(d))
    if n <= r_max:
        return 0.0, np.zeros(3)
    return n - r_max, d / n


def _custom(noise: gtsam.noiseModel.Base, body_key: int, foot_key: int,
            error: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]],
            offset_xy: np.ndarray, height: float) -> gtsam.CustomFactor:
    """A ``CustomFactor`` on (body pose, foot point) from ``error(d) -> (e, de/dd)``; fills ``H`` in place."""

    def evaluate(this: gtsam.CustomFactor, values: gtsam.Values, H: list[np.ndarray] | None) -> np.ndarray:
        X = values.atPose3(this.keys()[0]).matrix()
        f = values.atPoint3(this.keys()[1])
        d, H_x, H_f = separation(X, f, offset_xy, height)
        e, J = error(d)
        if H is not None:
            H[0] = J @ H_x
            H[1] = J @ H_f
        return e

    return gtsam.CustomFactor(noise, [body_key, foot_key], evaluate)


def anchor_factor(body_key: int, foot_key: int, offset_xy: np.ndarray, height: float,
                  sigmas: np.ndarray) -> gtsam.CustomFactor:
    """Gaussian separation ``f - c(X)`` with per-axis ``sigmas`` (m, world x, y, z)."""
    return _custom(gtsam.noiseModel.Diagonal.Sigmas(np.asarray(sigmas, float)), body_key, foot_key,
                   lambda d: (d, np.eye(3)), offset_xy, height)


def bound_factor(body_key: int, foot_key: int, offset_xy: np.ndarray, height: float, r_max: float,
                 sigma: float) -> gtsam.CustomFactor:
    """Range bound ``max(0, |f - c(X)| - r_max)`` with ``sigma`` (m) on the excess."""

    def error(d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        e, g = bound_error(d, r_max)
        return np.array([e]), g[None, :]

    return _custom(gtsam.noiseModel.Isotropic.Sigma(1, sigma), body_key, foot_key, error, offset_xy, height)


def displacement_error(f_i: np.ndarray, f_j: np.ndarray, psi: float,
                       d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``e = f_j - f_i - Rz(psi) d`` (m) and its Jacobian with respect to ``psi`` (3x1, rad -> m)."""
    c, s = np.cos(psi), np.sin(psi)
    Rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    e = np.asarray(f_j, float) - np.asarray(f_i, float) - Rz @ d
    return e, -(Rz @ np.array([-d[1], d[0], 0.0]))[:, None]


def displacement_factor(foot_i: int, foot_j: int, heading_key: int, d: np.ndarray,
                        cov: np.ndarray, huber_k: float | None = None) -> gtsam.CustomFactor:
    """The ZUPT-INS displacement ``d`` (its frame, m) between foot points ``foot_i`` and ``foot_j`` under the heading
    ``heading_key`` (``Rot2``, world from ZUPT-INS frame), with world covariance ``cov`` (m^2) and a Huber kernel of
    width ``huber_k`` on the whitened error (None: Gaussian)."""
    d = np.asarray(d, float)

    def evaluate(this: gtsam.CustomFactor, values: gtsam.Values, H: list[np.ndarray] | None) -> np.ndarray:
        keys = this.keys()
        e, J_psi = displacement_error(values.atPoint3(keys[0]), values.atPoint3(keys[1]),
                                      values.atRot2(keys[2]).theta(), d)
        if H is not None:
            H[0], H[1], H[2] = -np.eye(3), np.eye(3), J_psi
        return e

    return gtsam.CustomFactor(gaussian_noise(cov, huber_k), [foot_i, foot_j, heading_key], evaluate)
