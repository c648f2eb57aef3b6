"""``hybrid-tio study sensors``: each sensor combination of the graph against the single-sensor baselines."""
from __future__ import annotations

from pathlib import Path

import click

from hybrid_tio.app.executor import executor_options, make_executor


@click.command("sensors")
@click.option("--data", "data_dir", required=True, type=click.Path(exists=True, file_okay=False, path_type=Path),
              help="Suite folder with manifest.yaml (its --split), or a folder of sequences (all of them).")
@click.option("--model", "model_dir", type=click.Path(exists=True, file_okay=False, path_type=Path), default=None,
              help="DeepTIO model folder for the graph's thermal factors (default: the shipped model).")
@click.option("--out", required=True, type=click.Path(file_okay=False, path_type=Path),
              help="Output folder: sensors.md, sensors.json, runs/ (the cache).")
@click.option("--split", default="test", show_default=True, help="Manifest split of a suite folder.")
@click.option("--oracle", default=None, metavar="SIGMA_ROT_RAD,SIGMA_TRANS_M",
              help="Feed the graph ground-truth oracle relative poses with these sigmas (rad, m), not the network's.")
@click.option("--max-dt", "max_dt_s", type=float, default=0.02, show_default=True,
              help="Association tolerance between trajectory stamps, s.")
@click.option("--workers", type=click.IntRange(min=1), default=1, show_default=True,
              help="Runs at a time: local processes (1: this process) or the CPUs of a local Ray instance.")
@executor_options
def sensors(data_dir: Path, model_dir: Path | None, out: Path, split: str, oracle: str | None,
            max_dt_s: float, workers: int, executor_kind: str, ray_address: str | None) -> None:
    """Graph ATE (m), fused pose ANEES/6 and run time (s) per sensor combination, beside zupt / wheel / vio."""
    from hybrid_tio.eval.studies.sensors import SensorStudyConfig, run_study

    cfg = SensorStudyConfig(split=split, oracle=oracle, max_dt_s=max_dt_s)
    with make_executor(executor_kind, workers, ray_address) as ex:
        res = run_study(data_dir, model_dir, out, cfg, executor=ex)
    runs = [r for rows in res["sequences"].values() for r in rows.values()]
    failed = sum(r["status"] == "failed" for r in runs)
    click.echo(f"{len(res['sequences'])} sequences, {len(runs)} runs ({failed} failed) -> {out / 'sensors.md'}")
