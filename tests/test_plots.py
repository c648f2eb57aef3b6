"""Plots are written as real PNGs and the figures hold the expected axes and artists."""
import numpy as np

from hybrid_tio.eval import plots

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _check_png(path, min_bytes=5000):
    data = path.read_bytes()
    assert data[:8] == PNG_MAGIC and len(data) > min_bytes


def test_trajectory_figure_with_floor_plan(tmp_path):
    t = np.linspace(0, 2 * np.pi, 50)
    gt = np.stack([np.cos(t), np.sin(t), 0 * t], axis=1)
    walls = np.array([[[-2, -2], [2, -2]], [[2, -2], [2, 2]], [[-50, 40], [50, 40]]], dtype=float)
    fig = plots.trajectory_figure({"DeepTIO": gt * 1.1, "VIO": gt * 0.9}, gt, walls, title="seq")
    (ax,) = fig.axes
    assert ax.get_xlabel() == "x (m)" and ax.get_ylabel() == "y (m)" and ax.get_title() == "seq"
    assert len(ax.lines) == 3 + 2 + 2  # walls, gt + start marker, two estimates
    assert ax.get_ylim()[1] < 10 and ax.get_xlim()[0] > -10  # zoomed on the trajectories, not the far wall
    assert [t.get_text() for t in ax.get_legend().get_texts()] == ["ground truth", "DeepTIO", "VIO"]
    _check_png(plots.save_png(fig, tmp_path / "a" / "traj.png"))
    # Without ground truth or floor plan it still draws.
    fig2 = plots.trajectory_figure({"x": gt})
    assert len(fig2.axes[0].lines) == 1


def test_reliability_hist_and_nees_figures(tmp_path):
    p = np.linspace(0, 1, 21)
    fig = plots.reliability_figure({"raw": (p, p**2), "recalibrated": (p, p)})
    (ax,) = fig.axes
    assert ax.get_xlim() == (0.0, 1.0) and len(ax.lines) == 3
    _check_png(plots.save_png(fig, tmp_path / "rel.png"))

    z = np.random.default_rng(0).normal(size=(500, 6))
    fig = plots.z_histogram_figure(z, ["rx", "ry", "rz", "tx", "ty", "tz"])
    assert len(fig.axes) == 6 and fig.axes[5].get_title().startswith("tz: std")
    assert all(len(a.patches) == 30 for a in fig.axes)
    _check_png(plots.save_png(fig, tmp_path / "z.png"))

    fig = plots.nees_time_figure(np.arange(100) * 0.1, np.abs(z[:100, 0]) * 6, 6)
    assert fig.axes[0].get_yscale() == "log" and fig.axes[0].get_xlabel() == "time (s)"
    _check_png(plots.save_png(fig, tmp_path / "nees.png"))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["nees.png", "rel.png", "z.png"]  # no temp files left
