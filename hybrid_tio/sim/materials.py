"""Surface materials of a scene: texture kinds and the per-material property table (temperatures in K)."""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

# Texture kinds (column ``Materials.texture``); their patterns live in ``hybrid_tio.sim.surface``.
TEX_PLAIN, TEX_WALL, TEX_FLOOR, TEX_CEILING, TEX_BOOKS, TEX_WOOD, TEX_FABRIC = 0, 1, 2, 3, 4, 5, 6
TEX_CARTONS, TEX_SCREEN, TEX_GLASS, TEX_FIRE, TEX_SKIN, TEX_METAL = 7, 8, 9, 10, 11, 12


@dataclass
class Materials:
    """Per-material properties, one row per material (index = ``SurfaceHit.material``)."""

    temperature_k: np.ndarray
    """(M,) base surface temperature, K."""
    emissivity: np.ndarray
    """(M,) LWIR emissivity in [0, 1]."""
    albedo: np.ndarray
    """(M, 3) linear RGB albedo in [0, 1]."""
    texture: np.ndarray
    """(M,) int texture kind (TEX_* constants)."""
    emission: np.ndarray
    """(M, 3) emitted visible radiance, in units of a white surface under the nominal lamp light."""
    thermal_texture_k: np.ndarray
    """(M,) amplitude of the smooth temperature variation on this material, K."""
    flicker_k: np.ndarray
    """(M,) amplitude of the temperature flicker (fire), K."""
    passive: np.ndarray
    """(M,) bool: surface is heated by nearby heat sources and follows the vertical gradient."""


class MaterialTable:
    """Rows of material properties collected while a scene is built; ``add`` returns the new row's index."""

    def __init__(self) -> None:
        self.rows: list[tuple] = []

    def add(self, temperature_k: float, emissivity: float, albedo: Sequence[float], texture: int, *,
            thermal_texture_k: float = 0.2,
            emission: Sequence[float] = (0.0, 0.0, 0.0), flicker_k: float = 0.0, passive: bool = True) -> int:
        self.rows.append((temperature_k, emissivity, tuple(albedo), texture, tuple(emission), thermal_texture_k,
                          flicker_k, passive))
        return len(self.rows) - 1

    def build(self) -> Materials:
        """The table as typed columns (float32 / int32 / bool arrays)."""
        r = list(zip(*self.rows))
        return Materials(
            temperature_k=np.array(r[0], np.float32), emissivity=np.array(r[1], np.float32),
            albedo=np.array(r[2], np.float32), texture=np.array(r[3], np.int32),
            emission=np.array(r[4], np.float32), thermal_texture_k=np.array(r[5], np.float32),
            flicker_k=np.array(r[6], np.float32), passive=np.array(r[7], bool))
