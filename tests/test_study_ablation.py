"""Ablation study: claims computed from numbers (known answers), Ψ_H transplant, budgets, and one tiny
end-to-end study on a simulated mini suite with its cached rerun."""
from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch

from hybrid_tio.core.conventions import R_from_euler
from hybrid_tio.core.errors import ConfigError, DataError
from hybrid_tio.eval.studies.ablation import (
    CLAIMS_TABLE1,
    CLAIMS_TABLE3,
    PAPER_TABLE1,
    PAPER_TABLE3,
    AblationStudyConfig,
    check_claims,
    pair_errors,
    run_study,
    summarise_errors,
)
from hybrid_tio.eval.studies.training import BudgetConfig, budget, budgeted, select_splits, transplant_hallucination
from hybrid_tio.learned import checkpoint
from hybrid_tio.learned.model import build, count_params
from hybrid_tio.learned.train import train_preset
from tests.support.studies import tiny_budget, tiny_model, tiny_train, write_mini_suite

pytestmark = pytest.mark.usefixtures("pinned_revisions")  # fixed revisions: reruns must hit the cache


@pytest.fixture(scope="module")
def mini_suite(tmp_path_factory) -> Path:
    return write_mini_suite(tmp_path_factory.mktemp("mini"))


# ------------------------------------------------------------------------------------ claims
def _by_id(results: list[dict]) -> dict[str, dict]:
    return {r["id"]: r for r in results}


def test_every_paper_ordering_holds_on_the_papers_own_numbers():
    res = _by_id(check_claims(PAPER_TABLE3, CLAIMS_TABLE3))
    assert res["all_sf_best_graph"]["holds"] is None  # the paper has no graph mode
    failing = [k for k, r in res.items() if r["holds"] is not True]
    assert all(r["holds"] is True for k, r in res.items() if k != "all_sf_best_graph"), failing
    assert res["thermal_worst_ate"]["values"]["thermal"] == 6.8347 and res["all_sf_best_ate"]["leader"] == "all_sf"
    t1 = _by_id(check_claims(PAPER_TABLE1, CLAIMS_TABLE1))
    assert all(r["holds"] for r in t1.values())
    assert t1["huber_close_to_vinet_t"]["relative_difference"] == pytest.approx((0.1128 - 0.1124) / 0.1124)


def test_orderings_are_computed_from_the_numbers():
    vals = {k: dict(v) for k, v in PAPER_TABLE3.items()}
    vals["imu"]["ate_m"] = 9.0           # now IMU alone is worst: thermal is not
    vals["all"]["ate_m"] = 0.1           # concatenation beats SF for all three, and is best overall
    res = _by_id(check_claims(vals, CLAIMS_TABLE3))
    assert res["thermal_worst_ate"]["holds"] is False and res["thermal_worst_ate"]["leader"] == "imu"
    assert res["thermal_worst_rpe_t"]["holds"] is True
    assert res["sf_helps_all"]["holds"] is False and res["sf_helps_imu_thermal"]["holds"] is True
    assert res["sf_always_helps"]["holds"] is False
    assert res["all_sf_best_ate"]["holds"] is False and res["all_sf_best_ate"]["leader"] == "all"
    assert res["imu_beats_thermal"]["holds"] is False


def test_ties_missing_rows_and_per_sequence_wins():
    vals = {"thermal": {"ate_m": 2.0}, "imu": {"ate_m": 2.0}, "all_sf": {"ate_m": float("nan")}}
    res = _by_id(check_claims(vals, CLAIMS_TABLE3))
    assert res["thermal_worst_ate"]["holds"] is False  # a tie is not "the worst"
    assert res["all_sf_best_ate"]["holds"] is None and res["all_sf_best_ate"]["missing"]  # nan = missing
    assert res["sf_always_helps"]["holds"] is None
    per_seq = {"imu": {"a": {"ate_m": 1.0}, "b": {"ate_m": 3.0}, "c": {"ate_m": 1.0}},
               "thermal": {"a": {"ate_m": 2.0}, "b": {"ate_m": 2.0}, "c": {"ate_m": None}}}
    means = {"imu": {"ate_m": 1.5}, "thermal": {"ate_m": 2.0}}
    r = _by_id(check_claims(means, CLAIMS_TABLE3, per_seq))["imu_beats_thermal"]
    assert r["holds"] is True and r["per_sequence_wins"] == [1, 2]


