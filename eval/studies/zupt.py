"""``hybrid-tio study zupt``: DeepTIO's Fig. 7(d) with the ground truth the paper lacked in smoke.

On the smoke hand-held sequences below ``--data`` (truth condition or tag ``smoke``; with a suite
``manifest.yaml``: of all its splits unless one is chosen; benign ones optionally, for contrast) it
runs the hybrid graph, DeepTIO end to end, the foot-mounted ZUPT-aided INS and RGB VIO (optionally
the graph without standstill factors and IMU-only strapdown), each through the cache of
``studies.cache``, and reports per sequence and method:

* ATE after rigid (se3) alignment, m, and as % of the ground-truth path length over the run's span;
* ATE after similarity (sim3) alignment, m, and the sim3 scale factor;
* the shape similarity of each method with the ZUPT INS (``shape_similarity``: Umeyama alignment of
  the ZUPT track onto the method's, as the paper compared DeepTIO with ZUPT by eye);
* how well the graph's standstill detection matches the simulator's stationary intervals;

and writes ``zupt.md``, ``zupt.json`` and one top-view plot per sequence over the floor plan.
A failed or lost method stays in every table, marked so, with its reason.
"""
from __future__ import annotations

import json
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from hybrid_tio.app.executor import Executor, LocalExecutor, run_tasks
from hybrid_tio.app.runner import RunOptions
from hybrid_tio.core import atomic
from hybrid_tio.core.config_tree import save_yaml, to_dict
from hybrid_tio.core.errors import ConfigError, DataError
from hybrid_tio.core.sequence import Sequence
from hybrid_tio.core.trajectory import Trajectory, read_tum
from hybrid_tio.eval import metrics, plots, tables
from hybrid_tio.eval.report import MISALIGNED_S, ReportConfig, _slug, evaluate_run, floor_plan
from hybrid_tio.eval.run_index import find_sequence_dirs, load_run
from hybrid_tio.eval.studies.cache import cached_run, code_revision
from hybrid_tio.eval.tables import number_text


@dataclass
class MethodSpec:
    """One compared method: a run mode plus its options."""

    name: str = "hybrid-tio graph"
    """Column name in the tables (unique within a study)."""
    mode: str = "graph"
    """Run mode (``hybrid-tio run --mode``)."""
    camera: Literal["rgb", "thermal"] = "rgb"
    """Camera of the ``vio`` mode (ignored by the others)."""
    params: dict[str, Any] = field(default_factory=dict)
    """Dotted-key overrides of the mode's config tree, typed values (``RunOptions.params``)."""


ZUPT_NAME = "ZUPT INS (foot)"
"""Name of the ZUPT INS column, the default reference of the shape comparison."""


def default_methods() -> list[MethodSpec]:
    """The four methods of the study: graph, DeepTIO end to end, ZUPT INS, RGB VIO."""
    return [MethodSpec("hybrid-tio graph", "graph"), MethodSpec("DeepTIO", "end2end"), MethodSpec(ZUPT_NAME, "zupt"),
            MethodSpec("VIO (RGB)", "vio", camera="rgb")]


def extra_methods() -> list[MethodSpec]:
    """Cheap extra columns: the graph without its zero-velocity factors, and IMU-only strapdown."""
    return [MethodSpec("graph, no standstill", "graph", params={"standstill.enabled": False}),
            MethodSpec("IMU only", "imu")]


