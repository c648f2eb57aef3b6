"""The one runner behind every ``hybrid-tio run --mode ...``: it opens the sequence, calls the mode's
estimator, and writes ``trajectory.tum``, ``run.json`` and, where the mode gives them,
``measurements.csv`` and ``covariance.csv``, all atomically. Estimators never write files.
"""
from __future__ import annotations

import importlib
import json
import time
import traceback
from pathlib import Path
from typing import Any, Callable

import numpy as np

from hybrid_tio.core import atomic
from hybrid_tio.core.estimator import EstimatorOutput, RunOptions  # noqa: F401 (RunOptions re-exported for callers)
from hybrid_tio.core.covariance_file import write_covariance_csv
from hybrid_tio.core.relpose import write_measurements
from hybrid_tio.core.sequence import Sequence
from hybrid_tio.core.trajectory import write_tum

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

    A failing estimator never loses the record: ``run.json`` is written with status ``failed`` and
    the error, and the exception is re-raised for the caller (the CLI turns it into a message).
    """
    options = options or RunOptions()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    seq = Sequence.open(sequence)
    estimate = resolve_mode(mode)
    t_start = time.perf_counter()
    record: dict[str, Any] = {"mode": mode, "sequence": str(sequence), "model": None, "frames": len(seq.thermal)}
    try:
        result = estimate(seq, options)
    except Exception as exc:
        record.update(status="failed", wall_s=time.perf_counter() - t_start, events=[{"type": "error", "message": str(exc), "traceback": traceback.format_exc(limit=5)}])
        atomic.write_text(out / "run.json", json.dumps(record, indent=2))
        raise
    wall = time.perf_counter() - t_start
    write_tum(out / "trajectory.tum", result.trajectory)
    if result.measurements is not None:
        write_measurements(out / "measurements.csv", result.measurements)
    if result.keyframe_covariances is not None:
        write_covariance_csv(out / "covariance.csv", *result.keyframe_covariances)
    record.update(result.info)
    record.update(status=result.status, wall_s=wall, fps=record["frames"] / wall if wall > 0 else None, events=[e.to_dict() for e in result.events])
    if result.trajectory.lost:
        record["lost_intervals_s"] = [list(iv) for iv in result.trajectory.lost]
    atomic.write_text(out / "run.json", json.dumps(record, indent=2, default=_json_default))
    return record


def _json_default(o: Any) -> Any:
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON-serialisable: {type(o).__name__}")
