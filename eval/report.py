"""``hybrid-tio report``: paper-shaped ATE tables (hand-held: Table IV shape; robot: Table V shape)
from any folder of runs, with trajectory plots, as ``report.md`` + ``plots/*.png`` + ``report.json``.

Each run's ground truth comes from the sequence named in its ``run.json``; the method (column) is
the run's ``label`` or its mode's method name (``run_index.MODE_METHODS``).
"""
from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from hybrid_tio.core import atomic
from hybrid_tio.core.config_tree import from_dict, save_yaml, to_dict
from hybrid_tio.core.errors import ConfigError, DataError
from hybrid_tio.core.sequence import Sequence
from hybrid_tio.eval import metrics, plots, tables
from hybrid_tio.eval.run_index import RunRecord, find_runs

MISALIGNED_S = 0.05
"""|time offset| (s) in the simulator's truth above which a row is marked as time-misaligned (*)."""


@dataclass
class ReportConfig:
    """Settings of ``hybrid-tio report``."""

    align: Literal["se3", "sim3", "none"] = "se3"
    """Alignment of each estimate onto ground truth before ATE (the paper's ATE: rigid alignment)."""
    max_dt_s: float = 0.02
    """Maximum stamp difference when associating estimate and ground-truth poses, s."""
    decimals: int = 4
    """Decimals of table values (the paper prints 4), m."""
    plots: bool = True
    """Write one trajectory plot per sequence."""


_ALIGN_CAVEAT = {
    "se3": "- Rigid (se3) alignment absorbs a constant frame offset; drift it cannot absorb shows as error.",
    "sim3": "- sim3 alignment also absorbs a wrong scale, flattering methods whose scale is off "
            "(see `scale` in report.json).",
    "none": "- No alignment: the error includes any offset between the estimator's world frame and the ground truth's.",
}


def floor_plan(seq: Sequence) -> np.ndarray | None:
    """(S,2,2) world x-y outlines of the scene's obstacles (m), rebuilt from the simulator config that
    ``sequence.yaml`` records; None for sequences without one (real data) or from an incompatible
    simulator version."""
    sim = (getattr(seq, "meta", None) or {}).get("simulator") or {}
    if "config" not in sim:
        return None
    from hybrid_tio.sim.config import SimConfig
    from hybrid_tio.sim.scene import build_scene
    from hybrid_tio.sim.simulate import _rng

    try:
        cfg = from_dict(SimConfig, sim["config"], f"{seq.root / 'sequence.yaml'}: simulator.config")
    except ConfigError:
        return None
    return build_scene(cfg.scenario, _rng(cfg, "scene"), cfg.scene).floor_plan_segments()


def evaluate_run(run: RunRecord, gt, cfg: ReportConfig) -> tuple[tables.Cell, dict, np.ndarray | None]:
    """Table cell (ATE, m), JSON entry and aligned positions (N,3) for the plot of one run;
    failed runs and runs whose metric cannot be computed give a cell without a value."""
    entry: dict = {"folder": str(run.folder), "method": run.method, "mode": run.mode, "status": run.status}
    if run.status == "failed":
        return tables.Cell(status="failed"), entry, None
    if gt is None:
        entry["error"] = "sequence has no ground truth"
        return tables.Cell(status="n/a", note=entry["error"]), entry, None
    try:
        res = metrics.evaluate_result(gt, run.trajectory(), align=cfg.align, max_dt=cfg.max_dt_s)
    except (metrics.MetricsError, DataError) as exc:
        entry["error"] = str(exc)
        return tables.Cell(status="n/a", note=str(exc)), entry, None
    summary = res.summary()
    entry["metrics"] = {k: None if isinstance(v, float) and not math.isfinite(v) else v for k, v in summary.items()}
    if run.was_lost:
        entry["lost_intervals_s"] = [list(iv) for iv in run.lost_intervals_s]
    status: tables.CellStatus = "lost" if run.was_lost else "ok"
    return tables.Cell(summary["ate_rmse_m"], status), entry, res.est_poses[:, :3, 3]


