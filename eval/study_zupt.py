"""``hybrid-tio study zupt``: what zero-velocity information buys, in benign and smoke conditions.

On every hand-held sequence below ``--data`` (with a suite manifest: of its test split) it runs the hybrid graph with and without its
standstill factors, the foot-mounted ZUPT-aided INS, IMU-only strapdown and DeepTIO, then reports
ATE per sequence and per condition, and how well the graph's standstill detection matches the
simulator's true stationary intervals (time-overlap precision and recall).
"""
from __future__ import annotations

import json
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from hybrid_tio.app.runner import RunOptions
from hybrid_tio.core import atomic
from hybrid_tio.core.config_tree import save_yaml, to_dict
from hybrid_tio.core.errors import DataError
from hybrid_tio.core.sequence import Sequence
from hybrid_tio.eval import plots, tables
from hybrid_tio.eval.report import ReportConfig, evaluate_run, floor_plan
from hybrid_tio.eval.run_index import find_sequence_dirs, load_run
from hybrid_tio.eval.study_cache import cached_run, code_revision


@dataclass
class MethodSpec:
    """One compared method: a run mode plus config overrides."""

    name: str = "hybrid-tio graph"
    """Column name in the tables."""
    mode: str = "graph"
    """Run mode (``hybrid-tio run --mode``)."""
    params: dict[str, Any] = field(default_factory=dict)
    """Dotted-key overrides of the mode's config tree, typed values (``RunOptions.params``)."""


def _default_methods() -> list[MethodSpec]:
    return [MethodSpec("hybrid-tio graph", "graph"),
            MethodSpec("graph, no standstill", "graph", {"standstill.enabled": False}),
            MethodSpec("ZUPT-INS (foot)", "zupt"),
            MethodSpec("IMU only", "imu"),
            MethodSpec("DeepTIO", "end2end")]


@dataclass
class ZuptStudyConfig:
    """Settings of the ZUPT study."""

    methods: list[MethodSpec] = field(default_factory=_default_methods)
    """Methods compared (the first graph method's standstill events are scored against truth)."""
    oracle: str | None = None
    """Graph measurements: None = the network; ``"sigma_rot_rad,sigma_trans_m"`` = the ground-truth oracle
    (noise seeded per sequence), which isolates what the zero-velocity factors add to a known front end."""
    split: str | None = "test"
    """With a suite ``manifest.yaml`` in --data: only this split (DeepTIO must not be scored on its
    training sequences); None = every sequence. Ignored without a manifest."""
    tag: str | None = None
    """Only sequences with this tag (e.g. ``smoke``); None = every hand-held sequence."""
    align: str = "se3"
    """Alignment before ATE: se3, sim3 or none."""
    max_dt_s: float = 0.02
    """Association tolerance between estimate and ground-truth stamps, s."""
    plots: bool = True
    """Write one trajectory plot per sequence (with the floor plan when the simulator recorded one)."""


def _union(iv: list[tuple[float, float]]) -> list[tuple[float, float]]:
    out: list[list[float]] = []
    for a, b in sorted((float(a), float(b)) for a, b in iv if b > a):
        if out and a <= out[-1][1]:
            out[-1][1] = max(out[-1][1], b)
        else:
            out.append([a, b])
    return [(a, b) for a, b in out]


def _length(iv: list[tuple[float, float]]) -> float:
    return float(sum(b - a for a, b in iv))


def interval_scores(detected: list[tuple[float, float]], truth: list[tuple[float, float]]) -> dict:
    """Time-overlap scores of detected against true intervals (s): precision = |D & T| / |D|,
    recall = |D & T| / |T|, F1; None where a denominator is zero. Overlaps within a list merge."""
    D, T = _union(detected), _union(truth)
    inter = 0.0
    for a, b in D:
        for c, d in T:
            inter += max(0.0, min(b, d) - max(a, c))
    ld, lt = _length(D), _length(T)
    p = inter / ld if ld > 0 else None
    r = inter / lt if lt > 0 else None
    f1 = 2 * p * r / (p + r) if p is not None and r is not None and p + r > 0 else None
    return {"detected_s": ld, "truth_s": lt, "overlap_s": inter, "precision": p, "recall": r, "f1": f1}


