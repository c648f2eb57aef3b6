"""The camera clock shared by the baselines: config values, exact shifts, and zupt on a misaligned simulated walk."""
import itertools
import json

import numpy as np
import pytest

from hybrid_tio.core.config_tree import with_overrides
from hybrid_tio.core.errors import ConfigError
from hybrid_tio.core.events import EventType
from hybrid_tio.core.sequence import Sequence
from hybrid_tio.core.trajectory import read_tum
from hybrid_tio.factors.baseline_config import ClockConfig, ZuptConfig
from hybrid_tio.factors.clock import on_camera_clock
from hybrid_tio.factors.graph_config import TimeOffsetConfig
from hybrid_tio.factors.time_offset import shift_imu
from tests.support.sequences import write_tiny_sequence


@pytest.mark.parametrize("key,value", [("clock.offset", "sometimes"), ("clock.offset", ".nan"),
                                       ("clock.foot_offset", "auto"), ("clock.offset", "true")])
def test_clock_values_other_than_keywords_or_finite_seconds_are_config_errors(key, value):
    with pytest.raises(ConfigError, match=key.split(".")[1]):
        with_overrides(ZuptConfig(), {key: value})


def test_clock_accepts_keywords_and_seconds_from_the_command_line():
    cfg = with_overrides(ZuptConfig(), {"clock.offset": "-0.75", "clock.foot_offset": "2"})
    assert cfg.clock.offset == -0.75 and cfg.clock.foot_offset == 2
    assert with_overrides(ZuptConfig(), {"clock.offset": "none"}).clock.offset == "none"


def test_fixed_offsets_shift_body_and_foot_imu_by_exactly_their_nanoseconds(tmp_path):
    seq = Sequence.open(write_tiny_sequence(tmp_path / "s"))
    seq.foot_imu = shift_imu(seq.imu, -0.5)  # a foot IMU on a clock 0.5 s behind the body's raw one
    raw_body, raw_foot = seq.imu.stamps_ns.copy(), seq.foot_imu.stamps_ns.copy()
    same = on_camera_clock(seq, ClockConfig(offset=0.25))
    np.testing.assert_array_equal(same.seq.imu.stamps_ns, raw_body - 250_000_000)
    np.testing.assert_array_equal(same.seq.foot_imu.stamps_ns, raw_foot - 250_000_000)
    own = on_camera_clock(seq, ClockConfig(offset=0.25, foot_offset=-0.1))
    np.testing.assert_array_equal(own.seq.foot_imu.stamps_ns, raw_foot + 100_000_000)
    assert own.info() == {"time_offset_s": 0.25, "time_offset_observable": None, "foot_time_offset_s": -0.1}
    assert own.event.type is EventType.TIME_OFFSET and own.event.details["mode"] == "fixed"
    np.testing.assert_array_equal(seq.imu.stamps_ns, raw_body)  # the input is left as read
    none = on_camera_clock(seq, ClockConfig(offset="none"))
    np.testing.assert_array_equal(none.seq.imu.stamps_ns, raw_body)
    assert none.event.details == {"offset_s": 0.0, "mode": "none", "foot_offset_s": 0.0}


def test_auto_on_a_still_sequence_is_unobservable_and_applies_nothing(tmp_path):
    seq = Sequence.open(write_tiny_sequence(tmp_path / "s", n_frames=12))
    clock = on_camera_clock(seq, ClockConfig())
    assert clock.observable is False and clock.offset_s == 0.0
    np.testing.assert_array_equal(clock.seq.imu.stamps_ns, seq.imu.stamps_ns)
    assert clock.event.details["source"] == "images" and clock.event.details["observable"] is False
    assert clock.error_sigma_s(TimeOffsetConfig()) == 0.0


@pytest.fixture(scope="module")
def offset_walk(tmp_path_factory):
    """36 s of library walk, thermal at 7.5 Hz: enough turning windows with enough evidence each for the image
    estimate to be observable under the graph's thresholds (15 Hz halves the rotation per window)."""
    from hybrid_tio.sim.config import CameraRigConfig, SimConfig
    from hybrid_tio.sim.simulate import simulate_sequence

    cfg = SimConfig(scenario="library", duration_s=36.0, seed=3, time_offset_imu_s=1.5,
                    cameras=CameraRigConfig(thermal_rate_hz=7.5))
    return simulate_sequence(cfg, tmp_path_factory.mktemp("walk") / "walk", progress=False)


