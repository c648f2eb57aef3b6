"""``hybrid-tio eval``: ATE and RPE of an estimated trajectory against ground truth (TUM files)."""
from __future__ import annotations

import json
import math
from pathlib import Path

import click

from hybrid_tio.core.errors import DataError
from hybrid_tio.core.trajectory import read_tum
from hybrid_tio.eval import metrics
from hybrid_tio.eval.metrics import ALIGN_MODES, DELTA_UNITS, MetricsError


@click.command("eval")
@click.option("--gt", "gt_path", required=True, type=click.Path(path_type=Path),
              help="Ground truth, TUM format (t in s, m).")
@click.option("--est", "est_path", required=True, type=click.Path(path_type=Path),
              help="Estimate, TUM format (t in s, m).")
@click.option("--align", type=click.Choice(ALIGN_MODES), default="se3", show_default=True,
              help="Umeyama alignment of the estimate: rigid (se3), with scale (sim3), or none.")
@click.option("--max-dt", type=click.FloatRange(min=0.0), default=0.02, show_default=True,
              help="Max stamp difference for association, s.")
@click.option("--delta", type=click.FloatRange(min=0.0, min_open=True), default=1.0, show_default=True,
              help="RPE pose separation, in --delta-unit.")
@click.option("--delta-unit", type=click.Choice(DELTA_UNITS), default="s", show_default=True,
              help="Unit of --delta: frames (matched poses), m (GT path length) or s (GT time).")
@click.option("--all-pairs/--consecutive-pairs", default=True, show_default=True,
              help="RPE over every pair delta apart (TUM tools) or non-overlapping consecutive pairs (evo default).")
@click.option("--json", "as_json", is_flag=True,
              help="Print the metrics as one JSON object (m, deg; null where no RPE pair fits).")
def evaluate(gt_path: Path, est_path: Path, align: str, max_dt: float, delta: float, delta_unit: str,
                 all_pairs: bool, as_json: bool) -> None:
    """ATE (m, RMSE after alignment) and RPE (m and deg, RMSE over pose pairs) of EST against GT."""
    if delta_unit == "frames" and not float(delta).is_integer():
        raise click.BadParameter(f"a delta in frames must be an integer, got {delta:g}", param_hint="--delta")
    gt, est = read_tum(gt_path), read_tum(est_path)
    try:
        out = metrics.evaluate(gt, est, align=align, max_dt=max_dt, delta=delta, delta_unit=delta_unit,
                               all_pairs=all_pairs)
    except MetricsError as exc:
        raise DataError(est_path, f"{exc} (ground truth {gt_path})") from None
    if as_json:
        click.echo(json.dumps({k: None if isinstance(v, float) and math.isnan(v) else v for k, v in out.items()}))
        return
    click.echo(f"matched poses   {out['n_matched']}  "
               f"(GT path {out['path_length_m']:.3f} m, align {align}, scale {out['scale']:.6f})")
    click.echo(f"ATE rmse        {out['ate_rmse_m']:.6f} m")
    click.echo(f"RPE trans rmse  {out['rpe_trans_m']:.6f} m   (delta {delta:g} {delta_unit})")
    click.echo(f"RPE rot rmse    {out['rpe_rot_deg']:.6f} deg")

