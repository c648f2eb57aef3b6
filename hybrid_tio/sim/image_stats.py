"""Image statistics that show how hard a view is: texture (gradient energy), contrast, frozen frames."""
from __future__ import annotations

import hashlib
from collections.abc import Iterable

import cv2
import numpy as np


def _luminance(img: np.ndarray) -> np.ndarray:
    a = np.asarray(img)
    if a.ndim == 3:
        a = 0.299 * a[..., 0].astype(np.float64) + 0.587 * a[..., 1] + 0.114 * a[..., 2]
    return a.astype(np.float64)


def gradient_energy(img: np.ndarray) -> float:
    """Mean squared Sobel gradient (per px^2) of the luminance normalised to its own 1st-99th percentile range
    (clipped to [0, 1]), so thermal counts and RGB compare; 0 for a flat image."""
    y = _luminance(img)
    lo, hi = np.percentile(y, [1.0, 99.0])
    if hi - lo <= 0:
        return 0.0
    n = np.clip((y - lo) / (hi - lo), 0.0, 1.0).astype(np.float32)
    gx = cv2.Sobel(n, cv2.CV_32F, 1, 0, ksize=3) / 8.0
    gy = cv2.Sobel(n, cv2.CV_32F, 0, 1, ksize=3) / 8.0
    return float(np.mean(gx[1:-1, 1:-1] ** 2 + gy[1:-1, 1:-1] ** 2))


def rms_contrast(img: np.ndarray) -> float:
    """Std / mean of the luminance (RGB: Rec. 601 weights); 0 for a black image."""
    y = _luminance(img)
    m = float(y.mean())
    return float(y.std() / m) if m > 0 else 0.0


def frame_hash(img: np.ndarray) -> str:
    """SHA-1 of an image's bytes, shape and dtype (bit-identical frames hash equal)."""
    a = np.ascontiguousarray(img)
    return hashlib.sha1(a.tobytes() + str((a.shape, a.dtype.str)).encode()).hexdigest()


def frozen_runs(frames_or_hashes: Iterable[np.ndarray | str]) -> list[tuple[int, int]]:
    """[(first, last)] index ranges (inclusive) of runs of >= 2 consecutive bit-identical frames."""
    hs = [f if isinstance(f, str) else frame_hash(f) for f in frames_or_hashes]
    runs, i = [], 0
    while i < len(hs):
        j = i
        while j + 1 < len(hs) and hs[j + 1] == hs[i]:
            j += 1
        if j > i:
            runs.append((i, j))
        i = j + 1
    return runs


def corner_count(img: np.ndarray, max_corners: int = 500, quality: float = 0.01, min_distance_px: int = 4) -> int:
    """Number of Shi-Tomasi corners (what a KLT front end can track) in the luminance normalised to its own
    1st-99th percentile range and quantised to 8 bit."""
    y = _luminance(img)
    lo, hi = np.percentile(y, [1.0, 99.0])
    if hi - lo <= 0:
        return 0
    u8 = np.clip((y - lo) / (hi - lo) * 255.0, 0.0, 255.0).astype(np.uint8)
    c = cv2.goodFeaturesToTrack(u8, max_corners, quality, min_distance_px)
    return 0 if c is None else len(c)
