"""Per-pair covariance consistency per platform on given sequences: the global ``cov_scale`` against each
platform's own calibration (``hybrid-tio calibrate``: its scale, after its per-axis multipliers when it has them),
both read from one model folder.

For every sequence DeepTIO runs once (``learned.calibrate.unscaled_measurements``); its pairs are pooled per
platform and scored with ANEES/6 (1 = calibrated) and the 95 % coverage of NEES (0.95 = calibrated), GTSAM
tangent space, 6 dof. Prints one JSON line per sequence and recalibration, then per platform (pooled).

    hybrid-tio calibrate --model models/compact --data data/suite --out runs/n/compact_cal
    python benchmarks/platform_calibration.py --model runs/n/compact_cal runs/n/hh1 runs/n/hh2 runs/n/rb1 runs/n/rb2

``--true-offset`` gives DeepTIO the sequence's true camera-IMU offset (``truth.time_offset_imu_s``) instead of the
image-based estimate every run uses, separating the offset estimate's share of the inconsistency from the network's;
``--set KEY=VALUE`` (repeatable) passes ``InferenceConfig`` overrides (e.g. ``offset_covariance=true``).
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from hybrid_tio.core.config_tree import parse_key_values
from hybrid_tio.core.nees import consistency, nees
from hybrid_tio.core.sequence import Sequence
from hybrid_tio.learned.bundle import calibrated_covariance, cov_scale_for, load_bundle
from hybrid_tio.learned.calibrate import unscaled_measurements

Recalibrations = dict[str, tuple[float, list[float] | None]]
"""Label -> (scale, per-axis multipliers or None)."""


def _rows(group: dict[str, str | list[str]], e: np.ndarray, c: np.ndarray, recals: Recalibrations) -> None:
    """Print one JSON line per recalibration of the (errors, unscaled covariances) of ``group``."""
    for label, (scale, axes) in recals.items():
        row = consistency(nees(e, calibrated_covariance(c, scale, axes)), 6)
        print(json.dumps({**group, "recalibration": label, "scale": round(float(scale), 4),
                          "axis_sigma": None if axes is None else [round(v, 4) for v in axes], "pairs": len(e),
                          "anees_over_d": round(row["anees_over_d"], 3), "coverage95": round(row["coverage95"], 3)}))


def true_offset(seq: Sequence) -> float:
    """The body IMU's true clock offset, s (``truth.time_offset_imu_s``; 0 when the truth has none)."""
    return float((seq.truth or {}).get("time_offset_imu_s", 0.0))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", type=Path, required=True, help="Model folder with a per-platform calibration.")
    ap.add_argument("sequences", type=Path, nargs="+", help="Sequence folders with ground truth (not test).")
    ap.add_argument("--true-offset", action="store_true", help="the true clock offset, not the estimate")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="an InferenceConfig override, e.g. offset_covariance=true (repeat for several)")
    a = ap.parse_args()
    try:
        overrides = parse_key_values(a.set)
    except ValueError as exc:
        ap.error(f"--set {exc}")
    cfg = load_bundle(a.model)[0]

    def scales(platform: str) -> Recalibrations:
        own = cov_scale_for(cfg, platform)
        return {"global": (cfg.cov_scale, None), "platform": (float(own["scale"]), own["axis_sigma"])}

    pooled: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {}
    names: dict[str, list[str]] = {}
    for path in a.sequences:
        seq = Sequence.open(path)
        params = {**overrides, **({"clock.offset": repr(true_offset(seq))} if a.true_offset else {})}
        (e, c), _ = unscaled_measurements(seq, a.model, params)
        _rows({"platform": seq.platform, "sequence": seq.name}, e, c, scales(seq.platform))
        pooled.setdefault(seq.platform, []).append((e, c))
        names.setdefault(seq.platform, []).append(seq.name)
    for platform, parts in sorted(pooled.items()):
        _rows({"platform": platform, "sequences": names[platform]},
              np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts]), scales(platform))


if __name__ == "__main__":
    main()
