"""Per-platform covariance recalibration: known-scale recovery, bundle round trip, application by platform."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

from hybrid_tio.app.runner import RunOptions, run
from hybrid_tio.core.errors import ConfigError, DataError
from hybrid_tio.core.nees import consistency, nees
from hybrid_tio.core.relpose import read_measurements
from hybrid_tio.core.sequence import Sequence
from hybrid_tio.learned.bundle import (
    BundleConfig,
    PlatformCalibration,
    calibrated_covariance,
    cov_scale_for,
    load_bundle,
    save_bundle,
)
from hybrid_tio.learned.calibrate import (
    DEFAULT_CRITERION,
    GRAPH_SCALES,
    calibrate,
    criterion_for,
    fit_graph_scale,
    fit_platform_scales,
    parse_criteria,
    scale_for,
    unscaled_measurements,
)
from hybrid_tio.learned.dataset import DataConfig
from hybrid_tio.learned.model import build
from hybrid_tio.learned.normalisation import Normalisation
from tests.support.cli import run_cli
from tests.support.models import tiny_model_config
from tests.support.sequences import write_moving_sequence

NORM = Normalisation(16000.0, 400.0, [128.0] * 3, [40.0] * 3, [0.0] * 3 + [0.0, 0.0, 9.8] + [0.013], [0.5] * 6 + [0.01])
GLOBAL = 2.0
"""The bundle's pooled ``cov_scale``."""


def _set_platform(seq: Path, platform: str) -> Path:
    meta = yaml.safe_load((seq / "sequence.yaml").read_text())
    meta["platform"] = platform
    (seq / "sequence.yaml").write_text(yaml.safe_dump(meta, sort_keys=False))
    return seq


@pytest.fixture(scope="module")
def bundle(tmp_path_factory) -> Path:
    cfg = tiny_model_config()
    torch.manual_seed(0)
    folder = tmp_path_factory.mktemp("model")
    save_bundle(folder, BundleConfig(model=cfg, data=DataConfig(target_fps=5.0), cov_scale=GLOBAL), build(cfg), NORM)
    return folder


@pytest.fixture(scope="module")
def suite(tmp_path_factory) -> Path:
    """val: one handheld and one robot walk; test: a folder that does not exist (it must never be read)."""
    root = tmp_path_factory.mktemp("suite")
    write_moving_sequence(root / "a", seconds=3.0, seed=1)
    write_moving_sequence(root / "hh", seconds=3.0, seed=2, yaw_rate=0.5)
    _set_platform(write_moving_sequence(root / "rb", seconds=3.0, seed=3, yaw_rate=0.3), "robot")
    (root / "manifest.yaml").write_text(yaml.safe_dump({"train": ["a"], "val": ["hh", "rb"], "test": ["absent"]}))
    return root


def test_fit_recovers_known_scale_per_platform():
    rng = np.random.default_rng(0)
    truth = {"handheld": 2.5, "robot": 0.4}
    samples = {}
    for platform, s in truth.items():
        parts = []
        for _ in range(4):  # four sequences of 2000 pairs, each with its own covariances
            A = rng.normal(size=(2000, 6, 6))
            covs = A @ np.swapaxes(A, -1, -2) + 0.1 * np.eye(6)
            e = np.einsum("nij,nj->ni", np.linalg.cholesky(s * covs), rng.normal(size=(2000, 6)))
            parts.append((e, covs))
        samples[platform] = parts
    fit = fit_platform_scales(samples, {p: ["x"] for p in truth})
    for platform, s in truth.items():  # std of mean(chi2_6)/6 over 8000 pairs: 0.6 %
        assert fit[platform].scale == pytest.approx(s, rel=0.03) and fit[platform].pairs == 8000


