"""The time offset through the real pipeline (thermal images -> offset search -> graph), and when it is trusted.

A network reads the IMU, so its rotations follow the IMU clock whatever the offset: they must never be
the evidence for an offset (a 12 s walk with +1.2 s gave -0.007 s marked observable from them).
"""
from __future__ import annotations

import numpy as np
import pytest

from hybrid_tio.app.runner import RunOptions
from hybrid_tio.core.estimator import EstimatorOutput
from hybrid_tio.core.relpose import RelativePose
from hybrid_tio.core.sequence import Sequence
from hybrid_tio.factors.graph_config import TimeOffsetConfig
from hybrid_tio.factors.graph_mode import estimate_graph
from hybrid_tio.factors.oracle import oracle_relative_poses

OFFSET_S = 1.2


@pytest.fixture(scope="module")
def short_misaligned_walk(tmp_path_factory):
    from hybrid_tio.sim.config import SimConfig
    from hybrid_tio.sim.simulate import simulate_sequence

    cfg = SimConfig(duration_s=12.0, time_offset_imu_s=OFFSET_S, seed=9401)  # a seed outside the suite's
    return simulate_sequence(cfg, tmp_path_factory.mktemp("walk") / "walk", progress=False)


def imu_clock_network(recorded: Sequence):
    """A stand-in for the network: exact relative poses of the motion on the clock of the IMU it was fed
    (the recorded clock, unless graph mode shifted the IMU before calling it)."""
    def network(seq: Sequence, opts: RunOptions) -> EstimatorOutput:
        assert opts.params == {"clock.offset": "none"}  # graph mode has moved the IMU already: not twice
        shifted_ns = int(recorded.imu.stamps_ns[0]) - int(seq.imu.stamps_ns[0])
        d = int(round(OFFSET_S * 1e9)) - shifted_ns  # the IMU clock's lead over the camera's, as fed
        meas = oracle_relative_poses(seq.groundtruth, seq.thermal.stamps_ns - d, 1e-4, 1e-3, np.random.default_rng(0))
        return EstimatorOutput(trajectory=seq.groundtruth,
                               measurements=[RelativePose(m.t0_ns + d, m.t1_ns + d, m.T, m.cov) for m in meas])
    return network


@pytest.mark.slow
def test_an_offset_is_observable_only_when_right(short_misaligned_walk, monkeypatch):
    from hybrid_tio.learned import inference

    seq = Sequence.open(short_misaligned_walk)
    monkeypatch.setattr(inference, "estimate_end2end", imu_clock_network(seq))
    out = estimate_graph(seq, RunOptions())
    ev = next(e for e in out.events if e.type == "time_offset")
    assert ev.details["source"] == "images"  # never the network's rotations
    if ev.details["observable"]:
        assert ev.details["offset_s"] == pytest.approx(OFFSET_S, abs=0.02)
    else:
        assert ev.details["offset_s"] == 0.0 and out.info["time_offset_s"] == 0.0


@pytest.mark.slow
def test_the_oracle_is_imu_free_so_its_rotations_may_carry_the_offset(short_misaligned_walk):
    """The oracle's relative poses are ground truth on the camera clock: when the images leave the offset
    unobservable they are the fallback, and they find it."""
    seq = Sequence.open(short_misaligned_walk)
    out = estimate_graph(seq, RunOptions(oracle="0.002,0.005"))
    ev = next(e for e in out.events if e.type == "time_offset")
    assert ev.details["observable"] and ev.details["offset_s"] == pytest.approx(OFFSET_S, abs=0.01)
    root = TimeOffsetConfig().estimate_sigma_root_s
    assert ev.details["span_s"] > 10.0 and ev.details["sigma_s"] == root / np.sqrt(ev.details["span_s"])


@pytest.mark.slow
def test_an_estimated_offset_widens_the_output_poses_by_a_rank_one_term_and_a_fixed_one_does_not(
        short_misaligned_walk):
    seq = Sequence.open(short_misaligned_walk)

    def pose_covs(**params) -> np.ndarray:
        out = estimate_graph(Sequence.open(short_misaligned_walk), RunOptions(oracle="0.002,0.005", params=params))
        return out.keyframe_covariances[1]

    exact = pose_covs(**{"time_offset.estimate_sigma_root_s": 0.0})
    widened = pose_covs(**{"time_offset.estimate_sigma_root_s": 0.1})
    added = widened - exact
    assert len(seq.thermal) >= len(added) > 100
    for a in added[np.isfinite(added).all(axis=(1, 2))]:
        w = np.linalg.eigvalsh(a)
        assert w[-1] > 0 and np.all(np.abs(w[:-1]) <= 1e-9 * w[-1])  # sigma^2 xi xi^T: rank one, PSD
    fixed = {"time_offset.mode": "fixed", "time_offset.value_s": OFFSET_S}
    np.testing.assert_array_equal(pose_covs(**fixed, **{"time_offset.estimate_sigma_root_s": 0.1}),
                                  pose_covs(**fixed, **{"time_offset.estimate_sigma_root_s": 0.0}))
