"""``run --mode graph`` end to end on a simulated sequence with a 1.5 s camera-IMU offset."""
from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from hybrid_tio.app.runner import RunOptions, run
from hybrid_tio.core.conventions import inv_T, se3_log
from hybrid_tio.core.errors import ConfigError, DataError
from hybrid_tio.core.relpose import read_measurements, write_measurements
from hybrid_tio.core.sequence import Sequence
from hybrid_tio.core.trajectory import interpolate_poses, read_tum
from hybrid_tio.factors.graph_config import graph_config_from_params
from hybrid_tio.sim.config import CameraRigConfig, SimConfig
from hybrid_tio.sim.simulate import simulate_sequence

ORACLE = "0.002,0.005"


@pytest.fixture(scope="module")
def sim_seq(tmp_path_factory):
    cfg = SimConfig(duration_s=10.0, time_offset_imu_s=1.5, seed=3,
                    cameras=CameraRigConfig(width=32, height=24, write_rgb=False))
    return simulate_sequence(cfg, tmp_path_factory.mktemp("sim") / "seq", progress=False)


def _relative_errors(traj_path, seq):
    """Translation errors (m) of consecutive keyframe motions against the ground truth."""
    est = read_tum(traj_path)
    gt = interpolate_poses(seq.groundtruth, est.stamps_s)
    out = []
    for k in range(len(est) - 1):
        d = inv_T(inv_T(est.poses[k]) @ est.poses[k + 1]) @ inv_T(gt[k]) @ gt[k + 1]
        out.append(np.linalg.norm(se3_log(d)[3:]))
    return np.array(out)


def test_run_graph_oracle_writes_outputs_and_estimates_offset(sim_seq, tmp_path):
    rec = run("graph", sim_seq, tmp_path / "out", RunOptions(oracle=ORACLE, seed=1))
    on_disk = json.loads((tmp_path / "out" / "run.json").read_text())
    for key in ("mode", "model", "frames", "keyframes", "wall_s", "status", "events", "time_offset_s"):
        assert key in on_disk
    seq = Sequence.open(sim_seq)
    assert rec["mode"] == "graph" and rec["status"] == "ok" and rec["model"] == "oracle:0.002,0.005"
    assert rec["time_offset_s"] == pytest.approx(seq.truth["time_offset_imu_s"], abs=0.02)
    assert rec["keyframes"] == len(seq.thermal) == len(read_tum(tmp_path / "out" / "trajectory.tum"))
    cov = np.loadtxt(tmp_path / "out" / "covariance.csv", delimiter=",", skiprows=1)
    assert cov.shape == (rec["keyframes"], 1 + 36 + 9)
    P = cov[:, 1:37].reshape(-1, 6, 6)
    assert np.all(np.linalg.eigvalsh(P) > 0) and np.allclose(P, np.swapaxes(P, 1, 2))
    assert np.percentile(_relative_errors(tmp_path / "out" / "trajectory.tum", seq), 95) < 0.01
    types = {e["type"] for e in rec["events"]}
    assert {"time_offset", "zupt", "init"} <= types
    zupt = [e for e in rec["events"] if e["type"] == "zupt"]
    still = seq.truth["stationary"]
    assert any(abs(z["t_s"] - a) < 0.5 and abs(z["t_end_s"] - b) < 0.5 for z in zupt for a, b in still)


def test_imu_rate_output_interpolates_between_keyframes(sim_seq, tmp_path):
    rec = run("graph", sim_seq, tmp_path / "kf", RunOptions(oracle=ORACLE, seed=4))
    run("graph", sim_seq, tmp_path / "imu", RunOptions(oracle=ORACLE, seed=4, imu_rate_output=True))
    kf, dense = read_tum(tmp_path / "kf" / "trajectory.tum"), read_tum(tmp_path / "imu" / "trajectory.tum")
    seq = Sequence.open(sim_seq)
    assert len(dense) > 10 * rec["keyframes"]
    idx = np.searchsorted(dense.stamps_s, kf.stamps_s)
    np.testing.assert_allclose(dense.stamps_s[idx], kf.stamps_s, atol=1e-9)
    np.testing.assert_allclose(dense.positions[idx], kf.positions, atol=2e-6)  # TUM rounding
    # propagated poses stay on the truth between keyframes (after the gauge alignment at the start)
    gt = interpolate_poses(seq.groundtruth, dense.stamps_s)
    W = gt[0] @ inv_T(dense.poses[0])
    err = np.linalg.norm(np.einsum("ij,njk->nik", W, dense.poses)[:, :3, 3] - gt[:, :3, 3], axis=1)
    assert err.max() < 0.1


def test_bad_measurement_rows_become_events_and_are_skipped(sim_seq, tmp_path):
    run("graph", sim_seq, tmp_path / "a", RunOptions(oracle=ORACLE, seed=2))
    meas, _ = read_measurements(tmp_path / "a" / "measurements.csv")
    csv = tmp_path / "m.csv"
    write_measurements(csv, meas)
    lines = csv.read_text().splitlines()
    bad_nan = lines[5].split(",")
    bad_nan[4] = "nan"
    bad_pd = lines[9].split(",")
    bad_pd[8] = "-1.0"  # c00 < 0
    lines[5], lines[9] = ",".join(bad_nan), ",".join(bad_pd)
    csv.write_text("\n".join(lines) + "\n")
    # the true offset, fixed: which windows the shifted IMU covers does not hang on an estimate
    fixed = {"time_offset.mode": "fixed", "time_offset.value_s": 1.5}
    rec = run("graph", sim_seq, tmp_path / "b", RunOptions(measurements=csv, params=fixed))
    skipped = [e for e in rec["events"] if e["type"] == "measurement_skipped"]
    assert len(skipped) == 2 and "NaN" in skipped[0]["message"] and "positive definite" in skipped[1]["message"]
    assert skipped[0]["t_s"] == pytest.approx(meas[4].t0_ns / 1e9)
    assert rec["measurements_used"] == len(meas) - 2


