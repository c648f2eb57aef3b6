"""``hybrid-tio study sensitivity``: does a model use its cameras and its IMU?

For every sequence, each run mode is run on the real data and on perturbed views of it
(``hybrid_tio.learned.perturb``: frames shuffled in time, a static frame plus noise, a still IMU, IMU
windows shuffled across pairs): end2end and graph with the thermal stream perturbed, vinet (the RGB
teacher) with the RGB stream perturbed, all three with the IMU perturbed. Each run gives ATE (m, SE(3)
alignment) and RPE over 1 s (m, deg) against ground truth, and its ratio to the real case of the same
sequence and mode: a ratio near 1 means the mode ignores that input. The summary ratio of a case is
the geometric mean over sequences.

Output folder: ``sensitivity.md`` (tables), ``sensitivity.json`` (every number), ``sensitivity.png``
(ATE ratios) and ``runs/<sequence>/<mode>/<case>/`` (``trajectory.tum`` and ``result.json``, reused
while the cache key — model, sequence, code revision, case and seed — is unchanged).
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from hybrid_tio.app.executor import Executor, LocalExecutor, run_tasks
from hybrid_tio.app.runner import RunOptions, resolve_mode
from hybrid_tio.core import atomic
from hybrid_tio.core.config_tree import load_yaml
from hybrid_tio.core.errors import DataError
from hybrid_tio.core.sequence import Sequence
from hybrid_tio.core.trajectory import read_tum, write_tum
from hybrid_tio.eval import metrics, plots
from hybrid_tio.eval.studies.cache import run_key
from hybrid_tio.learned import perturb
from hybrid_tio.learned.bundle import BundleConfig
from hybrid_tio.learned.dataset import frame_stride
from hybrid_tio.learned.inference import DEFAULT_MODEL

MODE_CASES: dict[str, tuple[str, ...]] = {
    "end2end": ("real", "thermal_shuffled", "thermal_static", "imu_zeroed", "imu_shuffled"),
    "graph": ("real", "thermal_shuffled", "thermal_static", "imu_zeroed", "imu_shuffled"),
    "vinet": ("real", "rgb_shuffled", "rgb_static", "imu_zeroed", "imu_shuffled"),
}
"""The cases each mode is run on (a mode is not run on a stream it does not read)."""
METRICS = ("ate_rmse_m", "rpe_trans_m", "rpe_rot_deg")
"""Accuracy figures of every run (m, m, deg)."""


@dataclass
class SensitivityConfig:
    """Settings of the study."""

    modes: list[str] = field(default_factory=lambda: ["end2end", "graph", "vinet"])
    """Run modes studied (keys of ``MODE_CASES``)."""
    seed: int = 0
    """Seed of the perturbations (frame orders, noise, window permutation) and of the runs."""
    plots: bool = True
    """Write ``sensitivity.png``."""


def model_stride(model: Path, seq: Sequence) -> int:
    """The frame stride the model pairs frames with on ``seq`` (its training pair rate)."""
    cfg = load_yaml(Path(model) / "config.yaml", BundleConfig)
    return frame_stride(seq.sensors.thermal.rate_hz, cfg.data.target_fps)


def accuracy(seq: Sequence, traj_path: Path) -> dict[str, float]:
    """ATE and RPE over 1 s of a written trajectory against the sequence's ground truth."""
    m = metrics.evaluate(seq.groundtruth_or_raise(), read_tum(traj_path), align="se3", delta=1.0, delta_unit="s")
    return {k: m[k] for k in (*METRICS, "path_length_m")}


