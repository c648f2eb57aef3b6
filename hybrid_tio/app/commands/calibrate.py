"""``hybrid-tio calibrate``: fit a model folder's per-platform covariance recalibration on validation data."""
from __future__ import annotations

from pathlib import Path

import click


@click.command("calibrate")
@click.option("--model", type=click.Path(exists=True, file_okay=False, path_type=Path), default=None,
              help="Model folder (default: the shipped models/compact).")
@click.option("--data", type=click.Path(exists=True, file_okay=False, path_type=Path), required=True,
              help="Suite folder with manifest.yaml; only its validation split is read.")
@click.option("--out", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="Folder to write the calibrated model to (default: rewrite --model's config.yaml in place).")
@click.option("--criterion", default="goals", show_default=True,
              help="What the pair scale does on the validation pairs: anees (makes ANEES/6 = 1), coverage95 (makes "
                   "95 % coverage = 0.95) or goals (puts both in the middle of their goal intervals, [0.8, 1.25] and "
                   "[0.90, 0.98]), for every platform or per platform, e.g. handheld=anees,robot=coverage95 (a "
                   "platform left out: goals).")
@click.option("--axes", type=click.Choice(["per-axis", "isotropic"]), default="per-axis", show_default=True,
              help="per-axis: first one standard-deviation multiplier per axis of the relative pose (maximum "
                   "likelihood), then the scale; isotropic: the scale alone.")
def calibrate_cmd(model: Path | None, data: Path, out: Path | None, criterion: str, axes: str) -> None:
    """Fit the per-axis multipliers (``--axes``) and the pair scale s* per platform (handheld, robot) on the
    validation split (``--criterion``), and the graph's inflation of the learned factor, and store them in the
    bundle.

    Runs DeepTIO on every validation sequence; inference then applies the calibration of each sequence's platform
    (``sequence.yaml``), falling back to the global ``cov_scale`` for a platform without one. Then runs the
    graph on the same sequences for each candidate inflation and keeps the one with the lowest geometric-mean
    ATE (``graph_scale``; graph mode multiplies the recalibrated covariance by it)."""
    from hybrid_tio.learned.calibrate import calibrate, parse_criteria
    from hybrid_tio.learned.inference import DEFAULT_MODEL

    try:
        criteria = parse_criteria(criterion)
    except ValueError as exc:
        raise click.BadParameter(str(exc), param_hint="--criterion") from None
    model = model or DEFAULT_MODEL
    cfg = calibrate(model, data, out, criterion=criteria, per_axis=axes == "per-axis")
    for name, c in sorted(cfg.calibration.items()):
        shape = "" if c.axis_sigma is None else f", axis sigma {' '.join(f'{v:.3g}' for v in c.axis_sigma)}"
        click.echo(f"{name}: scale {c.scale:.4f} ({c.criterion}{shape}) from {c.pairs} pairs of "
                   f"{', '.join(c.sequences)}; graph_scale {c.graph_scale:g}")
    click.echo(f"calibrate: wrote {(out or model) / 'config.yaml'}")
