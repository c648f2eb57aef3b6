"""``hybrid-tio study ablation``: DeepTIO's Table III (feature modalities and selective fusion) and
Table I (VINet against "Fake VINet") reproduced on our data, plus graph-mode ATE for every variant.

Training is shared and cached (``eval.studies.training``): the teacher and the Huber Ψ_H are trained
once, a second Ψ_H with the L2 loss for Table I, and each variant's odometry stage starts from the
shared Ψ_H.

Evaluation on the test split (runs cached by ``eval.studies.cache``): ``end2end`` per variant and
sequence gives RPE over consecutive network frames (t in m, r in deg) and ATE (m, rigid
alignment); ``graph`` fed with that run's ``measurements.csv`` gives graph-mode ATE (m). Table I
compares the teacher with the teacher whose visual encoder is replaced by Ψ_H (L2 or Huber) fed
thermal pairs: per-pair errors against the RGB camera's motion over the test cuts, also split into
pairs that touch a simulated NUC freeze and pairs that do not. The paper's orderings
(``CLAIMS_TABLE3``, ``CLAIMS_TABLE1``) are checked on the numbers by ``check_claims``.
"""
from __future__ import annotations

import copy
import dataclasses
import itertools
import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np
import torch

from hybrid_tio.app.executor import Executor, LocalExecutor, run_tasks
from hybrid_tio.app.runner import RunOptions
from hybrid_tio.core import atomic
from hybrid_tio.core.config_tree import to_dict
from hybrid_tio.core.conventions import R_from_euler, ns_to_s
from hybrid_tio.core.errors import DataError
from hybrid_tio.core.sequence import Sequence
from hybrid_tio.eval import metrics, plots, tables
from hybrid_tio.eval.run_index import load_run
from hybrid_tio.eval.studies.cache import cached_run, code_revision
from hybrid_tio.eval.studies.training import (
    BudgetConfig,
    Log,
    Platform,
    TrainLog,
    TrainUnit,
    budget,
    budget_text,
    ensure_trained,
    full_budget_estimate,
    l2_unit,
    no_log,
    prepare_training,
    shared_unit,
    training_revision,
    variant_unit,
)
from hybrid_tio.eval.tables import is_number, number_text
from hybrid_tio.learned import checkpoint, normalisation
from hybrid_tio.learned.dataset import PairDataset
from hybrid_tio.learned.model import build, count_params
from hybrid_tio.learned.presets import VARIANTS, variant
from hybrid_tio.learned.train import TrainConfig, train_preset


# --------------------------------------------------------------------------------------- claims
@dataclass(frozen=True)
class Claim:
    """An ordering the paper states, checked on our numbers.

    ``kind``: ``worst``/``best`` (``a`` has the largest/smallest ``metric`` of all rows), ``less``
    (``a`` < ``b``), ``close`` (``|a - b| <= tol * |b|``), ``all`` (every claim in ``parts`` holds).
    """

    id: str
    text: str
    kind: Literal["worst", "best", "less", "close", "all"]
    metric: str = ""
    a: str = ""
    b: str = ""
    tol: float = 0.0
    parts: tuple[str, ...] = ()


CLAIMS_TABLE3: tuple[Claim, ...] = (
    Claim("thermal_worst_ate", "thermal-only has the worst ATE", "worst", "ate_m", "thermal"),
    Claim("thermal_worst_rpe_t", "thermal-only has the worst RPE t", "worst", "rpe_t_m", "thermal"),
    Claim("thermal_worst_rpe_r", "thermal-only has the worst RPE r", "worst", "rpe_r_deg", "thermal"),
    Claim("imu_beats_thermal", "IMU alone beats thermal alone (ATE)", "less", "ate_m", "imu", "thermal"),
    Claim("thermal_helps_imu", "IMU+thermal beats IMU alone (ATE)", "less", "ate_m", "imu_thermal", "imu"),
    Claim("halluc_helps_imu", "IMU+fake RGB beats IMU alone (ATE)", "less", "ate_m", "imu_halluc", "imu"),
    Claim("halluc_helps_imu_thermal", "adding fake RGB to IMU+thermal lowers ATE (no SF)", "less", "ate_m", "all",
          "imu_thermal"),
    Claim("halluc_helps_imu_thermal_sf", "adding fake RGB to IMU+thermal lowers ATE (with SF)", "less", "ate_m",
          "all_sf", "imu_thermal_sf"),
    Claim("sf_helps_imu_thermal", "SF lowers ATE of IMU+thermal", "less", "ate_m", "imu_thermal_sf", "imu_thermal"),
    Claim("sf_helps_imu_halluc", "SF lowers ATE of IMU+fake RGB", "less", "ate_m", "imu_halluc_sf", "imu_halluc"),
    Claim("sf_helps_all", "SF lowers ATE of IMU+thermal+fake RGB", "less", "ate_m", "all_sf", "all"),
    Claim("sf_always_helps", "selective fusion always lowers ATE", "all",
          parts=("sf_helps_imu_thermal", "sf_helps_imu_halluc", "sf_helps_all")),
    Claim("all_sf_best_ate", "all three with SF has the best ATE", "best", "ate_m", "all_sf"),
    Claim("all_sf_best_rpe_t", "all three with SF has the best RPE t", "best", "rpe_t_m", "all_sf"),
    Claim("all_sf_best_rpe_r", "all three with SF has the best RPE r", "best", "rpe_r_deg", "all_sf"),
    Claim("all_sf_best_graph", "all three with SF has the best graph-mode ATE (beyond the paper)", "best",
          "graph_ate_m", "all_sf"),
)
"""The orderings of DeepTIO section V-B (Table III), in the paper's words where possible."""