def test_significance_uses_the_combined_interval():
    vals = {"fake_huber": {"rpe_t_m": 0.10}, "fake_l2": {"rpe_t_m": 0.11}}
    narrow = {"fake_huber": {"rpe_t_m": 0.004}, "fake_l2": {"rpe_t_m": 0.003}}  # hypot = 0.005 < 0.01
    wide = {"fake_huber": {"rpe_t_m": 0.008}, "fake_l2": {"rpe_t_m": 0.008}}    # hypot ~ 0.0113 > 0.01
    assert _by_id(check_claims(vals, CLAIMS_TABLE1, spread=narrow))["huber_beats_l2_t"]["significant"] is True
    r = _by_id(check_claims(vals, CLAIMS_TABLE1, spread=wide))["huber_beats_l2_t"]
    assert r["holds"] is True and r["significant"] is False
    assert "significant" not in _by_id(check_claims(vals, CLAIMS_TABLE1))["huber_beats_l2_t"]


# ---------------------------------------------------------------------------------- Table I
def test_pair_errors_known_answer():
    y = np.array([[1.0, 0.0, 0.0, 0.0, 0.0, 0.3]])
    y_hat = np.array([[1.0, 0.3, 0.4, 0.0, 0.0, 0.3 + math.radians(10.0)]])
    t, r = pair_errors(y_hat, y)
    assert t[0] == pytest.approx(0.5) and r[0] == pytest.approx(10.0)
    e = np.array([[0.0, 0.0, 0.0, 0.2, -0.1, 0.05]])
    y2 = np.array([[0.0, 0.0, 0.0, 0.25, -0.1, 0.05]])
    angle = math.degrees(np.arccos((np.trace(R_from_euler(e[0, 3:]).T @ R_from_euler(y2[0, 3:])) - 1) / 2))
    assert pair_errors(e, y2)[1][0] == pytest.approx(angle, abs=1e-9)


def test_summary_splits_nuc_pairs_exactly():
    e = {"t": np.array([1.0, 2.0, 3.0, 6.0]), "r": np.array([10.0, 10.0, 20.0, 40.0])}
    s = summarise_errors(e, np.array([False, False, True, True]))
    assert s["all"]["rpe_t_m"] == 3.0 and s["nuc"]["rpe_t_m"] == 4.5 and s["no_nuc"]["rpe_r_deg"] == 10.0
    assert s["nuc"]["n"] == 2 and s["all"]["ci95_t_m"] == pytest.approx(1.96 * np.std(e["t"], ddof=1) / 2)


def test_transplant_copies_exactly_the_hallucination_encoder(tmp_path):
    donor_cfg = tiny_model("all_sf")
    torch.manual_seed(3)
    donor = build(donor_cfg)
    checkpoint.save_weights(tmp_path / "h.safetensors", donor, donor_cfg)
    cfg = dataclasses.replace(tiny_train(), model=tiny_model("imu_halluc_sf"))
    transplant_hallucination(tmp_path / "h.safetensors", cfg, tmp_path / "t.safetensors")
    got = build(cfg.model)
    checkpoint.load_weights(tmp_path / "t.safetensors", got, cfg.model)
    for k, v in donor.halluc.state_dict().items():
        assert torch.equal(got.halluc.state_dict()[k], v), k
    assert checkpoint.read_config(tmp_path / "t.safetensors").variant == "imu_halluc_sf"
    with pytest.raises(ConfigError):
        transplant_hallucination(tmp_path / "h.safetensors", dataclasses.replace(cfg, model=tiny_model("imu")),
                                 tmp_path / "x.safetensors")


def test_budgets():
    small = BudgetConfig(teacher_epochs=1, odometry_epochs=5, finetune_epochs=0, nll_warmup_epochs=2,
                         max_cuts_per_epoch=7)
    cfg = budgeted(train_preset("compact"), small)
    epochs = (cfg.teacher.epochs, cfg.odometry.epochs, cfg.finetune.epochs, cfg.uncertainty.nll_warmup_epochs)
    assert (*epochs, cfg.max_cuts_per_epoch) == (1, 5, 0, 2, 7)
    assert cfg.odometry.lr == train_preset("compact").odometry.lr
    full, p = budget("full"), train_preset("compact")
    assert (full.odometry_epochs, full.teacher_epochs, full.max_cuts_per_epoch, full.max_test_sequences) == (
        p.odometry.epochs, p.teacher.epochs, p.max_cuts_per_epoch, 0)
    with pytest.raises(ConfigError):
        budget("huge")


