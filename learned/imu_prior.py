"""The IMU skip's weights as a closed-form linear prior: ridge regression from the normalised IMU window to the
pair label, fitted on the training split before the odometry stage and then frozen.

Trained by the optimiser instead, the skip collapsed: RMSProp normalises each weight's step, so once the skip's
gradient fell to noise its 140 weights random-walked (validation rotation of the skip alone: 24-48 deg RMSE per
axis after 15 epochs) and its gate closed (median 0). A frozen least-squares map cannot drift; only the gate and
the deep path learn around it.
"""
from __future__ import annotations

import numpy as np
import torch

from hybrid_tio.learned.dataset import PairDataset
from hybrid_tio.learned.normalisation import Normalisation

RIDGE = 1e-3
"""Ridge strength, relative to the number of pairs (inputs are standardised IMU channels)."""
TRIM = 3.0
"""Refits keep the pairs whose residual norm is within this many times the median residual norm: training
sequences whose IMU clock is offset (1-2 s in the paper suite) pair windows with the wrong motion."""
REFITS = 3
"""Trimmed refits after the first fit."""


def fit_linear(x: np.ndarray, y: np.ndarray, ridge: float = RIDGE) -> tuple[np.ndarray, np.ndarray]:
    """W (out, in) and b (out,) minimising ``|x W^T + b - y|^2 + ridge n |W|^2`` (the bias is not penalised)."""
    n = len(x)
    if n == 0:
        raise ValueError("no pairs to fit the IMU prior on")
    mx, my = x.mean(0), y.mean(0)
    xc, yc = x - mx, y - my
    W = np.linalg.solve(xc.T @ xc + ridge * n * np.eye(x.shape[1]), xc.T @ yc).T
    return W, my - W @ mx


def fit_trimmed(x: np.ndarray, y: np.ndarray, ridge: float = RIDGE, trim: float = TRIM,
                refits: int = REFITS) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``fit_linear``, refitted ``refits`` times on the pairs whose residual norm is at most ``trim`` x the
    median; returns W, b and the final inlier mask."""
    keep = np.ones(len(x), bool)
    W, b = fit_linear(x, y, ridge)
    for _ in range(refits):
        r = np.linalg.norm(x @ W.T + b - y, axis=1)
        keep = r <= trim * np.median(r)
        W, b = fit_linear(x[keep], y[keep], ridge)
    return W, b, keep


def fit_imu_skip(skip: torch.nn.Linear, ds: PairDataset, norm: Normalisation) -> dict[str, float]:
    """Set ``skip`` to the trimmed ridge fit over every deterministic cut of ``ds`` (clean windows, thermal-camera
    labels; labels scaled so that translation and rotation weigh alike in the trimming) and freeze it; returns the
    fit's per-pair RMSE on its inliers, translation (m) and rotation (deg), and the inlier share."""
    cuts = ds.all_cuts()
    x = norm.imu(ds.raw_imu_windows(cuts))
    x = x.reshape(len(x), -1).astype(np.float64)
    y = np.concatenate([ds.cut_labels(c) for c in cuts]).astype(np.float64)
    scale = y.std(0) + 1e-9
    W, b, keep = fit_trimmed(x, y / scale)
    W, b = W * scale[:, None], b * scale
    with torch.no_grad():
        skip.weight.copy_(torch.from_numpy(W))
        skip.bias.copy_(torch.from_numpy(b))
    skip.requires_grad_(False)
    e = (x @ W.T + b - y)[keep]
    return {"t_rmse_m": float(np.sqrt((e[:, :3] ** 2).sum(1).mean())),
            "r_rmse_deg": float(np.degrees(np.sqrt((e[:, 3:] ** 2).sum(1).mean()))),
            "inliers": float(keep.mean())}
