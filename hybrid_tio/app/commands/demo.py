"""``hybrid-tio demo``: simulate, run every estimator, evaluate, report — on built-in defaults."""
from __future__ import annotations

from pathlib import Path

import click


@click.command("demo")
@click.option("--out", type=click.Path(file_okay=False, path_type=Path), default=Path("demo_out"), show_default=True,
              help="Output folder (sequences/, runs/, report.md, plots/).")
@click.option("--duration", type=float, default=None, help="Length of each simulated sequence, s (default 40).")
def demo(out: Path, duration: float | None) -> None:
    """Simulate a benign and a smoke hand-held sequence, run end2end/graph/zupt/vio, write OUT/report.md."""
    from hybrid_tio.app.demo import DemoConfig, run_demo

    cfg = DemoConfig() if duration is None else DemoConfig(duration_s=duration)
    report = run_demo(out, cfg, log=click.echo)
    click.echo("")
    click.echo((out / "report.md").read_text().split("## Caveats")[0].strip())
    click.echo(f"\ndemo finished in {report['demo']['wall_s']:.0f} s; report: {out / 'report.md'}")