@pytest.mark.slow
def test_zupt_on_a_misaligned_walk_moves_onto_the_camera_clock_and_its_ate_drops(offset_walk, tmp_path):
    """The estimated offset (~1.5 s) is what run.json and its time_offset event record, the output stamps
    move by exactly it, and against ground truth the error drops versus the raw clock."""
    from hybrid_tio.app.runner import RunOptions, run
    from hybrid_tio.eval.metrics import evaluate_result

    gt = Sequence.open(offset_walk).groundtruth
    rec, traj, ate = {}, {}, {}
    for name in ("none", "auto"):
        rec[name] = run("zupt", offset_walk, tmp_path / name, RunOptions(params={"clock.offset": name}))
        traj[name] = read_tum(tmp_path / name / "trajectory.tum")
        ate[name] = evaluate_result(gt, traj[name]).summary()["ate_rmse_m"]
    on_disk = json.loads((tmp_path / "auto" / "run.json").read_text())
    offset = on_disk["time_offset_s"]
    assert offset == pytest.approx(1.5, abs=0.03) and on_disk["time_offset_observable"] is True
    assert on_disk["foot_time_offset_s"] == offset
    (ev,) = [e for e in on_disk["events"] if e["type"] == "time_offset"]
    assert ev["offset_s"] == offset and ev["source"] == "images"
    assert rec["none"]["time_offset_s"] == 0.0 and rec["none"]["time_offset_observable"] is None
    assert len(traj["auto"].stamps_s) == len(traj["none"].stamps_s)
    np.testing.assert_allclose(traj["none"].stamps_s - traj["auto"].stamps_s, offset, atol=1e-6)
    assert ate["auto"] < 0.7 * ate["none"]



@pytest.fixture(scope="module")
def walk_measurements(offset_walk):
    """Exact body relative poses between the walk's frames in a measurements file: not IMU-free, so the graph's
    offset comes from the images as the baselines' does."""
    from hybrid_tio.core.relpose import write_measurements
    from hybrid_tio.factors.oracle import oracle_relative_poses

    seq = Sequence.open(offset_walk)
    path = offset_walk.parent / "measurements.csv"
    write_measurements(path, oracle_relative_poses(seq.groundtruth, seq.thermal.stamps_ns, 1e-4, 1e-4,
                                                   np.random.default_rng(0)))
    return path


def _decisions(walk, measurements, platform, params):
    """{mode: (time_offset_s, the time_offset event's observable)} of each mode in ``params`` (its --set keys)
    on the walk read as a ``platform`` sequence (a robot gets a standing wheel stream for the wheel mode)."""
    from hybrid_tio.core.estimator import RunOptions
    from hybrid_tio.core.sensors import WheelSensor
    from hybrid_tio.core.sequence import WheelData
    from hybrid_tio.factors.graph_mode import estimate_graph
    from hybrid_tio.factors.wheel_imu import estimate_wheel
    from hybrid_tio.factors.zupt_ins import estimate_zupt

    estimators = {"graph": estimate_graph, "wheel": estimate_wheel, "zupt": estimate_zupt}
    out = {}
    for mode, set_keys in params.items():
        seq = Sequence.open(walk)
        seq.platform = platform
        if platform == "robot":
            seq.wheel = WheelData(seq.thermal.stamps_ns, np.zeros(len(seq.thermal)), np.zeros(len(seq.thermal)))
            seq.sensors.wheel = WheelSensor(rate_hz=7.5)
        opts = RunOptions(measurements=measurements if mode == "graph" else None, params=set_keys)
        res = estimators[mode](seq, opts)
        (ev,) = [e for e in res.events if e.type is EventType.TIME_OFFSET]
        out[mode] = (res.info["time_offset_s"], ev.details.get("observable"))
    return out


@pytest.mark.slow
def test_an_observable_estimate_carries_the_sigma_of_its_span(offset_walk):
    clock = on_camera_clock(Sequence.open(offset_walk), ClockConfig())
    assert clock.observable is True
    span = clock.event.details["span_s"]
    cfg = TimeOffsetConfig()
    assert clock.error_sigma_s(cfg) == pytest.approx(cfg.estimate_sigma_root_s / span**0.5, rel=1e-12)
    fixed = on_camera_clock(Sequence.open(offset_walk), ClockConfig(offset=1.5))
    assert fixed.error_sigma_s(cfg) == 0.0


