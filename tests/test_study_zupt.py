"""The ZUPT study: shape similarity known answers, and the study with stand-in estimators of known
error registered as the run modes (plus the real ZUPT INS on a tiny simulated smoke sequence)."""
import json

import numpy as np
import pytest
import yaml
from click.testing import CliRunner

from hybrid_tio.app import runner
from hybrid_tio.app.cli import cli
from hybrid_tio.core.config_tree import load_yaml
from hybrid_tio.core.conventions import make_T, so3_exp
from hybrid_tio.core.errors import ConfigError, DataError
from hybrid_tio.core.estimator import EstimatorOutput
from hybrid_tio.core.events import EventType, event
from hybrid_tio.core.sensors import CameraSensor, ImuSensor, Radiometry, Sensors
from hybrid_tio.core.sequence import Sequence
from hybrid_tio.core.trajectory import Trajectory
from hybrid_tio.core.writer import SequenceWriter
from hybrid_tio.eval import metrics
from hybrid_tio.eval.studies import cache as study_cache
from hybrid_tio.eval.studies import zupt as sz

STILL = [[1.0, 2.0], [3.0, 3.5]]
K = {"graph": 1.1, "graph_nozv": 1.3, "zupt": 0.8}
"""Stand-ins output the ground truth scaled by k about the world origin: sim3 ATE 0, scale 1/k,
se3 ATE |1 - k| x the truth's RMS radius."""
CALLS: list[str] = []


def _scaled(seq, k):
    gt = seq.groundtruth
    poses = gt.poses.copy()
    poses[:, :3, 3] *= k
    return Trajectory(gt.stamps_s, poses)


def fake_graph(seq, opts):
    CALLS.append("graph")
    enabled = opts.params.get("standstill.enabled", True)
    events = [event(EventType.ZUPT, 1.0, 1.5), event(EventType.ZUPT, 3.0, 4.0)] if enabled else []
    return EstimatorOutput(_scaled(seq, K["graph"] if enabled else K["graph_nozv"]), events=events)


def fake_zupt(seq, opts):
    CALLS.append("zupt")
    return EstimatorOutput(_scaled(seq, K["zupt"]))


def fake_end2end(seq, opts):
    CALLS.append("end2end")
    raise FileNotFoundError("model folder models/compact not found")


def fake_vio(seq, opts):
    CALLS.append("vio")
    assert opts.camera == "rgb"
    traj = _scaled(seq, 1.0)
    traj.lost = [(2.0, 2.5)]
    return EstimatorOutput(traj, status="lost")


def fake_imu(seq, opts):
    CALLS.append("imu")
    raise RuntimeError("diverged")


def _sequence(root, name, tags, truth, platform="handheld"):
    sensors = Sensors(thermal=CameraSensor(rate_hz=10.0, width=8, height=6, intrinsics=[5.0, 5.0, 4.0, 3.0],
                                           radiometry=Radiometry()),
                      imu=ImuSensor(rate_hz=100.0, gyro_noise_density=1e-4, gyro_random_walk=1e-5,
                                    accel_noise_density=1e-3, accel_random_walk=1e-4))
    w = SequenceWriter(root, name=name, platform=platform, sensors=sensors)
    t = 0.5 + 0.1 * np.arange(41)
    w.add_frame("thermal", int(0.5e9), np.full((6, 8), 16000, np.uint16))
    imu_t = np.arange(int(0.4e9), int(4.6e9), 10_000_000, dtype=np.int64)
    w.write_imu("imu", imu_t, np.zeros((len(imu_t), 3)), np.tile([0, 0, 9.80665], (len(imu_t), 1)))
    a = np.linspace(0, 2.0, len(t))
    poses = np.array([make_T(so3_exp([0, 0, x]), [np.cos(x), np.sin(x), 0.1 * x]) for x in a])
    w.write_groundtruth(Trajectory(t, poses))
    return w.close(tags=tags, truth=truth)


def _spread(xyz):
    return float(np.sqrt(np.mean(np.sum((xyz - xyz.mean(axis=0)) ** 2, axis=1))))


