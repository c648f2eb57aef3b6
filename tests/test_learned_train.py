"""Training stages: hand-off (Ψ_H bit-identical after stage 3), finetune alternation, resume, records."""
from __future__ import annotations

import dataclasses
import json
import shutil
from pathlib import Path

import pytest
import torch
from safetensors.torch import load_file

from hybrid_tio.core.config_tree import load_yaml
from hybrid_tio.core.errors import ConfigError
from hybrid_tio.learned import checkpoint, normalisation
from hybrid_tio.learned.augment import ImuAugmentConfig
from hybrid_tio.learned.flow_pretrain import FlowPretrainConfig
from hybrid_tio.learned.imu_prior import fit_imu_skip
from hybrid_tio.learned.losses import hallucination_loss
from hybrid_tio.learned.model import build
from hybrid_tio.learned.train import Run, StageConfig, TrainConfig, train
from hybrid_tio.learned.validation import image_dependence
from tests.support.models import tiny_model_config
from tests.support.sequences import write_suite


def tiny_train_config(epochs: int = 2) -> TrainConfig:
    cfg = TrainConfig(model=tiny_model_config())
    cfg.data.cut_length = 4
    for s in ("teacher", "hallucination", "odometry", "finetune"):
        optimizer = "rmsprop" if s in ("odometry", "finetune") else "adam"
        setattr(cfg, s, StageConfig(epochs=epochs, optimizer=optimizer, lr=1e-3, batch_cuts=2, lr_step_epochs=1))
    cfg.uncertainty.nll_warmup_epochs = 1
    cfg.flow = FlowPretrainConfig(scenarios=["corridor"], pairs_per_scene=4, epochs=0, batch=2)
    return cfg


