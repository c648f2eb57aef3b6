"""Indoor scenes for the simulator: axis-aligned box geometry with materials, heat sources, lamps and walking people.

World frame: z up, floor at z = 0, ceiling at z = ``Scene.ceiling_height_m``; all lengths in metres, temperatures in
kelvin. A building is a grid of cells merged into regions (corridors, rooms, halls); walls (thin boxes) separate
different regions and carry doors (gaps, or closed door leaves) and windows (glass boxes, cold in LWIR). Furniture
is boxes. Every box has its own material row (so each wall run and object has its own temperature), see
:class:`Materials`. Everything is a pure function of the ``rng`` passed to :func:`build_scene`.
"""
from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage
from scipy.sparse import coo_matrix, csr_matrix
from scipy.sparse.csgraph import dijkstra

from hybrid_tio.core.errors import ConfigError
from hybrid_tio.sim.textures import TextureBank

SCENARIOS: tuple[str, ...] = ("corridor", "office", "library", "apartment", "storage", "firefighter", "lab")

# Texture kinds (column ``Materials.texture``); their patterns live in ``hybrid_tio.sim.surface``.
TEX_PLAIN, TEX_WALL, TEX_FLOOR, TEX_CEILING, TEX_BOOKS, TEX_WOOD, TEX_FABRIC = 0, 1, 2, 3, 4, 5, 6
TEX_CARTONS, TEX_SCREEN, TEX_GLASS, TEX_FIRE, TEX_SKIN, TEX_METAL = 7, 8, 9, 10, 11, 12

Point = Sequence[float]  # (x, y) or (x, y, z), m
Rect = tuple[float, float, float, float]  # (x0, y0, x1, y1), m
Put = Callable[[Point, Point], None] | int  # adds an object's boxes for its (lo, hi) corners, or a material index

WALL_THICKNESS_M = 0.15
DOOR_HEIGHT_M = 2.1
OBSTACLE_TOP_M = 1.9
"""Boxes whose bottom is below this height block walking (lintels and lamps do not)."""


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


