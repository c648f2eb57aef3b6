"""The keyframe smoother's window with and without batched marginalisation (``smoother.marginalize_every_s``):
GTSAM's window and ours agree key for key, keys leave and are reported bucket by bucket, and the reported
marginals are exact on a linear chain."""
from __future__ import annotations

import gtsam
import numpy as np
import pytest

from hybrid_tio.core.errors import ConfigError
from hybrid_tio.factors.graph_config import SmootherConfig, graph_config_from_params
from hybrid_tio.factors.smoother import (
    STATE_VARIABLES,
    B,
    KeyframeSmoother,
    KeyState,
    V,
    X,
    relinearize_thresholds,
    state_values,
)

DT_NS = 100_000_000
SIGMA_V0, SIGMA_V = 0.2, 0.05
"""Velocity prior sigma at key 0 and the sigma of each velocity step, m/s."""


def _chain(cfg: SmootherConfig, n: int) -> tuple[KeyframeSmoother, list[set[int]], list[set[int]]]:
    """Keys 0..n-1 every 0.1 s, still, chained by between factors. Returns the smoother, the window after each
    update, and the keys reported by each update."""
    sm = KeyframeSmoother(cfg)
    zero = gtsam.imuBias.ConstantBias()
    state = KeyState(0, np.eye(4), np.zeros(3), zero)
    assert sm.start(0, state, np.eye(6) * 1e-4, np.eye(3) * SIGMA_V0**2, np.eye(6) * 1e-4) is None
    windows, reported = [set(sm.current)], [set(sm.finished)]
    for k in range(1, n):
        g = gtsam.NonlinearFactorGraph()
        g.add(gtsam.BetweenFactorPose3(X(k - 1), X(k), gtsam.Pose3(), gtsam.noiseModel.Isotropic.Sigma(6, 0.01)))
        g.add(gtsam.BetweenFactorVector(V(k - 1), V(k), np.zeros(3), gtsam.noiseModel.Isotropic.Sigma(3, SIGMA_V)))
        g.add(gtsam.BetweenFactorConstantBias(B(k - 1), B(k), zero, gtsam.noiseModel.Isotropic.Sigma(6, 1e-3)))
        before = set(sm.finished)
        guess = KeyState(k * DT_NS, np.eye(4), np.zeros(3), zero)
        assert sm.update(k, guess, g, state_values(k, guess)) is None
        windows.append(set(sm.current))
        reported.append(set(sm.finished) - before)
        in_gtsam = {j for j in range(k + 1) if sm.smoother.calculateEstimate().exists(X(j))}
        if cfg.marginalize_every_s:
            assert in_gtsam == set(sm.current), k  # GTSAM marginalised exactly the keys we dropped
        else:  # keys are dropped (and reported) up to 1 ms before GTSAM's lag, never after it
            assert set(sm.current) <= in_gtsam and all((k - j) * 0.1 >= cfg.lag_s - 1e-3
                                                       for j in in_gtsam - set(sm.current)), k
    return sm, windows, reported


@pytest.mark.parametrize("batch_s", [0.0, 0.5])
def test_the_window_matches_gtsam_and_velocity_marginals_are_exact(batch_s):
    lag = 1.0
    sm, windows, reported = _chain(SmootherConfig(lag_s=lag, output_delay_s=0.6, marginalize_every_s=batch_s), 30)
    for k, window in enumerate(windows):
        age = (k - min(window)) * 0.1
        if batch_s == 0.0:
            assert age == pytest.approx(min(k * 0.1, lag - 0.1))  # keys older than the lag have left
        elif k * 0.1 >= lag + batch_s:
            assert lag <= age + 1e-9 < lag + batch_s  # whole buckets of 0.5 s leave: lag to lag + a bucket
    batches = [(k, len(keys)) for k, keys in enumerate(reported) if keys]
    if batch_s:  # a batch per new bucket from t = 1 s: keys 0-3 (older than 0.6 s), then a bucket of 5 keys each
        assert batches == [(10, 4)] + [(k, 5) for k in range(15, 30, 5)]
    else:
        assert batches == [(k, 1) for k in range(7, 30)]
    states = sm.close()
    assert [s.t_ns for s in states] == [k * DT_NS for k in range(30)]
    for j, s in enumerate(states):  # a still chain with no absolute velocity: the future adds nothing to V(j)
        np.testing.assert_allclose(s.vel_cov, np.eye(3) * (SIGMA_V0**2 + j * SIGMA_V**2), rtol=1e-8, atol=1e-12)