def test_graph_and_zupt_apply_the_same_image_estimate_on_a_hand_held_walk(offset_walk, walk_measurements):
    got = _decisions(offset_walk, walk_measurements, "handheld", {"graph": {}, "zupt": {}})
    assert got["graph"] == got["zupt"]
    offset, observable = got["graph"]
    assert observable is True and offset == pytest.approx(1.5, abs=0.03)


@pytest.mark.slow
def test_graph_and_wheel_trust_no_image_estimate_on_a_robot_unless_the_offset_is_given(offset_walk,
                                                                                     walk_measurements):
    """The images that pin the offset hand-held (test above) give no estimate on a robot, in either mode; an
    offset given explicitly is applied by both."""
    got = _decisions(offset_walk, walk_measurements, "robot", {"graph": {}, "wheel": {}})
    assert got == {"graph": (0.0, False), "wheel": (0.0, False)}
    given = {"graph": {"time_offset.mode": "fixed", "time_offset.value_s": 1.5}, "wheel": {"clock.offset": 1.5}}
    assert _decisions(offset_walk, walk_measurements, "robot", given) == {"graph": (1.5, None),
                                                                           "wheel": (1.5, None)}


def test_an_offset_error_widens_the_pose_by_the_twist_it_skips():
    """Constant body twist xi: T(t + d) = T(t) Exp(xi d) exactly, so an offset error of sigma adds
    (sigma xi)(sigma xi)^T; the twist is read back from the gyro (minus its bias) and the world velocity."""
    from hybrid_tio.core.conventions import se3_exp, se3_log
    from hybrid_tio.core.sequence import ImuData
    from hybrid_tio.factors.time_offset import offset_pose_covariance

    xi = np.array([0.1, -0.2, 0.5, 1.2, 0.1, -0.05])  # [omega_b rad/s, v_b m/s]
    bias = np.array([0.002, -0.001, 0.003])
    t_ns = np.array([1_000_000_000, 2_500_000_000])
    poses = np.array([se3_exp(xi * t / 1e9) for t in t_ns])
    vels = poses[:, :3, :3] @ xi[3:]  # world velocity of the constant twist
    stamps = np.arange(0, 4_000_000_001, 5_000_000)
    imu = ImuData(stamps, np.tile(xi[:3] + bias, (len(stamps), 1)), np.zeros((len(stamps), 3)))
    sigma = 0.01
    cov = offset_pose_covariance(t_ns, poses, vels, np.tile(bias, (2, 1)), imu, sigma)
    for t, T, c in zip(t_ns, poses, cov):
        skipped = se3_log(np.linalg.inv(T) @ se3_exp(xi * (t / 1e9 + sigma)))  # the motion over one sigma
        np.testing.assert_allclose(c, np.outer(skipped, skipped), rtol=1e-9, atol=1e-15)
    assert not offset_pose_covariance(t_ns, poses, vels, np.tile(bias, (2, 1)), imu, 0.0).any()


def test_an_offset_error_moves_a_relative_pose_by_the_difference_of_its_end_twists():
    """``J = xi1 - Ad(T_rel^-1) xi0`` against central differences of ``(T0 Exp(xi0 e))^-1 T1 Exp(xi1 e)``; a
    constant twist moves both ends alike (J = 0); the twists are read back from a constant-twist walk."""
    from hybrid_tio.core.conventions import se3_exp, se3_log
    from hybrid_tio.core.sequence import ImuData
    from hybrid_tio.factors.time_offset import body_twists, offset_relative_covariance

    rng = np.random.default_rng(4)
    T0, T1 = se3_exp(rng.normal(size=6)), se3_exp(rng.normal(size=6))
    xi0, xi1 = rng.normal(size=6), rng.normal(size=6)
    T_rel, e = np.linalg.inv(T0) @ T1, 1e-6
    moved = [se3_log(np.linalg.inv(T_rel) @ np.linalg.inv(T0 @ se3_exp(xi0 * d)) @ T1 @ se3_exp(xi1 * d))
             for d in (e, -e)]
    J = (moved[0] - moved[1]) / (2 * e)
    cov = offset_relative_covariance(T_rel[None], xi0[None], xi1[None], 0.02)[0]
    np.testing.assert_allclose(cov, 0.02**2 * np.outer(J, J), rtol=1e-6, atol=1e-12)

    xi = np.array([0.1, -0.2, 0.5, 1.2, 0.1, -0.05])
    t_ns = np.arange(5) * 66_666_667
    poses = np.array([se3_exp(xi * t / 1e9) for t in t_ns])
    stamps = np.arange(0, 400_000_001, 5_000_000)
    imu = ImuData(stamps, np.tile(xi[:3], (len(stamps), 1)), np.zeros((len(stamps), 3)))
    twists = body_twists(t_ns, poses, imu)
    np.testing.assert_allclose(twists[:, :3], np.tile(xi[:3], (5, 1)), rtol=1e-12)
    np.testing.assert_allclose(twists[2, 3:], xi[3:], rtol=2e-3)  # central difference of a curving path
    T_rels = np.array([np.linalg.inv(a) @ b for a, b in itertools.pairwise(poses)])
    steady = offset_relative_covariance(T_rels, np.tile(xi, (4, 1)), np.tile(xi, (4, 1)), 0.02)
    np.testing.assert_allclose(steady, 0.0, atol=1e-18)


