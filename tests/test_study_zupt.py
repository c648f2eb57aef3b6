"""The ZUPT study with stand-in estimators of known error registered as the run modes."""
import json

import numpy as np
import pytest
import yaml
from click.testing import CliRunner

from hybrid_tio.app import runner
from hybrid_tio.app.cli import cli
from hybrid_tio.core.estimator import EstimatorOutput
from hybrid_tio.core.config_tree import load_yaml
from hybrid_tio.core.conventions import make_T, so3_exp
from hybrid_tio.core.errors import DataError
from hybrid_tio.core.sensors import CameraSensor, ImuSensor, Radiometry, Sensors
from hybrid_tio.core.trajectory import Trajectory
from hybrid_tio.core.writer import SequenceWriter
from hybrid_tio.eval import study_cache
from hybrid_tio.eval import study_zupt as sz

STILL = [[1.0, 2.0], [3.0, 3.5]]


def _shifted(seq, dx):
    gt = seq.groundtruth
    poses = gt.poses.copy()
    poses[:, 0, 3] += dx
    return Trajectory(gt.stamps_s, poses)


def fake_graph(seq, opts):
    assert opts.oracle in (None, "0.01,0.05")
    enabled = opts.params.get("standstill.enabled", True)
    events = [{"type": "zupt", "t_s": 1.0, "t_end_s": 1.5}, {"type": "zupt", "t_s": 3.0, "t_end_s": 4.0}] if enabled else []
    return EstimatorOutput(_shifted(seq, 0.1 if enabled else 0.3), events=events)


def fake_zupt(seq, opts):
    return EstimatorOutput(_shifted(seq, 0.2 if "smoke" in seq.tags else 0.4))


def fake_imu(seq, opts):
    raise RuntimeError("diverged")


def fake_end2end(seq, opts):
    traj = _shifted(seq, 0.05)
    traj.lost = [(2.0, 2.5)]
    return EstimatorOutput(traj, status="lost")


def _sequence(root, name, condition):
    sensors = Sensors(thermal=CameraSensor(rate_hz=10.0, width=8, height=6, intrinsics=[5.0, 5.0, 4.0, 3.0], radiometry=Radiometry()),
                      imu=ImuSensor(rate_hz=100.0, gyro_noise_density=1e-4, gyro_random_walk=1e-5, accel_noise_density=1e-3, accel_random_walk=1e-4))
    w = SequenceWriter(root, name=name, platform="handheld", sensors=sensors)
    t = 0.5 + 0.1 * np.arange(41)
    w.add_frame("thermal", int(0.5e9), np.full((6, 8), 16000, np.uint16))
    imu_t = np.arange(int(0.4e9), int(4.6e9), 10_000_000, dtype=np.int64)
    w.write_imu("imu", imu_t, np.zeros((len(imu_t), 3)), np.tile([0, 0, 9.80665], (len(imu_t), 1)))
    a = np.linspace(0, 2.0, len(t))
    w.write_groundtruth(Trajectory(t, np.array([make_T(so3_exp([0, 0, x]), [np.cos(x), np.sin(x), 0.0]) for x in a])))
    return w.close(tags=[condition], truth={"condition": condition, "stationary": STILL})


@pytest.fixture
def data(tmp_path, monkeypatch):
    for mode, fn in (("graph", "fake_graph"), ("zupt", "fake_zupt"), ("imu", "fake_imu"), ("end2end", "fake_end2end")):
        monkeypatch.setitem(runner.MODES, mode, f"{__name__}:{fn}")
    monkeypatch.setattr(study_cache, "code_revision", lambda: "rev")
    d = tmp_path / "data"
    _sequence(d / "a", "hall", "benign")
    _sequence(d / "b", "hall_smoke", "smoke")
    return d


def test_interval_scores_known_answers():
    s = sz.interval_scores([(1.0, 1.5), (3.0, 4.0)], [tuple(x) for x in STILL])
    assert s["overlap_s"] == pytest.approx(1.0) and s["precision"] == pytest.approx(2 / 3) and s["recall"] == pytest.approx(2 / 3)
    assert s["f1"] == pytest.approx(2 / 3)
    merged = sz.interval_scores([(0.0, 2.0), (1.0, 3.0)], [(0.0, 3.0)])  # overlapping detections count once
    assert merged["detected_s"] == 3.0 and merged["precision"] == 1.0 and merged["recall"] == 1.0
    none = sz.interval_scores([], [(0.0, 1.0)])
    assert none["precision"] is None and none["recall"] == 0.0 and none["f1"] is None


def test_zupt_study_tables_detection_and_cache(data, tmp_path):
    out = tmp_path / "out"
    res = sz.run_study(data, None, out, sz.ZuptStudyConfig(align="none"))
    md = (out / "zupt.md").read_text()
    assert "| hall (benign) | 0.1000 | 0.3000 | 0.4000 | failed | **0.0500**† |" in md  # a lost run still competes
    assert "| hall_smoke (smoke) | 0.1000 | 0.3000 | 0.2000 | failed | **0.0500**† |" in md
    assert "| benign | 0.1000 | 0.3000 | 0.4000 | n/a | **0.0500** |" in md
    assert res["standstill_detection"]["hall"]["precision"] == pytest.approx(2 / 3)
    assert "| hall | 1.5 | 1.5 | 0.67 | 0.67 | 0.67 |" in md
    assert any("IMU only failed on hall: diverged" in n for n in res["notes"])
    assert (out / "plots" / "traj_hall_smoke.png").stat().st_size > 5000
    assert json.loads((out / "zupt.json").read_text())["runs_reused"] == 0
    assert load_yaml(out / "config.yaml", sz.ZuptStudyConfig) == sz.ZuptStudyConfig(align="none")
    again = sz.run_study(data, None, out, sz.ZuptStudyConfig(align="none"))
    assert again["runs_reused"] == 8  # the two failed imu runs are retried, the rest reused
    smoke_only = sz.run_study(data, None, tmp_path / "o2", sz.ZuptStudyConfig(tag="smoke", plots=False))
    assert smoke_only["table"]["rows"] == ["hall_smoke (smoke)"]
    with pytest.raises(DataError, match="no hand-held sequence tagged 'fog'"):
        sz.run_study(data, None, tmp_path / "o3", sz.ZuptStudyConfig(tag="fog"))


def test_manifest_split_selects_sequences(data, tmp_path):
    (data / "manifest.yaml").write_text(yaml.safe_dump({"splits": {"train": ["a"], "validation": [], "test": ["b"]}}))
    res = sz.run_study(data, None, tmp_path / "o", sz.ZuptStudyConfig(plots=False))
    assert res["table"]["rows"] == ["hall_smoke (smoke)"]
    assert len(sz.run_study(data, None, tmp_path / "o", sz.ZuptStudyConfig(split=None, plots=False))["table"]["rows"]) == 2


def test_cli_study_zupt(data, tmp_path):
    res = CliRunner().invoke(cli, ["study", "zupt", "--data", str(data), "--out", str(tmp_path / "o"), "--no-plots", "--oracle", "0.01,0.05"])
    assert res.exit_code == 0, res.output
    assert "graph measurements: oracle 0.01,0.05" in (tmp_path / "o" / "zupt.md").read_text()
    assert "2 sequences, 10 runs (0 reused)" in res.output
