"""Per-platform covariance recalibration of a model folder, fitted on a suite's validation split only.

For each platform, first (``per_axis``, the default) one standard-deviation multiplier per axis by maximum
likelihood (``PlatformCalibration.axis_sigma``), then a closed-form scale on top, both from the NEES of the
network's relative-pose measurements on that platform's validation sequences, against ground truth, in GTSAM's
tangent space ([rotation, translation]) and before any recalibration. Criterion ``anees``: s* = ANEES/d (d = 6),
which makes their ANEES/d exactly 1; ``coverage95``: s* = the NEES's 95 % quantile over chi-square_6's, which makes
exactly 95 % of them fall inside their 95 % region (heavy-tailed errors need the second: at ANEES/d = 1 the coverage
falls short); ``goals`` (the default): the scale that puts both in the middle of their goal intervals
(``core.nees.goal_scale``). The graph inflation (``PlatformCalibration.graph_scale``) is then chosen from
``GRAPH_SCALES`` by running ``run --mode graph`` (default sensors) on the same sequences with the recalibrated
measurements: the candidate with the lowest geometric-mean ATE, the smallest on a tie. The test split is never read.
"""
from __future__ import annotations

import dataclasses
import tempfile
from collections.abc import Mapping
from collections.abc import Sequence as Seq
from pathlib import Path
from typing import get_args

import numpy as np
from scipy import stats

from hybrid_tio.core import atomic
from hybrid_tio.core.config_tree import save_yaml
from hybrid_tio.core.errors import DataError
from hybrid_tio.core.estimator import RunOptions
from hybrid_tio.core.manifest import read_manifest
from hybrid_tio.core.nees import consistency, goal_scale, nees
from hybrid_tio.core.relpose import RelativePose, write_measurements
from hybrid_tio.core.sequence import Sequence
from hybrid_tio.eval.calibration import fit_recalibration, measurement_errors
from hybrid_tio.eval.metrics import evaluate_result
from hybrid_tio.factors.graph_mode import estimate_graph
from hybrid_tio.learned.bundle import BundleConfig, Criterion, PlatformCalibration, calibrated_covariance, load_bundle
from hybrid_tio.learned.inference import estimate_end2end

PLATFORMS: tuple[str, ...] = ("handheld", "robot")
"""Platforms a calibration must cover (``sequence.yaml``'s ``platform``)."""

GRAPH_SCALES: tuple[float, ...] = (1.0, 2.0, 4.0, 8.0, 16.0, 32.0, 64.0, 128.0)
"""Candidate graph inflations (multipliers on the recalibrated covariance)."""

Samples = tuple[np.ndarray, np.ndarray]
"""(errors (N,6), covariances (N,6,6)) in GTSAM's tangent space, before recalibration."""

def scale_for(e: np.ndarray, c: np.ndarray, criterion: Criterion = "anees") -> float:
    """The covariance multiplier s* that meets ``criterion`` on errors ``e`` (N,6) and covariances ``c``."""
    values = nees(e, c)
    if len(values) == 0:
        raise ValueError("no pairs to fit on")
    if criterion == "anees":
        return float(consistency(values, 6)["anees_over_d"])
    if criterion == "coverage95":
        return float(np.quantile(values, 0.95) / stats.chi2.ppf(0.95, 6))
    if criterion == "goals":
        return goal_scale(values, 6)[0]
    raise unknown_criterion(criterion)


def unknown_criterion(text: str) -> ValueError:
    """The error for a criterion name that is not one of ``Criterion``'s."""
    return ValueError(f"unknown calibration criterion {text!r}; choose {' or '.join(get_args(Criterion))}")


Criteria = Criterion | Mapping[str, Criterion]
"""One criterion for every platform, or one per platform (a platform left out gets ``DEFAULT_CRITERION``)."""
DEFAULT_CRITERION: Criterion = "goals"
"""The criterion of ``calibrate`` when none is given, and of a platform a per-platform mapping leaves out."""


def criterion_for(criteria: Criteria, platform: str) -> Criterion:
    """The criterion ``criteria`` gives ``platform``."""
    return criteria if isinstance(criteria, str) else criteria.get(platform, DEFAULT_CRITERION)


def parse_criteria(text: str) -> Criteria:
    """``anees``, ``coverage95``, or per platform ``handheld=anees,robot=coverage95``; raises ``ValueError``."""
    known = get_args(Criterion)
    if "=" not in text:
        if text not in known:
            raise unknown_criterion(text)
        return text  # type: ignore[return-value]
    out: dict[str, Criterion] = {}
    for item in text.split(","):
        platform, _, name = item.partition("=")
        if platform not in PLATFORMS or name not in known:
            raise ValueError(f"{item!r}: expected PLATFORM=CRITERION with PLATFORM in {', '.join(PLATFORMS)} and "
                             f"CRITERION {' or '.join(known)}")
        out[platform] = name  # type: ignore[assignment]
    return out


