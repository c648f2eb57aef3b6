"""The benchmark scripts run on the project's own data layout: a suite is read through its manifest."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from tests.support.sequences import write_tiny_sequence

ROOT = Path(__file__).resolve().parents[1]


def test_bench_baselines_runs_the_manifest_split_of_a_suite(tmp_path):
    suite = tmp_path / "suite"
    for name in ("tr_a", "te_b"):
        yml = write_tiny_sequence(suite / name) / "sequence.yaml"
        yml.write_text(yml.read_text().replace("name: tiny", f"name: {name}"))
    (suite / "manifest.yaml").write_text(yaml.safe_dump({"splits": {"train": ["tr_a"], "val": [], "test": ["te_b"]}}))
    proc = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "bench_baselines.py"), "--suite", str(suite),
                           "--out", str(tmp_path / "out")], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    rows = json.loads((tmp_path / "out" / "results.json").read_text())
    assert {r["sequence"] for r in rows} == {"te_b"} and {r["mode"] for r in rows} == {"imu", "vio_thermal"}
    assert sorted(p.name for p in (tmp_path / "out" / "runs" / "te_b").iterdir()) == ["imu", "vio_thermal"]


def test_model_card_prints_the_measured_tables_and_nothing_else(tmp_path):
    import torch

    from hybrid_tio.learned.bundle import BundleConfig, PlatformCalibration, save_bundle
    from hybrid_tio.learned.model import build
    from hybrid_tio.learned.normalisation import Normalisation
    from tests.support.models import tiny_model_config

    cfg = tiny_model_config()
    torch.manual_seed(0)
    bundle = BundleConfig(model=cfg, cov_scale=0.5, calibration={
        "robot": PlatformCalibration(scale=0.25, pairs=9, sequences=["rb"], graph_scale=8.0,
                                     graph_ate_m={"1": [0.2], "8": [0.1]}),
        "handheld": PlatformCalibration(scale=1.5, pairs=7, sequences=["hh"], criterion="goals",
                                        axis_sigma=[0.25, 0.2, 0.2, 0.5, 1.0, 0.55])})
    save_bundle(tmp_path / "m", bundle, build(cfg),
                Normalisation(0.0, 1.0, [0.0] * 3, [1.0] * 3, [0.0] * 7, [1.0] * 7, "highpass"))
    run = tmp_path / "run"
    run.mkdir()
    (run / "git_revision.txt").write_text("abc1234\n")
    (run / "metrics.csv").write_text("stage,epoch,lr,train_loss,zero_flow_loss,wall_s,val_t_rmse_m,val_r_rmse_deg,"
                                     "pairs_per_s,val_shuffled_thermal_t_ratio,val_shuffled_thermal_r_ratio\n"
                                     "flow,0,0.001,2.0,2.1,30,,,,,\nflow,1,0.001,1.5,2.1,50,,,,,\n"
                                     "odometry,0,0.001,0.01,,20,0.03,1.5,100,,\n"
                                     "odometry,1,0.001,0.005,,22,0.02,1.2,110,1.25,1.0625\n")
    seq = {"name": "rb", "frames": 10, "path_length_m": 20.0, "ate_rmse_m": 0.5, "ate_shuffled_m": 1.5,
           "rpe_trans_m": 0.1, "rpe_rot_deg": 2.0, "anees_over_d": 1.1, "coverage95": 0.9}
    (tmp_path / "val.json").write_text(json.dumps({"split": "val", "sequences": [seq], "image_dependence": 3.0,
                                                   "pooled": {"pairs": 9, "anees_over_d": 1.1, "coverage95": 0.9}}))
    proc = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "model_card.py"), "--model", str(tmp_path / "m"),
                           "--run", str(run), "--bench-val", str(tmp_path / "val.json"), "--out",
                           str(tmp_path / "CARD.md")], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    card = (tmp_path / "CARD.md").read_text()
    assert "`abc1234`" in card and "normalisation `highpass`" in card
    assert "| flow | 2 | 50 |" in card and "| odometry | 2 | 42 |" in card  # flow: since the stage began
    assert "Training wall time, all stages: 1.5 min" in card
    assert "| robot | - | 0.2500 | anees | 9 | rb | 8 | 1: 0.200; 8: 0.100 |" in card
    assert "| handheld | 0.25 0.2 0.2 0.5 1 0.55 | 1.5000 | goals | 7 | hh | 1 |  |" in card
    assert "| rb | 10 | 20.0 | 0.500 | 2.5 % | 1.500 |" in card and "image dependence" in card
    assert "| odometry | 2 | 0.02 | 1.2 | 1.250 | 1.062 |" in card  # the one epoch with a check, 1-based
    assert "imu_skip False |" in card
    assert "Test split" not in card and "sensitivity" not in card.lower()  # no input, no section
    # a recalibration of the same weights without the run folder: the earlier card's training part, verbatim
    base = [sys.executable, str(ROOT / "benchmarks" / "model_card.py"), "--model", str(tmp_path / "m")]
    proc = subprocess.run([*base, "--training-from", str(tmp_path / "CARD.md"), "--out", str(tmp_path / "CARD2.md")],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    again = (tmp_path / "CARD2.md").read_text()
    assert "`abc1234`" in again and "| flow | 2 | 50 |" in again and "Training wall time, all stages: 1.5 min" in again
    assert again.index("## Training") < again.index("## Covariance calibration")
    proc = subprocess.run([*base, "--training-from", str(tmp_path / "val.json"), "--out", str(tmp_path / "C3.md")],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2 and "no training revision row" in proc.stderr and not (tmp_path / "C3.md").exists()


def _bench_module(name: str):
    """A benchmark script imported as a module (``benchmarks/`` is not a package)."""
    import importlib.util

    spec = importlib.util.spec_from_file_location(name, ROOT / "benchmarks" / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_recalibration_families_recover_a_known_miscalibration():
    """Errors drawn from 4 C with C of varied size: scale and coverage fits find s = 4, per_axis a log std
    multiplier of ln 2 on every axis, log_affine alpha = 1 and exp(beta) = 4; after each the fitted set is
    consistent."""
    import numpy as np

    mod = _bench_module("recalibration_families")

    rng = np.random.default_rng(0)
    n = 20000
    sig = np.exp(rng.uniform(-3, 0, (n, 6)))
    c = np.einsum("ni,ij->nij", sig**2, np.eye(6))
    e = 2.0 * sig * rng.standard_normal((n, 6))
    fams = mod.fit_families(e, c)
    assert sorted(fams) == ["coverage", "log_affine", "per_axis", "scale"]
    assert abs(fams["scale"].params[0] - 4.0) < 0.1 and abs(fams["coverage"].params[0] - 4.0) < 0.2
    np.testing.assert_allclose(fams["per_axis"].params, np.log(2.0), atol=0.02)
    alpha, beta = fams["log_affine"].params
    assert abs(alpha - 1.0) < 0.02 and abs(np.exp(beta) - 4.0) < 0.3
    for recal in fams.values():
        row = mod.score(e, recal.apply(c))
        assert 0.95 < row["anees_over_d"] < 1.05 and 0.94 < row["coverage95"] < 0.96


def test_time_offset_agreement_edge_is_the_smallest_gap_that_refuses_every_wrong_confirmation():
    """Four paired robot rows: one the wheel thresholds accept alone; one weak, confirmed and right (gap 2 per
    window); one weak, confirmed and a 1.19 s alias (gap 0.5); one the images contradict. The edge is 0.75, the
    first grid step above the alias's gap."""
    from hybrid_tio.factors.graph_config import TimeOffsetConfig

    mod = _bench_module("time_offset_thresholds")

    def row(turning, per_window, offset, images, error):
        return {"inside": True, "turning": turning, "windows": 400, "per_window": per_window,
                "separation": 400 * per_window, "found_s": offset, "images_inside": True, "images_found_s": images,
                "error_s": error}

    rows = [row(50, 9.0, 1.2, 1.5, 0.001), row(10, 2.0, 1.2, 1.21, 0.002), row(0, 0.5, 2.39, 2.40, 1.19),
            row(0, 2.0, 0.9, 1.0, -0.3)]
    cfg = TimeOffsetConfig()
    assert mod.agreed(rows, cfg, 0.0).tolist() == [False, True, True, False]  # 1.5 vs 1.2 and 1.0 vs 0.9 disagree
    assert mod.choose_agreement(rows, cfg, 0.035) == 0.75
    assert mod.agreed(rows, cfg, 0.75).tolist() == [False, True, False, False]


