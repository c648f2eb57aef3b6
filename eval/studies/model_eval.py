"""Accuracy and calibration of a model folder on a suite split (the figures of the model card).

For every sequence of the split: ``run --mode end2end`` through the runner (outputs kept under
``out/<sequence>``), ATE and RPE over 1 s against ground truth (``hybrid_tio.eval.metrics``, SE(3)
alignment), and the calibration of the per-pair measurement covariances against ground-truth relative
poses (``hybrid_tio.core.nees.consistency``: ANEES/d and the 95 % coverage of NEES, 6 dof; consecutive
pairs do not overlap). Beside ATE: the image dependence, ATE with the camera frames shuffled in time
over ATE with the real ones (``hybrid_tio.eval.studies.sensitivity``; about 1 = the camera is ignored).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from hybrid_tio.app.executor import Executor, LocalExecutor, run_tasks
from hybrid_tio.app.runner import RunOptions, run
from hybrid_tio.core.manifest import read_manifest
from hybrid_tio.core.nees import consistency, nees
from hybrid_tio.core.relpose import read_measurements
from hybrid_tio.core.sequence import Sequence
from hybrid_tio.core.trajectory import read_tum
from hybrid_tio.eval.calibration import measurement_errors
from hybrid_tio.eval.metrics import evaluate
from hybrid_tio.eval.studies.sensitivity import geomean, run_case


def evaluate_sequence(job: tuple[str, str, str, str]) -> tuple[dict, np.ndarray]:
    """One sequence ``(model, sequence folder, run folder, mode)``: its row of ``evaluate_model`` and the
    NEES of its pairs (a picklable task for ``hybrid_tio.app.executor``)."""
    model, path, run_dir, mode = (Path(job[0]), Path(job[1]), Path(job[2]), job[3])
    seq = Sequence.open(path)
    rec = run(mode, path, run_dir, RunOptions(model=model))
    est = read_tum(run_dir / "trajectory.tum")
    gt = seq.groundtruth_or_raise()
    m = evaluate(gt, est, align="se3", delta=1.0, delta_unit="s")
    meas, _ = read_measurements(run_dir / "measurements.csv")
    e, covs, _ = measurement_errors(meas, gt)
    eps = nees(e, covs)
    case = "rgb_shuffled" if mode == "vinet" else "thermal_shuffled"
    shuffled, _ = run_case(path, mode, case, model, run_dir / "shuffled")
    accuracy = {"ate_rmse_m": m["ate_rmse_m"], "image_dependence": shuffled["ate_rmse_m"] / m["ate_rmse_m"],
                "ate_shuffled_m": shuffled["ate_rmse_m"],
                **{k: m[k] for k in ("rpe_trans_m", "rpe_rot_deg", "path_length_m")}}
    return {"name": seq.name, "frames": rec["frames"], "fps": rec["fps"], **accuracy, **consistency(eps, 6)}, eps


def evaluate_model(model: Path, suite: Path, split: str, out: Path, mode: str = "end2end",
                   executor: Executor | None = None) -> dict:
    """``{"sequences": [{name, frames, fps, ate_rmse_m, image_dependence, ate_shuffled_m, rpe_trans_m, rpe_rot_deg,
    path_length_m, anees_over_d, coverage95}], "pooled": {pairs, anees_over_d, coverage95}, "image_dependence"}``
    (m, deg; the pooled numbers are None without pairs; the top-level image dependence is the geometric mean).
    One task per sequence on ``executor`` (an entered ``hybrid_tio.app.executor`` executor; default:
    this process); rows in manifest order whatever the order of completion."""
    names = {path: Sequence.open(path).name for path in read_manifest(suite)[split]}
    tasks = [(name, (str(model), str(path), str(out / name), mode)) for path, name in names.items()]
    done = run_tasks(executor or LocalExecutor(1), evaluate_sequence, tasks, what=f"{split} sequences")
    rows = [row for row, _ in done.values()]
    pooled = np.concatenate([eps for _, eps in done.values()]) if done else np.zeros(0)
    return {"split": split, "sequences": rows, "pooled": {"pairs": int(len(pooled)), **consistency(pooled, 6)},
            "image_dependence": geomean([r["image_dependence"] for r in rows])}
