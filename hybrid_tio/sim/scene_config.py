"""Physical parameters of a simulated indoor scene (``SceneConfig``), with their range checks."""
from __future__ import annotations

from dataclasses import dataclass

from hybrid_tio.core.errors import ConfigError


@dataclass
class SceneConfig:
    """Physical parameters of a scene (scenario-specific defaults where a field is None)."""

    ambient_k: float = 294.0
    """Indoor air / wall temperature, K."""
    wall_offset_std_k: float = 0.4
    """Std of the per-wall-run / per-object temperature offset of passive surfaces, K."""
    wall_variation_k: float = 0.6
    """Amplitude of the smooth low-frequency temperature variation on passive surfaces, K."""
    wall_variation_scale_m: float = 2.5
    """Spatial scale (lattice spacing) of that variation, m."""
    vertical_gradient_k_per_m: float = 0.3
    """Air stratification: passive surfaces warm with height, K m^-1."""
    outer_wall_offset_k: float = -1.0
    """Outer (facade) walls are colder than inner walls by this much, K."""
    ceiling_height_m: float | None = None
    """Ceiling height, m (None: 2.7 m; 5.0 m for storage)."""
    size_scale: float = 1.0
    """Scale factor on room and corridor lengths (not on widths of doors/aisles)."""
    door_width_m: float = 1.3
    """Width of doors, m (routes need doors wider than 2 clearance + 0.25 m)."""
    door_open_fraction: float = 0.5
    """Probability that a door not needed for connectivity is open (else closed leaf or solid wall)."""
    window_probability: float = 0.6
    """Probability that a facade wall cell gets a window (with a radiator below it)."""
    window_k: float = 287.0
    """Inner surface temperature of window glass, K."""
    radiator_k: tuple[float, float] = (313.0, 330.0)
    """Radiator surface temperature range, K."""
    monitor_k: tuple[float, float] = (304.0, 312.0)
    """Monitor / computer housing temperature range, K."""
    lamp_k: tuple[float, float] = (303.0, 318.0)
    """Ceiling lamp panel temperature range, K."""
    lamp_spacing_m: float = 2.4
    """Spacing of the ceiling lamp grid, m."""
    equipment_hot_k: tuple[float, float] = (320.0, 360.0)
    """Hot equipment (ovens, stoves, incubators) temperature range, K."""
    cold_k: tuple[float, float] = (268.0, 284.0)
    """Cold objects (freezers, dewars, fridge fronts) temperature range, K."""
    fire_k: tuple[float, float] = (650.0, 950.0)
    """Burning object surface temperature range (firefighter), K."""
    fire_flicker_k: float = 60.0
    """Amplitude of the fire temperature flicker, K."""
    hot_layer_k: float = 35.0
    """Peak heating of walls/ceiling around a fire (hot gas layer), K."""
    n_fires: int | None = None
    """Number of fires (None: 2 in firefighter, 0 elsewhere)."""
    n_people: int | None = None
    """Number of walking people (None: scenario default, 1-3)."""
    clothing_k: float = 300.0
    """People's clothing surface temperature, K."""
    skin_k: float = 305.0
    """People's head/skin temperature, K."""
    person_speed_mps: tuple[float, float] = (0.9, 1.4)
    """Walking speed range of people, m s^-1."""
    smoke_density_per_m: float | None = None
    """Suggested visible-light smoke extinction, m^-1 (None: 0.8 in firefighter, 0 elsewhere)."""
    smoke_temperature_k: float | None = None
    """Temperature of the smoke (LWIR path radiance), K (None: ambient + 15 K in firefighter, ambient elsewhere)."""
    emissivity_wall: float = 0.93
    """LWIR emissivity of painted walls, ceiling and doors."""
    emissivity_floor: float = 0.95
    """LWIR emissivity of the floor."""
    emissivity_wood: float = 0.90
    """LWIR emissivity of wood, paper and cardboard."""
    emissivity_metal: float = 0.25
    """LWIR emissivity of metal (reflective)."""
    emissivity_glass: float = 0.85
    """LWIR emissivity of glass (opaque in LWIR, about 15 % reflective)."""
    emissivity_skin: float = 0.98
    """LWIR emissivity of skin and clothing."""

    def check(self) -> None:
        """Raise ``ConfigError`` naming the first impossible field."""
        rules = [("ambient_k", self.ambient_k > 0, "must be > 0 K"), ("size_scale", self.size_scale > 0, "must be > 0"),
                 ("door_width_m", 0.5 <= self.door_width_m <= 3.0, "must be in [0.5, 3] m"),
                 ("wall_variation_scale_m", self.wall_variation_scale_m > 0, "must be > 0 m"),
                 ("lamp_spacing_m", self.lamp_spacing_m > 0.7, "must be > 0.7 m"),
                 ("ceiling_height_m", self.ceiling_height_m is None or self.ceiling_height_m >= 2.4,
                  "must be >= 2.4 m (doors are 2.1 m high)")]
        rules += [(k, 0.0 <= getattr(self, k) <= 1.0, "must be in [0, 1]")
                  for k in ("door_open_fraction", "window_probability")]
        rules += [(k, 0.0 < getattr(self, k) <= 1.0, "must be in (0, 1]")
                  for k in ("emissivity_wall", "emissivity_floor", "emissivity_wood", "emissivity_metal",
                            "emissivity_glass", "emissivity_skin")]
        rules += [(k, 0 < getattr(self, k)[0] <= getattr(self, k)[1], "must be a range 0 < lo <= hi")
                  for k in ("radiator_k", "monitor_k", "lamp_k", "equipment_hot_k", "cold_k", "fire_k",
                            "person_speed_mps")]
        rules += [(k, getattr(self, k) is None or getattr(self, k) >= 0, "must be >= 0")
                  for k in ("n_fires", "n_people", "smoke_density_per_m")]
        for name, ok, msg in rules:
            if not ok:
                raise ConfigError(f"SceneConfig.{name}: {msg} (got {getattr(self, name)!r})")
