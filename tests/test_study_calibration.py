"""The calibration study end to end, with stand-in estimators of known miscalibration registered as
the end2end and graph modes: an overconfident-by-2 covariance is detected, recalibrated on the
validation split and fixed on the test split; reruns reuse the cached runs."""
import json
import zlib
from pathlib import Path

import numpy as np
import pytest
import yaml
from click.testing import CliRunner

from hybrid_tio.app import runner
from hybrid_tio.app.cli import cli
from hybrid_tio.core.config_tree import load_yaml
from hybrid_tio.core.conventions import make_T, se3_exp, so3_exp
from hybrid_tio.core.estimator import EstimatorOutput
from hybrid_tio.core.relpose import RelativePose, read_measurements
from hybrid_tio.core.sensors import CameraSensor, ImuSensor, Radiometry, Sensors
from hybrid_tio.core.trajectory import Trajectory
from hybrid_tio.core.writer import SequenceWriter
from hybrid_tio.eval import calibration as cal
from hybrid_tio.eval.studies import cache as study_cache
from hybrid_tio.eval.studies import calibration as sc

SIGMA = np.diag([0.01, 0.01, 0.02, 0.05, 0.05, 0.02]) ** 2
"""Covariance the stand-in network reports; its errors are drawn from 2 * SIGMA."""
CALLS = {"end2end": 0, "graph": 0}


def _draw(rng, cov, n):
    return rng.normal(size=(n, 6)) @ np.linalg.cholesky(cov).T


def fake_end2end(seq, opts):
    CALLS["end2end"] += 1
    return EstimatorOutput(seq.groundtruth, measurements=_fake_measurements(seq))


ERROR_SCALE = {"handheld": 2.0, "robot": 0.5}
"""The stand-in network's error covariance over its reported one, per platform: overconfident on foot,
conservative on wheels."""


def _fake_measurements(seq):
    rng = np.random.default_rng(zlib.crc32(seq.name.encode()))
    gt = seq.groundtruth
    t_ns = np.round(gt.stamps_s * 1e9).astype(np.int64)
    meas = []
    for k, xi in enumerate(_draw(rng, ERROR_SCALE[seq.platform] * SIGMA, len(gt) - 1)):
        T = np.linalg.inv(gt.poses[k]) @ gt.poses[k + 1] @ np.linalg.inv(se3_exp(xi))
        meas.append(RelativePose(int(t_ns[k]), int(t_ns[k + 1]), T, SIGMA))
        if k + 2 < len(gt):  # overlapping two-frame pairs: must not enter the ANEES
            meas.append(RelativePose(int(t_ns[k]), int(t_ns[k + 2]), np.linalg.inv(gt.poses[k]) @ gt.poses[k + 2],
                                     SIGMA))
    return meas


def fake_graph(seq, opts):
    CALLS["graph"] += 1
    meas = read_measurements(opts.measurements)[0] if opts.oracle is None else _fake_measurements(seq)
    P = np.mean([m.cov for m in meas], axis=0)
    gt = seq.groundtruth
    rng = np.random.default_rng(1)
    xi = _draw(rng, 2 * SIGMA, len(gt))
    xi[0] = 0.0  # the first keyframe fixes the gauge exactly
    poses = np.array([T @ np.linalg.inv(se3_exp(x)) for T, x in zip(gt.poses, xi)])
    est = Trajectory(gt.stamps_s, poses)
    return EstimatorOutput(est, measurements=meas,
                           keyframe_covariances=(gt.stamps_s, np.repeat(P[None], len(gt), 0),
                                                 np.repeat(np.eye(3)[None], len(gt), 0)))


