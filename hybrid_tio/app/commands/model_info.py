"""``hybrid-tio model-info``: parameter count and cost of a network preset."""
from __future__ import annotations

import json

import click


def _size(value: str | None) -> tuple[int, int] | None:
    if value is None:
        return None
    try:
        w, h = (int(v) for v in value.lower().split("x"))
    except ValueError:
        raise click.BadParameter(f"{value!r} is not WxH", param_hint="--size") from None
    return w, h


@click.command("model-info")
@click.option("--preset", type=click.Choice(["compact", "paper"]), default="paper", show_default=True,
              help="Network preset.")
@click.option("--variant", default="all_sf", show_default=True, help="Ablation variant name.")
@click.option("--size", default=None, metavar="WxH",
              help="Input size in px (default: the preset's, paper 464x348, compact 128x96).")
@click.option("--teacher", is_flag=True, help="Describe the VINet teacher instead of DeepTIO.")
@click.option("--list-variants", is_flag=True, help="List the ablation variants and exit.")
@click.option("--json", "as_json", is_flag=True,
              help="Print JSON: params (count), gflop_per_frame (GFLOP per network pair), input_size [W, H] px.")
def model_info(preset: str, variant: str, size: str | None, teacher: bool, list_variants: bool, as_json: bool) -> None:
    """Parameters and GFLOP per frame pair of a preset/variant."""
    from hybrid_tio.learned.info import model_info as info
    from hybrid_tio.learned.presets import VARIANTS
    from hybrid_tio.learned.presets import preset as make

    if list_variants:
        for name, v in VARIANTS.items():
            click.echo(f"{name:16s} {v.doc}")
        return
    d = info(make(preset, variant, _size(size)), teacher=teacher)
    if as_json:
        click.echo(json.dumps(d))
    else:
        click.echo(f"{preset}/{'teacher' if teacher else variant}: {d['params'] / 1e6:.2f} M parameters, "
                   f"{d['gflop_per_frame']:.3f} GFLOP per pair at {d['input_size'][0]}x{d['input_size'][1]} px")
