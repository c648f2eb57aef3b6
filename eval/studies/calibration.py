"""``hybrid-tio study calibration``: how honest is the learned covariance, before and after
recalibration, per measurement and for the fused graph state.

Protocol: run DeepTIO (``end2end``, or the graph's oracle) on the validation and test sequences; per relative-pose
measurement ``e = Log(T_meas^-1 T_gt_rel)`` in the covariance's own tangent space (GTSAM order);
keep non-overlapping intervals so samples are independent; fit each recalibration on the validation
split only and apply it to the test split. Then run the graph on each test sequence with the raw and
the recalibrated measurements and check the NEES of its keyframe marginals against ground truth.
"""
from __future__ import annotations

import json
import math
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from hybrid_tio.app.executor import Executor, LocalExecutor, run_tasks
from hybrid_tio.app.runner import RunOptions
from hybrid_tio.core import atomic
from hybrid_tio.core.config_tree import save_yaml, to_dict
from hybrid_tio.core.covariance_file import read_covariance_csv
from hybrid_tio.core.errors import DataError
from hybrid_tio.core.nees import ANEES_GOAL, COVERAGE95_GOAL, positive_definite
from hybrid_tio.core.relpose import RelativePose, read_measurements, write_measurements
from hybrid_tio.core.sequence import Sequence
from hybrid_tio.core.trajectory import read_tum
from hybrid_tio.eval import calibration as cal
from hybrid_tio.eval import plots
from hybrid_tio.eval.run_index import find_sequence_dirs
from hybrid_tio.eval.studies.cache import cached_run, code_revision

FUSED_BLOCKS: dict[str, slice] = {"pose": slice(0, 6), "rot": slice(0, 3), "pos": slice(3, 6)}
"""Blocks of a keyframe's pose marginal whose NEES the study reports: their slices of the GTSAM-ordered
tangent [rotation, translation] (dof = slice length)."""
KEYFRAMES_CORRELATED = ("Keyframes are strongly correlated (consecutive ones share most of their information): "
                        "the per-keyframe 95 % band in the plots is a guide, not a test, and no chi-square bound "
                        "applies to these ANEES values.")
"""The line printed under every fused-state table."""


@dataclass
class CalibrationStudyConfig:
    """Settings of the calibration study (saved as config.yaml and in calibration.json). They only
    steer the analysis, so changing one reuses the cached runs."""

    val_split: str = "val"
    """Calibration split: the suite manifest's split of that name, else sequences whose tags or path contain it."""
    test_split: str = "test"
    """Test split (never fitted on): the manifest's split, else sequences whose tags or path contain it."""
    kinds: list[str] = field(default_factory=lambda: ["scale", "per_axis", "log_affine"])
    """Recalibrations fitted on the validation split (scale: s = ANEES/d; the others by NLL)."""
    primary: str = "scale"
    """Recalibration used for the goal check and for the recalibrated graph run."""
    confidence: float = 0.95
    """Confidence of the two-sided chi-square bounds on ANEES."""
    reliability_bins: int = 20
    """Grid points of the reliability diagram (p in 0..1)."""
    oracle: str | None = None
    """Measurement source: None = the network (``end2end``); ``"sigma_rot_rad,sigma_trans_m"`` = the graph's
    ground-truth oracle with that noise (a check of the pipeline and of the graph's own consistency)."""
    fused: bool = True
    """Also run the graph on the test split (raw and recalibrated measurements) and check its marginals."""
    fused_align: str = "yaw"
    """World-frame correction of the graph estimate at its first keyframe: yaw (yaw + position), full, none."""
    plots: bool = True
    """Write the reliability diagram, per-axis z histograms and fused NEES plots (PNG)."""
    anees_goal: tuple[float, float] = ANEES_GOAL
    """Target interval of ANEES/d on the test split after recalibration (issues [5/5] and [2/5])."""
    coverage95_goal: tuple[float, float] = COVERAGE95_GOAL
    """Target interval of the 95 % region's coverage on the test split after recalibration (issue [2/5]'s
    interval; issue [5/5] had asked for 0.92-0.98)."""


