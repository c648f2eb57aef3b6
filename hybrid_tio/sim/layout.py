"""Building layouts: each scenario's grid of cells merged into regions (corridors, rooms, halls), and the walls,
doors, windows and radiators between regions (m, world; z up, floor at 0)."""
from __future__ import annotations

import numpy as np

from hybrid_tio.sim.builder import DOOR_HEIGHT_M, WALL_THICKNESS_M, SceneBuilder
from hybrid_tio.sim.materials import TEX_GLASS, TEX_METAL, TEX_WOOD

SCENARIOS: tuple[str, ...] = ("corridor", "office", "library", "apartment", "storage", "firefighter", "lab")


def _wall_run(b: SceneBuilder, vertical: bool, line: float, a: float, c: float, openings: list, mat: int) -> None:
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


def build_walls(b: SceneBuilder, xs: np.ndarray, ys: np.ndarray, region: np.ndarray, kinds: dict[int, str],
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


def _sizes(rng: np.random.Generator, n: int, lo: float, hi: float, scale: float) -> np.ndarray:
    return np.concatenate([[0.0], np.cumsum(rng.uniform(lo, hi, n) * scale)])


def scenario_grid(scenario: str, b: SceneBuilder) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict[int, str]]:
    """Cell grid of a scenario: cell edges ``xs``, ``ys`` (m), ``region`` (ny, nx) ids (-1 outside) and ``kinds``
    (region id -> corridor|room|hall). ``ValueError`` for an unknown scenario."""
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
