"""The chi-square gate on relative poses (factors/graph/gate.py) on its own: hold-off, saturation,
rejection, reopening after N consecutive rejections, and the distance it tests."""
from __future__ import annotations

import numpy as np
import pytest

from hybrid_tio.core.conventions import make_T
from hybrid_tio.core.relpose import RelativePose
from hybrid_tio.factors.graph.gate import RelPoseGate, Verdict
from hybrid_tio.factors.graph_config import RelPoseConfig

S = 1_000_000_000  # ns per s


def gate(**kw) -> RelPoseGate:
    return RelPoseGate(RelPoseConfig(**{"chi2_gate": 10.0, "gate_max_consecutive": 2, "gate_holdoff_s": 1.0, **kw}))


def test_reopens_after_max_consecutive_rejections_and_any_admission_resets_the_count():
    g = gate()
    verdicts = [g.decide(d2) for d2 in (20.0, 20.0, 20.0, 20.0, 5.0, 20.0, None, 20.0, 20.0, 20.0)]
    rej, acc, reo = Verdict.REJECT, Verdict.ACCEPT, Verdict.REOPEN
    assert verdicts == [rej, rej, reo, rej, acc, rej, acc, rej, rej, reo]
    assert g.rejected_in_a_row == 0


def test_threshold_is_exclusive_and_zero_consecutive_never_rejects():
    assert gate().decide(10.0) is Verdict.ACCEPT
    assert gate().decide(10.0 + 1e-9) is Verdict.REJECT
    g = gate(gate_max_consecutive=0)
    assert [g.decide(1e6) for _ in range(3)] == [Verdict.REOPEN] * 3


@pytest.mark.parametrize("t_ns, saturated, chi2_gate, expected", [
    (S, 0, 10.0, False),          # exactly the hold-off after the (re)start: still off
    (S + 1, 0, 10.0, True),
    (5 * S, 3, 10.0, False),      # clipped IMU samples: the prediction is unreliable
    (5 * S, 0, None, False),      # gate disabled
])
def test_active_only_after_holdoff_without_saturation(t_ns, saturated, chi2_gate, expected):
    assert gate(chi2_gate=chi2_gate).active(t_ns, 0, saturated) is expected


def test_tests_the_mahalanobis_distance_at_the_prediction():
    """A 0.3 m translation error against 0.1 m sigmas is 3 sigma: d2 = 9 (accept at 10), 0.4 m gives 16 (reject)."""
    cov = np.diag([0.01**2] * 3 + [0.1**2] * 3)
    g = gate()
    for dx, d2_expected, verdict in ((0.3, 9.0, Verdict.ACCEPT), (0.4, 16.0, Verdict.REJECT)):
        m = RelativePose(0, S, make_T(np.eye(3), np.array([dx, 0.0, 0.0])), cov)
        v, d2 = g.test(m, np.eye(4), None, active=True)
        assert d2 == pytest.approx(d2_expected, rel=1e-9) and v is verdict
    v, d2 = g.test(m, np.eye(4), None, active=False)  # off: no distance, admitted, count reset
    assert (v, d2, g.rejected_in_a_row) == (Verdict.ACCEPT, None, 0)


def test_the_innovation_covariance_adds_the_prediction_to_the_measurement():
    """0.4 m against 0.1 m measurement sigmas is 16 (rejected at 10); with an equally uncertain prediction
    the innovation's variance doubles: 8 (accepted)."""
    cov = np.diag([0.01**2] * 3 + [0.1**2] * 3)
    m = RelativePose(0, S, make_T(np.eye(3), np.array([0.4, 0.0, 0.0])), cov)
    assert gate().test(m, np.eye(4), None, active=True) == (Verdict.REJECT, pytest.approx(16.0))
    assert gate().test(m, np.eye(4), lambda: cov, active=True) == (Verdict.ACCEPT, pytest.approx(8.0))
    assert gate().test(m, np.eye(4), lambda: None, active=True)[0] is Verdict.REJECT  # unknown: the measurement's


def test_the_prediction_covariance_is_asked_for_only_when_the_measurement_alone_rejects():
    cov = np.diag([0.01**2] * 3 + [0.1**2] * 3)
    asked = []
    for dx in (0.3, 0.4):
        m = RelativePose(0, S, make_T(np.eye(3), np.array([dx, 0.0, 0.0])), cov)
        gate().test(m, np.eye(4), lambda dx=dx: asked.append(dx) or cov, active=True)
    assert asked == [0.4]
