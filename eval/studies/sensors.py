"""``hybrid-tio study sensors``: what each sensor adds to the graph, against the single-sensor baselines.

On the sequences of ``--data`` (a suite's ``--split`` from its ``manifest.yaml``, default test; or every sequence
below a plain folder) it runs the graph with each sensor combination the sequence allows (``imu,thermal``, then
each optional sensor added alone, then all of them; ``run --sensors``) and the baselines the sequence's sensors
allow (``zupt`` with a foot IMU, ``wheel`` with wheels, ``vio`` with RGB), each through the cache of
``studies.cache`` and each one task of ``hybrid_tio.app.executor`` (``--executor local|ray``), and reports per
sequence and combination:

* ATE after rigid (se3) alignment, m;
* the fused-state pose ANEES / 6 of the keyframe marginals (``calibration.fused_nees``, first-keyframe yaw
  alignment; graph runs only);
* the run's wall time, s, and the per-keyframe update p95, ms (graph runs only).

Writes ``sensors.md`` and ``sensors.json``. A failed run stays in the tables, marked so, with its reason.
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from hybrid_tio.app.executor import Executor, LocalExecutor, run_tasks
from hybrid_tio.app.runner import RunOptions
from hybrid_tio.core import atomic
from hybrid_tio.core.covariance_file import read_covariance_csv
from hybrid_tio.core.errors import DataError
from hybrid_tio.core.manifest import read_manifest
from hybrid_tio.core.sequence import Sequence
from hybrid_tio.core.trajectory import read_tum
from hybrid_tio.eval import metrics
from hybrid_tio.eval.run_index import find_sequence_dirs
from hybrid_tio.eval.studies.cache import cached_run
from hybrid_tio.eval.studies.calibration import fused_nees
from hybrid_tio.eval.tables import number_text
from hybrid_tio.factors.graph.sensor_selection import available_sensors

BASELINES = (("zupt", "foot"), ("wheel", "wheel"), ("vio", "rgb"))
"""(baseline mode, the sensor it needs)."""


@dataclass
class SensorStudyConfig:
    """What the sensor study runs."""

    split: str = "test"
    """Manifest split of a suite folder (``val`` and ``validation`` are the same)."""
    oracle: str | None = None
    """Feed the graph ground-truth oracle relative poses with these sigmas (``rad,m``) instead of the network."""
    max_dt_s: float = 0.02
    """Association tolerance between trajectory and ground-truth stamps, s."""


def study_sequences(data_dir: Path, split: str) -> list[Path]:
    """The suite's ``split`` when ``data_dir`` has a manifest, else every sequence folder below it."""
    if (data_dir / "manifest.yaml").is_file():
        lists = read_manifest(data_dir)
        key = "val" if split == "validation" else split
        if key not in lists:
            raise DataError(data_dir / "manifest.yaml", f"no split {split!r}; the manifest has {sorted(lists)}")
        return list(lists[key])
    found = find_sequence_dirs(data_dir)
    if not found:
        raise DataError(data_dir, "no sequence folders (sequence.yaml) below this folder")
    return found


def combinations(fusable: tuple[str, ...]) -> list[str]:
    """Sensor lists to run: the body IMU with the thermal camera, then each other sensor added alone, then all."""
    base = [s for s in ("imu", "thermal") if s in fusable]
    extra = [s for s in fusable if s not in base]
    out = [",".join(base)] + [",".join([*base, s]) for s in extra]
    if len(extra) > 1:
        out.append(",".join(fusable))
    return out


def score_run(seq: Sequence, rdir: Path, record: dict, cfg: SensorStudyConfig, graph: bool) -> dict:
    """ATE (m), wall time (s) and, for the graph, update p95 (ms) and fused pose ANEES / 6 of one finished run."""
    gt = seq.groundtruth_or_raise()
    res = metrics.evaluate_result(gt, read_tum(rdir / "trajectory.tum"), max_dt=cfg.max_dt_s)
    out = {"status": record["status"], "ate_m": float(res.summary()["ate_rmse_m"]), "wall_s": record.get("wall_s")}
    if graph:
        out["update_ms_p95"] = record.get("update_ms_p95")
        try:
            stamps, P, _ = read_covariance_csv(rdir / "covariance.csv")
        except DataError as exc:  # marginals GTSAM could not give are NaN rows: no NEES, the ATE stands
            out["pose_anees_over_6"], out["nees_note"] = None, str(exc)
            return out
        fused = fused_nees(read_tum(rdir / "trajectory.tum"), gt, stamps, P)
        out["pose_anees_over_6"] = fused["pose"]["anees_over_d"] if fused["n"] else None
    return out


