"""Body-foot separation at the foot's stance epochs on hand-held sequences (simulator truth): the figures behind
``FootFactorConfig`` (``height_m``, ``offset_body_xy_m``, ``anchor_sigma_*``, ``r_max_m``).

    python benchmarks/foot_separation.py data/suite --split train --split validation

Per sequence: stances, the mean height of the body above the stance foot (world z), the mean and std of the
horizontal offset in the body's horizontal axes (``foot_anchor_centre``), the std of the vertical one, and the
largest and 99th-percentile 3-D distance from the anchor centre (height and mean offset of all sequences).
Use train and validation sequences only.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from hybrid_tio.core.manifest import tuning_sequences
from hybrid_tio.core.sequence import Sequence
from hybrid_tio.core.trajectory import interpolate_poses, read_tum


def separations(seq: Sequence) -> tuple[np.ndarray, np.ndarray]:
    """(n, 3) ``p_foot - p_body`` (world, m) at the midpoints of the true stances (camera clock), and the (n, 3, 3)
    body rotations there."""
    truth = seq.truth or {}
    offset = float(truth.get("foot_imu", {}).get("time_offset_s", truth.get("time_offset_imu_s", 0.0)))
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
    return 0


if __name__ == "__main__":
    sys.exit(main())
