"""Consistency of the wheel preintegration noise model on robot sequences: per keyframe interval, the error of the
preintegrated base motion ``(yaw, x, y)`` against the ground truth and its NEES under ``WheelFactorConfig``.

    python benchmarks/wheel_noise.py data/suite --split train --split validation [--set wheel.slip_speed_fraction=0.1]

Prints per sequence: intervals, mean NEES / 3 (1 = consistent), the share above the 3-dof 95 % chi-square bound
(0.05 = consistent), and the RMS yaw and translation errors. Use train and validation sequences only.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from hybrid_tio.core.config_tree import parse_key_values
from hybrid_tio.core.conventions import NS_PER_S, euler_from_R, inv_T, relative_pose
from hybrid_tio.core.manifest import tuning_sequences
from hybrid_tio.core.sequence import Sequence
from hybrid_tio.core.trajectory import interpolate_poses
from hybrid_tio.factors.graph.wheel_source import wheel_noise
from hybrid_tio.factors.graph_config import graph_config_from_params
from hybrid_tio.factors.wheel_preintegration import preintegrate

CHI2_3DOF_95 = 7.815


def interval_errors(seq: Sequence, period_s: float, params: dict[str, str]) -> tuple[np.ndarray, np.ndarray]:
    """Per interval of ``period_s``: the error ``(yaw, x, y)`` (rad, m; start base frame) and its NEES."""
    cfg = graph_config_from_params(params).wheel
    sensor, wheel, gt = seq.sensors.wheel, seq.wheel, seq.groundtruth_or_raise()
    noise = wheel_noise(sensor, cfg)
    lo = max(int(wheel.stamps_ns[0]), int(gt.stamps_s[0] * NS_PER_S))
    hi = min(int(wheel.stamps_ns[-1]), int(gt.stamps_s[-1] * NS_PER_S))
    knots = np.arange(lo, hi, int(period_s * NS_PER_S), dtype=np.int64)
    T_base = interpolate_poses(gt, knots / NS_PER_S) @ sensor.T_body_sensor
    errs, nees = [], []
    for i in range(len(knots) - 1):
        d = preintegrate(wheel.stamps_ns, wheel.v, wheel.omega, int(knots[i]), int(knots[i + 1]), noise)
        T_true = relative_pose(T_base[i], T_base[i + 1])
        T_err = inv_T(T_true) @ d.pose()
        e = np.array([euler_from_R(T_err[:3, :3])[2], *(d.p - T_true[:2, 3])])
        errs.append(e)
        nees.append(float(e @ np.linalg.solve(d.cov, e)))
    return np.array(errs), np.array(nees)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("suite", type=Path)
    parser.add_argument("--split", action="append", default=None, help="manifest split(s); default train")
    parser.add_argument("--period", type=float, default=1.0 / 15.0, help="interval length, s (keyframe period)")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    args = parser.parse_args(argv)
    try:
        params = parse_key_values(args.overrides)
    except ValueError as exc:
        parser.error(f"--set {exc}")
    try:
        paths = tuning_sequences(args.suite, args.split)
    except ValueError as exc:
        print(f"wheel_noise: {exc}", file=sys.stderr)
        return 2
    seqs = [Sequence.open(p) for p in paths]
    print(f"{'sequence':24s} {'n':>5s} {'NEES/3':>7s} {'>95%':>6s} {'yaw rms':>9s} {'xy rms':>8s}")
    all_nees = []
    for seq in (s for s in seqs if s.platform == "robot" and s.wheel is not None):
        errs, nees = interval_errors(seq, args.period, params)
        all_nees.append(nees)
        print(f"{seq.name:24s} {len(nees):5d} {nees.mean() / 3:7.2f} {np.mean(nees > CHI2_3DOF_95):6.3f} "
              f"{np.sqrt(np.mean(errs[:, 0]**2)):9.2e} {np.sqrt(np.mean(np.sum(errs[:, 1:]**2, 1))):8.2e}")
    if all_nees:
        nees = np.concatenate(all_nees)
        print(f"{'all':24s} {len(nees):5d} {nees.mean() / 3:7.2f} {np.mean(nees > CHI2_3DOF_95):6.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
