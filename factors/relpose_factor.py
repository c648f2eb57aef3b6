"""The learned relative-pose factor: a ``BetweenFactorPose3`` between the body poses of two keyframes.

A sensor (thermal camera, OpenCV frame) relative pose ``T_c0_c1`` and its covariance are mapped to
the body through ``T_body_sensor`` (conjugation and adjoint, ``hybrid_tio.core.conventions``); the
covariance is in GTSAM's tangent order [rotation (rad), translation (m)] at the measured pose, so the
factor error is ``Logmap(T_meas^-1 X_i^-1 X_j)``.
"""
from __future__ import annotations

import gtsam
import numpy as np

from hybrid_tio.core.conventions import conjugate_covariance, conjugate_relative_pose, cov_tr_to_rt, se3_log
from hybrid_tio.core.relpose import RelativePose
from hybrid_tio.factors.graph_config import RelPoseConfig


def sensor_to_body(rel: RelativePose, T_body_sensor: np.ndarray, *, order: str = "rt") -> RelativePose:
    """A sensor-frame relative pose -> the body's, covariance conjugated by the adjoint.

    ``order`` is the covariance's tangent order: ``rt`` (GTSAM) or ``tr`` (network [translation, rotation]).
    """
    if order not in ("rt", "tr"):
        raise ValueError(f"order must be 'rt' or 'tr', got {order!r}")
    cov = cov_tr_to_rt(rel.cov) if order == "tr" else rel.cov
    return RelativePose(rel.t0_ns, rel.t1_ns, conjugate_relative_pose(rel.T, T_body_sensor),
                        conjugate_covariance(cov, T_body_sensor))


def condition_covariance(cov: np.ndarray, cfg: RelPoseConfig) -> np.ndarray:
    """Scale by ``cfg.cov_scale``, symmetrise, and floor the eigenvalues at the smaller sigma floor squared."""
    c = 0.5 * (cov + cov.T) * cfg.cov_scale
    floor = min(cfg.min_sigma_rot, cfg.min_sigma_trans) ** 2
    w, V = np.linalg.eigh(c)
    if w.min() >= floor:
        return c
    return (V * np.maximum(w, floor)) @ V.T


def noise_model(cov: np.ndarray, cfg: RelPoseConfig) -> gtsam.noiseModel.Base:
    """Gaussian noise from a (conditioned) 6x6 covariance, wrapped in the configured robust kernel."""
    gauss = gtsam.noiseModel.Gaussian.Covariance(cov)
    if cfg.robust == "none":
        return gauss
    kernel = {"huber": gtsam.noiseModel.mEstimator.Huber, "cauchy": gtsam.noiseModel.mEstimator.Cauchy}[cfg.robust]
    return gtsam.noiseModel.Robust.Create(kernel.Create(cfg.robust_k), gauss)


def make_relpose_factor(key_i: int, key_j: int, rel: RelativePose, cfg: RelPoseConfig) -> gtsam.BetweenFactorPose3:
    """``BetweenFactorPose3(X_i, X_j, T, noise)`` from a body relative pose (GTSAM-order covariance)."""
    return gtsam.BetweenFactorPose3(key_i, key_j, gtsam.Pose3(rel.T),
                                    noise_model(condition_covariance(rel.cov, cfg), cfg))


def mahalanobis(rel: RelativePose, T_pred: np.ndarray, cfg: RelPoseConfig,
                pred_cov: np.ndarray | None = None) -> float:
    """Squared Mahalanobis distance of the factor error at a predicted relative pose ``T_pred`` (6 dof),
    against the (conditioned) measurement covariance plus ``pred_cov``, the prediction's (6x6, right
    tangent at ``T_pred``): with ``T_true = T_meas Exp(n)`` and ``T_pred = T_true Exp(p)`` the error is
    ``n + p`` to first order."""
    e = se3_log(np.linalg.solve(rel.T, T_pred))
    S = condition_covariance(rel.cov, cfg) + (pred_cov if pred_cov is not None else 0.0)
    return float(e @ np.linalg.solve(S, e))
