"""Figures for reports and studies (matplotlib's object API on the Agg canvas, no pyplot state).
Each ``*_figure`` builds and returns a ``Figure``; ``save_png`` writes it atomically."""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from scipy import stats

from hybrid_tio.core import atomic


def figure(w: float, h: float) -> Figure:
    fig = Figure(figsize=(w, h), layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def save_png(fig: Figure, path: str | Path, dpi: int = 110) -> Path:
    """Write ``fig`` as PNG to ``path`` atomically; returns the path."""
    path = Path(path)
    with atomic.atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=dpi)
    return path


def trajectory_figure(estimates: Mapping[str, np.ndarray], gt_xyz: np.ndarray | None = None,
                      floor_plan: np.ndarray | None = None, title: str = "") -> Figure:
    """Top view (world x-y, m) of ground truth and estimates. ``estimates``: label -> (N,3) positions
    (already aligned to the ground truth); ``floor_plan``: (S,2,2) wall segments in world x-y, m,
    drawn behind and clipped to a square around the trajectories (margin 20 %, at least 2 m)."""
    fig = figure(5.0, 4.5)
    ax = fig.add_subplot()
    if floor_plan is not None and len(floor_plan):
        for seg in np.asarray(floor_plan):
            ax.plot(seg[:, 0], seg[:, 1], color="0.65", lw=1.0, solid_capstyle="butt")
    if gt_xyz is not None:
        ax.plot(gt_xyz[:, 0], gt_xyz[:, 1], "k--", lw=1.5, label="ground truth", zorder=3)
        ax.plot(gt_xyz[0, 0], gt_xyz[0, 1], "ko", ms=5)
    for label, xyz in estimates.items():
        ax.plot(xyz[:, 0], xyz[:, 1], lw=1.2, label=label)
    paths = [np.asarray(x)[:, :2] for x in estimates.values() if len(x)]
    if gt_xyz is not None:
        paths.append(gt_xyz[:, :2])
    if floor_plan is not None and len(floor_plan) and paths:
        pts = np.concatenate(paths)
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        half = 0.5 * (hi - lo).max() + max(0.2 * (hi - lo).max(), 2.0)
        c = 0.5 * (lo + hi)
        ax.set_xlim(c[0] - half, c[0] + half)
        ax.set_ylim(c[1] - half, c[1] + half)
        ax.set_aspect("equal", adjustable="box")
    else:
        ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.grid(True, alpha=0.3)
    ax.set_title(title)
    ax.legend(fontsize=7, loc="best")
    return fig


def reliability_figure(curves: Mapping[str, tuple[np.ndarray, np.ndarray]], title: str = "Reliability") -> Figure:
    """Reliability diagram: empirical fraction with NEES <= chi2_d(p) against nominal p, per label;
    the diagonal is perfect calibration, below it overconfident."""
    fig = figure(4.5, 4.5)
    ax = fig.add_subplot()
    ax.plot([0, 1], [0, 1], "k:", lw=1, label="calibrated")
    for label, (p, emp) in curves.items():
        ax.plot(p, emp, marker=".", label=label)
    ax.set_xlabel("nominal probability p")
    ax.set_ylabel("empirical fraction inside the p region")
    ax.set_xlim(0, 1)
    ax.set_ylim(0, 1)
    ax.set_aspect("equal")
    ax.grid(True, alpha=0.3)
    ax.set_title(title)
    ax.legend(fontsize=8, loc="upper left")
    return fig


def z_histogram_figure(z: np.ndarray, axis_names: Sequence[str], title: str = "Per-axis z = e / sigma") -> Figure:
    """One histogram per axis of standardised errors (N,d) with the N(0,1) density overlaid."""
    z = np.asarray(z)
    d = z.shape[1]
    cols = min(d, 3)
    rows = int(np.ceil(d / cols))
    fig = figure(3.0 * cols, 2.4 * rows)
    xs = np.linspace(-4, 4, 200)
    for i in range(d):
        ax = fig.add_subplot(rows, cols, i + 1)
        ax.hist(np.clip(z[:, i], -6, 6), bins=30, range=(-6, 6), density=True, color="C0", alpha=0.7)
        ax.plot(xs, stats.norm.pdf(xs), "k-", lw=1)
        ax.set_title(f"{axis_names[i]}: std {np.std(z[:, i]):.2f}", fontsize=9)
        ax.set_xlabel("z")
    fig.suptitle(title)
    return fig


def nees_time_figure(t_s: np.ndarray, eps: np.ndarray, d: int, title: str = "NEES over time") -> Figure:
    """NEES per sample against time (s), log scale (values below 0.01 drawn at 0.01, e.g. the gauge-
    aligned first keyframe), with the 95 % single-sample chi2_d bounds."""
    fig = figure(6.0, 3.0)
    ax = fig.add_subplot()
    ax.semilogy(t_s, np.maximum(eps, 1e-2), ".", ms=3, label="NEES")
    lo, hi = stats.chi2.ppf([0.025, 0.975], d)
    ax.axhline(d, color="k", lw=1, label=f"d = {d}")
    ax.axhline(lo, color="k", ls=":", lw=1, label="95 % band")
    ax.axhline(hi, color="k", ls=":", lw=1)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("NEES")
    ax.grid(True, alpha=0.3)
    ax.set_title(title)
    ax.legend(fontsize=8)
    return fig
