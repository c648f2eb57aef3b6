"""Per-pixel ray casting of a :class:`~hybrid_tio.sim.scene.Scene` from a pinhole camera.

All rays share the camera centre, so casting against axis-aligned boxes is done by visibility ordering instead of
a ray x box slab test: (1) cull boxes outside the view frustum and boxes hidden behind floor-to-ceiling walls (a
2-D angular occlusion buffer); (2) sort the rest so that a box that may occlude another is drawn after it (for
disjoint boxes this follows from their separating planes and the camera position); (3) rasterise their
camera-facing faces (near-plane clipped) into a face-index image with OpenCV; (4) intersect each pixel's ray with
its face's plane, which is exact, and repair the face-boundary pixels where the rasteriser bled a face over its
edge (the ray misses that face's rectangle): nearest valid 4-neighbour face, else an exact slab test. Floor
(z = 0) and ceiling are the background. Camera frame: OpenCV (x right, y down, z forward); pixel centres at
integer coordinates.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np

from hybrid_tio.sim.scene import Scene

NEAR_M = 0.05
"""Near clipping distance, m."""
_SHIFT = 4  # sub-pixel bits for cv2.fillConvexPoly
_CLAMP = float(1 << 22)
_BINS = 360  # angular bins of the wall occlusion buffer (1 deg)
_OCCLUDER_RANGE_M = 12.0  # walls nearer than this (xy) act as occluders
_OCCLUSION_MARGIN_M = 0.3


@dataclass
class SurfaceHit:
    """What each pixel's ray hits (all float32 except ``material``)."""

    depth: np.ndarray
    """(H, W) z-depth along the camera's optical axis, m (inf for no hit)."""
    point_w: np.ndarray
    """(H, W, 3) world coordinates of the hit, m."""
    normal_w: np.ndarray
    """(H, W, 3) unit surface normals (world), pointing towards the camera side."""
    material: np.ndarray
    """(H, W) int32 index into ``scene.materials``."""
    range_m: np.ndarray
    """(H, W) ray length from the camera centre, m (for smoke extinction)."""


def matmul3(X: np.ndarray, M: np.ndarray) -> np.ndarray:
    """``X @ M`` for X (..., 3) and M (3, k) as elementwise sums: BLAS threading on a loaded machine can make tiny
    matrix products 100x slower."""
    return X[..., 0:1] * M[0] + X[..., 1:2] * M[1] + X[..., 2:3] * M[2]


@lru_cache(maxsize=16)
def _rays(fx: float, fy: float, cx: float, cy: float, width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
    """Camera-frame rays with z = 1, (H*W, 3) float32, and their lengths (H*W,)."""
    u, v = np.meshgrid(np.arange(width, dtype=np.float64), np.arange(height, dtype=np.float64))
    r = np.stack([(u - cx) / fx, (v - cy) / fy, np.ones_like(u)], -1).reshape(-1, 3)
    n = np.linalg.norm(r, axis=1).astype(np.float32)
    r = r.astype(np.float32)
    r.setflags(write=False)
    n.setflags(write=False)
    return r, n


def camera_rays(K: np.ndarray, width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
    """(H*W, 3) float32 camera-frame ray directions with unit z, and their norms (H*W,)."""
    return _rays(float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2]), int(width), int(height))