def test_per_axis_fit_recovers_known_axis_multipliers():
    """Errors drawn from D C D with known D: the maximum-likelihood multipliers recover D, and the scale on top
    (``anees``) is then 1, since that fit already makes ANEES/6 exactly 1 at its optimum."""
    rng = np.random.default_rng(1)
    d_true = np.array([0.2, 0.1, 0.15, 0.4, 0.9, 0.5])
    A = rng.normal(size=(8000, 6, 6))
    covs = A @ np.swapaxes(A, -1, -2) + 0.1 * np.eye(6)
    e = np.einsum("nij,nj->ni", np.linalg.cholesky(calibrated_covariance(covs, 1.0, d_true)),
                  rng.normal(size=(8000, 6)))
    fit = fit_platform_scales({"handheld": [(e, covs)]}, {"handheld": ["h"]}, per_axis=True)["handheld"]
    np.testing.assert_allclose(fit.axis_sigma, d_true, rtol=0.05)
    assert fit.scale == pytest.approx(1.0, abs=1e-3)
    assert fit_platform_scales({"handheld": [(e, covs)]}, {"handheld": ["h"]})["handheld"].axis_sigma is None
    # the map and its inverse, for one covariance and for many
    np.testing.assert_allclose(calibrated_covariance(calibrated_covariance(covs, 3.0, d_true), 3.0, d_true,
                                                     undo=True), covs, rtol=1e-12)
    c1 = calibrated_covariance(covs[0], 2.0, d_true)
    np.testing.assert_allclose(c1, 2.0 * np.diag(d_true) @ covs[0] @ np.diag(d_true), rtol=1e-12)
    np.testing.assert_array_equal(calibrated_covariance(covs[0], 2.0, None), 2.0 * covs[0])


def test_scale_criteria_have_exact_closed_forms():
    """NEES of 1, 2, ..., 100 (unit covariances, errors along one axis): ``anees`` gives mean/6 = 50.5/6,
    ``coverage95`` the 95 % quantile (95.05) over chi-square_6's 12.5916; each then meets its own goal."""
    nees_values = np.arange(1.0, 101.0)
    e = np.zeros((100, 6))
    e[:, 2] = np.sqrt(nees_values)
    c = np.broadcast_to(np.eye(6), (100, 6, 6)).copy()
    assert scale_for(e, c, "anees") == pytest.approx(50.5 / 6, rel=1e-12)
    s = scale_for(e, c, "coverage95")
    assert s == pytest.approx(95.05 / 12.591587243743977, rel=1e-9)
    assert np.mean(nees_values / s <= 12.591587243743977) == pytest.approx(0.95)
    # goals: ANEES/6 in [0.8, 1.25] for s in [6.733, 10.521], coverage in [0.90, 0.98] for s in
    # [q90 = 90.1, q98 = 98.02] / 12.5916 = [7.156, 7.785]: the geometric midpoint of the overlap
    g = scale_for(e, c, "goals")
    assert g == pytest.approx(np.sqrt(90.1 * 98.02) / 12.591587243743977, rel=1e-9)
    assert 0.8 <= np.mean(nees_values / g) / 6 <= 1.25 and 0.90 <= np.mean(nees_values / g <= 12.5916) <= 0.98
    with pytest.raises(ValueError, match="unknown calibration criterion"):
        scale_for(e, c, "median")
    fit = fit_platform_scales({"robot": [(e, c)]}, {"robot": ["r"]}, criterion="coverage95")
    assert fit["robot"].scale == pytest.approx(s) and fit["robot"].criterion == "coverage95"
    # per platform: the robot by coverage, the hand-held (left out of the mapping) by the default, goals
    both = fit_platform_scales({"robot": [(e, c)], "handheld": [(e, c)]}, {"robot": ["r"], "handheld": ["h"]},
                               criterion={"robot": "coverage95"})
    assert both["robot"].scale == pytest.approx(s) and both["robot"].criterion == "coverage95"
    assert both["handheld"].scale == pytest.approx(g, rel=1e-12) and both["handheld"].criterion == "goals"


