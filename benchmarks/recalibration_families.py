"""Which recalibration of the network's per-pair covariances could meet issue [2/5]'s interval (ANEES/6 in
[0.8, 1.25] and 95 % coverage in [0.90, 0.98]) per platform? Each family is fitted on ``--fit`` sequences
(validation) and scored on both those and ``--score`` sequences (new walks), GTSAM tangent space, 6 dof:

* ``scale``: C -> s C with ANEES/6 = 1 on the fit set (``hybrid-tio calibrate``, the default criterion);
* ``coverage``: C -> s C with 95 % coverage = 0.95 on the fit set (``hybrid-tio calibrate --criterion coverage95``);
* ``per_axis`` and ``log_affine``: the calibration study's other recalibrations (``eval.calibration``: one std
  multiplier per axis; exp(beta) C^alpha), fitted by Gaussian likelihood.

Prints one JSON line per platform and family.

``--leave-one-out`` scores on validation alone, so that a family or a criterion can be chosen without new data:
each fit sequence is scored with the family fitted on the platform's other fit sequences, and the held-out
errors of all folds are pooled (``held_out``).

    python benchmarks/recalibration_families.py --model models/compact \
        --fit data/suite_v2/hh_library_5 data/suite_v2/hh_corridor_4 ... --score runs/w/hh_corridor ...
    python benchmarks/recalibration_families.py --model models/compact --fit <validation sequences> --leave-one-out
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from hybrid_tio.core.nees import consistency, nees
from hybrid_tio.core.sequence import Sequence
from hybrid_tio.eval.calibration import Recalibration, fit_recalibration
from hybrid_tio.learned.calibrate import scale_for, unscaled_measurements

KINDS: tuple[str, ...] = ("scale", "per_axis", "log_affine")
"""The calibration study's recalibration kinds, fitted by ``eval.calibration.fit_recalibration``."""


def fit_families(e: np.ndarray, c: np.ndarray) -> dict[str, Recalibration]:
    """Each family fitted on errors ``e`` (N,6) and unscaled covariances ``c`` (N,6,6)."""
    fits = {kind: fit_recalibration(e, c, kind) for kind in KINDS}
    return {**fits, "coverage": Recalibration("scale", (scale_for(e, c, "coverage95"),))}


def score(e: np.ndarray, c: np.ndarray) -> dict[str, float]:
    """ANEES/6 and 95 % coverage, rounded."""
    row = consistency(nees(e, c), 6)
    return {"anees_over_d": round(row["anees_over_d"], 3), "coverage95": round(row["coverage95"], 3)}


def held_out(folds: list[tuple[np.ndarray, np.ndarray]]) -> dict[str, dict[str, float]]:
    """Per family, the score of the pooled held-out errors: fold i's errors and covariances (``folds[i]``, one
    sequence) under the family fitted on all the other folds."""
    out: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {}
    for i, (e, c) in enumerate(folds):
        rest = [f for j, f in enumerate(folds) if j != i]
        fits = fit_families(np.concatenate([f[0] for f in rest]), np.concatenate([f[1] for f in rest]))
        for name, recal in fits.items():
            out.setdefault(name, []).append((e, recal.apply(c)))
    return {name: score(*(np.concatenate(x) for x in zip(*v, strict=True))) for name, v in out.items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", type=Path, required=True, help="Model folder (its recalibration is undone).")
    ap.add_argument("--fit", type=Path, nargs="+", required=True, help="Sequences to fit on (validation).")
    ap.add_argument("--score", type=Path, nargs="*", default=[], help="Sequences to score on (new walks).")
    ap.add_argument("--leave-one-out", action="store_true",
                    help="score each fit sequence with the families fitted on the platform's other fit sequences")
    a = ap.parse_args()
    if not a.score and not a.leave_one_out:
        ap.error("give --score sequences, or --leave-one-out")
    samples: dict[tuple[str, str], list[tuple[np.ndarray, np.ndarray]]] = {}
    for role, paths in (("fit", a.fit), ("score", a.score)):
        for path in paths:
            seq = Sequence.open(path)
            samples.setdefault((seq.platform, role), []).append(unscaled_measurements(seq, a.model)[0])
    if a.leave_one_out:
        for platform in sorted({p for p, role in samples if role == "fit"}):
            folds = samples[(platform, "fit")]
            if len(folds) < 2:
                print(json.dumps({"platform": platform, "held_out": None, "note": "needs 2 fit sequences"}))
                continue
            for name, row in held_out(folds).items():
                print(json.dumps({"platform": platform, "family": name, "folds": len(folds), "held_out": row}))
        return
    for platform in sorted({p for p, _ in samples}):
        if (platform, "fit") not in samples or (platform, "score") not in samples:
            continue
        pooled = {role: tuple(np.concatenate(x) for x in zip(*samples[(platform, role)], strict=True))
                  for role in ("fit", "score")}
        for name, recal in fit_families(*pooled["fit"]).items():
            print(json.dumps({"platform": platform, "family": name, "params": [round(x, 5) for x in recal.params],
                              **{role: score(e, recal.apply(c)) for role, (e, c) in pooled.items()}}))


if __name__ == "__main__":
    main()