@dataclass(frozen=True)
class RunTask:
    """One row of the study: a graph sensor combination or a baseline on one sequence."""

    sequence: Path
    """The sequence folder."""
    name: str
    """The sequence's name (``sequence.yaml``): its table and its folder under ``runs/``."""
    row: str
    """Its name in the tables: ``graph <sensors>`` or the baseline mode."""
    mode: str
    opts: RunOptions
    run_dir: Path
    """Its cached run folder."""
    cfg: SensorStudyConfig


def run_one(task: RunTask) -> dict:
    """One cached run and its scores, or its failure (module level, so that any executor can run it)."""
    try:
        record, reused = cached_run(task.mode, task.sequence, task.run_dir, task.opts)
        return {**score_run(Sequence.open(task.sequence), task.run_dir, record, task.cfg, task.mode == "graph"),
                "reused": reused}
    except Exception as exc:  # a failed method stays in the table with its reason
        return {"status": "failed", "error": f"{type(exc).__name__}: {exc}", "reused": False}


def study_tasks(data_dir: Path, model: Path | None, out_dir: Path, cfg: SensorStudyConfig) -> list[RunTask]:
    """Every sequence's rows in table order: the graph per sensor combination, then the baselines it allows."""
    tasks = []
    for path in study_sequences(data_dir, cfg.split):
        seq = Sequence.open(path)
        fusable = available_sensors(seq)  # RGB too, though the graph fuses it only when declared
        runs_dir = out_dir / "runs" / seq.name
        for combo in combinations(fusable):
            opts = RunOptions(model=model, oracle=cfg.oracle, params={"sensors": combo})
            tasks.append(RunTask(seq.root, seq.name, f"graph {combo}", "graph", opts, runs_dir / f"graph_{combo}", cfg))
        tasks += [RunTask(seq.root, seq.name, mode, mode, RunOptions(model=model), runs_dir / mode, cfg)
                  for mode, needs in BASELINES if needs in fusable]
    return tasks


def run_study(data_dir: str | Path, model_dir: str | Path | None, out_dir: str | Path,
              cfg: SensorStudyConfig, executor: Executor | None = None) -> dict:
    """Run every combination and baseline on every sequence, one task per run on ``executor`` (an entered
    ``hybrid_tio.app.executor`` executor; default: this process); write ``sensors.md`` and ``sensors.json``
    (rows in task order whatever the executor)."""
    data_dir, out_dir = Path(data_dir), Path(out_dir)
    model = Path(model_dir) if model_dir else None
    tasks = study_tasks(data_dir, model, out_dir, cfg)
    named = [(f"{t.name}/{t.row}", t) for t in tasks]
    done = run_tasks(executor or LocalExecutor(1), run_one, named, what="sensor study runs")
    split = cfg.split if (data_dir / "manifest.yaml").is_file() else None  # a folder of sequences has no split
    result: dict = {"config": {"data": str(data_dir), "split": split, "oracle": cfg.oracle, "max_dt_s": cfg.max_dt_s},
                    "sequences": {}}
    for name, task in named:
        result["sequences"].setdefault(task.name, {})[task.row] = done[name]
    atomic.write_text(out_dir / "sensors.json", json.dumps(result, indent=2) + "\n")
    atomic.write_text(out_dir / "sensors.md", to_markdown(result))
    return result


def to_markdown(result: dict) -> str:
    """One table per sequence: a row per graph combination or baseline with ATE, fused NEES and time."""
    c = result["config"]
    where = f"Split `{c['split']}` of `{c['data']}`" if c.get("split") else f"The sequences below `{c['data']}`"
    lines = ["# Sensor study", "", f"{where}; graph measurements: "
             f"{'oracle ' + result['config']['oracle'] if result['config']['oracle'] else 'the network'}. ATE after "
             "se3 alignment; fused NEES: pose ANEES / 6 of the keyframe marginals (1 = consistent; correlated "
             "samples, no chi-square bound); update p95 per keyframe.", ""]
    for name, rows in result["sequences"].items():
        lines += [f"## {name}", "", "| run | ATE (m) | pose ANEES/6 | wall (s) | update p95 (ms) |",
                  "|---|---|---|---|---|"]
        for run, r in rows.items():
            if r["status"] == "failed" and "ate_m" not in r:
                lines.append(f"| {run} | failed: {r.get('error', '')[:80]} | | | |")
                continue
            lines.append(f"| {run} | {number_text(r['ate_m'], '.3f')} | "
                         f"{number_text(r.get('pose_anees_over_6'), '.2f')} | {number_text(r['wall_s'], '.1f')} | "
                         f"{number_text(r.get('update_ms_p95'), '.1f')} |")
        lines.append("")
    return "\n".join(lines)
