"""Smooth trajectories, walker/robot generators and the foot gait (hybrid_tio.sim.motion, .foot)."""
from __future__ import annotations

import numpy as np
import pytest

from hybrid_tio.core.conventions import R_from_euler, euler_rate_jacobian, so3_log
from hybrid_tio.sim.foot import GaitConfig, simulate_gait
from hybrid_tio.sim.motion import (
    PoseSpline,
    RobotConfig,
    WalkerConfig,
    body_rates_from_euler,
    generate_robot,
    generate_walker,
    rotations_from_euler,
    stationary_intervals,
    walk_straight,
)

ROUTE = np.array([[0, 0], [25, 0], [25, 8], [3, 8], [3, 2], [25, 2]], float)


@pytest.fixture(scope="module")
def walk():
    cfg = WalkerConfig(pause_probability=0.6)
    return generate_walker(ROUTE, 60.0, cfg, np.random.default_rng(3))


@pytest.fixture(scope="module")
def foot(walk):
    return simulate_gait(walk.ground, GaitConfig(), np.random.default_rng(4))


def _finite_difference_errors(traj, n=400, h=1e-5):
    t = np.linspace(traj.t_start + 0.2, traj.t_end - 0.2, n)
    k, kp, km = traj.kinematics(t), traj.kinematics(t + h), traj.kinematics(t - h)
    om = np.array([so3_log(a.T @ b) for a, b in zip(km.R, kp.R)]) / (2 * h)
    return (np.abs((kp.p - km.p) / (2 * h) - k.v).max(), np.abs((kp.v - km.v) / (2 * h) - k.a).max(),
            np.abs(om - k.omega_b).max(), np.abs((kp.omega_b - km.omega_b) / (2 * h) - k.alpha_b).max())


@pytest.mark.parametrize("which", ["body", "ground", "foot", "robot"])
def test_derivatives_match_finite_differences(which, walk, foot):
    traj = {"body": walk.body, "ground": walk.ground, "foot": foot,
            "robot": generate_robot(ROUTE, 30.0, RobotConfig(), np.random.default_rng(1)).body}[which]
    ev, ea, ew, eal = _finite_difference_errors(traj, h=2e-6)  # fine steps: heel-strike shocks ring at 40 Hz
    assert ev < 1e-6 and ea < 1e-4 and ew < 1e-6 and eal < 1e-3


def test_vectorised_euler_helpers_match_conventions():
    rng = np.random.default_rng(0)
    rpy = rng.uniform(-1, 1, (5, 3))
    R = rotations_from_euler(rpy)
    for r, Ri in zip(rpy, R):
        np.testing.assert_allclose(Ri, R_from_euler(r), atol=1e-15)
    drpy = rng.standard_normal((5, 3))
    omega, _ = body_rates_from_euler(rpy, drpy, np.zeros((5, 3)))
    for r, d, w in zip(rpy, drpy, omega):
        np.testing.assert_allclose(euler_rate_jacobian(r) @ w, d, atol=1e-12)


def test_spline_holds_equal_samples_exactly_and_checks_domain():
    t = np.arange(0, 5.0001, 0.1)
    pos = np.zeros((len(t), 3))
    pos[t > 2.5, 0] = np.linspace(0, 1, np.sum(t > 2.5))
    spl = PoseSpline.from_samples(t, pos, np.zeros((len(t), 3)))
    assert (spl.t_start, spl.t_end) == (0.0, pytest.approx(5.0))
    k = spl.kinematics(np.linspace(0, 2.2, 50))
    assert np.all(k.v == 0) and np.all(k.p == 0) and np.all(k.omega_b == 0)
    with pytest.raises(ValueError, match="outside"):
        spl.poses([5.5])
    with pytest.raises(ValueError, match="uniformly"):
        PoseSpline.from_samples(np.array([0.0, 0.1, 0.3]), np.zeros((3, 3)), np.zeros((3, 3)))


