"""RGB camera model: lambertian lamp lighting of textured albedo, emission, smoke, auto-exposure, sensor noise.

Linear radiance L = albedo * (ambient + sum of lamp terms) * illumination(condition) + emission; smoke applies
Beer-Lambert extinction on the lamp-to-surface paths and, with airlight, on the surface-to-camera path:
L' = tau L + (1 - tau) A, tau = exp(-sigma * range). Auto-exposure scales the mean to ``exposure_target`` within
[min_gain, max_gain] (exposure first, then analogue gain), electrons follow shot + read noise, then vignetting, a
12-bit ADC and a gamma LUT to 8 bit. ``dark`` and ``poor`` lower the illumination, so AE runs out of range: the
image gets darker and noisier.
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from hybrid_tio.core.errors import ConfigError
from hybrid_tio.core.sensors import CameraSensor
from hybrid_tio.sim.raycast import SurfaceHit
from hybrid_tio.sim.scene import Scene
from hybrid_tio.sim.surface import near_box, surface_albedo, surface_emission

CONDITIONS: tuple[str, ...] = ("benign", "dark", "poor")
_ADC_MAX = 4095  # 12-bit sensor ADC before the gamma LUT


@dataclass
class RgbCameraConfig:
    """RGB camera and lighting parameters."""

    exposure_target: float = 0.18
    """Mean linear image value auto-exposure aims for (0..1 full scale)."""
    ae_speed: float = 0.3
    """Auto-exposure adaptation per frame (fraction of the log-gain error corrected)."""
    min_gain: float = 0.02
    """Smallest total exposure x gain relative to nominal."""
    max_exposure: float = 1.0
    """Longest exposure relative to nominal; beyond it the analogue gain rises."""
    max_gain: float = 4.0
    """Largest total exposure x gain relative to nominal."""
    full_well_e: float = 6000.0
    """Electrons at full scale at nominal exposure and unit gain, e-."""
    read_noise_e: float = 4.0
    """Read noise, e- rms."""
    gamma: float = 2.2
    """Display gamma of the 8-bit encoding."""
    ambient_light: float = 0.25
    """Uniform fill light (indirect bounce), relative to lamp light at 1 m."""
    fill_path_m: float = 2.0
    """Nominal smoke path length of the fill light, m (smoke extinction applies to it)."""
    lamp_intensity: float = 1.2
    """Lamp intensity: irradiance at 1 m straight below a lamp (relative units)."""
    illumination: dict[str, float] | None = None
    """Light level per condition (None: benign 1.0, dark 0.015, poor 0.12)."""
    poor_flicker: float = 0.25
    """Relative amplitude of the light flicker in the ``poor`` condition (slow, irregular)."""
    airlight: float = 0.004
    """Smoke airlight radiance relative to a white surface under nominal light (sooty smoke scatters little)."""
    vignetting: float = 0.35
    """Relative brightness loss at the image corners."""
    blur_sigma_px: float = 0.4
    """Gaussian optics blur, px."""
    max_lamps: int = 6
    """Most lamps that light one frame (the nearest to the viewed points)."""

    def check(self) -> None:
        """Raise ``ConfigError`` naming the first impossible field."""
        rules = [("exposure_target", 0 < self.exposure_target < 1, "must be in (0, 1)"),
                 ("ae_speed", 0 < self.ae_speed <= 1, "must be in (0, 1]"),
                 ("min_gain", 0 < self.min_gain <= self.max_gain, "must be in (0, max_gain]"),
                 ("max_exposure", self.max_exposure > 0, "must be > 0"),
                 ("full_well_e", self.full_well_e > 0, "must be > 0 e-"),
                 ("gamma", self.gamma > 0, "must be > 0"),
                 ("max_lamps", self.max_lamps >= 0, "must be >= 0"),
                 ("illumination", self.illumination is None or set(CONDITIONS) <= set(self.illumination),
                  f"must give a level for each of {CONDITIONS}")]
        rules += [(k, getattr(self, k) >= 0, "must be >= 0")
                  for k in ("read_noise_e", "ambient_light", "lamp_intensity", "poor_flicker", "airlight",
                            "vignetting", "blur_sigma_px", "fill_path_m")]
        for name, ok, msg in rules:
            if not ok:
                raise ConfigError(f"RgbCameraConfig.{name}: {msg} (got {getattr(self, name)!r})")


class RgbCamera:
    """Stateful RGB camera (auto-exposure state and noise stream): call :meth:`render` once per frame in time order."""

    def __init__(self, cfg: RgbCameraConfig, sensor: CameraSensor, rng: np.random.Generator, condition: str,
                 smoke_density_per_m: float) -> None:
        cfg.check()
        if condition not in CONDITIONS:
            raise ValueError(f"RgbCamera: unknown condition {condition!r}; choose one of {CONDITIONS}")
        if smoke_density_per_m < 0:
            raise ValueError(f"RgbCamera: smoke_density_per_m must be >= 0, got {smoke_density_per_m}")
        self.cfg, self.sensor, self.condition = cfg, sensor, condition
        self.smoke_density_per_m = float(smoke_density_per_m)
        levels = cfg.illumination or {"benign": 1.0, "dark": 0.015, "poor": 0.12}
        self.light_level = float(levels[condition])
        self._flicker_phase = rng.uniform(0, 2 * np.pi, 3)
        h, w = sensor.height, sensor.width
        yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
        r2 = ((xx - (w - 1) / 2) ** 2 + (yy - (h - 1) / 2) ** 2) / (((w - 1) / 2) ** 2 + ((h - 1) / 2) ** 2)
        self._vignette = (1.0 - cfg.vignetting * r2)[..., None].astype(np.float32)
        self._rng = np.random.default_rng(rng.integers(1 << 62))
        self._gain: float | None = None
        self._gamma_lut = np.rint(255.0 * (np.arange(_ADC_MAX + 1) / _ADC_MAX) ** (1.0 / cfg.gamma)).astype(np.uint8)

    def _light(self, t_s: float) -> float:
        if self.condition != "poor":
            return self.light_level
        p = self._flicker_phase
        f = np.sin(0.7 * t_s + p[0]) + 0.5 * np.sin(2.3 * t_s + p[1]) + 0.3 * np.sin(11.0 * t_s + p[2])
        return self.light_level * float(1.0 + self.cfg.poor_flicker * f / 1.8)

    def radiance(self, t_s: float, hit: SurfaceHit, scene: Scene) -> np.ndarray:
        """(H, W, 3) float32 linear scene radiance reaching the lens (after smoke), relative units."""
        c = self.cfg
        shape = hit.depth.shape
        p = hit.point_w.reshape(-1, 3)
        n = hit.normal_w.reshape(-1, 3)
        px, py, pz = (np.ascontiguousarray(p[:, k]) for k in range(3))
        nx, ny, nz = (np.ascontiguousarray(n[:, k]) for k in range(3))
        sigma = np.float32(self.smoke_density_per_m)
        # smoke also dims the light reaching the surfaces: lamp paths exactly, the fill light over a nominal path
        E = np.full(px.shape, np.float32(c.ambient_light * np.exp(-sigma * c.fill_path_m)))
        lamps = scene.lamps
        if len(lamps):
            lamps = lamps[near_box(lamps, p, 6.0)]
            if len(lamps) > c.max_lamps:
                centre = np.array([px.mean(), py.mean(), pz.mean()])
                lamps = lamps[np.argsort(np.linalg.norm(lamps - centre, axis=1))[:c.max_lamps]]
        for lx, ly, lz in np.asarray(lamps, np.float32):  # per lamp: faster than (N, L) broadcasting here
            dx, dy, dz = lx - px, ly - py, (lz - np.float32(0.02)) - pz
            d2 = np.maximum(dx * dx + dy * dy + dz * dz, np.float32(0.05))
            cos_s = np.maximum(dx * nx + dy * ny + dz * nz, 0.0)
            term = np.float32(c.lamp_intensity) * cos_s * np.maximum(dz, 0.0) / (d2 * d2)  # both cosines, 1/d^2
            E += term * np.exp(-sigma * np.sqrt(d2)) if sigma > 0 else term
        E = E.reshape(shape)
        light = np.float32(self._light(t_s))
        emission = surface_emission(scene, hit, t_s)
        if len(scene.fire_materials):
            fire = np.isin(hit.material, scene.fire_materials)[..., None]
            emission = np.where(fire, emission, emission * light)
        else:
            emission = emission * light
        L = surface_albedo(scene, hit) * (E * light)[..., None] + emission
        if self.smoke_density_per_m > 0:
            rng_m = np.where(np.isfinite(hit.range_m), hit.range_m, 1e3)
            tau = np.exp(-self.smoke_density_per_m * rng_m)[..., None].astype(np.float32)
            L = tau * L + (1.0 - tau) * np.float32(c.airlight) * light
        return L.astype(np.float32)

    def render(self, t_s: float, hit: SurfaceHit, scene: Scene) -> np.ndarray:
        """(H, W, 3) uint8 RGB image at time ``t_s`` (s)."""
        c = self.cfg
        L = self.radiance(t_s, hit, scene)
        if c.blur_sigma_px > 0.05:
            L = cv2.GaussianBlur(L, (0, 0), c.blur_sigma_px, borderType=cv2.BORDER_REFLECT)
        want = float(np.clip(c.exposure_target / max(float(L.mean()), 1e-6), c.min_gain, c.max_gain))
        g = want if self._gain is None else float(self._gain * (want / self._gain) ** c.ae_speed)  # log-domain step
        self._gain = g
        exposure = min(g, c.max_exposure)
        analog = g / exposure
        electrons = L * self._vignette * np.float32(exposure * c.full_well_e)
        noise = np.sqrt(np.maximum(electrons, 0.0) + np.float32(c.read_noise_e ** 2))
        electrons = electrons + noise * self._rng.standard_normal(electrons.shape, np.float32)
        code = np.clip(electrons * np.float32(analog / c.full_well_e * _ADC_MAX), 0.0, _ADC_MAX).astype(np.uint16)
        return self._gamma_lut[code]  # 12-bit ADC code -> gamma-encoded 8 bit
