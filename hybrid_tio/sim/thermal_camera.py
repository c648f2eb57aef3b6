"""Uncooled microbolometer (LWIR) camera model: raw 14-bit counts in 16-bit words, no AGC.

Per frame: surface temperature -> band radiance with emissivity and reflection
(S = eps L(T) + (1 - eps) L(T_refl)) and weak LWIR smoke extinction with path radiance -> apparent temperature ->
counts (linear ``counts_per_kelvin`` around ``offset_counts``, or Planck R, B, F, O) -> optics blur -> bolometer lag
(first-order, tau) -> per-pixel gain/offset fixed pattern, column stripes, vignetting, residual NUC offset and an
offset drift growing since the last NUC -> temporal noise (NETD) -> dead/hot pixels -> clip to 14 bit.

The lag is the exponential response y(t) = int_0^inf x(t - s) exp(-s / tau) / tau ds, so a rotating camera smears
within a frame (about omega tau: 1 deg, 2.7 px of the compact 128 px / 45 deg image, at 100 deg/s with tau = 10 ms;
10 px at the paper's 464 px), even when the frame interval is many tau and the previous frame has faded. Given the
camera's orientation over the frame (``rotation_at``), ``render`` integrates that response over ``lag_subframes``
sub-frame bins of the kernel (within ``4 tau`` of the frame time; the rest of the frame interval goes into the last
bin), taking each bin's image as the frame's own, warped by the rotation since (the homography K R_a^T R_b K^-1:
rotation dominates the image motion over milliseconds; translation parallax is ignored; pixels that came into view
within the bin keep the frame's own value). Without ``rotation_at``
the update is the discrete first-order step, as from a still camera. Figure: ``python benchmarks/sim_fidelity.py``
writes ``runs/sim_fidelity/bolometer_smear.png`` (measured mean shift against omega tau f).

NUC (flat-field correction): every ``nuc_interval_s`` (uniform range, between consecutive NUC starts) the shutter
closes for ``nuc_freeze_s``; frames inside the freeze repeat the last frame bit-identically; afterwards the drift
restarts from zero and the residual offset steps. Band radiance uses the Planck form L(T) ~ 1 / (exp(B / T) - 1)
with B = ``planck_b_k`` (an 8-14 um camera).
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from hybrid_tio.core.errors import ConfigError
from hybrid_tio.core.sensors import CameraSensor, Radiometry
from hybrid_tio.sim.raycast import SurfaceHit
from hybrid_tio.sim.scene import Scene
from hybrid_tio.sim.surface import surface_temperature


@dataclass
class ThermalCameraConfig:
    """Thermal camera parameters (defaults: a FLIR Boson/A65-class uncooled camera)."""

    netd_k: float = 0.045
    """Temporal noise (NETD), K (datasheets: < 40-50 mK)."""
    counts_per_kelvin: float = 50.0
    """Responsivity at ``reference_kelvin``, counts K^-1 (about 50 for an A65)."""
    offset_counts: float = 8192.0
    """Counts at ``reference_kelvin`` (mid 14-bit range)."""
    reference_kelvin: float = 293.15
    """Reference temperature of the radiometric model, K."""
    use_planck: bool = False
    """True: counts = R / (exp(B / T) - F) + O with R, O matched to the slope/offset above; False: linear."""
    planck_b_k: float = 1428.0
    """Planck B constant, K (A65 ~ 1428)."""
    planck_f: float = 1.0
    """Planck F constant."""
    bit_depth: int = 14
    """ADC bits; output clipped to [0, 2^bits - 1] in uint16."""
    reflected_k: float | None = None
    """Apparent temperature of the reflected surroundings, K (None: the scene's ambient)."""
    lwir_smoke_ratio: float = 0.02
    """LWIR smoke extinction / visible extinction (LWIR passes smoke: about 1/50)."""
    blur_sigma_px: float = 0.6
    """Gaussian optics blur, px (at the paper's 464 px width; scaled with image width)."""
    lag_tau_s: float = 0.010
    """Bolometer thermal time constant, s (8-12 ms)."""
    lag_subframes: int = 4
    """Sub-frame bins over which the lag's response to a rotating view is integrated (1: no smear)."""
    fpn_gain_std: float = 0.01
    """Std of the per-pixel relative gain after NUC."""
    fpn_offset_std_counts: float = 3.0
    """Std of the per-pixel residual offset after NUC, counts."""
    column_stripe_std_counts: float = 2.0
    """Std of per-column offsets, counts."""
    vignetting_counts: float = -30.0
    """Radial shading at the image corners relative to the centre, counts (negative: corners read colder)."""
    drift_counts_per_s_since_nuc: float = 0.10
    """Std of the global offset drift rate, restarted at each NUC, counts s^-1."""
    drift_pattern_counts_per_s: float = 0.05
    """Std of the spatially smooth per-pixel offset drift rate, counts s^-1."""
    nuc_interval_s: tuple[float, float] = (30.0, 150.0)
    """Range of times between consecutive NUC starts, s (paper: every 30-150 s)."""
    nuc_freeze_s: tuple[float, float] = (0.4, 1.0)
    """Range of freeze durations, s (Tau2 ~ 0.4 s, Lepton ~ 0.9 s)."""
    nuc_offset_step_std_counts: float = 8.0
    """Std of the global offset step after a NUC, counts."""
    nuc_pixel_step_std_counts: float = 1.5
    """Std of the per-pixel offset change after a NUC, counts."""
    dead_pixel_fraction: float = 2e-4
    """Fraction of dead pixels (read 0)."""
    hot_pixel_fraction: float = 2e-4
    """Fraction of hot pixels (read full scale)."""

    def check(self) -> None:
        """Raise ``ConfigError`` naming the first impossible field."""
        lo, hi = self.nuc_interval_s
        f0, f1 = self.nuc_freeze_s
        rules = [("counts_per_kelvin", self.counts_per_kelvin > 0, "must be > 0"),
                 ("lag_subframes", self.lag_subframes >= 1, "must be >= 1"),
                 ("reference_kelvin", self.reference_kelvin > 0, "must be > 0 K"),
                 ("planck_b_k", self.planck_b_k > 0, "must be > 0 K"),
                 ("bit_depth", 8 <= self.bit_depth <= 16, "must be in [8, 16]"),
                 ("offset_counts", 0 < self.offset_counts < 2 ** self.bit_depth, "must lie inside the ADC range"),
                 ("nuc_interval_s", 0 < lo <= hi, "must be a range 0 < lo <= hi"),
                 ("nuc_freeze_s", 0 <= f0 <= f1 < lo, "must be a range 0 <= lo <= hi < nuc_interval_s[0]"),
                 ("dead_pixel_fraction", 0 <= self.dead_pixel_fraction + self.hot_pixel_fraction <= 1,
                  "dead + hot fractions must be in [0, 1]"),
                 ("reflected_k", self.reflected_k is None or self.reflected_k > 0, "must be > 0 K")]
        rules += [(k, getattr(self, k) >= 0, "must be >= 0")
                  for k in ("netd_k", "lwir_smoke_ratio", "blur_sigma_px", "lag_tau_s", "fpn_gain_std",
                            "fpn_offset_std_counts", "column_stripe_std_counts", "drift_counts_per_s_since_nuc",
                            "drift_pattern_counts_per_s", "nuc_offset_step_std_counts", "nuc_pixel_step_std_counts",
                            "hot_pixel_fraction")]
        for name, ok, msg in rules:
            if not ok:
                raise ConfigError(f"ThermalCameraConfig.{name}: {msg} (got {getattr(self, name)!r})")


def _band(T: np.ndarray, B: float) -> np.ndarray:
    return 1.0 / np.expm1(B / T)


def _smooth_field(rng: np.random.Generator, h: int, w: int, cells: int = 4) -> np.ndarray:
    """Unit-std spatially smooth random field (bicubic upsampling of a coarse Gaussian grid)."""
    g = rng.standard_normal((cells + 1, cells + 1)).astype(np.float32)
    f = cv2.resize(g, (w, h), interpolation=cv2.INTER_CUBIC)
    return (f - f.mean()) / max(float(f.std()), 1e-6)


class ThermalCamera:
    """Stateful thermal camera: call :meth:`render` once per frame in increasing time."""

    def __init__(self, cfg: ThermalCameraConfig, sensor: CameraSensor, rng: np.random.Generator,
                 duration_s: float) -> None:
        cfg.check()
        lo, hi = cfg.nuc_interval_s
        f0, f1 = cfg.nuc_freeze_s
        self.cfg, self.sensor = cfg, sensor
        h, w = sensor.height, sensor.width
        self._full = float(2 ** cfg.bit_depth - 1)
        self._gain = (1.0 + cfg.fpn_gain_std * rng.standard_normal((h, w))).astype(np.float32)
        yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
        r2 = ((xx - (w - 1) / 2) ** 2 + (yy - (h - 1) / 2) ** 2) / (((w - 1) / 2) ** 2 + ((h - 1) / 2) ** 2)
        self._fixed = (cfg.fpn_offset_std_counts * rng.standard_normal((h, w))
                       + cfg.column_stripe_std_counts * rng.standard_normal((1, w))
                       + cfg.vignetting_counts * r2).astype(np.float32)
        self._drift_pattern = _smooth_field(rng, h, w) * np.float32(cfg.drift_pattern_counts_per_s)
        n = h * w
        bad = rng.permutation(n)
        n_dead, n_hot = int(round(cfg.dead_pixel_fraction * n)), int(round(cfg.hot_pixel_fraction * n))
        self._dead, self._hot = bad[:n_dead], bad[n_dead:n_dead + n_hot]
        # NUC schedule: the previous NUC started a random phase before t = 0
        t = -rng.uniform(0.0, 1.0) * rng.uniform(lo, hi)
        self._schedule: list[tuple[float, float]] = []
        while True:
            t += rng.uniform(lo, hi)
            if t >= duration_s:
                break
            self._schedule.append((t, t + rng.uniform(f0, f1)))
        k = len(self._schedule) + 1
        self._steps = [(cfg.nuc_offset_step_std_counts * rng.standard_normal(),
                        (cfg.nuc_pixel_step_std_counts * rng.standard_normal((h, w))).astype(np.float32),
                        cfg.drift_counts_per_s_since_nuc * rng.standard_normal()) for _ in range(k)]
        self.nuc_freezes: list[tuple[float, float]] = [(a, min(b, duration_s)) for a, b in self._schedule]
        """True freeze intervals [t_start_s, t_end_s] (s), clipped to [0, duration_s]."""
        self._noise_rng = np.random.default_rng(rng.integers(1 << 62))
        self._rad = self.radiometry()
        self._k = 0  # NUCs completed
        self._t_nuc = 0.0  # end time of the last completed NUC (drift origin); drift starts at t = 0
        self._offset = self._steps[0][1] + np.float32(self._steps[0][0])
        self._drift_rate = self._steps[0][2]
        self._lag: np.ndarray | None = None
        self._last_t = -np.inf
        self._last: np.ndarray | None = None

    def radiometry(self) -> Radiometry:
        """Counts <-> kelvin of this camera (ignoring fixed pattern and drift), for ``sequence.yaml``."""
        c = self.cfg
        if not c.use_planck:
            return Radiometry(counts_per_kelvin=c.counts_per_kelvin, offset_counts=c.offset_counts,
                              reference_kelvin=c.reference_kelvin, planck=None)
        B, F, T0 = c.planck_b_k, c.planck_f, c.reference_kelvin
        e = np.exp(B / T0)
        R = c.counts_per_kelvin * T0 * T0 * (e - F) ** 2 / (B * e)
        O_counts = c.offset_counts - R / (e - F)  # Planck's O (``O`` alone reads like a zero)
        return Radiometry(counts_per_kelvin=None, offset_counts=c.offset_counts, reference_kelvin=T0,
                          planck={"R": float(R), "B": float(B), "F": float(F), "O": float(O_counts)})

    def ideal_counts(self, t_s: float, hit: SurfaceHit, scene: Scene, smoke_density_per_m: float = 0.0) -> np.ndarray:
        """(H, W) float32 noise-free counts of the scene radiance (no blur, lag or fixed pattern)."""
        c = self.cfg
        B = np.float32(c.planck_b_k)
        T = surface_temperature(scene, hit, t_s)
        eps = scene.materials.emissivity[hit.material]
        T_refl = c.reflected_k if c.reflected_k is not None else scene.cfg.ambient_k
        L = eps * _band(T, B) + (1.0 - eps) * np.float32(_band(T_refl, B))
        sigma = np.float32(smoke_density_per_m * c.lwir_smoke_ratio)
        if sigma > 0:
            tau = np.exp(-sigma * np.where(np.isfinite(hit.range_m), hit.range_m, np.float32(1e3)))
            L = tau * L + (1.0 - tau) * np.float32(_band(scene.smoke_temperature_k, B))
        T_app = B / np.log1p(1.0 / L)
        return self._rad.counts_from_kelvin(T_app).astype(np.float32)

    def lag_bins(self, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
        """Sub-frame offsets before the frame time (s) and weights of the lag kernel over a frame interval ``dt_s``:
        the weights sum to ``1 - exp(-dt_s / tau)``, the share of the new frame in a first-order step."""
        tau = self.cfg.lag_tau_s
        span = min(dt_s, 4.0 * tau)
        edges = np.linspace(0.0, span, self.cfg.lag_subframes + 1)
        mass = np.exp(-edges / tau)
        weights = mass[:-1] - mass[1:]
        weights[-1] += mass[-1] - np.exp(-dt_s / tau)  # the kernel's tail beyond 4 tau
        # each bin at its kernel-weighted mean offset
        centre = tau + (edges[:-1] * mass[:-1] - edges[1:] * mass[1:]) / np.maximum(mass[:-1] - mass[1:], 1e-300)
        return centre, weights

    def _smeared(self, x: np.ndarray, t_s: float, dt_s: float, rotation_at) -> np.ndarray:
        """Lag-kernel-weighted sum of ``x`` warped to the camera orientations of the sub-frame bins."""
        offsets, weights = self.lag_bins(dt_s)
        R = rotation_at(np.concatenate([[t_s], t_s - offsets]))  # (1 + bins, 3, 3) R_world_cam
        K, Kinv = self.sensor.K, np.linalg.inv(self.sensor.K)
        h, w = x.shape
        out = np.zeros_like(x)
        for Rb, wt in zip(R[1:], weights):
            H = K @ R[0].T @ Rb @ Kinv  # pixel of the frame at t_s seen at that earlier time
            past = cv2.warpPerspective(x, H, (w, h), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                                       borderMode=cv2.BORDER_CONSTANT, borderValue=float("nan"))
            # what came into view since is not rendered: those pixels keep the frame's own value (a replicated
            # border would be a pattern fixed in the image, which image-motion estimators lock onto)
            out += np.float32(wt) * np.where(np.isnan(past), x, past)
        return out

    def render(self, t_s: float, hit: SurfaceHit, scene: Scene, smoke_density_per_m: float = 0.0,
               rotation_at=None) -> np.ndarray:
        """(H, W) uint16 raw counts at time ``t_s`` (s). Call once per frame in increasing time; during a NUC freeze
        the last frame before the freeze is returned bit-identically, after it the offset steps.

        ``rotation_at(times_s) -> (n, 3, 3)`` gives the camera's ``R_world_cam`` at earlier times within the frame
        interval, for the bolometer lag's smear under rotation (module doc); None: a still camera."""
        if t_s <= self._last_t:
            raise ValueError(f"ThermalCamera.render: time {t_s} s is not after the previous frame {self._last_t} s")
        c = self.cfg
        while self._k < len(self._schedule) and self._schedule[self._k][1] <= t_s:
            self._k += 1
            g, pix, rate = self._steps[self._k]
            self._offset = self._offset + pix + np.float32(g)
            self._drift_rate = rate
            self._t_nuc = self._schedule[self._k - 1][1]
            self._lag = None
        frozen = self._k < len(self._schedule) and self._schedule[self._k][0] <= t_s
        if frozen and self._last is not None:
            self._last_t = t_s
            return self._last.copy()
        x = self.ideal_counts(t_s, hit, scene, smoke_density_per_m)
        sigma = c.blur_sigma_px * self.sensor.width / 464.0
        if sigma > 0.05:
            x = cv2.GaussianBlur(x, (0, 0), sigma, borderType=cv2.BORDER_REFLECT)
        if self._lag is None or c.lag_tau_s <= 0:
            self._lag = x
        elif rotation_at is None or c.lag_subframes <= 1:
            a = np.float32(1.0 - np.exp(-(t_s - self._last_t) / c.lag_tau_s))
            self._lag = self._lag + a * (x - self._lag)
        else:
            keep = np.float32(np.exp(-(t_s - self._last_t) / c.lag_tau_s))
            self._lag = keep * self._lag + self._smeared(x, t_s, t_s - self._last_t, rotation_at)
        off0 = np.float32(c.offset_counts)
        dt = np.float32(t_s - self._t_nuc)
        y = (off0 + self._gain * (self._lag - off0) + self._fixed + self._offset
             + dt * (np.float32(self._drift_rate) + self._drift_pattern))
        y += np.float32(c.netd_k * c.counts_per_kelvin) * self._noise_rng.standard_normal(y.shape, np.float32)
        flat = y.reshape(-1)
        flat[self._dead] = 0.0
        flat[self._hot] = self._full
        out = np.clip(np.rint(y), 0.0, self._full).astype(np.uint16)
        self._last_t = t_s
        self._last = out
        return out.copy()
