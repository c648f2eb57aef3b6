"""Consistency of the hybrid estimator's fused state with oracle measurements (noise known exactly), or with
the network's (``--model``).

Simulates short hand-held and robot sequences with fixed seeds (cached under ``--work``), runs
``run --mode graph --oracle SIGMAS`` (or ``--model DIR``: the network's relative poses, recalibrated and
inflated as that model folder says) on each, and prints per sequence the rotation (3 dof), position
(3 dof) and pose (6 dof) ANEES of the keyframe marginals in ``covariance.csv`` against ground truth,
each divided by its dof (1 = consistent), with the per-axis RMS of z = e / sigma. Errors are
``Log(T_est^-1 T_gt)`` after correcting the estimate's world frame in yaw and position at its first
keyframe (the gauge an inertial estimator cannot observe; ``hybrid_tio.eval.calibration.state_errors``).

Keyframes of one run are correlated: the mean over keyframes estimates ANEES but has no chi-square
bound; the bound printed is for the final keyframes of the independent sequences.

By default the graph fuses every sensor the sequence has (wheel odometry on the robot, the foot IMU
hand-held); ``--set sensors=imu,thermal`` isolates the IMU + oracle estimator. ``--true-offset`` gives it
the true camera-IMU offset, separating the offset estimate's error from the fusion's consistency.
``--sequences`` runs on those folders instead (e.g. a suite's validation split, to choose a setting there: the
fixed seeds above then stay unseen); their true offset is ``truth.time_offset_imu_s``. The ATE (se3-aligned
RMSE, m) is printed beside the NEES, so that a setting is never chosen for consistency alone.

Usage::

    python benchmarks/graph_consistency.py [--oracle 0.005,0.02 | --model models/compact] [--duration 30]
        [--true-offset] [--set sensors=imu,thermal smoother.lag_s=10] [--sequences SEQ ...]
"""
from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

import numpy as np
import yaml

from hybrid_tio.app.runner import RunOptions, run
from hybrid_tio.core.covariance_file import read_covariance_csv
from hybrid_tio.core.sequence import Sequence
from hybrid_tio.core.trajectory import read_tum
from hybrid_tio.eval.calibration import anees_bounds, nees, state_errors
from hybrid_tio.eval.metrics import evaluate

SEQUENCES: tuple[tuple[str, str, int, float], ...] = (
    ("handheld", "corridor", 9101, 0.0), ("handheld", "office", 9102, 1.2), ("handheld", "lab", 9103, 1.7),
    ("robot", "corridor", 9201, 0.0), ("robot", "office", 9202, 1.4), ("robot", "lab", 9203, 1.9),
)
"""(platform, scenario, seed, IMU time offset s): seeds far from the suite's, so that nothing here is
tuned on its test split; offsets as the paper's misaligned sequences (1-2 s)."""
BLOCKS = {"rot": slice(0, 3), "pos": slice(3, 6), "pose": slice(0, 6)}
"""Tangent blocks of a Pose3 marginal, GTSAM order [rotation, translation]."""


def simulated(work: Path, platform: str, scenario: str, seed: int, offset_s: float, duration_s: float) -> Path:
    """The sequence folder (simulated once, then reused), default thermal frames (the graph estimates
    the time offset from them), no RGB."""
    folder = work / f"{platform}_{scenario}_s{seed}_off{offset_s:g}_{duration_s:g}s"
    if not (folder / "sequence.yaml").exists():
        from hybrid_tio.sim.config import CameraRigConfig, SimConfig  # the simulator is only needed once
        from hybrid_tio.sim.simulate import simulate_sequence

        cfg = SimConfig(scenario=scenario, platform=platform, duration_s=duration_s, seed=seed,
                        time_offset_imu_s=offset_s, cameras=CameraRigConfig(write_rgb=False))
        simulate_sequence(cfg, folder, progress=False)
    return folder