@pytest.fixture(scope="module", autouse=True)
def one_thread():
    """Tiny models train faster on one thread, and far faster when other jobs load the CPU."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


@pytest.fixture(scope="module")
def suite(tmp_path_factory) -> Path:
    return write_suite(tmp_path_factory.mktemp("suite"), seconds=4.0)


@pytest.fixture(scope="module")
def staged(suite, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("run")
    cfg = tiny_train_config()
    for stage in ("teacher", "hallucination", "odometry"):
        train(stage, cfg, suite, out, progress=False)
    cfg.finetune.epochs = 1
    train("finetune", cfg, suite, out, progress=False)
    return out


def _w(path: Path) -> dict[str, torch.Tensor]:
    return load_file(str(path))


def test_hallucination_weights_are_bit_identical_after_odometry(staged):
    h, o, f = (_w(staged / f"{stage}.safetensors") for stage in ("hallucination", "odometry", "finetune"))
    hk = [k for k in h if k.startswith("halluc.")]
    assert hk
    for k in hk:
        assert torch.equal(h[k], o[k]) and torch.equal(h[k], f[k]), k
    changed = [k for k in h if not k.startswith("halluc.") and not torch.equal(h[k], o[k])]
    assert all(any(k.startswith(prefix) for k in changed) for prefix in ("thermal.", "regressor.", "fusion."))


def test_hallucination_stage_moves_only_psi_h_towards_the_teacher(suite, staged, tmp_path):
    cfg = tiny_train_config()
    run = Run(cfg, suite, tmp_path, resume=False, progress=False)  # same config and seed: the stage's starting weights
    start, teacher, trained = run._new(teacher=False), run._new(teacher=True), build(cfg.model)
    checkpoint.load_weights(staged / "teacher.safetensors", teacher, cfg.model)
    checkpoint.load_weights(staged / "hallucination.safetensors", trained, cfg.model)
    ds = run.dataset("train", True)
    b = ds.batch(ds.all_cuts(), run.norm)
    with torch.no_grad():
        a_v = teacher.eval().visual_features(torch.from_numpy(b.rgb))
        thermal = torch.from_numpy(b.thermal)
        before, after = (float(hallucination_loss(m.eval().hallucinate(thermal), a_v)) for m in (start, trained))
    assert after < 0.95 * before  # the Huber distance to the teacher's features falls
    w0, w1 = start.state_dict(), trained.state_dict()
    moved = {k for k in w1 if not torch.equal(w0[k], w1[k])}
    # every Ψ_H weight, nothing else
    assert moved == {k for k, _ in trained.named_parameters() if k.startswith("halluc.")}


def test_finetune_epoch_zero_freezes_fusion_and_trains_regressor(staged):
    o, f = _w(staged / "odometry.safetensors"), _w(staged / "finetune.safetensors")
    assert torch.equal(o["fusion.masks.weight"], f["fusion.masks.weight"])
    assert not all(torch.equal(o[k], f[k]) for k in o if k.startswith("regressor."))


def test_run_records(staged):
    cfg = load_yaml(staged / "config.yaml", TrainConfig)
    assert cfg.model == tiny_model_config() and cfg.odometry.optimizer == "rmsprop"
    norm = normalisation.load(staged / "normalisation.json")
    assert 15000 < norm.thermal_mean < 17000 and norm.thermal_std > 10
    assert (staged / "git_revision.txt").read_text().strip()
    stages = [r.split(",")[0] for r in (staged / "metrics.csv").read_text().splitlines()[1:]]
    assert stages == ["teacher"] * 2 + ["hallucination"] * 2 + ["odometry"] * 2 + ["finetune"]


def _seeded(staged: Path, out: Path) -> Path:
    """A run folder holding the staged run's hallucination weights (the odometry stage's input)."""
    out.mkdir(parents=True)
    for f in ("hallucination.safetensors", "normalisation.json"):
        shutil.copy(staged / f, out / f)
    return out


def test_resume_repeats_an_uninterrupted_run(suite, staged, tmp_path):
    _seeded(staged, tmp_path / "a")
    _seeded(staged, tmp_path / "b")
    cfg = tiny_train_config(epochs=2)
    cfg.data.cut_length = 3
    train("odometry", cfg, suite, tmp_path / "a", progress=False)
    short = tiny_train_config(epochs=1)
    short.data.cut_length = 3
    train("odometry", short, suite, tmp_path / "b", progress=False)  # "killed" after epoch 1
    with pytest.raises(ConfigError, match="pass --resume"):
        train("odometry", cfg, suite, tmp_path / "b", progress=False)
    train("odometry", cfg, suite, tmp_path / "b", resume=True, progress=False)
    a, b = _w(tmp_path / "a" / "odometry.safetensors"), _w(tmp_path / "b" / "odometry.safetensors")
    for k in a:
        assert torch.equal(a[k], b[k]), k
    la = (tmp_path / "a" / "metrics.csv").read_text().splitlines()
    lb = (tmp_path / "b" / "metrics.csv").read_text().splitlines()
    col = la[0].split(",").index("train_loss")
    assert [r.split(",")[col] for r in la[1:]] == [r.split(",")[col] for r in lb[1:]]


def test_seed_changes_the_result(suite, staged, tmp_path):
    _seeded(staged, tmp_path / "a")
    _seeded(staged, tmp_path / "b")
    cfg = tiny_train_config(epochs=1)
    train("odometry", cfg, suite, tmp_path / "a", progress=False)
    cfg.seed = 1
    train("odometry", cfg, suite, tmp_path / "b", progress=False)
    a, b = _w(tmp_path / "a" / "odometry.safetensors"), _w(tmp_path / "b" / "odometry.safetensors")
    assert not torch.equal(a["regressor.trans.0.weight"], b["regressor.trans.0.weight"])


def test_a_frozen_thermal_encoder_keeps_its_starting_weights_through_odometry_and_finetune(suite, staged, tmp_path):
    """``train_thermal_encoder=False``: Ψ_T's encoder leaves odometry and finetune as it entered (the
    hallucination stage's copy of it); the rest of Ψ_T's branch has no weights, the regressor still trains."""
    run_dir = _seeded(staged, tmp_path / "run")
    cfg = tiny_train_config(epochs=1)
    cfg.train_thermal_encoder = False
    train("odometry", cfg, suite, run_dir, progress=False)
    train("finetune", cfg, suite, run_dir, progress=False)
    h, o, f = (_w(run_dir / f"{stage}.safetensors") for stage in ("hallucination", "odometry", "finetune"))
    tk = [k for k in h if k.startswith("thermal.")]
    assert tk and all(k.startswith("thermal.encoder.") for k in tk)
    for k in tk:
        assert torch.equal(h[k], o[k]) and torch.equal(h[k], f[k]), k
    assert not torch.equal(h["regressor.trans.0.weight"], o["regressor.trans.0.weight"])


def test_image_dependence_is_logged_every_n_epochs_from_the_epochs_weights(suite, staged, tmp_path):
    """``image_dependence_every=2``: the second odometry epoch's row carries the validation image dependence of the
    weights that epoch ended with (here the stage's output), the first's does not."""
    run_dir = _seeded(staged, tmp_path / "run")
    cfg = tiny_train_config(epochs=2)
    cfg.image_dependence_every = 2
    train("odometry", cfg, suite, run_dir, progress=False)
    lines = (run_dir / "metrics.csv").read_text().splitlines()
    head = lines[0].split(",")
    rows = [dict(zip(head, ln.split(","))) for ln in lines[1:]]
    assert [r["epoch"] for r in rows] == ["0", "1"]
    assert rows[0]["val_shuffled_thermal_t_ratio"] == "" and rows[1]["val_shuffled_thermal_t_ratio"] != ""
    run = Run(cfg, suite, run_dir, resume=True, progress=False)
    model = build(cfg.model)
    checkpoint.load_weights(run_dir / "odometry.safetensors", model, cfg.model)
    dep = image_dependence(model, run.val_seqs, cfg.model, cfg.data, cfg.seed, run.norm, torch.device("cpu"),
                           cfg.max_val_cuts)
    assert float(rows[1]["val_shuffled_thermal_t_ratio"]) == pytest.approx(dep["t_ratio"], rel=1e-5)
    assert float(rows[1]["val_shuffled_thermal_r_ratio"]) == pytest.approx(dep["r_ratio"], rel=1e-5)


def test_all_packages_a_calibrated_model(suite, tmp_path):
    cfg = tiny_train_config(epochs=1)
    cfg.flow.epochs = 1
    res = train("all", cfg, suite, tmp_path, progress=False)
    assert res["cov_scale"] == pytest.approx(res["val_anees_over_d"])
    ratio = res["val_shuffled_thermal_r_ratio"]
    assert ratio > 0 and ratio != 1.0  # image dependence on validation
    for f in ("weights.safetensors", "teacher.safetensors", "config.yaml", "normalisation.json"):
        assert (tmp_path / "model" / f).is_file()
    from hybrid_tio.learned.bundle import load_bundle
    bcfg, model, _ = load_bundle(tmp_path / "model")
    assert bcfg.cov_scale == pytest.approx(res["cov_scale"]) and not model.training
    f = _w(tmp_path / "finetune.safetensors")
    w = _w(tmp_path / "model" / "weights.safetensors")
    assert all(torch.equal(f[k], w[k]) for k in f)
    # every FlowNetS encoder started from the flow-pre-trained encoder: the teacher's and Ψ_H's
    # hallucination-stage input (the teacher weights) and the untouched Ψ_T of the hallucination stage
    flow, h = _w(tmp_path / "flow.safetensors"), _w(tmp_path / "hallucination.safetensors")
    assert all(torch.equal(flow[k], h["thermal.encoder." + k]) for k in flow)
    rows = [r for r in (tmp_path / "metrics.csv").read_text().splitlines() if r.startswith("flow,")]
    assert len(rows) == 1
    # a finished run re-packaged from its odometry weights with --resume: no stage trains again, the revision
    # log keeps the first line and adds the resumed one
    metrics = (tmp_path / "metrics.csv").read_text()
    train("all", dataclasses.replace(cfg, package_from="odometry"), suite, tmp_path, resume=True, progress=False)
    assert (tmp_path / "metrics.csv").read_text() == metrics
    o, w = _w(tmp_path / "odometry.safetensors"), _w(tmp_path / "model" / "weights.safetensors")
    assert all(torch.equal(o[k], w[k]) for k in o) and not all(torch.equal(f[k], w[k]) for k in f)
    revs = (tmp_path / "git_revision.txt").read_text().splitlines()
    assert len(revs) == 2 and revs[1].endswith(" (resumed)")


def test_stage_without_its_input_is_a_clear_error(suite, tmp_path):
    with pytest.raises(ConfigError, match=r"teacher\.safetensors not found: run --stage teacher first"):
        train("hallucination", tiny_train_config(), suite, tmp_path, progress=False)
    cfg = tiny_train_config()
    cfg.model.variant = "imu_thermal"
    with pytest.raises(ConfigError, match="has no hallucination encoder"):
        train("hallucination", cfg, suite, tmp_path / "x", progress=False)


def test_rgb_flow_pretraining_initialises_the_teachers_rgb_encoder(suite, tmp_path):
    """flow.rgb_epochs: a second encoder pre-trained on RGB pairs (flow_rgb.safetensors, its own metrics rows);
    the teacher's Ψ_V starts from it, Ψ_T and Ψ_H from the thermal one; a resumed run trains neither again."""
    cfg = tiny_train_config(epochs=1)
    cfg.flow.epochs, cfg.flow.rgb_epochs = 1, 1
    train("flow", cfg, suite, tmp_path, progress=False)
    thermal, rgb = _w(tmp_path / "flow.safetensors"), _w(tmp_path / "flow_rgb.safetensors")
    assert any(not torch.equal(thermal[k], rgb[k]) for k in thermal)
    stages = [r.split(",")[0] for r in (tmp_path / "metrics.csv").read_text().splitlines()[1:]]
    assert stages == ["flow", "flow_rgb"]
    run = Run(cfg, suite, tmp_path, resume=True, progress=False)
    teacher, student = run._new(teacher=True), run._new(teacher=False)
    assert all(torch.equal(v, rgb[k]) for k, v in teacher.visual.encoder.state_dict().items())
    assert all(torch.equal(v, thermal[k]) for k, v in student.thermal.encoder.state_dict().items())
    assert all(torch.equal(v, thermal[k]) for k, v in student.halluc.encoder.state_dict().items())
    before = (tmp_path / "metrics.csv").read_text()
    run.flow()
    assert (tmp_path / "metrics.csv").read_text() == before


def test_imu_dropout_everywhere_leaves_the_imu_input_weights_untouched(suite, staged, tmp_path):
    cfg = tiny_train_config(epochs=1)
    cfg.uncertainty.nll_warmup_epochs = 5
    cfg.data.thermal_norm = "per_frame"
    cfg.bf16_autocast = True
    cfg.imu_augment = ImuAugmentConfig(dropout=1.0)
    shifted = dataclasses.replace(cfg, imu_augment=ImuAugmentConfig(offset_fraction=1.0, offset_max_s=0.5))
    per_stage = dataclasses.replace(cfg, imu_augment=ImuAugmentConfig(dropout=0.0),
                                    odometry=dataclasses.replace(cfg.odometry, imu_dropout=1.0))
    for name, c in (("drop", cfg), ("shift", shifted), ("stage", per_stage)):
        (tmp_path / name).mkdir()
        shutil.copy(staged / "hallucination.safetensors", tmp_path / name)
        train("odometry", c, suite, tmp_path / name, progress=False)
    init = _w(staged / "hallucination.safetensors")  # the odometry stage's starting weights
    drop, shift = _w(tmp_path / "drop" / "odometry.safetensors"), _w(tmp_path / "shift" / "odometry.safetensors")
    k = "imu.lstm.weight_ih_l0"  # multiplies the IMU samples: no gradient when every window is zero
    assert torch.equal(drop[k], init[k]) and not torch.equal(shift[k], init[k])
    assert torch.equal(_w(tmp_path / "stage" / "odometry.safetensors")[k], init[k])  # the stage's own dropout
    bad = dataclasses.replace(cfg, odometry=dataclasses.replace(cfg.odometry, imu_dropout=1.5))
    (tmp_path / "bad").mkdir()
    shutil.copy(staged / "hallucination.safetensors", tmp_path / "bad")
    with pytest.raises(ConfigError, match=r"imu_dropout 1\.5"):
        train("odometry", bad, suite, tmp_path / "bad", progress=False)
    assert not torch.equal(drop["imu.lstm.weight_hh_l0"], init["imu.lstm.weight_hh_l0"])
    assert all(v.dtype == torch.float32 for v in drop.values())  # bf16 autocast keeps fp32 weights
    assert normalisation.load(tmp_path / "drop" / "normalisation.json").thermal_mode == "per_frame"
    head, row = (tmp_path / "drop" / "metrics.csv").read_text().splitlines()[:2]
    assert float(dict(zip(head.split(","), row.split(",")))["pairs_per_s"]) > 0


def test_imu_prior_is_fitted_on_the_training_split_then_frozen(suite, tmp_path):
    cfg = tiny_train_config(epochs=1)
    cfg.model = dataclasses.replace(cfg.model, imu_skip=True)
    train("all", cfg, suite, tmp_path, progress=False)
    o, f = _w(tmp_path / "odometry.safetensors"), _w(tmp_path / "finetune.safetensors")
    w = _w(tmp_path / "model" / "weights.safetensors")
    run = Run(cfg, suite, tmp_path / "again", resume=False, progress=False)
    run.norm = normalisation.load(tmp_path / "normalisation.json")
    skip = build(cfg.model).imu_skip
    fit_imu_skip(skip, run.dataset("train", False), run.norm)
    for k in ("imu_skip.weight", "imu_skip.bias"):
        torch.testing.assert_close(o[k], getattr(skip, k.split(".")[1]).detach(), rtol=1e-5, atol=1e-6)
        assert torch.equal(o[k], f[k]) and torch.equal(f[k], w[k])  # frozen through finetune and packaging
    assert not torch.equal(o["skip_gate.weight"], torch.zeros_like(o["skip_gate.weight"]))  # the gate trains


@pytest.mark.parametrize("clock", ["camera", "recorded"])
def test_training_reads_the_imu_on_the_clock_it_is_told(clock, suite, tmp_path, monkeypatch):
    """``imu_clock=camera`` moves every train and validation IMU by the shared image estimate (here a stand-in
    that finds 0.3 s), as end2end does at inference, and records it; ``recorded`` leaves the IMU alone."""
    from hybrid_tio.core.sequence import Sequence
    from hybrid_tio.factors import clock as clock_module
    from hybrid_tio.factors.time_offset import OffsetEstimate

    found = (OffsetEstimate(0.3, True, 2.0, 1e3, 50), "images")
    monkeypatch.setattr(clock_module, "camera_clock_offset", lambda seq, cfg: found)
    cfg = dataclasses.replace(tiny_train_config(), imu_clock=clock)
    run = Run(cfg, suite, tmp_path, resume=False, progress=False)
    shift = 300_000_000 if clock == "camera" else 0
    for seq in run.train_seqs + run.val_seqs:
        recorded = Sequence.open(seq.root).imu.stamps_ns
        assert (seq.imu.stamps_ns == recorded - shift).all()
    record = tmp_path / "imu_clock.json"
    if clock == "camera":
        assert json.loads(record.read_text()) == {n: {"offset_s": 0.3, "observable": True} for n in ("a", "b", "c")}
    else:
        assert not record.exists()


def test_a_resumed_run_reuses_the_recorded_offsets(suite, tmp_path, monkeypatch):
    """The offsets in ``imu_clock.json`` are applied again on resume; the images are not searched twice."""
    from hybrid_tio.core.sequence import Sequence
    from hybrid_tio.factors import clock as clock_module
    from hybrid_tio.factors.time_offset import OffsetEstimate

    found = (OffsetEstimate(0.3, True, 2.0, 1e3, 50), "images")
    monkeypatch.setattr(clock_module, "camera_clock_offset", lambda seq, cfg: found)
    Run(tiny_train_config(), suite, tmp_path, resume=False, progress=False)

    def no_second_search(seq, cfg):
        raise AssertionError(f"{seq.name}: estimated again")

    monkeypatch.setattr(clock_module, "camera_clock_offset", no_second_search)
    run = Run(tiny_train_config(), suite, tmp_path, resume=True, progress=False)
    for seq in run.train_seqs + run.val_seqs:
        assert (seq.imu.stamps_ns == Sequence.open(seq.root).imu.stamps_ns - 300_000_000).all()
    assert json.loads((tmp_path / "imu_clock.json").read_text())["a"] == {"offset_s": 0.3, "observable": True}
