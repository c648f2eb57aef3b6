"""Zero-velocity (stance / standstill) detectors on raw IMU samples.

The four standard detectors of OpenShoe / pyshoe (Skog et al. 2010), each a windowed test
statistic ``T_k`` that is small when the sensor is still; zero velocity is declared where
``T_k < gamma``:

- SHOE (GLRT): ``T = (1/W) sum ||a_i - g abar/||abar|| ||^2 / sigma_a^2 + ||w_i||^2 / sigma_g^2``
- MV:          ``T = (1/W) sum ||a_i - abar||^2 / sigma_a^2``
- MAG:         ``T = (1/W) sum (||a_i|| - g)^2 / sigma_a^2``
- ARE:         ``T = (1/W) sum ||w_i||^2 / sigma_g^2``

plus a gait-adaptive detector (``adaptive_mask``) whose threshold follows the local stance and
swing levels of the SHOE statistic, so that one setting serves slow walking, fast gait and long
stops (see ``AdaptiveConfig``).

Inputs are (N,3) arrays in the IMU frame: accel = specific force (m s^-2), gyro (rad s^-1). The
window is centred on each sample (W samples; shortened at the ends of the array). ``sigma_a`` and
``sigma_g`` are per-sample white-noise standard deviations; when they come from the sensor's noise
densities (``sample_sigmas``) the statistics are in units of the noise floor (a still, noise-only
IMU gives SHOE ~ 6, MV ~ 3, MAG ~ 1, ARE ~ 3), which makes thresholds portable between IMUs.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from hybrid_tio.core.conventions import GRAVITY_W

G = float(np.linalg.norm(GRAVITY_W))
"""Magnitude of gravity, m s^-2."""

DetectorName = Literal["shoe", "are", "mv", "mag", "adaptive"]
DETECTORS: tuple[str, ...] = ("shoe", "are", "mv", "mag", "adaptive")


@dataclass
class DetectorParams:
    """Window and threshold of one fixed-threshold detector."""

    window: int = 5
    """W, samples in the centred window (pyshoe: 5 at 200 Hz; OpenShoe: 3 at 820 Hz)."""
    gamma: float = 300.0
    """Threshold gamma on the statistic (noise-floor units when sigmas come from the sensor)."""


@dataclass
class AdaptiveConfig:
    """Gait-adaptive threshold on log SHOE: midway (in log space) between the local stance level
    (low quantile) and the local swing level (high quantile) over a context window, clamped to
    ``[gamma_min, gamma_max]``. Where the context shows no stance/swing contrast (a long stop or
    steady motion) the last threshold seen during gait is held (the first one before any gait;
    ``gamma_min`` when the whole record is one regime)."""

    window: int = 5
    """W of the underlying SHOE statistic, samples."""
    context_s: float = 2.0
    """Length of the centred context window used for the local levels, s (>= one gait cycle)."""
    low_quantile: float = 0.1
    """Quantile taken as the local stance level."""
    high_quantile: float = 0.9
    """Quantile taken as the local swing level."""
    mix: float = 0.3
    """Position of the threshold between the two levels in log space (0 = stance, 1 = swing)."""
    gamma_min: float = 50.0
    """Lowest threshold: anything below is still (noise-floor units; a still IMU gives ~6)."""
    gamma_max: float = 1.0e5
    """Highest threshold: anything above is moving."""
    min_contrast: float = 300.0
    """Swing/stance level ratio below which the context is treated as one regime."""


@dataclass
class ZvDetectorConfig:
    """Zero-velocity detection settings."""

    detector: DetectorName = "adaptive"
    """Which detector drives the updates: shoe | are | mv | mag | adaptive."""
    sigma_accel: float | None = None
    """Per-sample accelerometer sigma, m s^-2; None = noise density x sqrt(rate) of the sensor
    (OpenShoe uses 0.01)."""
    sigma_gyro: float | None = None
    """Per-sample gyro sigma, rad s^-1; None = from the sensor (OpenShoe uses 0.1 deg/s)."""
    min_sigma_accel: float = 1.0e-3
    """Floor on the accel sigma, m s^-2 (a near-noiseless simulated IMU would make T explode)."""
    min_sigma_gyro: float = 1.0e-4
    """Floor on the gyro sigma, rad s^-1."""
    min_run_s: float = 0.03
    """Stance runs and swing gaps shorter than this are removed from the mask, s."""
    shoe: DetectorParams = field(default_factory=lambda: DetectorParams(5, 300.0))
    """SHOE/GLRT window and threshold."""
    are: DetectorParams = field(default_factory=lambda: DetectorParams(5, 150.0))
    """ARE window and threshold."""
    mv: DetectorParams = field(default_factory=lambda: DetectorParams(5, 150.0))
    """MV window and threshold."""
    mag: DetectorParams = field(default_factory=lambda: DetectorParams(5, 50.0))
    """MAG window and threshold."""
    adaptive: AdaptiveConfig = field(default_factory=AdaptiveConfig)
    """Gait-adaptive detector."""


# ----------------------------------------------------------------------------- helpers
def _check(accel: np.ndarray | None, gyro: np.ndarray | None, window: int) -> int:
    n = None
    for name, x in (("accel", accel), ("gyro", gyro)):
        if x is None:
            continue
        if x.ndim != 2 or x.shape[1] != 3:
            raise ValueError(f"{name} must have shape (N, 3), got {x.shape}")
        if n is not None and len(x) != n:
            raise ValueError(f"accel and gyro lengths differ: {n} vs {len(x)}")
        n = len(x)
    if window < 1:
        raise ValueError(f"window must be >= 1 sample, got {window}")
    return int(n or 0)


def window_sum(x: np.ndarray, window: int) -> tuple[np.ndarray, np.ndarray]:
    """Sums of ``x`` (N,...) over centred windows of ``window`` samples, truncated at the ends.

    Returns (sums (N,...), counts (N,)). Sample k's window is ``[k - W//2, k - W//2 + W)``.
    """
    n = len(x)
    c = np.concatenate([np.zeros((1,) + x.shape[1:]), np.cumsum(x, axis=0)])
    k = np.arange(n)
    lo = np.clip(k - window // 2, 0, n)
    hi = np.clip(k - window // 2 + window, 0, n)
    return c[hi] - c[lo], (hi - lo).astype(np.float64)


def sample_sigmas(accel_noise_density: float, gyro_noise_density: float, rate_hz: float) -> tuple[float, float]:
    """Per-sample white-noise sigmas (m s^-2, rad s^-1) from continuous noise densities and rate."""
    s = np.sqrt(rate_hz)
    return float(accel_noise_density * s), float(gyro_noise_density * s)


# ----------------------------------------------------------------------------- statistics
def shoe(accel: np.ndarray, gyro: np.ndarray, window: int, sigma_a: float, sigma_g: float, g: float = G) -> np.ndarray:
    """SHOE / GLRT statistic per sample (dimensionless)."""
    _check(accel, gyro, window)
    sa, cnt = window_sum(accel, window)
    sq, _ = window_sum(np.sum(accel**2, axis=1), window)
    sw, _ = window_sum(np.sum(gyro**2, axis=1), window)
    norm = np.linalg.norm(sa, axis=1)
    u = sa / np.maximum(norm, 1e-12)[:, None]
    # sum_i ||a_i - g u||^2 = sum ||a_i||^2 - 2 g u . sum a_i + W g^2
    acc_term = sq - 2.0 * g * np.sum(u * sa, axis=1) + cnt * g * g
    return (np.maximum(acc_term, 0.0) / sigma_a**2 + sw / sigma_g**2) / cnt


def mv(accel: np.ndarray, window: int, sigma_a: float) -> np.ndarray:
    """Moving-variance statistic per sample (dimensionless)."""
    _check(accel, None, window)
    sa, cnt = window_sum(accel, window)
    sq, _ = window_sum(np.sum(accel**2, axis=1), window)
    var = sq - np.sum(sa**2, axis=1) / cnt
    return np.maximum(var, 0.0) / (sigma_a**2 * cnt)


def mag(accel: np.ndarray, window: int, sigma_a: float, g: float = G) -> np.ndarray:
    """Acceleration-magnitude statistic per sample (dimensionless)."""
    _check(accel, None, window)
    s, cnt = window_sum((np.linalg.norm(accel, axis=1) - g) ** 2, window)
    return s / (sigma_a**2 * cnt)


def are(gyro: np.ndarray, window: int, sigma_g: float) -> np.ndarray:
    """Angular-rate-energy statistic per sample (dimensionless)."""
    _check(None, gyro, window)
    s, cnt = window_sum(np.sum(gyro**2, axis=1), window)
    return s / (sigma_g**2 * cnt)


def clean_mask(mask: np.ndarray, min_run: int) -> np.ndarray:
    """Remove swing gaps, then stance runs, shorter than ``min_run`` samples (interior runs only for gaps)."""
    out = np.asarray(mask, bool).copy()
    if min_run <= 1 or len(out) == 0:
        return out
    for value in (False, True):
        starts, ends = runs(out == value)
        for s, e in zip(starts, ends):
            interior = s > 0 and e < len(out)
            if e - s < min_run and (value or interior):
                out[s:e] = not value
    return out


def runs(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Start and end (exclusive) indices of the True runs of a boolean mask."""
    m = np.concatenate([[False], np.asarray(mask, bool), [False]])
    d = np.diff(m.astype(np.int8))
    return np.flatnonzero(d == 1), np.flatnonzero(d == -1)