CLAIMS_TABLE1: tuple[Claim, ...] = (
    Claim("huber_beats_l2_t", "Fake VINet (Huber) has a lower RPE t than Fake VINet (L2)", "less", "rpe_t_m",
          "fake_huber", "fake_l2"),
    Claim("huber_beats_l2_r", "Fake VINet (Huber) has a lower RPE r than Fake VINet (L2)", "less", "rpe_r_deg",
          "fake_huber", "fake_l2"),
    Claim("huber_close_to_vinet_t", "Fake VINet (Huber) is within 10 % of VINet's RPE t", "close", "rpe_t_m",
          "fake_huber", "vinet", 0.10),
    Claim("huber_close_to_vinet_r", "Fake VINet (Huber) is within 10 % of VINet's RPE r", "close", "rpe_r_deg",
          "fake_huber", "vinet", 0.10),
)
"""The statements of DeepTIO section V-A (Table I)."""

PAPER_TABLE3: dict[str, dict[str, float]] = {
    "thermal": {"rpe_t_m": 0.1497, "rpe_r_deg": 6.5839, "ate_m": 6.8347},
    "imu": {"rpe_t_m": 0.1204, "rpe_r_deg": 5.0151, "ate_m": 1.7779},
    "imu_thermal": {"rpe_t_m": 0.1133, "rpe_r_deg": 5.3112, "ate_m": 1.4731},
    "imu_thermal_sf": {"rpe_t_m": 0.1192, "rpe_r_deg": 5.0461, "ate_m": 0.7122},
    "imu_halluc": {"rpe_t_m": 0.1153, "rpe_r_deg": 5.2378, "ate_m": 1.5021},
    "imu_halluc_sf": {"rpe_t_m": 0.1090, "rpe_r_deg": 5.2300, "ate_m": 1.0280},
    "all": {"rpe_t_m": 0.1080, "rpe_r_deg": 5.2127, "ate_m": 1.2824},
    "all_sf": {"rpe_t_m": 0.1074, "rpe_r_deg": 4.8826, "ate_m": 0.5267},
}
"""DeepTIO Table III as published (hand-held data), for reference beside ours."""

PAPER_TABLE1: dict[str, dict[str, float]] = {
    "vinet": {"rpe_t_m": 0.1124, "rpe_r_deg": 5.1954},
    "fake_l2": {"rpe_t_m": 0.1197, "rpe_r_deg": 5.1926},
    "fake_huber": {"rpe_t_m": 0.1128, "rpe_r_deg": 5.0739},
}
"""DeepTIO Table I as published."""


