"""Walkable routes through a scene's free space: a clearance raster of the static obstacles, an 8-connected
grid graph that keeps to the middle of free space, shortest paths between region anchors, and line-of-sight
shortcuts (xy in m, world frame)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage
from scipy.sparse import coo_matrix, csr_matrix
from scipy.sparse.csgraph import dijkstra

Region = tuple[float, float, float, float, str]
"""(x0, y0, x1, y1, kind) cell rectangle of free space, m; kind corridor|room|hall."""


@dataclass(frozen=True)
class ClearanceGrid:
    """A raster over the building: cell centres ``xs`` (nx,) and ``ys`` (ny,) (m, spacing ``res_m``) and ``dist``
    (ny, nx), a lower bound (m) on the distance from each centre to the obstacles (0 outside the free regions)."""

    res_m: float
    xs: np.ndarray
    ys: np.ndarray
    dist: np.ndarray


def clearance_grid(obstacle_lo: np.ndarray, obstacle_hi: np.ndarray, bounds_xy: np.ndarray, regions: list[Region],
                   res: float = 0.1, sub: int = 3) -> ClearanceGrid:
    """Clearance raster of obstacle footprints (lower / upper corners (N, >= 2), m) inside ``bounds_xy``
    [[xmin, ymin], [xmax, ymax]]; cells outside ``regions`` get 0. Computed by a Euclidean distance transform on a
    raster ``sub`` times finer, where every fine cell touching an obstacle is occupied; the true distance is at
    least the centre-to-centre distance minus half a fine cell diagonal."""
    (x0, y0), (x1, y1) = bounds_xy
    nx, ny = int(np.ceil((x1 - x0) / res)), int(np.ceil((y1 - y0) / res))
    f = res / sub
    occ = np.zeros((ny * sub, nx * sub), bool)
    lo = np.asarray(obstacle_lo, np.float64)[:, :2]
    hi = np.asarray(obstacle_hi, np.float64)[:, :2]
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
    gx, gy = np.meshgrid(xs, ys)
    inside = np.zeros(gx.shape, bool)
    for rx0, ry0, rx1, ry1, _ in regions:
        inside |= (gx > rx0) & (gx < rx1) & (gy > ry0) & (gy < ry1)
    return ClearanceGrid(res, xs, ys, np.where(inside, dist, 0.0))


def plan_route(grid: ClearanceGrid, regions: list[Region], rng: np.random.Generator, length_m: float,
               clearance_m: float, name: str) -> np.ndarray:
    """(M, 2) xy waypoints (m, world) of a walkable route through free space (corridors, doors, rooms, junction
    turns), every point of the polyline >= ``clearance_m`` from static obstacles; total length >= ``length_m``
    (it may revisit areas / loop). Legs are shortest paths between random region anchors, shortcut where the
    straight line keeps the clearance. ``ValueError`` naming the scene (``name``) when there is no such route."""
    res, xs, ys, dist = grid.res_m, grid.xs, grid.ys, grid.dist
    free = dist >= clearance_m + 0.72 * res
    lab, n = ndimage.label(free, structure=np.ones((3, 3)))
    if n == 0:
        raise ValueError(f"{name}: no free space with clearance {clearance_m} m")
    big = np.bincount(lab.ravel())[1:].argmax() + 1
    comp = lab == big
    graph, node_of = _grid_graph(comp, dist, res)
    cells = np.flatnonzero(comp.ravel())
    anchors = []
    for x0, y0, x1, y1, _ in regions:
        inside = ((xs[None, :] > x0) & (xs[None, :] < x1) & (ys[:, None] > y0) & (ys[:, None] < y1) & comp)
        flat = np.flatnonzero(inside.ravel())
        if len(flat):
            cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
            iy, ix = np.unravel_index(flat, comp.shape)
            anchors.append(flat[np.argmin((xs[ix] - cx) ** 2 + (ys[iy] - cy) ** 2)])
    anchors = np.unique(np.array(anchors, np.int64)) if anchors else cells[:1]
    cur = int(rng.choice(anchors)) if len(anchors) > 1 else int(rng.choice(cells))
    pts = [_cell_xy(cur, xs, ys)]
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
                raise ValueError(f"{name}: route planner found no path")
        leg = np.array([_cell_xy(cells[k], xs, ys) for k in chain[::-1]])
        leg = _shortcut(leg, free, xs, ys, res)
        total += float(np.linalg.norm(np.diff(leg, axis=0), axis=1).sum())
        pts.extend(leg[1:])
        cur = tgt
    else:
        raise ValueError(f"{name}: could not build a route of {length_m} m")
    return np.array(pts)


def _cell_xy(flat: int, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
    iy, ix = divmod(int(flat), len(xs))
    return np.array([xs[ix], ys[iy]])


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