@dataclass
class SequenceSamples:
    """Measurement errors of one sequence. ``independent`` indexes the non-overlapping subset."""

    name: str
    errors: np.ndarray
    covs: np.ndarray
    intervals_ns: np.ndarray
    independent: np.ndarray
    platform: str
    """``sequence.yaml``'s platform (handheld, robot): the per-platform part of the study groups by it."""
    skipped: list[str] = field(default_factory=list)

    @property
    def ind_errors(self) -> np.ndarray:
        return self.errors[self.independent]

    @property
    def ind_covs(self) -> np.ndarray:
        return self.covs[self.independent]


def samples_from(seq: Sequence, meas: list[RelativePose], skipped: list[str] | None = None) -> SequenceSamples:
    """Errors of ``meas`` against ``seq``'s ground truth and their independent subset."""
    e, c, iv = cal.measurement_errors(meas, seq.groundtruth_or_raise())
    ind = cal.non_overlapping(iv) if len(iv) else np.zeros(0, dtype=np.int64)
    return SequenceSamples(seq.name, e, c, iv, ind, seq.platform, list(skipped or []))


def _stack(samples: list[SequenceSamples]) -> tuple[np.ndarray, np.ndarray]:
    e = [s.ind_errors for s in samples if len(s.independent)]
    c = [s.ind_covs for s in samples if len(s.independent)]
    if not e:
        return np.zeros((0, 6)), np.zeros((0, 6, 6))
    return np.concatenate(e), np.concatenate(c)


def goal_check(summary: dict, cfg: CalibrationStudyConfig) -> dict:
    """Whether ANEES/d and the 95 % coverage fall inside the configured goal intervals."""
    if not summary.get("n"):
        return {"anees_ok": False, "coverage95_ok": False, "met": False}
    a = summary["anees_over_d"]
    c = summary["coverage"]["0.95"]
    ok_a = cfg.anees_goal[0] <= a <= cfg.anees_goal[1]
    ok_c = cfg.coverage95_goal[0] <= c <= cfg.coverage95_goal[1]
    return {"anees_ok": ok_a, "coverage95_ok": ok_c, "met": ok_a and ok_c}


def _summarizer(cfg: CalibrationStudyConfig):
    """``cal.summarize`` with the study's confidence and reliability grid."""
    return lambda e, c: cal.summarize(e, c, cfg.confidence, cfg.reliability_bins)


def analyze(val: list[SequenceSamples], test: list[SequenceSamples],
            cfg: CalibrationStudyConfig) -> tuple[dict, dict[str, cal.Recalibration]]:
    """Fit every recalibration on the pooled independent validation samples, apply to the test split.

    Returns the JSON-ready measurement part of the study and the fitted recalibrations.
    """
    if cfg.primary not in cfg.kinds:
        raise ValueError(f"primary recalibration {cfg.primary!r} is not among kinds {cfg.kinds}")
    ve, vc = _stack(val)
    te, tc = _stack(test)
    if len(ve) < 2:
        raise DataError(val[0].name if val else "validation split",
                        f"only {len(ve)} independent validation samples: cannot fit a recalibration")
    if len(te) == 0:
        raise DataError(test[0].name if test else "test split", "no test samples inside the ground truth")
    summ = _summarizer(cfg)
    fits = {k: cal.fit_recalibration(ve, vc, k) for k in cfg.kinds}  # type: ignore[arg-type]
    out: dict = {
        "val_raw": summ(ve, vc),
        "test_raw": summ(te, tc),
        "fits": {k: r.to_dict() for k, r in fits.items()},
        "val_fitted": {k: summ(ve, r.apply(vc)) for k, r in fits.items()},
        "test_recalibrated": {k: summ(te, r.apply(tc)) for k, r in fits.items()},
        "per_sequence": {},
        "counts": {s.name: {"all": int(len(s.errors)), "independent": int(len(s.independent)),
                            "skipped_rows": len(s.skipped)} for s in val + test},
    }
    prim = fits[cfg.primary]
    for s in test:
        if len(s.independent):
            out["per_sequence"][s.name] = {"raw": summ(s.ind_errors, s.ind_covs),
                                           cfg.primary: summ(s.ind_errors, prim.apply(s.ind_covs))}
    out["goal"] = {"raw": goal_check(out["test_raw"], cfg),
                   cfg.primary: goal_check(out["test_recalibrated"][cfg.primary], cfg)}
    out["per_platform"] = per_platform(val, test, cfg)
    return out, fits