def test_walk_straight_known_answer():
    spl = walk_straight(20.0, 1.2, height_m=1.4, hold_s=1.0)
    assert spl.t_end == pytest.approx(20.0)
    k = spl.kinematics(np.array([0.5, 10.0, 19.5]))
    np.testing.assert_allclose(k.v[1], [1.2, 0, 0], atol=1e-9)
    np.testing.assert_allclose(k.v[[0, 2]], 0, atol=1e-12)
    np.testing.assert_allclose(spl.pose(20.0)[:3, 3], [1.2 * 17.0, 0, 1.4], atol=1e-6)
    np.testing.assert_allclose(spl.pose(20.0)[:3, :3], np.eye(3), atol=1e-12)


def test_walker_speeds_pauses_and_height(walk):
    t = np.arange(walk.body.t_start, walk.body.t_end, 0.01)
    g = walk.ground.kinematics(t)
    speed = np.linalg.norm(g.v[:, :2], axis=1)
    assert speed.max() <= 1.5
    walking = speed > 0.3
    assert 0.5 <= np.median(speed[walking]) <= 1.5
    pauses = [iv for iv in stationary_intervals(walk.body) if iv[0] > 2.5]
    assert pauses and all(b - a >= 0.5 for a, b in pauses)
    # pauses are truly still: no gait bobbing or hand motion
    k = walk.body.kinematics(np.linspace(*pauses[0], 20))
    assert np.abs(k.v).max() < 1e-3 and np.abs(k.omega_b).max() < 1e-3
    z = walk.body.kinematics(t).p[:, 2]
    assert z.min() > 1.3 and z.max() < 1.5 and np.ptp(z) > 0.02  # bobbing around 1.4 m
    body_speed = np.linalg.norm(walk.body.kinematics(t).v, axis=1)
    assert abs(np.mean(body_speed) - np.mean(speed)) < 0.1


def test_foot_stance_fraction_and_swing_speed(walk, foot):
    sw = foot.swings
    cycles = (sw[1:, 0] - sw[:-1, 0])
    stance = sw[1:, 0] - sw[:-1, 1]
    assert np.median(stance / cycles) == pytest.approx(0.6, abs=1e-6)
    t = np.arange(foot.t_start, foot.t_end, 0.002)
    k = foot.kinematics(t)
    speed = np.linalg.norm(k.v, axis=1)
    in_stance = np.zeros(len(t), bool)
    for a, b in foot.stance:
        in_stance |= (t >= a) & (t <= b)
    assert np.median(speed[in_stance]) < 0.01  # micro-motion: mm/s (the heel-strike shocks tested below)
    assert 0.55 < in_stance.mean() < 0.75
    peaks = np.array([speed[(t >= a) & (t < b)].max() for a, b in sw])
    full = peaks[peaks > 1.0]  # full strides (not the short steps when starting or stopping)
    assert 3.0 <= np.median(full) <= 4.0
    # the foot follows the floor track and stays on the floor in stance
    assert np.allclose(foot.footprints[:, 2], GaitConfig().ankle_height_m)
    ground_end = walk.ground.pose(walk.ground.t_end)[:2, 3]
    assert np.linalg.norm(foot.footprints[-1, :2] - ground_end) < 1.5


STILL_STANCE = GaitConfig(stance_sway_m=0.0, stance_roll_deg=0.0, heel_strike_g=0.0)


def test_stance_is_exactly_still_without_micro_motion_and_shocks(walk):
    foot = simulate_gait(walk.ground, STILL_STANCE, np.random.default_rng(4))
    t = np.arange(foot.t_start, foot.t_end, 0.002)
    k = foot.kinematics(t)
    in_stance = np.zeros(len(t), bool)
    for a, b in foot.stance:
        in_stance |= (t >= a) & (t <= b)
    assert np.all(k.v[in_stance] == 0.0) and np.all(k.omega_b[in_stance] == 0.0)
    # the same footprints and swings: the stance effects are drawn after them
    ref = simulate_gait(walk.ground, GaitConfig(), np.random.default_rng(4))
    assert np.array_equal(foot.footprints, ref.footprints) and np.array_equal(foot.swings, ref.swings)