def test_the_batch_length_is_checked():
    with pytest.raises(ConfigError, match="marginalize_every_s"):
        graph_config_from_params({"smoother.marginalize_every_s": -1.0})


def test_gtsam_gets_the_relinearisation_check_and_a_lag_half_a_bucket_past_the_buckets_kept():
    sm = KeyframeSmoother(SmootherConfig(lag_s=1.0, marginalize_every_s=0.4, relinearize_partial_check=True))
    assert sm.smoother.params().enablePartialRelinearizationCheck is True
    assert sm.smoother.smootherLag() == pytest.approx(1.4)  # 3 whole buckets of 0.4 s cover the 1 s lag, + 0.2 s
    plain = KeyframeSmoother(SmootherConfig(lag_s=1.0, marginalize_every_s=0.0, relinearize_partial_check=False))
    assert plain.smoother.params().enablePartialRelinearizationCheck is False
    assert plain.smoother.smootherLag() == 1.0


def test_thresholds_are_one_number_when_equal_and_per_character_vectors_otherwise():
    same = SmootherConfig(relinearize_threshold=0.02, relinearize_position_threshold_m=0.02,
                          relinearize_velocity_threshold_mps=0.02)
    assert relinearize_thresholds(same, {"x": ("pose", 6)}) == 0.02
    cfg = SmootherConfig(relinearize_threshold=0.01, relinearize_position_threshold_m=0.1,
                         relinearize_velocity_threshold_mps=0.05)
    got = relinearize_thresholds(cfg, {**STATE_VARIABLES, "f": ("position", 3), "h": ("rotation", 1)})
    assert sorted(got) == ["b", "f", "h", "v", "x"]
    np.testing.assert_array_equal(got["x"], [0.01, 0.01, 0.01, 0.1, 0.1, 0.1])  # Pose3: [rotation, translation]
    np.testing.assert_array_equal(got["v"], [0.05] * 3)
    np.testing.assert_array_equal(got["b"], [0.01] * 6)
    np.testing.assert_array_equal(got["f"], [0.1] * 3)
    np.testing.assert_array_equal(got["h"], [0.01])


@pytest.mark.parametrize("position_threshold_m,relinearised", [(0.01, True), (1.0, False)])
def test_a_position_step_relinearises_only_past_the_position_threshold(position_threshold_m, relinearised):
    """Key 1 is added at the origin with a factor that puts it 0.05 m along x: the solve moves it 0.05 m from its
    linearisation point, and the next update relinearises it (moves that point) only when the position threshold is
    below that."""
    cfg = SmootherConfig(lag_s=5.0, marginalize_every_s=0.0, relinearize_partial_check=False,
                         relinearize_threshold=0.01, relinearize_position_threshold_m=position_threshold_m,
                         relinearize_velocity_threshold_mps=1.0)
    sm = KeyframeSmoother(cfg)
    zero = gtsam.imuBias.ConstantBias()
    still = KeyState(0, np.eye(4), np.zeros(3), zero)
    assert sm.start(0, still, np.eye(6) * 1e-8, np.eye(3) * 1e-8, np.eye(6) * 1e-8) is None
    for k, step in ((1, gtsam.Pose3(gtsam.Rot3(), [0.05, 0.0, 0.0])), (2, gtsam.Pose3())):
        g = gtsam.NonlinearFactorGraph()
        g.add(gtsam.BetweenFactorPose3(X(k - 1), X(k), step, gtsam.noiseModel.Isotropic.Sigma(6, 1e-4)))
        g.add(gtsam.BetweenFactorVector(V(k - 1), V(k), np.zeros(3), gtsam.noiseModel.Isotropic.Sigma(3, 1e-4)))
        g.add(gtsam.BetweenFactorConstantBias(B(k - 1), B(k), zero, gtsam.noiseModel.Isotropic.Sigma(6, 1e-4)))
        guess = KeyState(k * DT_NS, np.eye(4), np.zeros(3), zero)
        assert sm.update(k, guess, g, state_values(k, guess)) is None
    x1 = sm.smoother.getISAM2().getLinearizationPoint().atPose3(X(1)).translation()
    np.testing.assert_allclose(x1, [0.05 if relinearised else 0.0, 0.0, 0.0], atol=1e-6)
    np.testing.assert_allclose(sm.current[2].pose[:3, 3], [0.05, 0.0, 0.0], atol=1e-6)
