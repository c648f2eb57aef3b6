"""``study sensitivity`` on a tiny model and sequence: a network that ignores its inputs scores ratio 1
on every perturbation, one that reads its images does not; files, cache and the CLI."""
from __future__ import annotations

import itertools
import json
from pathlib import Path

import numpy as np
import pytest
import torch

from hybrid_tio.core.estimator import EstimatorOutput
from hybrid_tio.core.trajectory import Trajectory, interpolate_poses
from hybrid_tio.eval.studies import sensitivity
from hybrid_tio.eval.studies.sensitivity import MODE_CASES, SensitivityConfig, run_study
from hybrid_tio.learned.bundle import BundleConfig, save_bundle
from hybrid_tio.learned.dataset import DataConfig
from hybrid_tio.learned.model import build
from hybrid_tio.learned.normalisation import Normalisation
from tests.support.cli import run_cli
from tests.support.models import tiny_model_config
from tests.support.sequences import write_moving_sequence

NORM = Normalisation(16000.0, 400.0, [128.0] * 3, [40.0] * 3, [0.0] * 3 + [0.0, 0.0, 9.8] + [0.013], [0.5] * 6 + [0.01])


def _scale_heads(model: torch.nn.Module, gain: float) -> None:
    """Multiply the last layer of the pose heads by ``gain`` (0: the outputs are the biases whatever the
    inputs; large: the outputs swing with the features)."""
    with torch.no_grad():
        for head in (model.regressor.trans, model.regressor.rot, model.regressor.cov):
            head[-1].weight.mul_(gain if head is not model.regressor.cov else min(gain, 1.0))


def _bundle(folder: Path, rigged: bool) -> Path:
    cfg = tiny_model_config()
    torch.manual_seed(0)
    model, teacher = build(cfg), build(cfg, teacher=True)
    for net in (model, teacher):
        _scale_heads(net, 0.0 if rigged else 30.0)
    save_bundle(folder, BundleConfig(model=cfg, data=DataConfig(target_fps=5.0)), model, NORM, teacher)
    return folder


@pytest.fixture(scope="module")
def seq_path(tmp_path_factory) -> Path:
    return write_moving_sequence(tmp_path_factory.mktemp("seq") / "circle", seconds=3.0)


def test_a_network_that_ignores_its_inputs_has_ratio_one(seq_path, tmp_path):
    model = _bundle(tmp_path / "rigged", rigged=True)
    cfg = SensitivityConfig(modes=["end2end", "vinet"], plots=False)
    res = run_study([seq_path], model, tmp_path / "out", cfg)
    assert [(r["mode"], r["case"]) for r in res["runs"]] == [(m, c) for m in cfg.modes for c in MODE_CASES[m]]
    for r in res["runs"]:
        assert r["status"] == "ok" and r["ate_rmse_m"] > 0
        assert r["ate_rmse_m_ratio"] == pytest.approx(1.0, abs=1e-6), (r["mode"], r["case"])
    assert res["image_dependence"] == {"end2end": pytest.approx(1.0, abs=1e-6), "vinet": pytest.approx(1.0, abs=1e-6)}


def _frame_change_estimator(seq, opts):
    """A stand-in estimator whose error grows with the change between consecutive thermal frames:
    ground truth plus an alternating x offset of mean |frame k - frame k-1| mm per frame."""
    gt = seq.groundtruth_or_raise()
    frames = [seq.thermal.load(i).astype(float) for i in range(len(seq.thermal))]
    change = np.array([0.0] + [np.abs(b - a).mean() for a, b in itertools.pairwise(frames)])
    t = seq.thermal.stamps_ns / 1e9
    poses = interpolate_poses(gt, t)
    poses[:, 0, 3] += 1e-3 * change * (-1.0) ** np.arange(len(t))
    return EstimatorOutput(trajectory=Trajectory(t, poses))


def test_an_estimator_that_reads_its_images_is_caught_and_reruns_are_cached(seq_path, tmp_path, monkeypatch):
    monkeypatch.setattr(sensitivity, "resolve_mode", lambda mode: _frame_change_estimator)
    monkeypatch.setattr(sensitivity, "MODE_CASES", {"end2end": ("real", "thermal_shuffled", "thermal_static")})
    out = tmp_path / "out"
    res = run_study([seq_path], _bundle(tmp_path / "model", rigged=True), out, SensitivityConfig(modes=["end2end"]))
    by_case = {r["case"]: r for r in res["runs"]}
    assert by_case["real"]["ate_rmse_m_ratio"] == 1.0
    assert by_case["thermal_shuffled"]["ate_rmse_m_ratio"] > 1.5  # shuffling a turning camera's frames: bigger changes
    assert by_case["thermal_static"]["ate_rmse_m_ratio"] < 0.5  # a static camera changes by its noise only
    assert res["image_dependence"]["end2end"] == by_case["thermal_shuffled"]["ate_rmse_m_ratio"]
    saved = json.loads((out / "sensitivity.json").read_text())
    assert saved["summary"][1] == {"mode": "end2end", "case": "thermal_shuffled",
                                   **{f"{k}_ratio": by_case["thermal_shuffled"][f"{k}_ratio"]
                                      for k in ("ate_rmse_m", "rpe_trans_m", "rpe_rot_deg")}}
    md = (out / "sensitivity.md").read_text()
    assert "| end2end | thermal_shuffled |" in md and "circle" in md
    assert (out / "sensitivity.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    again = run_study([seq_path], tmp_path / "model", out, SensitivityConfig(modes=["end2end"], plots=False))
    assert again["runs_reused"] == 3 and again["runs"] == res["runs"]


def test_cli(seq_path, tmp_path, capsys):
    model = _bundle(tmp_path / "rigged", rigged=True)
    code, out, _ = run_cli(["study", "sensitivity", "--data", str(seq_path), "--model", str(model), "--mode", "vinet",
                            "--no-plots",
                            "--out", str(tmp_path / "o")], capsys)
    assert code == 0 and "image dependence (shuffled / real ATE): vinet 1.00" in out
    assert (tmp_path / "o" / "sensitivity.md").is_file()
    code, _, err = run_cli(["study", "sensitivity", "--data", str(tmp_path), "--out", str(tmp_path / "o2")], capsys)
    assert code == 2 and "neither a sequence folder" in err