def test_criteria_parse_one_or_per_platform_and_refuse_the_rest(capsys):
    assert parse_criteria("coverage95") == "coverage95"
    assert parse_criteria("handheld=anees,robot=coverage95") == {"handheld": "anees", "robot": "coverage95"}
    assert criterion_for(parse_criteria("handheld=anees"), "robot") == "goals"  # left out: the default
    assert criterion_for(parse_criteria("coverage95"), "robot") == "coverage95"
    for bad in ("median", "robot=median", "boat=anees", "robot"):
        with pytest.raises(ValueError, match=r"unknown calibration criterion|expected PLATFORM=CRITERION"):
            parse_criteria(bad)
    code, _, err = run_cli(["calibrate", "--data", ".", "--criterion", "robot=median"], capsys)
    assert code == 2 and "robot=median" in err


def test_the_cli_default_criterion_is_the_library_default():
    """``calibrate``'s ``--criterion`` names the default as a literal (the command imports the library lazily, to
    start fast): it must stay ``DEFAULT_CRITERION``."""
    from hybrid_tio.app.commands.calibrate import calibrate_cmd

    option = next(p for p in calibrate_cmd.params if p.name == "criterion")
    assert option.default == DEFAULT_CRITERION


def test_bundle_round_trip_and_checks(bundle, tmp_path):
    cfg, model, _ = load_bundle(bundle)
    assert cfg.calibration == {}
    axes = [0.5, 0.25, 0.5, 1.0, 2.0, 1.5]
    cfg.calibration = {"handheld": PlatformCalibration(scale=3.0, pairs=14, sequences=["hh"], graph_scale=8.0,
                                                       graph_ate_m={"1": [0.5], "8": [0.25]}, axis_sigma=axes)}
    save_bundle(tmp_path, cfg, model, NORM)
    back = load_bundle(tmp_path)[0]
    assert back.calibration == cfg.calibration and back.cov_scale == GLOBAL
    assert cov_scale_for(back, "handheld") == {"platform": "handheld", "scale": 3.0, "axis_sigma": axes,
                                               "graph_scale": 8.0, "source": "platform"}
    assert cov_scale_for(back, "robot") == {"platform": "robot", "scale": GLOBAL, "axis_sigma": None,
                                            "graph_scale": 1.0, "source": "global"}
    doc = yaml.safe_load((tmp_path / "config.yaml").read_text())
    for key in ("scale", "graph_scale"):
        doc["calibration"]["robot"] = {"scale": 1.0, key: -1.0}
        (tmp_path / "config.yaml").write_text(yaml.safe_dump(doc))
        with pytest.raises(DataError, match=rf"calibration\.robot\.{key} must be > 0"):
            load_bundle(tmp_path)
    for bad in ([1.0] * 5, [1.0] * 5 + [0.0]):
        doc["calibration"]["robot"] = {"scale": 1.0, "axis_sigma": bad}
        (tmp_path / "config.yaml").write_text(yaml.safe_dump(doc))
        with pytest.raises(DataError, match=r"calibration\.robot\.axis_sigma must be 6 numbers > 0"):
            load_bundle(tmp_path)


