"""``hybrid-tio study rate``: DeepTIO's Fig. 6 and its stated limitation. ATE (m) of DeepTIO end to end
against the frame gap (frames between the two images of a pair) for a single-rate model and a
``--multi-rate`` model (trained on gaps of 0.5x, 1x and 2x the nominal stride).

Both models share the teacher and the Huber Ψ_H (trained once, single-rate: the hallucination imitates
per-pair features) and are cached like the ablation's units (the single-rate unit *is* the ablation's
variant unit, so a shared ``--train-cache`` trains it once for both studies). Each gap is evaluated
through a derived model folder whose ``config.yaml`` sets the pair rate to ``camera rate / gap``;
the weights are the trained ones.
"""
from __future__ import annotations

import dataclasses
import json
import math
import os
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np

from hybrid_tio.app.executor import Executor, LocalExecutor, run_tasks
from hybrid_tio.app.runner import RunOptions
from hybrid_tio.core import atomic
from hybrid_tio.core.config_tree import load_yaml, save_yaml, to_dict
from hybrid_tio.core.errors import ConfigError
from hybrid_tio.core.sequence import Sequence
from hybrid_tio.eval import metrics, plots
from hybrid_tio.eval.run_index import load_run
from hybrid_tio.eval.studies.cache import cached_run, code_revision
from hybrid_tio.eval.studies.training import (
    BudgetConfig,
    Log,
    Platform,
    TrainLog,
    budget_text,
    ensure_trained,
    no_log,
    prepare_training,
    shared_unit,
    training_revision,
    variant_unit,
)
from hybrid_tio.eval.tables import number_text
from hybrid_tio.learned.bundle import BundleConfig
from hybrid_tio.learned.dataset import frame_stride
from hybrid_tio.learned.presets import variant
from hybrid_tio.learned.train import TrainConfig, train_preset

MODELS = ("single", "multi")
"""Model keys: single-rate and multi-rate training."""
LABELS = {"single": "single-rate", "multi": "multi-rate"}


@dataclass
class RateStudyConfig:
    """Settings of the sampling-rate study."""

    budget: BudgetConfig = field(default_factory=BudgetConfig)
    """Training and evaluation budget (``quick`` or ``full``), as in the ablation study."""
    train: TrainConfig = field(default_factory=lambda: train_preset("compact"))
    """Base training config (input size replaced by the data's); the budget sets the epochs."""
    variant: str = "all_sf"
    """Network variant (DeepTIO: all three modalities with selective fusion)."""
    gaps: list[int] = field(default_factory=lambda: [1, 2, 3, 4, 5, 6, 8])
    """Frame gaps evaluated, frames (the paper's Fig. 6 sweeps the gap at 60 fps; its optimum 14 ~ 4.2 Hz)."""
    multi_rate_factors: list[float] = field(default_factory=lambda: [0.5, 1.0, 2.0])
    """Gap factors of the multi-rate model, multiples of the nominal stride (``hybrid-tio train --multi-rate``)."""
    platform: Platform = "handheld"
    """Sequences used for training and testing."""
    align: Literal["se3", "sim3", "none"] = "se3"
    """Alignment before ATE."""
    max_dt_s: float = 0.02
    """Association tolerance between estimate and ground-truth stamps, s."""
    plots: bool = True
    """Write the PNG plot."""


def gap_bundle(model_dir: Path, gap: int, rate_hz: float, dst: Path) -> Path:
    """A model folder at ``dst`` running the network of ``model_dir`` on pairs ``gap`` frames apart for
    a camera at ``rate_hz`` (config ``data.target_fps = rate_hz / gap``, one gap factor); weights are
    hard-linked (copied where links fail)."""
    if gap < 1:
        raise ConfigError(f"frame gap must be >= 1, got {gap}")
    cfg = load_yaml(model_dir / "config.yaml", BundleConfig)
    cfg = dataclasses.replace(cfg, data=dataclasses.replace(cfg.data, target_fps=rate_hz / gap, gap_factors=[1.0]))
    if frame_stride(rate_hz, cfg.data.target_fps) != gap:
        raise ConfigError(f"cannot express a gap of {gap} frames at {rate_hz} Hz")
    dst.mkdir(parents=True, exist_ok=True)
    for name in ("weights.safetensors", "normalisation.json"):
        target = dst / name
        if target.exists():
            target.unlink()
        try:
            os.link(model_dir / name, target)
        except OSError:
            shutil.copy2(model_dir / name, target)
    save_yaml(dst / "config.yaml", cfg)
    return dst


