"""Factor sources of the hybrid estimator: relative poses (gated) and standstill. Each implements
:class:`~hybrid_tio.factors.graph.step.FactorSource`."""
from __future__ import annotations

import gtsam
import numpy as np

from hybrid_tio.core.conventions import ns_to_s, relative_pose
from hybrid_tio.core.events import EventType, RunEvent, event
from hybrid_tio.core.relpose import RelativePose
from hybrid_tio.factors.graph.gate import RelPoseGate, Verdict
from hybrid_tio.factors.graph.step import KeyframeStep
from hybrid_tio.factors.graph_config import RelPoseConfig, StandstillConfig
from hybrid_tio.factors.imu_prediction import predicted_relative_pose
from hybrid_tio.factors.relpose_factor import make_relpose_factor
from hybrid_tio.factors.smoother import B, V, X
from hybrid_tio.factors.standstill import standstill_factors


class RelPoseSource:
    """Relative poses (network, oracle or file) between keyframes, each ending at a keyframe stamp.

    A measurement whose start key has left the window is skipped; the others pass :class:`RelPoseGate`.
    ``fused`` counts the factors added."""

    def __init__(self, meas: list[RelativePose], keyframes_ns: np.ndarray, cfg: RelPoseConfig):
        self.cfg = cfg
        self.gate = RelPoseGate(cfg)
        self.fused = 0
        """Relative-pose factors added to the graph."""
        self._index_of = {int(t): k for k, t in enumerate(keyframes_ns)}
        self._by_end: dict[int, list[RelativePose]] = {}
        for m in meas:
            self._by_end.setdefault(int(m.t1_ns), []).append(m)

    def add_to(self, step: KeyframeStep, graph: gtsam.NonlinearFactorGraph, values: gtsam.Values) -> list[RunEvent]:
        """Add the measurements ending at ``step.t_ns`` that are in the window and pass the gate."""
        events = []
        active = self.gate.active(step.t_ns, step.window_start_ns, step.saturated)
        for m in self._by_end.get(step.t_ns, ()):
            i = self._index_of.get(int(m.t0_ns))
            span = (ns_to_s(m.t0_ns), ns_to_s(step.t_ns))
            if i is None or not step.smoother.in_window(i, step.t_ns):
                events.append(event(EventType.RELPOSE_OUTSIDE_WINDOW, *span))
                continue
            T_pred = relative_pose(step.smoother.current[i].pose, step.guess.pose) if active else None
            verdict, d2 = self.gate.test(m, T_pred, lambda i=i: prediction_covariance(step, i), active=active)
            if verdict is Verdict.REJECT:
                events.append(event(EventType.RELPOSE_GATED, *span, chi2=d2))
                continue
            if verdict is Verdict.REOPEN:
                events.append(event(EventType.RELPOSE_GATE_REOPENED, *span, chi2=d2))
            graph.add(make_relpose_factor(X(i), X(step.k), m, self.cfg))
            self.fused += 1
        return events


def prediction_covariance(step: KeyframeStep, i: int) -> np.ndarray | None:
    """Covariance of the IMU-predicted relative pose from key ``i`` to the new key: the window's joint
    marginal of the states it starts from, propagated, plus the preintegration noise
    (``factors.imu_prediction``); None when the window cannot give the marginal."""
    kp = step.k_prev
    keys = ([X(i)] if i != kp else []) + [X(kp), V(kp), B(kp)]
    joint = step.smoother.joint_marginal(keys)
    if joint is None:
        return None
    pose_i = step.smoother.current[i].pose if i != kp else None
    return predicted_relative_pose(step.pim, step.prev.pose, step.prev.vel, step.prev.bias, pose_i=pose_i,
                                   joint_cov=joint)[1]


class StandstillSource:
    """Zero-velocity prior and no-motion factor on the keyframe intervals flagged still."""

    def __init__(self, still: np.ndarray, cfg: StandstillConfig):
        self.still = np.asarray(still, bool)
        """Per keyframe interval (K-1,): interval ``k-1`` ends at key ``k``."""
        self.cfg = cfg

    def add_to(self, step: KeyframeStep, graph: gtsam.NonlinearFactorGraph, values: gtsam.Values) -> list[RunEvent]:
        """Add the standstill factors when the interval ending at key ``step.k`` is still."""
        if self.still[step.k - 1]:
            for f in standstill_factors(X(step.k_prev), X(step.k), V(step.k), self.cfg):
                graph.add(f)
        return []