def test_leave_one_out_scores_each_sequence_with_the_others_fit():
    """Fold A's errors come from C, fold B's from 9 C: A held out is scored at s = 9 (ANEES/6 1/9), B at s = 1
    (ANEES/6 9), pooled (1/9 + 9) / 2; two folds alike give 1."""
    import numpy as np

    mod = _bench_module("recalibration_families")
    rng = np.random.default_rng(1)
    n = 40000
    c = np.tile(np.diag([1e-4, 1e-4, 4e-4, 1e-2, 1e-2, 4e-2]), (n, 1, 1))
    unit = rng.standard_normal((2, n, 6)) * np.sqrt(np.diag(c[0]))
    apart = mod.held_out([(unit[0], c), (3.0 * unit[1], c)])
    assert abs(apart["scale"]["anees_over_d"] - (1 / 9 + 9) / 2) < 0.1
    alike = mod.held_out([(2.0 * unit[0], c), (2.0 * unit[1], c)])
    assert abs(alike["scale"]["anees_over_d"] - 1.0) < 0.02 and abs(alike["coverage"]["coverage95"] - 0.95) < 0.005


def test_foot_stride_errors_recover_a_known_heading_drift(tmp_path, monkeypatch):
    """A stand-in ZUPT-INS whose stance-to-stance displacements are the truth's turned by a heading that drifts at
    0.2 deg/s: the benchmark finds that drift, and no per-stride error once the displacements are turned back; the
    filter's attitude turns with that frame, and the true heading's rate between stances is the drift."""
    import numpy as np

    from hybrid_tio.core.conventions import so3_exp
    from hybrid_tio.core.sequence import Sequence
    from hybrid_tio.core.trajectory import interpolate_poses, read_tum
    from hybrid_tio.sim.config import CameraRigConfig, SimConfig
    from hybrid_tio.sim.simulate import simulate_sequence

    mod = _bench_module("foot_separation")
    root = simulate_sequence(SimConfig(duration_s=20.0, seed=5, cameras=CameraRigConfig(width=32, height=24,
                                                                                         write_rgb=False)),
                             tmp_path / "walk", progress=False)
    seq = Sequence.open(root)
    gt = read_tum(root / "truth" / "foot_groundtruth.tum")
    stance = np.atleast_2d(np.loadtxt(root / "truth" / "stance.csv", delimiter=",", comments="#"))
    t_ns = stance.mean(axis=1).astype(np.int64)
    t_ns = t_ns[(t_ns / 1e9 > gt.stamps_s[0]) & (t_ns / 1e9 < gt.stamps_s[-1])]
    rate = np.radians(0.2)

    def drifting_frame(imu, sensor, where):
        q = interpolate_poses(gt, t_ns / 1e9)[:, :3, 3]
        g = np.diff(q, axis=0)
        psi = -rate * t_ns[1:] / 1e9  # the frame turns one way, so its displacements seem to turn the other
        c, s = np.cos(psi), np.sin(psi)
        d = np.stack([c * g[:, 0] - s * g[:, 1], s * g[:, 0] + c * g[:, 1], g[:, 2]], axis=1)
        p = np.vstack([q[:1], q[:1] + np.cumsum(d, axis=0)])
        # the filter's attitude: world from ZUPT-INS frame is Rz(rate t), so R_filter = Rz(rate t)^T R_truth
        R_truth = interpolate_poses(gt, t_ns / 1e9)[:, :3, :3]
        R_filter = np.einsum("nji,njk->nik", np.stack([so3_exp([0.0, 0.0, rate * t / 1e9]) for t in t_ns]), R_truth)
        return {"t_ns": t_ns, "p": p, "R": R_filter, "sigma": np.zeros((len(t_ns), 15))}

    monkeypatch.setattr(mod, "stance_records", drifting_frame)
    r = mod.stride_errors(seq)
    assert r["strides"] >= 8
    assert abs(r["drift_deg_s"] - 0.2) < 1e-9 and r["residual_deg"] < 1e-9
    assert r["along_m"] < 1e-9 and r["across_m"] < 1e-9 and r["vertical_m"] < 1e-9
    np.testing.assert_allclose(r["heading_rates"], rate, rtol=1e-9)
    assert np.abs(r["z_along"]).max() < 1e-7  # no error, whitened by at least the 1 cm floor


