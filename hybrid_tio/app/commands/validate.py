"""``hybrid-tio validate SEQ``: check a sequence folder and print a summary (exit code 2 on any error)."""
from __future__ import annotations

import json
import sys
from pathlib import Path

import click

from hybrid_tio.core.validate import FROZEN_MAD_COUNTS, FROZEN_STRIDE, validate_sequence


@click.command("validate")
@click.argument("sequence", type=click.Path(path_type=Path))
@click.option("--json", "as_json", is_flag=True, help="Print the report as one JSON object (times in s, rates in Hz).")
@click.option("--frames/--no-frames", default=True, show_default=True,
              help="Decode every image (bad files, bit depth, size, frozen thermal runs); "
                   "--no-frames checks the CSVs only.")
@click.option("--frozen-mad", type=float, default=FROZEN_MAD_COUNTS, show_default=True,
              help="Mean absolute difference below which consecutive thermal frames count as frozen, raw counts.")
@click.option("--frozen-stride", type=click.IntRange(min=1), default=FROZEN_STRIDE, show_default=True,
              help="Subsampling step of the frozen-frame test, px.")
def validate(sequence: Path, as_json: bool, frames: bool, frozen_mad: float, frozen_stride: int) -> None:
    """Check SEQUENCE: streams, rates, durations, gaps, frozen (NUC-like) thermal runs, bad files.

    Findings go to stderr as 'file:line (t=... ns): message'; the exit code is 2 if any is an error.
    """
    report = validate_sequence(sequence, frames=frames, mad_counts=frozen_mad, stride=frozen_stride)
    click.echo(json.dumps(report.to_dict(), indent=2) if as_json else report.format_text())
    for f in report.findings:
        click.echo(str(f), err=True)
    if not report.ok:
        sys.exit(2)  # click's Exit is swallowed by cli.main(standalone_mode=False)