@dataclass
class ZuptStudyConfig:
    """Settings of the ZUPT study."""

    methods: list[MethodSpec] = field(default_factory=default_methods)
    """Methods compared, in column order."""
    extras: bool = False
    """Append ``extra_methods()`` (graph without standstill factors, IMU only) to ``methods``."""
    conditions: list[str] = field(default_factory=lambda: ["smoke"])
    """Selected visibility conditions: a sequence is in condition c when its simulator truth says
    ``condition: c`` or it is tagged c. Add ``benign`` for contrast."""
    split: str | None = None
    """With a suite ``manifest.yaml`` in --data: only this split (train, val or test); None = all
    splits. Ignored without a manifest (then every sequence below --data is a candidate)."""
    oracle: str | None = None
    """Graph measurements: None = the network (the shipped model unless --model); ``"sigma_rot_rad,sigma_trans_m"``
    = the ground-truth oracle, noise seeded per sequence."""
    shape_reference: str = ZUPT_NAME
    """Method whose trajectory every other one is compared with in shape (``shape_similarity``)."""
    max_dt_s: float = 0.02
    """Association tolerance between two trajectories' stamps (estimate/truth and method/reference), s."""
    plots: bool = True
    """Write one top-view plot per sequence (over the floor plan when the simulator recorded one)."""

    def all_methods(self) -> list[MethodSpec]:
        """``methods`` plus the extras when enabled; ``ConfigError`` for repeated names or an unknown reference."""
        ms = list(self.methods) + (extra_methods() if self.extras else [])
        names = [m.name for m in ms]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ConfigError(f"study zupt: method names must be unique, repeated: {dup}")
        if self.shape_reference not in names:
            raise ConfigError(f"study zupt: shape_reference {self.shape_reference!r} is not one of the methods {names}")
        return ms


# --- shape similarity -------------------------------------------------------------------------


def shape_similarity(target: Trajectory, source: Trajectory, max_dt: float) -> dict:
    """Shape agreement of ``source`` (e.g. the ZUPT track) with ``target`` (e.g. the graph), both world-frame
    positions in m.

    Poses are associated in time (``metrics.associate``, nearest stamp within ``max_dt`` s, one to one);
    with matched positions ``p_i`` (target) and ``q_i`` (source), i = 1..N:

    * ``rms_se3_m``  = min over (R, t) of sqrt(mean |p_i - (R q_i + t)|^2)  (Umeyama, rigid);
    * ``rms_sim3_m`` = the same over (s, R, t) with ``s R q_i + t``; ``scale`` = that s (> 1: source too small);
    * ``spread_m``   = sqrt(mean |p_i - mean(p)|^2), the target's RMS radius;
    * ``similarity`` = 1 - rms_sim3 / spread, in [0, 1] (s = 0 is feasible, so rms_sim3 <= spread):
      1 = the same shape up to scale, 0 = no better than a point; ``disparity`` = (rms_sim3 / spread)^2
      is the Procrustes disparity with the target as reference;
    * ``rigid_similarity`` = 1 - rms_se3 / spread (scale errors count; negative when worse than a point).

    Raises ``metrics.MetricsError`` (fewer than 3 matches, degenerate geometry).
    """
    i_t, i_s = metrics.associate(target, source, max_dt)
    if len(i_t) < 3:
        raise metrics.MetricsError(f"only {len(i_t)} time-matched pose(s) within {max_dt} s; "
                                   "the shape comparison needs 3")
    p, q = target.positions[i_t], source.positions[i_s]

    def rms(A: metrics.Alignment) -> float:
        return metrics.rmse(np.linalg.norm(p - (A.s * q @ A.R.T + A.t), axis=1))

    se3, sim3 = metrics.umeyama(q, p, with_scale=False), metrics.umeyama(q, p, with_scale=True)
    spread = float(np.sqrt(np.mean(np.sum((p - p.mean(axis=0)) ** 2, axis=1))))
    r_se3, r_sim3 = rms(se3), rms(sim3)
    return {"n_matched": int(len(i_t)), "rms_se3_m": r_se3, "rms_sim3_m": r_sim3, "scale": float(sim3.s),
            "spread_m": spread, "similarity": 1.0 - r_sim3 / spread, "disparity": (r_sim3 / spread) ** 2,
            "rigid_similarity": 1.0 - r_se3 / spread}


# --- standstill detection ---------------------------------------------------------------------


def _union(iv: list[tuple[float, float]]) -> list[tuple[float, float]]:
    out: list[list[float]] = []
    for a, b in sorted((float(a), float(b)) for a, b in iv if b > a):
        if out and a <= out[-1][1]:
            out[-1][1] = max(out[-1][1], b)
        else:
            out.append([a, b])
    return [(a, b) for a, b in out]


