"""Input normalisation statistics, computed on the training split and saved with the model.

Thermal raw counts, ``thermal_mode``:
* ``global``: ``(counts - mean) / std`` with the mean and standard deviation of all training pixels (the
  paper subtracts the dataset mean; the public code hard-coded min/max constants instead);
* ``per_frame``: each frame minus its median, over 1.4826 x its median absolute deviation (floored at
  ``PER_FRAME_MIN_SCALE`` counts), clipped to +-``PER_FRAME_CLIP``. The per-sequence and per-NUC offsets
  (hundreds of counts) vanish, and the 1-2 K of scene contrast fill the input range.
RGB: per-channel mean/std of 0..255 values. IMU: per-channel mean/std of gyro (rad s^-1), accel
(m s^-2) and dt (s) over all training windows; a std floor keeps a constant channel (single-rate
dt) finite: ``std >= 0.05 |mean| + 1e-6``.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from hybrid_tio.core import atomic
from hybrid_tio.core.errors import DataError

ThermalMode = Literal["global", "per_frame"]
PER_FRAME_MIN_SCALE = 2.0
"""Floor of a frame's robust scale, counts (the temporal noise is about 2 counts)."""
PER_FRAME_CLIP = 8.0
"""|normalised value| bound of ``per_frame`` (hot and dead pixels)."""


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
        x = counts.astype(np.float32)
        if self.thermal_mode == "global":
            return ((x - self.thermal_mean) / self.thermal_std).astype(np.float32)
        med = np.median(x, axis=(-2, -1), keepdims=True)
        mad = np.median(np.abs(x - med), axis=(-2, -1), keepdims=True)
        scale = np.maximum(np.float32(1.4826) * mad, np.float32(PER_FRAME_MIN_SCALE))
        return np.clip((x - med) / scale, -PER_FRAME_CLIP, PER_FRAME_CLIP).astype(np.float32)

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
    if norm.thermal_mode not in ("global", "per_frame"):
        raise DataError(path, f"thermal_mode must be 'global' or 'per_frame', got {norm.thermal_mode!r}")
    return norm
