"""The graph's camera translation directions on a simulated walk: measured against the truth, the fused path with
exact directions, factors only while the camera tracks, keyframes sooner in a turn, the gate's distance, and the
source the sensor key ``rgb`` selects."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from hybrid_tio.core.conventions import make_T, relative_pose, so3_exp
from hybrid_tio.core.events import EventType
from hybrid_tio.core.sequence import Sequence
from hybrid_tio.core.trajectory import Trajectory, interpolate_poses
from hybrid_tio.eval.metrics import evaluate_result
from hybrid_tio.factors.direction_factor import camera_translation
from hybrid_tio.factors.direction_frontend import DirectionMeasurement, KeyframeDirections, keyframe_due
from hybrid_tio.factors.graph.camera_config import CameraFactorConfig, DirectionFactorConfig
from hybrid_tio.factors.graph.camera_source import CameraSource, camera_source
from hybrid_tio.factors.graph.direction_source import DirectionSource, direction_mahalanobis
from hybrid_tio.factors.graph.fusion import fuse
from hybrid_tio.factors.graph_config import GraphConfig
from hybrid_tio.factors.oracle import oracle_relative_poses
from hybrid_tio.sim.config import CameraRigConfig, SimConfig
from hybrid_tio.sim.simulate import simulate_sequence

T_BC = make_T(np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]]), [0.03, 0.0, 0.05])


@pytest.fixture(scope="module")
def walk(tmp_path_factory) -> Sequence:
    """10 s of a simulated hand-held walk, 96x72 px cameras at 15 Hz (benign light)."""
    cfg = SimConfig(duration_s=10.0, seed=3, cameras=CameraRigConfig(width=96, height=72))
    return Sequence.open(simulate_sequence(cfg, tmp_path_factory.mktemp("walk") / "walk", progress=False))


class _DarkAfter:
    """An image stream that goes black from ``t_ns`` on."""

    def __init__(self, stream, t_ns: int):
        self.stream, self.t_ns, self.stamps_ns = stream, t_ns, stream.stamps_ns

    def __len__(self) -> int:
        return len(self.stream)

    def index_at(self, t_ns: int) -> int:
        return self.stream.index_at(t_ns)

    def load(self, i: int) -> np.ndarray:
        img = self.stream.load(i)
        return np.zeros_like(img) if self.stamps_ns[i] >= self.t_ns else img


def _run(seq: Sequence, source) -> tuple[object, float]:
    meas = oracle_relative_poses(seq.groundtruth, seq.thermal.stamps_ns, 0.01, 0.05, np.random.default_rng(0))
    res = fuse(seq.imu, seq.sensors.imu, meas, GraphConfig(), sources=(source,) if source else ())
    est = Trajectory(np.array([s.t_ns / 1e9 for s in res.states]), np.array([s.pose for s in res.states]))
    return res, evaluate_result(seq.groundtruth, est).summary()["ate_rmse_m"]


def _true_direction(seq: Sequence, t0_ns: int, t1_ns: int) -> np.ndarray:
    T0, T1 = interpolate_poses(seq.groundtruth, np.array([t0_ns, t1_ns]) / 1e9) @ seq.sensors.rgb.T_body_sensor
    t = relative_pose(T0, T1)[:3, 3]
    return t / np.linalg.norm(t)


def test_the_measured_directions_follow_the_truth(walk):
    src = DirectionSource(walk.rgb, walk.sensors.rgb, walk.imu, CameraFactorConfig())
    _run(walk, src)
    assert src.fused == sum(f for _, _, f in src.history) >= 10
    errors = [np.degrees(np.arccos(np.clip(m.d @ _true_direction(walk, t0, t1), -1.0, 1.0)))
              for (t0, _, _), (t1, m, fused) in zip(src.history, src.history[1:]) if fused]
    assert np.median(errors) < 3.0


def test_exact_directions_pull_the_fused_path_onto_the_truth(walk, monkeypatch):
    """The keys, the extrinsic and the stamps the source gives each factor are right: with the measured directions
    replaced by the true ones (same covariance), the oracle graph's ATE falls to a fraction of its value without."""
    offer = KeyframeDirections.offer

    def true_offer(self, t_ns, load, R_c0_c1):
        t0 = self.keyframe_ns
        m = offer(self, t_ns, load, R_c0_c1)
        return m if m is None or m.d is None else dataclasses.replace(m, d=_true_direction(walk, t0, t_ns))

    monkeypatch.setattr(KeyframeDirections, "offer", true_offer)
    src = DirectionSource(walk.rgb, walk.sensors.rgb, walk.imu, CameraFactorConfig())
    _, with_truth = _run(walk, src)
    _, without = _run(walk, None)
    assert src.fused >= 10 and with_truth < 0.5 * without


