"""Inference: known-answer conversion to body motions and GTSAM covariances, chaining, errors, fast path."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

from hybrid_tio.app.runner import RunOptions, run
from hybrid_tio.core.config_tree import to_dict
from hybrid_tio.core.conventions import conjugate_relative_pose, gravity_aligned_rotation
from hybrid_tio.core.errors import DataError
from hybrid_tio.core.relpose import is_positive_definite, read_measurements
from hybrid_tio.core.sequence import Sequence
from hybrid_tio.core.trajectory import read_tum
from hybrid_tio.learned.bundle import BundleConfig, save_bundle
from hybrid_tio.learned.covariance import label_cov_to_gtsam
from hybrid_tio.learned.dataset import DataConfig
from hybrid_tio.learned.fast_path import FastModel
from hybrid_tio.learned.inference_config import InferenceConfig
from hybrid_tio.learned.labels import T_from_label
from hybrid_tio.learned.model import build
from hybrid_tio.learned.normalisation import Normalisation
from hybrid_tio.learned.presets import preset
from tests.support.cli import run_cli
from tests.support.models import tiny_model_config
from tests.support.sequences import write_moving_sequence, write_suite

Y0 = np.array([0.05, -0.01, 0.2, 0.01, -0.12, 0.02])
"""The constant label the rigged network outputs."""
LOG_SIGMA = np.array([-3.0, -3.0, -2.0, -5.0, -5.0, -4.0])


def _rig(model, cfg) -> None:
    """Zero the last layer of each head so that the outputs are their biases: t, r = Y0; L = diag(e^LOG_SIGMA)."""
    reg = model.regressor
    with torch.no_grad():
        for head, bias in ((reg.trans, Y0[:3]), (reg.rot, Y0[3:])):
            head[-1].weight.zero_()
            head[-1].bias.copy_(torch.as_tensor(bias))
        reg.cov[-1].weight.zero_()
        frac = (LOG_SIGMA - cfg.log_sigma_min) / (cfg.log_sigma_max - cfg.log_sigma_min)
        b = torch.zeros(21, dtype=torch.float64)
        b[:6] = torch.logit(torch.as_tensor(frac))
        reg.cov[-1].bias.copy_(b)


NORM = Normalisation(16000.0, 400.0, [128.0] * 3, [40.0] * 3, [0.0] * 3 + [0.0, 0.0, 9.8] + [0.013], [0.5] * 6 + [0.01])


@pytest.fixture(scope="module")
def bundle(tmp_path_factory) -> Path:
    cfg = tiny_model_config()
    torch.manual_seed(0)
    model, teacher = build(cfg), build(cfg, teacher=True)
    _rig(model, cfg)
    folder = tmp_path_factory.mktemp("model")
    save_bundle(folder, BundleConfig(model=cfg, data=DataConfig(target_fps=5.0), cov_scale=2.0), model, NORM, teacher)
    return folder


@pytest.fixture(scope="module")
def seq_path(tmp_path_factory) -> Path:
    return write_moving_sequence(tmp_path_factory.mktemp("seq") / "s", seconds=3.0)


def test_end2end_known_answer(bundle, seq_path, tmp_path):
    rec = run("end2end", seq_path, tmp_path, RunOptions(model=bundle, params={"fast": "false"}))
    seq = Sequence.open(seq_path)
    assert rec["status"] == "ok" and rec["frames"] == 15 and rec["stride"] == 3
    traj = read_tum(tmp_path / "trajectory.tum")
    np.testing.assert_allclose(traj.stamps_s, seq.thermal.stamps_ns[::3] / 1e9)
    meas, skipped = read_measurements(tmp_path / "measurements.csv")
    assert not skipped and len(meas) == 14
    T_bc = seq.sensors.thermal.T_body_sensor
    T_cam = T_from_label(Y0)
    want_T = conjugate_relative_pose(T_cam, T_bc)
    want_cov = label_cov_to_gtsam(2.0 * np.diag(np.exp(2 * LOG_SIGMA)), T_cam, Y0[3:], T_bc)
    for m in meas:
        np.testing.assert_allclose(m.T, want_T, atol=2e-6)
        np.testing.assert_allclose(m.cov, want_cov, rtol=1e-4, atol=1e-12)
        assert is_positive_definite(m.cov)
    # the trajectory chains the measurements from the accelerometer's attitude over the first 0.2 s
    t0 = int(seq.thermal.stamps_ns[0])
    R0 = gravity_aligned_rotation(seq.imu_between(t0, t0 + 200_000_000).accel.mean(0))
    np.testing.assert_allclose(traj.poses[0][:3, :3], R0, atol=1e-6)
    np.testing.assert_allclose(traj.poses[0][:3, 3], 0.0)
    P = traj.poses[0]
    for k, m in enumerate(meas):
        P = P @ m.T
        np.testing.assert_allclose(traj.poses[k + 1][:3, 3], P[:3, 3], atol=1e-5)
    assert json.loads((tmp_path / "run.json").read_text())["cov_scale"] == 2.0


def test_stride_override(bundle, seq_path, tmp_path):
    rec = run("end2end", seq_path, tmp_path, RunOptions(model=bundle, params={"stride": "5"}))
    assert rec["stride"] == 5 and rec["frames"] == 9 and rec["pair_rate_hz"] == 3.0


@pytest.mark.parametrize("mode", ["end2end", "vinet"])
def test_run_records_the_inference_config_show_config_prints(mode, bundle, seq_path, tmp_path, capsys):
    """config.yaml and run.json's config are the tree ``--show-config`` prints for the same ``--set``."""
    sets = ["--set", "stride=5", "--set", "fast=false", "--set", "chunk_pairs=4"]
    code, shown, _ = run_cli(["run", "--show-config", mode, *sets], capsys)
    assert code == 0 and "  # Frames between the two images of a pair" in shown
    expected = to_dict(InferenceConfig(fast=False, stride=5, chunk_pairs=4))
    assert yaml.safe_load(shown) == expected
    code, _, _ = run_cli(["run", "--mode", mode, "--model", str(bundle), "--sequence", str(seq_path),
                          "--out", str(tmp_path / "out"), *sets], capsys)
    rec = json.loads((tmp_path / "out" / "run.json").read_text())
    assert code == 0 and rec["stride"] == 5 and rec["frames"] == 9 and rec["fast_path"] is False
    assert yaml.safe_load((tmp_path / "out" / "config.yaml").read_text()) == expected == rec["config"]


