"""``hybrid-tio report``: paper-shaped ATE tables and trajectory plots from a folder of runs."""
from __future__ import annotations

from pathlib import Path

import click

from hybrid_tio.eval.metrics import ALIGN_MODES
from hybrid_tio.eval.report import ReportConfig, build_report


@click.command("report")
@click.option("--runs", "runs_dir", required=True, type=click.Path(exists=True, file_okay=False, path_type=Path),
              help="Folder searched (any depth) for run.json files written by `hybrid-tio run`.")
@click.option("--out", required=True, type=click.Path(file_okay=False, path_type=Path),
              help="Output folder: report.md, report.json, plots/*.png.")
@click.option("--align", type=click.Choice(ALIGN_MODES), default="se3", show_default=True,
              help="Alignment of each estimate before ATE (m): rigid (se3), with scale (sim3), or none.")
@click.option("--max-dt", type=float, default=0.02, show_default=True, help="Max stamp difference for association, s.")
@click.option("--decimals", type=int, default=4, show_default=True, help="Decimals of ATE values (m) in the tables.")
@click.option("--no-plots", is_flag=True, help="Skip the per-sequence trajectory plots (PNG, world x-y in m).")
def report(runs_dir: Path, out: Path, align: str, max_dt: float, decimals: int, no_plots: bool) -> None:
    """Hand-held (Table IV shape) and robot (Table V shape) ATE tables, in m, for every run below RUNS."""
    cfg = ReportConfig(align=align, max_dt_s=max_dt, decimals=decimals, plots=not no_plots)
    rep = build_report(runs_dir, out, cfg)
    n_tables = len(rep["tables"])
    click.echo(f"{len(rep['runs'])} runs, {n_tables} table(s) -> {out / 'report.md'}")
    for s in rep["skipped"]:
        click.echo(f"skipped: {s}", err=True)