def per_platform(val: list[SequenceSamples], test: list[SequenceSamples], cfg: CalibrationStudyConfig) -> dict:
    """Per platform of the test split: the validation and test summaries, the primary recalibration fitted on
    that platform's validation samples alone (as the model bundle stores one per platform), the test split under
    it and its goal check. A platform without 2 independent validation samples gets no fit (``fit`` None): the
    validation split must hold enough of every platform."""
    summ = _summarizer(cfg)
    out: dict = {}
    for platform in sorted({s.platform for s in test}):
        ve, vc = _stack([s for s in val if s.platform == platform])
        te, tc = _stack([s for s in test if s.platform == platform])
        if len(te) == 0:
            continue
        row: dict = {"val_raw": summ(ve, vc), "test_raw": summ(te, tc), "fit": None, "test_recalibrated": None,
                     "goal": goal_check({}, cfg)}
        if len(ve) >= 2:
            fit = cal.fit_recalibration(ve, vc, cfg.primary)  # type: ignore[arg-type]
            row["fit"] = fit.to_dict()
            row["test_recalibrated"] = summ(te, fit.apply(tc))
            row["goal"] = goal_check(row["test_recalibrated"], cfg)
        out[platform] = row
    return out


def fused_nees(est, gt, stamps_s: np.ndarray, pose_covs: np.ndarray, align: str = "yaw") -> dict:
    """NEES of keyframe pose marginals against ground truth: full pose (6 dof), rotation (3), position (3).

    Errors are ``Log(T_est^-1 T_gt)`` after the world-frame correction ``align`` at the first keyframe.
    Keyframes whose marginal is not positive definite are dropped and counted.
    Consecutive keyframes share most of their information, so the samples are strongly correlated:
    the chi-square bound on ANEES is *not* valid here; the per-sample 95 % gate fraction is reported.
    """
    e, idx = cal.state_errors(est, gt, stamps_s, align)  # type: ignore[arg-type]
    pd = positive_definite(pose_covs[idx])
    e, idx = e[pd], idx[pd]
    if len(idx) == 0:
        return {"n": 0, "not_positive_definite": int((~pd).sum())}
    C = pose_covs[idx]
    out: dict = {"n": int(len(idx)), "not_positive_definite": int((~pd).sum()), "t_s": stamps_s[idx].tolist()}
    for name, sl in FUSED_BLOCKS.items():
        d = sl.stop - sl.start
        eps = cal.nees(e[:, sl], C[:, sl, sl])
        out[name] = {"anees": float(eps.mean()), "anees_over_d": float(eps.mean() / d),
                     "coverage": {f"{k:g}": v for k, v in cal.coverage(eps, d).items()}, "nees": eps.tolist()}
    return out


def split_sequences(data_dir: Path, cfg: CalibrationStudyConfig) -> dict[str, list[Path]]:
    """Validation and test sequence folders: from the suite's ``manifest.yaml`` when ``data_dir`` has
    one (``validation`` and ``val`` are the same split), else every sequence below ``data_dir`` whose
    tags or path contain the split's name."""
    data_dir = Path(data_dir)
    if (data_dir / "manifest.yaml").is_file():
        from hybrid_tio.core.manifest import read_manifest

        lists = read_manifest(data_dir)
        out = {}
        for split in (cfg.val_split, cfg.test_split):
            key = "val" if split == "validation" else split
            if key not in lists:
                raise DataError(data_dir / "manifest.yaml", f"no split {split!r}; the manifest has {sorted(lists)}")
            out[split] = list(lists[key])
    else:
        found = find_sequence_dirs(data_dir)
        if not found:
            raise DataError(data_dir, "no sequence folders (sequence.yaml) below this folder")
        out = {cfg.val_split: [], cfg.test_split: []}
        for p in found:
            seq_tags = set(Sequence.open(p).tags)
            parts = set(p.relative_to(data_dir).parts)
            for split in out:
                if split in seq_tags or split in parts:
                    out[split].append(p)
    for split, seqs in out.items():
        if not seqs:
            raise DataError(data_dir, f"no sequence tagged or placed under {split!r}")
    both = set(out[cfg.val_split]) & set(out[cfg.test_split])
    if both:
        raise DataError(sorted(both)[0], "sequence is in both the validation and the test split")
    return out