def test_no_factor_enters_while_the_camera_sees_nothing(walk):
    dark_ns = int(walk.rgb.stamps_ns[0]) + 5_000_000_000
    src = DirectionSource(_DarkAfter(walk.rgb, dark_ns), walk.sensors.rgb, walk.imu, CameraFactorConfig())
    res, _ = _run(walk, src)
    (lost,) = [e for e in res.events if e.type is EventType.LOST]
    assert lost.details["camera"] == "rgb" and lost.details["reason"] == "few_inliers"
    assert dark_ns / 1e9 <= lost.t_s <= dark_ns / 1e9 + 0.5  # the first camera keyframe in the dark
    assert any(f for t, _, f in src.history if t < dark_ns)
    assert not any(f for t, _, f in src.history if t >= dark_ns)


def test_a_keyframe_is_due_after_keyframe_s_or_sooner_in_a_turn():
    cfg = DirectionFactorConfig(keyframe_s=0.4, max_rotation_rad=0.17)
    frame = 1e9 / 15.0
    assert not keyframe_due(int(5 * frame), np.eye(3), cfg, 15.0)
    assert keyframe_due(int(6 * frame), np.eye(3), cfg, 15.0)  # 0.4 s at 15 Hz, within half a frame
    assert keyframe_due(int(2 * frame), so3_exp([0.0, 0.18, 0.0]), cfg, 15.0)
    assert not keyframe_due(int(2 * frame), so3_exp([0.0, 0.16, 0.0]), cfg, 15.0)


def test_the_gate_distance_is_the_error_against_measurement_plus_prediction_covariance():
    T_pred = make_T(np.eye(3), [1.0, -1.0, 0.0])  # camera translation [1, 0, 1]: 45 deg right of forward
    d = np.array([0.0, 0.0, 1.0])
    cov = np.diag([0.1, 0.2]) ** 2
    m = DirectionMeasurement(d, cov, 50, 50, 5.0, None)
    d2, cos = direction_mahalanobis(m, T_pred, T_BC)
    # basis of d = z: (y, -x); error (0, -pi/4): 45 deg towards x
    assert d2 == pytest.approx((np.pi / 4) ** 2 / 0.2**2, rel=1e-12) and cos == pytest.approx(1 / np.sqrt(2), rel=1e-12)
    t = camera_translation(np.eye(4), T_pred, T_BC)[0]
    on = DirectionMeasurement(t / np.linalg.norm(t), cov, 50, 50, 5.0, None)
    assert direction_mahalanobis(on, T_pred, T_BC) == pytest.approx((0.0, 1.0), abs=1e-12)
    loose, _ = direction_mahalanobis(m, T_pred, T_BC, pred_cov=np.eye(6) * 0.5)
    assert loose < d2 / 2
    back = DirectionMeasurement(-d, cov, 50, 50, 5.0, None)
    assert direction_mahalanobis(back, T_pred, T_BC)[1] == pytest.approx(-1 / np.sqrt(2), rel=1e-12)


def test_the_rgb_key_selects_directions_by_default_and_smart_factors_on_request(walk):
    assert isinstance(camera_source(walk, walk.imu, CameraFactorConfig()), DirectionSource)
    assert isinstance(camera_source(walk, walk.imu, CameraFactorConfig(factors="smart")), CameraSource)