def _slug(s: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", s).strip("_") or "sequence"


def build_report(runs_dir: str | Path, out_dir: str | Path, cfg: ReportConfig | None = None) -> dict:
    """Evaluate every run below ``runs_dir`` and write ``report.md``, ``report.json`` and
    ``plots/<platform>_<sequence>.png`` into ``out_dir``. Returns the JSON dict.

    Two runs of the same method on the same sequence are ambiguous: ``DataError`` names both
    (give one of them a ``label`` in its run.json).
    """
    cfg = cfg or ReportConfig()
    out_dir = Path(out_dir)
    runs = find_runs(runs_dir)
    seqs: dict[Path, Sequence] = {}
    by_platform: dict[str, dict[tuple[str, str], tables.Cell]] = {}
    marks: dict[str, dict[str, str]] = {}
    seen: dict[tuple[str, str], Path] = {}
    positions: dict[tuple[str, str], dict[str, np.ndarray]] = {}
    entries, skipped = [], []
    for run in runs:
        if run.sequence_path is None:
            skipped.append(f"{run.folder / 'run.json'}: sequence {run.record['sequence']!r} not found")
            continue
        if run.sequence_path not in seqs:
            seq = Sequence.open(run.sequence_path)
            other = next((p for p, s in seqs.items() if s.name == seq.name), None)
            if other is not None:
                raise DataError(run.sequence_path / "sequence.yaml",
                                f"sequence name {seq.name!r} is also the name of {other}; table rows need unique names")
            seqs[run.sequence_path] = seq
        seq = seqs[run.sequence_path]
        key = (seq.name, run.method)
        if key in seen:
            first = seen[key] / "run.json"
            raise DataError(run.folder / "run.json", f"second run of {run.method!r} on {seq.name!r} (first: {first}); "
                                                     "set a distinct 'label' in run.json")
        seen[key] = run.folder
        cell, entry, xyz = evaluate_run(run, seq.groundtruth, cfg)
        entry.update(sequence=seq.name, platform=seq.platform, sequence_path=str(run.sequence_path),
                     time_offset_s=run.record.get("time_offset_s"))
        entries.append(entry)
        by_platform.setdefault(seq.platform, {})[key] = cell
        offset = (seq.truth or {}).get("time_offset_imu_s")
        if offset is not None and abs(float(offset)) > MISALIGNED_S:
            marks.setdefault(seq.platform, {})[seq.name] = "*"
        if xyz is not None:
            positions.setdefault((seq.platform, seq.name), {})[run.method] = xyz

    md = ["# hybrid-tio report", "",
          f"{len(entries)} runs on {len(seqs)} sequences from `{runs_dir}`. ATE = RMSE of position error (m) "
          f"after {cfg.align} alignment, poses associated within {cfg.max_dt_s} s.", ""]
    report: dict = {"config": to_dict(cfg), "runs": entries, "skipped": skipped, "tables": {}}
    for platform, shape in (("handheld", tables.HANDHELD), ("robot", tables.ROBOT)):
        if platform not in by_platform:
            continue
        misaligned = marks.get(platform)
        notes = [f"\\* sensor time misalignment above {MISALIGNED_S} s (simulator truth)."] if misaligned else []
        table = tables.build_table(shape, by_platform[platform], marks.get(platform), notes)
        report["tables"][platform] = tables.to_dict(table)
        md += [f"## {platform}", "", tables.to_markdown(table, cfg.decimals)]
        why = [f"- n/a {e['sequence']} / {e['method']}: {e['error']}" for e in entries
               if e["platform"] == platform and "error" in e]
        if why:
            md += why + [""]
        md += _clock_notes([e for e in entries if e["platform"] == platform])
        if cfg.plots:
            md += _plot_row(platform, table.rows, positions, seqs, out_dir)
    md += ["## Caveats", "", _ALIGN_CAVEAT[cfg.align],
           "- A lost run's ATE covers only the poses it output; means over fewer sequences are not comparable.",
           "- One run per method and sequence: no spread across seeds, so small differences are not significant.",
           "- Data are simulated; absolute numbers do not transfer to the paper's real sequences."]
    if skipped:
        md += ["", "Skipped runs:", ""] + [f"- {s}" for s in skipped]
    out_dir.mkdir(parents=True, exist_ok=True)
    atomic.write_text(out_dir / "report.md", "\n".join(md) + "\n")
    save_yaml(out_dir / "config.yaml", cfg)
    atomic.write_text(out_dir / "report.json", json.dumps(report, indent=2))
    return report


def _clock_notes(entries: list[dict]) -> list[str]:
    """Which runs moved their IMU onto the camera clock (``run.json`` ``time_offset_s``, ``factors/clock.py``),
    as Markdown lines; none when no run applied an offset."""
    used = [f"{e['sequence']} / {e['method']}: {e['time_offset_s']:+.3f} s" for e in entries
            if isinstance(e.get("time_offset_s"), (int, float)) and e["time_offset_s"] != 0.0]
    if not used:
        return []
    return ["Camera-IMU clock offset applied (run.json `time_offset_s`; other runs used the raw IMU clock):", "",
            *(f"- {u}" for u in used), ""]


def _plot_row(platform: str, rows: list[str], positions: dict, seqs: dict[Path, Sequence], out_dir: Path) -> list[str]:
    """One trajectory plot per sequence of a table, laid out as a Markdown row of images."""
    by_name = {s.name: s for s in seqs.values() if s.platform == platform}
    images = []
    for name in rows:
        seq = by_name[name]
        gt = seq.groundtruth.positions if seq.groundtruth is not None else None
        fig = plots.trajectory_figure(positions.get((platform, name), {}), gt, floor_plan(seq), title=name)
        rel = f"plots/{platform}_{_slug(name)}.png"
        plots.save_png(fig, out_dir / rel)
        images.append(f"![{name}]({rel})")
    if not images:
        return []
    header, rule = "| " + " | ".join(rows) + " |", "|" + "|".join(":---:" for _ in rows) + "|"
    return [header, rule, "| " + " | ".join(images) + " |", ""]