def condition_of(seq: Sequence) -> str:
    """The sequence's visibility condition: simulator truth, else a known tag, else ``unknown``."""
    cond = (seq.truth or {}).get("condition")
    if cond:
        return str(cond)
    for c in ("smoke", "dark", "poor", "benign"):
        if c in seq.tags:
            return c
    return "unknown"


def _options(m: MethodSpec, cfg: ZuptStudyConfig, model: Path | None, seq_name: str) -> RunOptions:
    """Run options of one method on one sequence (graph methods get the oracle when configured)."""
    if m.mode == "graph" and cfg.oracle is not None:
        return RunOptions(model=model, params=dict(m.params), oracle=cfg.oracle, seed=zlib.crc32(seq_name.encode()))
    return RunOptions(model=model, params=dict(m.params))


def _sequences(data_dir: Path, cfg: ZuptStudyConfig) -> list[Sequence]:
    paths = find_sequence_dirs(data_dir)
    if cfg.split is not None and (Path(data_dir) / "manifest.yaml").is_file():
        from hybrid_tio.learned.dataset import read_manifest

        lists = read_manifest(data_dir)
        key = "val" if cfg.split == "validation" else cfg.split
        if key not in lists:
            raise DataError(Path(data_dir) / "manifest.yaml", f"no split {cfg.split!r}; the manifest has {sorted(lists)}")
        paths = list(lists[key])
    seqs = [Sequence.open(p) for p in paths]
    seqs = [s for s in seqs if s.platform == "handheld" and (cfg.tag is None or cfg.tag in s.tags)]
    if not seqs:
        raise DataError(data_dir, "no hand-held sequence" + (f" tagged {cfg.tag!r}" if cfg.tag else "") + " below this folder")
    names = [s.name for s in seqs]
    dup = {n for n in names if names.count(n) > 1}
    if dup:
        raise DataError(data_dir, f"sequence names must be unique, repeated: {sorted(dup)}")
    return seqs


def run_study(data_dir: str | Path, model_dir: str | Path | None, out_dir: str | Path, cfg: ZuptStudyConfig | None = None) -> dict:
    """Run (cached) every method on every selected sequence; write ``zupt.md``, ``zupt.json``, plots."""
    cfg = cfg or ZuptStudyConfig()
    out_dir = Path(out_dir)
    model = Path(model_dir) if model_dir is not None else None
    rcfg = ReportConfig(align=cfg.align, max_dt_s=cfg.max_dt_s)  # type: ignore[arg-type]
    seqs = _sequences(Path(data_dir), cfg)
    cells: dict[tuple[str, str], tables.Cell] = {}
    entries, notes, detection = [], [], {}
    reused = 0
    graph_name = next((m.name for m in cfg.methods if m.mode == "graph"), None)
    for seq in seqs:
        row = f"{seq.name} ({condition_of(seq)})"
        positions: dict[str, np.ndarray] = {}
        for i, m in enumerate(cfg.methods):
            rdir = out_dir / "runs" / seq.name / f"{i}_{m.mode}"
            try:
                _, hit = cached_run(m.mode, seq.root, rdir, _options(m, cfg, model, seq.name))
                reused += hit
            except Exception as exc:  # the runner recorded status "failed" in run.json
                notes.append(f"{m.name} failed on {seq.name}: {exc}")
            if not (rdir / "run.json").is_file():
                cells[(row, m.name)] = tables.Cell(status="failed", note="no run.json")
                continue
            run = load_run(rdir / "run.json")
            cell, entry, xyz = evaluate_run(run, seq.groundtruth, rcfg)
            entry.update(method=m.name, sequence=seq.name, condition=condition_of(seq))
            cells[(row, m.name)] = cell
            entries.append(entry)
            if xyz is not None:
                positions[m.name] = xyz
            if m.name == graph_name and run.status != "failed":
                truth = [tuple(iv) for iv in (seq.truth or {}).get("stationary", [])] if seq.truth else None
                found = [(e["t_s"], e["t_end_s"]) for e in run.record.get("events", []) if e.get("type") == "zupt"]
                detection[seq.name] = interval_scores(found, truth) if truth is not None else {"detected_s": sum(b - a for a, b in found)}
        if cfg.plots:
            gt = seq.groundtruth.positions if seq.groundtruth is not None else None
            fig = plots.trajectory_figure(positions, gt, floor_plan(seq), title=row)
            plots.save_png(fig, out_dir / "plots" / f"traj_{seq.name}.png")
    shape = tables.TableShape(f"ATE (m), hand-held, {cfg.align} alignment", tuple(m.name for m in cfg.methods))
    table = tables.build_table(shape, cells)
    by_cond = _by_condition(table, seqs)
    result = {"config": to_dict(cfg), "code_revision": code_revision(), "model": str(model) if model else None,
              "table": tables.to_dict(table), "by_condition": tables.to_dict(by_cond), "standstill_detection": detection,
              "runs": entries, "runs_reused": int(reused), "notes": notes}
    out_dir.mkdir(parents=True, exist_ok=True)
    save_yaml(out_dir / "config.yaml", cfg)
    atomic.write_text(out_dir / "zupt.json", json.dumps(result, indent=2))
    atomic.write_text(out_dir / "zupt.md", _markdown(table, by_cond, detection, seqs, cfg, notes))
    return result