def test_chunking_does_not_change_the_estimate(bundle, seq_path, tmp_path):
    """The LSTM state flows across network calls: 1 or 16 pairs per call give the same measurements."""
    for chunk in (1, 16):
        run("end2end", seq_path, tmp_path / str(chunk), RunOptions(model=bundle, params={"fast": "false",
                                                                                          "chunk_pairs": chunk}))
    one, many = (read_measurements(tmp_path / str(c) / "measurements.csv")[0] for c in (1, 16))
    assert len(one) == len(many) == 14
    for a, b in zip(one, many):
        assert (a.t0_ns, a.t1_ns) == (b.t0_ns, b.t1_ns)
        np.testing.assert_allclose(a.T, b.T, atol=1e-6)
        np.testing.assert_allclose(a.cov, b.cov, rtol=1e-5, atol=1e-12)


@pytest.mark.parametrize("mode", ["end2end", "vinet"])
def test_the_network_reads_the_imu_on_the_camera_clock(mode, bundle, seq_path, tmp_path, monkeypatch):
    """``clock.offset`` moves the IMU before the network's windows are cut: the dataset sees the recorded stamps
    less the offset, and run.json and the ``time_offset`` event say what was applied."""
    from hybrid_tio.learned import inference

    seen: list[np.ndarray] = []

    class Recording(inference.PairDataset):
        def __init__(self, seqs, *args, **kwargs):
            seen.append(seqs[0].imu.stamps_ns.copy())
            super().__init__(seqs, *args, **kwargs)

    monkeypatch.setattr(inference, "PairDataset", Recording)
    recorded = Sequence.open(seq_path).imu.stamps_ns
    for offset, out in ((0.25, tmp_path / "shifted"), ("none", tmp_path / "raw")):
        rec = run(mode, seq_path, out, RunOptions(model=bundle, params={"clock.offset": str(offset)}))
        ev = next(e for e in rec["events"] if e["type"] == "time_offset")
        applied = 0.0 if offset == "none" else offset
        assert rec["time_offset_s"] == applied and rec["time_offset_observable"] is None
        assert ev["offset_s"] == applied and ev["mode"] == ("none" if applied == 0 else "fixed")
        np.testing.assert_array_equal(seen[-1], recorded - int(round(applied * 1e9)))