@pytest.fixture
def data(tmp_path, monkeypatch):
    for mode in ("graph", "zupt", "end2end", "vio", "imu"):
        monkeypatch.setitem(runner.MODES, mode, f"{__name__}:fake_{mode}")
    monkeypatch.setattr(study_cache, "code_revision", lambda: "rev")
    CALLS.clear()
    d = tmp_path / "data"
    _sequence(d / "a", "hall", ["benign"], {"condition": "benign", "stationary": STILL})
    _sequence(d / "b", "hall_smoke", ["simulated"], {"condition": "smoke", "stationary": STILL})  # smoke by truth only
    _sequence(d / "c", "tagged", ["smoke"], {})  # smoke by tag only
    _sequence(d / "d", "robot_smoke", ["smoke"], {"condition": "smoke"}, platform="robot")  # not hand-held
    return d


# --- shape similarity -------------------------------------------------------------------------


def _traj(xyz, t=None):
    xyz = np.asarray(xyz, float)
    t = np.arange(len(xyz), dtype=float) if t is None else t
    return Trajectory(t, np.array([make_T(np.eye(3), p) for p in xyz]))


def _helix(n=60):
    a = np.linspace(0, 3.0, n)
    return np.stack([np.cos(a), np.sin(a), 0.2 * a], axis=1)


def test_shape_similarity_of_itself_is_perfect():
    p = _traj(_helix())
    s = sz.shape_similarity(p, p, 0.01)
    assert s["n_matched"] == 60
    assert s["rms_se3_m"] == pytest.approx(0, abs=1e-12) and s["rms_sim3_m"] == pytest.approx(0, abs=1e-12)
    assert s["similarity"] == pytest.approx(1.0) and s["rigid_similarity"] == pytest.approx(1.0)
    assert s["scale"] == pytest.approx(1.0)


def test_shape_similarity_of_scaled_rotated_shifted_copy():
    x = _helix()
    k, R0 = 0.6, so3_exp([0.3, -0.2, 1.1])
    s = sz.shape_similarity(_traj(x), _traj(k * x @ R0.T + [5.0, -2.0, 1.0]), 0.01)
    assert s["similarity"] == pytest.approx(1.0) and s["disparity"] == pytest.approx(0.0, abs=1e-12)
    assert s["scale"] == pytest.approx(1 / k)
    assert s["rms_se3_m"] == pytest.approx((1 - k) * _spread(x)) and s["rigid_similarity"] == pytest.approx(k)


def test_shape_similarity_of_an_ellipse_against_a_circle():
    """q = diag(a, 1, 1) p on a circle of radius r: s = (a+1)/(a^2+1), RMS^2 = r^2/2 ((1-sa)^2 + (1-s)^2)."""
    r, a = 2.0, 2.0
    ang = 2 * np.pi * np.arange(24) / 24
    p = np.stack([r * np.cos(ang), r * np.sin(ang), np.zeros(24)], axis=1)
    s = sz.shape_similarity(_traj(p), _traj(p * [a, 1, 1]), 0.01)
    scale = (a + 1) / (a**2 + 1)
    rms = np.sqrt(r**2 / 2 * ((1 - scale * a) ** 2 + (1 - scale) ** 2))
    assert s["scale"] == pytest.approx(scale) and s["rms_sim3_m"] == pytest.approx(rms)
    assert s["spread_m"] == pytest.approx(r)
    assert s["similarity"] == pytest.approx(1 - np.sqrt(0.1)) and s["disparity"] == pytest.approx(0.1)


def test_shape_similarity_associates_in_time():
    x = _helix(60)
    t = np.arange(60, dtype=float)
    fine = np.linspace(0, 59, 119)  # twice the rate: every target stamp has an exact partner
    src = _traj(np.stack([np.interp(fine, t, x[:, i]) for i in range(3)], axis=1), fine)
    s = sz.shape_similarity(_traj(x, t), src, 0.01)
    assert s["n_matched"] == 60 and s["similarity"] == pytest.approx(1.0)
    with pytest.raises(metrics.MetricsError, match="time-matched"):
        sz.shape_similarity(_traj(x, t), _traj(x[:2], t[:2]), 0.01)


