"""KLT front end of the classical VIO (Kimera-like): Shi-Tomasi corners, pyramidal Lucas-Kanade
tracking with a forward-backward check, essential-matrix RANSAC frame to frame (OpenCV), and at
keyframes a 2-point translation RANSAC given the gyro's rotation (``ransac_known_rotation``).

Images: RGB (H,W,3) uint8 -> grey; thermal (H,W) uint16 raw counts -> 8 bit by percentile clipping
and CLAHE (``thermal_to_u8``). Points are pixel coordinates (x right, y down, OpenCV).
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from hybrid_tio.factors.baseline_config import FrontendConfig

FB_MAX_PX = 1.0
"""Largest forward-backward KLT disagreement accepted, px."""


def thermal_to_u8(img: np.ndarray, clip_percentile: float, clahe_clip: float, clahe_tiles: int) -> np.ndarray:
    """16-bit raw counts -> 8 bit: clip ``clip_percentile`` % at both ends, stretch, then CLAHE.

    Robust to hot outliers (dead/hot pixels, a hot object entering) that would wreck a min/max stretch.
    A flat image maps to mid-grey.
    """
    x = img.astype(np.float32)
    lo, hi = np.percentile(x, [clip_percentile, 100.0 - clip_percentile])
    if hi - lo < 1e-6:
        return np.full(img.shape, 128, np.uint8)
    u8 = np.clip((x - lo) * (255.0 / (hi - lo)), 0, 255).astype(np.uint8)
    return cv2.createCLAHE(clipLimit=clahe_clip, tileGridSize=(clahe_tiles, clahe_tiles)).apply(u8)


def to_gray(img: np.ndarray, cfg: FrontendConfig) -> np.ndarray:
    """Grey uint8 image for tracking from an RGB uint8 or thermal uint16 frame."""
    if img.dtype == np.uint16:
        return thermal_to_u8(img, cfg.clip_percentile, cfg.clahe_clip, cfg.clahe_tiles)
    if img.ndim == 3:
        return cv2.cvtColor(img, cv2.COLOR_RGB2GRAY)
    return img


@dataclass
class FrameTracks:
    """Features of one frame: ``ids`` (N,) int, ``pts`` (N,2) px; counts for diagnostics."""

    ids: np.ndarray
    pts: np.ndarray
    tracked: int
    """Features carried over from the previous frame (after RANSAC)."""
    rejected: int
    """Features dropped by the forward-backward check or RANSAC."""


class KltTracker:
    """Track features frame to frame; new corners top the set up to ``max_features``."""

    def __init__(self, K: np.ndarray, cfg: FrontendConfig):
        self.K = np.asarray(K, np.float64)
        self.cfg = cfg
        self.frame_ransac = True
        """Reject outliers frame to frame by the essential-matrix RANSAC (the keyframe RANSAC always runs). Its
        user may switch it off while its tracks are not used: on frames of noise (thick smoke) it took 23 ms a
        frame, against 2.3 ms in light."""
        self.next_id = 0
        self.prev: np.ndarray | None = None
        self.ids, self.pts = np.zeros(0, np.int64), np.zeros((0, 2), np.float32)
        self.kf_ids, self.kf_pts = np.zeros(0, np.int64), np.zeros((0, 2), np.float32)

    def keyframe(self, R_c0_c1: np.ndarray | None = None) -> FrameTracks:
        """Declare the current frame a keyframe: RANSAC the tracks against the previous keyframe
        (a wider baseline than frame to frame catches slow KLT drift) and drop the outliers. With
        the gyro's rotation ``R_c0_c1`` (previous keyframe's camera <- this one's) the 2-point
        translation RANSAC is used (Kimera's mono option), else the 5-point essential matrix.
        Returns the surviving features; ``tracked`` counts those seen at the previous keyframe."""
        common, a, b = np.intersect1d(self.kf_ids, self.ids, return_indices=True)
        rejected = 0
        if len(common):
            if R_c0_c1 is None:
                inl = self._ransac(self.kf_pts[a], self.pts[b])
            else:
                thr = self.cfg.ransac_threshold_frac * 0.5 * (self.K[0, 0] + self.K[1, 1])
                inl = ransac_known_rotation(self.kf_pts[a], self.pts[b], self.K, R_c0_c1, thr,
                                            self.cfg.ransac_iterations)
            keep = np.ones(len(self.ids), bool)
            keep[b[~inl]] = False
            rejected = int((~inl).sum())
            self.ids, self.pts = self.ids[keep], self.pts[keep]
        self.kf_ids, self.kf_pts = self.ids.copy(), self.pts.copy()
        return FrameTracks(self.ids.copy(), self.pts.copy(), len(common) - rejected, rejected)

    def _ransac(self, p0: np.ndarray, p1: np.ndarray) -> np.ndarray:
        """Inlier mask of the essential-matrix RANSAC (all True when too few points or no parallax)."""
        if len(p0) < 8 or np.median(np.linalg.norm(p1 - p0, axis=1)) < 0.5:
            return np.ones(len(p0), bool)  # rotation-only / still: E is undefined, keep the KLT result
        f = 0.5 * (self.K[0, 0] + self.K[1, 1])
        E, mask = cv2.findEssentialMat(p0.astype(np.float64), p1.astype(np.float64), self.K, cv2.RANSAC, 0.99,
                                       self.cfg.ransac_threshold_frac * f, self.cfg.ransac_iterations)
        if E is None or mask is None:
            return np.ones(len(p0), bool)
        return mask.reshape(-1).astype(bool)

    def track(self, gray: np.ndarray) -> FrameTracks:
        """Track into ``gray`` (uint8), reject outliers, detect new corners; returns this frame's features."""
        tracked = rejected = 0
        if self.prev is not None and len(self.pts):
            nxt, good = track_forward_backward(self.prev, gray, self.pts, self.cfg)
            idx = np.flatnonzero(good)
            inl = self._ransac(self.pts[idx], nxt[idx]) if self.frame_ransac else np.ones(len(idx), bool)
            keep = idx[inl]
            rejected = len(self.pts) - len(keep)
            self.ids, self.pts = self.ids[keep], nxt[keep].astype(np.float32)
            tracked = len(keep)
        if len(self.pts) < self.cfg.max_features:
            new = detect_corners(gray, self.pts, self.cfg)
            self.ids = np.concatenate([self.ids, np.arange(self.next_id, self.next_id + len(new))])
            self.pts = np.concatenate([self.pts, new])
            self.next_id += len(new)
        self.prev = gray
        return FrameTracks(self.ids.copy(), self.pts.copy(), tracked, rejected)


def _lk(a: np.ndarray, b: np.ndarray, pts: np.ndarray, cfg: FrontendConfig,
        guess: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    w = cfg.klt_window
    crit = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 0.01)
    init = None if guess is None else np.ascontiguousarray(guess, np.float32).reshape(-1, 1, 2)
    flags = 0 if guess is None else cv2.OPTFLOW_USE_INITIAL_FLOW
    nxt, st, _ = cv2.calcOpticalFlowPyrLK(a, b, pts.reshape(-1, 1, 2), init, winSize=(w, w),
                                          maxLevel=cfg.klt_levels, criteria=crit, flags=flags)
    return nxt.reshape(-1, 2), st.reshape(-1).astype(bool)


def apply_homography(H: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Pixels (N,2) mapped by the homography ``H`` (3x3); points sent to infinity stay where they were."""
    q = np.c_[pts, np.ones(len(pts))] @ np.asarray(H, float).T
    ok = np.abs(q[:, 2]) > 1e-9
    out = np.array(pts, dtype=np.float64)
    out[ok] = q[ok, :2] / q[ok, 2:3]
    return out


def track_forward_backward(a: np.ndarray, b: np.ndarray, pts: np.ndarray, cfg: FrontendConfig,
                           warp: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Pyramidal KLT of ``pts`` (N,2) px from grey image ``a`` into ``b`` and back: the positions in ``b`` (N,2) and
    the mask of those that tracked both ways to within ``FB_MAX_PX`` and stay inside ``b``. With ``warp`` (3x3, a
    homography from ``a``'s pixels to ``b``'s, e.g. a rotation's) each search starts at the warped point (backwards:
    at the inverse warp's), else where the point was."""
    h, w = b.shape
    nxt, ok = _lk(a, b, pts, cfg, None if warp is None else apply_homography(warp, pts))
    back, ok_b = _lk(b, a, nxt, cfg, None if warp is None else apply_homography(np.linalg.inv(warp), nxt))
    inside = (nxt[:, 0] >= 0) & (nxt[:, 0] < w - 1) & (nxt[:, 1] >= 0) & (nxt[:, 1] < h - 1)
    return nxt, ok & ok_b & inside & (np.linalg.norm(back - pts, axis=1) < FB_MAX_PX)


def detect_corners(gray: np.ndarray, pts: np.ndarray, cfg: FrontendConfig) -> np.ndarray:
    """New Shi-Tomasi corners (M,2) px away from the current ``pts`` (N,2), bucketed on a grid: each cell is
    topped up to its share of ``max_features``, so that one salient region (a warm person in a
    thermal image) cannot supply most of the features."""
    h, w = gray.shape
    cols, rows = cfg.grid_cols, cfg.grid_rows
    share = int(np.ceil(cfg.max_features / (cols * rows)))
    min_d = max(2.0, cfg.min_distance_frac * w)
    free = np.full(gray.shape, 255, np.uint8)
    for x, y in pts:
        cv2.circle(free, (int(x), int(y)), int(min_d), 0, -1)
    cell = (np.minimum(pts[:, 1] * rows // h, rows - 1) * cols
            + np.minimum(pts[:, 0] * cols // w, cols - 1)).astype(int)
    have = np.bincount(cell, minlength=cols * rows)
    found = []
    for r in range(rows):
        for c in range(cols):
            need = share - have[r * cols + c]
            if need <= 0:
                continue
            mask = np.zeros_like(free)
            y0, y1, x0, x1 = r * h // rows, (r + 1) * h // rows, c * w // cols, (c + 1) * w // cols
            mask[y0:y1, x0:x1] = free[y0:y1, x0:x1]
            corners = cv2.goodFeaturesToTrack(gray, int(need), cfg.quality_level, min_d, mask=mask,
                                              blockSize=cfg.block_size)
            if corners is not None:
                found.append(corners.reshape(-1, 2))
    return np.concatenate(found).astype(np.float32) if found else np.zeros((0, 2), np.float32)


def bearings(pts: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Normalised image rays (N,3) of pixel points (N,2)."""
    return np.c_[pts, np.ones(len(pts))] @ np.linalg.inv(K).T


def sampson_rows(x0: np.ndarray, x1r: np.ndarray) -> np.ndarray:
    """(N,4,3): the components of the epipolar lines that enter the Sampson denominator, as linear maps of the
    translation ``t``: the first two of ``l1 = E x1 = t x x1r`` and of ``l0 = E^T x0 = x0 x t`` (``E = [t]x R``), for
    rays ``x0`` and rotated rays ``x1r = R x1`` (N,3)."""
    z = np.zeros(len(x0))
    return np.stack([np.c_[z, x1r[:, 2], -x1r[:, 1]], np.c_[-x1r[:, 2], z, x1r[:, 0]],
                     np.c_[z, -x0[:, 2], x0[:, 1]], np.c_[x0[:, 2], z, -x0[:, 0]]], axis=1)


def epipolar_terms(x0: np.ndarray, x1r: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Algebraic epipolar residual ``|x0 . (t x x1r)|`` and its Sampson denominator (the norm of its gradient with
    respect to both points' image coordinates, ``|sampson_rows t|``) for rays ``x0`` and rotated rays ``x1r = R x1``
    (N,3) under translation ``t`` (E = [t]x R): (N,) each for one ``t`` (3,), (M,N) for M hypotheses (M,3)."""
    T = np.atleast_2d(t)  # (M,3)
    num = np.abs(T @ np.cross(x0, x1r).T)  # x0 . (t x x1r) = -t . (x0 x x1r)
    lines = (sampson_rows(x0, x1r).reshape(-1, 3) @ T.T).reshape(len(x0), 4, len(T))  # (N,4,M)
    den = np.sqrt(np.sum(lines**2, axis=1)).T
    return (num[0], den[0]) if np.ndim(t) == 1 else (num, den)


def epipolar_px(x0: np.ndarray, x1r: np.ndarray, t: np.ndarray, f: float) -> np.ndarray:
    """Sampson distance (px) of rays ``x0`` and rotated rays ``x1r = R x1`` (N,3) under translation ``t``
    (E = [t]x R), for focal length ``f``: (N,) for one ``t`` (3,), (M,N) for M hypotheses (M,3)."""
    num, den = epipolar_terms(x0, x1r, t)
    return num / np.maximum(den, 1e-12) * f


def ransac_known_rotation(p0: np.ndarray, p1: np.ndarray, K: np.ndarray, R_c0_c1: np.ndarray, thr_px: float,
                          iterations: int, seed: int = 0) -> np.ndarray:
    """Inlier mask of the 2-point translation RANSAC given the rotation (x0 ~ R x1 + t): ``iterations``
    pairs drawn with ``seed``, all scored at once; the first hypothesis with the most inliers wins.

    Without parallax (rotation-compensated flow below ``thr_px`` for most tracks) the translation is
    unobservable: a track is then an inlier when its rotation-compensated flow is below ``2 thr_px``,
    which also rejects features stuck to the image (fixed pattern) while the camera turns.
    """
    n = len(p0)
    f = 0.5 * (K[0, 0] + K[1, 1])
    x0 = bearings(p0, K)
    x1r = bearings(p1, K) @ R_c0_c1.T
    proj = x1r[:, :2] / x1r[:, 2:3]
    flow = np.linalg.norm(x0[:, :2] - proj, axis=1) * f
    if n < 2 or np.median(flow) < thr_px:
        return flow < 2.0 * thr_px
    nrm = np.cross(x0, x1r)  # each row is orthogonal to t
    rng = np.random.default_rng(seed)
    pairs = np.array([rng.choice(n, 2, replace=False) for _ in range(iterations)]).reshape(-1, 2)
    T = np.cross(nrm[pairs[:, 0]], nrm[pairs[:, 1]])
    norms = np.linalg.norm(T, axis=1)
    ok = norms >= 1e-12
    if not ok.any():
        return np.ones(n, bool)
    inliers = epipolar_px(x0, x1r, T[ok] / norms[ok, None], f) < thr_px  # (M,N)
    best = inliers[int(np.argmax(inliers.sum(axis=1)))]
    if best.sum() >= 2:  # refine t on the inliers (smallest singular vector) and re-score
        t = np.linalg.eigh(nrm[best].T @ nrm[best])[1][:, 0]
        best = epipolar_px(x0, x1r, t, f) < thr_px
    return best
