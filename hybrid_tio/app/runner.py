"""The one runner behind every ``hybrid-tio run --mode ...``: it opens the sequence, calls the mode's
estimator, and writes ``trajectory.tum``, ``config.yaml`` and, where the mode gives them,
``measurements.csv`` and ``covariance.csv``, then ``run.json`` last, each atomically. Estimators
never write files.

The folder always describes one run: the sequence is opened and the folder checked for writing
before any work, an earlier run's files are removed before the estimate starts, and a failed or
interrupted run leaves its ``run.json`` (status ``failed``) and nothing else of its own. A folder
without ``run.json`` holds no finished run. Every run's events include the sequence's input
repairs (``Sequence.input_events``), the same for every mode, merged in time order.
"""
from __future__ import annotations

import contextlib
import importlib
import json
import time
import traceback
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from hybrid_tio.core import atomic
from hybrid_tio.core.config_tree import save_yaml, to_dict
from hybrid_tio.core.covariance_file import write_covariance_csv
from hybrid_tio.core.errors import ConfigError
from hybrid_tio.core.estimator import EstimatorOutput, RunOptions
from hybrid_tio.core.events import EventType, RunEvent, event
from hybrid_tio.core.relpose import write_measurements
from hybrid_tio.core.sequence import Sequence
from hybrid_tio.core.trajectory import write_tum

RUN_FILES = ("run.json", "trajectory.tum", "measurements.csv", "covariance.csv", "config.yaml")
"""Every file a run writes into its folder (``run.json`` first: it is removed first and written last)."""

MODES: dict[str, str] = {
    "end2end": "hybrid_tio.learned.inference:estimate_end2end",
    "graph": "hybrid_tio.factors.graph_mode:estimate_graph",
    "zupt": "hybrid_tio.factors.zupt_ins:estimate_zupt",
    "vio": "hybrid_tio.factors.vio:estimate_vio",
    "vinet": "hybrid_tio.learned.inference:estimate_vinet",
    "imu": "hybrid_tio.factors.strapdown:estimate_imu",
    "wheel": "hybrid_tio.factors.wheel_imu:estimate_wheel",
}
"""Mode name -> ``module:function`` with signature ``(Sequence, RunOptions) -> EstimatorOutput``.
Imported lazily so that ``--help`` stays fast and a mode's heavy imports are paid only when used."""


def resolve_mode(mode: str) -> Callable[[Sequence, RunOptions], EstimatorOutput]:
    """Import and return the estimator function for ``mode``."""
    if mode not in MODES:
        raise ValueError(f"unknown mode {mode!r}; choose from {sorted(MODES)}")
    module, func = MODES[mode].split(":")
    return getattr(importlib.import_module(module), func)


def run(mode: str, sequence: str | Path, out: str | Path, options: RunOptions | None = None) -> dict:
    """Run ``mode`` on ``sequence`` and write the outputs into ``out``. Returns the ``run.json`` dict.

    A sequence that cannot be opened raises before ``out`` is created (an earlier run's files there
    are replaced by this run's failed record); an ``out`` that cannot be written raises
    ``ConfigError`` before the estimate. A failing (or interrupted) estimator never loses the record:
    ``run.json`` is written with status ``failed`` and the error, and the exception is re-raised for
    the caller (the CLI turns it into a message).
    """
    options = options or RunOptions()
    out = Path(out)
    estimate = resolve_mode(mode)
    record: dict[str, Any] = {"mode": mode, "sequence": str(sequence), "model": None, "frames": None}
    t_start = time.perf_counter()
    try:
        seq = Sequence.open(sequence)
    except BaseException as exc:
        if (out / "run.json").is_file():  # an earlier run's record must not pass for this one's
            with contextlib.suppress(ConfigError, OSError):  # the input's error is the one to report
                prepare_output(out)
                _record_failure(out, record, [], exc, t_start)
        raise
    prepare_output(out)
    inputs = seq.input_events()
    record["frames"] = len(seq.thermal)
    try:
        result = estimate(seq, options)
        wall = time.perf_counter() - t_start
        write_tum(out / "trajectory.tum", result.trajectory)
        if result.measurements is not None:
            write_measurements(out / "measurements.csv", result.measurements)
        if result.keyframe_covariances is not None:
            write_covariance_csv(out / "covariance.csv", *result.keyframe_covariances)
        if result.config is not None:
            save_yaml(out / "config.yaml", result.config)
        record.update(result.info)
        record.update(status=result.status, wall_s=wall, fps=record["frames"] / wall if wall > 0 else None,
                      events=_events(inputs + list(result.events)))
        if result.config is not None:
            record["config"] = to_dict(result.config)
        if result.trajectory.lost:
            record["lost_intervals_s"] = [list(iv) for iv in result.trajectory.lost]
        text = json.dumps(record, indent=2, default=_json_default)
    except BaseException as exc:  # KeyboardInterrupt too: the folder must not keep this run's partial files
        _clear(out)
        _record_failure(out, record, inputs, exc, t_start)
        raise
    atomic.write_text(out / "run.json", text)
    return record


def _record_failure(out: Path, record: dict[str, Any], inputs: list[RunEvent], exc: BaseException,
                    t_start: float) -> None:
    """Write ``record`` as a failed run (status ``failed``, the ``error`` event last) to ``out/run.json``."""
    message = str(exc) if isinstance(exc, Exception) else f"interrupted ({type(exc).__name__})"
    failure = event(EventType.ERROR, None, message=message, traceback=traceback.format_exc(limit=5))
    record.update(status="failed", wall_s=time.perf_counter() - t_start, events=[*_events(inputs), failure.to_dict()])
    atomic.write_text(out / "run.json", json.dumps(record, indent=2, default=_json_default))


def prepare_output(out: Path) -> None:
    """Create ``out``, prove it can be written, and remove an earlier run's files (``RUN_FILES``).

    Raises ``ConfigError`` naming ``out`` when it cannot be written; folders this call created are
    removed again, so a refused run leaves nothing behind."""
    with atomic.created_folders(out):
        try:
            _clear(out)
        except OSError as exc:
            raise ConfigError(f"{out}: cannot replace the earlier run's files ({exc.strerror or exc})") from None


def _clear(out: Path) -> None:
    for name in RUN_FILES:
        (out / name).unlink(missing_ok=True)


def _events(events: list[RunEvent]) -> list[dict]:
    """Events in time order (stable; events of the whole run, ``t_s`` None, first), as ``run.json`` dicts."""
    ordered = sorted(events, key=lambda e: (e.t_s is not None, e.t_s or 0.0))
    return [e.to_dict() for e in ordered]


def _json_default(o: Any) -> Any:
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON-serialisable: {type(o).__name__}")
