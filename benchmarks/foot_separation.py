"""The foot in the graph against the simulator truth on hand-held sequences: the figures behind
``FootFactorConfig``. Use train and validation sequences only.

    python benchmarks/foot_separation.py data/suite --split train --split validation

First table, the body-foot separation at the foot's stance epochs (``height_m``, ``offset_*_m``,
``anchor_sigma_*``, ``r_max_m``): per sequence, stances, the mean height of the body above the stance foot (world
z), the mean and std of the horizontal offset in the body's horizontal axes (``foot_anchor_centre``), the std of the
vertical one, and the largest and 99th-percentile 3-D distance from the anchor centre (height and mean offset of all
sequences).

Second table, the foot ZUPT-INS between stances (``heading_rate_sigma_rad_s``, ``displacement_sigma_fraction``),
run as the graph runs it (``foot_source.stance_records``, the foot IMU moved onto the camera clock by the true
offset), over strides longer than 0.3 m (truth): the heading of the ZUPT-INS frame (the angle from its
stance-to-stance displacement to the truth's) as a linear drift, deg/s, with the residual; then each displacement
rotated by its heading smoothed over 9 strides (moving median), and its error against the truth along and across
the track and vertically (RMS, cm). Then the two figures the graph's noise model is judged by, over every stance:
the RMS rate of the ZUPT-INS frame's true heading between consecutive stances (``yaw(R_truth R_filter^T)``, rad/s;
the random walk ``heading_rate_sigma_rad_s`` is consistent when they agree, and when consecutive rates are
uncorrelated), and the along-track errors whitened by
the displacement sigma of ``FootFactorConfig()`` (``foot_source.displacement_covariance``): the median |z|
(0.674 for a consistent Gaussian) and the RMS (1).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
from scipy.ndimage import median_filter

from hybrid_tio.core.manifest import tuning_sequences
from hybrid_tio.core.sequence import Sequence
from hybrid_tio.core.trajectory import interpolate_poses, read_tum
from hybrid_tio.factors.graph.foot_config import FootFactorConfig
from hybrid_tio.factors.graph.foot_source import displacement_covariance, stance_records
from hybrid_tio.factors.time_offset import shift_imu


def foot_clock_offset(seq: Sequence) -> float:
    """The foot IMU's true clock offset, s (its own, else the body IMU's: the two share a clock)."""
    truth = seq.truth or {}
    return float(truth.get("foot_imu", {}).get("time_offset_s", truth.get("time_offset_imu_s", 0.0)))


def separations(seq: Sequence) -> tuple[np.ndarray, np.ndarray]:
    """(n, 3) ``p_foot - p_body`` (world, m) at the midpoints of the true stances (camera clock), and the (n, 3, 3)
    body rotations there."""
    offset = foot_clock_offset(seq)
    stance = np.atleast_2d(np.loadtxt(seq.root / "truth" / "stance.csv", delimiter=",", comments="#"))
    mid_s = stance.mean(axis=1) / 1e9 - offset  # recorded foot-IMU clock -> camera clock
    foot = read_tum(seq.root / "truth" / "foot_groundtruth.tum")
    body = seq.groundtruth_or_raise()
    lo, hi = max(foot.stamps_s[0], body.stamps_s[0]), min(foot.stamps_s[-1], body.stamps_s[-1])
    mid_s = mid_s[(mid_s > lo) & (mid_s < hi)]
    T_body = interpolate_poses(body, mid_s)
    return interpolate_poses(foot, mid_s)[:, :3, 3] - T_body[:, :3, 3], T_body[:, :3, :3]


def body_horizontal(d: np.ndarray, R: np.ndarray) -> np.ndarray:
    """(n, 2) the horizontal part of each separation in the body's x, y axes (inverse of the factor's
    ``P_h R c``: the world-horizontal offset seen along the body's projected axes)."""
    axes = R[:, :, :2].copy()
    axes[:, 2, :] = 0.0
    return np.einsum("nik,ni->nk", axes, d * [1.0, 1.0, 0.0]) / np.maximum(np.sum(axes**2, axis=1), 1e-12)