@pytest.mark.parametrize("gate_rotation", [True, False])
def test_pose_error_parts_separates_a_rigged_model_exactly(gate_rotation, tmp_path):
    """Heads rigged to output Y; the IMU skip to output C. Gated rotation, gate open: the parts are Y + C, C and Y.
    Ungated rotation with the translation gate closed: the gated prior is C's rotation only, the output Y + it."""
    from dataclasses import replace

    import numpy as np
    import torch

    from hybrid_tio.core.sequence import Sequence
    from hybrid_tio.learned.bundle import BundleConfig, save_bundle
    from hybrid_tio.learned.dataset import DataConfig
    from hybrid_tio.learned.model import build
    from hybrid_tio.learned.normalisation import Normalisation
    from tests.support.models import tiny_model_config
    from tests.support.sequences import write_moving_sequence

    parts_mod = _bench_module("pose_error_parts")
    y = np.array([0.05, -0.01, 0.2, 0.01, -0.12, 0.02])
    c = np.array([0.01, 0.02, -0.03, 0.004, 0.005, -0.006])
    cfg = replace(tiny_model_config(), imu_skip=True, imu_skip_gate_rotation=gate_rotation)
    torch.manual_seed(0)
    model = build(cfg)
    with torch.no_grad():
        for head, bias in ((model.regressor.trans, y[:3]), (model.regressor.rot, y[3:])):
            head[-1].weight.zero_()
            head[-1].bias.copy_(torch.as_tensor(bias))
        model.imu_skip.weight.zero_()
        model.imu_skip.bias.copy_(torch.as_tensor(c))
        model.skip_gate.bias.fill_(40.0 if gate_rotation else -40.0)  # sigmoid(+-40) = 1, 0 in float32
    norm = Normalisation(16000.0, 400.0, [128.0] * 3, [40.0] * 3, [0.0] * 6 + [0.013], [0.5] * 6 + [0.01])
    save_bundle(tmp_path / "model", BundleConfig(model=cfg, data=DataConfig(target_fps=5.0)), model, norm)
    seq = Sequence.open(write_moving_sequence(tmp_path / "seq", seconds=3.0))
    parts = parts_mod.model_parts(seq, tmp_path / "model")
    assert parts["full"].shape == (14, 6)  # 15 frames at stride 3
    gated = c if gate_rotation else np.r_[0.0, 0.0, 0.0, c[3:]]
    np.testing.assert_allclose(parts["full"], np.tile(y + gated, (14, 1)), atol=1e-6)
    np.testing.assert_allclose(parts["imu_prior"], np.tile(c, (14, 1)), atol=1e-7)
    np.testing.assert_allclose(parts["gated_prior"], np.tile(gated, (14, 1)), atol=1e-7)
    np.testing.assert_allclose(parts["deep"], np.tile(y, (14, 1)), atol=1e-6)
    np.testing.assert_allclose(parts["full_t+prior_r"], np.tile(np.r_[(y + gated)[:3], c[3:]], (14, 1)), atol=1e-6)
    step = np.r_[0.1, 0.0, 0.0, 0.0, 0.0, 0.0]
    np.testing.assert_allclose(parts_mod.chained(np.tile(step, (3, 1)))[-1][:3, 3], [0.3, 0.0, 0.0])
    e = np.array([[1.0], [-1.0], [2.0], [2.0]])
    np.testing.assert_allclose(parts_mod.summed_rmse(e, 2), [np.sqrt((0.0 + 16.0) / 2)])


