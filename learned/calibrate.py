"""Per-platform covariance recalibration of a model folder, fitted on a suite's validation split only.

For each platform the scale is the closed-form s* = ANEES/d (d = 6) of the network's relative-pose
measurements on that platform's validation sequences, against ground truth, in GTSAM's tangent space
([rotation, translation]) and before any recalibration: multiplying those covariances by s* makes their
ANEES/d exactly 1. The test split is never read.
"""
from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np

from hybrid_tio.core import atomic
from hybrid_tio.core.config_tree import save_yaml
from hybrid_tio.core.errors import DataError
from hybrid_tio.core.estimator import RunOptions
from hybrid_tio.core.manifest import read_manifest
from hybrid_tio.core.nees import consistency, nees
from hybrid_tio.core.sequence import Sequence
from hybrid_tio.eval.calibration import measurement_errors
from hybrid_tio.learned.bundle import BundleConfig, PlatformCalibration, load_bundle
from hybrid_tio.learned.inference import estimate_end2end

PLATFORMS: tuple[str, ...] = ("handheld", "robot")
"""Platforms a calibration must cover (``sequence.yaml``'s ``platform``)."""

Samples = tuple[np.ndarray, np.ndarray]
"""(errors (N,6), covariances (N,6,6)) in GTSAM's tangent space, before recalibration."""


def fit_platform_scales(samples: Mapping[str, list[Samples]],
                        sequences: Mapping[str, list[str]]) -> dict[str, PlatformCalibration]:
    """s* = ANEES/6 per platform over all its pairs (``samples[platform]``: one (errors, covs) per sequence)."""
    out = {}
    for platform, parts in samples.items():
        e = np.concatenate([p[0] for p in parts])
        c = np.concatenate([p[1] for p in parts])
        scale = consistency(nees(e, c), 6)["anees_over_d"]
        if scale is None:
            raise ValueError(f"platform {platform!r} has no pairs to fit on")
        out[platform] = PlatformCalibration(scale=scale, pairs=len(e), sequences=list(sequences[platform]))
    return out


def unscaled_measurements(seq: Sequence, model: Path) -> Samples:
    """DeepTIO's measurement errors and covariances on ``seq`` with the folder's recalibration undone."""
    out = estimate_end2end(seq, RunOptions(model=model))
    e, c, _ = measurement_errors(out.measurements, seq.groundtruth_or_raise())
    return e, c / out.info["cov_calibration"]["scale"]


def calibrate(model: str | Path, data: str | Path, out: str | Path | None = None) -> BundleConfig:
    """Fit the per-platform calibration of ``model`` on ``data``'s validation split and write it into
    ``out/config.yaml`` (default: ``model`` itself; otherwise the folder's files are copied there first),
    each file atomically.
    A validation split without sequences of every platform in ``PLATFORMS`` is a ``DataError``."""
    model, data = Path(model), Path(data)
    cfg = load_bundle(model)[0]
    val = read_manifest(data)["val"]
    samples: dict[str, list[Samples]] = {p: [] for p in PLATFORMS}
    names: dict[str, list[str]] = {p: [] for p in PLATFORMS}
    for path in val:
        seq = Sequence.open(path)
        samples.setdefault(seq.platform, []).append(unscaled_measurements(seq, model))
        names.setdefault(seq.platform, []).append(seq.name)
    missing = [p for p in PLATFORMS if not samples[p]]
    if missing:
        raise DataError(data / "manifest.yaml", f"the validation split holds no {' or '.join(missing)} sequence: "
                        "a per-platform calibration needs every platform")
    cfg.calibration = fit_platform_scales(samples, names)
    target = Path(out) if out is not None else model
    if target.resolve() != model.resolve():
        target.mkdir(parents=True, exist_ok=True)
        for f in model.iterdir():
            if f.is_file() and f.name != "config.yaml":
                atomic.write_bytes(target / f.name, f.read_bytes())
    save_yaml(target / "config.yaml", cfg)
    return cfg
