"""The scene builder shared by layout and furnishing: boxes, materials, heat sources, and the geometry
constants of walls and doors (m)."""
from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from hybrid_tio.sim.materials import TEX_WALL, MaterialTable
from hybrid_tio.sim.scene_config import SceneConfig

Point = Sequence[float]  # (x, y) or (x, y, z), m
Rect = tuple[float, float, float, float]  # (x0, y0, x1, y1), m
Put = Callable[[Point, Point], None] | int  # adds an object's boxes for its (lo, hi) corners, or a material index

WALL_THICKNESS_M = 0.15
DOOR_HEIGHT_M = 2.1
OBSTACLE_TOP_M = 1.9
"""Boxes whose bottom is below this height block walking (lintels and lamps do not)."""


class SceneBuilder:
    """Accumulates a scene while it is built: boxes (m, world), materials, heat sources, regions, door
    keep-outs and furniture footprints; every random draw comes from ``rng`` in call order."""

    def __init__(self, cfg: SceneConfig, rng: np.random.Generator, ceiling: float) -> None:
        self.cfg, self.rng, self.H = cfg, rng, ceiling
        self.lo: list = []
        self.hi: list = []
        self.mat: list[int] = []
        self.blocks: list[bool] = []
        self.mt = MaterialTable()
        self.heat: list = []
        self.regions: list = []
        self.keepout: list = []  # (x, y, r) circles kept free of furniture (doors)
        self.placed: list = []  # (lo, hi) footprints of furniture and radiators, for non-overlapping placement
        self.fires: list[int] = []

    # ---- materials
    def jitter(self, base: float) -> float:
        return base + float(self.rng.normal(0.0, self.cfg.wall_offset_std_k))

    def uniform(self, rng_pair: tuple[float, float]) -> float:
        return float(self.rng.uniform(*rng_pair))

    def colour(self, base: Sequence[float], spread: float = 0.08) -> tuple[float, ...]:
        return tuple(np.clip(np.asarray(base) * (1 + self.rng.normal(0, spread, 3)), 0.02, 0.95))

    def m_wall(self, offset: float = 0.0) -> int:
        c = self.cfg
        tint = [(0.80, 0.78, 0.72), (0.70, 0.74, 0.78), (0.78, 0.72, 0.62), (0.62, 0.70, 0.62)][self.rng.integers(4)]
        return self.mt.add(self.jitter(c.ambient_k + offset), c.emissivity_wall, self.colour(tint), TEX_WALL,
                           thermal_texture_k=c.wall_variation_k)

    def m_passive(self, albedo: Sequence[float], texture: int, emissivity: float, offset: float = 0.0) -> int:
        return self.mt.add(self.jitter(self.cfg.ambient_k + offset), emissivity, self.colour(albedo), texture,
                           thermal_texture_k=0.3 * self.cfg.wall_variation_k)

    def m_hot(self, temp: float, albedo: Sequence[float], texture: int, emissivity: float,
              emission: Sequence[float] = (0.0, 0.0, 0.0)) -> int:
        return self.mt.add(temp, emissivity, self.colour(albedo), texture, thermal_texture_k=0.3, emission=emission,
                           passive=False)

    # ---- geometry
    def box(self, lo: Point, hi: Point, mat: int, blocks: bool = True) -> None:
        lo, hi = np.minimum(lo, hi), np.maximum(lo, hi)
        if np.all(hi - lo > 1e-4):
            self.lo.append(tuple(lo))
            self.hi.append(tuple(hi))
            self.mat.append(mat)
            self.blocks.append(blocks and lo[2] < OBSTACLE_TOP_M)

    def heat_source(self, x: float, y: float, z: float, amp: float, radius: float) -> None:
        self.heat.append((x, y, z, amp, radius))
