"""Furnishing: furniture against walls, rows of shelves, racks and desks, corridor obstacles and fires, placed
without overlap and clear of doors (m, world; temperatures in K)."""
from __future__ import annotations

import itertools
from collections.abc import Callable

import numpy as np

from hybrid_tio.sim.builder import WALL_THICKNESS_M, Point, Put, Rect, SceneBuilder
from hybrid_tio.sim.materials import TEX_BOOKS, TEX_CARTONS, TEX_FABRIC, TEX_FIRE, TEX_METAL, TEX_SCREEN, TEX_WOOD


def _interior(rect: Rect, margin: float = 0.0) -> Rect:
    x0, y0, x1, y1 = rect
    m = WALL_THICKNESS_M / 2 + 0.02 + margin
    return x0 + m, y0 + m, x1 - m, y1 - m


def _free_spot(b: SceneBuilder, lo: Point, hi: Point, placed: list, gap: float) -> bool:
    for x, y, r in b.keepout:
        if x > lo[0] - r and x < hi[0] + r and y > lo[1] - r and y < hi[1] + r:
            return False
    for plo, phi in placed:
        if lo[0] < phi[0] + gap and hi[0] > plo[0] - gap and lo[1] < phi[1] + gap and hi[1] > plo[1] - gap:
            return False
    return True


def _against_wall(b: SceneBuilder, rect: Rect, w: float, d: float, h: float, put: Put, placed: list, gap: float = 1.3,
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
            x = b.rng.uniform(x0, x1 - ww)
            lo = (x, y0, z0)
        elif side == 1:
            x = b.rng.uniform(x0, x1 - ww)
            lo = (x, y1 - dd, z0)
        elif side == 2:
            y = b.rng.uniform(y0, y1 - dd)
            lo = (x0, y, z0)
        else:
            y = b.rng.uniform(y0, y1 - dd)
            lo = (x1 - ww, y, z0)
        hi = (lo[0] + ww, lo[1] + dd, z0 + h)
        if _free_spot(b, lo, hi, placed, gap):
            placed.append((lo, hi))
            if callable(put):
                put(lo, hi)
            else:
                b.box(lo, hi, put)
            return lo, hi
    return None


def _desk(b: SceneBuilder, lo: Point, hi: Point, with_monitor: bool) -> None:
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


def _furnish_room(b: SceneBuilder, rect: Rect, style: str, placed: list) -> None:
    """Typical furniture of a room along its walls."""
    cfg = b.cfg

    def shelf() -> int:
        return b.m_passive((0.5, 0.4, 0.3), TEX_BOOKS, cfg.emissivity_wood)

    def wood(c: tuple[float, float, float] = (0.55, 0.42, 0.3)) -> int:
        return b.m_passive(c, TEX_WOOD, cfg.emissivity_wood)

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


def _rows(b: SceneBuilder, rect: Rect, vertical: bool, depth: float, height: float, aisle: float, end_gap: float,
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


def _split_row(b: SceneBuilder, lo: Point, hi: Point, vertical: bool, placed: list) -> list:
    """The free pieces (>= 1 m long) of a row that crosses a keep-out or placed object, cut at 0.25 m steps."""
    ax = 1 if vertical else 0
    n = max(2, int((hi[ax] - lo[ax]) / 0.25))
    cuts = np.linspace(lo[ax], hi[ax], n + 1)
    ok = []
    for a, c in itertools.pairwise(cuts):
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


def _passive_box(b: SceneBuilder, albedo: tuple[float, float, float], texture: int,
                 emissivity: float) -> Callable[[Point, Point], None]:
    """A row ``put`` that adds one box per call, each with its own new passive material."""

    def put(lo: Point, hi: Point) -> None:
        b.box(lo, hi, b.m_passive(albedo, texture, emissivity))

    return put


def furnish(scenario: str, b: SceneBuilder, rects: dict, kinds: dict) -> None:
    """Furniture of every region ``rects`` (region id -> cell rectangles, m) by scenario and region kind:
    rows of shelves, racks or desks in halls, furniture along the walls of rooms, occasional corridor obstacles."""
    cfg, rng = b.cfg, b.rng
    placed = b.placed
    books = _passive_box(b, (0.5, 0.4, 0.3), TEX_BOOKS, cfg.emissivity_wood)
    cartons = _passive_box(b, (0.6, 0.45, 0.3), TEX_CARTONS, cfg.emissivity_wood)
    benches = _passive_box(b, (0.25, 0.25, 0.28), TEX_METAL, 0.8)

    def desks(lo: Point, hi: Point) -> None:
        _desk(b, lo, hi, True)

    for r, cells in rects.items():
        kind = kinds[r]
        x0, y0 = min(c[0] for c in cells), min(c[1] for c in cells)
        x1, y1 = max(c[2] for c in cells), max(c[3] for c in cells)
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


def add_fires(b: SceneBuilder, n: int) -> None:
    """Up to ``n`` burning objects (0.8 m square, flickering, K) on free floor in rooms and halls, each with a
    hot gas layer under the ceiling and a local heat source; a room with no free spot gets none."""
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
