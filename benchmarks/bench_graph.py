"""Benchmark of the hybrid estimator (``run --mode graph``) on simulated sequences.

Figures:
  * on one ``--duration`` s hand-held sequence with the shipped model's frame size (128x96), the same
    figures for two relative-pose sources: ``oracle`` (ground-truth relative poses plus noise: an upper
    bound that needs no network) and ``network`` (the shipped ``models/compact``, as a user runs it):
    time per keyframe step (preintegration + factor construction + smoother update + marginals),
    median and 95th percentile, wall and process CPU (target <= 5 ms median); the whole run's wall
    and CPU time and real-time factors (target >= 4x; the network's inference is included), each the median of
    ``--timing-runs`` runs (graph mode runs the foot ZUPT-INS in a child process and the NUC detector in a thread
    beside the network, so the CPU time, which includes the child's, can exceed the wall time); the modules a run
    needs are imported before the runs, and that start-up time is given apart (``startup_import_s``); the
    time-offset estimate against ``truth.time_offset_imu_s`` (and which evidence gave it: the images'
    shifts, or the relative poses); NUC detections against ``truth.nuc_freezes``. The 1-minute load
    average is recorded because wall times on a shared machine depend on it;
  * fused-state NEES (rotation, position; 3 dof each) at the final keyframe of ``--runs`` independent
    short sequences (oracle source: its noise is known, so the covariance can be checked), with the
    two-sided 95 % chi-square bounds on its mean, plus the mean over all keyframes (correlated
    samples: no bound).

The graph reads pixels: NUC detection, the time offset from image shifts, and the network's input,
so frame size changes the figures.

Usage: ``python benchmarks/bench_graph.py [--duration 60] [--timing-runs 3] [--runs 10] [--sensors imu,thermal,foot]
[--set KEY=VALUE ...] [--out FILE]``
"""
from __future__ import annotations

import argparse
import importlib
import json
import os
import tempfile
import time
from pathlib import Path

import numpy as np

from hybrid_tio.app.runner import RunOptions, run
from hybrid_tio.core import atomic
from hybrid_tio.core.config_tree import parse_key_values
from hybrid_tio.core.sequence import Sequence
from hybrid_tio.core.trajectory import read_tum
from hybrid_tio.eval.calibration import anees_bounds, nees, state_errors
from hybrid_tio.factors.nuc import precision_recall
from hybrid_tio.sim.config import CameraRigConfig, SimConfig
from hybrid_tio.sim.simulate import simulate_sequence

ORACLE = "0.002,0.005"
"""Oracle relative-pose noise: rotation sigma (rad), translation sigma (m)."""
MODEL_FRAME = (128, 96)
"""Width and height (px) of the shipped model's input: the timing sequence is simulated at this size."""


def simulate(folder: Path, duration_s: float, seed: int, offset_s: float, frame: tuple[int, int] = (32, 24),
             rgb: bool = False) -> Path:
    """A hand-held corridor sequence with thermal (and with ``rgb``, RGB) frames of ``frame`` (width, height) px."""
    cfg = SimConfig(duration_s=duration_s, time_offset_imu_s=offset_s, seed=seed,
                    cameras=CameraRigConfig(width=frame[0], height=frame[1], write_rgb=rgb))
    return simulate_sequence(cfg, folder, progress=False)


def cpu_seconds() -> float:
    """CPU time of this process and of its finished child processes (graph mode runs a long foot IMU's ZUPT-INS in
    one), s."""
    t = os.times()
    return time.process_time() + t.children_user + t.children_system


def timed_run(seq: Sequence, out: Path, opts: RunOptions) -> dict:
    """One graph run on ``seq``: step and whole-run timings (CPU: with the run's child processes), time offset and NUC
    figures."""
    tic, cpu = time.perf_counter(), cpu_seconds()
    rec = run("graph", seq.root, out, opts)
    wall, cpu = time.perf_counter() - tic, cpu_seconds() - cpu
    freezes = [(e["t_s"], e["t_end_s"]) for e in rec["events"] if e["type"] == "nuc_freeze"]
    truth = [tuple(iv) for iv in seq.truth.get("nuc_freezes", [])]
    offset_event = next(e for e in rec["events"] if e["type"] == "time_offset")
    p, r = precision_recall(freezes, truth)
    return {"source": rec["model"], "status": rec["status"], "keyframes": rec["keyframes"],
            "measurements_used": rec.get("measurements_used"),
            "step_ms_median": rec["update_ms_median"], "step_ms_p95": rec["update_ms_p95"],
            "step_cpu_ms_median": rec["update_cpu_ms_median"], "step_cpu_ms_p95": rec["update_cpu_ms_p95"],
            "run_wall_s": wall, "run_cpu_s": cpu, "real_time_factor": seq.duration_s / wall,
            "real_time_factor_cpu": seq.duration_s / cpu, "load_average_1min": os.getloadavg()[0],
            "time_offset_s": rec["time_offset_s"],
            "time_offset_from": offset_event.get("source", offset_event.get("mode")),
            "time_offset_error_ms": 1e3 * (rec["time_offset_s"] - seq.truth["time_offset_imu_s"]),
            "nuc_detected": freezes, "nuc_truth": truth, "nuc_precision": p, "nuc_recall": r}


