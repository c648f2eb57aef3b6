"""``hybrid-tio export``: export a trained model to other runtimes."""
from __future__ import annotations

from pathlib import Path

import click


@click.group("export")
def export_group() -> None:
    """Export a model folder."""


@export_group.command("onnx")
@click.option("--model", type=click.Path(exists=True, file_okay=False, path_type=Path), default=None,
              help="Model folder (default: the shipped models/compact).")
@click.option("--pairs", type=int, default=8, show_default=True, help="Frame pairs per call fixed in the graph.")
@click.option("--out", type=click.Path(dir_okay=False, path_type=Path), required=True, help="ONNX file to write.")
def onnx_cmd(model: Path | None, pairs: int, out: Path) -> None:
    """DeepTIO as ONNX (inputs: normalised thermal pairs, IMU windows, LSTM state; t in m, r in rad)."""
    from hybrid_tio.learned.bundle import load_bundle
    from hybrid_tio.learned.export import export_onnx
    from hybrid_tio.learned.inference import DEFAULT_MODEL

    _, net, _ = load_bundle(model or DEFAULT_MODEL)
    export_onnx(net, out, pairs)
    click.echo(f"export onnx: {out}")