def interval_scores(detected: list[tuple[float, float]], truth: list[tuple[float, float]]) -> dict:
    """Time-overlap scores of detected against true intervals (s): precision = |D & T| / |D|,
    recall = |D & T| / |T|, F1; None where a denominator is zero. Overlaps within a list merge."""
    D, T = _union(detected), _union(truth)
    inter = sum(max(0.0, min(b, d) - max(a, c)) for a, b in D for c, d in T)
    ld, lt = sum(b - a for a, b in D), sum(b - a for a, b in T)
    p = inter / ld if ld > 0 else None
    r = inter / lt if lt > 0 else None
    f1 = 2 * p * r / (p + r) if p is not None and r is not None and p + r > 0 else None
    return {"detected_s": ld, "truth_s": lt, "overlap_s": inter, "precision": p, "recall": r, "f1": f1}


# --- selection ----------------------------------------------------------------------------------


def condition_of(seq: Sequence) -> str:
    """The sequence's visibility condition: simulator truth, else a known tag, else ``unknown``."""
    cond = (seq.truth or {}).get("condition")
    if cond:
        return str(cond)
    return next((c for c in ("smoke", "dark", "poor", "benign") if c in seq.tags), "unknown")


def in_condition(seq: Sequence, condition: str) -> bool:
    """True when the simulator truth gives ``condition`` or the sequence is tagged with it."""
    return (seq.truth or {}).get("condition") == condition or condition in seq.tags


def select_sequences(data_dir: Path, cfg: ZuptStudyConfig) -> list[Sequence]:
    """Hand-held sequences of the selected conditions (and split), in the manifest's or path order."""
    data_dir = Path(data_dir)
    manifest = data_dir / "manifest.yaml"
    if manifest.is_file():
        from hybrid_tio.core.manifest import read_manifest

        lists = read_manifest(data_dir)
        key = "val" if cfg.split == "validation" else cfg.split
        if key is not None and key not in lists:
            raise DataError(manifest, f"no split {cfg.split!r}; the manifest has {sorted(lists)}")
        paths = list(dict.fromkeys(p for k, ps in lists.items() if key in (None, k) for p in ps))
    else:
        paths = find_sequence_dirs(data_dir)
    seqs = [s for s in map(Sequence.open, paths)
            if s.platform == "handheld" and any(in_condition(s, c) for c in cfg.conditions)]
    where = f" of split {cfg.split!r}" if cfg.split and manifest.is_file() else ""
    if not seqs:
        raise DataError(data_dir, f"no hand-held sequence in condition {' or '.join(cfg.conditions)}{where} "
                                  "below this folder")
    names = [s.name for s in seqs]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise DataError(data_dir, f"sequence names must be unique, repeated: {dup}")
    return seqs


# --- one sequence -------------------------------------------------------------------------------


def _options(m: MethodSpec, cfg: ZuptStudyConfig, model: Path | None, seq_name: str) -> RunOptions:
    """Run options of one method on one sequence (graph methods get the oracle when configured)."""
    opts = RunOptions(model=model, camera=m.camera, params=dict(m.params))
    if m.mode == "graph" and cfg.oracle is not None:
        opts.oracle, opts.seed = cfg.oracle, zlib.crc32(seq_name.encode())
    return opts


def _span_length(gt: Trajectory, t0: float, t1: float) -> float:
    """Ground-truth path length (m) between stamps t0 and t1 (s), at the truth's full rate."""
    keep = (gt.stamps_s >= t0) & (gt.stamps_s <= t1)
    return float(np.linalg.norm(np.diff(gt.positions[keep], axis=0), axis=1).sum())


def _score(run_dir: Path, gt: Trajectory | None,
           cfg: ZuptStudyConfig) -> tuple[dict, tables.Cell, np.ndarray | None, Trajectory | None]:
    """Metrics of one run: (JSON entry, se3 ATE cell, se3-aligned positions for the plot, raw trajectory)."""
    run = load_run(run_dir / "run.json")
    cell, entry, xyz = evaluate_run(run, gt, ReportConfig(align="se3", max_dt_s=cfg.max_dt_s))
    for k in ("metrics", "method"):  # replaced by the study's own numbers and column name
        entry.pop(k, None)
    entry.update(status=cell.status, wall_s=run.record.get("wall_s"))
    if not cell.has_value:
        return entry, tables.Cell(status=cell.status, note=entry.get("error", "")), None, None
    traj = run.trajectory()
    se3 = metrics.evaluate_result(gt, traj, align="se3", max_dt=cfg.max_dt_s)
    sim3 = metrics.evaluate_result(gt, traj, align="sim3", max_dt=cfg.max_dt_s)
    length = _span_length(gt, float(se3.stamps_s[0]), float(se3.stamps_s[-1]))
    ate = metrics.rmse(se3.ate_errors_m)
    entry.update(ate_se3_m=ate, path_length_m=length, ate_percent=100.0 * ate / length if length > 0 else None,
                 ate_sim3_m=metrics.rmse(sim3.ate_errors_m), scale_sim3=float(sim3.alignment.s),
                 n_matched=se3.n_matched)
    return entry, cell, xyz, traj