def test_chained_pairs_get_the_offset_covariance_of_their_own_ends():
    """``inference.with_offset_covariance`` adds, to pair k, the term of the twists at poses k and k + 1."""
    from hybrid_tio.core.conventions import make_T, so3_exp
    from hybrid_tio.core.relpose import RelativePose
    from hybrid_tio.core.sequence import ImuData
    from hybrid_tio.factors.time_offset import body_twists, offset_relative_covariance
    from hybrid_tio.learned.inference import with_offset_covariance

    t_ns = np.arange(4) * 100_000_000
    poses = np.array([make_T(so3_exp([0.0, 0.0, 0.3 * k * k]), [0.2 * k, 0.05 * k * k, 0.0]) for k in range(4)])
    stamps = np.arange(0, 300_000_001, 5_000_000)
    yaw_rate = 6e-9 * stamps.astype(float)  # rad/s, growing along the chain
    imu = ImuData(stamps, np.stack([np.zeros_like(yaw_rate), np.zeros_like(yaw_rate), yaw_rate], axis=1),
                  np.zeros((len(stamps), 3)))
    meas = [RelativePose(int(t_ns[k]), int(t_ns[k + 1]), np.linalg.inv(poses[k]) @ poses[k + 1], np.eye(6) * 1e-4)
            for k in range(3)]
    out = with_offset_covariance(meas, t_ns, poses, imu, 0.01)
    xi = body_twists(t_ns, poses, imu)
    for k, m in enumerate(out):
        extra = offset_relative_covariance(meas[k].T[None], xi[k][None], xi[k + 1][None], 0.01)[0]
        assert np.abs(extra).max() > 1e-7  # the yaw rate grows along the chain
        np.testing.assert_allclose(m.cov, meas[k].cov + extra, rtol=1e-12)
        assert m.t0_ns == meas[k].t0_ns and m.t1_ns == meas[k].t1_ns


def test_a_search_is_judged_again_without_searching_again():
    from hybrid_tio.factors.graph_config import TimeOffsetConfig
    from hybrid_tio.factors.time_offset import OffsetEstimate, trusted

    found = OffsetEstimate(0.0, False, 3.0, 500.0, 100, found_s=1.2, inside=True, turning=10)
    cfg = TimeOffsetConfig()  # min_separation 100
    assert trusted(found, cfg, 5, 4.0).observable and trusted(found, cfg, 5, 4.0).offset_s == 1.2
    for refused in (trusted(found, cfg, 5, 6.0), trusted(found, cfg, 11, 4.0),  # 5 per window; 10 turning
                    trusted(found, TimeOffsetConfig(min_separation=600.0), 5, 4.0),
                    trusted(OffsetEstimate(0.0, False, 3.0, 500.0, 100, 1.2, False, 10), cfg, 0, 0.0)):  # on the edge
        assert not refused.observable and refused.offset_s == 0.0 and refused.found_s == 1.2


def test_an_image_estimate_is_trusted_to_a_sigma_that_shrinks_with_the_root_of_its_span():
    from hybrid_tio.factors.graph_config import TimeOffsetConfig

    cfg = TimeOffsetConfig(estimate_sigma_root_s=0.1, wheel_estimate_sigma_s=0.005)  # not the defaults
    assert cfg.error_sigma_s("images", 25.0) == pytest.approx(0.02, rel=1e-15)
    assert cfg.error_sigma_s("measurements", 100.0) == pytest.approx(0.01, rel=1e-15)
    assert cfg.error_sigma_s("wheel", 25.0) == cfg.error_sigma_s("wheel+images", 100.0) == 0.005  # a constant
    with pytest.raises(ValueError, match=r"span_s 0\.0 of an observable"):
        cfg.error_sigma_s("images", 0.0)