def _source_task(job: tuple[Path, str, CalibrationStudyConfig, Path | None, Path],
                 ) -> tuple[SequenceSamples | None, int, str | None]:
    """One sequence's (cached) measurement run: its samples and cache hit, or None and the failure note."""
    path, name, cfg, model, rdir = job
    seq = Sequence.open(path)
    seq.groundtruth_or_raise()
    mode, opts = _source(cfg, model, name)
    try:
        _, hit = cached_run(mode, path, rdir, opts)
    except Exception as exc:  # an estimator failure is a finding of the study, not a crash
        return None, 0, f"{mode} failed on {name}: {exc}"
    meas, skipped = read_measurements(rdir / "measurements.csv")
    return samples_from(seq, meas, skipped), int(hit), None


def _fused_task(job: tuple[Path, Path, Path | None, cal.Recalibration, CalibrationStudyConfig],
                ) -> tuple[dict, int, list[str]]:
    """One test sequence's graph runs (raw and recalibrated) and their state NEES, with their notes."""
    root, sdir, model, recal, cfg = job
    notes: list[str] = []
    fused, hits = _fused_for(Sequence.open(root), sdir, model, recal, cfg, notes)
    return fused, hits, notes


def run_study(data_dir: str | Path, model_dir: str | Path | None, out_dir: str | Path,
              cfg: CalibrationStudyConfig | None = None, executor: Executor | None = None) -> dict:
    """The whole study: runs, analysis, ``calibration.md``, ``calibration.json`` and plots.

    The measurement runs (one task per sequence) and the fused graph runs (one task per test
    sequence) go on ``executor`` (an entered ``hybrid_tio.app.executor`` executor; default: this
    process); the analysis and the files stay here. Runs are cached (``studies.cache``): a rerun
    with the same code, model and sequences only redoes the analysis, so changing an analysis
    setting is cheap."""
    cfg = cfg or CalibrationStudyConfig()
    executor = executor or LocalExecutor(1)
    out_dir = Path(out_dir)
    model = Path(model_dir) if model_dir is not None else None
    splits = split_sequences(Path(data_dir), cfg)
    runs_dir = out_dir / "runs"
    seqs = {split: [Sequence.open(p) for p in paths] for split, paths in splits.items()}
    for s in (s for ss in seqs.values() for s in ss):
        s.groundtruth_or_raise()  # a sequence without ground truth stops the study before any run
    tasks = [(f"{split}/{s.name}", (s.root, s.name, cfg, model, runs_dir / split / s.name / "source"))
             for split, ss in seqs.items() for s in ss]
    done = run_tasks(executor, _source_task, tasks, what="calibration measurement runs")
    samples: dict[str, list[SequenceSamples]] = {}
    reused = 0
    notes: list[str] = []
    for split, ss in seqs.items():
        samples[split] = []
        for s in ss:
            sample, hit, note = done[f"{split}/{s.name}"]
            reused += hit
            if note is not None:
                notes.append(note)
            else:
                samples[split].append(sample)
    meas_part, fits = analyze(samples[cfg.val_split], samples[cfg.test_split], cfg)
    result: dict = {"config": to_dict(cfg), "code_revision": code_revision(), "model": str(model) if model else None,
                    "splits": {k: [str(p) for p in v] for k, v in splits.items()}, "measurements": meas_part,
                    "fused": {}, "notes": notes}
    if cfg.fused:
        roots = {s.name: s.root for s in seqs[cfg.test_split]}
        tasks = [(s.name, (roots[s.name], runs_dir / cfg.test_split / s.name, model, fits[cfg.primary], cfg))
                 for s in samples[cfg.test_split]]
        fused_runs = run_tasks(executor, _fused_task, tasks, what="calibration graph runs")
        for name, (fused, hits, fused_notes) in fused_runs.items():
            result["fused"][name] = fused
            reused += hits
            notes.extend(fused_notes)
    result["runs_reused"] = int(reused)
    out_dir.mkdir(parents=True, exist_ok=True)
    if cfg.plots:
        _write_plots(result, samples[cfg.test_split], fits, cfg, out_dir)
    save_yaml(out_dir / "config.yaml", cfg)
    atomic.write_text(out_dir / "calibration.json", json.dumps(_json_safe(result), indent=2))
    atomic.write_text(out_dir / "calibration.md", to_markdown(result, cfg))
    return result


def _source(cfg: CalibrationStudyConfig, model: Path | None, seq_name: str) -> tuple[str, RunOptions]:
    """Run mode and options that produce the measurements under study. The oracle's noise seed is
    derived from the sequence name, so sequences get independent (and reproducible) noise."""
    if cfg.oracle is not None:
        return "graph", RunOptions(oracle=cfg.oracle, seed=zlib.crc32(seq_name.encode()))
    return "end2end", RunOptions(model=model)


