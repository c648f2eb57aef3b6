"""``hybrid-tio study ...``: studies that orchestrate runs and write Markdown + PNG + JSON."""
from __future__ import annotations

from pathlib import Path

import click

from hybrid_tio.app.executor import executor_options, make_executor


@click.group("study")
def study_group() -> None:
    """Studies: each writes a Markdown report, PNG plots and a JSON record, and reruns cheaply."""


@study_group.command("calibration")
@click.option("--data", "data_dir", required=True, type=click.Path(exists=True, file_okay=False, path_type=Path),
              help="Suite folder with manifest.yaml (its validation/test lists), or a folder of sequences split by "
                   "tag or sub-folder name.")
@click.option("--model", "model_dir", type=click.Path(exists=True, file_okay=False, path_type=Path), default=None,
              help="DeepTIO model folder (default: the shipped model).")
@click.option("--out", required=True, type=click.Path(file_okay=False, path_type=Path),
              help="Output folder: calibration.md, calibration.json, plots/, runs/ (the cache).")
@click.option("--val-split", default="val", show_default=True,
              help="Calibration split: manifest split, tag or folder name.")
@click.option("--test-split", default="test", show_default=True,
              help="Test split (never fitted on): manifest split, tag or folder name.")
@click.option("--primary", type=click.Choice(["scale", "per_axis", "log_affine"]), default="scale", show_default=True,
              help="Recalibration used for the goal check and the recalibrated graph run.")
@click.option("--oracle", default=None, metavar="SIGMA_ROT_RAD,SIGMA_TRANS_M",
              help="Study the graph's ground-truth oracle measurements with these sigmas (rad, m) instead of the "
                   "network.")
@click.option("--no-fused", is_flag=True,
              help="Skip the graph runs and the fused-state NEES (keyframe marginals, rad and m).")
@click.option("--no-plots", is_flag=True,
              help="Skip the PNG plots (reliability diagram, z histograms, NEES over time in s).")
@click.option("--workers", type=click.IntRange(min=1), default=1, show_default=True,
              help="Sequences at a time: local processes (1: this process) or the CPUs of a local Ray instance.")
@executor_options
def calibration(data_dir: Path, model_dir: Path | None, out: Path, val_split: str, test_split: str, primary: str,
                oracle: str | None, no_fused: bool, no_plots: bool, workers: int, executor_kind: str,
                ray_address: str | None) -> None:
    """NEES/ANEES (dimensionless), coverage and recalibration of the learned 6-DoF covariance."""
    from hybrid_tio.eval.studies.calibration import CalibrationStudyConfig, run_study

    cfg = CalibrationStudyConfig(val_split=val_split, test_split=test_split, primary=primary, oracle=oracle,
                                 fused=not no_fused, plots=not no_plots)
    with make_executor(executor_kind, workers, ray_address) as ex:
        res = run_study(data_dir, model_dir, out, cfg, executor=ex)
    s = res["measurements"]["test_recalibrated"][primary]
    verdict = "met" if res["measurements"]["goal"][primary]["met"] else "NOT met"
    click.echo(f"test ANEES/d {res['measurements']['test_raw']['anees_over_d']:.3f} raw -> "
               f"{s['anees_over_d']:.3f} {primary}; "
               f"95 % coverage {s['coverage']['0.95']:.3f}; goal {verdict} -> {out / 'calibration.md'}")
    for platform, row in res["measurements"]["per_platform"].items():
        fitted = row["test_recalibrated"]
        click.echo(f"  {platform}: test ANEES/d {row['test_raw']['anees_over_d']:.3f} raw"
                   + (f" -> {fitted['anees_over_d']:.3f} fitted on its own validation samples, 95 % coverage "
                      f"{fitted['coverage']['0.95']:.3f}; goal {'met' if row['goal']['met'] else 'NOT met'}"
                      if fitted else "; no validation samples of this platform, no fit"))


@study_group.command("zupt")
@click.option("--data", "data_dir", required=True, type=click.Path(exists=True, file_okay=False, path_type=Path),
              help="Folder of sequences, or a suite folder with manifest.yaml; its hand-held sequences in the "
                   "chosen conditions are used.")
@click.option("--model", "model_dir", type=click.Path(exists=True, file_okay=False, path_type=Path), default=None,
              help="DeepTIO model folder for the graph and end2end runs (default: the shipped model).")
@click.option("--out", required=True, type=click.Path(file_okay=False, path_type=Path),
              help="Output folder: zupt.md, zupt.json, config.yaml, plots/*.png, runs/ (the cache).")
@click.option("--condition", "conditions", multiple=True, default=("smoke",), show_default=True,
              help="Visibility condition to select (simulator truth or tag); repeat for several.")
@click.option("--with-benign", is_flag=True, help="Also select benign sequences, for contrast.")
@click.option("--split", type=click.Choice(["all", "train", "val", "validation", "test"]), default="all",
              show_default=True,
              help="With a suite manifest.yaml in --data: only this split.")
@click.option("--extras", is_flag=True,
              help="Add the graph without standstill factors and IMU-only strapdown as columns.")
@click.option("--oracle", default=None, metavar="SIGMA_ROT_RAD,SIGMA_TRANS_M",
              help="Feed the graph methods ground-truth oracle measurements with these sigmas (rad, m) instead of "
                   "the network.")
@click.option("--max-dt", "max_dt_s", type=float, default=0.02, show_default=True,
              help="Association tolerance between trajectory stamps, s.")
@click.option("--no-plots", is_flag=True, help="Skip the per-sequence top-view plots (world x-y, m).")
@click.option("--workers", type=click.IntRange(min=1), default=1, show_default=True,
              help="Sequences at a time: local processes (1: this process) or the CPUs of a local Ray instance.")
@executor_options
def zupt(data_dir: Path, model_dir: Path | None, out: Path, conditions: tuple[str, ...], with_benign: bool, split: str,
         extras: bool, oracle: str | None, max_dt_s: float, no_plots: bool, workers: int, executor_kind: str,
         ray_address: str | None) -> None:
    """Fig. 7(d) with ground truth: graph, DeepTIO, ZUPT INS and VIO in smoke; ATE (m, % of distance), sim3 scale,
    shape similarity."""
    from hybrid_tio.eval.studies.zupt import ZuptStudyConfig, run_study

    conds = list(dict.fromkeys(list(conditions) + (["benign"] if with_benign else [])))
    cfg = ZuptStudyConfig(conditions=conds, split=None if split == "all" else split, extras=extras, oracle=oracle,
                          max_dt_s=max_dt_s, plots=not no_plots)
    with make_executor(executor_kind, workers, ray_address) as ex:
        res = run_study(data_dir, model_dir, out, cfg, executor=ex)
    failed = sum(m["status"] == "failed" for s in res["sequences"] for m in s["methods"].values())
    click.echo(f"{len(res['sequences'])} sequences, {res['runs_total']} runs ({res['runs_reused']} reused, "
               f"{failed} failed) -> {out / 'zupt.md'}")


def _mount_learning_studies() -> None:
    from hybrid_tio.app.commands.study_learning import ablation, rate
    from hybrid_tio.app.commands.study_sensitivity import sensitivity
    from hybrid_tio.app.commands.study_sensors import sensors

    study_group.add_command(ablation)
    study_group.add_command(rate)
    study_group.add_command(sensitivity)
    study_group.add_command(sensors)


_mount_learning_studies()
