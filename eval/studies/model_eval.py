"""Accuracy and calibration of a model folder on a suite split (the figures of the model card).

For every sequence of the split: ``run --mode end2end`` through the runner (outputs kept under
``out/<sequence>``), ATE and RPE over 1 s against ground truth (``hybrid_tio.eval.metrics``, SE(3)
alignment), and the calibration of the per-pair measurement covariances against ground-truth relative
poses (``hybrid_tio.core.nees.consistency``: ANEES/d and the 95 % coverage of NEES, 6 dof; consecutive
pairs do not overlap).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from hybrid_tio.app.runner import RunOptions, run
from hybrid_tio.core.manifest import read_manifest
from hybrid_tio.core.nees import consistency, nees
from hybrid_tio.core.relpose import read_measurements
from hybrid_tio.core.sequence import Sequence
from hybrid_tio.core.trajectory import read_tum
from hybrid_tio.eval.calibration import measurement_errors
from hybrid_tio.eval.metrics import evaluate


def evaluate_model(model: Path, suite: Path, split: str, out: Path, mode: str = "end2end") -> dict:
    """``{"sequences": [{name, frames, fps, ate_rmse_m, rpe_trans_m, rpe_rot_deg, path_length_m,
    anees_over_d, coverage95}], "pooled": {pairs, anees_over_d, coverage95}}`` (m, deg; the pooled
    numbers are None without pairs)."""
    rows, all_nees = [], []
    for path in read_manifest(suite)[split]:
        seq = Sequence.open(path)
        rec = run(mode, path, out / seq.name, RunOptions(model=model))
        est = read_tum(out / seq.name / "trajectory.tum")
        gt = seq.groundtruth_or_raise()
        m = evaluate(gt, est, align="se3", delta=1.0, delta_unit="s")
        meas, _ = read_measurements(out / seq.name / "measurements.csv")
        e, covs, _ = measurement_errors(meas, gt)
        eps = nees(e, covs)
        all_nees.append(eps)
        accuracy = {k: m[k] for k in ("ate_rmse_m", "rpe_trans_m", "rpe_rot_deg", "path_length_m")}
        rows.append({"name": seq.name, "frames": rec["frames"], "fps": rec["fps"], **accuracy, **consistency(eps, 6)})
    pooled = np.concatenate(all_nees) if all_nees else np.zeros(0)
    return {"split": split, "sequences": rows, "pooled": {"pairs": int(len(pooled)), **consistency(pooled, 6)}}