def _foot_truth_ate(seq: Sequence, traj: Trajectory, max_dt: float) -> dict | None:
    """ZUPT INS against the simulator's foot truth (``truth/foot_groundtruth.tum``): the INS error alone."""
    path = seq.root / "truth" / "foot_groundtruth.tum"
    if not path.is_file():
        return None
    try:
        s = metrics.evaluate(read_tum(path), traj, align="se3", max_dt=max_dt)
    except metrics.MetricsError as exc:
        return {"error": str(exc)}
    return {"ate_se3_m": s["ate_rmse_m"], "path_length_m": s["path_length_m"]}


def _study_sequence(seq: Sequence, methods: list[MethodSpec], cfg: ZuptStudyConfig, model: Path | None,
                    out_dir: Path) -> tuple[dict, int]:
    """Run (cached) and score every method on one sequence; returns (JSON entry, runs reused)."""
    gt = seq.groundtruth
    entry: dict[str, Any] = {"sequence": seq.name, "condition": condition_of(seq), "path": str(seq.root),
                             "time_offset_imu_s": (seq.truth or {}).get("time_offset_imu_s"),
                             "path_length_m": gt.path_length() if gt is not None else None, "methods": {}, "cells": {}}
    trajs: dict[str, Trajectory] = {}
    positions: dict[str, np.ndarray] = {}
    reused = 0
    for m in methods:
        rdir = out_dir / "runs" / _slug(seq.name) / _slug(m.name)
        try:
            reused += cached_run(m.mode, seq.root, rdir, _options(m, cfg, model, seq.name))[1]
        except Exception as exc:  # the runner recorded status "failed" in run.json; the study goes on
            error = f"{type(exc).__name__}: {exc}"
            e, cell = {"status": "failed", "error": error}, tables.Cell(status="failed", note=error)
            xyz, traj = None, None
        else:
            e, cell, xyz, traj = _score(rdir, gt, cfg)
        e.update(mode=m.mode, folder=str(rdir))
        entry["methods"][m.name], entry["cells"][m.name] = e, cell
        status = e.get("status", "failed")
        label = m.name if status == "ok" else f"{m.name} ({status})"
        positions[label] = xyz if xyz is not None else np.zeros((0, 3))  # in the legend even without a track
        if traj is not None:
            trajs[m.name] = traj
    entry["shape"] = _shapes(trajs, gt, entry["methods"], cfg)
    zupt = next((m.name for m in methods if m.mode == "zupt" and m.name in trajs), None)
    if zupt is not None:
        entry["zupt_vs_foot_truth"] = {"method": zupt, **(_foot_truth_ate(seq, trajs[zupt], cfg.max_dt_s) or {})}
    entry["standstill_detection"] = _standstill(seq, entry["methods"], methods)
    if cfg.plots:
        fig = plots.trajectory_figure(positions, gt.positions if gt is not None else None, floor_plan(seq),
                                      title=f"{seq.name} ({condition_of(seq)}), se3-aligned")
        rel = f"plots/traj_{_slug(seq.name)}.png"
        plots.save_png(fig, out_dir / rel)
        entry["plot"] = rel
    return entry, reused


def _shapes(trajs: dict[str, Trajectory], gt: Trajectory | None, scored: dict[str, dict], cfg: ZuptStudyConfig) -> dict:
    """Shape similarity of the reference (ZUPT) with every other method and with the ground truth."""
    ref = cfg.shape_reference
    if ref not in trajs:
        why = f"{ref} has no trajectory ({scored.get(ref, {}).get('status', 'missing')})"
        return {name: {"status": "n/a", "error": why} for name in scored if name != ref}
    targets = {name: trajs.get(name) for name in scored if name != ref}
    if gt is not None:
        targets["ground truth"] = gt
    out = {}
    for name, traj in targets.items():
        if traj is None:
            out[name] = {"status": "n/a", "error": f"{name} has no trajectory ({scored[name].get('status')})"}
            continue
        try:
            out[name] = {"status": "ok", **shape_similarity(traj, trajs[ref], cfg.max_dt_s)}
        except metrics.MetricsError as exc:
            out[name] = {"status": "n/a", "error": str(exc)}
    return out