MIN_STRIDE_M = 0.3
"""Strides shorter than this (truth, horizontal) are left out: their direction is noise."""
SMOOTH_STRIDES = 9
"""Strides in the moving median of the heading."""


def stride_errors(seq: Sequence) -> dict[str, float | np.ndarray]:
    """Heading drift (deg/s) and residual (deg), the RMS along/across/vertical stride errors (m), the true heading's
    per-stance rates (rad/s) and the whitened along-track errors (arrays, for pooling)."""
    res = stance_records(shift_imu(seq.foot_imu, foot_clock_offset(seq)), seq.sensors.foot_imu, str(seq.root))
    if res is None:
        raise ValueError(f"{seq.root}: the foot ZUPT-INS found no stance")
    gt = read_tum(seq.root / "truth" / "foot_groundtruth.tum")
    t_s = res["t_ns"] / 1e9
    inside = (t_s >= gt.stamps_s[0]) & (t_s <= gt.stamps_s[-1])
    t_s, p, var_p, R_f = t_s[inside], res["p"][inside], res["sigma"][inside, :3] ** 2, res["R"][inside]
    T_g = interpolate_poses(gt, t_s)
    M = np.einsum("nij,nkj->nik", T_g[:, :3, :3], R_f)  # world from the ZUPT-INS frame, at each stance
    rates = np.diff(np.unwrap(np.arctan2(M[:, 1, 0], M[:, 0, 0]))) / np.diff(t_s)
    q = T_g[:, :3, 3]
    d, g, growth = np.diff(p, axis=0), np.diff(q, axis=0), np.diff(var_p, axis=0)
    keep = np.linalg.norm(g[:, :2], axis=1) > MIN_STRIDE_M
    d, g, growth, t = d[keep], g[keep], growth[keep], t_s[1:][keep]
    psi = np.unwrap(np.arctan2(d[:, 0] * g[:, 1] - d[:, 1] * g[:, 0], np.einsum("ij,ij->i", d[:, :2], g[:, :2])))
    A = np.vstack([t, np.ones_like(t)]).T
    coef = np.linalg.lstsq(A, psi, rcond=None)[0]
    smooth = median_filter(psi, size=SMOOTH_STRIDES, mode="nearest")
    c, s = np.cos(smooth), np.sin(smooth)
    e_xy = np.stack([c * d[:, 0] - s * d[:, 1], s * d[:, 0] + c * d[:, 1]], axis=1) - g[:, :2]
    u = g[:, :2] / np.linalg.norm(g[:, :2], axis=1, keepdims=True)
    along, across = np.einsum("ij,ij->i", e_xy, u), u[:, 0] * e_xy[:, 1] - u[:, 1] * e_xy[:, 0]
    sigma_along = np.sqrt([displacement_covariance(dk, gk, 0.0, FootFactorConfig())[0, 0] for dk, gk in zip(d, growth)])
    return {"strides": len(t), "length_m": float(np.linalg.norm(g[:, :2], axis=1).mean()),
            "drift_deg_s": float(np.degrees(coef[0])), "residual_deg": float(np.degrees(np.std(psi - A @ coef))),
            "along_m": rms(along), "across_m": rms(across), "vertical_m": rms(d[:, 2] - g[:, 2]),
            "heading_rates": rates, "z_along": along / sigma_along}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("suite", type=Path)
    parser.add_argument("--split", action="append", default=None, help="manifest split(s); default train")
    args = parser.parse_args(argv)
    try:
        paths = tuning_sequences(args.suite, args.split)
    except ValueError as exc:
        print(f"foot_separation: {exc}", file=sys.stderr)
        return 2
    rows = []
    for path in paths:
        seq = Sequence.open(path)
        if seq.platform != "handheld" or not (path / "truth" / "stance.csv").is_file():
            continue
        rows.append((seq.name, *separations(seq)))
    d_all = np.concatenate([d for _, d, _ in rows])
    xy_all = np.concatenate([body_horizontal(d, R) for _, d, R in rows])
    h, c = -d_all[:, 2].mean(), xy_all.mean(axis=0)
    print(f"{'sequence':22s} {'n':>4s} {'height':>7s} {'body x':>7s} {'body y':>7s} {'std x':>6s} {'std y':>6s} "
          f"{'std z':>6s} {'max':>6s} {'p99':>6s}")
    for name, d, R in [*rows, ("all", d_all, None)]:
        xy = xy_all if R is None else body_horizontal(d, R)
        r = np.linalg.norm(np.c_[xy - c, d[:, 2] + h], axis=1)
        print(f"{name:22s} {len(d):4d} {-d[:, 2].mean():7.3f} {xy[:, 0].mean():7.3f} {xy[:, 1].mean():7.3f} "
              f"{xy[:, 0].std():6.3f} {xy[:, 1].std():6.3f} {d[:, 2].std():6.3f} {r.max():6.3f} "
              f"{np.percentile(r, 99):6.3f}")
    print_stride_errors([Sequence.open(p) for p in paths])
    return 0