def test_calibrate_fits_validation_and_inference_applies_it(bundle, suite, tmp_path, capsys):
    out = tmp_path / "calibrated"
    code, stdout, err = run_cli(["calibrate", "--model", str(bundle), "--data", str(suite), "--out", str(out),
                                 "--axes", "isotropic", "--criterion", "anees"], capsys)
    assert code == 0, err
    assert "robot: scale" in stdout and "from 14 pairs of rb" in stdout
    cfg = load_bundle(out)[0]
    assert sorted(cfg.calibration) == ["handheld", "robot"] and cfg.calibration["robot"].sequences == ["rb"]
    assert (bundle / "config.yaml").read_text() != (out / "config.yaml").read_text()  # --model left as it was
    for name, platform in (("hh", "handheld"), ("rb", "robot")):
        seq = Sequence.open(suite / name)
        (e, c), _ = unscaled_measurements(seq, bundle)
        assert cfg.calibration[platform].pairs == len(e) == 14
        scaled = cfg.calibration[platform].scale * c
        assert consistency(nees(e, scaled), 6)["anees_over_d"] == pytest.approx(1.0, rel=1e-9)
        # inference applies the platform's scale and records it
        run("end2end", suite / name, tmp_path / name, RunOptions(model=out))
        rec = json.loads((tmp_path / name / "run.json").read_text())
        assert rec["cov_calibration"] == {"platform": platform, "scale": cfg.calibration[platform].scale,
                                          "axis_sigma": None, "graph_scale": cfg.calibration[platform].graph_scale,
                                          "source": "platform"}
        meas, _ = read_measurements(tmp_path / name / "measurements.csv")
        np.testing.assert_allclose(np.array([m.cov for m in meas]), scaled, rtol=1e-5, atol=1e-12)
    assert cfg.calibration["handheld"].scale != pytest.approx(cfg.calibration["robot"].scale)
    assert {c.criterion for c in cfg.calibration.values()} == {"anees"}
    # the defaults: per-axis multipliers, then the goals scale; inference applies both
    code, stdout, err = run_cli(["calibrate", "--model", str(bundle), "--data", str(suite), "--out",
                                 str(tmp_path / "per_axis")], capsys)
    assert code == 0, err
    assert "(goals, axis sigma " in stdout
    for platform, c in load_bundle(tmp_path / "per_axis")[0].calibration.items():
        name = "hh" if platform == "handheld" else "rb"
        (e, raw), _ = unscaled_measurements(Sequence.open(suite / name), bundle)
        assert c.criterion == "goals" and len(c.axis_sigma) == 6
        shaped = calibrated_covariance(raw, 1.0, c.axis_sigma)
        assert c.scale == pytest.approx(scale_for(e, shaped, "goals"), rel=1e-9)
        run("end2end", suite / name, tmp_path / f"pa_{name}", RunOptions(model=tmp_path / "per_axis"))
        meas, _ = read_measurements(tmp_path / f"pa_{name}" / "measurements.csv")
        np.testing.assert_allclose(np.array([m.cov for m in meas]), c.scale * shaped, rtol=1e-5, atol=1e-12)
        (_, back), _ = unscaled_measurements(Sequence.open(suite / name), tmp_path / "per_axis")
        np.testing.assert_allclose(back, raw, rtol=1e-5, atol=1e-12)
    code, stdout, err = run_cli(["calibrate", "--model", str(bundle), "--data", str(suite), "--out",
                                 str(tmp_path / "by_coverage"), "--criterion", "coverage95", "--axes", "isotropic"],
                                capsys)
    assert code == 0, err
    assert "robot: scale" in stdout and "(coverage95)" in stdout
    for platform, c in load_bundle(tmp_path / "by_coverage")[0].calibration.items():
        (e, raw), _ = unscaled_measurements(Sequence.open(suite / ("hh" if platform == "handheld" else "rb")), bundle)
        assert c.criterion == "coverage95" and c.scale == pytest.approx(scale_for(e, raw, "coverage95"), rel=1e-9)


def test_unscaled_measurements_pass_inference_overrides(bundle, suite):
    """``params`` reach the network's run: its clock check refuses a bad offset, and the raw clock on this aligned
    walk gives the default run's errors and covariances."""
    seq = Sequence.open(suite / "hh")
    with pytest.raises(ConfigError, match=r"clock\.offset = 'bogus'"):
        unscaled_measurements(seq, bundle, {"clock.offset": "bogus"})
    (e_fixed, c_fixed), _ = unscaled_measurements(seq, bundle, {"clock.offset": "none"})
    (e, c), _ = unscaled_measurements(seq, bundle)
    assert e.shape == e_fixed.shape == (14, 6)
    np.testing.assert_allclose(e_fixed, e, rtol=1e-12)
    np.testing.assert_allclose(c_fixed, c, rtol=1e-12)