def _standstill(seq: Sequence, scored: dict[str, dict], methods: list[MethodSpec]) -> dict | None:
    """The first graph method's zero-velocity events against the simulator's stationary intervals."""
    graph = next((m.name for m in methods if m.mode == "graph"), None)
    if graph is None or scored[graph]["status"] == "failed":
        return None
    events = load_run(Path(scored[graph]["folder"]) / "run.json").record.get("events", [])
    found = [(e["t_s"], e["t_end_s"]) for e in events if e.get("type") == "zupt"]
    truth = (seq.truth or {}).get("stationary")
    if truth is None:
        return {"method": graph, "detected_s": float(sum(b - a for a, b in found))}
    return {"method": graph, **interval_scores(found, [tuple(iv) for iv in truth])}


# --- the study ------------------------------------------------------------------------------------


def _study_sequence_task(job: tuple[Path, list[MethodSpec], ZuptStudyConfig, Path | None, Path]) -> tuple[dict, int]:
    root, methods, cfg, model, out_dir = job
    return _study_sequence(Sequence.open(root), methods, cfg, model, out_dir)


def run_study(data_dir: str | Path, model_dir: str | Path | None, out_dir: str | Path,
              cfg: ZuptStudyConfig | None = None, executor: Executor | None = None) -> dict:
    """Run (cached) every method on every selected sequence, one task per sequence on ``executor`` (an
    entered ``hybrid_tio.app.executor`` executor; default: this process); write ``zupt.md``,
    ``zupt.json`` and ``plots/traj_<sequence>.png`` into ``out_dir``. Returns the JSON dict."""
    cfg = cfg or ZuptStudyConfig()
    methods = cfg.all_methods()
    out_dir = Path(out_dir)
    model = Path(model_dir) if model_dir is not None else None
    seqs = select_sequences(Path(data_dir), cfg)
    tasks = [(seq.name, (seq.root, methods, cfg, model, out_dir)) for seq in seqs]
    done = run_tasks(executor or LocalExecutor(1), _study_sequence_task, tasks, what="zupt study sequences")
    per_seq = [entry for entry, _ in done.values()]
    reused = sum(r for _, r in done.values())
    names = [m.name for m in methods]
    rows = [f"{e['sequence']} ({e['condition']})" for e in per_seq]
    tabs = {key: _cross_table(title, key, per_seq, rows, names) for key, title in _CROSS_TABLES.items()}
    result = {"config": to_dict(cfg), "code_revision": code_revision(),
              "model": str(model) if model else "shipped (models/compact)",
              "data": str(data_dir), "sequences": [{k: v for k, v in e.items() if k != "cells"} for e in per_seq],
              "tables": {k: tables.to_dict(t) for k, t in tabs.items()},
              "runs_total": len(seqs) * len(methods), "runs_reused": int(reused)}
    out_dir.mkdir(parents=True, exist_ok=True)
    save_yaml(out_dir / "config.yaml", cfg)
    atomic.write_text(out_dir / "zupt.json", json.dumps(result, indent=2))
    atomic.write_text(out_dir / "zupt.md", _markdown(per_seq, tabs, methods, cfg, Path(data_dir)))
    return result


_CROSS_TABLES = {"ate_se3_m": "ATE (m), se3 alignment",
                 "ate_percent": "ATE (% of ground-truth path length), se3 alignment",
                 "ate_sim3_m": "ATE (m), sim3 alignment"}


def _cross_table(title: str, key: str, per_seq: list[dict], rows: list[str], names: list[str]) -> tables.Table:
    """Rows = sequences, columns = methods, cells = ``key`` of each scored run (failed/lost kept)."""
    cells = {}
    for row, e in zip(rows, per_seq):
        for n in names:
            base = e["cells"][n]
            value = e["methods"][n].get(key) if base.has_value else None
            cells[(row, n)] = tables.Cell(value, base.status, base.note) if base.has_value else base
    return tables.build_table(tables.TableShape(title, tuple(names)), cells, rows=rows)


