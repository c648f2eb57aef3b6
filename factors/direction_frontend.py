"""Translation direction between two camera keyframes from their KLT tracks, given the gyro's rotation.

Only keyframes are tracked (:class:`KeyframeTracker`, driven by :class:`KeyframeDirections`): the previous
keyframe's features go straight into the new frame, each KLT started where the rotation alone would move it
(``x1 ~ K R_c0_c1^T K^-1 x0``, exact for distant points), so that the search covers only the translation's
parallax. :func:`measure_direction` then runs the 2-point RANSAC of ``factors/vio_frontend.py``
(``x0 ~ R_c0_c1 x1 + t``) and refines ``d = t / |t|`` on the inliers by minimising the Sampson error
``sum (n . d)^2 / s(d)^2`` (``n = x0 x R x1`` the epipolar plane normals, ``s`` the residual's Sampson denominator,
so that every residual has the pixel noise's scale) with Gauss-Newton on the sphere, the denominators' dependence on
``d`` included. It starts from Sampson's reweighting (the smallest eigenvector of ``sum w^2 n n^T``, ``w = 1 / s``
held fixed per pass), which is biased towards the tracks: with the tracks in one half of a 128x96 image and 0.4 px of
noise on a 0.15 m forward baseline, its elevation is 2.0-2.4 deg off the truth (the median of 300 draws) against
0.05-0.07 deg for the minimum. On the simulated robots, whose near floor fills the lower half, that bias was a
steady +0.8 to +1.0 deg (median elevation error, true gyro bias); on rb_lab_train_9 the minimum with its inliers
chosen again brings it from +0.96 to +0.72 deg, the rest coming from the floor's tracks themselves (17 % of them
beyond 1.2 px of the true epipolar line, against 4-10 % elsewhere). Unweighted, the rays far from the direction
dominate both signal and noise and the covariance came out 3-4x too small in variance. The sign is chosen so that the
inliers lie in front of both cameras, and the covariance follows from the residuals and their Jacobian (2x2, in
``direction_factor.tangent_basis``'s coordinates).

Pixels: OpenCV (x right, y down); rays and directions in the camera frame of the earlier keyframe ``c0``.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from hybrid_tio.core.conventions import so3_log
from hybrid_tio.factors.baseline_config import FrontendConfig
from hybrid_tio.factors.direction_factor import tangent_basis
from hybrid_tio.factors.graph.camera_config import DirectionFactorConfig
from hybrid_tio.factors.vio_frontend import (
    bearings,
    detect_corners,
    epipolar_px,
    ransac_known_rotation,
    sampson_rows,
    track_forward_backward,
)

SAMPSON_PASSES = 2
"""Re-weightings of the direction's least squares by each residual's Sampson denominator: the starting point."""
INLIER_ROUNDS = 2
"""Times the inliers are chosen again, at the RANSAC threshold, around the Sampson minimum: the RANSAC's own
refinement (the algebraic least squares) is biased towards the tracks too, and the threshold keeps that bias."""
GAUSS_NEWTON_STEPS = 15
"""Most Gauss-Newton steps of the Sampson-error minimum (it stops earlier once a step is below 1e-12 rad)."""
BACKTRACKS = 5
"""Halvings of a Gauss-Newton step that would raise the loss before the minimisation stops where it is."""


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
        self._pending: tuple[np.ndarray, np.ndarray] | None = None  # (gray, its tracked features) of the last match

    def reset(self) -> None:
        """Forget the keyframe (the next one starts a new chain)."""
        self.prev, self.pts, self._pending = None, np.zeros((0, 2), np.float32), None

    def match(self, gray: np.ndarray, R_c0_c1: np.ndarray) -> KeyframePair | None:
        """Track the keyframe's features into ``gray`` (uint8); ``R_c0_c1`` rotates the new camera's rays into the
        keyframe's (from the gyro). Returns the matches, None when there is no keyframe yet. The keyframe stays until
        :meth:`commit`."""
        if self.prev is None:
            self._pending = (gray, self.pts)
            return None
        if not len(self.pts):
            self._pending = (gray, self.pts)
            return KeyframePair(np.zeros((0, 2)), np.zeros((0, 2)))
        nxt, good = track_forward_backward(self.prev, gray, self.pts, self.cfg, self.K @ R_c0_c1.T @ self.K_inv)
        self._pending = (gray, nxt[good].astype(np.float32))
        return KeyframePair(self.pts[good].astype(np.float64), nxt[good].astype(np.float64))

    def commit(self) -> None:
        """Make the last matched frame the keyframe, its tracked features topped up with new corners."""
        if self._pending is None:
            raise RuntimeError("KeyframeTracker.commit before match")
        gray, pts = self._pending
        if len(pts) < self.cfg.max_features:
            pts = np.concatenate([pts, detect_corners(gray, pts, self.cfg)]).astype(np.float32)
        self.prev, self.pts, self._pending = gray, pts, None


def keyframe_due(elapsed_ns: int, R_c0_c1: np.ndarray, cfg: DirectionFactorConfig, rate_hz: float) -> bool:
    """Whether a camera frame ``elapsed_ns`` after the keyframe, the camera having turned by ``R_c0_c1`` since, is
    measured against it: ``keyframe_s`` have passed (less half a frame at ``rate_hz``) or the turn reached
    ``max_rotation_rad``."""
    return elapsed_ns >= cfg.keyframe_s * 1e9 - 0.5e9 / rate_hz or _turned(R_c0_c1, cfg)


def _turned(R_c0_c1: np.ndarray, cfg: DirectionFactorConfig) -> bool:
    return float(np.linalg.norm(so3_log(R_c0_c1))) >= cfg.max_rotation_rad


class KeyframeDirections:
    """Directions between camera keyframes as frames are offered in time order: a frame is measured against the
    keyframe once :func:`keyframe_due`; without parallax the keyframe is held (the next due frame is measured against
    it again) until ``max_keyframe_s`` or a ``max_rotation_rad`` turn, so that slow motion still yields a baseline."""

    def __init__(self, K: np.ndarray, frontend: FrontendConfig, cfg: DirectionFactorConfig, rate_hz: float):
        self.K, self.frontend, self.cfg, self.rate_hz = np.asarray(K, np.float64), frontend, cfg, rate_hz
        self.tracker = KeyframeTracker(self.K, frontend)
        self.keyframe_ns: int | None = None
        """Stamp of the keyframe, ns (None before the first frame of a chain)."""

    def reset(self) -> None:
        """Start a new chain at the next frame."""
        self.tracker.reset()
        self.keyframe_ns = None

    def offer(self, t_ns: int, load: Callable[[], np.ndarray], R_c0_c1: np.ndarray) -> DirectionMeasurement | None:
        """Offer the frame at ``t_ns`` (``load``: its uint8 image, called only when the frame is used; ``R_c0_c1``:
        the gyro's rotation from the keyframe to it). Returns the measurement when the frame became the keyframe
        after one (its ``problem`` says when there is no direction), else None (the first frame, one not due, or a
        held keyframe)."""
        if self.keyframe_ns is None:
            self.tracker.match(load(), np.eye(3))
            self.tracker.commit()
            self.keyframe_ns = t_ns
            return None
        elapsed = t_ns - self.keyframe_ns
        if not keyframe_due(elapsed, R_c0_c1, self.cfg, self.rate_hz):
            return None
        m = measure_direction(self.tracker.match(load(), R_c0_c1), self.K, R_c0_c1, self.frontend, self.cfg)
        if m.problem == "no_parallax" and elapsed < self.cfg.max_keyframe_s * 1e9 and not _turned(R_c0_c1, self.cfg):
            return None
        self.tracker.commit()
        self.keyframe_ns = t_ns
        return m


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
    inl = ransac_known_rotation(pair.p0, pair.p1, K, R_c0_c1, cfg.inlier_threshold_px, frontend.ransac_iterations)
    X0, X1r = bearings(pair.p0, K), bearings(pair.p1, K) @ R_c0_c1.T
    for _ in range(1 + INLIER_ROUNDS):
        x0, x1r = X0[inl], X1r[inl]
        m = len(x0)
        proj = x1r[:, :2] / x1r[:, 2:3]
        parallax = float(np.median(np.linalg.norm(x0[:, :2] - proj, axis=1)) * f) if m else 0.0
        problem = ("few_inliers" if m < cfg.min_inliers else "low_inlier_fraction" if m < cfg.min_inlier_fraction * n
                   else "no_parallax" if parallax < cfg.min_parallax_px else None)
        if problem is not None:
            return DirectionMeasurement(None, None, n, m, parallax, problem)
        d, r, G, w = sampson_minimum(x0, x1r, None if cfg.cauchy_px is None else cfg.cauchy_px / f)
        again = epipolar_px(X0, X1r, d, f) < cfg.inlier_threshold_px
        if np.array_equal(again, inl):
            break
        inl = again
    if np.count_nonzero(_in_front(x0, x1r, d)) < np.count_nonzero(_in_front(x0, x1r, -d)):
        d, G = -d, -G @ np.diag([1.0, -1.0])  # tangent_basis(-d) = tangent_basis(d) diag(-1, 1), and r flips sign
    s2 = float(np.sum(w * r**2)) / max(float(np.sum(w)) - 2.0, 1.0)
    cov = s2 * np.linalg.inv(G.T @ (G * w[:, None])) * cfg.sigma_scale**2
    ev, V = np.linalg.eigh(0.5 * (cov + cov.T))
    cov = (V * np.maximum(ev, cfg.min_sigma_rad**2)) @ V.T
    return DirectionMeasurement(d, cov, n, m, parallax, None)


def _sampson_residuals(C: np.ndarray, normals: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Sampson residuals ``(n . d) / s(d)`` (N,) at the unit direction ``d`` and their Jacobian (N,3) in ``d``
    (``C``: ``sampson_rows``, so that ``s(d) = |C d|``)."""
    a = normals @ d
    lines = C @ d  # (N,4)
    s = np.maximum(np.sqrt(np.sum(lines**2, axis=1)), 1e-12)
    return a / s, normals / s[:, None] - (a / s**3)[:, None] * np.einsum("nk,nkj->nj", lines, C)


def sampson_minimum(x0: np.ndarray, x1r: np.ndarray,
                    cauchy: float | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The direction minimising the Sampson residuals ``r_i = (n_i . d) / s_i(d)`` of rays ``x0`` and rotated rays
    ``x1r`` ((N,3) each; ``n = x0 x x1r`` the epipolar plane normals): their sum of squares, or with ``cauchy`` (a
    width in normalised image units, px / focal length) the Cauchy loss ``sum log(1 + (r / c)^2)`` by iteratively
    reweighted steps. Gauss-Newton on the unit sphere starts from Sampson's reweighting (``SAMPSON_PASSES``); a step
    that does not lower the loss is halved (up to ``BACKTRACKS`` times), so the loss never rises from the start.
    Returns ``(d, r, G, w)``: the unit direction (either sign), its residuals (N,), their Jacobian (N,2) with respect
    to ``tangent_basis(d)``'s coordinates (the denominators' dependence on ``d`` included) and the final weights (N,;
    ones without ``cauchy``)."""

    def loss(r: np.ndarray) -> float:
        return float(np.sum(r**2) if cauchy is None else np.sum(np.log1p((r / cauchy) ** 2)))

    normals, C = np.cross(x0, x1r), sampson_rows(x0, x1r)
    w = np.ones(len(x0))
    for _ in range(1 + SAMPSON_PASSES):
        d = np.linalg.eigh((normals * w[:, None]).T @ (normals * w[:, None]))[1][:, 0]
        w = 1.0 / np.maximum(np.linalg.norm(C @ d, axis=1), 1e-12)
    r, J = _sampson_residuals(C, normals, d)
    for _ in range(GAUSS_NEWTON_STEPS):
        B = tangent_basis(d)
        sw = np.ones_like(r) if cauchy is None else 1.0 / np.sqrt(1.0 + (r / cauchy) ** 2)
        delta = np.linalg.lstsq((J @ B) * sw[:, None], -r * sw, rcond=None)[0]
        if float(np.linalg.norm(delta)) < 1e-12:
            break
        for _ in range(BACKTRACKS + 1):
            trial = (d + B @ delta) / np.linalg.norm(d + B @ delta)
            r_trial, J_trial = _sampson_residuals(C, normals, trial)
            if loss(r_trial) <= loss(r):
                break
            delta = 0.5 * delta
        else:
            break
        d, r, J = trial, r_trial, J_trial
    w = np.ones_like(r) if cauchy is None else 1.0 / (1.0 + (r / cauchy) ** 2)
    return d, r, J @ tangent_basis(d), w