def run_case(seq_path: Path, mode: str, case: str, model: Path, out: Path, seed: int = 0) -> tuple[dict, bool]:
    """Run ``mode`` on the ``case`` view of the sequence into ``out``; returns (result, reused).

    ``result``: ``{mode, case, status, message?, ate_rmse_m, rpe_trans_m, rpe_rot_deg, path_length_m}``;
    a failing estimator gives ``status: failed`` with its message and NaN figures (a perturbation may
    legitimately break a mode).
    """
    opts = RunOptions(model=model, seed=seed)
    key = run_key(mode, seq_path, opts, "sensitivity", case, str(seed))
    res_path = out / "result.json"
    if res_path.is_file():
        saved = json.loads(res_path.read_text())
        if saved.get("cache_key") == key:
            return saved, True
    seq = Sequence.open(seq_path)
    view = perturb.perturbed(seq, case, model_stride(model, seq), seed)
    result: dict = {"mode": mode, "case": case, "cache_key": key}
    try:
        est = resolve_mode(mode)(view, opts)
        write_tum(out / "trajectory.tum", est.trajectory)
        result.update(status=est.status, **accuracy(seq, out / "trajectory.tum"))
    except (DataError, ValueError, RuntimeError, np.linalg.LinAlgError) as exc:
        result.update(status="failed", message=str(exc), **{k: math.nan for k in (*METRICS, "path_length_m")})
    atomic.write_text(res_path, json.dumps(result, indent=2) + "\n")
    return result, False


def _ratio(value: float, real: float) -> float:
    return value / real if real > 0 and math.isfinite(value) and math.isfinite(real) else math.nan


def geomean(xs: list[float]) -> float:
    """Geometric mean of the finite positive values of ``xs`` (NaN if none)."""
    good = [x for x in xs if math.isfinite(x) and x > 0]
    return float(math.exp(sum(map(math.log, good)) / len(good))) if good else math.nan


def _run_case_task(job: tuple[Path, str, str, Path, Path, int]) -> tuple[dict, bool]:
    return run_case(*job)


def run_study(sequences: list[Path], model: Path | None, out: Path, cfg: SensitivityConfig | None = None,
              executor: Executor | None = None) -> dict:
    """Run every (sequence, mode, case), one task each on ``executor`` (an entered
    ``hybrid_tio.app.executor`` executor; default: this process); write the report files; return the
    JSON record."""
    cfg = cfg or SensitivityConfig()
    model = Path(model or DEFAULT_MODEL)
    unknown = [m for m in cfg.modes if m not in MODE_CASES]
    if unknown:
        raise ValueError(f"unknown mode(s) {unknown}; choose from {list(MODE_CASES)}")
    out.mkdir(parents=True, exist_ok=True)
    names = {Path(path): Sequence.open(path).name for path in sequences}
    tasks = [(f"{name}/{mode}/{case}", (path, mode, case, model, out / "runs" / name / mode / case, cfg.seed))
             for path, name in names.items() for mode in cfg.modes for case in MODE_CASES[mode]]
    done = run_tasks(executor or LocalExecutor(1), _run_case_task, tasks, what="sensitivity runs")
    rows, reused = [], 0
    for name in names.values():
        for mode in cfg.modes:
            real = None
            for case in MODE_CASES[mode]:
                res, was = done[f"{name}/{mode}/{case}"]
                reused += was
                real = res if case == "real" else real
                ratios = {f"{k}_ratio": _ratio(res[k], real[k]) for k in METRICS}
                rows.append({"sequence": name, **{k: v for k, v in res.items() if k != "cache_key"}, **ratios})
    summary = []
    for mode in cfg.modes:
        for case in MODE_CASES[mode]:
            mine = [r for r in rows if r["mode"] == mode and r["case"] == case]
            ratios = {f"{k}_ratio": geomean([r[f"{k}_ratio"] for r in mine]) for k in METRICS}
            summary.append({"mode": mode, "case": case, **ratios})
    camera_shuffled = {s["mode"]: s["ate_rmse_m_ratio"] for s in summary
                       if s["case"] in ("thermal_shuffled", "rgb_shuffled")}
    record = {"model": str(model), "seed": cfg.seed, "sequences": list(names.values()), "runs": rows,
              "summary": summary, "runs_reused": reused, "image_dependence": camera_shuffled}
    atomic.write_text(out / "sensitivity.json", json.dumps(record, indent=2, default=float) + "\n")
    atomic.write_text(out / "sensitivity.md", report_markdown(record))
    if cfg.plots:
        plots.save_png(ratio_figure(record), out / "sensitivity.png")
    return record