# --- Markdown -------------------------------------------------------------------------------------


def _cell_text(e: dict, key: str, spec: str) -> str:
    if e.get("status") in ("ok", "lost") and e.get(key) is not None:
        return number_text(e[key], spec) + (tables.LOST_MARK if e["status"] == "lost" else "")
    return str(e.get("status", "missing"))


def _sequence_table(e: dict, names: list[str]) -> list[str]:
    """Rows = metrics, columns = methods, for one sequence."""
    ms = e["methods"]
    rows = [("status", None, None), ("ATE se3 (m)", "ate_se3_m", ".4f"), ("ATE (% of distance)", "ate_percent", ".2f"),
            ("ATE sim3 (m)", "ate_sim3_m", ".4f"), ("sim3 scale", "scale_sim3", ".3f"),
            ("matched poses", "n_matched", "d"), ("run time (s)", "wall_s", ".1f")]
    lines = ["| | " + " | ".join(names) + " |", "|---|" + "|".join(":---:" for _ in names) + "|"]
    for label, key, spec in rows:
        if key is None:
            vals = [ms[n].get("status", "missing") for n in names]
        elif key == "wall_s":
            vals = [number_text(ms[n].get("wall_s"), spec) for n in names]
        else:
            vals = [_cell_text(ms[n], key, spec) for n in names]
        lines.append(f"| {label} | " + " | ".join(vals) + " |")
    return lines + [""]


def _shape_table(e: dict, ref: str) -> list[str]:
    lines = [f"Shape of **{ref}** aligned onto each trajectory:", "",
             "| target | matched | RMS se3 (m) | RMS sim3 (m) | sim3 scale | spread (m) | similarity | rigid "
             "similarity |",
             "|---|---:|---:|---:|---:|---:|---:|---:|"]
    for name, s in e["shape"].items():
        if s["status"] != "ok":
            lines.append(f"| {name} | n/a: {s['error']} | | | | | | |")
            continue
        lines.append(f"| {name} | {s['n_matched']} | {s['rms_se3_m']:.3f} | {s['rms_sim3_m']:.3f} | {s['scale']:.3f} | "
                     f"{s['spread_m']:.2f} | {s['similarity']:.3f} | {s['rigid_similarity']:.3f} |")
    return lines + [""]


