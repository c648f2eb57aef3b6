"""Settings of the learned run modes (``run --mode end2end`` and ``run --mode vinet``), set with
``--set KEY=VALUE`` and shown with ``run --show-config end2end``. The network itself, its input size,
normalisation, training stride and ``cov_scale`` come from the model folder (``--model``); these are
the choices made at inference time, on top of it. The runner records the tree as ``config.yaml`` and
``run.json``'s ``config``; the values it resolved (model folder, stride, pair rate, bf16) are in
``run.json`` beside it."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from hybrid_tio.core.config_tree import positive, require, with_overrides
from hybrid_tio.factors.baseline_config import ClockConfig


@dataclass
class InferenceConfig:
    """How the network is run over a sequence: which path, which frames, how many pairs per call."""

    fast: bool = True
    """Run the fast path (``learned.fast_path.FastModel``: fused, bf16 weights where the CPU has them);
    false: the eager fp32 model."""
    stride: int | None = None
    """Frames between the two images of a pair; None: the model's training stride (camera rate over the
    model's ``data.target_fps``). Set it for models trained with ``--multi-rate``."""
    chunk_pairs: int = 16
    """Pairs per network call (the encoders batch over them; the LSTM state flows across calls)."""
    start_window_s: float = 0.2
    """Accelerometer averaging window for the start attitude (roll and pitch), s from the first network frame."""
    clock: ClockConfig = field(default_factory=ClockConfig)
    """Camera-IMU clock offset applied before the network reads its IMU windows (``factors/clock.py``, the
    estimate every mode shares): on a misaligned sequence the network then sees the IMU of its image pair."""
    offset_covariance: bool = False
    """Add to each pair's covariance what the estimated offset's error adds to its motion
    (``time_offset.offset_relative_covariance``, with the estimate's sigma and the body twists of the network's own
    chain and the gyro); off without an observable estimate. Off by default: the shipped calibration was fitted
    without it."""

    def check(self, where: str) -> None:
        """Raise ``ConfigError`` naming the first field out of range."""
        require(self, where, positive(self, "chunk_pairs", "start_window_s") + [
            ("stride", self.stride is None or self.stride >= 1, "must be >= 1 frame (or null: the training stride)")])


def inference_config_from_params(params: dict[str, Any] | None) -> InferenceConfig:
    """Defaults with ``--set`` overrides applied, e.g. ``{"stride": "5"}`` (see ``with_overrides``)."""
    return with_overrides(InferenceConfig(), params, "inference params")