def _ate(run_dir: Path, seq: Sequence, cfg: RateStudyConfig) -> dict:
    run = load_run(run_dir / "run.json")
    res = metrics.evaluate_result(seq.groundtruth_or_raise(), run.trajectory(), align=cfg.align, max_dt=cfg.max_dt_s,
                                  delta=1, delta_unit="frames")
    s = res.summary()
    return {"ate_m": s["ate_rmse_m"], "rpe_t_m": s["rpe_trans_m"], "rpe_r_deg": s["rpe_rot_deg"],
            "poses": s["n_matched"]}


def rate_findings(curves: dict[str, dict[int, float | None]], nominal: int) -> list[dict]:
    """The paper's rate statements checked on ATE-vs-gap ``curves`` (model -> gap -> ATE m) with the
    single-rate training gap ``nominal`` (frames). Each finding has ``holds`` (None when a number is missing)."""
    def ok(model: str) -> dict[int, float]:
        return {g: float(v) for g, v in curves.get(model, {}).items() if v is not None and math.isfinite(v)}

    s, m = ok("single"), ok("multi")
    out = []
    best = min(s, key=s.get) if s else None
    out.append({"id": "single_best_at_training_gap",
                "text": f"single-rate ATE is lowest at its training gap ({nominal} frames)",
                "holds": None if best is None or nominal not in s else best == nominal, "best_gap": best})
    lo, hi = (min(s), max(s)) if s else (None, None)
    at_edge = nominal not in s or lo == nominal or hi == nominal
    degrade = None if at_edge else (s[lo] > s[nominal] and s[hi] > s[nominal])
    out.append({"id": "single_degrades_off_rate",
                "text": "single-rate ATE grows at both the smallest and the largest gap",
                "holds": degrade, "values": {str(g): s[g] for g in (lo, nominal, hi) if g in s}})
    spread = {k: (max(c.values()) / min(c.values()) if c and min(c.values()) > 0 else None)
              for k, c in (("single", s), ("multi", m))}
    out.append({"id": "multi_flatter", "text": "multi-rate ATE varies less across gaps (max/min ratio)",
                "holds": None if None in spread.values() else spread["multi"] < spread["single"], "values": spread})
    off = [g for g in s if g in m and g != nominal]
    wins = sum(m[g] < s[g] for g in off)
    out.append({"id": "multi_better_off_rate",
                "text": "multi-rate beats single-rate at most gaps other than the training gap",
                "holds": None if not off else wins > len(off) / 2, "wins": [wins, len(off)]})
    return out


def rate_figure(curves: dict[str, dict[int, float | None]], per_seq: dict[str, dict[str, dict[int, float | None]]],
                nominal: int, train_gaps: list[int], rate_hz: float):
    """ATE (m) against frame gap (frames) for both models: means (thick) and sequences (thin)."""
    fig = plots.figure(6.0, 3.8)
    ax = fig.add_subplot()
    for i, k in enumerate(MODELS):
        for vals in per_seq.get(k, {}).values():
            g = sorted(x for x, v in vals.items() if v is not None and math.isfinite(v))
            ax.plot(g, [vals[x] for x in g], color=f"C{i}", lw=0.6, alpha=0.35)
        g = sorted(x for x, v in curves.get(k, {}).items() if v is not None and math.isfinite(v))
        ax.plot(g, [curves[k][x] for x in g], color=f"C{i}", marker="o", lw=2, label=f"{LABELS[k]} (mean)")
    ax.axvline(nominal, color="k", ls=":", lw=1, label=f"single-rate training gap ({nominal})")
    for g in train_gaps:
        ax.axvspan(g - 0.15, g + 0.15, color="C1", alpha=0.12)
    ax.set_xlabel(f"frame gap (frames at {rate_hz:g} Hz; shaded: multi-rate training gaps)")
    ax.set_ylabel("ATE (m)")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    return fig