def test_the_default_clock_is_the_shared_image_estimate(bundle, seq_path, tmp_path):
    """``auto`` (the default) asks ``factors.clock`` as every baseline does, and records its verdict."""
    rec = run("end2end", seq_path, tmp_path, RunOptions(model=bundle))
    ev = next(e for e in rec["events"] if e["type"] == "time_offset")
    assert ev["mode"] == "estimate" and ev["source"] == "images"
    assert rec["time_offset_observable"] == ev["observable"]
    assert rec["time_offset_s"] == ev["offset_s"]


def test_unknown_or_bad_inference_setting_is_a_config_error_naming_it(seq_path, tmp_path, capsys):
    for bad, named in (("bogus=1", "bogus"), ("stride=0", "stride"), ("chunk_pairs=0", "chunk_pairs")):
        code, _, err = run_cli(["run", "--mode", "end2end", "--sequence", str(seq_path), "--out", str(tmp_path / "o"),
                                "--set", bad], capsys)
        assert code == 2 and named in err, (bad, err)


def test_vinet_mode_runs_the_teacher(bundle, seq_path, tmp_path):
    rec = run("vinet", seq_path, tmp_path, RunOptions(model=bundle))
    assert rec["status"] == "ok" and len(read_measurements(tmp_path / "measurements.csv")[0]) == 14
    assert rec["cov_scale"] == 1.0  # the bundle's 2.0 was fitted on DeepTIO, not on the teacher


def test_size_mismatch_names_both_sizes(bundle, tmp_path):
    p = write_moving_sequence(tmp_path / "big", seconds=1.0, width=128, height=96, rgb=False)
    with pytest.raises(DataError, match=r"thermal images are 128x96 px but model .* takes 64x48 px"):
        run("end2end", p, tmp_path / "o", RunOptions(model=bundle))
    assert json.loads((tmp_path / "o" / "run.json").read_text())["status"] == "failed"


def test_missing_model_folder_is_a_clear_error(seq_path, tmp_path):
    with pytest.raises(DataError, match="not a model folder"):
        run("end2end", seq_path, tmp_path / "o", RunOptions(model=tmp_path))


def test_fast_path_is_close_to_fp32_on_a_fixed_input():
    cfg = preset("compact")
    torch.manual_seed(0)
    model = build(cfg).eval()
    g = torch.Generator().manual_seed(1)
    th, imu = torch.randn(1, 4, 2, 96, 128, generator=g), torch.randn(1, 4, 20, 7, generator=g)
    with torch.no_grad():
        ref = model(th, imu)
    fast_model = build(cfg)
    fast_model.load_state_dict(model.state_dict())
    fast = FastModel(fast_model)
    out = fast(th, imu)
    for k in ("t", "r", "L"):
        assert out[k].dtype == torch.float32
        rel = float((out[k] - ref[k]).abs().max() / ref[k].abs().max())
        assert rel < 2e-2, (k, rel)
    if fast.bf16:
        assert not torch.equal(out["t"], ref["t"])  # bf16 really ran


def test_evaluate_model_on_a_split(bundle, tmp_path):
    from hybrid_tio.eval.studies.model_eval import evaluate_model

    suite = write_suite(tmp_path / "suite", seconds=2.0)
    res = evaluate_model(bundle, suite, "test", tmp_path / "runs")
    assert [r["name"] for r in res["sequences"]] == ["c"]
    row = res["sequences"][0]
    assert row["frames"] == 10 and res["pooled"]["pairs"] == 9
    assert np.isfinite(row["ate_rmse_m"]) and 0.0 <= row["coverage95"] <= 1.0 and row["anees_over_d"] > 0
    assert (tmp_path / "runs" / "c" / "trajectory.tum").is_file()
    # the rigged network outputs constants: shuffling its frames changes nothing
    assert row["image_dependence"] == pytest.approx(1.0, abs=1e-9)
    assert res["image_dependence"] == pytest.approx(1.0, abs=1e-9)
    assert row["ate_shuffled_m"] == pytest.approx(row["ate_rmse_m"], rel=1e-9)
