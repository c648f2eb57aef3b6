"""Which recalibration of the network's per-pair covariances could meet issue [2/5]'s interval (ANEES/6 in
[0.8, 1.25] and 95 % coverage in [0.90, 0.98]) per platform? Each family is fitted on ``--fit`` sequences
(validation) and scored on both those and ``--score`` sequences (new walks), GTSAM tangent space, 6 dof:

* ``scalar``: C -> s C with ANEES/6 = 1 on the fit set (``hybrid-tio calibrate``, the default criterion);
* ``coverage``: C -> s C with 95 % coverage = 0.95 on the fit set (``hybrid-tio calibrate --criterion coverage95``);
* ``block``: rotation and translation blocks scaled apart, s_r and s_t from the blocks' own ANEES/3 (the
  cross terms follow, sqrt(s_r s_t));
* ``power``: C -> a V diag(w^b) V^T in C's eigenbasis (w its eigenvalues), a and b fitted by Gaussian NLL:
  b < 1 flattens the network's spread of confidences.

Prints one JSON line per platform and family.

    python benchmarks/recalibration_families.py --model models/compact \
        --fit data/suite_v2/hh_library_5 data/suite_v2/hh_corridor_4 ... --score runs/w/hh_corridor ...
"""
from __future__ import annotations

import argparse
import json
from collections.abc import Callable
from pathlib import Path

import numpy as np
from scipy.optimize import minimize

from hybrid_tio.core.nees import consistency, nees
from hybrid_tio.core.sequence import Sequence
from hybrid_tio.learned.calibrate import scale_for, unscaled_measurements

Recal = Callable[[np.ndarray], np.ndarray]
"""Covariances (N,6,6) -> recalibrated covariances."""


def power_law(c: np.ndarray, a: float, b: float) -> np.ndarray:
    """a V diag(w^b) V^T for each covariance V diag(w) V^T."""
    w, v = np.linalg.eigh(0.5 * (c + np.swapaxes(c, -1, -2)))
    return a * np.einsum("nij,nj,nkj->nik", v, np.maximum(w, 1e-30) ** b, v)


def gaussian_nll(e: np.ndarray, c: np.ndarray) -> float:
    """Mean of log det C + e^T C^-1 e (constants dropped)."""
    return float(np.mean(np.linalg.slogdet(c)[1] + nees(e, c)))


def fit_families(e: np.ndarray, c: np.ndarray) -> dict[str, tuple[Recal, dict[str, float]]]:
    """Each family fitted on errors ``e`` (N,6) and unscaled covariances ``c`` (N,6,6), with its parameters."""
    s, s_cov = scale_for(e, c, "anees"), scale_for(e, c, "coverage95")
    s_r = consistency(nees(e[:, :3], c[:, :3, :3]), 3)["anees_over_d"]
    s_t = consistency(nees(e[:, 3:], c[:, 3:, 3:]), 3)["anees_over_d"]
    d = np.sqrt(np.r_[[s_r] * 3, [s_t] * 3])
    fit = minimize(lambda x: gaussian_nll(e, power_law(c, np.exp(x[0]), x[1])), [np.log(s), 1.0],
                   method="Nelder-Mead")
    a, b = float(np.exp(fit.x[0])), float(fit.x[1])
    return {
        "scalar": (lambda x: s * x, {"s": s}),
        "coverage": (lambda x: s_cov * x, {"s": s_cov}),
        "block": (lambda x: x * d[None, :, None] * d[None, None, :], {"s_r": s_r, "s_t": s_t}),
        "power": (lambda x: power_law(x, a, b), {"a": a, "b": b}),
    }


def score(e: np.ndarray, c: np.ndarray) -> dict[str, float]:
    """ANEES/6 and 95 % coverage, rounded."""
    row = consistency(nees(e, c), 6)
    return {"anees_over_d": round(row["anees_over_d"], 3), "coverage95": round(row["coverage95"], 3)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", type=Path, required=True, help="Model folder (its recalibration is undone).")
    ap.add_argument("--fit", type=Path, nargs="+", required=True, help="Sequences to fit on (validation).")
    ap.add_argument("--score", type=Path, nargs="+", required=True, help="Sequences to score on (new walks).")
    a = ap.parse_args()
    samples: dict[tuple[str, str], list[tuple[np.ndarray, np.ndarray]]] = {}
    for role, paths in (("fit", a.fit), ("score", a.score)):
        for path in paths:
            seq = Sequence.open(path)
            samples.setdefault((seq.platform, role), []).append(unscaled_measurements(seq, a.model)[0])
    for platform in sorted({p for p, _ in samples}):
        if (platform, "fit") not in samples or (platform, "score") not in samples:
            continue
        pooled = {role: tuple(np.concatenate(x) for x in zip(*samples[(platform, role)], strict=True))
                  for role in ("fit", "score")}
        for name, (recal, params) in fit_families(*pooled["fit"]).items():
            print(json.dumps({"platform": platform, "family": name,
                              "params": {k: round(v, 5) for k, v in params.items()},
                              **{role: score(e, recal(c)) for role, (e, c) in pooled.items()}}))


if __name__ == "__main__":
    main()