def fit_platform_scales(samples: Mapping[str, list[Samples]], sequences: Mapping[str, list[str]],
                        criterion: Criteria = "anees", per_axis: bool = False) -> dict[str, PlatformCalibration]:
    """The calibration per platform over all its pairs (``samples[platform]``: one (errors, covs) per sequence):
    with ``per_axis`` the axis multipliers first (maximum likelihood), then s* of the covariances they give, by
    that platform's criterion."""
    out = {}
    for platform, parts in samples.items():
        e = np.concatenate([p[0] for p in parts])
        c = np.concatenate([p[1] for p in parts])
        if len(e) == 0:
            raise ValueError(f"platform {platform!r} has no pairs to fit on")
        rule = criterion_for(criterion, platform)
        axes = [float(v) for v in np.exp(fit_recalibration(e, c, "per_axis").params)] if per_axis else None
        out[platform] = PlatformCalibration(scale=scale_for(e, calibrated_covariance(c, 1.0, axes), rule),
                                            pairs=len(e), sequences=list(sequences[platform]), criterion=rule,
                                            axis_sigma=axes)
    return out


def unscaled_measurements(seq: Sequence, model: Path,
                          params: Mapping[str, str] | None = None) -> tuple[Samples, list[RelativePose]]:
    """DeepTIO on ``seq`` (``InferenceConfig`` overrides ``params``, e.g. ``{"clock.offset": "1.4"}``): (errors,
    covariances) with the folder's recalibration undone, and the relative poses with their covariances unscaled
    too."""
    out = estimate_end2end(seq, RunOptions(model=model, params=dict(params or {})))
    calib = out.info["cov_calibration"]
    meas = [dataclasses.replace(m, cov=calibrated_covariance(m.cov, calib["scale"], calib["axis_sigma"], undo=True))
            for m in out.measurements]
    e, c, _ = measurement_errors(meas, seq.groundtruth_or_raise())
    return (e, c), meas


def graph_ate(seq: Sequence, meas: list[RelativePose], cov_scale: float, folder: Path) -> float:
    """ATE (m, SE(3)-aligned RMSE) of ``run --mode graph`` on ``seq`` fusing ``meas`` with covariances times
    ``cov_scale`` (``relpose.cov_scale``); ``folder`` holds the measurements file."""
    path = folder / f"{seq.name}.measurements.csv"
    if not path.is_file():
        write_measurements(path, meas)
    out = estimate_graph(seq, RunOptions(measurements=path, params={"relpose.cov_scale": cov_scale}))
    return float(evaluate_result(seq.groundtruth_or_raise(), out.trajectory).summary()["ate_rmse_m"])


def fit_graph_scale(ates: Mapping[float, Seq[float]]) -> float:
    """The candidate with the lowest geometric-mean ATE over sequences (``ates[scale]``); the smallest on a tie."""
    score = {s: float(np.exp(np.mean(np.log(np.maximum(a, 1e-9))))) for s, a in ates.items()}
    best = min(score.values())
    return min(s for s, v in score.items() if v <= best * (1 + 1e-9))


def calibrate(model: str | Path, data: str | Path, out: str | Path | None = None,
              graph_scales: Seq[float] = GRAPH_SCALES, criterion: Criteria = DEFAULT_CRITERION,
              per_axis: bool = True) -> BundleConfig:
    """Fit the per-platform calibration of ``model`` on ``data``'s validation split (with ``per_axis`` the axis
    multipliers, then the pair scale by ``criterion``, one or per platform, then the
    graph inflation from ``graph_scales``; empty: graph_scale 1) and write it into ``out/config.yaml`` (default:
    ``model`` itself; otherwise the folder's files are copied there first), each file atomically.
    A validation split without sequences of every platform in ``PLATFORMS`` is a ``DataError``."""
    model, data = Path(model), Path(data)
    cfg = load_bundle(model)[0]
    val = read_manifest(data)["val"]
    samples: dict[str, list[Samples]] = {p: [] for p in PLATFORMS}
    names: dict[str, list[str]] = {p: [] for p in PLATFORMS}
    runs: dict[str, list[tuple[Sequence, list[RelativePose]]]] = {p: [] for p in PLATFORMS}
    for path in val:
        seq = Sequence.open(path)
        errs, meas = unscaled_measurements(seq, model)
        samples.setdefault(seq.platform, []).append(errs)
        names.setdefault(seq.platform, []).append(seq.name)
        runs.setdefault(seq.platform, []).append((seq, meas))
    missing = [p for p in PLATFORMS if not samples[p]]
    if missing:
        raise DataError(data / "manifest.yaml", f"the validation split holds no {' or '.join(missing)} sequence: "
                        "a per-platform calibration needs every platform")
    cfg.calibration = fit_platform_scales(samples, names, criterion, per_axis)
    if graph_scales:
        with tempfile.TemporaryDirectory() as tmp:
            for platform, c in cfg.calibration.items():
                shaped = [(seq, [dataclasses.replace(m, cov=calibrated_covariance(m.cov, 1.0, c.axis_sigma))
                                 for m in meas]) for seq, meas in runs[platform]]
                ates = {g: [graph_ate(seq, meas, c.scale * g, Path(tmp)) for seq, meas in shaped]
                        for g in graph_scales}
                c.graph_scale = fit_graph_scale(ates)
                c.graph_ate_m = {f"{g:g}": [round(a, 4) for a in v] for g, v in ates.items()}
    target = Path(out) if out is not None else model
    if target.resolve() != model.resolve():
        target.mkdir(parents=True, exist_ok=True)
        for f in model.iterdir():
            if f.is_file() and f.name != "config.yaml":
                atomic.write_bytes(target / f.name, f.read_bytes())
    save_yaml(target / "config.yaml", cfg)
    return cfg