def consistency(seq_dir: Path, out: Path, opts: RunOptions) -> dict:
    """Run the graph (the oracle or the network of ``opts``) on one sequence; ANEES/dof per block, per-axis z
    RMS, the offset used."""
    rec = run("graph", seq_dir, out, opts)
    est = read_tum(out / "trajectory.tum")
    gt = Sequence.open(seq_dir).groundtruth_or_raise()
    stamps, P, _ = read_covariance_csv(out / "covariance.csv")
    e, idx = state_errors(est, gt, stamps, "yaw")
    P = P[idx]
    row: dict = {"keyframes": len(idx), "time_offset_s": rec["time_offset_s"],
                 "ate_m": float(evaluate(gt, est, align="se3")["ate_rmse_m"])}
    for name, sl in BLOCKS.items():
        eps = nees(e[:, sl], P[:, sl, sl])
        d = sl.stop - sl.start
        row[name] = float(eps.mean() / d)
        row[f"{name}_final"] = float(eps[-1])
    sig = np.sqrt(np.einsum("nii->ni", P))
    row["z_rms"] = np.sqrt(np.mean((e / sig) ** 2, axis=0)).round(2).tolist()
    row["err_rms"] = np.sqrt(np.mean(e**2, axis=0)).tolist()
    row["sigma_rms"] = np.sqrt(np.mean(sig**2, axis=0)).tolist()
    return row


def parse_set(items: list[str]) -> dict:
    """``key=value`` overrides of the graph config (values parsed as YAML)."""
    out = {}
    for item in items:
        key, _, value = item.partition("=")
        v = yaml.safe_load(value)
        try:
            out[key] = float(v) if isinstance(v, str) else v  # YAML 1.1 reads "1e-5" as a string
        except ValueError:
            out[key] = v
    return out


def _sequences(args: argparse.Namespace) -> list[tuple[Path, float]]:
    """(folder, true IMU offset s): the folders of ``--sequences``, else the simulated fixed-seed set."""
    if args.sequences:
        return [(p, float(Sequence.open(p).truth.get("time_offset_imu_s", 0.0))) for p in args.sequences]
    return [(simulated(args.work / "sequences", platform, scenario, seed, offset_s, args.duration), offset_s)
            for platform, scenario, seed, offset_s in SEQUENCES]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--oracle", default="0.005,0.02", help="oracle sigmas 'rot_rad,trans_m'")
    ap.add_argument("--model", type=Path, default=None, help="fuse this model folder's network instead of the oracle")
    ap.add_argument("--duration", type=float, default=30.0, help="length of each sequence, s")
    ap.add_argument("--work", type=Path, default=Path("runs/graph_consistency"), help="cache of sequences and runs")
    ap.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE", help="graph config overrides")
    ap.add_argument("--true-offset", action="store_true", help="use the true time offset, do not estimate it")
    ap.add_argument("--only", default=None, help="run only sequences whose name contains this")
    ap.add_argument("--json", type=Path, default=None, help="also write the table as JSON here")
    ap.add_argument("--sequences", type=Path, nargs="*", default=[],
                    help="run on these sequence folders instead of the simulated set")
    args = ap.parse_args()
    overrides = parse_set(args.set)
    rows = {}
    source = f"model {args.model}" if args.model else f"oracle {args.oracle}"
    print(f"{source}, overrides {overrides}, true offset {args.true_offset}, "
          f"load average {os.getloadavg()[0]:.1f}")
    print(f"{'sequence':36s} {'rot':>6s} {'pos':>6s} {'pose':>6s} {'ATE m':>7s} {'offset err ms':>13s}   "
          "z RMS [rx ry rz tx ty tz]")
    for k, (seq_dir, offset_s) in enumerate(_sequences(args)):
        if args.only and args.only not in seq_dir.name:
            continue
        params = {"time_offset.mode": "fixed", "time_offset.value_s": offset_s} if args.true_offset else {}
        opts = RunOptions(oracle=None if args.model else args.oracle, model=args.model, seed=k,
                          params={**params, **overrides})
        runs = args.work / ("runs_" + args.model.name if args.model else "runs")
        r = consistency(seq_dir, runs / seq_dir.name, opts)
        r["offset_error_ms"] = 1e3 * (r.pop("time_offset_s") - offset_s)
        rows[seq_dir.name] = r
        print(f"{seq_dir.name:36s} {r['rot']:6.2f} {r['pos']:6.2f} {r['pose']:6.2f} {r['ate_m']:7.3f} "
              f"{r['offset_error_ms']:13.1f}   {r['z_rms']}")
    if rows:
        lo, hi = anees_bounds(len(rows), 6)
        final = np.mean([r["pose_final"] for r in rows.values()]) / 6
        print(f"final-keyframe pose ANEES/6 over {len(rows)} independent sequences: {final:.2f} "
              f"(95 % bounds {lo / 6:.2f}-{hi / 6:.2f}); per-sequence means are over correlated keyframes (no bound)")
    if args.json:
        args.json.write_text(json.dumps(rows, indent=2) + "\n")


if __name__ == "__main__":
    main()
