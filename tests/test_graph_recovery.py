"""Re-initialisation priors and restarts of the graph's window (factors/graph/recovery.py), on a stand-in
smoother so that each rule is seen on its own."""
from __future__ import annotations

import gtsam
import numpy as np
import pytest

from hybrid_tio.core.conventions import make_T
from hybrid_tio.core.errors import EstimationError
from hybrid_tio.core.events import EventType
from hybrid_tio.factors.graph.recovery import cut_priors, failure_priors, fallback_priors, recover, restart
from hybrid_tio.factors.graph_config import PriorConfig
from hybrid_tio.factors.smoother import KeyState

CFG = PriorConfig(reinit_rot_sigma_rad=0.05, reinit_pos_sigma_m=0.2, reinit_vel_sigma_mps=0.3, cut_vel_sigma_mps=1.0,
                  accel_bias_sigma=0.02, gyro_bias_sigma=0.004, reinit_inflation=3.0)
GUESS = KeyState(12_500_000_000, make_T(np.eye(3), np.zeros(3)), np.zeros(3), gtsam.imuBias.ConstantBias())


class StandIn:
    """The two calls recovery makes of a ``KeyframeSmoother``."""

    def __init__(self, marginals=None, start_error=None):
        self.marginals, self.start_error, self.started = marginals, start_error, []

    def last_marginals(self, k):
        return self.marginals

    def start(self, k, state, pose_cov, vel_cov, bias_cov):
        self.started.append((k, state, pose_cov, vel_cov, bias_cov))
        return self.start_error


def test_fallback_and_cut_priors_are_the_configured_sigmas():
    pose, vel, bias = fallback_priors(CFG, 0.3)
    np.testing.assert_allclose(np.sqrt(np.diag(pose)), [0.05] * 3 + [0.2] * 3)
    np.testing.assert_allclose(vel, np.eye(3) * 0.09)
    np.testing.assert_allclose(np.sqrt(np.diag(bias)), [0.02] * 3 + [0.004] * 3)
    pose, vel, _ = cut_priors(CFG, coast_s=0.7)  # 1 m/s unknown velocity over a 0.7 s coast: 0.7 m more
    np.testing.assert_allclose(np.sqrt(np.diag(pose))[3:], 0.9)
    np.testing.assert_allclose(vel, np.eye(3))


def test_failure_priors_inflate_the_last_marginals_or_fall_back():
    marg = (np.eye(6) * 1e-4, np.eye(3) * 1e-3, np.eye(6) * 1e-5)
    for got, m in zip(failure_priors(StandIn(marg), 4, CFG), marg, strict=True):
        np.testing.assert_allclose(got, 9.0 * m)  # sigmas x reinit_inflation
    for got, want in zip(failure_priors(StandIn(None), 4, CFG), fallback_priors(CFG, 0.3), strict=True):
        np.testing.assert_allclose(got, want)


def test_recover_restarts_at_the_new_key_and_says_why():
    sm = StandIn(None)
    ev = recover(sm, 4, 5, GUESS, "IndeterminantLinearSystemException near x4", CFG)
    assert (ev.type, ev.t_s, ev.message) == (EventType.RECOVERY, 12.5, "IndeterminantLinearSystemException near x4")
    assert [(k, s) for k, s, *_ in sm.started] == [(5, GUESS)]


def test_a_restart_that_fails_ends_the_run_with_an_estimation_error():
    with pytest.raises(EstimationError, match=r"re-initialisation failed at t=12\.500 s: singular"):
        restart(StandIn(start_error="singular"), 5, GUESS, fallback_priors(CFG, 0.3))