def _f(x: float, fmt: str) -> str:
    return "failed" if not math.isfinite(x) else format(x, fmt)


def _md_table(header: list[str], rows: list[list[str]]) -> str:
    """A Markdown table; every column right-aligned but the text ones (``numeric`` from the first row)."""
    align = ["---:" if c[:1].isdigit() or c == "failed" else "---" for c in rows[0]] if rows else ["---"] * len(header)
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join(align) + "|"]
    return "\n".join(lines + ["| " + " | ".join(r) + " |" for r in rows]) + "\n"


def summary_table(record: dict) -> str:
    """Markdown: per mode and case, the geometric-mean ATE and RPE ratios against the real case."""
    return _md_table(["mode", "case", "ATE ratio", "RPE trans ratio", "RPE rot ratio"],
                     [[s["mode"], s["case"], *(_f(s[f"{k}_ratio"], ".2f") for k in METRICS)]
                      for s in record["summary"]])


def runs_table(record: dict) -> str:
    """Markdown: every run's ATE (m, with its ratio to the real case) and RPE (m, deg)."""
    return _md_table(["sequence", "mode", "case", "ATE (m)", "ATE ratio", "RPE (m)", "RPE (deg)"],
                     [[r["sequence"], r["mode"], r["case"], _f(r["ate_rmse_m"], ".3f"),
                       _f(r["ate_rmse_m_ratio"], ".2f"), _f(r["rpe_trans_m"], ".3f"), _f(r["rpe_rot_deg"], ".2f")]
                      for r in record["runs"]])


def report_markdown(record: dict) -> str:
    cases = sorted({s["case"] for s in record["summary"]}, key=perturb.CASES.index)
    legend = "\n".join(f"- `{c}`: {perturb.describe(c)}" for c in cases)
    dep = ", ".join(f"{m} {_f(v, '.2f')}" for m, v in record["image_dependence"].items())
    return (f"# Input sensitivity of `{record['model']}`\n\n"
            f"Sequences: {', '.join(record['sequences'])}; perturbation seed {record['seed']}. "
            f"Ratio = perturbed / real (geometric mean over sequences); ATE after SE(3) alignment, RPE over 1 s. "
            f"A ratio near 1: the mode ignores that input.\n\n{legend}\n\n"
            f"Image dependence (shuffled-frames ATE / real ATE): {dep}.\n\n## Summary\n\n{summary_table(record)}\n"
            f"## Every run\n\n{runs_table(record)}")


def ratio_figure(record: dict):
    """ATE ratio (log scale) per case, one panel per mode, one marker per sequence and a bar at the geometric mean."""
    modes = list(dict.fromkeys(s["mode"] for s in record["summary"]))
    fig = plots.figure(4.0 * len(modes), 3.4)
    axes = fig.subplots(1, len(modes), squeeze=False)[0]
    for ax, mode in zip(axes, modes):
        cases = [s["case"] for s in record["summary"] if s["mode"] == mode]
        means = [s["ate_rmse_m_ratio"] for s in record["summary"] if s["mode"] == mode]
        x = np.arange(len(cases))
        ax.bar(x, [m if math.isfinite(m) else 0 for m in means], color="0.8")
        ratio = {(r["sequence"], r["case"]): r["ate_rmse_m_ratio"] for r in record["runs"] if r["mode"] == mode}
        for name in record["sequences"]:
            ys = [ratio.get((name, c), math.nan) for c in cases]
            ax.plot(x, ys, "o", label=name)
        ax.axhline(1.0, color="k", lw=0.8)
        ax.set_yscale("log")
        ax.set_xticks(x, [c.replace("_", "\n") for c in cases], fontsize=7)
        ax.set_title(mode)
        ax.set_ylabel("ATE / real ATE")
    axes[0].legend(fontsize=6)
    return fig