def _evaluate_task(job: tuple[str, Path, list[tuple[int, Path]], Path, RateStudyConfig],
                   ) -> tuple[dict[int, dict], int, list[str]]:
    """One model on one sequence at every gap: ``{gap: ATE/RPE}``, cache hits, and a note per failed gap.
    ``job`` is (model key, sequence folder, [(gap, per-gap model folder)], the model's runs folder, config)."""
    k, root, gap_bundles, runs_dir, cfg = job
    s = Sequence.open(root)
    out: dict[int, dict] = {}
    hits, notes = 0, []
    for g, bundle in gap_bundles:
        rdir = runs_dir / f"gap{g}" / s.name
        try:
            _, hit = cached_run("end2end", s.root, rdir, RunOptions(model=bundle))
            hits += hit
            out[g] = _ate(rdir, s, cfg)
        except Exception as exc:  # the runner recorded the failure; the point is missing
            notes.append(f"{LABELS[k]} at gap {g} on {s.name}: {exc}")
    return out, hits, notes


def run_study(data_dir: str | Path, out_dir: str | Path, cfg: RateStudyConfig | None = None,
              train_cache: str | Path | None = None, log: Log = no_log, executor: Executor | None = None) -> dict:
    """Train (cached) the single- and multi-rate models here, make the per-gap model folders, then
    evaluate ATE at every gap, one task per model and test sequence on ``executor`` (an entered
    ``hybrid_tio.app.executor`` executor; default: this process); write ``rate.md``, ``rate.json``
    and ``plots/rate_ate.png``."""
    cfg = cfg or RateStudyConfig()
    v = variant(cfg.variant)
    if not cfg.gaps:
        raise ConfigError("no frame gaps to evaluate")
    t_start = time.perf_counter()
    out_dir = Path(out_dir)
    setup = prepare_training(data_dir, out_dir, train_cache, cfg.platform, cfg.budget, cfg.train)
    cache, splits, manifest_dir, base = setup.cache, setup.splits, setup.manifest_dir, setup.base
    multi = dataclasses.replace(base, data=dataclasses.replace(base.data, gap_factors=list(cfg.multi_rate_factors)))
    record = TrainLog()
    shared_dir = ensure_trained(shared_unit(base), manifest_dir, cache, record, log) if v.halluc else None
    dirs = {"single": ensure_trained(variant_unit(base, cfg.variant, shared_dir), manifest_dir, cache, record, log),
            "multi": ensure_trained(variant_unit(multi, cfg.variant, shared_dir, f"{cfg.variant}_multirate"),
                                    manifest_dir, cache, record, log)}
    seqs = [Sequence.open(p) for p in splits.test]
    rates = sorted({float(s.sensors.thermal.rate_hz) for s in seqs})
    notes: list[str] = []
    if len(rates) > 1:
        notes.append(f"test sequences have different camera rates {rates} Hz: "
                     "a gap in frames is a different time on each")
    nominal = frame_stride(rates[0], base.data.target_fps)
    train_gaps = sorted({max(1, int(round(nominal * f))) for f in cfg.multi_rate_factors})
    bundles = {(k, rate, g): gap_bundle(dirs[k] / "model", g, rate, out_dir / "models" / f"{k}_{rate:g}hz_gap{g}")
               for k in MODELS for rate in rates for g in cfg.gaps}  # shared by the sequences: made here, once
    tasks = [(f"{k}/{s.name}", (k, s.root, [(g, bundles[k, float(s.sensors.thermal.rate_hz), g]) for g in cfg.gaps],
                                out_dir / "runs" / k, cfg)) for k in MODELS for s in seqs]
    done = run_tasks(executor or LocalExecutor(1), _evaluate_task, tasks, what="rate study runs")
    per_seq: dict[str, dict[str, dict[int, dict]]] = {k: {} for k in MODELS}
    reused = 0
    for k in MODELS:
        for s in seqs:
            per_seq[k][s.name], hits, task_notes = done[f"{k}/{s.name}"]
            reused += hits
            notes.extend(task_notes)
            log(f"{LABELS[k]} on {s.name}: {len(per_seq[k][s.name])}/{len(cfg.gaps)} gaps")
    ate_seq = {k: {n: {g: r.get("ate_m") for g, r in d.items()} for n, d in per_seq[k].items()} for k in MODELS}
    curves: dict[str, dict[int, float | None]] = {}
    for k in MODELS:
        curves[k] = {}
        for g in cfg.gaps:
            vals = [d[g] for d in ate_seq[k].values() if g in d and d[g] is not None and math.isfinite(d[g])]
            curves[k][g] = float(np.mean(vals)) if len(vals) == len(seqs) else None
    findings = rate_findings(curves, nominal)
    if cfg.plots:
        plots.save_png(rate_figure(curves, ate_seq, nominal, train_gaps, rates[0]), out_dir / "plots" / "rate_ate.png")
    result = {"config": to_dict(cfg), "code_revision": code_revision(), "training_revision": training_revision(),
              "data": str(data_dir), "train_cache": str(cache), "test_sequences": [s.name for s in seqs],
              "camera_rates_hz": rates, "nominal_gap": nominal, "multi_rate_training_gaps": train_gaps,
              "ate_vs_gap_m": {k: {str(g): v for g, v in c.items()} for k, c in curves.items()},
              "per_sequence": {k: {n: {str(g): r for g, r in d.items()} for n, d in per_seq[k].items()}
                               for k in MODELS},
              "findings": findings, "training": record.units, "units_trained": record.trained, "runs_reused": reused,
              "wall_s": time.perf_counter() - t_start, "notes": notes}
    out_dir.mkdir(parents=True, exist_ok=True)
    atomic.write_text(out_dir / "rate.json", json.dumps(result, indent=2))
    atomic.write_text(out_dir / "rate.md", _markdown(result, cfg))
    return result


