"""``hybrid-tio run``: run one estimator mode on a sequence and write its outputs."""
from __future__ import annotations

from pathlib import Path

import click

from hybrid_tio.app.runner import MODES, RunOptions, run


def _parse_params(values: tuple[str, ...]) -> dict[str, str]:
    out = {}
    for v in values:
        if "=" not in v:
            raise click.BadParameter(f"{v!r} is not KEY=VALUE", param_hint="--set")
        k, val = v.split("=", 1)
        out[k.strip()] = val.strip()
    return out


@click.command("run")
@click.option("--mode", type=click.Choice(sorted(MODES)), required=True, help="Estimator: end2end (DeepTIO), graph (hybrid GTSAM), zupt, vio, vinet, imu, wheel.")
@click.option("--sequence", "sequence", type=click.Path(exists=True, file_okay=False, path_type=Path), required=True, help="Sequence folder (docs/format.md).")
@click.option("--out", type=click.Path(file_okay=False, path_type=Path), required=True, help="Output folder: trajectory.tum, run.json, measurements.csv, covariance.csv.")
@click.option("--model", type=click.Path(exists=True, file_okay=False, path_type=Path), default=None, help="Model folder for end2end/graph/vinet (default: the shipped models/compact).")
@click.option("--measurements", type=click.Path(exists=True, dir_okay=False, path_type=Path), default=None, help="graph: measurements.csv to fuse instead of running the network.")
@click.option("--oracle", type=str, default=None, metavar="SIGMA_ROT_RAD,SIGMA_TRANS_M", help="graph: oracle relative poses from ground truth + noise with these standard deviations (rad, m).")
@click.option("--camera", type=click.Choice(["rgb", "thermal"]), default="rgb", show_default=True, help="vio: camera to track features in.")
@click.option("--imu-rate-output", is_flag=True, help="graph: also output IMU-rate poses propagated between keyframes.")
@click.option("--seed", type=int, default=0, show_default=True, help="Seed for oracle noise.")
@click.option("--set", "overrides", multiple=True, metavar="KEY=VALUE", help="Override a field of the mode's config tree (dotted key), e.g. --set smoother.lag_s=3.")
def run_cmd(mode: str, sequence: Path, out: Path, model: Path | None, measurements: Path | None, oracle: str | None,
            camera: str, imu_rate_output: bool, seed: int, overrides: tuple[str, ...]) -> None:
    """Run MODE on a sequence; times in run.json are seconds, poses in metres/radians."""
    opts = RunOptions(model=model, measurements=measurements, oracle=oracle, camera=camera,
                      imu_rate_output=imu_rate_output, seed=seed, params=_parse_params(overrides))
    record = run(mode, sequence, out, opts)
    fps = record.get("fps")
    click.echo(f"{mode}: status {record['status']}, {record['frames']} frames in {record['wall_s']:.2f} s"
               + (f" ({fps:.1f} frames/s)" if fps else "") + f" -> {out}")
