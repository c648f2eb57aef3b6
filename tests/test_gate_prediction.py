"""The chi-square gate against the innovation covariance, with a real window (smoother marginals + IMU)."""
from __future__ import annotations

import gtsam
import numpy as np

from hybrid_tio.core.conventions import make_T, relative_pose
from hybrid_tio.core.relpose import RelativePose
from hybrid_tio.factors.graph.gate import RelPoseGate, Verdict
from hybrid_tio.factors.graph.sources import prediction_covariance
from hybrid_tio.factors.graph.step import KeyframeStep
from hybrid_tio.factors.graph_config import RelPoseConfig, SmootherConfig
from hybrid_tio.factors.preintegration import make_preintegration_params
from hybrid_tio.factors.smoother import KeyframeSmoother, KeyState
from hybrid_tio.sim.inertial import ImuConfig, imu_sensor

DT_NS = 100_000_000


def _window(vel_sigma: float, vel_error: np.ndarray) -> tuple[KeyframeStep, np.ndarray]:
    """Key 0 level at rest in truth moving at 1 m/s along x, its estimate off by ``vel_error`` (within
    a prior of ``vel_sigma``), a still-level IMU over 0.1 s; returns the step and the true relative pose."""
    sensor = imu_sensor(ImuConfig(), 200.0)
    params = make_preintegration_params(sensor)
    v_true = np.array([1.0, 0.0, 0.0])
    state = KeyState(0, np.eye(4), v_true + vel_error, gtsam.imuBias.ConstantBias())
    sm = KeyframeSmoother(SmootherConfig())
    bias_cov = np.diag([0.02**2] * 3 + [0.0035**2] * 3)
    assert sm.start(0, state, np.diag([1e-6] * 6), np.eye(3) * vel_sigma**2, bias_cov) is None
    pim = gtsam.PreintegratedCombinedMeasurements(params, state.bias)
    for _ in range(20):
        pim.integrateMeasurement(np.array([0.0, 0.0, 9.80665]), np.zeros(3), 0.005)
    nav = pim.predict(state.nav, state.bias)
    guess = KeyState(DT_NS, nav.pose().matrix(), np.asarray(nav.velocity()), state.bias)
    step = KeyframeStep(1, DT_NS, 0, sm.current[0], guess, pim, 0, 0, sm)
    return step, make_T(np.eye(3), v_true * 0.1)


def test_a_good_measurement_the_uncertain_prediction_misses_passes_and_an_outlier_does_not():
    """The start velocity is 0.2 m/s off (0.67 sigma of its prior): the IMU prediction misses the true
    0.1 s translation by 2 cm. A measurement of the truth with 2 mm sigmas is 10 sigma away from the
    prediction by its own covariance (rejected), 0.7 sigma by the innovation's (accepted); a 30 cm
    outlier is still rejected."""
    step, T_true = _window(0.3, np.array([-0.2, 0.0, 0.0]))
    cov = np.diag([1e-3**2] * 3 + [2e-3**2] * 3)
    T_pred = relative_pose(step.smoother.current[0].pose, step.guess.pose)
    P = prediction_covariance(step, 0)
    assert abs(np.sqrt(P[3, 3]) - 0.03) < 1e-3  # 0.3 m/s x 0.1 s
    for offset, honest, alone in ((0.0, Verdict.ACCEPT, Verdict.REJECT), (0.3, Verdict.REJECT, Verdict.REJECT)):
        m = RelativePose(0, DT_NS, T_true @ make_T(np.eye(3), np.array([offset, 0.0, 0.0])), cov)
        cfg = RelPoseConfig()
        assert RelPoseGate(cfg).test(m, T_pred, lambda: prediction_covariance(step, 0), active=True)[0] is honest
        assert RelPoseGate(cfg).test(m, T_pred, None, active=True)[0] is alone
