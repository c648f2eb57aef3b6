"""Input normalisation statistics, computed on the training split and saved with the model.

Thermal raw counts, ``thermal_mode``:
* ``global``: ``(counts - mean) / std`` with the mean and standard deviation of all training pixels (the
  paper subtracts the dataset mean; the public code hard-coded min/max constants instead);
* ``per_frame``: each frame minus its median, over 1.4826 x its median absolute deviation (floored at
  ``PER_FRAME_MIN_SCALE`` counts), clipped to +-``PER_FRAME_CLIP``. The per-sequence and per-NUC offsets
  (hundreds of counts) vanish, and the 1-2 K of scene contrast fill the input range.
* ``highpass``: fixed-pattern suppression, then ``per_frame``'s robust scaling: a 3x3 median (dead and hot
  pixels), minus a Gaussian blur of sigma ``HIGHPASS_SIGMA_FRACTION`` x width (vignetting, residual NUC offset,
  drift), minus the column stripes: each column's median less a 5-column running median of those medians (an
  edge that spans whole columns, a door frame, survives; independent column offsets do not). Indoors the scene's
  contrast is often a few tenths of a kelvin (5-20 counts) against 30 counts of static vignetting, stripes and
  bad pixels: image matching on ``per_frame`` frames locks onto that pattern and reports little motion
  (``benchmarks/thermal_flow_signal.py``).
RGB: per-channel mean/std of 0..255 values. IMU: per-channel mean/std of gyro (rad s^-1), accel
(m s^-2) and dt (s) over all training windows; a std floor keeps a constant channel (single-rate
dt) finite: ``std >= 0.05 |mean| + 1e-6``.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Literal, get_args

import cv2
import numpy as np

from hybrid_tio.core import atomic
from hybrid_tio.core.errors import DataError

ThermalMode = Literal["global", "per_frame", "highpass"]
THERMAL_MODES: tuple[str, ...] = get_args(ThermalMode)
PER_FRAME_MIN_SCALE = 2.0
"""Floor of a frame's robust scale, counts (the temporal noise is about 2 counts)."""
PER_FRAME_CLIP = 8.0
"""|normalised value| bound of ``per_frame`` and ``highpass`` (hot and dead pixels)."""
HIGHPASS_SIGMA_FRACTION = 12.0 / 128.0
"""Sigma of the ``highpass`` background blur as a fraction of the image width (12 px at 128 px)."""