def test_encoder_probe_recovers_a_linear_code_and_finds_nothing_in_noise():
    """Features that encode the labels linearly probe to ~0 error; features of pure noise to the mean predictor's."""
    import numpy as np

    from hybrid_tio.learned.validation import label_rmse

    probe_mod = _bench_module("encoder_probe")
    rng = np.random.default_rng(0)
    y = rng.normal(size=(400, 6)) * np.r_[0.02, 0.01, 0.03, 0.01, 0.02, 0.005]
    A = rng.normal(size=(6, 12))
    coded = y @ A + 0.1
    t, r = probe_mod.probe(coded[:300], y[:300], coded[300:], y[300:], ridge=1e-9)
    assert t < 1e-6 and r < 1e-4
    noise = rng.normal(size=(400, 12))
    t, r = probe_mod.probe(noise[:300], y[:300], noise[300:], y[300:], ridge=1.0)
    t0, r0 = label_rmse(y[300:] - y[:300].mean(0))
    assert abs(t - t0) / t0 < 0.05 and abs(r - r0) / r0 < 0.05
    np.testing.assert_allclose(label_rmse(np.array([[3.0, 4.0, 0.0, 0.0, 0.0, np.pi]])), [5.0, 180.0])


def test_pair_sensitivity_of_a_rigged_imu_only_model_is_exact(tmp_path):
    """A model whose output is its IMU prior W vec(imu) + C alone (heads zero, gate open): shuffling the thermal
    frames changes nothing, and with the IMU dropped the output is C exactly, so those errors are labels - C."""
    from dataclasses import replace

    import numpy as np
    import torch

    from hybrid_tio.core.sequence import Sequence
    from hybrid_tio.learned.bundle import BundleConfig, save_bundle
    from hybrid_tio.learned.dataset import DataConfig, PairDataset
    from hybrid_tio.learned.model import build
    from hybrid_tio.learned.normalisation import Normalisation
    from hybrid_tio.learned.validation import spread
    from tests.support.models import tiny_model_config
    from tests.support.sequences import write_moving_sequence

    mod = _bench_module("pair_sensitivity")
    c = np.array([0.01, 0.02, -0.03, 0.004, 0.005, -0.006])
    cfg = replace(tiny_model_config(), imu_skip=True)
    torch.manual_seed(0)
    model = build(cfg)
    with torch.no_grad():
        for head in (model.regressor.trans, model.regressor.rot):
            head[-1].weight.zero_()
            head[-1].bias.zero_()
        model.imu_skip.weight.normal_(std=0.01)
        model.imu_skip.bias.copy_(torch.as_tensor(c))
        model.skip_gate.bias.fill_(40.0)
    norm = Normalisation(16000.0, 400.0, [128.0] * 3, [40.0] * 3, [0.0] * 6 + [0.013], [0.5] * 6 + [0.01])
    data = DataConfig(target_fps=5.0, cut_length=4)
    save_bundle(tmp_path / "model", BundleConfig(model=cfg, data=data), model, norm)
    root = write_moving_sequence(tmp_path / "seq", seconds=3.0)
    res = mod.pair_sensitivity(tmp_path / "model", [root], limit=0)
    assert res["thermal_shuffled"] == res["real"]
    assert res["thermal_shuffled+imu_dropped"] == res["real+imu_dropped"]
    ds = PairDataset([Sequence.open(root)], cfg.width, cfg.height, cfg.imu_samples, data)
    e = np.concatenate([ds.cut_labels(k) for k in spread(ds.all_cuts(), 0)]) - c
    assert res["real+imu_dropped"]["t_rmse_m"] == pytest.approx(np.sqrt((e[:, :3] ** 2).sum(1).mean()), rel=1e-5)
    assert res["real+imu_dropped"]["r_rmse_deg"] == pytest.approx(
        np.degrees(np.sqrt((e[:, 3:] ** 2).sum(1).mean())), rel=1e-5)
    assert res["real"] != res["real+imu_dropped"]