def test_platform_filter_names_the_manifest(mini_suite):
    s = select_splits(mini_suite, "handheld", tiny_budget(max_test_sequences=0))
    assert [p.name for p in s.train] == ["mini_hh_corridor"] and [p.name for p in s.test] == ["mini_hh_smoke"]
    with pytest.raises(DataError, match=r"manifest\.yaml"):
        select_splits(mini_suite, "robot", tiny_budget())


# ------------------------------------------------------------------------------ end to end
VARIANTS = ["imu", "imu_halluc_sf"]


@pytest.fixture(scope="module")
def study(mini_suite, tmp_path_factory):
    out = tmp_path_factory.mktemp("ablation")
    cfg = AblationStudyConfig(budget=tiny_budget(), train=tiny_train(), variants=list(VARIANTS))
    first = run_study(mini_suite, out, cfg)
    weights = out / "train" / "imu_halluc_sf" / "model" / "weights.safetensors"
    stamp = weights.stat().st_mtime_ns
    second = run_study(mini_suite, out, cfg)
    return out, cfg, first, second, weights, stamp


def test_every_variant_is_reported_with_its_parameter_count(study):
    out, _, first, _, _, _ = study
    assert list(first["params"]) == VARIANTS
    for v in VARIANTS:
        assert first["params"][v] == count_params(build(dataclasses.replace(tiny_model(v))))
        row = first["table3"][v]
        assert row["n_ate_m"] == 1 and all(math.isfinite(row[k]) for k in ("ate_m", "rpe_t_m", "graph_ate_m"))
    md = (out / "ablation.md").read_text()
    assert "| IMU | - | " + f"{first['params']['imu']:,} |" in md and "| IMU+Fake RGB | ✓ | " in md
    assert "Table I" in md and "Caveats" in md and "ESTIMATE" in md
    for png in ("table3_ate.png", "table1_rpe_cdf.png"):
        assert (out / "plots" / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    on_disk = json.loads((out / "ablation.json").read_text())
    assert on_disk["params"] == first["params"]
    assert {c["id"] for c in on_disk["claims_table3"]} == {c.id for c in CLAIMS_TABLE3}


def test_table1_compares_vinet_and_both_fake_vinets(study):
    t1 = study[2]["table1"]
    assert set(t1["models"]) == {"vinet", "fake_l2", "fake_huber"} and t1["pairs"] > 0
    assert all(t1["models"][k]["all"]["n"] == t1["pairs"] for k in t1["models"])
    assert math.isfinite(t1["visual_sensitivity"]) and t1["visual_sensitivity"] >= 0
    # the two Ψ_H differ (different losses), so the Fake VINets' errors differ somewhere
    assert t1["models"]["fake_l2"]["all"]["rpe_t_m"] != t1["models"]["vinet"]["all"]["rpe_t_m"]


def test_rerun_reuses_every_model_and_run(study):
    _, _, first, second, weights, stamp = study
    assert first["units_trained"] == 2 + len(VARIANTS) and first["runs_reused"] == 0
    assert second["units_trained"] == 0 and all(u["reused"] for u in second["training"].values())
    assert second["runs_reused"] == 2 * len(VARIANTS)  # end2end + graph per variant and test sequence
    assert weights.stat().st_mtime_ns == stamp
    assert second["table3"] == first["table3"]


def test_changing_the_odometry_budget_retrains_only_the_variants(study, mini_suite):
    out, cfg, *_ = study
    cfg2 = dataclasses.replace(cfg, budget=dataclasses.replace(cfg.budget, odometry_epochs=2),
                               variants=["imu_halluc_sf"], table1=False,
                               graph=False, plots=False)
    res = run_study(mini_suite, out, cfg2)
    assert res["training"]["shared_huber"]["reused"] is True and "halluc_l2" not in res["training"]
    assert res["training"]["imu_halluc_sf"]["reused"] is False and res["units_trained"] == 1