def _sequence(root, name, tags, platform="handheld"):
    sensors = Sensors(thermal=CameraSensor(rate_hz=20.0, width=8, height=6, intrinsics=[5.0, 5.0, 4.0, 3.0],
                                           radiometry=Radiometry()),
                      imu=ImuSensor(rate_hz=100.0, gyro_noise_density=1e-4, gyro_random_walk=1e-5,
                                    accel_noise_density=1e-3, accel_random_walk=1e-4))
    w = SequenceWriter(root, name=name, platform=platform, sensors=sensors)
    t = 1.0 + 0.05 * np.arange(101)
    for ti in t[:2]:
        w.add_frame("thermal", int(round(ti * 1e9)), np.full((6, 8), 16000, np.uint16))
    imu_t = np.arange(int(0.9e9), int(6.2e9), 10_000_000, dtype=np.int64)
    w.write_imu("imu", imu_t, np.zeros((len(imu_t), 3)), np.tile([0, 0, 9.80665], (len(imu_t), 1)))
    a = np.linspace(0, 2.5, len(t))
    poses = np.array([make_T(so3_exp([0.1 * np.sin(x), 0, x]), [np.cos(x), np.sin(x), 0.1 * x]) for x in a])
    w.write_groundtruth(Trajectory(t, poses))
    return w.close(tags=tags)


@pytest.fixture
def data(tmp_path, monkeypatch):
    monkeypatch.setitem(runner.MODES, "end2end", f"{__name__}:fake_end2end")
    monkeypatch.setitem(runner.MODES, "graph", f"{__name__}:fake_graph")
    d = tmp_path / "data"
    _sequence(d / "val" / "v1", "v1", [])
    _sequence(d / "val" / "v2", "v2", [])
    _sequence(d / "test" / "t1", "t1", [])
    _sequence(d / "other" / "t2", "t2", ["test"])
    _sequence(d / "train" / "x", "x", [])  # in neither split: ignored
    return d


def test_study_detects_fixes_and_caches(data, tmp_path, monkeypatch):
    # Other people edit the code while this runs: pin the revision, then change it on purpose.
    monkeypatch.setattr(study_cache, "code_revision", lambda: "rev1")
    out = tmp_path / "out"
    CALLS.update(end2end=0, graph=0)
    res = sc.run_study(data, None, out)
    m = res["measurements"]
    assert [Path(p).name for p in res["splits"]["test"]] == ["t2", "t1"]  # by tag and by folder
    assert [Path(p).name for p in res["splits"]["val"]] == ["v1", "v2"]
    assert m["counts"]["v1"] == {"all": 199, "independent": 100, "skipped_rows": 0}
    assert 1.7 < m["test_raw"]["anees_over_d"] < 2.3 and not m["goal"]["raw"]["met"]
    assert m["test_raw"]["coverage"]["0.95"] < 0.85
    assert 1.7 < m["fits"]["scale"]["params"][0] < 2.3
    fixed = m["test_recalibrated"]["scale"]
    assert m["goal"]["scale"]["met"] and 0.8 <= fixed["anees_over_d"] <= 1.25
    assert fixed["miscalibration_area"] < m["test_raw"]["miscalibration_area"]
    for k in ("per_axis", "log_affine"):
        assert 0.8 < m["test_recalibrated"][k]["anees_over_d"] < 1.25
    # Fused state: the graph stand-in reports the mean measurement covariance, its errors follow 2 * SIGMA.
    for name in ("t1", "t2"):
        f = res["fused"][name]
        assert f["raw"]["n"] == 101 and 1.6 < f["raw"]["pose"]["anees_over_d"] < 2.4
        assert 0.75 < f["scale"]["pose"]["anees_over_d"] < 1.3
    md = (out / "calibration.md").read_text()
    assert "**Goal (scale, test split): met.**" in md and "## Caveats" in md and "| t1 | raw | 101 |" in md
    assert sc.KEYFRAMES_CORRELATED in md and "(plots/fused_nees_t1_raw_rot.png)" in md
    for png in ("reliability_test.png", "z_test_raw.png", "z_test_scale.png", "fused_nees_t1_raw.png",
                "fused_nees_t2_scale.png", "fused_nees_t1_raw_rot.png", "fused_nees_t2_scale_pos.png"):
        assert (out / "plots" / png).stat().st_size > 5000
    assert json.loads((out / "calibration.json").read_text())["runs_reused"] == 0
    assert load_yaml(out / "config.yaml", sc.CalibrationStudyConfig) == sc.CalibrationStudyConfig()
    assert CALLS == {"end2end": 4, "graph": 4}
    # A rerun with the same inputs reuses every run and gives the same numbers.
    res2 = sc.run_study(data, None, out, sc.CalibrationStudyConfig(plots=False))
    assert CALLS == {"end2end": 4, "graph": 4} and res2["runs_reused"] == 8
    assert res2["measurements"]["test_recalibrated"] == m["test_recalibrated"]
    # New code: every run is redone.
    monkeypatch.setattr(study_cache, "code_revision", lambda: "rev2")
    assert sc.run_study(data, None, out, sc.CalibrationStudyConfig(fused=False, plots=False))["runs_reused"] == 0
    assert CALLS == {"end2end": 8, "graph": 4}