def test_stance_has_millimetre_micro_motion_and_heel_strike_shocks_of_2_to_4_g():
    from hybrid_tio.core.conventions import GRAVITY
    from hybrid_tio.sim.inertial import ideal_imu

    foot = simulate_gait(walk_straight(12.0, 1.0), GaitConfig(), np.random.default_rng(0))
    t = np.arange(foot.t_start + 0.01, foot.t_end - 0.01, 0.0005)
    k = foot.kinematics(t)
    gyro, f = ideal_imu(foot, t)
    shock = np.linalg.norm(f - [0.0, 0.0, GRAVITY], axis=1) / GRAVITY  # g, while the foot is flat
    peaks = []
    for (a, b), land in zip(foot.stance[1:-1], foot.swings[:-1, 1]):
        assert a == land
        flat = (t >= a) & (t <= b)
        peaks.append(shock[flat].max())
        late = flat & (t > a + 0.06)  # after the ring: micro-motion only
        k_flat = np.flatnonzero(late)
        i = int(np.searchsorted(foot.swings[:, 1], a))  # stance i + 1 rests on footprint i + 1
        offset = np.linalg.norm(k.p[late] - foot.footprints[i + 1], axis=1)
        assert offset.max() < 0.006 and len(k_flat) > 0  # millimetres
        assert np.abs(f[late] - [0.0, 0.0, GRAVITY]).max() < 0.6  # m s^-2: far below the shock
        assert np.linalg.norm(gyro[late], axis=1).max() < 0.1
    peaks = np.array(peaks)
    assert len(peaks) >= 6 and np.all(peaks > 1.8) and np.all(peaks < 4.5) and np.ptp(peaks) > 0.5
    assert 0.0 < np.median(np.linalg.norm(k.v, axis=1)[shock < 0.05]) < 0.5  # the check above saw flat foot


def test_gait_on_a_straight_walk_has_regular_strides():
    exact = GaitConfig(placement_noise_m=0.0, placement_yaw_deg=0.0)
    foot = simulate_gait(walk_straight(12.0, 1.0), exact, np.random.default_rng(0))
    steps = np.diff(foot.footprints[:, 0])
    full = steps[steps > 0.5]
    # stride length = speed * stride period = 1.0 * 2 / (1.0 + 0.65)
    np.testing.assert_allclose(full[2:-2], 2 / 1.65, rtol=0.02)  # away from the speed ramps
    np.testing.assert_allclose(foot.footprints[:, 1], -0.09, atol=1e-9)


def test_robot_is_planar_within_speed_limits():
    drive = generate_robot(ROUTE, 60.0, RobotConfig(pause_probability=0.5), np.random.default_rng(7))
    t = np.arange(drive.body.t_start, drive.body.t_end, 0.01)
    k = drive.body.kinematics(t)
    np.testing.assert_allclose(k.p[:, 2], 0.3, atol=1e-4)  # vibration: micrometres
    rpy = drive.body.euler(t)
    assert np.abs(rpy[:, :2]).max() < 1e-3
    speed = np.linalg.norm(k.v, axis=1)
    assert speed.max() <= 0.7 + 1e-9
    moving = speed[speed > 0.05]
    assert 0.2 <= np.median(moving) <= 0.7
    assert np.abs(k.omega_b[:, 2]).max() <= 1.05
    # non-holonomic: velocity along body x only
    v_b = np.einsum("nji,nj->ni", k.R, k.v)
    assert np.abs(v_b[:, 1]).max() < 0.02
    assert stationary_intervals(drive.body)


def test_robot_vibrates_while_driving_only():
    from hybrid_tio.sim.inertial import ideal_imu

    cfg = RobotConfig(pause_probability=0.5)
    drive = generate_robot(ROUTE, 60.0, cfg, np.random.default_rng(7))
    t = np.arange(0.5, 59.5, 0.005)
    gyro, f = ideal_imu(drive.body, t)
    gyro0, f0 = ideal_imu(drive.ground, t)  # the same drive without the vibration (and 0.3 m lower)
    speed = np.linalg.norm(drive.ground.kinematics(t).v, axis=1)
    full = speed > cfg.vibration_speed_mps
    rms_f = np.sqrt(np.mean((f - f0)[full] ** 2, axis=0))
    rms_w = np.sqrt(np.mean((gyro - gyro0)[full] ** 2, axis=0))
    np.testing.assert_allclose(rms_f, [0.1, 0.1, 0.2], rtol=0.15)
    np.testing.assert_allclose(rms_w, [0.02, 0.02, 0.02 / 3], rtol=0.15)
    rest = stationary_intervals(drive.body)
    assert rest and all(b - a > 0.5 for a, b in rest)
    at_rest = np.zeros(len(t), bool)
    for a, b in rest:
        at_rest |= (t >= a) & (t <= b)
    assert np.abs(f - f0)[at_rest].max() < 0.01 and np.abs(gyro - gyro0)[at_rest].max() < 1e-3  # fading out
    assert np.mean(np.all(f[at_rest] == f0[at_rest], axis=1)) > 0.8  # exactly still once the pause has begun


