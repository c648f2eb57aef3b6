"""Surface fields at ray hits: temperature (thermal view) and albedo / emission (RGB view) from the same geometry.

Textures are world-space in face-local coordinates (u: horizontal along the face, or x on floor/ceiling; v: height
z, or y on floor/ceiling), offset per material and face axis, so a surface looks the same from every view. Thermal
fields are smooth (walls within about 1-2 K of ambient, slow gradients, warm halos around heat sources) while albedo
fields are richly textured (posters, tiles, books, cartons, wood grain, speckle).
"""
from __future__ import annotations

import numpy as np

from hybrid_tio.sim import materials as M
from hybrid_tio.sim import scene as S
from hybrid_tio.sim.raycast import SurfaceHit
from hybrid_tio.sim.textures import SIZE, TextureBank

_OFFSET_CHANNEL = 7
A = np.ndarray  # texture helpers: (n,) face coordinates u, v and lattice offsets ou, ov (m); base/out (n, 3) albedo


def near_box(xyz: np.ndarray, points: np.ndarray, radius: np.ndarray | float) -> np.ndarray:
    """(K,) bool: which of ``xyz`` (K, 3) lie within ``radius`` (m) of the bounding box of the finite ``points``."""
    pts = points.reshape(-1, 3)
    lo = np.array([pts[:, k].min() for k in range(3)])  # per column: much faster than an axis-0 reduction
    hi = np.array([pts[:, k].max() for k in range(3)])
    d = np.linalg.norm(np.maximum(np.maximum(lo - xyz, xyz - hi), 0.0), axis=1)
    return d <= radius


class _Coords:
    """Face-local texture coordinates of a hit (flattened), with per-material/axis lattice offsets."""

    def __init__(self, scene: S.Scene, hit: SurfaceHit) -> None:
        self.bank: TextureBank = scene.texture_bank()
        self.mat = hit.material.reshape(-1)
        n = hit.normal_w.reshape(-1, 3)
        self.ax = np.where(n[:, 0] != 0, 0, np.where(n[:, 1] != 0, 1, 2))
        p = hit.point_w.reshape(-1, 3)
        self.u = np.where(self.ax == 0, p[:, 1], p[:, 0])
        self.v = np.where(self.ax == 2, p[:, 1], p[:, 2])
        key = self.mat * 3 + self.ax
        self.ou = self.bank.cell(key, 0, _OFFSET_CHANNEL) * np.float32(SIZE)
        self.ov = self.bank.cell(key, 1, _OFFSET_CHANNEL) * np.float32(SIZE)


def surface_temperature(scene: S.Scene, hit: SurfaceHit, t_s: float) -> np.ndarray:
    """(H, W) float32 true surface temperature (K) of each hit at time ``t_s`` (s): material temperature (with fire
    flicker) + smooth variation + vertical gradient and heat-source halos on passive surfaces + lamp panels."""
    c = _Coords(scene, hit)
    m = scene.materials
    mat = c.mat
    T = scene.material_temperature(t_s)[mat]
    sc = np.float32(1.0 / scene.cfg.wall_variation_scale_m)
    T = T + m.thermal_texture_k[mat] * c.bank.fbm(c.u * sc + c.ou, c.v * sc + c.ov, 0, 2)
    passive = m.passive[mat]
    p = hit.point_w.reshape(-1, 3)
    px, py, pz = p[:, 0], p[:, 1], p[:, 2]
    warm = np.float32(scene.cfg.vertical_gradient_k_per_m) * (pz - np.float32(1.35))
    src = scene.heat_sources
    if len(src):
        for x, y, z, amp, r in src[near_box(src[:, :3], p, 3.0 * src[:, 4])]:
            d2 = (px - x) ** 2 + (py - y) ** 2 + (pz - z) ** 2
            warm += amp * np.exp(d2 * np.float32(-0.5 / (r * r)))
    T = np.where(passive, T + warm, T)
    ceil = np.flatnonzero(mat == scene.ceiling_material)
    if len(ceil):
        T = T.copy()
        T[ceil[scene.lamp_mask(px[ceil], py[ceil])]] = scene.lamp_temperature_k
    if len(scene.fire_materials):
        fire = np.isin(mat, scene.fire_materials)
        if fire.any():
            T[fire] += 80.0 * c.bank.fbm(c.u[fire] * 4.0, c.v[fire] * 4.0 - 3.0 * t_s, 2, 2)
    return T.reshape(hit.depth.shape).astype(np.float32)


def _wall(b: TextureBank, u: A, v: A, ou: A, ov: A, base: A) -> A:
    """Painted wall: blotchy paint + fine grain, a chair rail, skirting, and posters / notice boards (about one per
    1.6 m of wall) with blocky high-contrast content."""
    tone = (1.0 + 0.15 * b.fbm(u * 2.0 + ou, v * 2.0 + ov, 0, 2) + 0.25 * (b.smooth(u * 25 + ou, v * 25 + ov, 3) - 0.5))
    out = base * tone[:, None]
    rail = (v > 0.95) & (v < 1.0)
    out[rail] *= 0.6
    cell = np.floor(u / 1.6)
    fu = u / 1.6 - cell
    w = 0.3 + 0.4 * b.cell(cell + ou, ov, 1)
    top = 1.5 + 0.4 * b.cell(cell + ou, ov, 5)
    poster = (b.cell(cell + ou, ov, 2) < 0.7) & (fu > 0.15) & (fu < 0.15 + w) & (v > 1.1) & (v < top)
    if poster.any():
        iu, iv = np.floor(u[poster] * 10) + ou[poster], np.floor(v[poster] * 14)
        out[poster] = 0.05 + 0.9 * np.stack([b.cell(iu, iv, k) for k in (4, 5, 6)], -1)
    low = v < 0.1
    out[low] = base[low] * 0.3
    return out