def _markdown(per_seq: list[dict], tabs: dict[str, tables.Table], methods: list[MethodSpec], cfg: ZuptStudyConfig,
              data: Path) -> str:
    names = [m.name for m in methods]
    n = len(per_seq)
    conds = sorted({e["condition"] for e in per_seq})
    split = ("" if not (data / "manifest.yaml").is_file() else
             "; from the suite manifest, " + ("all splits" if cfg.split is None else f"split {cfg.split}"))
    lines = ["# ZUPT study: DeepTIO Fig. 7(d) against ground truth", "",
             f"{n} hand-held sequence(s) of `{data}` in condition {' or '.join(cfg.conditions)} (simulator truth or "
             f"tag){split}. "
             f"Graph measurements: {'oracle ' + cfg.oracle if cfg.oracle else 'the network'}. Methods: "
             + ", ".join(f"{m.name} (`{m.mode}`{', camera ' + m.camera if m.mode == 'vio' else ''}"
                         f"{' ' + json.dumps(m.params) if m.params else ''})" for m in methods) + ".", "",
             "Definitions: ATE = RMSE of the position error (m) after aligning the estimate onto the ground truth "
             f"(Umeyama; poses associated within {cfg.max_dt_s} s); **se3** = rotation + translation, **sim3** also a "
             "scale s (s > 1: the estimate was too small). % of distance = se3 ATE / ground-truth path length over "
             "the matched span "
             "(first to last matched stamp, at the truth's full rate) x 100.", ""]
    for key in _CROSS_TABLES:
        lines += [tables.to_markdown(tabs[key], 2 if key == "ate_percent" else 4)]
    lines += ["## Per sequence", ""]
    for e in per_seq:
        path_m = number_text(e['path_length_m'], '.1f')
        lines += [f"### {e['sequence']} ({e['condition']}), ground-truth path {path_m} m", ""]
        lines += _sequence_table(e, names)
        lines += _shape_table(e, cfg.shape_reference)
        foot = e.get("zupt_vs_foot_truth")
        if foot and "ate_se3_m" in foot:
            lines += [f"{foot['method']} against the simulator's *foot* truth: ATE se3 {foot['ate_se3_m']:.4f} m "
                      f"(vs the body truth above: the difference is the foot-to-body offset).", ""]
        d = e.get("standstill_detection")
        if d and "precision" in d:
            lines += [f"Standstill detection of {d['method']} vs the true stationary intervals: "
                      f"true {d['truth_s']:.1f} s, detected {d['detected_s']:.1f} s, "
                      f"precision {number_text(d['precision'], '.2f')}, "
                      f"recall {number_text(d['recall'], '.2f')}, F1 {number_text(d['f1'], '.2f')} (time overlap).", ""]
        if "plot" in e:
            lines += [f"![{e['sequence']}]({e['plot']})", ""]
    problems = [f"- {m} on {e['sequence']}: {r['status']}" + (f" — {r['error']}" if r.get("error") else "")
                for e in per_seq for m, r in e["methods"].items() if r.get("status") not in ("ok",)]
    if problems:
        lines += ["## Failed, lost or unscored runs", ""] + problems + [""]
    lines += ["## Shape similarity", "",
              f"Poses of the target trajectory (p_i) and of {cfg.shape_reference} (q_i) are matched by nearest stamp "
              f"within {cfg.max_dt_s} s (one to one). RMS se3 = min over R, t of sqrt(mean |p_i - (R q_i + t)|²); RMS "
              "sim3 the same with s R q_i + t, and *sim3 scale* that s; spread = sqrt(mean |p_i - mean p|²). "
              "**similarity = 1 - RMS sim3 / spread** (0..1: 1 = the same shape up to scale, 0 = no better than a "
              "single point; (RMS sim3 / spread)² is the Procrustes "
              "disparity, `disparity` in zupt.json); **rigid similarity = 1 - RMS se3 / spread** (also penalises a "
              "scale error; negative when the rigid fit is worse than a point). The *ground truth* row is what a "
              "perfect body trajectory "
              "scores against the foot track: the foot-offset floor of this measure.", "",
              "## Caveats", "",
              f"- {n} sequence(s), one run per method and sequence, no seed spread: no confidence interval can be "
              "given, and differences of a few centimetres or a few tenths of a percent are not significant. Means "
              f"over conditions ({', '.join(conds)}) average very few numbers.",
              f"- {ZUPT_NAME} tracks the **foot** IMU, 0.1–0.3 m from the hand-held body, swinging with each step: its "
              "ATE against the body's ground truth and its shape distance to every body trajectory have a floor of "
              "that size (see its ATE against the foot truth and the *ground truth* shape row).",
              "- The graph's standstill detector sees the hand-held body IMU, which is rarely still while walking; "
              "the ZUPT INS sees the foot's stance phases: the two use different zero-velocity information.",
              "- sim3 alignment absorbs a wrong scale and flatters the methods whose scale is off; the se3 numbers "
              "are the paper's ATE. A sim3 scale is only meaningful for a method whose se3 ATE is small against the "
              "path length.",
              "- A lost run (†) is scored on the poses it output; its % of distance uses the path over that span only.",
              "- The yaw of the inertial methods is unobservable and drifts; alignment removes only its initial value.",
              "- Smoke is simulated (the RGB image fades, LWIR is barely attenuated); real smoke also carries heat "
              "and moves, and the real Fig. 7(d) had no ground truth at all.",
              "- Runs are cached by mode, options, model, sequence files and code revision: any code edit reruns them."]
    off = [e for e in per_seq if abs(float(e.get("time_offset_imu_s") or 0.0)) > MISALIGNED_S]
    if off:
        stamps = ", ".join(f"{e['sequence']} ({e['time_offset_imu_s']:+.3f} s)" for e in off)
        lines.append(f"- IMU clock offset (simulator truth) on {stamps}: the inertial-only methods are stamped on the "
                     "IMU clock, so their errors include that offset.")
    return "\n".join(lines) + "\n"