RUN_MODULES = ("torch", "hybrid_tio.learned.inference", "hybrid_tio.factors.graph_mode")
"""Imported before the timed runs (a process's start-up, ``startup_import_s``), so that no run's wall time holds
it: an online estimator imports once and then processes its stream."""
MEDIAN_KEYS = ("step_ms_median", "step_ms_p95", "step_cpu_ms_median", "step_cpu_ms_p95", "run_wall_s", "run_cpu_s",
               "real_time_factor", "real_time_factor_cpu", "load_average_1min")
"""Figures of a timed run that ``repeated_runs`` gives as medians over the repeats."""


def repeated_runs(seq: Sequence, out: Path, opts: RunOptions, repeats: int) -> dict:
    """``timed_run`` ``repeats`` times, one after the other: the first run's record with
    ``MEDIAN_KEYS`` replaced by their medians, and every run's wall time (a shared machine's wall times vary)."""
    runs = [timed_run(seq, out / f"run{i}", opts) for i in range(repeats)]
    rec = dict(runs[0])
    rec.update({k: float(np.median([r[k] for r in runs])) for k in MEDIAN_KEYS})
    rec["repeats"], rec["run_wall_s_each"] = repeats, [r["run_wall_s"] for r in runs]
    return rec


def timing(work: Path, duration_s: float, sensors: str | None = None, repeats: int = 1,
           overrides: dict[str, str] | None = None) -> dict:
    """The timing sequence run with the oracle source and with the shipped network, fusing ``sensors``
    (``run --sensors``; None: every sensor the sequence has; with ``rgb`` the sequence has RGB frames too), each
    ``repeats`` times (medians), with the graph config ``overrides`` (``run --set``)."""
    overrides = overrides or {}
    rgb = sensors is not None and "rgb" in sensors.split(",")
    seq = Sequence.open(simulate(work / "long", duration_s, seed=3, offset_s=1.5, frame=MODEL_FRAME, rgb=rgb))
    params = {**overrides, **({} if sensors is None else {"sensors": sensors})}
    tic = time.perf_counter()
    for module in RUN_MODULES:
        importlib.import_module(module)
    return {"duration_s": seq.duration_s, "frame_px": list(MODEL_FRAME), "sensors": sensors,
            "overrides": overrides, "startup_import_s": time.perf_counter() - tic,
            "oracle": repeated_runs(seq, work / "long_oracle", RunOptions(oracle=ORACLE, seed=0, params=params),
                                    repeats),
            "network": repeated_runs(seq, work / "long_network", RunOptions(params=params), repeats)}


def consistency(work: Path, runs: int, duration_s: float, overrides: dict[str, str] | None = None) -> dict:
    params = {**(overrides or {}), "time_offset.mode": "fixed"}
    final = {"rot": [], "pos": []}
    everywhere = {"rot": [], "pos": []}
    for k in range(runs):
        seq_dir = simulate(work / f"nees{k}", duration_s, seed=100 + k, offset_s=0.0)
        out = work / f"nees{k}_out"
        run("graph", seq_dir, out, RunOptions(oracle=ORACLE, seed=k, params=params))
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
    ap.add_argument("--timing-runs", type=int, default=3,
                    help="runs of each source on the timing sequence (medians are reported)")
    ap.add_argument("--sensors", default=None,
                    help="timing runs fuse these (run --sensors; with rgb the timing walk has RGB frames); default: "
                         "every sensor the sequence has")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="graph config override for every run (as run --set; repeatable)")
    args = ap.parse_args()
    try:
        overrides = parse_key_values(args.set)
    except ValueError as exc:
        ap.error(f"--set {exc}")
    with tempfile.TemporaryDirectory(prefix="bench_graph_") as tmp:
        work = Path(tmp)
        result = {"timing": timing(work, args.duration, args.sensors, args.timing_runs, overrides),
                  "nees": consistency(work, args.runs, args.nees_duration, overrides)}
    text = json.dumps(result, indent=2)
    print(text)
    if args.out:
        atomic.write_text(args.out, text + "\n")


if __name__ == "__main__":
    main()