def _tiles(b: TextureBank, u: A, v: A, ou: A, ov: A, base: A, size: float, grout: float) -> A:
    fu, fv = u / size, v / size
    iu, iv = np.floor(fu), np.floor(fv)
    tone = (0.8 + 0.4 * b.cell(iu + ou, iv + ov, 1)) * (1.0 + 0.3 * (b.smooth(u * 30 + ou, v * 30 + ov, 2) - 0.5))
    line = ((fu - iu) < grout) | ((fv - iv) < grout)
    return base * np.where(line, np.float32(0.45), tone)[:, None]


def _books(b: TextureBank, u: A, v: A, ou: A, ax: A, base: A) -> A:
    row = np.floor(v / 0.38)
    fv = v / 0.38 - row
    book = np.floor(u / 0.035) + ou
    out = np.stack([0.1 + 0.8 * b.cell(book, row, k) for k in (1, 2, 3)], -1)
    top = 0.08 + 0.85 * (0.55 + 0.45 * b.cell(book, row, 4))
    out[fv > top] = 0.05
    board = (fv < 0.06) | (ax == 2)
    out[board] = base[board]
    return out


def _cartons(b: TextureBank, u: A, v: A, ou: A, ov: A, base: A) -> A:
    cu, cv = np.floor(u / 0.55), np.floor(v / 0.42)
    fu, fv = u / 0.55 - cu, v / 0.42 - cv
    out = base * (0.7 + 0.45 * b.cell(cu + ou, cv + ov, 1))[:, None]
    label = (b.cell(cu + ou, cv + ov, 2) < 0.6) & (np.abs(fu - 0.5) < 0.18) & (np.abs(fv - 0.55) < 0.12)
    bars = b.cell(np.floor(u * 120), cu + ov, 3) < 0.5
    out[label] = 0.9
    out[label & bars & (fv < 0.6)] = 0.1
    out[(fu < 0.03) | (fv < 0.04)] = 0.04
    out[(v / 1.3 - np.floor(v / 1.3)) < 0.08] = (0.9, 0.4, 0.05)
    return out


def surface_albedo(scene: S.Scene, hit: SurfaceHit) -> np.ndarray:
    """(H, W, 3) float32 linear RGB albedo of each hit (procedural, world-space)."""
    c = _Coords(scene, hit)
    b = c.bank
    tex = scene.materials.texture[c.mat]
    order = np.argsort(tex.astype(np.uint8), kind="stable")  # radix sort: group pixels by texture kind (slices)
    counts = np.bincount(tex, minlength=M.TEX_METAL + 1)
    bounds = np.concatenate([[0], np.cumsum(counts)])
    u, v, ou, ov, ax = c.u[order], c.v[order], c.ou[order], c.ov[order], c.ax[order]
    base = scene.materials.albedo[c.mat[order]]
    out = base.copy()
    for kind in np.flatnonzero(counts):
        sl = slice(bounds[kind], bounds[kind + 1])
        uu, vv, pu, pv, bb = u[sl], v[sl], ou[sl], ov[sl], base[sl]
        if kind == M.TEX_WALL:
            out[sl] = _wall(b, uu, vv, pu, pv, bb)
        elif kind == M.TEX_FLOOR:
            out[sl] = _tiles(b, uu, vv, pu, pv, bb, 0.5, 0.03)
        elif kind == M.TEX_CEILING:
            out[sl] = _tiles(b, uu, vv, pu, pv, bb, 0.6, 0.02)
        elif kind == M.TEX_BOOKS:
            out[sl] = _books(b, uu, vv, pu, ax[sl], bb)
        elif kind == M.TEX_CARTONS:
            out[sl] = _cartons(b, uu, vv, pu, pv, bb)
        elif kind == M.TEX_WOOD:
            g = np.sin(uu * 40.0 + vv * 3.0 + 8.0 * b.fbm(uu * 1.5 + pu, vv * 0.7 + pv, 1, 2))
            out[sl] = bb * (0.85 + 0.12 * g)[:, None]
        elif kind in (M.TEX_FABRIC, M.TEX_METAL):
            out[sl] = bb * (0.85 + 0.3 * b.smooth(uu * 15 + pu, vv * 15 + pv, 2))[:, None]
        elif kind == M.TEX_SCREEN:
            lit = b.cell(np.floor(uu * 30) + pu, np.floor(vv * 40), 3) < 0.4
            out[sl] = np.where(lit[:, None], np.float32(0.6), bb)
    res = np.empty_like(out)
    res[order] = np.clip(out, 0.0, 1.0)
    return res.reshape(hit.point_w.shape)


def surface_emission(scene: S.Scene, hit: SurfaceHit, t_s: float) -> np.ndarray:
    """(H, W, 3) float32 emitted visible radiance (lamp panels, windows, screens, fire) in units of a white surface
    under nominal lamp light; fire flickers with ``t_s`` (s)."""
    mat = hit.material
    out = scene.materials.emission[mat]
    p = hit.point_w
    ceil = mat == scene.ceiling_material
    if ceil.any():
        q = p[ceil]
        lit = np.zeros(mat.shape, bool)
        lit[ceil] = scene.lamp_mask(q[:, 0], q[:, 1])
        out[lit] = 3.0
    if len(scene.fire_materials):
        fire = np.isin(mat, scene.fire_materials)
        if fire.any():
            q = p[fire]
            f = 0.6 + 0.8 * scene.texture_bank().smooth(5.0 * (q[:, 0] + q[:, 1]), 5.0 * q[:, 2] - 4.0 * t_s, 5)
            out[fire] *= f[:, None]
    return out
