"""Rate study: per-gap model folders, the paper's rate statements on known curves, and a tiny
end-to-end study (single- and multi-rate models) with its cached rerun."""
from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from hybrid_tio.core.config_tree import load_yaml
from hybrid_tio.core.errors import ConfigError
from hybrid_tio.eval.studies.ablation import AblationStudyConfig
from hybrid_tio.eval.studies.ablation import run_study as run_ablation
from hybrid_tio.eval.studies.rate import RateStudyConfig, gap_bundle, rate_findings, run_study
from hybrid_tio.learned.bundle import BundleConfig
from hybrid_tio.learned.dataset import frame_stride
from tests.support.studies import tiny_budget, tiny_train, write_mini_suite

GAPS = [1, 3, 5]
pytestmark = pytest.mark.usefixtures("pinned_revisions")  # fixed revisions: reruns must hit the cache


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    suite = write_mini_suite(tmp_path_factory.mktemp("mini"))
    out = tmp_path_factory.mktemp("rate")
    cfg = RateStudyConfig(budget=tiny_budget(), train=tiny_train(), gaps=list(GAPS))
    first = run_study(suite, out, cfg)
    second = run_study(suite, out, cfg)
    return out, cfg, first, second


def _findings(res: list[dict]) -> dict[str, dict]:
    return {f["id"]: f for f in res}


def test_findings_on_known_curves():
    v_shape = {"single": {1: 3.0, 2: 1.5, 3: 1.0, 4: 1.4, 6: 2.5}, "multi": {1: 1.2, 2: 1.1, 3: 1.05, 4: 1.1, 6: 1.3}}
    f = _findings(rate_findings(v_shape, nominal=3))
    assert all(x["holds"] is True for x in f.values())
    assert f["multi_better_off_rate"]["wins"] == [4, 4] and f["single_best_at_training_gap"]["best_gap"] == 3
    assert f["multi_flatter"]["values"] == {"single": 3.0, "multi": pytest.approx(1.3 / 1.05)}
    flat_single = {"single": {1: 1.0, 3: 1.1, 6: 1.2}, "multi": {1: 2.0, 3: 1.0, 6: 3.0}}
    g = _findings(rate_findings(flat_single, nominal=3))
    assert g["single_best_at_training_gap"]["holds"] is False and g["single_best_at_training_gap"]["best_gap"] == 1
    assert g["single_degrades_off_rate"]["holds"] is False and g["multi_flatter"]["holds"] is False
    assert g["multi_better_off_rate"]["holds"] is False and g["multi_better_off_rate"]["wins"] == [0, 2]
    missing = _findings(rate_findings({"single": {1: 1.0, 3: None}, "multi": {}}, nominal=3))
    assert missing["single_best_at_training_gap"]["holds"] is None and missing["multi_better_off_rate"]["holds"] is None


def test_gap_bundle_sets_the_stride_and_keeps_the_weights(study, tmp_path):
    out = study[0]
    model = out / "train" / "all_sf" / "model"
    for gap in (1, 2, 7):
        b = gap_bundle(model, gap, 15.0, tmp_path / f"g{gap}")
        cfg = load_yaml(b / "config.yaml", BundleConfig)
        assert frame_stride(15.0, cfg.data.target_fps) == gap and cfg.data.gap_factors == [1.0]
        assert (b / "weights.safetensors").read_bytes() == (model / "weights.safetensors").read_bytes()
    with pytest.raises(ConfigError):
        gap_bundle(model, 0, 15.0, tmp_path / "g0")


def test_study_writes_ate_against_gap_for_both_models(study):
    out, cfg, first, _ = study
    for k in ("single", "multi"):
        assert set(first["ate_vs_gap_m"][k]) == {str(g) for g in GAPS}
        assert all(math.isfinite(v) for v in first["ate_vs_gap_m"][k].values())
    assert first["nominal_gap"] == 3 and first["multi_rate_training_gaps"] == [2, 3, 6]
    # each gap really ran at that stride (the runner records the inference stride)
    for k in ("single", "multi"):
        for g in GAPS:
            rec = json.loads((out / "runs" / k / f"gap{g}" / "mini_hh_smoke" / "run.json").read_text())
            assert rec["stride"] == g
    md = (out / "rate.md").read_text()
    assert "| 3 (training) |" in md and "Caveats" in md
    assert (out / "plots" / "rate_ate.png").read_bytes()[:4] == b"\x89PNG"
    assert json.loads((out / "rate.json").read_text())["ate_vs_gap_m"] == first["ate_vs_gap_m"]
    multi_cfg = load_yaml(out / "train" / "all_sf_multirate" / "config.yaml", type(cfg.train))
    assert multi_cfg.data.gap_factors == [0.5, 1.0, 2.0]


def test_rerun_reuses_models_and_runs(study):
    _, _, first, second = study
    assert first["units_trained"] == 3  # shared teacher + Ψ_H, single-rate, multi-rate
    assert second["units_trained"] == 0 and second["runs_reused"] == 2 * len(GAPS)
    assert second["ate_vs_gap_m"] == first["ate_vs_gap_m"]


def test_ablation_with_the_same_cache_reuses_the_single_rate_model(study):
    out, cfg, _, _ = study
    suite = Path(study[2]["data"])
    acfg = AblationStudyConfig(budget=cfg.budget, train=cfg.train, variants=["all_sf"], table1=False, graph=False,
                               plots=False)
    res = run_ablation(suite, out / "ablation", acfg, train_cache=out / "train")
    assert res["units_trained"] == 0 and set(res["training"]) == {"shared_huber", "all_sf"}


def test_study_on_ray_gives_the_local_rows(study, tmp_path, ray_local):
    from hybrid_tio.app.executor import RayExecutor

    out, cfg, first, _ = study
    ray_local()
    with RayExecutor() as ex:  # the cached models are reused; every evaluation run is a Ray task
        res = run_study(Path(first["data"]), tmp_path / "ray", cfg, train_cache=out / "train", executor=ex)
    assert res["units_trained"] == 0 and res["runs_reused"] == 0 and res["notes"] == first["notes"] == []
    assert res["per_sequence"] == first["per_sequence"] and res["ate_vs_gap_m"] == first["ate_vs_gap_m"]
    assert list(res["per_sequence"]["single"]["mini_hh_smoke"]) == [str(g) for g in GAPS]


def test_cli_rejects_bad_gaps_and_unknown_variants(tmp_path):
    from click.testing import CliRunner

    from hybrid_tio.app.commands.study_learning import ablation, rate

    (tmp_path / "d").mkdir()
    r = CliRunner().invoke(rate, ["--data", str(tmp_path / "d"), "--out", str(tmp_path / "o"), "--gaps", "1,two"])
    assert r.exit_code == 2 and "--gaps" in r.output
    r = CliRunner().invoke(ablation,
                           ["--data", str(tmp_path / "d"), "--out", str(tmp_path / "o"), "--variants", "imu,bogus"])
    assert isinstance(r.exception, ConfigError) and "bogus" in str(r.exception)