def adaptive_threshold(stat: np.ndarray, context: int, cfg: AdaptiveConfig) -> np.ndarray:
    """Per-sample threshold of the gait-adaptive detector (see ``AdaptiveConfig``) for a SHOE statistic."""
    n = len(stat)
    logs = np.log(np.maximum(stat, 1e-12))
    stride = max(1, context // 8)
    centres = np.arange(0, n, stride)
    half = context // 2
    lo_q = np.empty(len(centres))
    hi_q = np.empty(len(centres))
    for j, c in enumerate(centres):
        seg = logs[max(0, c - half):min(n, c + half + 1)]
        lo_q[j], hi_q[j] = np.quantile(seg, [cfg.low_quantile, cfg.high_quantile])
    log_gamma = np.clip(lo_q + cfg.mix * (hi_q - lo_q), np.log(cfg.gamma_min), np.log(cfg.gamma_max))
    valid = (hi_q - lo_q) >= np.log(cfg.min_contrast)
    # a threshold is trusted only where the contexts half a window either side show gait too, so
    # that the value held through a stop never comes from a context that is mostly stop
    k = max(1, half // stride)
    padded = np.concatenate([np.zeros(k, bool), valid, np.zeros(k, bool)])
    trusted = valid & padded[:-2 * k] & padded[2 * k:]
    if not trusted.any():
        trusted = valid
    if not trusted.any():
        return np.full(n, cfg.gamma_min)
    # one-regime stretches (a long stop, steady motion) hold the nearest earlier trusted threshold
    last = np.maximum.accumulate(np.where(trusted, np.arange(len(centres)), -1))
    held = log_gamma[np.where(last >= 0, last, int(np.argmax(trusted)))]
    held[trusted] = log_gamma[trusted]
    return np.exp(np.interp(np.arange(n), centres, held))


def statistic(name: str, accel: np.ndarray, gyro: np.ndarray, sigma_a: float, sigma_g: float,
              cfg: ZvDetectorConfig) -> np.ndarray:
    """The named detector's per-sample statistic (``adaptive`` uses SHOE)."""
    if name == "shoe":
        return shoe(accel, gyro, cfg.shoe.window, sigma_a, sigma_g)
    if name == "adaptive":
        return shoe(accel, gyro, cfg.adaptive.window, sigma_a, sigma_g)
    if name == "mv":
        return mv(accel, cfg.mv.window, sigma_a)
    if name == "mag":
        return mag(accel, cfg.mag.window, sigma_a)
    if name == "are":
        return are(gyro, cfg.are.window, sigma_g)
    raise ValueError(f"unknown zero-velocity detector {name!r}; choose from {DETECTORS}")


def resolve_sigmas(cfg: ZvDetectorConfig, accel_noise_density: float, gyro_noise_density: float,
                   rate_hz: float) -> tuple[float, float]:
    """Per-sample (sigma_a, sigma_g) from the config, or from the sensor's noise densities, floored."""
    sa, sg = sample_sigmas(accel_noise_density, gyro_noise_density, rate_hz)
    sa = cfg.sigma_accel if cfg.sigma_accel is not None else sa
    sg = cfg.sigma_gyro if cfg.sigma_gyro is not None else sg
    return max(sa, cfg.min_sigma_accel), max(sg, cfg.min_sigma_gyro)


def detect(accel: np.ndarray, gyro: np.ndarray, rate_hz: float, sigma_a: float, sigma_g: float,
           cfg: ZvDetectorConfig, name: str | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Run detector ``name`` (default ``cfg.detector``). Returns (statistic (N,), zero-velocity mask (N,) bool)."""
    name = name or cfg.detector
    stat = statistic(name, accel, gyro, sigma_a, sigma_g, cfg)
    if name == "adaptive":
        context = max(3, int(round(cfg.adaptive.context_s * rate_hz)))
        mask = stat < adaptive_threshold(stat, context, cfg.adaptive)
    else:
        mask = stat < getattr(cfg, name).gamma
    return stat, clean_mask(mask, int(round(cfg.min_run_s * rate_hz)))


def mask_from_intervals(stamps_ns: np.ndarray, intervals_ns: np.ndarray) -> np.ndarray:
    """Boolean mask (N,) of the stamps inside any closed interval ``[t0, t1]`` of ``intervals_ns`` (K,2)."""
    t = np.asarray(stamps_ns)
    mask = np.zeros(len(t), bool)
    for a, b in np.asarray(intervals_ns, dtype=np.int64).reshape(-1, 2):
        mask[np.searchsorted(t, a, side="left"):np.searchsorted(t, b, side="right")] = True
    return mask


def precision_recall(mask: np.ndarray, truth: np.ndarray) -> tuple[float, float]:
    """Precision and recall of a zero-velocity mask against a true stance mask (NaN when undefined)."""
    mask, truth = np.asarray(mask, bool), np.asarray(truth, bool)
    if mask.shape != truth.shape:
        raise ValueError(f"mask and truth shapes differ: {mask.shape} vs {truth.shape}")
    tp = float(np.sum(mask & truth))
    p = tp / mask.sum() if mask.any() else float("nan")
    r = tp / truth.sum() if truth.any() else float("nan")
    return p, r