def _fused_for(seq: Sequence, sdir: Path, model: Path | None, recal: cal.Recalibration, cfg: CalibrationStudyConfig,
               notes: list[str]) -> tuple[dict, int]:
    """Graph runs on raw and recalibrated measurements of one test sequence, and their state NEES."""
    raw_csv = sdir / "source" / "measurements.csv"
    meas, _ = read_measurements(raw_csv)
    recal_csv = sdir / "recalibrated_measurements.csv"
    covs = recal.apply(np.array([m.cov for m in meas])) if meas else np.zeros((0, 6, 6))
    write_measurements(recal_csv, [RelativePose(m.t0_ns, m.t1_ns, m.T, c) for m, c in zip(meas, covs)])
    out, hits = {}, 0
    inflation = graph_inflation(sdir / "source")
    for variant, csv in (("raw", raw_csv), (cfg.primary, recal_csv)):
        rdir = sdir / f"graph_{variant}"
        try:
            # the oracle's relative poses do not read the IMU: they may carry the time offset
            params: dict = ({"time_offset.measurements_imu_free": True} if cfg.oracle is not None
                            else {"relpose.cov_scale": inflation})
            _, hit = cached_run("graph", seq.root, rdir, RunOptions(model=model, measurements=csv, params=params))
        except Exception as exc:
            notes.append(f"graph ({variant}) failed on {seq.name}: {exc}")
            continue
        hits += hit
        if not (rdir / "covariance.csv").is_file():
            notes.append(f"graph ({variant}) on {seq.name} wrote no covariance.csv")
            continue
        stamps, P, _ = read_covariance_csv(rdir / "covariance.csv")
        out[variant] = fused_nees(read_tum(rdir / "trajectory.tum"), seq.groundtruth_or_raise(), stamps, P,
                                  cfg.fused_align)
        if out[variant]["not_positive_definite"]:
            notes.append(f"graph ({variant}) on {seq.name}: {out[variant]['not_positive_definite']} keyframe "
                         "marginals not positive definite, left out")
    return out, hits


def graph_inflation(source_dir: Path) -> float:
    """The factor inflation ``run --mode graph`` gives the network's relative poses on this sequence (the model's
    ``graph_scale`` for its platform, from the source run's ``run.json`` ``cov_calibration``; 1 for the oracle),
    so that the study's graph fuses the measurements file as the graph fuses the network."""
    rec = json.loads((source_dir / "run.json").read_text())
    return float((rec.get("cov_calibration") or {}).get("graph_scale", 1.0))


def _write_plots(result: dict, test: list[SequenceSamples], fits: dict[str, cal.Recalibration],
                 cfg: CalibrationStudyConfig, out_dir: Path) -> None:
    m = result["measurements"]
    curves = {"raw": (np.array(m["test_raw"]["reliability"]["p"]), np.array(m["test_raw"]["reliability"]["empirical"]))}
    for k, s in m["test_recalibrated"].items():
        curves[k] = (np.array(s["reliability"]["p"]), np.array(s["reliability"]["empirical"]))
    plot_dir = out_dir / "plots"
    plots.save_png(plots.reliability_figure(curves, "Reliability, test split (NEES, d = 6)"),
                   plot_dir / "reliability_test.png")
    te, tc = _stack(test)
    plots.save_png(plots.z_histogram_figure(cal.per_axis_z(te, tc), cal.AXES, "Per-axis z, test split, raw"),
                   plot_dir / "z_test_raw.png")
    prim = fits[cfg.primary].apply(tc)
    z_prim = plots.z_histogram_figure(cal.per_axis_z(te, prim), cal.AXES, f"Per-axis z, test split, {cfg.primary}")
    plots.save_png(z_prim, plot_dir / f"z_test_{cfg.primary}.png")
    for platform, row in m["per_platform"].items():
        _platform_plots(platform, row, [s for s in test if s.platform == platform], cfg, plot_dir)
    for name, variants in result["fused"].items():
        for variant, f in variants.items():
            if not f.get("n"):
                continue
            for block, sl in FUSED_BLOCKS.items():
                fig = plots.nees_time_figure(np.array(f["t_s"]), np.array(f[block]["nees"]), sl.stop - sl.start,
                                             f"Fused {block} NEES, {name} ({variant})")
                plots.save_png(fig, plot_dir / _fused_plot_name(name, variant, block))


