"""Benchmark of the hybrid estimator (``run --mode graph``) on simulated sequences, oracle source.

Figures:
  * time per keyframe step (preintegration + factor construction + smoother update + marginals),
    median and 95th percentile, wall and process CPU, on a ``--duration`` s hand-held sequence
    (target <= 5 ms median);
  * the whole ``run --mode graph`` on it: wall and CPU time and real-time factors (target >= 4x);
    the 1-minute load average is recorded because wall times on a shared machine depend on it;
  * the time-offset estimate against ``truth.time_offset_imu_s`` and NUC detections against
    ``truth.nuc_freezes``;
  * fused-state NEES (rotation, position; 3 dof each) at the final keyframe of ``--runs`` independent
    short sequences, with the two-sided 95 % chi-square bounds on its mean, plus the mean over all
    keyframes (correlated samples: no bound).

Usage: ``python benchmarks/bench_graph.py [--duration 60] [--runs 10] [--out bench_graph.json]``
"""
from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

import numpy as np

from hybrid_tio.app.runner import RunOptions, run
from hybrid_tio.core import atomic
from hybrid_tio.core.sequence import Sequence
from hybrid_tio.core.trajectory import read_tum
from hybrid_tio.eval.calibration import anees_bounds, nees, state_errors
from hybrid_tio.factors.nuc import precision_recall
from hybrid_tio.sim.config import CameraRigConfig, SimConfig
from hybrid_tio.sim.simulate import simulate_sequence

ORACLE = "0.002,0.005"


def simulate(folder: Path, duration_s: float, seed: int, offset_s: float) -> Path:
    """A hand-held corridor sequence with 32x24 thermal frames (the graph does not look at pixels
    beyond NUC detection, so the frame size only changes the decode time)."""
    cfg = SimConfig(duration_s=duration_s, time_offset_imu_s=offset_s, seed=seed,
                    cameras=CameraRigConfig(width=32, height=24, write_rgb=False))
    return simulate_sequence(cfg, folder, progress=False)


def timing(work: Path, duration_s: float) -> dict:
    seq_dir = simulate(work / "long", duration_s, seed=3, offset_s=1.5)
    seq = Sequence.open(seq_dir)
    tic, cpu = time.perf_counter(), time.process_time()
    rec = run("graph", seq_dir, work / "long_out", RunOptions(oracle=ORACLE, seed=0))
    wall, cpu = time.perf_counter() - tic, time.process_time() - cpu
    freezes = [(e["t_s"], e["t_end_s"]) for e in rec["events"] if e["type"] == "nuc_freeze"]
    truth = [tuple(iv) for iv in seq.truth.get("nuc_freezes", [])]
    p, r = precision_recall(freezes, truth)
    return {"duration_s": seq.duration_s, "keyframes": rec["keyframes"], "step_ms_median": rec["update_ms_median"],
            "step_ms_p95": rec["update_ms_p95"],
            "step_cpu_ms_median": rec["update_cpu_ms_median"], "step_cpu_ms_p95": rec["update_cpu_ms_p95"],
            "run_wall_s": wall, "run_cpu_s": cpu, "real_time_factor": seq.duration_s / wall,
            "real_time_factor_cpu": seq.duration_s / cpu,
            "load_average_1min": os.getloadavg()[0], "time_offset_s": rec["time_offset_s"],
            "time_offset_error_ms": 1e3 * (rec["time_offset_s"] - seq.truth["time_offset_imu_s"]),
            "nuc_detected": freezes, "nuc_truth": truth, "nuc_precision": p, "nuc_recall": r}


def consistency(work: Path, runs: int, duration_s: float) -> dict:
    final = {"rot": [], "pos": []}
    everywhere = {"rot": [], "pos": []}
    for k in range(runs):
        seq_dir = simulate(work / f"nees{k}", duration_s, seed=100 + k, offset_s=0.0)
        out = work / f"nees{k}_out"
        run("graph", seq_dir, out, RunOptions(oracle=ORACLE, seed=k, params={"time_offset.mode": "fixed"}))
        est = read_tum(out / "trajectory.tum")
        cov = np.loadtxt(out / "covariance.csv", delimiter=",", skiprows=1)
        P = cov[:, 1:37].reshape(-1, 6, 6)
        e, idx = state_errors(est, Sequence.open(seq_dir).groundtruth, est.stamps_s, "yaw")
        for name, sl in (("rot", slice(0, 3)), ("pos", slice(3, 6))):
            eps = nees(e[:, sl], P[idx][:, sl, sl])
            final[name].append(float(eps[-1]))
            everywhere[name].append(float(eps.mean()))
    lo, hi = anees_bounds(runs, 3, 0.95)
    return {"runs": runs, "duration_s": duration_s, "oracle": ORACLE, "bounds_95": [lo, hi],
            "anees_final_rot": float(np.mean(final["rot"])), "anees_final_pos": float(np.mean(final["pos"])),
            "anees_all_keyframes_rot": float(np.mean(everywhere["rot"])),
            "anees_all_keyframes_pos": float(np.mean(everywhere["pos"]))}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=60.0, help="timing sequence length, s")
    ap.add_argument("--runs", type=int, default=10, help="independent sequences for the NEES figure")
    ap.add_argument("--nees-duration", type=float, default=15.0, help="length of each NEES sequence, s")
    ap.add_argument("--out", type=Path, default=None, help="write the figures as JSON here")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="bench_graph_") as tmp:
        work = Path(tmp)
        result = {"timing": timing(work, args.duration), "nees": consistency(work, args.runs, args.nees_duration)}
    text = json.dumps(result, indent=2)
    print(text)
    if args.out:
        atomic.write_text(args.out, text + "\n")


if __name__ == "__main__":
    main()