def test_a_keyframe_stride_composes_file_measurements_and_writes_them_as_read(sim_seq, tmp_path):
    run("graph", sim_seq, tmp_path / "a", RunOptions(oracle=ORACLE, seed=2))
    csv = tmp_path / "a" / "measurements.csv"
    meas, _ = read_measurements(csv)
    params = {"time_offset.measurements_imu_free": True}
    one = run("graph", sim_seq, tmp_path / "one", RunOptions(measurements=csv, params=params))
    two = run("graph", sim_seq, tmp_path / "two",
              RunOptions(measurements=csv, params={**params, "smoother.keyframe_stride": 2}))
    assert one["measurements_offered"] == len(meas) and two["measurements_offered"] == (len(meas) + 1) // 2
    assert two["keyframes"] == two["measurements_offered"] + 1 and one["keyframes"] == len(meas) + 1
    assert (tmp_path / "two" / "measurements.csv").read_text() == (tmp_path / "one" / "measurements.csv").read_text()
    assert np.percentile(_relative_errors(tmp_path / "two" / "trajectory.tum", Sequence.open(sim_seq)), 95) < 0.02


def test_missing_thermal_stretch_gives_imu_only_segment(sim_seq, tmp_path):
    seq_dir = tmp_path / "gap"
    shutil.copytree(sim_seq, seq_dir)
    csv = seq_dir / "thermal" / "data.csv"
    lines = csv.read_text().splitlines()
    keep = [ln for i, ln in enumerate(lines) if not (60 <= i < 90)]  # 2 s of frames missing
    csv.write_text("\n".join(keep) + "\n")
    rec = run("graph", seq_dir, tmp_path / "out", RunOptions(oracle=ORACLE))
    types = [e["type"] for e in rec["events"]]
    assert types.count("imu_only") == 1 and types.count("relpose_too_long") == 1
    gap = next(e for e in rec["events"] if e["type"] == "imu_only")
    assert gap["t_end_s"] - gap["t_s"] == pytest.approx(31 / 15, abs=1e-6)
    assert rec["status"] == "ok"


def test_sequence_without_imu_is_a_clear_error(sim_seq, tmp_path):
    seq_dir = tmp_path / "noimu"
    shutil.copytree(sim_seq, seq_dir)
    shutil.rmtree(seq_dir / "imu")
    with pytest.raises(DataError, match=r"imu/data\.csv"):
        run("graph", seq_dir, tmp_path / "out", RunOptions(oracle=ORACLE))


def test_params_override_and_reject_unknown_keys():
    cfg = graph_config_from_params({"smoother.lag_s": 3.0, "relpose.robust": "huber"})
    assert cfg.smoother.lag_s == 3.0 and cfg.relpose.robust == "huber"
    cli = graph_config_from_params({"smoother.lag_s": "3", "relpose.chi2_gate": "null", "nuc.enabled": "false",
                                    "nuc.action": "inflate"})
    assert cli.smoother.lag_s == 3.0 and cli.relpose.chi2_gate is None
    assert cli.nuc.enabled is False and cli.nuc.action == "inflate"
    with pytest.raises(ConfigError, match=r"smoother\.lagg"):
        graph_config_from_params({"smoother.lagg": 3.0})
    with pytest.raises(ConfigError):
        graph_config_from_params({"relpose.robust": "tukey"})


@pytest.fixture(scope="module")
def tiny_bundle(tmp_path_factory):
    """An untrained tiny DeepTIO bundle (the learned tests' helpers), 64x48 input."""
    import torch

    from hybrid_tio.learned.bundle import BundleConfig, save_bundle
    from hybrid_tio.learned.dataset import DataConfig
    from hybrid_tio.learned.model import build
    from hybrid_tio.learned.normalisation import Normalisation
    from tests.support.models import tiny_model_config

    cfg = tiny_model_config()
    torch.manual_seed(0)
    folder = tmp_path_factory.mktemp("model")
    norm = Normalisation(16000.0, 400.0, [128.0] * 3, [40.0] * 3, [0.0] * 3 + [0.0, 0.0, 9.8] + [0.013],
                         [0.5] * 6 + [0.01])
    save_bundle(folder, BundleConfig(model=cfg, data=DataConfig(target_fps=5.0)), build(cfg), norm,
                build(cfg, teacher=True))
    return folder


def test_network_source_feeds_the_graph_and_size_mismatch_is_named(tiny_bundle, tmp_path):
    from tests.support.sequences import write_moving_sequence

    seq_dir = write_moving_sequence(tmp_path / "s", seconds=3.0)
    rec = run("graph", seq_dir, tmp_path / "out", RunOptions(model=tiny_bundle))
    meas, _ = read_measurements(tmp_path / "out" / "measurements.csv")
    assert rec["status"] == "ok" and rec["model"] == str(tiny_bundle) and len(meas) == 14  # 15 Hz at stride 3
    assert rec["keyframes"] >= len(meas) + 1
    small = write_moving_sequence(tmp_path / "small", seconds=1.0, width=32, height=24)
    with pytest.raises(DataError, match=r"32x24.*64x48"):
        run("graph", small, tmp_path / "out2", RunOptions(model=tiny_bundle))
