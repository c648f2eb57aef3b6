"""Benchmark of the classical baselines: ATE/RPE of ``imu``, ``zupt``, ``wheel`` and ``vio`` (rgb,
thermal), the ZUPT-INS error as % of distance, and per-detector stance precision/recall.

Usage::

    python benchmarks/bench_baselines.py --out /tmp/bench [--suite data/suite] [--duration 30]

With ``--suite`` every sequence of one split of the suite's ``manifest.yaml`` is run (``--split``, default
``test``); otherwise a small plan of
short sequences (hand-held corridor benign/smoke/dark, hand-held office, robot benign/smoke) is
simulated with ``hybrid_tio.sim.simulate``. Each applicable mode runs through the runner.

Scores: SE(3)-aligned ATE (RMSE, m) and RPE over 1 s (``hybrid_tio.eval.metrics``). ZUPT tracks are
the *foot's*: they are scored against the body's ground truth horizontally (``ate_xy_m``,
``final_xy_err_pct``; the foot is 0.1-0.3 m from the body, a floor for these numbers) and against
the simulator's foot truth (``truth/foot_groundtruth.tum``: the INS error alone). Detector
precision/recall use ``truth/stance.csv``. Results go to ``OUT/results.json`` (atomically).
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from hybrid_tio.app.runner import RunOptions, run
from hybrid_tio.core import atomic
from hybrid_tio.core.manifest import read_manifest
from hybrid_tio.core.sequence import Sequence
from hybrid_tio.core.trajectory import Trajectory, read_tum
from hybrid_tio.eval.metrics import MetricsError, evaluate_result
from hybrid_tio.factors import zv_detectors as zv
from hybrid_tio.factors.baseline_config import ZuptConfig

PLAN = [("corridor", "handheld", "benign", 1), ("corridor", "handheld", "smoke", 2),
        ("corridor", "handheld", "dark", 3),
        ("office", "handheld", "benign", 4), ("office", "robot", "benign", 5), ("corridor", "robot", "smoke", 6)]
"""(scenario, platform, condition, seed) of the simulated sequences used when there is no suite."""


def modes_for(seq: Sequence) -> list[tuple[str, RunOptions]]:
    """The baselines applicable to a sequence (tag, options)."""
    out = [("imu", RunOptions())]
    if seq.foot_imu is not None:
        out.append(("zupt", RunOptions()))
    if seq.wheel is not None:
        out.append(("wheel", RunOptions()))
    if seq.rgb is not None:
        out.append(("vio", RunOptions(camera="rgb")))
    out.append(("vio", RunOptions(camera="thermal")))
    return out


def score(gt: Trajectory, est: Trajectory) -> dict:
    """SE(3)-aligned ATE/RPE plus horizontal RMSE and the final horizontal error as % of distance."""
    try:
        r = evaluate_result(gt, est, max_dt=0.03)
    except MetricsError as exc:
        return {"error": str(exc)}
    out = r.summary()
    e_xy = np.linalg.norm(r.gt_poses[:, :2, 3] - r.est_poses[:, :2, 3], axis=1)
    dist = float(np.linalg.norm(np.diff(r.gt_poses[:, :2, 3], axis=0), axis=1).sum())
    out["ate_xy_m"] = float(np.sqrt(np.mean(e_xy**2)))
    out["final_xy_err_pct"] = 100.0 * float(e_xy[-1]) / max(dist, 1e-9)
    return out


def stance_mask(seq: Sequence) -> np.ndarray | None:
    """True stance per foot-IMU sample from ``truth/stance.csv`` (None when absent)."""
    path = seq.root / "truth" / "stance.csv"
    if seq.foot_imu is None or not path.is_file():
        return None
    intervals = np.loadtxt(path, delimiter=",", comments="#", dtype=np.int64, ndmin=2)
    return zv.mask_from_intervals(seq.foot_imu.stamps_ns, intervals)


def detector_table(seq: Sequence, truth: np.ndarray) -> dict:
    """Precision/recall of every detector (default settings) against the stance truth."""
    cfg = ZuptConfig().detector
    sensor = seq.sensors.foot_imu or seq.sensors.imu
    sa, sg = zv.resolve_sigmas(cfg, sensor.accel_noise_density, sensor.gyro_noise_density, sensor.rate_hz)
    table = {}
    for name in zv.DETECTORS:
        _, m = zv.detect(seq.foot_imu.accel, seq.foot_imu.gyro, sensor.rate_hz, sa, sg, cfg, name)
        p, r = zv.precision_recall(m, truth)
        table[name] = {"precision": p, "recall": r}
    return table


def simulated(work: Path, duration_s: float) -> list[Path]:
    """Simulate ``PLAN`` into ``work`` (reusing finished folders)."""
    from hybrid_tio.sim.config import SimConfig
    from hybrid_tio.sim.simulate import simulate_sequence

    out = []
    for scenario, platform, condition, seed in PLAN:
        cfg = SimConfig(scenario=scenario, platform=platform, condition=condition, duration_s=duration_s, seed=seed)
        folder = work / cfg.sequence_name()
        if not (folder / "sequence.yaml").is_file():
            simulate_sequence(cfg, folder, progress=False)
        out.append(folder)
    return out


def bench_sequence(path: Path, runs_dir: Path) -> list[dict]:
    """Run every applicable baseline on one sequence and score it."""
    seq = Sequence.open(path)
    rows = []
    for mode, opts in modes_for(seq):
        tag = mode if mode != "vio" else f"vio_{opts.camera}"
        out = runs_dir / seq.name / tag
        t0 = time.perf_counter()
        try:
            rec = run(mode, path, out, opts)
        except Exception as exc:
            rows.append({"sequence": seq.name, "mode": tag, "status": "failed", "error": str(exc)})
            continue
        est = read_tum(out / "trajectory.tum")
        row = {"sequence": seq.name, "mode": tag, "tags": seq.tags, "status": rec["status"],
               "wall_s": time.perf_counter() - t0,
               "lost_s": rec.get("lost_s", 0.0), **score(seq.groundtruth_or_raise(), est)}
        foot_gt = seq.root / "truth" / "foot_groundtruth.tum"
        if mode == "zupt" and foot_gt.is_file():
            row["vs_foot_truth"] = score(read_tum(foot_gt), est)
            truth = stance_mask(seq)
            if truth is not None:
                row["detectors"] = detector_table(seq, truth)
        rows.append(row)
        print(json.dumps(row, default=float), flush=True)
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, required=True, help="output folder (results.json, runs/, sequences/)")
    ap.add_argument("--suite", type=Path, default=None,
                    help="suite folder with a manifest.yaml (default: simulate PLAN)")
    ap.add_argument("--split", choices=("train", "val", "test"), default="test",
                    help="manifest split to run with --suite")
    ap.add_argument("--duration", type=float, default=30.0, help="length of each simulated sequence, s")
    a = ap.parse_args()
    paths = read_manifest(a.suite)[a.split] if a.suite is not None else simulated(a.out / "sequences", a.duration)
    results = [row for p in paths for row in bench_sequence(p, a.out / "runs")]
    atomic.write_text(a.out / "results.json", json.dumps(results, indent=2, default=float))


if __name__ == "__main__":
    main()