class _MaterialTable:
    def __init__(self) -> None:
        self.rows: list[tuple] = []

    def add(self, temperature_k: float, emissivity: float, albedo: Sequence[float], texture: int, *,
            thermal_texture_k: float = 0.2,
            emission: Sequence[float] = (0.0, 0.0, 0.0), flicker_k: float = 0.0, passive: bool = True) -> int:
        self.rows.append((temperature_k, emissivity, tuple(albedo), texture, tuple(emission), thermal_texture_k,
                          flicker_k, passive))
        return len(self.rows) - 1

    def build(self) -> Materials:
        r = list(zip(*self.rows))
        return Materials(
            temperature_k=np.array(r[0], np.float32), emissivity=np.array(r[1], np.float32),
            albedo=np.array(r[2], np.float32), texture=np.array(r[3], np.int32),
            emission=np.array(r[4], np.float32), thermal_texture_k=np.array(r[5], np.float32),
            flicker_k=np.array(r[6], np.float32), passive=np.array(r[7], bool))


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
    _grid: tuple | None = field(default=None, init=False, repr=False)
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
        res, xs, ys, dist = self._clearance_grid()
        free = dist >= clearance_m + 0.72 * res
        lab, n = ndimage.label(free, structure=np.ones((3, 3)))
        if n == 0:
            raise ValueError(f"{self.scenario}: no free space with clearance {clearance_m} m")
        big = np.bincount(lab.ravel())[1:].argmax() + 1
        comp = lab == big
        graph, node_of = _grid_graph(comp, dist, res)
        cells = np.flatnonzero(comp.ravel())
        anchors = []
        for x0, y0, x1, y1, _ in self.regions:
            inside = ((xs[None, :] > x0) & (xs[None, :] < x1) & (ys[:, None] > y0) & (ys[:, None] < y1) & comp)
            flat = np.flatnonzero(inside.ravel())
            if len(flat):
                cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
                iy, ix = np.unravel_index(flat, comp.shape)
                anchors.append(flat[np.argmin((xs[ix] - cx) ** 2 + (ys[iy] - cy) ** 2)])
        anchors = np.unique(np.array(anchors, np.int64)) if anchors else cells[:1]
        cur = int(rng.choice(anchors)) if len(anchors) > 1 else int(rng.choice(cells))
        pts = [self._cell_xy(cur, xs, ys)]
        total = 0.0
        for _ in range(1000):
            if total >= length_m:
                break
            far = [a for a in anchors if a != cur]
            tgt = int(rng.choice(far)) if far else int(rng.choice(cells))
            if tgt == cur:
                continue
            _, pred = dijkstra(graph, indices=node_of[cur], return_predecessors=True)
            chain = [node_of[tgt]]
            while chain[-1] != node_of[cur]:
                chain.append(pred[chain[-1]])
                if chain[-1] < 0:
                    raise ValueError(f"{self.scenario}: route planner found no path")
            leg = np.array([self._cell_xy(cells[k], xs, ys) for k in chain[::-1]])
            leg = _shortcut(leg, free, xs, ys, res)
            total += float(np.linalg.norm(np.diff(leg, axis=0), axis=1).sum())
            pts.extend(leg[1:])
            cur = tgt
        else:
            raise ValueError(f"{self.scenario}: could not build a route of {length_m} m")
        return np.array(pts)

    @staticmethod
    def _cell_xy(flat: int, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
        iy, ix = divmod(int(flat), len(xs))
        return np.array([xs[ix], ys[iy]])

    def _clearance_grid(self, res: float = 0.1, sub: int = 3) -> tuple[float, np.ndarray, np.ndarray, np.ndarray]:
        """(res, xs, ys, dist (ny, nx)): a lower bound (m) on the distance from each cell centre to the obstacles;
        cells outside the building's free regions get 0. Computed by a Euclidean distance transform on a raster
        ``sub`` times finer, where every fine cell touching an obstacle is occupied; the true distance is at least
        the centre-to-centre distance minus half a fine cell diagonal."""
        if self._grid is None:
            (x0, y0), (x1, y1) = self.bounds_xy
            nx, ny = int(np.ceil((x1 - x0) / res)), int(np.ceil((y1 - y0) / res))
            f = res / sub
            occ = np.zeros((ny * sub, nx * sub), bool)
            lo = self.box_min[self.box_blocks, :2].astype(np.float64)
            hi = self.box_max[self.box_blocks, :2].astype(np.float64)
            i0 = np.clip(np.floor((lo[:, 0] - x0) / f).astype(int), 0, nx * sub)
            i1 = np.clip(np.ceil((hi[:, 0] - x0) / f).astype(int), 0, nx * sub)
            j0 = np.clip(np.floor((lo[:, 1] - y0) / f).astype(int), 0, ny * sub)
            j1 = np.clip(np.ceil((hi[:, 1] - y0) / f).astype(int), 0, ny * sub)
            for a, b, c, d in zip(i0, i1, j0, j1):
                occ[c:d, a:b] = True
            dist = np.maximum(ndimage.distance_transform_edt(~occ) * f - f * np.sqrt(0.5), 0.0)
            dist = dist[sub // 2::sub, sub // 2::sub]  # fine cells whose centres are the coarse centres
            xs = x0 + res * (np.arange(nx) + 0.5)
            ys = y0 + res * (np.arange(ny) + 0.5)
            X, Y = np.meshgrid(xs, ys)
            inside = np.zeros(X.shape, bool)
            for rx0, ry0, rx1, ry1, _ in self.regions:
                inside |= (X > rx0) & (X < rx1) & (Y > ry0) & (Y < ry1)
            self._grid = (res, xs, ys, np.where(inside, dist, 0.0))
        return self._grid


def _grid_graph(comp: np.ndarray, dist: np.ndarray, res: float) -> tuple[csr_matrix, np.ndarray]:
    """Sparse 8-connected graph over ``comp`` cells; edge cost = length * (1 + 0.5 / clearance): keep to the middle."""
    ny, nx = comp.shape
    flat = np.flatnonzero(comp.ravel())
    node_of = np.full(ny * nx, -1, np.int64)
    node_of[flat] = np.arange(len(flat))
    iy, ix = np.unravel_index(flat, comp.shape)
    rows, cols, w = [], [], []
    for dy, dx in ((0, 1), (1, 0), (1, 1), (1, -1)):
        jy, jx = iy + dy, ix + dx
        ok = (jy < ny) & (jx >= 0) & (jx < nx)
        ok[ok] = comp[jy[ok], jx[ok]]
        a = node_of[flat[ok]]
        b = node_of[jy[ok] * nx + jx[ok]]
        cl = np.minimum(dist.ravel()[flat[ok]], dist[jy[ok], jx[ok]])
        cost = res * np.hypot(dy, dx) * (1.0 + 0.5 / np.maximum(cl, 0.05))
        rows += [a, b]
        cols += [b, a]
        w += [cost, cost]
    g = coo_matrix((np.concatenate(w), (np.concatenate(rows), np.concatenate(cols))), shape=(len(flat), len(flat)))
    return g.tocsr(), node_of


def _shortcut(leg: np.ndarray, free: np.ndarray, xs: np.ndarray, ys: np.ndarray, res: float) -> np.ndarray:
    """Greedy line-of-sight simplification; a segment is kept only if every sample (spacing res/2) has a free nearest
    cell (free cells have clearance + 0.72 res, samples lie within 0.71 res of their cell, so clearance holds)."""

    def clear(a: np.ndarray, b: np.ndarray) -> bool:
        n = int(np.ceil(np.linalg.norm(b - a) / (res / 2))) + 1
        p = a + np.linspace(0, 1, n)[:, None] * (b - a)
        ix = np.clip(np.round((p[:, 0] - xs[0]) / res).astype(int), 0, len(xs) - 1)
        iy = np.clip(np.round((p[:, 1] - ys[0]) / res).astype(int), 0, len(ys) - 1)
        return bool(free[iy, ix].all())

    out = [leg[0]]
    i = 0
    while i < len(leg) - 1:
        j = i + 1
        step = 8
        while j + 1 < len(leg):
            k = min(j + step, len(leg) - 1)
            if clear(leg[i], leg[k]):
                j = k
            elif step > 1:
                step //= 2
            else:
                break
        out.append(leg[j])
        i = j
    return np.array(out)


# ====================================================================== building construction
class _Builder:
    def __init__(self, cfg: SceneConfig, rng: np.random.Generator, ceiling: float) -> None:
        self.cfg, self.rng, self.H = cfg, rng, ceiling
        self.lo: list = []
        self.hi: list = []
        self.mat: list[int] = []
        self.blocks: list[bool] = []
        self.mt = _MaterialTable()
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


def _wall_run(b: _Builder, vertical: bool, line: float, a: float, c: float, openings: list, mat: int) -> None:
    """Wall along y (vertical=True, at x=line) or along x (at y=line) from a to c with openings
    [(s0, s1, z0, z1, fill_material or -1 for open)]."""
    th, H = WALL_THICKNESS_M / 2, b.H

    def put(s0: float, s1: float, z0: float, z1: float, m: int, thick: float = th) -> None:
        if vertical:
            b.box((line - thick, s0, z0), (line + thick, s1, z1), m)
        else:
            b.box((s0, line - thick, z0), (s1, line + thick, z1), m)

    s = a
    for s0, s1, z0, z1, fill in sorted(o for o in openings if o[0] >= a and o[1] <= c):
        put(s, s0, 0.0, H, mat)
        if z0 > 0:
            put(s0, s1, 0.0, z0, mat)
        put(s0, s1, z1, H, mat)
        if fill >= 0:
            put(s0, s1, z0, z1, fill, thick=th * 0.5)
        s = s1
    put(s, c, 0.0, H, mat)


def _grid_building(b: _Builder, xs: np.ndarray, ys: np.ndarray, region: np.ndarray, kinds: dict[int, str],
                   door_width: float) -> dict[int, list[tuple[float, float, float, float]]]:
    """Walls, doors and windows of a cell grid. ``region[j, i]`` is the region id of cell (x_i..x_i+1, y_j..y_j+1),
    -1 outside. Returns region id -> list of cell rectangles."""
    cfg, rng = b.cfg, b.rng
    ny, nx = region.shape
    R = np.pad(region, 1, constant_values=-1)  # R[j+1, i+1] = region[j, i]
    vwall = R[1:-1, :-1] != R[1:-1, 1:]  # (ny, nx+1): between cell i-1 and i on line x_i
    hwall = R[:-1, 1:-1] != R[1:, 1:-1]  # (ny+1, nx): between cell j-1 and j on line y_j
    # edges by region pair
    pairs: dict[tuple[int, int], list] = {}
    for j in range(ny):
        for i in range(nx + 1):
            if vwall[j, i]:
                key = tuple(sorted((int(R[j + 1, i]), int(R[j + 1, i + 1]))))
                pairs.setdefault(key, []).append(("v", i, j))
    for j in range(ny + 1):
        for i in range(nx):
            if hwall[j, i]:
                key = tuple(sorted((int(R[j, i + 1]), int(R[j + 1, i + 1]))))
                pairs.setdefault(key, []).append(("h", i, j))
    openings: dict[tuple[str, int, int], list] = {}

    def edge_span(e: tuple[str, int, int]) -> tuple[float, float, float]:
        o, i, j = e
        return (ys[j], ys[j + 1], xs[i]) if o == "v" else (xs[i], xs[i + 1], ys[j])

    parent = {r: r for r in kinds}

    def find(r: int) -> int:
        while parent[r] != r:
            parent[r] = parent[parent[r]]
            r = parent[r]
        return r

    inner = [k for k in pairs if k[0] >= 0]
    order = rng.permutation(len(inner))
    inner = sorted((inner[k] for k in order), key=lambda k: "corridor" not in (kinds[k[0]], kinds[k[1]]))
    door_leaf = b.m_passive((0.55, 0.38, 0.22), TEX_WOOD, cfg.emissivity_wood, offset=0.3)
    for key in inner:
        edges = [e for e in pairs[key] if edge_span(e)[1] - edge_span(e)[0] >= door_width + 0.6]
        if not edges:
            continue
        joins = find(key[0]) != find(key[1])
        u = rng.random()
        if joins or u < cfg.door_open_fraction * 0.5:
            fill = -1
            parent[find(key[0])] = find(key[1])
        elif u < 0.75 and "corridor" in (kinds[key[0]], kinds[key[1]]):
            fill = door_leaf
        else:
            continue
        e = edges[rng.integers(len(edges))]
        s0, s1, line = edge_span(e)
        w = door_width * (1.4 if kinds[key[0]] == kinds[key[1]] == "hall" else 1.0)
        w = min(w, s1 - s0 - 0.6)
        d0 = s0 + 0.3 + rng.random() * max(s1 - s0 - 0.6 - w, 0.0)
        openings.setdefault(e, []).append((d0, d0 + w, 0.0, DOOR_HEIGHT_M, fill))
        cx, cy = ((line, d0 + w / 2) if e[0] == "v" else (d0 + w / 2, line))
        b.keepout.append((cx, cy, 1.6))
    # windows with radiators on facade edges
    glass = b.mt.add(cfg.window_k, cfg.emissivity_glass, (0.75, 0.85, 0.95), TEX_GLASS, thermal_texture_k=0.3,
                     emission=(0.9, 0.95, 1.1), passive=False)
    z0w, z1w = min(0.9, b.H - 1.2), min(2.1, b.H - 0.3)
    for key, edges in pairs.items():
        if key[0] >= 0:
            continue
        for e in edges:
            s0, s1, line = edge_span(e)
            if s1 - s0 < 2.2 or rng.random() > cfg.window_probability:
                continue
            w = min(rng.uniform(1.2, 2.4), s1 - s0 - 0.8)
            d0 = s0 + 0.4 + rng.random() * max(s1 - s0 - 0.8 - w, 0.0)
            openings.setdefault(e, []).append((d0, d0 + w, z0w, z1w, glass))
            o, i, j = e
            sgn = 1.0 if R[j + 1, i + 1] >= 0 else -1.0  # the cell on the + side (right / above) is inside
            f0 = line + sgn * WALL_THICKNESS_M / 2
            f1 = f0 + sgn * 0.1
            rad = b.m_hot(b.uniform(cfg.radiator_k), (0.85, 0.85, 0.82), TEX_METAL, 0.9)
            r0, r1 = d0 + 0.1 * w, d0 + 0.9 * w
            lo_r, hi_r = ((min(f0, f1), r0, 0.15), (max(f0, f1), r1, 0.7)) if o == "v" else \
                ((r0, min(f0, f1), 0.15), (r1, max(f0, f1), 0.7))
            b.box(lo_r, hi_r, rad)
            b.placed.append((lo_r, hi_r))
            b.heat_source((lo_r[0] + hi_r[0]) / 2, (lo_r[1] + hi_r[1]) / 2, 0.9, 3.0, 0.6)
    # wall runs
    wall_mats: dict[tuple[str, int, bool], int] = {}

    def wall_mat(o: str, line: int, outer: bool) -> int:
        k = (o, line, outer)
        if k not in wall_mats:
            wall_mats[k] = b.m_wall(cfg.outer_wall_offset_k if outer else 0.0)
        return wall_mats[k]

    th = WALL_THICKNESS_M / 2
    vnode = np.zeros((ny + 1, nx + 1), bool)
    vnode[:-1] |= vwall
    vnode[1:] |= vwall
    for i in range(nx + 1):
        j = 0
        while j < ny:
            if not vwall[j, i]:
                j += 1
                continue
            j0 = j
            while j < ny and vwall[j, i]:
                j += 1
            ops = [op for jj in range(j0, j) for op in openings.get(("v", i, jj), [])]
            outer = bool(np.any([-1 in (R[jj + 1, i], R[jj + 1, i + 1]) for jj in range(j0, j)]))
            _wall_run(b, True, xs[i], ys[j0] - th, ys[j] + th, ops, wall_mat("v", i, outer))
    for j in range(ny + 1):
        for i in range(nx):
            if not hwall[j, i]:
                continue
            a = xs[i] + (th if vnode[j, i] else 0.0)
            c = xs[i + 1] - (th if vnode[j, i + 1] else 0.0)
            outer = -1 in (R[j, i + 1], R[j + 1, i + 1])
            _wall_run(b, False, ys[j], a, c, openings.get(("h", i, j), []), wall_mat("h", j, outer))
    rects: dict[int, list] = {}
    for j in range(ny):
        for i in range(nx):
            r = int(region[j, i])
            if r >= 0:
                rects.setdefault(r, []).append((xs[i], ys[j], xs[i + 1], ys[j + 1]))
                b.regions.append((xs[i], ys[j], xs[i + 1], ys[j + 1], kinds[r]))
    return rects


# ====================================================================== furniture
def _interior(rect: Rect, margin: float = 0.0) -> Rect:
    x0, y0, x1, y1 = rect
    m = WALL_THICKNESS_M / 2 + 0.02 + margin
    return x0 + m, y0 + m, x1 - m, y1 - m


def _free_spot(b: _Builder, lo: Point, hi: Point, placed: list, gap: float) -> bool:
    for x, y, r in b.keepout:
        if x > lo[0] - r and x < hi[0] + r and y > lo[1] - r and y < hi[1] + r:
            return False
    for plo, phi in placed:
        if lo[0] < phi[0] + gap and hi[0] > plo[0] - gap and lo[1] < phi[1] + gap and hi[1] > plo[1] - gap:
            return False
    return True


def _against_wall(b: _Builder, rect: Rect, w: float, d: float, h: float, put: Put, placed: list, gap: float = 1.3,
                  tries: int = 12, z0: float = 0.0) -> tuple[Point, Point] | None:
    """Place a w x d x h object flush against a random wall of cell ``rect``: ``put`` is a material index or a
    callable ``put(lo, hi)`` that adds the object's boxes; returns (lo, hi) or None."""
    x0, y0, x1, y1 = _interior(rect)
    for _ in range(tries):
        side = b.rng.integers(4)
        ww, dd = (w, d) if side < 2 else (d, w)
        if x1 - x0 < ww + 0.1 or y1 - y0 < dd + 0.1:
            continue
        if side == 0:
            x = b.rng.uniform(x0, x1 - ww); lo = (x, y0, z0)
        elif side == 1:
            x = b.rng.uniform(x0, x1 - ww); lo = (x, y1 - dd, z0)
        elif side == 2:
            y = b.rng.uniform(y0, y1 - dd); lo = (x0, y, z0)
        else:
            y = b.rng.uniform(y0, y1 - dd); lo = (x1 - ww, y, z0)
        hi = (lo[0] + ww, lo[1] + dd, z0 + h)
        if _free_spot(b, lo, hi, placed, gap):
            placed.append((lo, hi))
            if callable(put):
                put(lo, hi)
            else:
                b.box(lo, hi, put)
            return lo, hi
    return None


def _desk(b: _Builder, lo: Point, hi: Point, with_monitor: bool) -> None:
    cfg = b.cfg
    b.box(lo, (hi[0], hi[1], 0.74), b.m_passive((0.60, 0.45, 0.30), TEX_WOOD, cfg.emissivity_wood))
    if with_monitor:
        cx, cy = (lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2
        mon = b.m_hot(b.uniform(cfg.monitor_k), (0.05, 0.05, 0.06), TEX_SCREEN, 0.92, emission=(0.25, 0.27, 0.3))
        if hi[0] - lo[0] >= hi[1] - lo[1]:
            b.box((cx - 0.28, cy - 0.03, 0.8), (cx + 0.28, cy + 0.03, 1.15), mon, blocks=False)
        else:
            b.box((cx - 0.03, cy - 0.28, 0.8), (cx + 0.03, cy + 0.28, 1.15), mon, blocks=False)
        b.heat_source(cx, cy, 1.0, 1.5, 0.5)


def _furnish_room(b: _Builder, rect: Rect, style: str, placed: list) -> None:
    """Typical furniture of a room along its walls."""
    cfg = b.cfg
    shelf = lambda: b.m_passive((0.5, 0.4, 0.3), TEX_BOOKS, cfg.emissivity_wood)
    wood = lambda c=(0.55, 0.42, 0.3): b.m_passive(c, TEX_WOOD, cfg.emissivity_wood)
    if style == "office":
        for _ in range(2):
            _against_wall(b, rect, 1.4, 0.7, 0.74, lambda lo, hi: _desk(b, lo, hi, True), placed)
        _against_wall(b, rect, 1.0, 0.4, 1.9, shelf(), placed)
    elif style == "living":
        _against_wall(b, rect, 2.0, 0.9, 0.8, b.m_passive((0.3, 0.35, 0.5), TEX_FABRIC, cfg.emissivity_skin), placed)
        _against_wall(b, rect, 1.2, 0.4, 1.9, shelf(), placed)
        _against_wall(b, rect, 1.0, 0.5, 0.5, wood(), placed)
    elif style == "bedroom":
        _against_wall(b, rect, 2.0, 1.5, 0.55, b.m_passive((0.8, 0.75, 0.7), TEX_FABRIC, cfg.emissivity_skin), placed)
        _against_wall(b, rect, 1.5, 0.6, 2.0, wood((0.8, 0.8, 0.78)), placed)
    elif style == "kitchen":
        r = _against_wall(b, rect, 2.4, 0.6, 0.9, wood((0.85, 0.85, 0.8)), placed)
        if r:
            cx, cy = (r[0][0] + r[1][0]) / 2, (r[0][1] + r[1][1]) / 2
            stove = b.m_hot(b.uniform(cfg.equipment_hot_k), (0.1, 0.1, 0.1), TEX_METAL, 0.9)
            b.box((cx - 0.3, cy - 0.25, 0.9), (cx + 0.3, cy + 0.25, 0.93), stove, blocks=False)
            b.heat_source(cx, cy, 1.1, 4.0, 0.5)
        _against_wall(b, rect, 0.7, 0.7, 1.8, b.m_hot(b.uniform(cfg.cold_k) + 8.0, (0.9, 0.9, 0.9), TEX_METAL,
                                                      cfg.emissivity_metal), placed)
    elif style == "lab":
        for _ in range(2):
            _against_wall(b, rect, 2.5, 0.75, 0.9, b.m_passive((0.25, 0.25, 0.28), TEX_METAL, 0.8), placed)
        _against_wall(b, rect, 0.7, 0.7, 1.6, b.m_hot(b.uniform(cfg.equipment_hot_k), (0.85, 0.85, 0.85), TEX_METAL,
                                                      0.6), placed)
        _against_wall(b, rect, 0.8, 0.8, 1.9, b.m_hot(b.uniform(cfg.cold_k), (0.9, 0.9, 0.92), TEX_METAL, 0.6), placed)
        _against_wall(b, rect, 0.5, 0.5, 1.2, b.m_hot(b.uniform(cfg.cold_k) - 10.0, (0.7, 0.7, 0.72), TEX_METAL,
                                                      cfg.emissivity_metal), placed)
    else:  # storage room
        for _ in range(2):
            _against_wall(b, rect, 2.0, 0.6, 2.0, b.m_passive((0.6, 0.45, 0.3), TEX_CARTONS, cfg.emissivity_wood),
                          placed)


def _rows(b: _Builder, rect: Rect, vertical: bool, depth: float, height: float, aisle: float, end_gap: float,
          put: Callable[[Point, Point], None], placed: list) -> None:
    """Parallel rows of long objects (shelves, racks, desk rows) filling ``rect`` with ``aisle`` m between them;
    ``put(lo, hi)`` adds one row piece (cut around door keep-outs)."""
    x0, y0, x1, y1 = _interior(rect)
    if vertical:
        x0, y0, x1, y1 = y0, x0, y1, x1  # rows along y: swap roles
    a0, a1 = y0 + aisle, y1 - aisle
    pos = a0
    while pos + depth <= a1:
        s0, s1 = x0 + end_gap, x1 - end_gap
        if s1 - s0 > 1.5:
            lo = [s0, pos, 0.0]
            hi = [s1, pos + depth, height]
            if vertical:
                lo, hi = [lo[1], lo[0], 0.0], [hi[1], hi[0], height]
            pieces = [(lo, hi)] if _free_spot(b, lo, hi, placed, 0.3) else _split_row(b, lo, hi, vertical, placed)
            for plo, phi in pieces:
                placed.append((tuple(plo), tuple(phi)))
                put(plo, phi)
        pos += depth + aisle


def _split_row(b: _Builder, lo: Point, hi: Point, vertical: bool, placed: list) -> list:
    ax = 1 if vertical else 0
    n = max(2, int((hi[ax] - lo[ax]) / 0.25))
    cuts = np.linspace(lo[ax], hi[ax], n + 1)
    ok = []
    for a, c in zip(cuts[:-1], cuts[1:]):
        plo, phi = list(lo), list(hi)
        plo[ax], phi[ax] = a, c
        ok.append(_free_spot(b, plo, phi, placed, 0.3))
    pieces, k = [], 0
    while k < n:
        if not ok[k]:
            k += 1
            continue
        k0 = k
        while k < n and ok[k]:
            k += 1
        if cuts[k] - cuts[k0] >= 1.0:
            plo, phi = list(lo), list(hi)
            plo[ax], phi[ax] = cuts[k0], cuts[k]
            pieces.append((plo, phi))
    return pieces


# ====================================================================== scenario layouts
def _sizes(rng: np.random.Generator, n: int, lo: float, hi: float, scale: float) -> np.ndarray:
    return np.concatenate([[0.0], np.cumsum(rng.uniform(lo, hi, n) * scale)])


def _layout(scenario: str, b: _Builder) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict[int, str]]:
    """Cell grid (xs, ys, region, kinds, door width) of a scenario."""
    rng, s = b.rng, b.cfg.size_scale
    cw = rng.uniform(1.9, 2.4)  # corridor width
    if scenario in ("corridor", "firefighter"):
        n = 6 if scenario == "corridor" else 4
        room_w = rng.uniform(3.0, 4.5, n) * s
        mid = n // 2
        widths = np.concatenate([[cw], room_w[:mid], [cw], room_w[mid:], [cw]])
        xs = np.concatenate([[0.0], np.cumsum(widths)])
        ys = np.concatenate([[0.0], np.cumsum([rng.uniform(3.5, 5.0) * s, cw, rng.uniform(4.0, 6.0) * s, cw,
                                               rng.uniform(3.5, 5.0) * s])])
        nx, ny = len(xs) - 1, 5
        region = np.arange(ny * nx).reshape(ny, nx) + 1
        region[[1, 3], :] = 0
        region[1:4, [0, mid + 1, nx - 1]] = 0
        region[0, [0, mid + 1, nx - 1]] = -1
        region[4, [0, nx - 1]] = -1
        kinds = {int(r): ("corridor" if r == 0 else "room") for r in np.unique(region) if r >= 0}
    elif scenario in ("office", "lab"):
        n = 4
        xs = _sizes(rng, n, 4.0, 5.5, s)
        ys = np.concatenate([[0.0], np.cumsum([rng.uniform(5.0, 7.0) * s, cw, rng.uniform(7.0, 9.0) * s])])
        region = np.zeros((3, n), int)
        region[0] = np.arange(n) + 1
        if scenario == "office":
            region[2] = [n + 1, n + 1, n + 2, n + 2]
            kinds = {0: "corridor", **{i + 1: "room" for i in range(n)}, n + 1: "hall", n + 2: "hall"}
        else:
            region[2] = [n + 1, n + 1, n + 2, n + 3]
            kinds = {0: "corridor", **{i + 1: "room" for i in range(n)}, n + 1: "hall", n + 2: "room", n + 3: "room"}
    elif scenario == "library":
        xs = _sizes(rng, 4, 4.5, 6.0, s)
        ys = np.concatenate([[0.0], np.cumsum([rng.uniform(4.0, 5.0) * s, 3.0, rng.uniform(12.0, 15.0) * s])])
        region = np.array([[2, 3, 4, 5], [0, 0, 0, 0], [1, 1, 1, 1]])
        kinds = {0: "corridor", 1: "hall", 2: "room", 3: "room", 4: "room", 5: "room"}
    elif scenario == "apartment":
        xs = _sizes(rng, 3, 3.5, 5.0, s)
        ys = np.concatenate([[0.0], np.cumsum([rng.uniform(3.5, 4.5) * s, 1.9, rng.uniform(4.0, 5.0) * s])])
        region = np.array([[1, 2, 3], [0, 0, 0], [4, 4, 5]])
        kinds = {0: "corridor", 1: "room", 2: "room", 3: "room", 4: "hall", 5: "room"}
    elif scenario == "storage":
        xs = _sizes(rng, 4, 6.0, 8.0, s)
        ys = np.concatenate([[0.0], np.cumsum([rng.uniform(4.0, 5.0) * s, rng.uniform(16.0, 22.0) * s])])
        region = np.array([[1, 2, 0, 0], [0, 0, 0, 0]])
        kinds = {0: "hall", 1: "room", 2: "room"}
    else:
        raise ValueError(f"unknown scenario {scenario!r}; choose one of {SCENARIOS}")
    return xs, ys, region, kinds


def _furnish(scenario: str, b: _Builder, rects: dict, kinds: dict) -> None:
    cfg, rng = b.cfg, b.rng
    placed = b.placed
    books = lambda lo, hi: b.box(lo, hi, b.m_passive((0.5, 0.4, 0.3), TEX_BOOKS, cfg.emissivity_wood))
    cartons = lambda lo, hi: b.box(lo, hi, b.m_passive((0.6, 0.45, 0.3), TEX_CARTONS, cfg.emissivity_wood))
    benches = lambda lo, hi: b.box(lo, hi, b.m_passive((0.25, 0.25, 0.28), TEX_METAL, 0.8))
    desks = lambda lo, hi: _desk(b, lo, hi, True)
    for r, cells in rects.items():
        kind = kinds[r]
        x0 = min(c[0] for c in cells); y0 = min(c[1] for c in cells)
        x1 = max(c[2] for c in cells); y1 = max(c[3] for c in cells)
        whole = (x0, y0, x1, y1)
        if kind == "corridor":
            for cell in cells:  # occasional obstacle against a corridor wall (bin, cabinet, fire extinguisher)
                if rng.random() < 0.25:
                    _against_wall(b, cell, 0.6, 0.4, 1.0, b.m_passive((0.7, 0.2, 0.15), TEX_METAL, 0.6), placed,
                                  gap=1.0)
            continue
        if scenario == "library" and kind == "hall":
            _rows(b, whole, bool(rng.random() < 0.5), 0.5, rng.uniform(1.8, 2.2), 1.6, 1.8, books, placed)
        elif scenario == "storage" and kind == "hall":
            _rows(b, whole, bool(rng.random() < 0.5), 1.0, rng.uniform(3.0, 4.0), 2.8, 3.0, cartons, placed)
        elif scenario == "office" and kind == "hall":
            _rows(b, whole, bool(rng.random() < 0.5), 1.4, 0.74, 1.7, 1.5, desks, placed)
        elif scenario == "lab" and kind == "hall":
            _rows(b, whole, bool(rng.random() < 0.5), 1.5, 0.9, 1.8, 1.5, benches, placed)
        else:
            style = {"office": "office", "lab": "lab", "storage": "storage", "library": "office",
                     "corridor": "office", "firefighter": "living"}.get(scenario, "living")
            if scenario == "apartment":
                style = ["living", "bedroom", "kitchen"][int(rng.integers(3))]
            _furnish_room(b, whole, style, placed)


def _add_fires(b: _Builder, n: int) -> None:
    cfg, rng = b.cfg, b.rng
    rooms = [r for r in b.regions if r[4] != "corridor"]
    for _ in range(n):
        x0, y0, x1, y1, _ = rooms[int(rng.integers(len(rooms)))]
        ix0, iy0, ix1, iy1 = _interior((x0, y0, x1, y1), 0.2)
        if ix1 - ix0 < 1.0 or iy1 - iy0 < 1.0:
            continue
        for _try in range(20):
            cx, cy = rng.uniform(ix0 + 0.4, ix1 - 0.4), rng.uniform(iy0 + 0.4, iy1 - 0.4)
            if _free_spot(b, (cx - 0.4, cy - 0.4), (cx + 0.4, cy + 0.4), b.placed, 0.3):
                break
        else:
            continue
        b.placed.append(((cx - 0.4, cy - 0.4, 0.0), (cx + 0.4, cy + 0.4, 1.0)))
        fire = b.mt.add(b.uniform(cfg.fire_k), 0.9, (1.0, 0.6, 0.2), TEX_FIRE, thermal_texture_k=20.0,
                        emission=(4.0, 1.8, 0.4), flicker_k=cfg.fire_flicker_k, passive=False)
        b.fires.append(fire)
        h = rng.uniform(0.6, 1.2)
        b.box((cx - 0.4, cy - 0.4, 0.0), (cx + 0.4, cy + 0.4, h), fire)
        b.heat_source(cx, cy, b.H, cfg.hot_layer_k, 3.5)
        b.heat_source(cx, cy, h, cfg.hot_layer_k * 2, 1.0)


def build_scene(scenario: str, rng: np.random.Generator, cfg: SceneConfig | None = None) -> Scene:
    """Build a random indoor scene of the given scenario (pure function of ``rng``)."""
    if scenario not in SCENARIOS:
        raise ValueError(f"unknown scenario {scenario!r}; choose one of {SCENARIOS}")
    cfg = cfg or SceneConfig()
    cfg.check()
    H = cfg.ceiling_height_m or (5.0 if scenario == "storage" else 2.7)
    b = _Builder(cfg, rng, H)
    xs, ys, region, kinds = _layout(scenario, b)
    rects = _grid_building(b, xs, ys, region, kinds, cfg.door_width_m)
    _furnish(scenario, b, rects, kinds)
    n_fires = cfg.n_fires if cfg.n_fires is not None else (2 if scenario == "firefighter" else 0)
    _add_fires(b, n_fires)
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
    mt = _MaterialTable()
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