def test_interval_scores_known_answers():
    s = sz.interval_scores([(1.0, 1.5), (3.0, 4.0)], [tuple(x) for x in STILL])
    assert s["overlap_s"] == pytest.approx(1.0)
    assert s["precision"] == pytest.approx(2 / 3) and s["recall"] == pytest.approx(2 / 3)
    merged = sz.interval_scores([(0.0, 2.0), (1.0, 3.0)], [(0.0, 3.0)])  # overlapping detections count once
    assert merged["detected_s"] == 3.0 and merged["precision"] == 1.0 and merged["recall"] == 1.0
    none = sz.interval_scores([], [(0.0, 1.0)])
    assert none["precision"] is None and none["recall"] == 0.0 and none["f1"] is None


# --- the study ------------------------------------------------------------------------------------


def test_study_tables_shape_failures_and_cache(data, tmp_path, monkeypatch):
    out = tmp_path / "out"
    res = sz.run_study(data, None, out)
    # smoke by truth or tag; hand-held only
    assert [s["sequence"] for s in res["sequences"]] == ["hall_smoke", "tagged"]
    names = ["hybrid-tio graph", "DeepTIO", "ZUPT INS (foot)", "VIO (RGB)"]
    assert all(res["tables"][k]["columns"] == names for k in ("ate_se3_m", "ate_percent", "ate_sim3_m"))

    seq = res["sequences"][0]
    gt = Sequence.open(data / "b").groundtruth
    spread, length = _spread(gt.positions), gt.path_length()
    approx = lambda x: pytest.approx(x, rel=1e-5, abs=1e-5)  # noqa: E731 (trajectory.tum keeps ~6 decimals)
    g, e2e, z, vio = (seq["methods"][n] for n in names)
    assert g["ate_se3_m"] == approx(0.1 * spread) and g["ate_sim3_m"] == approx(0)
    assert g["scale_sim3"] == approx(1 / 1.1) and g["path_length_m"] == approx(length)
    assert g["ate_percent"] == approx(100 * 0.1 * spread / length)
    assert z["ate_se3_m"] == approx(0.2 * spread) and z["scale_sim3"] == approx(1.25)
    assert e2e["status"] == "failed" and "models/compact not found" in e2e["error"]
    assert vio["status"] == "lost" and vio["ate_se3_m"] == approx(0)

    shape = seq["shape"]  # the ZUPT track (0.8 x truth) aligned onto each trajectory
    graph = shape["hybrid-tio graph"]
    assert graph["similarity"] == approx(1.0) and graph["scale"] == approx(1.1 / 0.8)
    assert shape["hybrid-tio graph"]["rigid_similarity"] == approx(0.8 / 1.1)
    assert shape["ground truth"]["rigid_similarity"] == approx(0.8)
    assert shape["DeepTIO"]["status"] == "n/a" and "failed" in shape["DeepTIO"]["error"]
    assert seq["standstill_detection"]["precision"] == approx(2 / 3)

    md = (out / "zupt.md").read_text()
    row = f"| hall_smoke (smoke) | {0.1 * spread:.4f} | failed | {0.2 * spread:.4f} | **0.0000**† |"
    assert row in md
    ate_pct = [f"{100 * k * spread / length:.2f}" for k in (0.1, 0.2)]
    assert f"| ATE (% of distance) | {ate_pct[0]} | failed | {ate_pct[1]} | 0.00† |" in md
    assert "| sim3 scale | 0.909 | failed | 1.250 | 1.000† |" in md
    assert "- DeepTIO on hall_smoke: failed — FileNotFoundError: model folder models/compact not found" in md
    assert "similarity = 1 - RMS sim3 / spread" in md and "foot" in md.split("## Caveats")[1]
    assert (out / "plots" / "traj_hall_smoke.png").stat().st_size > 5000
    on_disk = json.loads((out / "zupt.json").read_text())
    assert on_disk["runs_total"] == 8 and on_disk["runs_reused"] == 0
    assert load_yaml(out / "config.yaml", sz.ZuptStudyConfig) == sz.ZuptStudyConfig()

    CALLS.clear()
    again = sz.run_study(data, None, out)
    assert again["runs_reused"] == 6 and CALLS == ["end2end", "end2end"]  # only the failed runs are retried
    assert again["sequences"][0]["methods"]["hybrid-tio graph"] == g
    monkeypatch.setattr(study_cache, "code_revision", lambda: "rev2")
    assert sz.run_study(data, None, out, sz.ZuptStudyConfig(plots=False))["runs_reused"] == 0  # a code edit reruns