def test_generators_are_deterministic_under_seed():
    a = generate_walker(ROUTE, 20.0, WalkerConfig(), np.random.default_rng(5)).body.poses([3.0, 17.0])
    b = generate_walker(ROUTE, 20.0, WalkerConfig(), np.random.default_rng(5)).body.poses([3.0, 17.0])
    c = generate_walker(ROUTE, 20.0, WalkerConfig(), np.random.default_rng(6)).body.poses([3.0, 17.0])
    assert np.array_equal(a, b) and not np.allclose(a, c)


def test_wheel_odometry_matches_truth_up_to_noise_scale_and_slip():
    from hybrid_tio.sim.wheel import WheelConfig, wheel_from_trajectory

    drive = generate_robot(ROUTE, 120.0, RobotConfig(), np.random.default_rng(2))
    t = np.arange(0.0, 120.0, 0.02)
    cfg = WheelConfig(slip_rate_hz=0.1)
    w = wheel_from_trajectory(drive.body, t, cfg, np.random.default_rng(3))
    k = drive.body.kinematics(t)
    np.testing.assert_allclose(w.v_true, np.linalg.norm(k.v, axis=1), atol=1e-3)  # planar, (nearly) non-holonomic
    np.testing.assert_allclose(w.omega_true, k.omega_b[:, 2], atol=1e-12)
    slipping = np.zeros(len(t), bool)
    for a, b in w.slips:
        slipping |= (t >= a) & (t < b)
    assert w.slips and 0.01 < slipping.mean() < 0.3
    ok = ~slipping
    res_v = w.v[ok] - w.speed_scale * w.v_true[ok]
    res_w = w.omega[ok] - w.yaw_rate_scale * w.omega_true[ok]
    assert abs(res_v.std() - cfg.speed_noise) < 0.1 * cfg.speed_noise and abs(res_v.mean()) < 1e-3
    assert abs(res_w.std() - cfg.yaw_rate_noise) < 0.1 * cfg.yaw_rate_noise
    moving_slip = slipping & (w.v_true > 0.1)
    assert np.all(w.v[moving_slip] > w.speed_scale * w.v_true[moving_slip] * 1.1 - 0.05)  # wheels over-spin
    # integrated wheel distance matches the true distance to within the scale error and slip
    assert abs(np.sum(w.v[ok]) / np.sum(w.v_true[ok]) - w.speed_scale) < 0.01


def test_generated_domains_cover_the_requested_duration():
    for d in (3.22, 7.0, 10.01):
        assert generate_walker(ROUTE, d, WalkerConfig(), np.random.default_rng(0)).body.t_end >= d
        assert generate_robot(ROUTE, d, RobotConfig(), np.random.default_rng(0)).body.t_end >= d


@pytest.mark.parametrize("scenario", ["corridor", "office", "library", "apartment", "storage", "firefighter", "lab"])
def test_walker_turns_at_human_rates_and_keeps_walking(scenario):
    """Routes reverse at dead ends: the walker must turn on the spot at a human rate (never spin
    past the gyro range) and must not crawl for ever before a U-turn's cusp."""
    from hybrid_tio.sim.config import SimConfig
    from hybrid_tio.sim.simulate import _motion, scene_for

    cfg = SimConfig(scenario=scenario, seed=102, duration_s=40)
    m = _motion(cfg, scene_for(cfg), 44.0, 2.0)
    k = m.body.kinematics(np.arange(0.0, 44.0, 0.005))
    assert np.abs(k.omega_b).max() < 6.0  # rad/s; a 2000 deg/s gyro saturates at 34.9
    speed = np.linalg.norm(k.v[:, :2], axis=1)
    assert (speed > 0.05).mean() > 0.5