def check_claims(values: dict[str, dict[str, float | None]], claims: tuple[Claim, ...],
                 per_seq: dict[str, dict[str, dict[str, float | None]]] | None = None,
                 spread: dict[str, dict[str, float | None]] | None = None) -> list[dict]:
    """Evaluate ``claims`` on ``values`` (row -> metric -> number). Each result has ``holds`` (True,
    False, or None when a row or number is missing), the numbers compared and, for ``less`` with
    ``per_seq`` (row -> sequence -> metric -> number), the per-sequence wins ``k/N`` (a sign count);
    with ``spread`` (row -> metric -> 95 % half-width) a ``less``/``close`` result says whether the
    difference exceeds the combined half-width (``significant``)."""
    out: dict[str, dict] = {}
    for c in claims:
        r: dict = {"id": c.id, "text": c.text, "kind": c.kind, "metric": c.metric, "holds": None}
        if c.kind == "all":
            got = [out[p]["holds"] for p in c.parts if p in out]
            r["parts"] = list(c.parts)
            r["holds"] = None if len(got) < len(c.parts) or any(g is None for g in got) else all(got)
            out[c.id] = r
            continue
        col = {k: float(v[c.metric]) for k, v in values.items() if is_number(v.get(c.metric))}
        lacks_b = c.kind in ("less", "close") and c.b not in col
        too_few = c.kind in ("worst", "best") and len(col) < 2
        if c.a not in col or lacks_b or too_few:
            r["missing"] = True
            out[c.id] = r
            continue
        if c.kind in ("worst", "best"):
            ranked = sorted(col, key=col.get, reverse=c.kind == "worst")
            r.update(holds=ranked[0] == c.a and col[ranked[0]] != (col[ranked[1]] if len(ranked) > 1 else None),
                     values={k: col[k] for k in ranked}, leader=ranked[0])
        else:
            a, b = col[c.a], col[c.b]
            r["values"] = {c.a: a, c.b: b}
            r["relative_difference"] = (a - b) / abs(b) if b else None
            r["holds"] = a < b if c.kind == "less" else abs(a - b) <= c.tol * abs(b)
            ha, hb = ((spread or {}).get(x, {}).get(c.metric) for x in (c.a, c.b))
            if is_number(ha) and is_number(hb):
                r["significant"] = bool(abs(a - b) > math.hypot(float(ha), float(hb)))
            if c.kind == "less" and per_seq and c.a in per_seq and c.b in per_seq:
                seqs = [s for s in per_seq[c.a] if s in per_seq[c.b] and is_number(per_seq[c.a][s].get(c.metric))
                        and is_number(per_seq[c.b][s].get(c.metric))]
                wins = sum(per_seq[c.a][s][c.metric] < per_seq[c.b][s][c.metric] for s in seqs)
                r["per_sequence_wins"] = [wins, len(seqs)]
        out[c.id] = r
    return list(out.values())


# ------------------------------------------------------------------------------------ Table III
def _nan_none(d: dict) -> dict:
    return {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in d.items()}


def _evaluate(run_dir: Path, gt, align: str, max_dt: float) -> dict:
    """RPE over consecutive estimate poses and ATE of one run folder."""
    run = load_run(run_dir / "run.json")
    if run.status == "failed":
        return {"status": "failed"}
    wall = run.record.get("wall_s")
    res = metrics.evaluate_result(gt, run.trajectory(), align=align, max_dt=max_dt, delta=1, delta_unit="frames")  # type: ignore[arg-type]
    s = res.summary()
    return {"status": run.status, "rpe_t_m": s["rpe_trans_m"], "rpe_r_deg": s["rpe_rot_deg"], "ate_m": s["ate_rmse_m"],
            "wall_s": wall}


def evaluate_variant(name: str, model_dir: Path, seq_path: Path, out: Path, graph: bool, align: str, max_dt: float,
                     notes: list[str]) -> tuple[dict, int]:
    """End2end (and graph fed with its measurements) of one variant on one sequence: metrics and runs reused."""
    seq = Sequence.open(seq_path)
    reused = 0
    row: dict = {"eval_wall_s": 0.0}
    runs = [("end2end", RunOptions(model=model_dir / "model"), "")]
    if graph:
        fed = RunOptions(model=model_dir / "model", measurements=out / "end2end" / "measurements.csv")
        runs.append(("graph", fed, "graph_"))
    for mode, opts, prefix in runs:
        folder = out / mode
        try:
            _, hit = cached_run(mode, seq_path, folder, opts)
            reused += hit
        except Exception as exc:  # the runner recorded the failure in run.json; the table shows n/a
            notes.append(f"{name} {mode} on {seq.name} failed: {exc}")
            row[f"{prefix}status"] = "failed"
            break
        try:
            m = _evaluate(folder, seq.groundtruth_or_raise(), align, max_dt)
        except (metrics.MetricsError, DataError) as exc:
            notes.append(f"{name} {mode} on {seq.name}: no metric: {exc}")
            m = {"status": "n/a"}
        row["eval_wall_s"] += float(m.pop("wall_s", 0.0) or 0.0)
        if prefix:
            m = {"graph_ate_m": m.get("ate_m"), "graph_status": m["status"]}
        row.update(m)
    return _nan_none(row), reused


METRICS3 = ("rpe_t_m", "rpe_r_deg", "ate_m", "graph_ate_m")
"""Table III columns: RPE t (m), RPE r (deg), ATE (m), graph-mode ATE (m)."""


def mean_rows(per_seq: dict[str, dict[str, dict]], keys: tuple[str, ...]) -> dict[str, dict]:
    """Row -> metric -> mean over the sequences with a value, and ``n_<metric>`` (how many)."""
    out = {}
    for row, seqs in per_seq.items():
        r: dict = {}
        for k in keys:
            vals = [float(s[k]) for s in seqs.values() if is_number(s.get(k))]
            r[k] = float(np.mean(vals)) if vals else None
            r[f"n_{k}"] = len(vals)
        out[row] = r
    return out


