"""Learned 6x6 relative-pose covariance: Cholesky parametrisation and conversion to GTSAM's tangent.

Network space: the label vector ``y = [t (m), euler (rad)]`` of the thermal camera's relative pose
``T_c0_c1`` (conventions: Euler ``[roll, pitch, yaw]`` with ``R = Rz Ry Rx``). The head predicts
``Sigma_y = L L^T`` with L lower-triangular, 21 numbers: 6 log-diagonal entries softly clamped to
``[log_sigma_min, log_sigma_max]`` (so Sigma can never become singular or infinite) and 15 free
off-diagonal entries, row-major over the strict lower triangle.
"""

from __future__ import annotations

import numpy as np
import torch

from hybrid_tio.core.conventions import conjugate_covariance, cov_tr_to_rt, euler_rate_jacobian

_ROWS, _COLS = np.tril_indices(6, -1)


def _placement() -> torch.Tensor:
    """Index into [diag (6), strict lower (15), 0] for each of the 36 row-major entries of L."""
    idx = np.full(36, 21)
    idx[np.arange(6) * 7] = np.arange(6)
    idx[_ROWS * 6 + _COLS] = 6 + np.arange(15)
    return torch.as_tensor(idx, dtype=torch.long)


_PLACE = _placement()


def cholesky_from_params(params: torch.Tensor, log_min: float, log_max: float) -> tuple[torch.Tensor, torch.Tensor]:
    """(..., 21) head outputs -> (L (..., 6, 6), log-diagonal (..., 6)).

    ``log L_ii = log_min + (log_max - log_min) * sigmoid(p_i)``: smooth, bounded at both ends.
    """
    log_diag = log_min + (log_max - log_min) * torch.sigmoid(params[..., :6])
    values = torch.cat([torch.exp(log_diag), params[..., 6:21], torch.zeros_like(params[..., :1])], dim=-1)
    L = values.index_select(-1, _PLACE.to(params.device)).unflatten(-1, (6, 6))  # a gather: exports to ONNX
    return L, log_diag


def cov_from_cholesky(L: torch.Tensor) -> torch.Tensor:
    """``Sigma = L L^T``."""
    return L @ L.transpose(-1, -2)


def label_cov_to_gtsam(cov_y: np.ndarray, T_rel_cam: np.ndarray, rpy: np.ndarray, T_body_cam: np.ndarray) -> np.ndarray:
    """Covariance over ``y = [t, euler]`` of the camera motion -> GTSAM covariance of the body motion.

    With GTSAM's right perturbation ``T = T_hat Exp([w, u])``: ``t = t_hat + R u`` and
    ``euler = euler_hat + J w`` (J = ``euler_rate_jacobian``), so ``[u, w] = M y`` with
    ``M = diag(R^T, J^-1)``. The result is permuted to [rotation, translation] and moved to the body
    frame by the adjoint of ``T_body_cam`` (``conjugate_covariance``).
    """
    M = np.zeros((6, 6))
    M[:3, :3] = T_rel_cam[:3, :3].T
    M[3:, 3:] = np.linalg.inv(euler_rate_jacobian(rpy))
    cov_tr = M @ cov_y @ M.T
    cov = conjugate_covariance(cov_tr_to_rt(cov_tr), T_body_cam)
    return 0.5 * (cov + cov.T)