def test_benign_contrast_and_extra_columns(data, tmp_path):
    res = sz.run_study(data, None, tmp_path / "o",
                       sz.ZuptStudyConfig(conditions=["smoke", "benign"], extras=True, plots=False))
    assert res["tables"]["ate_se3_m"]["rows"] == ["hall (benign)", "hall_smoke (smoke)", "tagged (smoke)"]
    assert res["tables"]["ate_se3_m"]["columns"][-2:] == ["graph, no standstill", "IMU only"]
    m = res["sequences"][0]["methods"]
    assert m["IMU only"]["status"] == "failed" and "diverged" in m["IMU only"]["error"]
    assert m["graph, no standstill"]["scale_sim3"] == pytest.approx(1 / 1.3)
    assert "| hall (benign) |" in (tmp_path / "o" / "zupt.md").read_text()
    with pytest.raises(ConfigError, match="repeated"):
        sz.ZuptStudyConfig(methods=sz.default_methods() + [sz.MethodSpec("DeepTIO", "end2end")]).all_methods()


def test_manifest_splits_select_smoke_sequences(data, tmp_path):
    (data / "manifest.yaml").write_text(yaml.safe_dump({"splits": {"train": ["a", "b"], "validation": ["a"],
                                                                   "test": ["c", "d"]}}))
    res = sz.run_study(data, None, tmp_path / "o", sz.ZuptStudyConfig(plots=False))
    assert [s["sequence"] for s in res["sequences"]] == ["hall_smoke", "tagged"]
    test = sz.run_study(data, None, tmp_path / "o", sz.ZuptStudyConfig(split="test", plots=False))
    assert [s["sequence"] for s in test["sequences"]] == ["tagged"]
    with pytest.raises(DataError, match="no hand-held sequence in condition smoke of split 'val'"):
        sz.run_study(data, None, tmp_path / "o", sz.ZuptStudyConfig(split="val"))
    with pytest.raises(DataError, match="no split 'dev'"):
        sz.run_study(data, None, tmp_path / "o", sz.ZuptStudyConfig(split="dev"))


def test_cli_study_zupt(data, tmp_path):
    res = CliRunner().invoke(cli, ["study", "zupt", "--data", str(data), "--out", str(tmp_path / "o"), "--no-plots",
                                   "--with-benign", "--oracle", "0.01,0.05"])
    assert res.exit_code == 0, res.output
    assert "graph measurements: oracle 0.01,0.05" in (tmp_path / "o" / "zupt.md").read_text().lower()
    assert "3 sequences, 12 runs (0 reused, 3 failed)" in res.output


def test_real_zupt_ins_on_simulated_smoke(tmp_path, monkeypatch):
    """The real ZUPT INS on a tiny simulated smoke walk: selected by its truth condition, scored against the
    body truth and against the foot truth (the foot-to-body offset shows as the difference)."""
    from hybrid_tio.sim.config import CameraRigConfig, SimConfig
    from hybrid_tio.sim.simulate import simulate_sequence

    for mode in ("graph", "end2end", "vio"):
        monkeypatch.setitem(runner.MODES, mode, f"{__name__}:fake_{mode}")
    cfg = SimConfig(duration_s=8.0, seed=4, condition="smoke",
                    cameras=CameraRigConfig(width=32, height=24, thermal_rate_hz=4.0, write_rgb=False))
    simulate_sequence(cfg, tmp_path / "data" / "walk", progress=False)
    simulate_sequence(SimConfig(duration_s=2.0, seed=4, cameras=cfg.cameras), tmp_path / "data" / "benign",
                      progress=False)
    res = sz.run_study(tmp_path / "data", None, tmp_path / "o")
    (seq,) = res["sequences"]
    z = seq["methods"]["ZUPT INS (foot)"]
    assert seq["condition"] == "smoke" and z["status"] == "ok" and z["path_length_m"] > 2.0
    assert seq["zupt_vs_foot_truth"]["ate_se3_m"] < z["ate_se3_m"] < 0.5
    shape = seq["shape"]
    assert 0.5 < shape["ground truth"]["similarity"] < 1.0  # the foot swings around the body's path
    # 1.1 x truth: same shape
    assert shape["hybrid-tio graph"]["similarity"] == pytest.approx(shape["ground truth"]["similarity"], rel=1e-4)
    assert (tmp_path / "o" / seq["plot"]).stat().st_size > 5000