# -------------------------------------------------------------------------------------- Table I
def fake_vinet(teacher: torch.nn.Module, halluc_ckpt: Path) -> torch.nn.Module:
    """The VINet teacher with its visual encoder Ψ_V replaced by the Ψ_H of ``halluc_ckpt``; it takes
    thermal pairs duplicated to 6 channels where VINet takes RGB pairs (paper Fig. 4)."""
    donor_cfg = checkpoint.read_config(halluc_ckpt)
    donor = build(donor_cfg)
    checkpoint.load_weights(halluc_ckpt, donor, donor_cfg)
    if donor.halluc is None:
        raise DataError(halluc_ckpt, f"variant {donor_cfg.variant!r} has no hallucination encoder")
    fake = copy.deepcopy(teacher)
    fake.visual = donor.halluc
    return fake.eval()


def pair_errors(y_hat: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-pair errors of labels ``[t (m), euler (rad)]`` (M, 6): translation norm (m) and the angle of
    ``R(y_hat)^T R(y)`` (deg)."""
    t = np.linalg.norm(y_hat[:, :3] - y[:, :3], axis=1)
    Rh = np.stack([R_from_euler(e) for e in y_hat[:, 3:6]])
    R = np.stack([R_from_euler(e) for e in y[:, 3:6]])
    return t, np.degrees(metrics.rotation_angle(np.swapaxes(Rh, -1, -2) @ R))


def _touches(t0: float, t1: float, intervals: list) -> bool:
    return any(t0 < float(b) and t1 > float(a) for a, b in intervals)


def table1_errors(shared_dir: Path, l2_dir: Path, test: list[Path], cfg: TrainConfig, notes: list[str],
                  batch: int = 8) -> dict:
    """Per-pair errors (vs the RGB camera's motion) of VINet, Fake VINet (L2) and Fake VINet (Huber)
    over the deterministic test cuts; ``nuc`` marks pairs touching a true NUC freeze (simulator truth);
    ``visual_sensitivity`` = mean |t(RGB) - t(blank images)| / mean |t(RGB)| of the teacher: near 0,
    its output ignores the images and Table I cannot tell the encoders apart."""
    model_cfg = dataclasses.replace(cfg.model, variant="all_sf")
    teacher = build(model_cfg, teacher=True)
    checkpoint.load_weights(shared_dir / "teacher.safetensors", teacher, model_cfg)
    teacher.eval()
    nets = {"vinet": teacher, "fake_l2": fake_vinet(teacher, l2_dir / "hallucination.safetensors"),
            "fake_huber": fake_vinet(teacher, shared_dir / "hallucination.safetensors")}
    norm = normalisation.load(shared_dir / "normalisation.json")
    seqs = []
    for p in test:
        s = Sequence.open(p)
        if s.rgb is None:
            notes.append(f"Table I skips {s.name}: no rgb/ stream")
            continue
        seqs.append(s)
    out = {k: {"t": [], "r": []} for k in nets}
    nuc: list[bool] = []
    shift, scale = 0.0, 0.0
    if not seqs:
        return {"errors": out, "nuc": nuc, "pairs": 0, "visual_sensitivity": None}
    ds = PairDataset(seqs, model_cfg.width, model_cfg.height, model_cfg.imu_samples, cfg.data, need_rgb=True)
    cuts = ds.all_cuts()
    with torch.no_grad():
        for i in range(0, len(cuts), batch):
            part = cuts[i:i + batch]
            b = ds.batch(part, norm)
            imu, y = torch.from_numpy(b.imu), b.y_rgb.reshape(-1, 6).astype(np.float64)
            inputs = {"vinet": torch.from_numpy(b.rgb), "fake_l2": None, "fake_huber": None}
            thermal6 = torch.from_numpy(b.thermal).repeat_interleave(3, dim=2)
            blind = teacher(torch.zeros_like(inputs["vinet"]), imu)
            for k, net in nets.items():
                o = net(inputs[k] if inputs[k] is not None else thermal6, imu)
                if k == "vinet":
                    shift += float((o["t"] - blind["t"]).abs().sum())
                    scale += float(o["t"].abs().sum())
                y_hat = torch.cat([o["t"], o["r"]], -1).reshape(-1, 6).double().numpy()
                t, r = pair_errors(y_hat, y)
                out[k]["t"].append(t)
                out[k]["r"].append(r)
            for c in part:
                st = ds.data[c.seq].stamps_ns
                freezes = (ds.data[c.seq].seq.truth or {}).get("nuc_freezes", [])
                nuc += [_touches(ns_to_s(int(st[a])), ns_to_s(int(st[b_])), freezes)
                        for a, b_ in itertools.pairwise(c.frames)]
    errs = {k: {m: np.concatenate(v[m]) for m in ("t", "r")} for k, v in out.items()}
    return {"errors": errs, "nuc": np.array(nuc, dtype=bool), "pairs": len(nuc),
            "visual_sensitivity": shift / scale if scale > 0 else None}


def summarise_errors(e: dict, nuc: np.ndarray) -> dict:
    """Mean per-pair RPE t (m) and r (deg) with a 95 % normal interval (pairs treated as independent:
    optimistic), overall and on the NUC / non-NUC pairs."""
    def stats(t: np.ndarray, r: np.ndarray) -> dict:
        n = len(t)
        if n == 0:
            return {"n": 0, "rpe_t_m": None, "rpe_r_deg": None}
        ci = lambda x: float(1.96 * np.std(x, ddof=1) / math.sqrt(n)) if n > 1 else None  # noqa: E731
        return {"n": n, "rpe_t_m": float(np.mean(t)), "rpe_r_deg": float(np.mean(r)), "ci95_t_m": ci(t),
                "ci95_r_deg": ci(r)}
    return {"all": stats(e["t"], e["r"]), "nuc": stats(e["t"][nuc], e["r"][nuc]),
            "no_nuc": stats(e["t"][~nuc], e["r"][~nuc])}


def rpe_cdf_figure(errs: dict, labels: dict[str, str]):
    """Empirical CDFs of per-pair RPE t (m) and r (deg), one line per model (paper Fig. 5 as CDFs)."""
    fig = plots.figure(8.0, 3.2)
    for i, (m, unit) in enumerate((("t", "RPE t (m)"), ("r", "RPE r (deg)"))):
        ax = fig.add_subplot(1, 2, i + 1)
        for k, e in errs.items():
            x = np.sort(e[m])
            ax.plot(x, np.arange(1, len(x) + 1) / max(len(x), 1), label=labels[k])
        ax.set_xlabel(unit)
        ax.set_ylabel("fraction of pairs")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
    return fig


# ------------------------------------------------------------------------------------------ study
@dataclass
class AblationStudyConfig:
    """Settings of the ablation study."""

    budget: BudgetConfig = field(default_factory=BudgetConfig)
    """Training and evaluation budget (``quick`` or ``full``)."""
    train: TrainConfig = field(default_factory=lambda: train_preset("compact"))
    """Base training config: network (input size replaced by the data's), optimisers, data cuts; the
    budget sets the epochs."""
    variants: list[str] = field(default_factory=lambda: list(VARIANTS))
    """Variants of Table III (``learned.presets.VARIANTS`` keys)."""
    platform: Platform = "handheld"
    """Sequences used for training and testing (the paper's Table III: hand-held)."""
    graph: bool = True
    """Also run the graph fed with each variant's measurements (graph-mode ATE, beyond the paper)."""
    table1: bool = True
    """Reproduce Table I (VINet vs Fake VINet with L2 and Huber Ψ_H); trains one more Ψ_H."""
    align: Literal["se3", "sim3", "none"] = "se3"
    """Alignment before ATE (the paper: rigid)."""
    max_dt_s: float = 0.02
    """Association tolerance between estimate and ground-truth stamps, s."""
    plots: bool = True
    """Write the PNG plots."""


VARIANT_LABELS = {"thermal": ("Thermal", False), "imu": ("IMU", False), "imu_thermal": ("IMU+Thermal", False),
                  "imu_thermal_sf": ("IMU+Thermal", True), "imu_halluc": ("IMU+Fake RGB", False),
                  "imu_halluc_sf": ("IMU+Fake RGB", True), "all": ("IMU+Thermal+Fake RGB", False),
                  "all_sf": ("IMU+Thermal+Fake RGB", True)}
"""Variant -> (features as the paper's Table III names them, selective fusion)."""
BLIND_TEACHER = 0.01
"""Visual sensitivity below which the teacher is reported as ignoring its images."""
TABLE1_LABELS = {"vinet": "VINet", "fake_l2": "Fake VINet (L2)", "fake_huber": "Fake VINet (Huber)"}


def _evaluate_variant_task(job: tuple[str, Path, Path, Path, bool, str, float]) -> tuple[dict, int, list[str]]:
    """``evaluate_variant`` as a picklable task: its row, runs reused and notes."""
    notes: list[str] = []
    row, hit = evaluate_variant(*job, notes)
    return row, hit, notes


def run_study(data_dir: str | Path, out_dir: str | Path, cfg: AblationStudyConfig | None = None,
              train_cache: str | Path | None = None, log: Log = no_log, executor: Executor | None = None) -> dict:
    """Train (cached) and evaluate every variant; write ``ablation.md``, ``ablation.json`` and ``plots/``.
    ``train_cache`` (default ``OUT/train``) may be shared with ``study rate``. Training runs here; each
    variant's test sequences are evaluated one task each on ``executor`` (an entered
    ``hybrid_tio.app.executor`` executor; default: this process)."""
    cfg = cfg or AblationStudyConfig()
    for v in cfg.variants:
        variant(v)
    t_start = time.perf_counter()
    out_dir = Path(out_dir)
    setup = prepare_training(data_dir, out_dir, train_cache, cfg.platform, cfg.budget, cfg.train)
    cache, splits, manifest_dir, base = setup.cache, setup.splits, setup.manifest_dir, setup.base
    record = TrainLog()
    notes: list[str] = []
    needs_h = any(variant(v).halluc for v in cfg.variants) or cfg.table1
    units: list[TrainUnit] = []
    shared_dir: Path | None = None
    if needs_h:
        u = shared_unit(base)
        units.append(u)
        shared_dir = ensure_trained(u, manifest_dir, cache, record, log)
    l2_dir = None
    if cfg.table1:
        u2 = l2_unit(base, shared_dir)
        units.append(u2)
        l2_dir = ensure_trained(u2, manifest_dir, cache, record, log)
    per_seq: dict[str, dict[str, dict]] = {}
    reused_runs = 0
    eval_wall = 0.0
    params: dict[str, int] = {}
    for v in cfg.variants:
        vu = variant_unit(base, v, shared_dir)
        params[v] = count_params(build(vu.cfg.model))
        units.append(vu)
        vdir = ensure_trained(vu, manifest_dir, cache, record, log)
        log(f"evaluating {v} on {len(splits.test)} test sequence(s)")
        per_seq[v] = {}
        names = [Sequence.open(p).name for p in splits.test]
        tasks = [(name, (v, vdir, p, out_dir / "runs" / v / name, cfg.graph, cfg.align, cfg.max_dt_s))
                 for p, name in zip(splits.test, names)]
        done = run_tasks(executor or LocalExecutor(1), _evaluate_variant_task, tasks, what=f"{v} test sequences")
        for name, (row, hit, task_notes) in done.items():
            reused_runs += hit
            eval_wall += float(row.get("eval_wall_s") or 0.0)
            notes.extend(task_notes)
            per_seq[v][name] = row
    means = mean_rows(per_seq, METRICS3)
    claims3 = check_claims(means, CLAIMS_TABLE3, per_seq)
    graph_better = [v for v in cfg.variants if is_number(means[v]["graph_ate_m"]) and is_number(means[v]["ate_m"])
                    and means[v]["graph_ate_m"] < means[v]["ate_m"]]
    table1 = None
    if cfg.table1 and shared_dir is not None and l2_dir is not None:
        log("Table I: VINet and Fake VINet on the test cuts")
        t1 = table1_errors(shared_dir, l2_dir, splits.test, base, notes)
        summ = {k: summarise_errors(e, t1["nuc"]) for k, e in t1["errors"].items()} if t1["pairs"] else {}
        table1 = {"pairs": t1["pairs"], "nuc_pairs": int(np.sum(t1["nuc"])) if t1["pairs"] else 0, "models": summ,
                  "visual_sensitivity": t1["visual_sensitivity"],
                  "params": {"vinet": count_params(build(base.model, teacher=True))},
                  "claims": check_claims({k: s["all"] for k, s in summ.items()}, CLAIMS_TABLE1,
                                         spread={k: {"rpe_t_m": s["all"].get("ci95_t_m"),
                                                     "rpe_r_deg": s["all"].get("ci95_r_deg")}
                                                 for k, s in summ.items()}) if summ else []}
        if cfg.plots and t1["pairs"]:
            plots.save_png(rpe_cdf_figure(t1["errors"], TABLE1_LABELS), out_dir / "plots" / "table1_rpe_cdf.png")
    if cfg.plots:
        plots.save_png(variant_bar_figure(means, cfg.variants), out_dir / "plots" / "table3_ate.png")
    nuc_train = sum(len((Sequence.open(p).truth or {}).get("nuc_freezes", [])) for p in splits.train)
    full = budget("full")
    estimate = (full_budget_estimate(cache, units, cfg.budget, full, splits, base, eval_wall)
                if cfg.budget.name != "full" else None)
    result = {"config": to_dict(cfg), "code_revision": code_revision(), "training_revision": training_revision(),
              "data": str(data_dir), "train_cache": str(cache),
              "sequences": {"train": [p.name for p in splits.train], "val": [p.name for p in splits.val],
                            "test": [p.name for p in splits.test]},
              "nuc_freezes_in_training": nuc_train, "params": params, "table3": means, "per_sequence": per_seq,
              "claims_table3": claims3, "graph_lower_ate_than_end2end": graph_better, "paper_table3": PAPER_TABLE3,
              "table1": table1, "paper_table1": PAPER_TABLE1, "training": record.units,
              "units_trained": record.trained, "runs_reused": reused_runs, "eval_wall_s": eval_wall,
              "wall_s": time.perf_counter() - t_start, "full_budget_estimate": estimate, "notes": notes}
    out_dir.mkdir(parents=True, exist_ok=True)
    atomic.write_text(out_dir / "ablation.json", json.dumps(result, indent=2))
    atomic.write_text(out_dir / "ablation.md", _markdown(result, cfg, per_seq))
    return result


def variant_bar_figure(means: dict[str, dict], order: list[str]):
    """Grouped bars of end2end and graph-mode ATE (m) per variant."""
    fig = plots.figure(7.5, 3.6)
    ax = fig.add_subplot()
    x = np.arange(len(order))
    val = lambda v, k: means[v][k] if is_number(means[v][k]) else np.nan  # noqa: E731
    ax.bar(x - 0.2, [val(v, "ate_m") for v in order], 0.4, label="end2end ATE")
    ax.bar(x + 0.2, [val(v, "graph_ate_m") for v in order], 0.4, label="graph ATE")
    ticks = [f"{VARIANT_LABELS[v][0]}{' SF' if VARIANT_LABELS[v][1] else ''}" for v in order]
    ax.set_xticks(x, ticks, rotation=30, ha="right", fontsize=7)
    ax.set_ylabel("ATE (m)")
    ax.grid(True, axis="y", alpha=0.3)
    ax.legend(fontsize=8)
    return fig


def _column_best(rows: dict[str, dict], key: str) -> float | None:
    vals = [float(r[key]) for r in rows.values() if is_number(r.get(key))]
    return min(vals) if vals else None


def _claim_lines(claims: list[dict]) -> list[str]:
    lines = []
    for c in claims:
        mark = {True: "holds", False: "does NOT hold", None: "not testable (missing numbers)"}[c["holds"]]
        extra = ""
        if c.get("values"):
            extra = " (" + ", ".join(f"{k} {number_text(v)}" for k, v in c["values"].items()) + ")"
        if c.get("per_sequence_wins"):
            k, n = c["per_sequence_wins"]
            extra += f"; per sequence {k}/{n}"
        if c.get("significant") is not None:
            extra += ("; the difference exceeds the 95 % intervals" if c["significant"]
                      else "; the difference is within the 95 % intervals (not significant)")
        lines.append(f"- {c['text']}: **{mark}**{extra}")
    return lines


def _markdown(res: dict, cfg: AblationStudyConfig, per_seq: dict[str, dict[str, dict]]) -> str:
    means, params = res["table3"], res["params"]
    seqs = res["sequences"]
    lines = ["# Ablation study: feature modalities and selective fusion (DeepTIO Tables III and I)", "",
             f"Budget `{cfg.budget.name}`, platform {cfg.platform}; trained on {len(seqs['train'])} sequences "
             f"(validation {len(seqs['val'])}), tested on {len(seqs['test'])}: {', '.join(seqs['test'])}. "
             f"Wall time {res['wall_s'] / 60:.1f} min ({res['units_trained']} training units trained, "
             f"{len(res['training']) - res['units_trained']} reused; {res['runs_reused']} runs reused).", "",
             "## Table III: the impact of each feature modality and selective fusion", "",
             f"RPE over consecutive network frames (t in m, r in deg) and ATE (m, {cfg.align} alignment) of DeepTIO "
             "end to end, means over the test sequences; graph ATE: the hybrid graph fed with that variant's "
             "measurements. Best per column in bold.", "",
             "| Features | SF | weights | t (m) | r (°) | ATE (m) | graph ATE (m) | paper t | paper r | paper ATE |",
             "|---|:---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    best = {k: _column_best(means, k) for k in METRICS3}
    for v in cfg.variants:
        label, sf = VARIANT_LABELS[v]
        cells = []
        for k in METRICS3:
            s = number_text(means[v][k])
            if is_number(means[v][k]) and means[v][k] == best[k]:
                s = f"**{s}**"
            if means[v][f"n_{k}"] < len(seqs["test"]) and is_number(means[v][k]):
                s += f" ({means[v][f'n_{k}']}/{len(seqs['test'])})"
            cells.append(s)
        p = PAPER_TABLE3.get(v, {})
        lines.append(f"| {label} | {'✓' if sf else '-'} | {params[v]:,} | " + " | ".join(cells) + " | "
                     + " | ".join(number_text(p.get(k)) for k in ("rpe_t_m", "rpe_r_deg", "ate_m")) + " |")
    lines += ["", "Paper: hand-held data, 136 M weights with SF and 52 M without (our compact network is smaller; "
              "variants with one visual encoder pool it over twice the rows, so fused variants keep the fused size).",
              "",
              "### The paper's orderings on our numbers", ""] + _claim_lines(res["claims_table3"])
    gb = res["graph_lower_ate_than_end2end"]
    n_both = sum(1 for v in cfg.variants if is_number(means[v]["graph_ate_m"]) and is_number(means[v]["ate_m"]))
    which = f" ({', '.join(gb)})" if gb else ""
    lines += [f"- graph fusion lowers ATE against end2end for {len(gb)} of {n_both} variants{which}", ""]
    cells = {(s, f"{VARIANT_LABELS[v][0]}{' SF' if VARIANT_LABELS[v][1] else ''}"):
             tables.Cell(r["ate_m"]) if is_number(r.get("ate_m")) else tables.Cell(status="n/a")
             for v in cfg.variants for s, r in per_seq[v].items()}
    columns = tuple(dict.fromkeys(c for _, c in cells))
    shape = tables.TableShape("end2end ATE (m) per test sequence and variant", columns)
    lines += ["## Per sequence", "", tables.to_markdown(tables.build_table(shape, cells))]
    if cfg.plots:
        lines += ["![ATE per variant](plots/table3_ate.png)", ""]
    t1 = res["table1"]
    if t1 is not None:
        lines += ["## Table I: RPE between VINet and Fake VINet", "",
                  f"Per-pair errors against the RGB camera's motion over {t1['pairs']} test pairs, {t1['nuc_pairs']} "
                  f"of them touching a simulated NUC freeze; training data held {res['nuc_freezes_in_training']} NUC "
                  "freezes. Fake VINet = the teacher with Ψ_V replaced by Ψ_H fed thermal pairs. "
                  "Mean ± 95 % interval.", "",
                  "| Model | t (m) | r (°) | t, NUC pairs | r, NUC pairs | paper t | paper r |",
                  "|---|---:|---:|---:|---:|---:|---:|"]
        for k, lab in TABLE1_LABELS.items():
            s = t1["models"].get(k)
            if s is None:
                continue
            a, nz = s["all"], s["nuc"]
            paper = PAPER_TABLE1[k]
            with_ci = [f"{number_text(a[m])} ± {number_text(a.get(c))}"
                       for m, c in (("rpe_t_m", "ci95_t_m"), ("rpe_r_deg", "ci95_r_deg"))]
            plain = [number_text(x) for x in (nz["rpe_t_m"], nz["rpe_r_deg"], paper["rpe_t_m"], paper["rpe_r_deg"])]
            cells_k = [*with_ci, *plain]
            lines.append(f"| {lab} | " + " | ".join(cells_k) + " |")
        vs = t1["visual_sensitivity"]
        if is_number(vs):
            lines += ["", f"Teacher's visual sensitivity (mean |t(RGB) - t(blank images)| / mean |t|): {vs:.2e}"
                      + (f" (below {BLIND_TEACHER}: the teacher ignores its images, so Table I cannot tell Ψ_V, "
                         "Ψ_H (L2) and Ψ_H (Huber) apart)." if vs < BLIND_TEACHER else ".")]
        lines += ["", "### The paper's statements on our numbers", ""] + _claim_lines(t1["claims"]) + [""]
        if cfg.plots and t1["pairs"]:
            lines += ["![RPE CDFs](plots/table1_rpe_cdf.png)", ""]
    est = res["full_budget_estimate"]
    if est:
        lines += ["## Cost", "", f"This run: {res['wall_s'] / 60:.1f} min. `--budget full` (ESTIMATE from this "
                  "run's measured epoch times: "
                  f"{est['basis']}): about {est['total_s'] / 3600:.1f} h ({est['train_s'] / 3600:.1f} h training, "
                  f"{est['eval_s'] / 60:.0f} min evaluation) on the same machine.", ""]
    lines += ["## Caveats", "",
              f"- One training seed and {len(seqs['test'])} test sequence(s): differences of a few per cent are within "
              "run-to-run noise; the per-sequence win counts are a sign test, and with few sequences even 'all wins' "
              "is weak evidence.",
              f"- Budget `{cfg.budget.name}`: {budget_text(cfg.budget)}. Far from the paper's 200 epochs per stage, so "
              "the orderings say more about how fast each variant learns than about its converged accuracy.",
              "- Ψ_H and the teacher are shared by all variants (trained once), as in the paper; the variants without "
              "Ψ_H use the same input normalisation.",
              "- Table I's interval treats pairs as independent; consecutive pairs are correlated, so the true "
              "interval is wider.",
              "- RPE is over consecutive network frames (about 0.2 s) on the estimate after rigid alignment (which "
              "leaves relative motion unchanged).",
              "- Data are simulated; absolute numbers do not transfer to the paper's real sequences."]
    if res["notes"]:
        lines += ["", "## Problems", ""] + [f"- {n}" for n in res["notes"]]
    return "\n".join(lines) + "\n"
