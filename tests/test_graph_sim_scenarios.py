"""``run --mode graph`` on simulator scenarios: NUC freezes against ``truth.nuc_freezes``; a robot
with a negative camera-IMU offset and constant-speed driving that the wheels must veto as standstill."""
from __future__ import annotations

import pytest

from hybrid_tio.app.runner import RunOptions, run
from hybrid_tio.core.sequence import Sequence
from hybrid_tio.factors.nuc import precision_recall
from hybrid_tio.sim.config import CameraRigConfig, SimConfig
from hybrid_tio.sim.simulate import simulate_sequence
from hybrid_tio.sim.thermal_camera import ThermalCameraConfig

ORACLE = "0.002,0.005"


def test_nuc_freezes_of_the_simulator_detected_and_their_factors_dropped(tmp_path):
    cfg = SimConfig(duration_s=12.0, seed=5, cameras=CameraRigConfig(width=32, height=24, write_rgb=False),
                    thermal=ThermalCameraConfig(nuc_interval_s=(3.0, 4.0)))
    seq_dir = simulate_sequence(cfg, tmp_path / "nuc", progress=False)
    truth = [tuple(iv) for iv in Sequence.open(seq_dir).truth["nuc_freezes"]]
    assert len(truth) >= 3
    rec = run("graph", seq_dir, tmp_path / "out", RunOptions(oracle=ORACLE))
    found = [e for e in rec["events"] if e["type"] == "nuc_freeze"]
    assert precision_recall([(e["t_s"], e["t_end_s"]) for e in found], truth) == (1.0, 1.0)
    for e, (a, b) in zip(found, truth):  # detections bracket the truth by at most one frame each side
        assert a - 1.01 / 15 <= e["t_s"] <= a and b <= e["t_end_s"] <= b + 1.01 / 15
        assert e["affected_measurements"] >= e["frames"]
    assert rec["measurements_used"] == rec["frames"] - 1 - sum(e["affected_measurements"] for e in found)


def test_robot_offset_and_standstill_with_wheel_veto(tmp_path):
    """A robot drives straight at constant speed (the IMU alone sees a standstill there) after a stop;
    a negative offset. The wheels keep the standstill to the true stop."""
    cfg = SimConfig(duration_s=20.0, platform="robot", seed=2, time_offset_imu_s=-1.2,
                    cameras=CameraRigConfig(width=32, height=24, write_rgb=False))
    seq_dir = simulate_sequence(cfg, tmp_path / "robot", progress=False)
    seq = Sequence.open(seq_dir)
    rec = run("graph", seq_dir, tmp_path / "out", RunOptions(oracle=ORACLE))
    assert rec["time_offset_s"] == pytest.approx(-1.2, abs=0.02)
    zupt = [(e["t_s"], e["t_end_s"]) for e in rec["events"] if e["type"] == "zupt"]
    still = seq.truth["stationary"]
    assert len(zupt) == len(still)
    for (a, b), (ta, tb) in zip(zupt, still):
        assert ta - 0.07 <= a and b <= tb + 0.07  # never past the true stop by more than a keyframe
    assert not [e for e in rec["events"] if e["type"] in ("relpose_gated", "recovery")]
