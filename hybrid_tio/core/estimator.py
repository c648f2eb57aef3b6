"""The estimator interface every run mode implements: ``(Sequence, RunOptions) -> EstimatorOutput``.

It lives on the ground floor so that estimators (``hybrid_tio.learned``, ``hybrid_tio.factors``)
never import the app; ``hybrid_tio.app.runner`` turns an ``EstimatorOutput`` into files.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from hybrid_tio.core.events import RunEvent
from hybrid_tio.core.relpose import RelativePose
from hybrid_tio.core.trajectory import Trajectory

Status = Literal["ok", "lost", "failed"]
"""``ok``: a result; ``lost``: tracking was lost and not recovered; ``failed``: no usable result (an
exception, or not one measurement fused: the output is then IMU dead reckoning)."""


@dataclass
class RunOptions:
    """Options shared by all run modes (each mode reads the ones it needs)."""

    model: Path | None = None
    """Model folder for learned modes; None = the shipped ``models/compact``."""
    measurements: Path | None = None
    """``measurements.csv`` to feed the graph instead of running the network."""
    oracle: str | None = None
    """Oracle measurement noise for the graph, ``"sigma_rot_rad,sigma_trans_m"``."""
    camera: Literal["rgb", "thermal"] = "rgb"
    """Camera used by ``vio``."""
    imu_rate_output: bool = False
    """Graph: also propagate the IMU between keyframes and output IMU-rate poses."""
    seed: int = 0
    """Seed for any randomness (oracle noise)."""
    params: dict[str, Any] = field(default_factory=dict)
    """Mode-specific overrides of the mode's config tree (dotted keys)."""


@dataclass
class EstimatorOutput:
    """What an estimator returns; the runner turns it into files."""

    trajectory: Trajectory
    status: Status = "ok"
    events: list[RunEvent] = field(default_factory=list)
    """What happened during the run (recoveries, NUC drops, ZUPT intervals, ...), in time order."""
    measurements: list[RelativePose] | None = None
    """Relative poses the mode produced (end2end) or consumed (graph)."""
    keyframe_covariances: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
    """(stamps_s (N,), pose covariance (N,6,6) GTSAM order, velocity covariance (N,3,3))."""
    info: dict[str, Any] = field(default_factory=dict)
    """Extra ``run.json`` fields, e.g. ``model``, ``frames``, ``keyframes``, ``time_offset_s``."""
    config: Any | None = None
    """The resolved config tree (a dataclass, defaults plus ``RunOptions.params``) the estimator ran with."""
