"""Image-only rotation for the time-offset search: known shifts, and a misaligned simulated walk."""
import numpy as np
import pytest

from hybrid_tio.core.conventions import so3_log
from hybrid_tio.core.sensors import CameraSensor
from hybrid_tio.core.sequence import Sequence
from hybrid_tio.core.writer import SequenceWriter
from hybrid_tio.factors.graph_config import TimeOffsetConfig
from hybrid_tio.factors.image_rotation import image_rotations
from hybrid_tio.factors.time_offset import estimate_time_offset
from tests.support.sequences import write_tiny_sequence


def test_known_image_shift_gives_the_rotation_about_the_camera_y_axis(tmp_path):
    """Scene content moving 3 px left per frame = the camera turning right by 3 / fx rad per frame about
    its y axis; a static fixed pattern on top (as in a bolometer) must not pull the estimate to zero."""
    root = write_tiny_sequence(tmp_path / "s", n_frames=2, width=64, height=48)
    seq = Sequence.open(root)
    rng = np.random.default_rng(1)
    scene = 400 * rng.standard_normal((48, 64 + 3 * 20))
    fpn = 100 * rng.standard_normal((48, 64))
    w = SequenceWriter(tmp_path / "shift", name="shift", platform="handheld", sensors=seq.sensors)
    for k in range(20):
        w.add_frame("thermal", 1_000_000_000 + k * 100_000_000,
                    (16384 + scene[:, 3 * k:3 * k + 64] + fpn).astype(np.uint16))
    w.write_imu("imu", seq.imu.stamps_ns, seq.imu.gyro, seq.imu.accel)
    shifted = Sequence.open(w.close())
    cam: CameraSensor = shifted.sensors.thermal
    rots = image_rotations(shifted.thermal, cam)
    assert len(rots) == 19
    w_cam = np.array([so3_log(r.T[:3, :3]) for r in rots])  # T_body_sensor is identity: body = camera axes
    np.testing.assert_allclose(w_cam[:, 1], 3.0 / cam.intrinsics[0], rtol=0.05)
    assert np.abs(w_cam[:, 0]).max() < 0.1 * 3.0 / cam.intrinsics[0]
    assert np.abs(w_cam[:, 2]).max() < 1e-12  # roll about the optical axis is not observed


@pytest.fixture(scope="module")
def misaligned_walk(tmp_path_factory):
    from hybrid_tio.sim.config import SimConfig
    from hybrid_tio.sim.simulate import simulate_sequence

    out = tmp_path_factory.mktemp("walk") / "walk"
    return simulate_sequence(SimConfig(scenario="office", duration_s=25.0, seed=3, time_offset_imu_s=1.3), out,
                             progress=False)


@pytest.mark.slow
def test_offset_from_images_on_a_misaligned_simulated_walk(misaligned_walk):
    seq = Sequence.open(misaligned_walk)
    cfg = TimeOffsetConfig()
    est = estimate_time_offset(image_rotations(seq.thermal, seq.sensors.thermal), seq.imu, cfg,
                               min_turning=cfg.min_turning_windows)
    assert est.observable
    assert est.offset_s == pytest.approx(1.3, abs=0.02)


@pytest.mark.slow
def test_graph_feeds_the_network_imu_on_the_camera_clock(misaligned_walk, monkeypatch):
    """Graph mode estimates the offset from the images first, so the network reads IMU windows of the
    right time; the run reports the offset in truth's convention."""
    from hybrid_tio.app.runner import RunOptions
    from hybrid_tio.core.estimator import EstimatorOutput
    from hybrid_tio.factors.graph_mode import estimate_graph
    from hybrid_tio.factors.oracle import oracle_relative_poses
    from hybrid_tio.learned import inference

    seen = {}

    def fake_network(seq, opts):  # the network's own entry point, which graph mode calls
        seen["imu_t0_ns"] = int(seq.imu.stamps_ns[0])
        meas = oracle_relative_poses(seq.groundtruth, seq.thermal.stamps_ns[::3], 0.005, 0.01, np.random.default_rng(0))
        return EstimatorOutput(trajectory=seq.groundtruth, measurements=meas)

    monkeypatch.setattr(inference, "estimate_end2end", fake_network)
    seq = Sequence.open(misaligned_walk)
    out = estimate_graph(seq, RunOptions())
    assert out.info["time_offset_s"] == pytest.approx(1.3, abs=0.02)
    shift_ns = int(seq.imu.stamps_ns[0]) - seen["imu_t0_ns"]
    assert shift_ns == pytest.approx(1.3e9, abs=0.02e9)


def test_weak_image_evidence_is_not_an_estimate(tmp_path):
    """Six seconds that are half standing still: the image evidence is weak and aliases (a spurious
    offset near the edge of the +-2.5 s range). It must be reported unobservable, never applied."""
    from hybrid_tio.sim.config import SimConfig
    from hybrid_tio.sim.simulate import simulate_sequence

    seq = Sequence.open(simulate_sequence(SimConfig(scenario="corridor", duration_s=6.0, seed=7), tmp_path / "short",
                                          progress=False))
    cfg = TimeOffsetConfig()
    est = estimate_time_offset(image_rotations(seq.thermal, seq.sensors.thermal), seq.imu, cfg,
                               min_turning=cfg.min_turning_windows)
    assert not est.observable and est.offset_s == 0.0
