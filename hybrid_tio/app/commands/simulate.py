"""``hybrid-tio simulate``: one simulated sequence, or a whole suite with splits and a manifest."""
from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import click

from hybrid_tio.app.executor import executor_options, make_executor
from hybrid_tio.core.config_tree import load_yaml

SCENARIOS = ("corridor", "office", "library", "apartment", "storage", "firefighter", "lab")
"""``hybrid_tio.sim.scene.SCENARIOS``, repeated so that ``--help`` need not import the simulator
(a test keeps them equal)."""


def _size(ctx: click.Context, param: click.Parameter, value: str | None) -> tuple[int, int] | None:
    """Parse ``WxH`` (px)."""
    if value is None:
        return None
    try:
        w, h = (int(x) for x in value.lower().split("x"))
    except ValueError:
        raise click.BadParameter(f"expected WxH in pixels, e.g. 128x96, got {value!r}") from None
    if w < 8 or h < 8:
        raise click.BadParameter("width and height must be at least 8 px")
    return w, h


@click.command("simulate")
@click.option("--scenario", type=click.Choice(SCENARIOS), default=None, help="Building type. [default: corridor]")
@click.option("--platform", type=click.Choice(["handheld", "robot"]), default=None,
              help="Hand-held walker (foot IMU) or robot (wheel odometry). [default: handheld]")
@click.option("--condition", type=click.Choice(["benign", "smoke", "dark", "poor"]), default=None,
              help="Visibility condition. [default: benign]")
@click.option("--duration", type=click.FloatRange(min=0.1), default=None, help="Camera-stream length, s. [default: 60]")
@click.option("--seed", type=int, default=None, help="Seed of every random choice (integer). [default: 0]")
@click.option("--time-offset", type=float, default=None,
              help="IMU clock offset, s: recorded IMU stamp = true time + offset (paper's misaligned: 1-2). "
                   "[default: 0]")
@click.option("--size", default=None, callback=_size, metavar="WxH",
              help="Thermal (and RGB) image size WxH, px. [default: 128x96; paper rig: 464x348 / 640x512]")
@click.option("--thermal-rate", type=click.FloatRange(min=0.1), default=None,
              help="Thermal frame rate, Hz (RGB follows at the same stamps). [default: 15; paper rig: 60]")
@click.option("--paper-rig", "use_paper_rig", is_flag=True,
              help="Use the paper's camera sizes and rates (thermal 60 Hz, RGB 30 Hz).")
@click.option("--config", "config_path", type=click.Path(exists=True, dir_okay=False, path_type=Path), default=None,
              help="YAML SimConfig to start from (any parameter, with units as documented in "
                   "hybrid_tio/sim/config.py).")
@click.option("--suite", type=click.Choice(["paper", "paper-plus", "smoke-mini"]), default=None,
              help="Simulate a suite with train/validation/test splits into OUT.")
@click.option("--duration-scale", type=click.FloatRange(min=0.001), default=1.0, show_default=True,
              help="Suite only: multiply every sequence's duration (s) by this (e.g. 0.05 for a quick suite).")
@click.option("--workers", type=click.IntRange(min=1), default=None,
              help="Suite only: parallel processes (or Ray CPUs of a local instance). [default: all cores]")
@click.option("--out", type=click.Path(file_okay=False, path_type=Path), required=True,
              help="Output sequence folder (or suite folder with --suite).")
@executor_options
def simulate(scenario, platform, condition, duration, seed, time_offset, size, thermal_rate, use_paper_rig, config_path,
             suite, duration_scale, workers, out, executor_kind, ray_address) -> None:
    """Simulate thermal, RGB, body-IMU, foot-IMU / wheel streams with ground truth (the sequence format)."""
    from hybrid_tio.sim.config import CameraRigConfig, SimConfig, paper_rig

    base = load_yaml(config_path, SimConfig) if config_path else SimConfig()

    def rig_for(p: str) -> CameraRigConfig:
        rig = paper_rig(p) if use_paper_rig else base.cameras
        if size:
            rig = replace(rig, width=size[0], height=size[1], rgb_width=None, rgb_height=None)
        return replace(rig, thermal_rate_hz=thermal_rate) if thermal_rate else rig

    if suite:
        from hybrid_tio.sim.suite import run_suite

        given = [n for n, v in (("--scenario", scenario), ("--platform", platform), ("--condition", condition),
                                ("--duration", duration), ("--seed", seed), ("--time-offset", time_offset))
                 if v is not None]
        if given:
            raise click.UsageError(f"{', '.join(given)} cannot be combined with --suite (the suite fixes them)")

        with make_executor(executor_kind, workers, ray_address) as ex:
            path = run_suite(suite, out, rig={p: rig_for(p) for p in ("handheld", "robot")},
                             duration_scale=duration_scale, executor=ex)
        click.echo(f"wrote {path}")
        return
    overrides = {k: v for k, v in dict(scenario=scenario, platform=platform, condition=condition, duration_s=duration,
                                       seed=seed, time_offset_imu_s=time_offset).items() if v is not None}
    cfg = replace(base, **overrides)
    cfg = replace(cfg, cameras=rig_for(cfg.platform))
    from hybrid_tio.sim.simulate import simulate_sequence

    click.echo(f"wrote {simulate_sequence(cfg, out)}")