def _hidden_behind_walls(lo: np.ndarray, hi: np.ndarray, o: np.ndarray, ceiling_m: float) -> np.ndarray:
    """(n,) bool: boxes certainly hidden behind floor-to-ceiling boxes ("walls") as seen from ``o``.

    A wall blocks every 3-D ray whose xy projection crosses its footprint (the camera is between floor and ceiling),
    so occlusion is decided in 2-D on an angular buffer: for each bin, the farthest of the distances at which its
    two edge rays leave the nearest wall; a box is hidden when it lies beyond that (plus a margin) in every bin it
    spans. Gaps narrower than a bin (1 deg) are not resolved: doors are wider than that out to 70 m.
    """
    n = len(lo)
    hidden = np.zeros(n, bool)
    ox, oy = o[0], o[1]
    dxy = np.hypot(np.maximum(np.maximum(lo[:, 0] - ox, ox - hi[:, 0]), 0.0),
                   np.maximum(np.maximum(lo[:, 1] - oy, oy - hi[:, 1]), 0.0))
    wall = (lo[:, 2] <= 1e-3) & (hi[:, 2] >= ceiling_m - 1e-3) & (dxy > 0) & (dxy < _OCCLUDER_RANGE_M)
    if not wall.any() or n == 0:
        return hidden
    a = np.linspace(-np.pi, np.pi, _BINS + 1)
    ca, sa = np.cos(a)[:, None], np.sin(a)[:, None]
    wl, wh = lo[wall], hi[wall]
    with np.errstate(divide="ignore", invalid="ignore"):
        tx1, tx2 = (wl[:, 0] - ox) / ca, (wh[:, 0] - ox) / ca
        ty1, ty2 = (wl[:, 1] - oy) / sa, (wh[:, 1] - oy) / sa
        tn = np.fmax(np.fmin(tx1, tx2), np.fmin(ty1, ty2))  # fmin/fmax skip the NaN of 0/0 (ray on a slab plane)
        tf = np.fmin(np.fmax(tx1, tx2), np.fmax(ty1, ty2))
    exit_ = np.where((tn <= tf) & (tf > 0), tf, np.inf).min(axis=1)  # (BINS+1,)
    occ = np.maximum(exit_[:-1], exit_[1:]) + _OCCLUSION_MARGIN_M
    occ2 = np.concatenate([occ, occ, [np.inf]])
    cxy = np.stack([[lo[:, 0], lo[:, 1]], [hi[:, 0], lo[:, 1]], [hi[:, 0], hi[:, 1]], [lo[:, 0], hi[:, 1]]])  # (4,2,n)
    ang = np.arctan2(cxy[:, 1] - oy, cxy[:, 0] - ox)  # (4, n)
    mid = np.arctan2((lo[:, 1] + hi[:, 1]) / 2 - oy, (lo[:, 0] + hi[:, 0]) / 2 - ox)
    rel = np.mod(ang - mid + np.pi, 2 * np.pi) - np.pi
    a0, a1 = mid + rel.min(axis=0), mid + rel.max(axis=0)
    step = 2 * np.pi / _BINS
    i0 = np.floor((a0 + np.pi) / step).astype(np.int64) % _BINS
    width = np.floor((a1 + np.pi) / step).astype(np.int64) - np.floor((a0 + np.pi) / step).astype(np.int64) + 1
    cand = (dxy > 0) & (width < _BINS // 2)
    if not cand.any():
        return hidden
    starts, ends = i0[cand], i0[cand] + width[cand]
    far = np.maximum.reduceat(occ2, np.stack([starts, ends], 1).ravel())[::2]
    hidden[cand] = dxy[cand] > far
    return hidden


def _draw_order(lo: np.ndarray, hi: np.ndarray, o: np.ndarray) -> np.ndarray:
    """Indices of boxes in back-to-front order: box a comes after box b whenever a can occlude b but not vice versa.

    Box A cannot occlude B if, along some axis where they are separated, the camera is beyond A's side facing B
    (a straight ray cannot go back across the separating plane). Cycles (possible only in contrived stacks) are
    broken by drawing the farthest remaining box first.
    """
    n = len(lo)
    if n == 0:
        return np.zeros(0, np.int64)
    la, ha = lo[:, None, :], hi[:, None, :]
    lb, hb = lo[None, :, :], hi[None, :, :]
    blocked = np.any(((ha <= lb) & (o > ha)) | ((la >= hb) & (o < la)), axis=2)  # A cannot occlude B
    can = ~blocked
    after = can & ~can.T  # after[a, b]: a must be drawn after b
    np.fill_diagonal(after, False)
    dist = np.linalg.norm(np.clip(o, lo, hi) - o, axis=1)
    a_idx, b_idx = np.nonzero(after)
    indeg = np.bincount(a_idx, minlength=n).tolist()
    succ: list[list[int]] = [[] for _ in range(n)]
    for a, b in zip(a_idx.tolist(), b_idx.tolist()):
        succ[b].append(a)
    far_first = np.argsort(-dist, kind="stable").tolist()
    ready = [i for i in far_first[::-1] if indeg[i] == 0]  # stack: farthest on top
    done = [False] * n
    order: list[int] = []
    while len(order) < n:  # Kahn's algorithm
        if not ready:  # a cycle: force the farthest remaining box
            ready.append(next(i for i in far_first if not done[i]))
        i = ready.pop()
        if done[i]:
            continue
        done[i] = True
        order.append(i)
        for a in succ[i]:
            indeg[a] -= 1
            if indeg[a] == 0 and not done[a]:
                ready.append(a)
    return np.array(order, np.int64)


def _clip_near(P: np.ndarray) -> np.ndarray:
    """Clip a convex polygon (k, 3) in camera coordinates to z >= NEAR_M (Sutherland-Hodgman)."""
    out = []
    k = len(P)
    for i in range(k):
        a, b = P[i], P[(i + 1) % k]
        ina, inb = a[2] >= NEAR_M, b[2] >= NEAR_M
        if ina:
            out.append(a)
        if ina != inb:
            s = (NEAR_M - a[2]) / (b[2] - a[2])
            out.append(a + s * (b - a))
    return np.array(out).reshape(-1, 3)


def cast(scene: Scene, T_world_cam: np.ndarray, K: np.ndarray, width: int, height: int, t_s: float) -> SurfaceHit:
    """Cast one ray per pixel from the camera at ``T_world_cam`` (camera -> world, OpenCV camera frame) with
    intrinsics ``K`` into ``scene`` with its people placed at time ``t_s`` (s)."""
    T = np.asarray(T_world_cam, np.float64)
    R, o = T[:3, :3], T[:3, 3]
    rays_c, ray_len = camera_rays(K, width, height)
    Rf = R.astype(np.float32)
    d = rays_c[:, 0:1] * Rf[:, 0] + rays_c[:, 1:2] * Rf[:, 1] + Rf[:, 2]  # (N, 3) world directions, z_cam = 1
    dlo, dhi, dmat = scene.dynamic_boxes(t_s)
    lo = np.concatenate([scene.box_min, dlo]).astype(np.float64)
    hi = np.concatenate([scene.box_max, dhi]).astype(np.float64)
    mat = np.concatenate([scene.box_material, dmat])
    # ---- cull: camera inside a box, or all 8 corners outside one frustum plane
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    inside = np.all((lo < o) & (o < hi), axis=1)
    sel = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0], [0, 0, 1], [1, 0, 1], [0, 1, 1], [1, 1, 1]], bool)
    corners = np.where(sel[None], hi[:, None, :], lo[:, None, :])  # (B, 8, 3)
    Xc = matmul3(corners - o, R)  # camera coords
    planes = np.array([[fx, 0, cx + 1], [-fx, 0, width - cx], [0, fy, cy + 1], [0, -fy, height - cy],
                       [0, 0, 1.0]])
    offs = np.array([0, 0, 0, 0, -NEAR_M])
    outside = np.any(np.all(matmul3(Xc, planes.T) + offs < 0, axis=1), axis=1)
    keep = np.flatnonzero(~inside & ~outside)
    lo, hi, mat = lo[keep], hi[keep], mat[keep]
    keep = np.flatnonzero(~_hidden_behind_walls(lo, hi, o, scene.ceiling_height_m))
    lo, hi, mat = lo[keep], hi[keep], mat[keep]
    order = _draw_order(lo, hi, o)
    lo, hi, mat = lo[order], hi[order], mat[order]
    # ---- camera-facing faces of every box (box-major, back to front): axis k at lo (o_k < lo_k) or hi (o_k > hi_k)
    front_lo, front_hi = o < lo, o > hi  # (n, 3)
    vis = front_lo | front_hi
    bi, fk = np.nonzero(vis)
    coord = np.where(front_lo[bi, fk], lo[bi, fk], hi[bi, fk])
    sign = np.where(front_lo[bi, fk], -1.0, 1.0)
    fi, fj = (fk + 1) % 3, (fk + 2) % 3
    quad = np.empty((len(bi), 4, 3))
    r = np.arange(len(bi))
    quad[r, :, fk] = coord[:, None]
    li, hi_i, lj, hj = lo[bi, fi], hi[bi, fi], lo[bi, fj], hi[bi, fj]
    quad[r, :, fi] = np.stack([li, hi_i, hi_i, li], 1)
    quad[r, :, fj] = np.stack([lj, lj, hj, hj], 1)
    P = matmul3(quad - o, R)  # (F, 4, 3) camera coords
    zmin = P[..., 2].min(axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        uv = np.stack([fx * P[..., 0] / P[..., 2] + cx, fy * P[..., 1] / P[..., 2] + cy], -1)
    pts_all = np.round(np.clip(uv, -_CLAMP, _CLAMP) * (1 << _SHIFT)).astype(np.int32)
    ids = np.where(d[:, 2] < 0, 0, 1).astype(np.int32).reshape(height, width)
    for f in range(len(bi)):
        if zmin[f] >= NEAR_M:
            pts = pts_all[f]
        else:
            C = _clip_near(P[f])
            if len(C) < 3:
                continue
            pts = np.round(np.clip(np.stack([fx * C[:, 0] / C[:, 2] + cx, fy * C[:, 1] / C[:, 2] + cy], 1),
                                   -_CLAMP, _CLAMP) * (1 << _SHIFT)).astype(np.int32)
        cv2.fillConvexPoly(ids, pts, f + 2, lineType=cv2.LINE_8, shift=_SHIFT)
    # face tables: floor (id 0), ceiling (id 1), then box faces
    f_sign = np.concatenate([[1.0, -1.0], sign]).astype(np.float32)
    f_mat = np.concatenate([[scene.floor_material, scene.ceiling_material], mat[bi]]).astype(np.int32)
    # ---- per-pixel hit on the face drawn there. Rasterisation bleeds faces over their edges by up to a pixel, so on
    # face-boundary pixels the ray must meet the face's rectangle; misses take the nearest 4-neighbour face that the
    # ray does meet, or (rarely) an exact slab test against the candidate boxes.
    inf2 = np.array([np.inf, np.inf])
    faces = _Faces(
        axis=np.concatenate([[2, 2], fk]).astype(np.int64),
        c=(np.concatenate([[0.0, scene.ceiling_height_m], coord]) - o[np.concatenate([[2, 2], fk])]).astype(np.float32),
        i=np.concatenate([[0, 0], fi]).astype(np.int64), j=np.concatenate([[1, 1], fj]).astype(np.int64),
        lo_i=np.concatenate([-inf2, li]).astype(np.float32), hi_i=np.concatenate([inf2, hi_i]).astype(np.float32),
        lo_j=np.concatenate([-inf2, lj]).astype(np.float32), hi_j=np.concatenate([inf2, hj]).astype(np.float32),
        o=o.astype(np.float32), d=d)
    edge = np.zeros((height, width), bool)
    hdiff = ids[:, 1:] != ids[:, :-1]
    vdiff = ids[1:] != ids[:-1]
    edge[:, 1:] |= hdiff
    edge[:, :-1] |= hdiff
    edge[1:] |= vdiff
    edge[:-1] |= vdiff
    edge = np.flatnonzero(edge)
    fid = ids.ravel().copy()
    _, ok = faces.hit(fid[edge], edge)
    bad = edge[~ok]
    if len(bad):
        yy, xx = np.divmod(bad, width)
        pad = np.pad(ids, 1, mode="edge")
        cand = np.stack([pad[yy + 1 + dy, xx + 1 + dx] for dy, dx in _NEIGHBOURS], 1)
        tc, okc = faces.hit(cand.ravel(), np.repeat(bad, len(_NEIGHBOURS)))
        tc = np.where(okc, tc, np.inf).reshape(cand.shape)
        k = np.argmin(tc, axis=1)
        found = np.isfinite(tc[np.arange(len(bad)), k])
        fid[bad[found]] = cand[np.arange(len(bad)), k][found]
        rest = bad[~found]
        if len(rest):
            face_of = np.full((len(lo), 3), -1, np.int64)
            face_of[bi, fk] = np.arange(len(bi)) + 2
            rect = np.full((len(lo), 4), np.inf)
            if len(bi):
                fr = np.concatenate([uv.min(axis=1), uv.max(axis=1)], axis=1)  # (F, 4) face rectangles, px
                fr[zmin < NEAR_M] = (-np.inf, -np.inf, np.inf, np.inf)
                starts = np.flatnonzero(np.r_[True, bi[1:] != bi[:-1]])
                rect[bi[starts], :2] = np.minimum.reduceat(fr[:, :2], starts, axis=0)
                rect[bi[starts], 2:] = np.maximum.reduceat(fr[:, 2:], starts, axis=0)
            pix = np.stack([rest % width, rest // width], 1).astype(np.float64)
            fid[rest] = _exact_faces(d[rest].astype(np.float64), o, lo, hi, face_of, pix,
                                     rect + (-1.0, -1.0, 1.0, 1.0))
    rows = np.arange(len(fid))
    ax = faces.axis[fid]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = faces.c[fid] / d[rows, ax]
    t = np.where(t > 0, t, np.float32(np.inf))  # also maps NaN to inf
    point = faces.o + np.where(np.isfinite(t), t, 0)[:, None] * d
    normal = np.zeros((len(fid), 3), np.float32)
    normal[rows, ax] = f_sign[fid]
    return SurfaceHit(
        depth=t.reshape(height, width),
        point_w=point.reshape(height, width, 3),
        normal_w=normal.reshape(height, width, 3),
        material=f_mat[fid].reshape(height, width),
        range_m=(t * ray_len).reshape(height, width),
    )


_NEIGHBOURS = ((-1, 0), (0, -1), (0, 1), (1, 0))


@dataclass
class _Faces:
    """Face table of one cast: plane axis, plane offset from the camera (c = coord - o[axis]), in-plane axes i, j and
    rectangle bounds; floor (0) and ceiling (1) are unbounded."""

    axis: np.ndarray
    c: np.ndarray
    i: np.ndarray
    j: np.ndarray
    lo_i: np.ndarray
    hi_i: np.ndarray
    lo_j: np.ndarray
    hi_j: np.ndarray
    o: np.ndarray
    d: np.ndarray

    def hit(self, fids: np.ndarray, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Ray parameter t (z-depth) of pixel rays ``rows`` on faces ``fids``, and whether the hit lies in the face."""
        d = self.d
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            t = self.c[fids] / d[rows, self.axis[fids]]
            a, b = self.i[fids], self.j[fids]
            pa = self.o[a] + t * d[rows, a]
            pb = self.o[b] + t * d[rows, b]
            tol = np.float32(1e-4) + np.float32(1e-5) * np.abs(t)
            ok = ((t > 0) & np.isfinite(t) & (pa >= self.lo_i[fids] - tol) & (pa <= self.hi_i[fids] + tol)
                  & (pb >= self.lo_j[fids] - tol) & (pb <= self.hi_j[fids] + tol))
        return t, ok


def _exact_faces(d: np.ndarray, o: np.ndarray, lo: np.ndarray, hi: np.ndarray, face_of: np.ndarray,
                 pix_uv: np.ndarray, box_rect: np.ndarray) -> np.ndarray:
    """Face ids hit by rays ``d`` (m, 3) from ``o``: nearest box entry (slab test, only boxes whose image rectangle
    ``box_rect`` (n, 4: umin, vmin, umax, vmax) contains the pixel ``pix_uv`` (m, 2)), else floor (0) / ceiling (1)."""
    bg = np.where(d[:, 2] < 0, 0, 1)
    u, v = pix_uv[:, 0:1], pix_uv[:, 1:2]
    pi, bj = np.nonzero((u >= box_rect[:, 0]) & (u <= box_rect[:, 2]) & (v >= box_rect[:, 1]) & (v <= box_rect[:, 3]))
    if len(pi) == 0:
        return bg
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / d[pi]
        t1 = (lo[bj] - o) * inv
        t2 = (hi[bj] - o) * inv
        tmin = np.minimum(t1, t2)
        tmax = np.maximum(t1, t2)
    tmin[np.isnan(tmin)] = -np.inf
    tmax[np.isnan(tmax)] = np.inf
    enter = np.argmax(tmin, axis=1)
    tn = tmin[np.arange(len(pi)), enter]
    ok = (tn <= tmax.min(axis=1)) & (tn > 0)
    pi, bj, enter, tn = pi[ok], bj[ok], enter[ok], tn[ok]
    order = np.lexsort((tn, pi))
    first = order[np.unique(pi[order], return_index=True)[1]]
    out = bg.copy()
    face = face_of[bj[first], enter[first]]
    out[pi[first]] = np.where(face >= 0, face, bg[pi[first]])
    return out