def _platform_plots(platform: str, row: dict, test: list[SequenceSamples], cfg: CalibrationStudyConfig,
                    plot_dir: Path) -> None:
    """One platform's reliability diagram (raw and fitted on its validation samples) and per-axis z histograms."""
    curves = {"raw": row["test_raw"]["reliability"]}
    if row["test_recalibrated"] is not None:
        curves[f"{cfg.primary} ({platform} val)"] = row["test_recalibrated"]["reliability"]
    arrays = {k: (np.array(c["p"]), np.array(c["empirical"])) for k, c in curves.items()}
    plots.save_png(plots.reliability_figure(arrays, f"Reliability, test split, {platform} (NEES, d = 6)"),
                   plot_dir / f"reliability_{platform}.png")
    te, tc = _stack(test)
    variants = {"raw": tc}
    if row["fit"] is not None:
        variants[cfg.primary] = cal.Recalibration.from_dict(row["fit"]).apply(tc)
    for variant, covs in variants.items():
        plots.save_png(plots.z_histogram_figure(cal.per_axis_z(te, covs), cal.AXES,
                                                f"Per-axis z, test split, {platform}, {variant}"),
                       plot_dir / f"z_{platform}_{variant}.png")


def _fused_plot_name(name: str, variant: str, block: str) -> str:
    """File name of one fused-NEES-against-time plot (the pose's keeps the historical name)."""
    return f"fused_nees_{name}_{variant}.png" if block == "pose" else f"fused_nees_{name}_{variant}_{block}.png"


