"""Which inputs a DeepTIO model's per-pair output uses: validation per-pair RMSE with each input perturbed.

Cases, on the deterministic cuts of a split (``--limit`` of them, evenly spread; the IMU on the camera clock, as
``run --mode end2end`` reads it): the real inputs; the thermal frames shuffled in time
(``learned.perturb``, seed ``--seed``); the IMU dropped (every normalised window 0, as the training's IMU dropout);
both. Beside them the mean predictor (the labels' own spread). Translation (m) and rotation (deg), label space.

Read it as: the thermal-shuffled / real ratio says how much the output depends on the images when the IMU is there
(1 = not at all); the IMU-dropped rows say what the images alone give, against the mean predictor (what a model
that sees nothing can do) and against the shuffled frames (no motion in them).

    python benchmarks/pair_sensitivity.py --model models/compact --data data/suite --split val
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch

from hybrid_tio.core.manifest import read_manifest
from hybrid_tio.core.sequence import Sequence
from hybrid_tio.factors.baseline_config import ClockConfig
from hybrid_tio.factors.clock import on_camera_clock
from hybrid_tio.learned.bundle import load_bundle
from hybrid_tio.learned.dataset import PairDataset, frame_stride
from hybrid_tio.learned.perturb import perturbed
from hybrid_tio.learned.validation import calibration_metrics, label_rmse, pose_errors, spread


def pair_sensitivity(folder: Path, roots: list[Path], limit: int = 100, seed: int = 0) -> dict[str, dict[str, float]]:
    """``{case: {t_rmse_m, r_rmse_deg}}`` for the four cases and ``mean_predictor`` (module docstring)."""
    cfg, model, norm = load_bundle(folder)
    m = cfg.model
    seqs = [on_camera_clock(Sequence.open(p), ClockConfig()).seq for p in roots]
    out: dict[str, dict[str, float]] = {}
    for frames in ("real", "thermal_shuffled"):
        views = [perturbed(s, frames, frame_stride(s.sensors.thermal.rate_hz, cfg.data.target_fps), seed)
                 for s in seqs]
        ds = PairDataset(views, m.width, m.height, m.imu_samples, cfg.data)
        for drop in (False, True):
            met = calibration_metrics(*pose_errors(model, ds, norm, False, torch.device("cpu"), limit, drop_imu=drop))
            out[frames + ("+imu_dropped" if drop else "")] = {k: met[k] for k in ("t_rmse_m", "r_rmse_deg")}
    ds = PairDataset(seqs, m.width, m.height, m.imu_samples, cfg.data)
    y = np.concatenate([ds.cut_labels(c) for c in spread(ds.all_cuts(), limit)]).astype(np.float64)
    t, r = label_rmse(y - y.mean(0))
    out["mean_predictor"] = {"t_rmse_m": t, "r_rmse_deg": r}
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--model", type=Path, default=Path("models/compact"))
    ap.add_argument("--data", type=Path, required=True, help="suite folder with manifest.yaml")
    ap.add_argument("--split", default="val", choices=["train", "val", "test"])
    ap.add_argument("--limit", type=int, default=100, help="cuts, evenly spread (0 = all)")
    ap.add_argument("--seed", type=int, default=0, help="seed of the thermal shuffle")
    a = ap.parse_args()
    res = pair_sensitivity(a.model, read_manifest(a.data)[a.split], a.limit, a.seed)
    real = res["real"]
    print("| case | t RMSE (m) | r RMSE (deg) | t / real | r / real |\n|---|---:|---:|---:|---:|")
    for case, r in res.items():
        print(f"| {case} | {r['t_rmse_m']:.4f} | {r['r_rmse_deg']:.3f} | {r['t_rmse_m'] / real['t_rmse_m']:.3f} "
              f"| {r['r_rmse_deg'] / real['r_rmse_deg']:.3f} |")
    print(json.dumps({"model": str(a.model), "split": a.split, "limit": a.limit, "seed": a.seed, "cases": res}))


if __name__ == "__main__":
    main()
