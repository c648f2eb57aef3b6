"""``hybrid-tio bench``: performance measurements."""
from __future__ import annotations

import json
from pathlib import Path

import click

from hybrid_tio.app.commands.model_info import _size
from hybrid_tio.app.executor import executor_options, make_executor


@click.group("bench")
def bench_group() -> None:
    """Benchmarks (rates in frame pairs per second, throughput in GFLOP/s)."""


@bench_group.command("inference")
@click.option("--preset", type=click.Choice(["compact", "paper"]), default="compact", show_default=True,
              help="Network preset.")
@click.option("--size", default=None, metavar="WxH", help="Input size in px (default: the preset's).")
@click.option("--pairs", type=click.IntRange(min=1), default=8, show_default=True,
              help="Frame pairs per call of the batched paths and length of the timed sequence (1: online paths only).")
@click.option("--min-seconds", type=click.FloatRange(min=0.0), default=2.0, show_default=True,
              help="Minimum timed run, s.")
@click.option("--rounds", type=click.IntRange(min=1), default=3, show_default=True,
              help="Minimum rounds (each feeds the sequence to every path).")
@click.option("--threads", type=click.IntRange(min=1), default=None,
              help="Torch threads (default: torch's own choice).")
@click.option("--clock", type=click.Choice(["wall", "cpu"]), default="wall", show_default=True,
              help="Wall-clock, or CPU time of the process (needs --threads 1; for a machine shared with other jobs).")
@click.option("--no-pack", is_flag=True,
              help="Time the fast path without its packed oneDNN kernels (bf16 + channels_last only).")
@click.option("--json", "as_json", is_flag=True, help="Print the result as JSON.")
def inference(preset: str, size: str | None, pairs: int, min_seconds: float, rounds: int, threads: int | None,
              clock: str, no_pack: bool, as_json: bool) -> None:
    """Eager fp32 vs the fast path (bf16, channels_last, packed oneDNN kernels), online (one pair per call) and
    batched, with the LSTM state carried; ms per pair (median, p95), pairs/s and the fraction of the GEMM peak."""
    from hybrid_tio.learned.bench import bench_inference

    res = bench_inference(preset, _size(size), pairs, min_seconds, rounds, threads, pack=not no_pack, clock=clock)
    if as_json:
        click.echo(json.dumps(res))
        return
    for k, v in res.items():
        for name, value in (v.items() if isinstance(v, dict) else [("", v)]):
            click.echo(f"{k + ('.' + name if name else ''):42s} {value}")


@bench_group.command("model")
@click.option("--model", type=click.Path(exists=True, file_okay=False, path_type=Path), default=None,
              help="Model folder (default: the shipped models/compact).")
@click.option("--data", type=click.Path(exists=True, file_okay=False, path_type=Path), required=True,
              help="Suite folder with manifest.yaml.")
@click.option("--split", type=click.Choice(["train", "val", "test"]), default="test", show_default=True,
              help="Split to evaluate.")
@click.option("--mode", type=click.Choice(["end2end", "vinet"]), default="end2end", show_default=True,
              help="Learned run mode.")
@click.option("--out", type=click.Path(file_okay=False, path_type=Path), required=True,
              help="Folder for the per-sequence run outputs.")
@click.option("--workers", type=click.IntRange(min=1), default=1, show_default=True,
              help="Sequences at a time: local processes (1: this process) or the CPUs of a local Ray instance.")
@executor_options
def model_cmd(model: Path | None, data: Path, split: str, mode: str, out: Path, workers: int, executor_kind: str,
              ray_address: str | None) -> None:
    """ATE/RPE (m, deg; RPE over 1 s) and covariance calibration (ANEES/d, 95 % coverage) per sequence, as JSON."""
    from hybrid_tio.eval.studies.model_eval import evaluate_model
    from hybrid_tio.learned.inference import DEFAULT_MODEL

    with make_executor(executor_kind, workers, ray_address) as ex:
        res = evaluate_model(model or DEFAULT_MODEL, data, split, out, mode, executor=ex)
    click.echo(json.dumps(res, indent=2))