def _by_condition(table: tables.Table, seqs: list[Sequence]) -> tables.Table:
    """Mean ATE per condition and method (only over sequences where the method gave a value)."""
    cond = {f"{s.name} ({condition_of(s)})": condition_of(s) for s in seqs}
    cells = {}
    for c in sorted(set(cond.values())):
        rows = [r for r in table.rows if cond[r] == c]
        for col in table.columns:
            vals = [table.cell(r, col).value for r in rows if table.cell(r, col).has_value]
            cells[(c, col)] = tables.Cell(float(np.mean(vals))) if len(vals) == len(rows) else tables.Cell(status="n/a", note=f"{len(vals)}/{len(rows)} sequences")
    shape = tables.TableShape("Mean ATE (m) per condition", table.shape.columns)
    return tables.build_table(shape, cells, footnotes=["n/a here: the method has no value on some sequence of that condition."], mean_row=False)


def _fmt(x: float | None, spec: str = ".2f") -> str:
    return "–" if x is None else format(x, spec)


def _markdown(table: tables.Table, by_cond: tables.Table, detection: dict, seqs: list[Sequence], cfg: ZuptStudyConfig, notes: list[str]) -> str:
    lines = ["# ZUPT study: zero-velocity information in benign and smoke conditions", "",
             f"{len(seqs)} hand-held sequences; graph measurements: {'oracle ' + cfg.oracle if cfg.oracle else 'network'}; methods: " + ", ".join(f"{m.name} (`{m.mode}`{' ' + json.dumps(m.params) if m.params else ''})" for m in cfg.methods) + ".", "",
             tables.to_markdown(table), tables.to_markdown(by_cond)]
    if detection:
        lines += ["## Standstill detection of the graph vs true stationary intervals", "",
                  "| sequence | true still (s) | detected (s) | precision | recall | F1 |", "|---|---:|---:|---:|---:|---:|"]
        for name, d in detection.items():
            lines.append(f"| {name} | {_fmt(d.get('truth_s'), '.1f')} | {d['detected_s']:.1f} | {_fmt(d.get('precision'))} | "
                         f"{_fmt(d.get('recall'))} | {_fmt(d.get('f1'))} |")
        lines.append("")
    if cfg.plots:
        lines += [" ".join(f"![{s.name}](plots/traj_{s.name}.png)" for s in seqs), ""]
    lines += ["## Caveats", "",
              "- One run per method and sequence (no seeds spread): differences of a few centimetres are not significant.",
              "- The graph's standstill detector runs on the hand-held body IMU, which is rarely truly still while walking; "
              "the foot IMU's stance phases are what ZUPT-INS uses, so the two see different zero-velocity information.",
              "- ATE after alignment rewards a good trajectory shape; the yaw drift of the inertial methods is unobservable and shows as error.",
              "- Precision and recall are time overlaps with the simulator's stationary intervals (keyframe resolution).",
              "- Smoke is simulated (the RGB image fades, LWIR barely changes); real smoke also carries heat and moves."]
    if notes:
        lines += ["", "## Problems", ""] + [f"- {n}" for n in notes]
    return "\n".join(lines) + "\n"
