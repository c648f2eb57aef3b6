"""NUC (flat-field) freezes detected from the thermal stream alone, and their effect on learned factors.

During a NUC the shutter closes and the camera repeats its last frame (0.4-2 s); afterwards new
offsets make the raw values step. A frame whose mean absolute change from its predecessor is far
below the stream's noise floor (the 10th percentile of its changes: even a still scene carries a few
counts of temporal noise) is frozen. A
run of frozen frames ``i..j`` gives the freeze interval ``(t[i-1], t[j+1])``: from the last live frame
to the first frame after the shutter opens, whose offset step is reported. A relative pose whose
window overlaps that open interval compares a stale or re-offset image and is dropped or down-weighted.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hybrid_tio.core.conventions import NS_PER_S
from hybrid_tio.core.errors import DataError
from hybrid_tio.core.relpose import RelativePose
from hybrid_tio.core.sequence import ImageStream
from hybrid_tio.factors.graph_config import NucConfig


@dataclass
class Freeze:
    """One detected freeze: open interval (ns) from the last live frame to the first new frame."""

    t_start_ns: int
    t_end_ns: int
    frames: int
    """Number of frozen (repeated) frames."""
    offset_step_counts: float
    """Median raw level of the first new frame minus that of the last live frame, counts."""


FRAME_CHUNK = 256
"""Frames whose sub-sampled pixels :func:`frame_changes` holds at once (80 KB each for 640x512 at stride 4)."""


def frame_changes(stream: ImageStream, stride: int) -> tuple[np.ndarray, np.ndarray]:
    """Per frame, on every ``stride``-th pixel: mean absolute change from the previous frame (counts,
    NaN for the first) and the median raw level (counts). Both (N,). Computed ``FRAME_CHUNK`` frames at a time;
    a frame whose shape differs from the one before is a ``DataError`` naming it."""
    n = len(stream)
    mad, level = np.full(n, np.nan), np.empty(n)
    prev: np.ndarray | None = None
    for a in range(0, n, FRAME_CHUNK):
        frames = []
        for i in range(a, min(n, a + FRAME_CHUNK)):
            cur = stream.load(i)[::stride, ::stride]
            before = frames[-1] if frames else prev
            if before is not None and cur.shape != before.shape:
                raise DataError(stream.folder / "data.csv", f"frame {i} has shape {cur.shape}, previous {before.shape}",
                                t_ns=int(stream.stamps_ns[i]))
            frames.append(cur)
        block = np.stack(frames).astype(np.float32)
        flat = block.reshape(len(block), -1)
        level[a:a + len(block)] = np.median(flat, axis=1)
        steps = np.abs(np.diff(block if prev is None else np.concatenate([prev[None], block]), axis=0))
        if len(steps):
            mad[max(a, 1):a + len(block)] = steps.reshape(len(steps), -1).mean(axis=1)
        prev = block[-1]
    return mad, level


def detect_freezes(stamps_ns: np.ndarray, mad: np.ndarray, cfg: NucConfig,
                   level: np.ndarray | None = None) -> list[Freeze]:
    """Freeze intervals from per-frame changes and levels (``frame_changes``); ``level`` gives the offset step."""
    live = np.isfinite(mad)
    if live.sum() < 2:
        return []
    moving = mad[live & (mad > cfg.abs_floor_counts)]
    noise = float(np.percentile(moving, 10)) if len(moving) else 0.0  # still scenes: the temporal noise
    thr = max(cfg.abs_floor_counts, cfg.freeze_ratio * noise)
    frozen = live & (mad < thr)
    f = np.concatenate([[False], frozen, [False]])
    d = np.diff(f.astype(np.int8))
    out = []
    for s, e in zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1)):  # frozen frames s..e-1
        t0 = int(stamps_ns[s - 1])
        t1 = int(stamps_ns[min(e, len(stamps_ns) - 1)])
        step = float(level[e] - level[s - 1]) if level is not None and e < len(stamps_ns) else float("nan")
        out.append(Freeze(t0, t1, int(e - s), step))
    return out


def widen(freezes: list[Freeze], margin_s: float) -> list[tuple[int, int]]:
    """Freeze intervals (ns) widened by ``margin_s`` on each side."""
    m = int(round(margin_s * NS_PER_S))
    return [(f.t_start_ns - m, f.t_end_ns + m) for f in freezes]


def apply_freezes(meas: list[RelativePose], intervals: list[tuple[int, int]],
                  cfg: NucConfig) -> tuple[list[RelativePose], list[RelativePose]]:
    """Split measurements into (kept, affected); affected ones are dropped (``drop``) or returned in
    ``kept`` with covariance x ``cfg.inflate`` (``inflate``). A window [t0, t1] is affected when it
    overlaps an open interval (a, b): t0 < b and t1 > a."""
    kept, hit = [], []
    for m in meas:
        if any(m.t0_ns < b and m.t1_ns > a for a, b in intervals):
            hit.append(m)
            if cfg.action == "inflate":
                kept.append(RelativePose(m.t0_ns, m.t1_ns, m.T, m.cov * cfg.inflate))
        else:
            kept.append(m)
    return kept, hit


def precision_recall(detected: list[tuple[float, float]], truth: list[tuple[float, float]]) -> tuple[float, float]:
    """Interval precision (detections overlapping a true freeze) and recall (true freezes overlapped
    by a detection); times in s. NaN where undefined."""
    def overlaps(a, b):
        return a[0] < b[1] and b[0] < a[1]

    p = np.mean([any(overlaps(d, t) for t in truth) for d in detected]) if detected else float("nan")
    r = np.mean([any(overlaps(t, d) for d in detected) for t in truth]) if truth else float("nan")
    return float(p), float(r)