def _markdown(res: dict, cfg: RateStudyConfig) -> str:
    nominal, rate = res["nominal_gap"], res["camera_rates_hz"][0]
    lines = ["# Sampling-rate study: ATE against the frame gap (DeepTIO Fig. 6)", "",
             f"Budget `{cfg.budget.name}`, variant `{cfg.variant}`, {len(res['test_sequences'])} test sequence(s): "
             f"{', '.join(res['test_sequences'])}; camera {rate:g} Hz, single-rate training gap {nominal} frames "
             f"({rate / nominal:.2f} Hz pairs), multi-rate training gaps {res['multi_rate_training_gaps']}. "
             f"ATE in m after {cfg.align} alignment, mean over the test sequences. "
             f"Wall time {res['wall_s'] / 60:.1f} min "
             f"({res['units_trained']} training units trained, {res['runs_reused']} runs reused).", "",
             "| gap (frames) | pair rate (Hz) | single-rate ATE (m) | multi-rate ATE (m) |", "|---:|---:|---:|---:|"]
    for g in cfg.gaps:
        s, m = res["ate_vs_gap_m"]["single"].get(str(g)), res["ate_vs_gap_m"]["multi"].get(str(g))
        mark = " (training)" if g == nominal else ""
        lines.append(f"| {g}{mark} | {rate / g:.2f} | {number_text(s)} | {number_text(m)} |")
    lines += ["", "## The paper's statements on our numbers", ""]
    for f in res["findings"]:
        mark = {True: "holds", False: "does NOT hold", None: "not testable (missing numbers)"}[f["holds"]]
        extra = ""
        if f.get("values"):
            extra = " (" + ", ".join(f"{k}: {number_text(v)}" for k, v in f["values"].items()) + ")"
        if f.get("wins"):
            extra += f" ({f['wins'][0]}/{f['wins'][1]} gaps)"
        if f.get("best_gap") is not None:
            extra += f" (lowest at gap {f['best_gap']})"
        lines.append(f"- {f['text']}: **{mark}**{extra}")
    if cfg.plots:
        lines += ["", "![ATE vs gap](plots/rate_ate.png)"]
    lines += ["", "## Caveats", "",
              "- One seed per model; a mean over few sequences. ATE at small gaps integrates more (noisier) steps "
              "over the same path, so part of the rise at small gaps is accumulated noise, not only the rate mismatch.",
              "- Both models share the single-rate teacher and Ψ_H; only the odometry (and finetune) stages see "
              "several rates.",
              f"- Budget `{cfg.budget.name}`: {budget_text(cfg.budget)}; far from converged, so the curves' shape is "
              "indicative only.",
              "- Gaps shown as frames of the test camera; the IMU window spans the same gap (dt is a network input)."]
    if res["notes"]:
        lines += ["", "## Problems", ""] + [f"- {n}" for n in res["notes"]]
    return "\n".join(lines) + "\n"