def test_each_platform_gets_its_own_fit_where_one_pooled_scale_fits_neither(data, tmp_path, monkeypatch):
    """Hand-held errors are 2x the reported covariance, robot ones 0.5x: the pooled scale (about 1.25) leaves
    both off, the scale fitted on each platform's own validation sequence puts both on target."""
    monkeypatch.setattr(study_cache, "code_revision", lambda: "rev1")
    _sequence(data / "val" / "r1", "r1", [], platform="robot")
    _sequence(data / "test" / "r2", "r2", [], platform="robot")
    out = tmp_path / "out"
    res = sc.run_study(data, None, out, sc.CalibrationStudyConfig(fused=False))
    rows = res["measurements"]["per_platform"]
    assert sorted(rows) == ["handheld", "robot"]
    assert rows["handheld"]["test_raw"]["n"] == 200 and rows["robot"]["test_raw"]["n"] == 100
    for platform, want in (("handheld", 2.0), ("robot", 0.5)):
        row = rows[platform]
        assert row["fit"]["params"][0] == pytest.approx(want, rel=0.2)
        assert row["test_raw"]["anees_over_d"] == pytest.approx(want, rel=0.2)
        assert row["goal"]["met"] and 0.8 <= row["test_recalibrated"]["anees_over_d"] <= 1.25
        lo, hi = row["test_recalibrated"]["anees_bounds"]
        assert lo < 6 < hi
    md = (out / "calibration.md").read_text()
    assert "## Per platform" in md and "- **robot: goal met**" in md and "| robot, test, raw | 100 |" in md
    for png in ("reliability_handheld.png", "reliability_robot.png", "z_robot_raw.png", "z_robot_scale.png"):
        assert (out / "plots" / png).stat().st_size > 5000


def test_a_platform_missing_from_validation_gets_no_fit(data, tmp_path, monkeypatch):
    monkeypatch.setattr(study_cache, "code_revision", lambda: "rev1")
    _sequence(data / "test" / "r2", "r2", [], platform="robot")
    res = sc.run_study(data, None, tmp_path / "o", sc.CalibrationStudyConfig(fused=False, plots=False))
    row = res["measurements"]["per_platform"]["robot"]
    assert row["fit"] is None and row["test_recalibrated"] is None and not row["goal"]["met"]
    assert "**robot: no fit**" in (tmp_path / "o" / "calibration.md").read_text()


GRAPH_PARAMS: list[dict] = []
"""The ``--set`` params of every graph run of ``recording_graph``."""


def calibrated_end2end(seq, opts):
    """``fake_end2end`` whose run records a graph_scale of 4, as a calibrated model's does."""
    out = fake_end2end(seq, opts)
    out.info["cov_calibration"] = {"platform": seq.platform, "scale": 1.0, "graph_scale": 4.0, "source": "platform"}
    return out


def recording_graph(seq, opts):
    GRAPH_PARAMS.append(dict(opts.params))
    return fake_graph(seq, opts)


def test_the_fused_runs_inflate_the_network_factors_as_graph_mode_does(data, tmp_path, monkeypatch):
    """The network's source run records the model's graph_scale for the platform; the study's graph runs on its
    measurements file get it as relpose.cov_scale, as ``run --mode graph`` applies it to the network."""
    monkeypatch.setattr(study_cache, "code_revision", lambda: "rev-inflation")
    monkeypatch.setitem(runner.MODES, "end2end", f"{__name__}:calibrated_end2end")
    monkeypatch.setitem(runner.MODES, "graph", f"{__name__}:recording_graph")
    GRAPH_PARAMS.clear()
    sc.run_study(data, None, tmp_path / "o", sc.CalibrationStudyConfig(plots=False))
    assert GRAPH_PARAMS == [{"relpose.cov_scale": 4.0}] * 4