def test_graph_scale_fit_takes_the_lowest_geometric_mean_and_the_smaller_on_a_tie():
    # arithmetic means would pick 4 (0.4 < 0.475); geometric means pick 2 (0.212 < 0.4)
    assert fit_graph_scale({1.0: [1.0, 1.0], 2.0: [0.05, 0.9], 4.0: [0.4, 0.4]}) == 2.0
    assert fit_graph_scale({8.0: [0.2, 0.3], 2.0: [0.3, 0.2], 16.0: [0.5, 0.5]}) == 2.0


def test_graph_fuses_with_the_platform_inflation(bundle, suite, tmp_path, capsys):
    """calibrate records the graph ATE of every candidate and keeps the best; graph mode multiplies the
    recalibrated covariances by it: the same trajectory as fusing the written measurements with
    ``relpose.cov_scale`` = graph_scale."""
    out = tmp_path / "calibrated"
    code, stdout, err = run_cli(["calibrate", "--model", str(bundle), "--data", str(suite), "--out", str(out),
                                 "--axes", "isotropic", "--criterion", "anees"], capsys)
    assert code == 0, err
    cfg = load_bundle(out)[0]
    for c in cfg.calibration.values():
        assert sorted(float(k) for k in c.graph_ate_m) == list(GRAPH_SCALES)
        assert c.graph_scale == fit_graph_scale({float(k): v for k, v in c.graph_ate_m.items()})
    g = cfg.calibration["robot"].graph_scale
    assert f"robot: scale {cfg.calibration['robot'].scale:.4f}" in stdout and f"graph_scale {g:g}" in stdout
    run("graph", suite / "rb", tmp_path / "net", RunOptions(model=out))
    rec = json.loads((tmp_path / "net" / "run.json").read_text())
    assert rec["relpose_inflation"] == g
    poses = {}
    for name, scale in (("file", g), ("file_1", 1.0)):
        run("graph", suite / "rb", tmp_path / name, RunOptions(measurements=tmp_path / "net" / "measurements.csv",
                                                                params={"relpose.cov_scale": scale}))
    for name in ("net", "file", "file_1"):
        poses[name] = np.loadtxt(tmp_path / name / "trajectory.tum")[:, 1:4]
    # the file rounds to 10 digits and the tiny model's covariances are ill-conditioned (1e-8 against 2e-2), so
    # the two agree to a small share of what the inflation changes
    same, effect = (np.abs(poses["net"] - poses[k]).max() for k in ("file", "file_1"))
    assert g != 1.0 and same < 0.05 * effect


def test_missing_platform_falls_back_to_global_scale(bundle, suite, tmp_path):
    run("end2end", suite / "rb", tmp_path, RunOptions(model=bundle))
    rec = json.loads((tmp_path / "run.json").read_text())
    assert rec["cov_calibration"] == {"platform": "robot", "scale": GLOBAL, "axis_sigma": None, "graph_scale": 1.0,
                                      "source": "global"}
    assert rec["cov_scale"] == GLOBAL


def test_validation_without_a_platform_is_an_error(bundle, suite, tmp_path, capsys):
    (tmp_path / "manifest.yaml").write_text(yaml.safe_dump({"train": ["a"], "val": ["hh"]}))
    for name in ("a", "hh"):
        (tmp_path / name).symlink_to(suite / name)
    with pytest.raises(DataError, match="no robot sequence"):
        calibrate(bundle, tmp_path, tmp_path / "out")
    assert not (tmp_path / "out").exists()
    code, _, err = run_cli(["calibrate", "--model", str(bundle), "--data", str(tmp_path)], capsys)
    assert code != 0 and "no robot sequence" in err


def test_calibrate_in_place_keeps_the_weights(bundle, suite, tmp_path):
    folder = tmp_path / "model"
    folder.mkdir()
    for f in bundle.iterdir():
        (folder / f.name).write_bytes(f.read_bytes())
    cfg = calibrate(folder, suite)
    assert load_bundle(folder)[0].calibration == cfg.calibration and sorted(cfg.calibration) == ["handheld", "robot"]
    assert (folder / "weights.safetensors").read_bytes() == (bundle / "weights.safetensors").read_bytes()
