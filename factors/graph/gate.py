"""The chi-square gate on relative-pose factors, a small state machine testable on its own.

A factor whose innovation (its error at the IMU prediction) has a squared Mahalanobis distance above
``chi2_gate`` is rejected; the distance is taken against the innovation's covariance, the measurement's
plus the prediction's (``factors.imu_prediction``): after a stretch without measurements the prediction
is uncertain, and a test against the measurement's covariance alone rejects good measurements. A factor
is never rejected while the gate is off (shortly after a (re)start, or across clipped IMU samples, when
the prediction itself is unreliable). After ``gate_max_consecutive`` rejections in a row the next one is admitted
(reopened): a run of rejections means the prediction has drifted, not that every measurement is wrong.
Any admitted factor resets the count.
"""
from __future__ import annotations

from collections.abc import Callable
from enum import Enum

import numpy as np

from hybrid_tio.core.conventions import NS_PER_S
from hybrid_tio.core.relpose import RelativePose
from hybrid_tio.factors.graph_config import RelPoseConfig
from hybrid_tio.factors.relpose_factor import mahalanobis


class Verdict(str, Enum):
    """What the gate decided about one factor."""

    ACCEPT = "accept"
    REJECT = "reject"
    REOPEN = "reopen"
    """Over the threshold, but admitted after ``gate_max_consecutive`` rejections."""


class RelPoseGate:
    """Chi-square gate with hold-off and reopening (see the module docstring)."""

    def __init__(self, cfg: RelPoseConfig):
        self.cfg = cfg
        self.rejected_in_a_row = 0
        """Consecutive rejections since the last admitted factor."""

    def active(self, t_ns: int, window_start_ns: int, saturated: int) -> bool:
        """True when the gate tests a factor ending at ``t_ns``: enabled, the IMU interval unclipped and
        the window older than ``gate_holdoff_s``."""
        return (self.cfg.chi2_gate is not None and not saturated
                and (t_ns - window_start_ns) / NS_PER_S > self.cfg.gate_holdoff_s)

    def decide(self, d2: float | None) -> Verdict:
        """Advance the state machine with one factor's squared Mahalanobis error (None: not tested)."""
        if d2 is not None and d2 > self.cfg.chi2_gate:
            if self.rejected_in_a_row < self.cfg.gate_max_consecutive:
                self.rejected_in_a_row += 1
                return Verdict.REJECT
            self.rejected_in_a_row = 0
            return Verdict.REOPEN
        self.rejected_in_a_row = 0
        return Verdict.ACCEPT

    def test(self, m: RelativePose, T_pred: np.ndarray, pred_cov: Callable[[], np.ndarray | None] | None, *,
             active: bool) -> tuple[Verdict, float | None]:
        """Gate measurement ``m`` against the predicted relative pose ``T_pred`` (T_i_j, 4x4); ``pred_cov()``
        gives the prediction's covariance (6x6, right tangent at ``T_pred``, GTSAM order; None: unknown).
        It can only lower the distance, so it is asked for only when the measurement's covariance alone
        would reject (the verdict is the same, the cost paid only then). Returns the verdict and the
        squared Mahalanobis distance (None when the gate was off)."""
        if not active:
            return self.decide(None), None
        d2 = mahalanobis(m, T_pred, self.cfg)
        if d2 > self.cfg.chi2_gate and pred_cov is not None:
            cov = pred_cov()
            if cov is not None:
                d2 = mahalanobis(m, T_pred, self.cfg, cov)
        return self.decide(d2), d2
