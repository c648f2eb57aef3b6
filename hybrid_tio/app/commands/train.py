"""``hybrid-tio train``: run DeepTIO training stages into a run folder."""
from __future__ import annotations

import json
from pathlib import Path

import click
import yaml

from hybrid_tio.core.config_tree import from_dict, parse_key_values, to_dict
from hybrid_tio.core.errors import ConfigError


def _override(tree: dict, key: str, value: str) -> None:
    node = tree
    parts = key.split(".")
    for p in parts[:-1]:
        if not isinstance(node.get(p), dict):
            raise ConfigError(f"--set {key}: {p!r} is not a config section")
        node = node[p]
    if parts[-1] not in node:
        raise ConfigError(f"--set {key}: unknown field {parts[-1]!r}")
    node[parts[-1]] = yaml.safe_load(value)


@click.command("train")
@click.option("--stage", type=click.Choice(["flow", "teacher", "hallucination", "odometry", "finetune", "all"]),
              required=True,
              help="Stage to run; all = every stage the variant needs, then covariance recalibration and "
                   "RUN_DIR/model.")
@click.option("--data", type=click.Path(exists=True, file_okay=False, path_type=Path), required=True,
              help="Suite folder with manifest.yaml (train/val/test sequence lists).")
@click.option("--preset", type=click.Choice(["compact", "paper"]), default="compact", show_default=True,
              help="Network and schedule preset (compact: 128x96 px input; paper: 464x348 px).")
@click.option("--variant", default="all_sf", show_default=True,
              help="Ablation variant (see model-info --list-variants).")
@click.option("--epochs", type=int, default=None, help="Epochs of every selected stage (default: the preset's).")
@click.option("--multi-rate", is_flag=True,
              help="Train on frame gaps of 0.5x, 1x and 2x the nominal stride (dt is an input).")
@click.option("--halluc-loss", type=click.Choice(["huber", "l2"]), default=None,
              help="Hallucination loss (default huber, delta = 1).")
@click.option("--seed", type=int, default=None, help="Seed of initialisation, cut order and dropout (default 0).")
@click.option("--set", "overrides", multiple=True, metavar="KEY=VALUE",
              help="Override a TrainConfig field (dotted key, YAML value), e.g. --set odometry.lr=5e-4.")
@click.option("--resume", is_flag=True, help="Continue the run in --out after its last completed epoch.")
@click.option("--out", type=click.Path(file_okay=False, path_type=Path), required=True, help="Run folder.")
def train(stage: str, data: Path, preset: str, variant: str, epochs: int | None, multi_rate: bool,
          halluc_loss: str | None, seed: int | None, overrides: tuple[str, ...], resume: bool, out: Path) -> None:
    """Train DeepTIO (times in s, translations in m, rotations in rad)."""
    from hybrid_tio.learned.train import TrainConfig, train_preset, with_epochs
    from hybrid_tio.learned.train import train as run_train

    cfg = train_preset(preset, variant)
    if epochs is not None:
        cfg = with_epochs(cfg, epochs)
    tree = to_dict(cfg)
    if multi_rate:
        tree["data"]["gap_factors"] = [0.5, 1.0, 2.0]
    if halluc_loss:
        tree["hallucination_loss"] = halluc_loss
    if seed is not None:
        tree["seed"] = seed
    try:
        pairs = parse_key_values(overrides)
    except ValueError as exc:
        raise click.BadParameter(str(exc), param_hint="--set") from None
    for k, v in pairs.items():
        _override(tree, k, v)
    result = run_train(stage, from_dict(TrainConfig, tree, "train config"), data, out, resume=resume)
    if result is not None:
        click.echo(json.dumps(result, indent=2))
    click.echo(f"train {stage}: done -> {out}")
