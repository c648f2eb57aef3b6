"""``hybrid-tio run``: run one estimator mode on a sequence and write its outputs.

Exit codes: 0 for status ``ok`` or ``lost``; 1 for a run that finished with status ``failed`` (e.g. graph
mode fused not one measurement); 2 for an error (bad data, bad config, no estimate possible).
``--show-config MODE`` prints the mode's resolved config tree (defaults plus ``--set``) with its field docs.
"""
from __future__ import annotations

import importlib
from pathlib import Path
from typing import Any

import click

from hybrid_tio.app.runner import MODES, RunOptions, run
from hybrid_tio.core.config_tree import describe, parse_key_values, with_overrides

CONFIG_TREES: dict[str, str] = {
    "graph": "hybrid_tio.factors.graph_config:GraphConfig",
    "zupt": "hybrid_tio.factors.baseline_config:ZuptConfig",
    "vio": "hybrid_tio.factors.baseline_config:VioConfig",
    "imu": "hybrid_tio.factors.baseline_config:StrapdownConfig",
    "wheel": "hybrid_tio.factors.baseline_config:WheelImuConfig",
    "end2end": "hybrid_tio.learned.inference_config:InferenceConfig",
    "vinet": "hybrid_tio.learned.inference_config:InferenceConfig",
}
"""Mode -> its config tree (the class the estimator resolves ``--set`` against). The learned modes' tree
holds the inference-time choices; the network and its training settings come from the model folder."""


def _parse_params(values: tuple[str, ...]) -> dict[str, str]:
    try:
        return parse_key_values(values)
    except ValueError as exc:
        raise click.BadParameter(str(exc), param_hint="--set") from None


def resolved_config(mode: str, params: dict[str, Any]) -> Any:
    """The config tree ``mode`` runs with under ``params`` (checked; ``ConfigError`` names a bad field)."""
    if mode not in CONFIG_TREES:
        raise click.UsageError(f"mode {mode!r} has no config tree; modes with one: {', '.join(sorted(CONFIG_TREES))}")
    module, name = CONFIG_TREES[mode].split(":")
    return with_overrides(getattr(importlib.import_module(module), name)(), params, f"{mode} params")


@click.command("run")
@click.option("--mode", type=click.Choice(sorted(MODES)), default=None,
              help="Estimator: end2end (DeepTIO), graph (hybrid GTSAM), zupt, vio, vinet, imu, wheel.")
@click.option("--sequence", "sequence", type=click.Path(exists=True, file_okay=False, path_type=Path), default=None,
              help="Sequence folder (docs/format.md).")
@click.option("--out", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="Output folder: trajectory.tum, run.json, config.yaml, measurements.csv, covariance.csv.")
@click.option("--model", type=click.Path(exists=True, file_okay=False, path_type=Path), default=None,
              help="Model folder for end2end/graph/vinet (default: the shipped models/compact).")
@click.option("--measurements", type=click.Path(exists=True, dir_okay=False, path_type=Path), default=None,
              help="graph: measurements.csv to fuse instead of running the network.")
@click.option("--oracle", type=str, default=None, metavar="SIGMA_ROT_RAD,SIGMA_TRANS_M",
              help="graph: oracle relative poses from ground truth + noise with these standard deviations (rad, m).")
@click.option("--camera", type=click.Choice(["rgb", "thermal"]), default="rgb", show_default=True,
              help="vio: camera to track features in.")
@click.option("--sensors", type=str, default=None, metavar="NAME,...",
              help="graph: sensors to fuse, from imu,thermal,wheel,foot,rgb (default: the ones the sequence has of "
                   "imu,thermal,foot,rgb on a hand-held platform, imu,thermal,wheel on a robot); the same as "
                   "--set sensors=NAME,...")
@click.option("--imu-rate-output", is_flag=True, help="graph: also output IMU-rate poses propagated between keyframes.")
@click.option("--seed", type=int, default=0, show_default=True, help="Seed for oracle noise.")
@click.option("--set", "overrides", multiple=True, metavar="KEY=VALUE",
              help="Override a field of the mode's config tree (dotted key), e.g. --set smoother.lag_s=3.")
@click.option("--show-config", "show_config", type=click.Choice(sorted(CONFIG_TREES)), default=None, metavar="MODE",
              help="Print MODE's resolved config tree (defaults plus --set) with its field docs, and exit.")
def run_cmd(mode: str | None, sequence: Path | None, out: Path | None, model: Path | None, measurements: Path | None,
            oracle: str | None, camera: str, sensors: str | None, imu_rate_output: bool, seed: int,
            overrides: tuple[str, ...], show_config: str | None) -> None:
    """Run MODE on a sequence; times in run.json are seconds, poses in metres/radians."""
    params = _parse_params(overrides)
    if sensors is not None:
        if mode != "graph" and show_config != "graph":
            raise click.UsageError("--sensors is a graph option (--mode graph)")
        params["sensors"] = sensors
    if show_config is not None:
        click.echo(describe(resolved_config(show_config, params)))
        return
    missing = [f"--{name}" for name, value in (("mode", mode), ("sequence", sequence), ("out", out)) if value is None]
    if missing:
        raise click.UsageError(f"missing {', '.join(missing)} (needed unless --show-config)")
    opts = RunOptions(model=model, measurements=measurements, oracle=oracle, camera=camera,
                      imu_rate_output=imu_rate_output, seed=seed, params=params)
    record = run(mode, sequence, out, opts)
    fps = record.get("fps")
    click.echo(f"{mode}: status {record['status']}, {record['frames']} frames in {record['wall_s']:.2f} s"
               + (f" ({fps:.1f} frames/s)" if fps else "") + f" -> {out}")
    if record["status"] == "failed":
        raise click.exceptions.Exit(1)
