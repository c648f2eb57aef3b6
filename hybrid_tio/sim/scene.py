"""Indoor scenes for the simulator: axis-aligned box geometry with materials, heat sources, lamps and walking people.

World frame: z up, floor at z = 0, ceiling at z = ``Scene.ceiling_height_m``; all lengths in metres, temperatures in
kelvin. A building is a grid of cells merged into regions (corridors, rooms, halls); walls (thin boxes) separate
different regions and carry doors (gaps, or closed door leaves) and windows (glass boxes, cold in LWIR). Furniture
is boxes. Every box has its own material row (so each wall run and object has its own temperature), see
:class:`Materials`. Everything is a pure function of the ``rng`` passed to :func:`build_scene`.

This module holds the :class:`Scene` type and its builders; the jobs live beside it: ``scene_config`` (parameters),
``materials`` (texture kinds, material table), ``builder`` (the shared builder), ``layout`` (cells, walls, doors,
windows), ``furnish`` (furniture, fires) and ``routes`` (clearance raster and walkable routes).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from hybrid_tio.sim.builder import SceneBuilder
from hybrid_tio.sim.furnish import add_fires, furnish
from hybrid_tio.sim.layout import SCENARIOS, build_walls, scenario_grid
from hybrid_tio.sim.materials import TEX_CEILING, TEX_FABRIC, TEX_FLOOR, TEX_PLAIN, TEX_SKIN, Materials, MaterialTable
from hybrid_tio.sim.routes import ClearanceGrid, clearance_grid, plan_route
from hybrid_tio.sim.scene_config import SceneConfig
from hybrid_tio.sim.textures import TextureBank


@dataclass
class _Walker:
    path: np.ndarray  # (n, 2) closed back-and-forth polyline, m
    cum: np.ndarray  # (n,) arc length, m
    speed: float  # m/s
    phase_m: float
    body_material: int
    head_material: int


@dataclass
class Scene:
    """Static boxes + materials + heat sources + lamps + walking people. Build it with :func:`build_scene`."""

    scenario: str
    cfg: SceneConfig
    ceiling_height_m: float
    box_min: np.ndarray
    """(B, 3) float32 lower corners of static boxes, m (world)."""
    box_max: np.ndarray
    """(B, 3) float32 upper corners, m."""
    box_material: np.ndarray
    """(B,) int32 material of each box."""
    box_blocks: np.ndarray
    """(B,) bool: box is an obstacle for walking/driving."""
    materials: Materials
    floor_material: int
    ceiling_material: int
    heat_sources: np.ndarray
    """(S, 5) [x, y, z, amplitude_k, radius_m]: Gaussian warming of passive surfaces near hot objects."""
    lamps: np.ndarray
    """(L, 3) ceiling lamp centres, m (emissive panels of the ceiling texture and RGB point lights); they lie on
    the grid ((i + 0.5) * cfg.lamp_spacing_m, (j + 0.5) * cfg.lamp_spacing_m)."""
    regions: list[tuple[float, float, float, float, str]]
    """Axis-aligned cell rectangles (x0, y0, x1, y1, kind) of the free space, kind corridor|room|hall."""
    smoke_density_per_m: float
    """Suggested visible smoke extinction for this scenario, m^-1."""
    smoke_temperature_k: float
    """Smoke temperature for LWIR path radiance, K."""
    texture_seed: int
    fire_materials: np.ndarray
    """(F,) material indices of burning objects."""
    lamp_temperature_k: float
    """Temperature of the ceiling lamp panels, K."""
    walkers: list[_Walker] = field(default_factory=list)
    # lazily built caches (not init fields, so dataclasses.replace starts them afresh)
    _grid: ClearanceGrid | None = field(default=None, init=False, repr=False)
    _lamps_ij: np.ndarray | None = field(default=None, init=False, repr=False)
    _bank: TextureBank | None = field(default=None, init=False, repr=False)

    def texture_bank(self) -> TextureBank:
        """The scene's procedural texture tables (seeded by ``texture_seed``; built once)."""
        if self._bank is None:
            self._bank = TextureBank(self.texture_seed)
        return self._bank

    # ------------------------------------------------------------------ geometry queries
    @property
    def bounds_xy(self) -> np.ndarray:
        """[[xmin, ymin], [xmax, ymax]] of all static geometry, m."""
        return np.array([self.box_min[:, :2].min(0), self.box_max[:, :2].max(0)], np.float64)

    def floor_plan_segments(self) -> np.ndarray:
        """(S, 2, 2) xy outline segments of every obstacle box footprint, m (for top-view plots)."""
        lo = self.box_min[self.box_blocks, :2].astype(np.float64)
        hi = self.box_max[self.box_blocks, :2].astype(np.float64)
        c00, c11 = lo, hi
        c10 = np.stack([hi[:, 0], lo[:, 1]], 1)
        c01 = np.stack([lo[:, 0], hi[:, 1]], 1)
        segs = np.stack([np.stack([c00, c10], 1), np.stack([c10, c11], 1), np.stack([c11, c01], 1),
                         np.stack([c01, c00], 1)], 1)
        return segs.reshape(-1, 2, 2)

    def distance_to_obstacles(self, xy: np.ndarray) -> np.ndarray:
        """(N,) exact 2-D distance (m) from points ``xy`` (N, 2) to the nearest static obstacle footprint (0 inside)."""
        xy = np.asarray(xy, np.float64).reshape(-1, 2)
        lo = self.box_min[self.box_blocks, :2].astype(np.float64)
        hi = self.box_max[self.box_blocks, :2].astype(np.float64)
        out = np.empty(len(xy))
        for s in range(0, len(xy), 2048):
            p = xy[s:s + 2048, None, :]
            d = np.maximum(np.maximum(lo - p, p - hi), 0.0)
            out[s:s + 2048] = np.sqrt((d * d).sum(-1)).min(1)
        return out

    def lamp_mask(self, x: np.ndarray, y: np.ndarray, half_size_m: float = 0.3) -> np.ndarray:
        """Bool mask: ceiling points (x, y) (m) that lie on a lamp panel (square of side 2 * half_size_m)."""
        sp = self.cfg.lamp_spacing_m
        ix = np.floor(np.asarray(x) / sp).astype(np.int64)
        iy = np.floor(np.asarray(y) / sp).astype(np.int64)
        near = (np.abs(x - (ix + 0.5) * sp) < half_size_m) & (np.abs(y - (iy + 0.5) * sp) < half_size_m)
        table = self._lamp_table()
        ok = near & (ix >= 0) & (iy >= 0) & (ix < table.shape[0]) & (iy < table.shape[1])
        out = np.zeros(np.shape(x), bool)
        out[ok] = table[ix[ok], iy[ok]]
        return out

    def _lamp_table(self) -> np.ndarray:
        if self._lamps_ij is None:
            ij = np.floor(self.lamps[:, :2] / self.cfg.lamp_spacing_m).astype(np.int64)
            t = np.zeros((ij[:, 0].max(initial=0) + 1, ij[:, 1].max(initial=0) + 1), bool)
            t[ij[:, 0], ij[:, 1]] = True
            self._lamps_ij = t
        return self._lamps_ij

    # ------------------------------------------------------------------ time-varying parts
    def people_positions(self, t_s: float) -> np.ndarray:
        """(P, 2) xy positions (m) of the walking people at time ``t_s`` (s); deterministic in t."""
        return np.array([self._walker_state(w, t_s)[0] for w in self.walkers]).reshape(-1, 2)

    @staticmethod
    def _walker_state(w: _Walker, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        s = (w.phase_m + w.speed * t_s) % w.cum[-1]
        k = int(np.clip(np.searchsorted(w.cum, s, side="right") - 1, 0, len(w.cum) - 2))
        seg = w.path[k + 1] - w.path[k]
        a = (s - w.cum[k]) / max(w.cum[k + 1] - w.cum[k], 1e-9)
        return w.path[k] + a * seg, seg

    def dynamic_boxes(self, t_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Boxes of the people at time ``t_s``: (min (D,3), max (D,3), material (D,)); body then head per person."""
        lo, hi, mat = [], [], []
        for w in self.walkers:
            p, seg = self._walker_state(w, t_s)
            along_x = abs(seg[0]) >= abs(seg[1])
            hx, hy = (0.15, 0.24) if along_x else (0.24, 0.15)
            lo += [(p[0] - hx, p[1] - hy, 0.0), (p[0] - 0.1, p[1] - 0.1, 1.5)]
            hi += [(p[0] + hx, p[1] + hy, 1.5), (p[0] + 0.1, p[1] + 0.1, 1.75)]
            mat += [w.body_material, w.head_material]
        return (np.array(lo, np.float32).reshape(-1, 3), np.array(hi, np.float32).reshape(-1, 3),
                np.array(mat, np.int32))

    def material_temperature(self, t_s: float) -> np.ndarray:
        """(M,) material temperatures (K) at time ``t_s``: base plus the fire flicker (sum of incommensurate sines)."""
        T = self.materials.temperature_k.copy()
        f = self.materials.flicker_k
        if np.any(f > 0):
            idx = np.arange(len(T), dtype=np.float32)
            w = (np.sin(7.3 * t_s + 1.7 * idx) + 0.6 * np.sin(17.9 * t_s + 0.3 * idx) + 0.4 * np.sin(3.1 * t_s + idx))
            T = T + f * (w / 2.0).astype(np.float32)
        return T

    # ------------------------------------------------------------------ routes
    def route(self, rng: np.random.Generator, length_m: float, clearance_m: float = 0.5) -> np.ndarray:
        """(M, 2) xy waypoints (m, world) of a walkable route through free space (corridors, doors, rooms, junction
        turns), every point of the polyline >= ``clearance_m`` from static obstacles; total length >= ``length_m``
        (it may revisit areas / loop). Legs are shortest paths between random region anchors, shortcut where the
        straight line keeps the clearance."""
        return plan_route(self._clearance_grid(), self.regions, rng, length_m, clearance_m, self.scenario)

    def _clearance_grid(self) -> ClearanceGrid:
        """The clearance raster of the static obstacles (``hybrid_tio.sim.routes``; built once)."""
        if self._grid is None:
            self._grid = clearance_grid(self.box_min[self.box_blocks], self.box_max[self.box_blocks], self.bounds_xy,
                                        self.regions)
        return self._grid


def build_scene(scenario: str, rng: np.random.Generator, cfg: SceneConfig | None = None) -> Scene:
    """Build a random indoor scene of the given scenario (pure function of ``rng``)."""
    if scenario not in SCENARIOS:
        raise ValueError(f"unknown scenario {scenario!r}; choose one of {SCENARIOS}")
    cfg = cfg or SceneConfig()
    cfg.check()
    H = cfg.ceiling_height_m or (5.0 if scenario == "storage" else 2.7)
    b = SceneBuilder(cfg, rng, H)
    xs, ys, region, kinds = scenario_grid(scenario, b)
    rects = build_walls(b, xs, ys, region, kinds, cfg.door_width_m)
    furnish(scenario, b, rects, kinds)
    n_fires = cfg.n_fires if cfg.n_fires is not None else (2 if scenario == "firefighter" else 0)
    add_fires(b, n_fires)
    floor = b.mt.add(cfg.ambient_k - 0.5, cfg.emissivity_floor, b.colour((0.55, 0.52, 0.48)), TEX_FLOOR,
                     thermal_texture_k=cfg.wall_variation_k)
    ceiling = b.mt.add(cfg.ambient_k + 0.5, cfg.emissivity_wall, (0.85, 0.85, 0.85), TEX_CEILING,
                       thermal_texture_k=cfg.wall_variation_k)
    lamp_temp = b.uniform(cfg.lamp_k)
    n_people = cfg.n_people if cfg.n_people is not None else {"corridor": 2, "office": 3, "library": 2,
                                                               "apartment": 1, "storage": 1, "firefighter": 1,
                                                               "lab": 2}[scenario]
    person_mats = [(b.m_hot(cfg.clothing_k + rng.normal(0, 0.7), b.colour(rng.uniform(0.1, 0.8, 3), 0.0),
                            TEX_FABRIC, cfg.emissivity_skin),
                    b.m_hot(cfg.skin_k + rng.normal(0, 0.3), (0.75, 0.55, 0.45), TEX_SKIN, cfg.emissivity_skin))
                   for _ in range(n_people)]
    mats = b.mt.build()
    # lamp grid over the free regions
    sp = cfg.lamp_spacing_m
    lamps = []
    for x0, y0, x1, y1, _ in b.regions:
        for gx in np.arange(np.ceil(x0 / sp - 0.5) + 0.5, x1 / sp, 1.0) * sp:
            for gy in np.arange(np.ceil(y0 / sp - 0.5) + 0.5, y1 / sp, 1.0) * sp:
                if x0 + 0.4 < gx < x1 - 0.4 and y0 + 0.4 < gy < y1 - 0.4:
                    lamps.append((gx, gy, H))
    scene = Scene(
        scenario=scenario, cfg=cfg, ceiling_height_m=H,
        box_min=np.array(b.lo, np.float32), box_max=np.array(b.hi, np.float32),
        box_material=np.array(b.mat, np.int32), box_blocks=np.array(b.blocks, bool),
        materials=mats, floor_material=floor, ceiling_material=ceiling,
        heat_sources=np.array(b.heat, np.float32).reshape(-1, 5),
        lamps=np.unique(np.array(lamps).reshape(-1, 3), axis=0),
        regions=b.regions,
        smoke_density_per_m=cfg.smoke_density_per_m if cfg.smoke_density_per_m is not None else (
            0.8 if scenario == "firefighter" else 0.0),
        smoke_temperature_k=cfg.smoke_temperature_k if cfg.smoke_temperature_k is not None else (
            cfg.ambient_k + (15.0 if scenario == "firefighter" else 0.0)),
        texture_seed=int(rng.integers(1 << 30)), fire_materials=np.array(b.fires, np.int32),
        lamp_temperature_k=lamp_temp)
    scene.texture_bank()  # build the caches now: renderers may share the scene across threads
    scene._lamp_table()
    for body, head in person_mats:
        path = scene.route(rng, 40.0, clearance_m=0.4)
        loop = np.concatenate([path, path[-2::-1]])
        cum = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(loop, axis=0), axis=1))])
        scene.walkers.append(_Walker(loop, cum, float(rng.uniform(*cfg.person_speed_mps)),
                                     float(rng.uniform(0, cum[-1])), body, head))
    return scene


def uniform_room(size_m: tuple[float, float, float] = (6.0, 4.0, 3.0), temperature_k: float = 300.0,
                 emissivity: float = 1.0, albedo: float = 0.5) -> Scene:
    """A closed empty room [0, sx] x [0, sy] x [0, sz] (m) whose walls (thin boxes outside the room), floor and
    ceiling all have one uniform temperature (K), emissivity and grey albedo, with no lamps, sources or people:
    a known-answer scene for camera tests."""
    sx, sy, sz = size_m
    mt = MaterialTable()
    m = mt.add(temperature_k, emissivity, (albedo,) * 3, TEX_PLAIN, thermal_texture_k=0.0, passive=False)
    t = 0.1
    lo = np.array([[-t, -t, 0], [sx, -t, 0], [0, -t, 0], [0, sy, 0]], np.float32)
    hi = np.array([[0, sy + t, sz], [sx + t, sy + t, sz], [sx, 0, sz], [sx, sy + t, sz]], np.float32)
    cfg = SceneConfig(ambient_k=temperature_k, ceiling_height_m=sz)
    return Scene(scenario="uniform", cfg=cfg, ceiling_height_m=sz, box_min=lo, box_max=hi,
                 box_material=np.full(4, m, np.int32), box_blocks=np.ones(4, bool), materials=mt.build(),
                 floor_material=m, ceiling_material=m, heat_sources=np.zeros((0, 5), np.float32),
                 lamps=np.zeros((0, 3)), regions=[(0.0, 0.0, sx, sy, "room")], smoke_density_per_m=0.0,
                 smoke_temperature_k=temperature_k, texture_seed=0, fire_materials=np.zeros(0, np.int32),
                 lamp_temperature_k=temperature_k)
