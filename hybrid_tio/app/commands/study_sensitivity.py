"""``hybrid-tio study sensitivity``: ATE/RPE of end2end, graph and vinet with their inputs perturbed."""
from __future__ import annotations

from pathlib import Path

import click

from hybrid_tio.app.executor import executor_options, make_executor
from hybrid_tio.core.errors import DataError


def _sequences(paths: tuple[Path, ...], split: str) -> list[Path]:
    """Sequence folders as given, and the ``split`` list of every suite folder (one with manifest.yaml)."""
    from hybrid_tio.core.manifest import read_manifest

    out: list[Path] = []
    for p in paths:
        if (p / "sequence.yaml").is_file():
            out.append(p)
        elif (p / "manifest.yaml").is_file():
            out += [Path(s) for s in read_manifest(p)[split]]
        else:
            raise DataError(p, "neither a sequence folder (sequence.yaml) nor a suite folder (manifest.yaml)")
    return out


@click.command("sensitivity")
@click.option("--data", "paths", required=True, multiple=True,
              type=click.Path(exists=True, file_okay=False, path_type=Path),
              help="A sequence folder, or a suite folder with manifest.yaml (its --split); repeat for several.")
@click.option("--split", type=click.Choice(["train", "val", "test"]), default="val", show_default=True,
              help="Split of each suite folder in --data.")
@click.option("--model", "model_dir", type=click.Path(exists=True, file_okay=False, path_type=Path), default=None,
              help="Model folder (default: the shipped models/compact); vinet needs its teacher.safetensors.")
@click.option("--mode", "modes", multiple=True, type=click.Choice(["end2end", "graph", "vinet"]),
              default=("end2end", "graph", "vinet"),
              show_default=True, help="Run modes to study; repeat for several.")
@click.option("--seed", type=int, default=0, show_default=True, help="Seed of the perturbations.")
@click.option("--out", required=True, type=click.Path(file_okay=False, path_type=Path),
              help="Output folder: sensitivity.md, sensitivity.json, sensitivity.png, runs/ (the cache).")
@click.option("--no-plots", is_flag=True, help="Skip sensitivity.png.")
@click.option("--workers", type=click.IntRange(min=1), default=1, show_default=True,
              help="Runs at a time: local processes (1: this process) or the CPUs of a local Ray instance.")
@executor_options
def sensitivity(paths: tuple[Path, ...], split: str, model_dir: Path | None, modes: tuple[str, ...], seed: int,
                out: Path, no_plots: bool, workers: int, executor_kind: str, ray_address: str | None) -> None:
    """Shuffled, static or missing inputs against the real ones: ATE (m) and RPE (m, deg over 1 s) ratios."""
    from hybrid_tio.eval.studies.sensitivity import SensitivityConfig, run_study

    seqs = _sequences(paths, split)
    if not seqs:
        raise click.UsageError("no sequence selected")
    with make_executor(executor_kind, workers, ray_address) as ex:
        cfg = SensitivityConfig(modes=list(modes), seed=seed, plots=not no_plots)
        res = run_study(seqs, model_dir, out, cfg, executor=ex)
    dep = ", ".join(f"{m} {v:.2f}" for m, v in res["image_dependence"].items())
    click.echo(f"{len(seqs)} sequences, {len(res['runs'])} runs ({res['runs_reused']} reused); "
               "image dependence (shuffled / real ATE): "
               f"{dep} -> {out / 'sensitivity.md'}")
