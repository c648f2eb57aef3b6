"""Camera translation-direction factor: the direction in which camera keyframe ``c1`` lies seen from ``c0``, a
unit vector ``d`` in ``c0``'s frame (OpenCV: x right, y down, z forward), against two body poses ``X0, X1``
(``T_world_body``) through the camera extrinsic ``T_body_cam``.

Up to scale, this is what two calibrated views tell about translation once the rotation is known (the front end's
2-point RANSAC takes it from the gyro, ``factors/direction_frontend.py``): two degrees of freedom, no depth, no
landmark. The predicted direction is ``u = t / |t|`` with
``t = R_bc^T (R_0^T (p_1 + R_1 p_bc - p_0) - p_bc)``, the camera's translation ``c0 -> c1`` in ``c0``.
The error is the sphere's log map at ``d``: ``e = theta y / |y|`` with ``y = B^T u``, ``theta = atan2(|y|, d . u)``
the angle between ``u`` and ``d`` (2-dof, rad), ``B`` (3x2) an orthonormal basis of the plane orthogonal to ``d``.
Unlike ``B^T u`` alone it does not vanish at ``u = -d``: a path that reverses its motion costs the most, not nothing.

Jacobians (GTSAM right perturbation ``X Exp([w, v])``: ``p -> p + R v``, ``R -> R Exp(w)``), with
``q = p_1 + R_1 p_bc - p_0`` (world): ``dt/dw_0 = R_bc^T [R_0^T q]x``, ``dt/dv_0 = -R_bc^T``,
``dt/dw_1 = -R_bc^T R_0^T R_1 [p_bc]x``, ``dt/dv_1 = R_bc^T R_0^T R_1``; ``du/dt = (I - u u^T) / |t|``;
with ``s = |y|``, ``c = d . u`` (``s^2 + c^2 = 1``), ``g = theta / s``:
``de/du = g B^T + y ((c s - theta) / s^3 y^T B^T - d^T)``.
"""
from __future__ import annotations

import gtsam
import numpy as np

from hybrid_tio.core.conventions import ROT, TRANS, skew
from hybrid_tio.factors.noise_models import gaussian_noise


def tangent_basis(d: np.ndarray) -> np.ndarray:
    """An orthonormal basis (3x2) of the plane orthogonal to the unit vector ``d`` (columns ``b1 = d x a / |.|``,
    ``b2 = d x b1``, ``a`` the world axis least aligned with ``d``: continuous away from that switch)."""
    d = np.asarray(d, float)
    a = np.eye(3)[int(np.argmin(np.abs(d)))]
    b1 = np.cross(d, a)
    b1 /= np.linalg.norm(b1)
    return np.stack([b1, np.cross(d, b1)], axis=1)


def camera_translation(T0: np.ndarray, T1: np.ndarray,
                       T_body_cam: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The camera's translation ``c0 -> c1`` in ``c0`` (m) for body poses ``T0, T1`` (``T_world_body``, 4x4) and
    its Jacobians (3x6 each) with respect to ``T0`` and ``T1`` (GTSAM tangent [rotation, translation])."""
    R0, p0, R1, p1 = T0[:3, :3], T0[:3, 3], T1[:3, :3], T1[:3, 3]
    R_bc, p_bc = T_body_cam[:3, :3], T_body_cam[:3, 3]
    q = p1 + R1 @ p_bc - p0
    t = R_bc.T @ (R0.T @ q - p_bc)
    J0, J1 = np.zeros((3, 6)), np.zeros((3, 6))
    J0[:, ROT], J0[:, TRANS] = R_bc.T @ skew(R0.T @ q), -R_bc.T
    R01 = R_bc.T @ R0.T @ R1
    J1[:, ROT], J1[:, TRANS] = -R01 @ skew(p_bc), R01
    return t, J0, J1


def sphere_log(u: np.ndarray, d: np.ndarray, B: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The log map at unit ``d`` of unit ``u`` in ``B``'s coordinates (2,), rad, and its Jacobian (2x3) in ``u``."""
    y = B.T @ u
    s, c = float(np.linalg.norm(y)), float(d @ u)
    if s < 1e-6:  # at d (the series limits g -> 1, (c s - theta) / s^3 -> -2/3), or at -d (no direction: push away)
        if c > 0:
            return y, B.T - np.outer(y, (2.0 / 3.0) * (y @ B.T) + d)
        return np.array([np.pi, 0.0]), np.zeros((2, 3))
    theta = float(np.arctan2(s, c))
    g = theta / s
    return g * y, g * B.T + np.outer(y, (c * s - theta) / s**3 * (y @ B.T) - d)


def direction_error(T0: np.ndarray, T1: np.ndarray, T_body_cam: np.ndarray,
                    B: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The angle error ``e`` (2,), rad, of the predicted direction against ``d = B[:, 0] x B[:, 1]`` (module doc)
    and its Jacobians (2x6) with respect to ``T0`` and ``T1``."""
    t, J0, J1 = camera_translation(T0, T1, T_body_cam)
    n = max(float(np.linalg.norm(t)), 1e-12)
    u = t / n
    e, De = sphere_log(u, np.cross(B[:, 0], B[:, 1]), B)
    D = De @ (np.eye(3) - np.outer(u, u)) / n
    return e, D @ J0, D @ J1


def direction_factor(key0: int, key1: int, d: np.ndarray, cov: np.ndarray, T_body_cam: np.ndarray,
                     huber_k: float | None) -> gtsam.CustomFactor:
    """The factor on body poses ``key0, key1`` for the measured unit direction ``d`` (camera ``c0``), with ``cov``
    (2x2, in ``tangent_basis(d)``'s coordinates, rad^2) and a Huber kernel of width ``huber_k`` (None: Gaussian)."""
    d = np.asarray(d, float) / np.linalg.norm(d)
    B = tangent_basis(d)
    T_bc = np.asarray(T_body_cam, float)

    def evaluate(this: gtsam.CustomFactor, values: gtsam.Values, H: list[np.ndarray] | None) -> np.ndarray:
        k0, k1 = this.keys()
        e, J0, J1 = direction_error(values.atPose3(k0).matrix(), values.atPose3(k1).matrix(), T_bc, B)
        if H is not None:
            H[0], H[1] = J0, J1
        return e

    return gtsam.CustomFactor(gaussian_noise(cov, huber_k), [key0, key1], evaluate)
