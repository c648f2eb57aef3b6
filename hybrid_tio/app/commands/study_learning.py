"""``hybrid-tio study ablation`` and ``hybrid-tio study rate``: the learning studies (DeepTIO Tables III
and I, Fig. 6). Mounted into the ``study`` group by ``hybrid_tio.app.commands.study``."""
from __future__ import annotations

from pathlib import Path

import click

from hybrid_tio.app.executor import executor_options, make_executor

_DATA = dict(required=True, type=click.Path(exists=True, file_okay=False, path_type=Path),
             help="Suite folder with manifest.yaml (train/val/test lists), e.g. from "
                  "`hybrid-tio simulate --suite paper`.")
_BUDGET = dict(type=click.Choice(["quick", "full"]), default="quick", show_default=True,
               help="quick: a few epochs per stage on a subset of cuts and 3 test sequences (~25 min on 2 CPU cores "
                    "for the ablation on the paper suite); full: the compact preset's schedule on every sequence "
                    "(hours; the report estimates it).")
_PLATFORM = dict(type=click.Choice(["handheld", "robot", "all"]), default="handheld", show_default=True,
                 help="Sequences trained and tested on (the paper's tables: hand-held).")
_CACHE = dict(type=click.Path(file_okay=False, path_type=Path), default=None,
              help="Folder of cached trained models (default OUT/train); give both studies the same one to train "
                   "shared models once.")


def _log(msg: str) -> None:
    click.echo(msg, err=True)


@click.command("ablation")
@click.option("--data", "data_dir", **_DATA)
@click.option("--out", required=True, type=click.Path(file_okay=False, path_type=Path),
              help="Output folder: ablation.md, ablation.json, plots/, runs/ (cached runs), train/ (cached models).")
@click.option("--budget", "budget_name", **_BUDGET)
@click.option("--variants", default=None, metavar="NAME,NAME",
              help="Subset of variants (default: all eight; see model-info --list-variants).")
@click.option("--platform", **_PLATFORM)
@click.option("--train-cache", **_CACHE)
@click.option("--no-graph", is_flag=True, help="Skip the graph-mode ATE (m) runs.")
@click.option("--no-table1", is_flag=True,
              help="Skip Table I (VINet vs Fake VINet RPE, m and deg) and its L2 hallucination encoder.")
@click.option("--no-plots", is_flag=True, help="Skip the PNG plots (ATE in m per variant, RPE CDFs in m and deg).")
@click.option("--workers", type=click.IntRange(min=1), default=1, show_default=True,
              help="Test sequences evaluated at a time: local processes (1: this process) or local Ray CPUs.")
@executor_options
def ablation(data_dir: Path, out: Path, budget_name: str, variants: str | None, platform: str, train_cache: Path | None,
             no_graph: bool, no_table1: bool, no_plots: bool, workers: int, executor_kind: str,
             ray_address: str | None) -> None:
    """DeepTIO Table III (RPE t in m, r in deg, ATE in m, graph ATE in m, weights per variant) and Table I."""
    from hybrid_tio.eval.studies.ablation import AblationStudyConfig, budget, run_study

    cfg = AblationStudyConfig(budget=budget(budget_name), platform=platform,  # type: ignore[arg-type]
                              graph=not no_graph, table1=not no_table1, plots=not no_plots)
    if variants:
        cfg.variants = [v.strip() for v in variants.split(",") if v.strip()]
    with make_executor(executor_kind, workers, ray_address) as ex:
        res = run_study(data_dir, out, cfg, train_cache, log=_log, executor=ex)
    held = sum(1 for c in res["claims_table3"] if c["holds"])
    tested = sum(1 for c in res["claims_table3"] if c["holds"] is not None)
    click.echo(f"{len(cfg.variants)} variants on {len(res['sequences']['test'])} test sequences; "
               f"{held}/{tested} of the paper's "
               f"orderings hold; {res['wall_s'] / 60:.1f} min -> {out / 'ablation.md'}")


@click.command("rate")
@click.option("--data", "data_dir", **_DATA)
@click.option("--out", required=True, type=click.Path(file_okay=False, path_type=Path),
              help="Output folder: rate.md, rate.json, plots/, runs/ (cached runs), models/ (per-gap model folders), "
                   "train/ (cached models).")
@click.option("--budget", "budget_name", **_BUDGET)
@click.option("--gaps", default="1,2,3,4,5,6,8", show_default=True, metavar="N,N",
              help="Frame gaps to evaluate, frames between the images of a pair.")
@click.option("--platform", **_PLATFORM)
@click.option("--train-cache", **_CACHE)
@click.option("--no-plots", is_flag=True, help="Skip the PNG plot (ATE in m against gap in frames).")
@click.option("--workers", type=click.IntRange(min=1), default=1, show_default=True,
              help="Evaluation tasks (model x sequence) at a time: local processes (1: this process) or the CPUs "
                   "of a local Ray instance.")
@executor_options
def rate(data_dir: Path, out: Path, budget_name: str, gaps: str, platform: str, train_cache: Path | None,
         no_plots: bool, workers: int, executor_kind: str, ray_address: str | None) -> None:
    """DeepTIO Fig. 6: ATE (m) against the frame gap (frames) for single-rate and multi-rate models."""
    from hybrid_tio.eval.studies.ablation import budget
    from hybrid_tio.eval.studies.rate import RateStudyConfig, run_study

    try:
        gap_list = [int(g) for g in gaps.split(",") if g.strip()]
    except ValueError:
        raise click.BadParameter(f"expected comma-separated integers, got {gaps!r}", param_hint="--gaps") from None
    cfg = RateStudyConfig(budget=budget(budget_name), gaps=gap_list, platform=platform, plots=not no_plots)  # type: ignore[arg-type]
    with make_executor(executor_kind, workers, ray_address) as ex:
        res = run_study(data_dir, out, cfg, train_cache, log=_log, executor=ex)
    held = sum(1 for f in res["findings"] if f["holds"])
    click.echo(f"{len(gap_list)} gaps x 2 models on {len(res['test_sequences'])} sequences; "
               f"{held}/{len(res['findings'])} statements hold; "
               f"{res['wall_s'] / 60:.1f} min -> {out / 'rate.md'}")