def column_medians(m: np.ndarray) -> np.ndarray:
    """(H, W) -> (1, W) medians of the columns, equal to ``np.median(m, axis=0, keepdims=True)`` (a sort of the
    columns is about 4x faster than numpy's median along an axis of a C-ordered image)."""
    s = np.sort(m, axis=0)
    h = m.shape[0]
    mid = s[h // 2] if h % 2 else (s[h // 2 - 1] + s[h // 2]) / m.dtype.type(2)
    return mid[None, :]


def fixed_pattern_suppressed(x: np.ndarray) -> np.ndarray:
    """(..., H, W) float32 counts -> the same with dead/hot pixels, smooth background and column stripes removed."""
    h, w = x.shape[-2:]
    sigma = HIGHPASS_SIGMA_FRACTION * w
    flat = x.reshape(-1, h, w)
    out = np.empty_like(flat)
    for i, f in enumerate(flat):
        m = cv2.medianBlur(np.ascontiguousarray(f), 3)
        m = m - cv2.GaussianBlur(m, (0, 0), sigma, borderType=cv2.BORDER_REFLECT)
        cols = np.ascontiguousarray(column_medians(m))
        out[i] = m - (cols - cv2.medianBlur(cols, 5))
    return out.reshape(x.shape)


def frame_normalised(counts: np.ndarray, mode: ThermalMode) -> np.ndarray:
    """Counts (..., H, W) -> float32 frames of a mode that needs no statistics (``per_frame``, ``highpass``)."""
    if mode not in ("per_frame", "highpass"):
        raise ValueError(f"thermal mode {mode!r} needs training-split statistics")
    x = counts.astype(np.float32)
    if mode == "highpass":
        x = fixed_pattern_suppressed(x)
    med = np.median(x, axis=(-2, -1), keepdims=True)
    mad = np.median(np.abs(x - med), axis=(-2, -1), keepdims=True)
    scale = np.maximum(np.float32(1.4826) * mad, np.float32(PER_FRAME_MIN_SCALE))
    return np.clip((x - med) / scale, -PER_FRAME_CLIP, PER_FRAME_CLIP).astype(np.float32)


@dataclass
class Normalisation:
    """Statistics of the training split."""

    thermal_mean: float
    """Mean raw thermal count."""
    thermal_std: float
    """Standard deviation of raw thermal counts."""
    rgb_mean: list[float]
    """Per-channel RGB mean (0..255)."""
    rgb_std: list[float]
    """Per-channel RGB standard deviation (0..255)."""
    imu_mean: list[float]
    """Mean of [gyro (3), accel (3), dt] of the resampled IMU windows."""
    imu_std: list[float]
    """Standard deviation of the same channels (floored)."""
    thermal_mode: ThermalMode = "global"
    """How thermal frames are normalised (module docstring); files written before it existed are ``global``."""

    def thermal(self, counts: np.ndarray) -> np.ndarray:
        """uint16 counts (..., H, W) -> float32 normalised."""
        if self.thermal_mode == "global":
            x = counts.astype(np.float32)
            return ((x - self.thermal_mean) / self.thermal_std).astype(np.float32)
        return frame_normalised(counts, self.thermal_mode)

    def rgb(self, img: np.ndarray) -> np.ndarray:
        """uint8 (..., H, W, 3) -> float32 (..., 3, H, W) normalised."""
        x = (img.astype(np.float32) - np.float32(self.rgb_mean)) / np.float32(self.rgb_std)
        return np.moveaxis(x, -1, -3).astype(np.float32)

    def imu(self, window: np.ndarray) -> np.ndarray:
        """(..., samples, 7) [gyro, accel, dt] -> float32 normalised."""
        return ((window - np.asarray(self.imu_mean)) / np.asarray(self.imu_std)).astype(np.float32)


def _floored(mean: np.ndarray, std: np.ndarray) -> np.ndarray:
    return np.maximum(std, 0.05 * np.abs(mean) + 1e-6)


def compute(
    thermal_frames: list[np.ndarray],
    rgb_frames: list[np.ndarray],
    imu_windows: np.ndarray,
    thermal_mode: ThermalMode = "global",
) -> Normalisation:
    """Statistics from training frames (uint16 (H, W), uint8 (H, W, 3)) and windows (N, samples, 7)."""
    if not thermal_frames:
        raise ValueError("no training thermal frames to compute normalisation from")
    th = np.stack(thermal_frames).astype(np.float64)
    if rgb_frames:
        rg = np.stack(rgb_frames).astype(np.float64).reshape(-1, 3)
        rgb_mean, rgb_std = rg.mean(0), _floored(rg.mean(0), rg.std(0))
    else:
        rgb_mean, rgb_std = np.full(3, 127.5), np.full(3, 64.0)
    w = imu_windows.reshape(-1, imu_windows.shape[-1])
    return Normalisation(
        float(th.mean()),
        float(max(th.std(), 1.0)),
        rgb_mean.tolist(),
        rgb_std.tolist(),
        w.mean(0).tolist(),
        _floored(w.mean(0), w.std(0)).tolist(),
        thermal_mode,
    )


def save(path: str | Path, norm: Normalisation) -> None:
    """Write ``normalisation.json`` atomically."""
    atomic.write_text(path, json.dumps(asdict(norm), indent=2) + "\n")


def load(path: str | Path) -> Normalisation:
    """Read ``normalisation.json`` with a clear error for a missing, malformed or incomplete file."""
    path = Path(path)
    if not path.is_file():
        raise DataError(path, "normalisation statistics not found")
    try:
        d = json.loads(path.read_text(encoding="utf-8"))
        norm = Normalisation(**d)
    except (json.JSONDecodeError, TypeError) as exc:
        raise DataError(path, f"malformed normalisation statistics: {exc}") from None
    if len(norm.imu_mean) != 7 or len(norm.imu_std) != 7 or len(norm.rgb_mean) != 3 or not norm.thermal_std > 0:
        raise DataError(path, "normalisation statistics have the wrong sizes")
    if norm.thermal_mode not in THERMAL_MODES:
        raise DataError(path, f"thermal_mode must be one of {list(THERMAL_MODES)}, got {norm.thermal_mode!r}")
    return norm