def _json_safe(x):
    if isinstance(x, dict):
        return {k: _json_safe(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_json_safe(v) for v in x]
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def _row(label: str, s: dict) -> str:
    if not s.get("n"):
        return f"| {label} | 0 | – | – | – | – | – | – | – |"
    lo, hi = s["anees_bounds"]
    d = s["d"]
    c = s["coverage"]
    bs = s["block_sharpness"]
    return (f"| {label} | {s['n']} | {s['anees_over_d']:.3f} | [{lo / d:.3f}, {hi / d:.3f}] | {c['0.68']:.3f} | "
            f"{c['0.95']:.3f} | {c['0.99']:.3f} | {s['miscalibration_area']:.3f} | "
            f"{bs['rot_rad']:.2e} / {bs['trans_m']:.2e} |")


def _platform_markdown(rows: dict, cfg: CalibrationStudyConfig, head: str) -> list[str]:
    """The per-platform section: summaries with the chi-square bounds, each platform's own fit and verdict."""
    if not rows:
        return []
    lines = ["## Per platform (recalibration fitted on the platform's own validation samples)", "",
             head.replace("| samples |", "| platform |")]
    verdicts = []
    for platform, row in rows.items():
        lines += [_row(f"{platform}, validation, raw", row["val_raw"]), _row(f"{platform}, test, raw", row["test_raw"])]
        if row["fit"] is None:
            verdicts.append(f"- **{platform}: no fit**, fewer than 2 independent validation samples of this platform.")
            continue
        s = row["test_recalibrated"]
        lines.append(_row(f"{platform}, test, {cfg.primary} {json.dumps(row['fit']['params'])}", s))
        verdicts.append(f"- **{platform}: goal {'met' if row['goal']['met'] else 'NOT met'}**, ANEES/d = "
                        f"{s['anees_over_d']:.3f}, 95 % coverage = {s['coverage']['0.95']:.3f}.")
    lines += ["", *verdicts, ""]
    if cfg.plots:
        lines += [" ".join(f"![reliability {p}](plots/reliability_{p}.png) ![z {p} raw](plots/z_{p}_raw.png)"
                           + (f" ![z {p} {cfg.primary}](plots/z_{p}_{cfg.primary}.png)" if r["fit"] else "")
                           for p, r in rows.items()), ""]
    return lines


def to_markdown(result: dict, cfg: CalibrationStudyConfig) -> str:
    """The study's Markdown: measurement table, goal verdict, per-sequence and fused-state tables, caveats."""
    m = result["measurements"]
    head = ("| samples | N | ANEES/d | 95 % bounds /d | cov 68 % | cov 95 % | cov 99 % | miscal. area | "
            "sharpness rot (rad) / trans (m) |\n"
            "|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    source = f"oracle ({cfg.oracle})" if cfg.oracle else f"network, model `{result['model']}`"
    lines = ["# Calibration study: relative-pose covariance", "",
             f"Measurements: {source}, code revision `{result['code_revision']}`. Validation: "
             f"{len(result['splits'][cfg.val_split])} sequences, test: {len(result['splits'][cfg.test_split])}. "
             "Recalibrations are fitted on validation only.", "",
             "## Per measurement (independent, non-overlapping pairs)", "", head,
             _row("validation, raw", m["val_raw"]), _row("test, raw", m["test_raw"])]
    lines += [_row(f"test, {k} (fit on val)", s) for k, s in m["test_recalibrated"].items()]
    fits = "; ".join(f"{k} {json.dumps(v['params'])}" for k, v in m["fits"].items())
    lines += ["", f"Fitted recalibrations: {fits}", ""]
    g = m["goal"][cfg.primary]
    s = m["test_recalibrated"][cfg.primary]
    verdict = "met" if g["met"] else "NOT met"
    lines += [f"**Goal ({cfg.primary}, test split): {verdict}.** ANEES/d = {s['anees_over_d']:.3f} "
              f"(goal {list(cfg.anees_goal)}, {'ok' if g['anees_ok'] else 'outside'}); "
              f"95 % coverage = {s['coverage']['0.95']:.3f} (goal {list(cfg.coverage95_goal)}, "
              f"{'ok' if g['coverage95_ok'] else 'outside'}).", ""]
    if m["per_sequence"]:
        lines += ["### Test sequences", "", head.replace("| samples |", "| sequence |")]
        for name, v in m["per_sequence"].items():
            lines += [_row(f"{name}, raw", v["raw"]), _row(f"{name}, {cfg.primary}", v[cfg.primary])]
        lines.append("")
    if cfg.plots:
        lines += ["![reliability](plots/reliability_test.png) ![z raw](plots/z_test_raw.png) "
                  f"![z recalibrated](plots/z_test_{cfg.primary}.png)", ""]
    lines += _platform_markdown(m["per_platform"], cfg, head)
    if result["fused"]:
        lines += ["## Fused state (graph keyframe marginals vs ground truth)", "",
                  "| sequence | measurements | keyframes | pose ANEES/d | pose cov 95 % | rot ANEES/3 | pos ANEES/3 | "
                  "pos cov 95 % |",
                  "|---|---|---:|---:|---:|---:|---:|---:|"]
        for name, variants in result["fused"].items():
            for variant, f in variants.items():
                if not f.get("n"):
                    lines.append(f"| {name} | {variant} | 0 | – | – | – | – | – |")
                    continue
                lines.append(f"| {name} | {variant} | {f['n']} | {f['pose']['anees_over_d']:.3f} | "
                             f"{f['pose']['coverage']['0.95']:.3f} | "
                             f"{f['rot']['anees_over_d']:.3f} | {f['pos']['anees_over_d']:.3f} | "
                             f"{f['pos']['coverage']['0.95']:.3f} |")
        lines += ["", KEYFRAMES_CORRELATED, ""]
        if cfg.plots:
            lines += [" ".join(f"![{block} {name} {variant}](plots/{_fused_plot_name(name, variant, block)})"
                               for name, variants in result["fused"].items() for variant in variants
                               for block in FUSED_BLOCKS if variants[variant].get("n")), ""]
    lines += ["## Caveats", "",
              "- ANEES bounds assume independent samples: only non-overlapping measurement intervals are used; errors "
              "of adjacent pairs still share a frame, so the bounds are optimistic if the network's errors are "
              "correlated in time.",
              "- Recalibration is fitted on the validation split and applied unchanged to the test split; a domain "
              "shift between them (scenario, smoke, motion) shows as a remaining miscalibration.",
              "- Sharpness mixes units for the full pose; the per-block values (rad, m) are the ones to compare.",
              "- Fused-state NEES uses consecutive keyframes, which are strongly correlated: no chi-square bound "
              f"applies; the estimate is first corrected in {cfg.fused_align} at its first keyframe (unobservable "
              "gauge). The IMU feeds both the network and the preintegration, so the fused state can be overconfident "
              "even with calibrated measurements.",
              "- Simulated data: the numbers describe the simulator's noise, not a real camera's."]
    if result["notes"]:
        lines += ["", "## Problems", ""] + [f"- {n}" for n in result["notes"]]
    return "\n".join(lines) + "\n"