def print_stride_errors(seqs: list[Sequence]) -> None:
    """The second table (module doc), with the pooled RMS errors and the largest drift."""
    print(f"\n{'sequence':22s} {'strides':>7s} {'len m':>6s} {'drift deg/s':>11s} {'resid deg':>9s} "
          f"{'along cm':>8s} {'across cm':>9s} {'vert cm':>7s} {'rate rad/s':>10s} {'z med':>6s} {'z RMS':>6s}")
    rows = []
    for seq in (s for s in seqs if s.platform == "handheld" and s.foot_imu is not None):
        r = stride_errors(seq)
        rows.append(r)
        print(f"{seq.name:22s} {r['strides']:7d} {r['length_m']:6.2f} {r['drift_deg_s']:+11.3f} "
              f"{r['residual_deg']:9.2f} {100 * r['along_m']:8.1f} {100 * r['across_m']:9.1f} "
              f"{100 * r['vertical_m']:7.1f} {rms(r['heading_rates']):10.4f} {np.median(abs(r['z_along'])):6.2f} "
              f"{rms(r['z_along']):6.2f}")
    if rows:
        pooled = {k: float(np.sqrt(np.mean([r[k] ** 2 for r in rows]))) for k in ("along_m", "across_m", "vertical_m")}
        rates, z = (np.concatenate([r[k] for r in rows]) for k in ("heading_rates", "z_along"))
        print(f"pooled RMS: along {100 * pooled['along_m']:.1f} cm, across {100 * pooled['across_m']:.1f} cm, "
              f"vertical {100 * pooled['vertical_m']:.1f} cm over {np.mean([r['length_m'] for r in rows]):.2f} m "
              f"strides; largest |drift| {max(abs(r['drift_deg_s']) for r in rows):.3f} deg/s")
        lag1 = np.mean([np.corrcoef(r["heading_rates"][:-1], r["heading_rates"][1:])[0, 1] for r in rows])
        print(f"true heading rate between stances: RMS {rms(rates):.4f} rad/s over {len(rates)}, lag-1 "
              f"autocorrelation {lag1:+.2f} (mean over sequences; a drift held over strides would be near 1) "
              f"(heading_rate_sigma_rad_s {FootFactorConfig().heading_rate_sigma_rad_s}); "
              f"whitened along-track errors: median |z| "
              f"{np.median(abs(z)):.2f} (Gaussian 0.674), RMS {rms(z):.2f}, |z| p90 {np.percentile(abs(z), 90):.2f}")


def rms(x: np.ndarray) -> float:
    """Root mean square."""
    return float(np.sqrt(np.mean(np.square(x))))


if __name__ == "__main__":
    sys.exit(main())
