"""Translation direction between two camera keyframes from their KLT tracks, given the gyro's rotation.

Only keyframes are tracked (:class:`KeyframeTracker`): the previous keyframe's features go straight into the new
frame, each KLT started where the rotation alone would move it (``x1 ~ K R_c0_c1^T K^-1 x0``, exact for distant
points), so that the search covers only the translation's parallax. :func:`measure_direction` then runs the
2-point RANSAC of ``factors/vio_frontend.py`` (``x0 ~ R_c0_c1 x1 + t``), refines ``t / |t|`` on the inliers (the
smallest eigenvector of ``sum w^2 n n^T``, ``n = x0 x R x1`` the epipolar plane normals, ``w`` one over each
residual's Sampson denominator, so that every residual has the pixel noise's scale: unweighted, the rays far from
the direction dominate both signal and noise and the covariance came out 3-4x too small in variance), picks its
sign so that the inliers lie in front of both cameras, and gives its covariance from the weighted residuals (2x2,
in ``direction_factor.tangent_basis``'s coordinates).

Pixels: OpenCV (x right, y down); rays and directions in the camera frame of the earlier keyframe ``c0``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hybrid_tio.factors.baseline_config import FrontendConfig
from hybrid_tio.factors.direction_factor import tangent_basis
from hybrid_tio.factors.graph.camera_config import DirectionFactorConfig
from hybrid_tio.factors.vio_frontend import (
    bearings,
    detect_corners,
    epipolar_terms,
    ransac_known_rotation,
    track_forward_backward,
)

SAMPSON_PASSES = 2
"""Re-weightings of the direction's least squares by each residual's Sampson denominator (its noise's scale)."""


@dataclass(frozen=True)
class KeyframePair:
    """Matched features of two keyframes: ``p0`` (N,2) px in the earlier, ``p1`` (N,2) in the later one."""

    p0: np.ndarray
    p1: np.ndarray


@dataclass(frozen=True)
class DirectionMeasurement:
    """The outcome of :func:`measure_direction` on one keyframe pair."""

    d: np.ndarray | None
    """Unit direction of ``c1``'s origin in ``c0`` (3,), or None when there is no measurement (``problem``)."""
    cov: np.ndarray | None
    """Its covariance (2x2, rad^2) in ``tangent_basis(d)``'s coordinates, or None."""
    tracked: int
    """Features matched between the two keyframes."""
    inliers: int
    """2-point RANSAC inliers among them."""
    parallax_px: float
    """Median rotation-compensated flow of the inliers, px."""
    problem: str | None
    """None, ``few_inliers``, ``low_inlier_fraction`` (both: the camera does not track) or ``no_parallax``."""

    @property
    def tracking(self) -> bool:
        """True unless the tracks themselves failed (no parallax is not a tracking failure)."""
        return self.problem in (None, "no_parallax")


class KeyframeTracker:
    """KLT from keyframe to keyframe with gyro-predicted starts; new corners top the set up to ``max_features``."""

    def __init__(self, K: np.ndarray, cfg: FrontendConfig):
        self.K = np.asarray(K, np.float64)
        self.K_inv = np.linalg.inv(self.K)
        self.cfg = cfg
        self.prev: np.ndarray | None = None
        self.pts = np.zeros((0, 2), np.float32)

    def reset(self) -> None:
        """Forget the previous keyframe (the next one starts a new chain)."""
        self.prev, self.pts = None, np.zeros((0, 2), np.float32)

    def track(self, gray: np.ndarray, R_c0_c1: np.ndarray) -> KeyframePair | None:
        """Track the previous keyframe's features into ``gray`` (uint8); ``R_c0_c1`` rotates the new camera's rays
        into the previous one's (from the gyro). Returns the matches (None for the first keyframe of a chain) and
        makes ``gray`` the previous keyframe."""
        pair = None
        if self.prev is not None and len(self.pts):
            nxt, good = track_forward_backward(self.prev, gray, self.pts, self.cfg, self.K @ R_c0_c1.T @ self.K_inv)
            pair = KeyframePair(self.pts[good].astype(np.float64), nxt[good].astype(np.float64))
            self.pts = nxt[good].astype(np.float32)
        elif self.prev is not None:
            pair = KeyframePair(np.zeros((0, 2)), np.zeros((0, 2)))
        if len(self.pts) < self.cfg.max_features:
            self.pts = np.concatenate([self.pts, detect_corners(gray, self.pts, self.cfg)]).astype(np.float32)
        self.prev = gray
        return pair


def _in_front(x0: np.ndarray, x1r: np.ndarray, d: np.ndarray) -> np.ndarray:
    """Per ray pair, whether ``l0 x0 = l1 x1r + d`` (least squares) has both depths positive."""
    a, b, c = (x0 * x0).sum(1), (x0 * x1r).sum(1), (x1r * x1r).sum(1)
    r0, r1 = x0 @ d, x1r @ d
    det = a * c - b * b
    l0 = (c * r0 - b * r1) / np.where(det > 1e-15, det, np.inf)
    l1 = (b * r0 - a * r1) / np.where(det > 1e-15, det, np.inf)
    return (l0 > 0) & (l1 > 0)


def measure_direction(pair: KeyframePair, K: np.ndarray, R_c0_c1: np.ndarray, frontend: FrontendConfig,
                      cfg: DirectionFactorConfig) -> DirectionMeasurement:
    """The translation direction of one keyframe pair (see the module doc), or the reason there is none."""
    n = len(pair.p0)
    if n < max(cfg.min_inliers, 2):
        return DirectionMeasurement(None, None, n, 0, 0.0, "few_inliers")
    f = 0.5 * (K[0, 0] + K[1, 1])
    inl = ransac_known_rotation(pair.p0, pair.p1, K, R_c0_c1, frontend.ransac_threshold_frac * f,
                                frontend.ransac_iterations)
    x0 = bearings(pair.p0[inl], K)
    x1r = bearings(pair.p1[inl], K) @ R_c0_c1.T
    m = len(x0)
    proj = x1r[:, :2] / x1r[:, 2:3]
    parallax = float(np.median(np.linalg.norm(x0[:, :2] - proj, axis=1)) * f) if m else 0.0
    problem = ("few_inliers" if m < cfg.min_inliers else "low_inlier_fraction" if m < cfg.min_inlier_fraction * n
               else "no_parallax" if parallax < cfg.min_parallax_px else None)
    if problem is not None:
        return DirectionMeasurement(None, None, n, m, parallax, problem)
    normals = np.cross(x0, x1r)
    weighted = normals
    for _ in range(1 + SAMPSON_PASSES):
        d = np.linalg.eigh(weighted.T @ weighted)[1][:, 0]
        weighted = normals / np.maximum(epipolar_terms(x0, x1r, d)[1], 1e-12)[:, None]
    if np.count_nonzero(_in_front(x0, x1r, d)) < np.count_nonzero(_in_front(x0, x1r, -d)):
        d = -d
    B = tangent_basis(d)
    G = weighted @ B  # Sampson residual n . (d + B delta) / den = n . d / den + G delta
    s2 = float(np.sum((weighted @ d) ** 2)) / max(m - 2, 1)
    cov = s2 * np.linalg.inv(G.T @ G) * cfg.sigma_scale**2
    w, V = np.linalg.eigh(0.5 * (cov + cov.T))
    cov = (V * np.maximum(w, cfg.min_sigma_rad**2)) @ V.T
    return DirectionMeasurement(d, cov, n, m, parallax, None)