def test_oracle_source_runs_the_graph(data, tmp_path, monkeypatch):
    monkeypatch.setattr(study_cache, "code_revision", lambda: "rev1")
    CALLS.update(end2end=0, graph=0)
    res = sc.run_study(data, None, tmp_path / "o",
                       sc.CalibrationStudyConfig(oracle="0.01,0.05", fused=False, plots=False))
    assert CALLS == {"end2end": 0, "graph": 4}
    assert 1.7 < res["measurements"]["test_raw"]["anees_over_d"] < 2.3
    assert "Measurements: oracle (0.01,0.05)" in (tmp_path / "o" / "calibration.md").read_text()


def test_split_errors(tmp_path, data):
    with pytest.raises(Exception, match="no sequence tagged or placed under 'holdout'"):
        sc.split_sequences(data, sc.CalibrationStudyConfig(test_split="holdout"))
    with pytest.raises(Exception, match="both the validation and the test split"):
        sc.split_sequences(data, sc.CalibrationStudyConfig(val_split="val", test_split="v1"))


def test_splits_from_a_suite_manifest(data):
    splits = {"train": ["train/x"], "validation": ["val/v2"], "test": ["test/t1", "val/v1"]}
    (data / "manifest.yaml").write_text(yaml.safe_dump({"splits": splits}))
    sp = sc.split_sequences(data, sc.CalibrationStudyConfig())
    assert sp == {"val": [data / "val" / "v2"], "test": [data / "test" / "t1", data / "val" / "v1"]}
    with pytest.raises(Exception, match="no split 'holdout'"):
        sc.split_sequences(data, sc.CalibrationStudyConfig(test_split="holdout"))


def test_analyze_never_fits_on_test():
    rng = np.random.default_rng(0)
    covs = np.repeat(SIGMA[None], 300, 0)
    iv = np.stack([np.arange(300), np.arange(1, 301)], 1)
    val = sc.SequenceSamples("v", _draw(rng, SIGMA, 300), covs, iv, np.arange(300), "handheld")
    test = sc.SequenceSamples("t", _draw(rng, 4 * SIGMA, 300), covs, iv, np.arange(300), "handheld")
    res, fits = sc.analyze([val], [test], sc.CalibrationStudyConfig(kinds=["scale"]))
    assert fits["scale"].params[0] == pytest.approx(cal.nees(val.errors, covs).mean() / 6)
    assert 0.85 < fits["scale"].params[0] < 1.15  # fitted on the calibrated validation split ...
    assert res["test_recalibrated"]["scale"]["anees_over_d"] > 3.0  # ... so the shifted test split stays off
    assert not res["goal"]["scale"]["met"]


def test_cli_study_calibration(data, tmp_path):
    res = CliRunner().invoke(cli, ["study", "calibration", "--data", str(data), "--out", str(tmp_path / "o"),
                                   "--no-fused", "--no-plots"])
    assert res.exit_code == 0, res.output
    assert "goal met" in res.output and (tmp_path / "o" / "calibration.md").is_file()


def register_fake_modes() -> None:
    """Ray worker setup hook: the stand-in estimators, as the ``data`` fixture registers them here."""
    runner.MODES.update(end2end=f"{__name__}:fake_end2end", graph=f"{__name__}:fake_graph")


def test_study_on_ray_gives_the_local_result(data, tmp_path, ray_local):
    from hybrid_tio.app.executor import RayExecutor

    cfg = sc.CalibrationStudyConfig(plots=False)
    local = sc.run_study(data, None, tmp_path / "local", cfg)
    ray_local({"worker_process_setup_hook": f"{__name__}.register_fake_modes",
               "env_vars": {"PYTHONPATH": str(Path(__file__).resolve().parents[1])}})  # finds tests/
    with RayExecutor() as ex:
        on_ray = sc.run_study(data, None, tmp_path / "ray", cfg, executor=ex)
    assert on_ray["measurements"] == local["measurements"] and on_ray["fused"] == local["fused"]
    assert list(on_ray["fused"]) == ["t2", "t1"] and on_ray["notes"] == local["notes"] == []
    for name in ("t1", "t2"):
        assert (tmp_path / "ray" / "runs" / "test" / name / "source" / "measurements.csv").read_bytes() == (
            tmp_path / "local" / "runs" / "test" / name / "source" / "measurements.csv").read_bytes()
