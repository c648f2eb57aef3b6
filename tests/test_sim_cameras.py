"""Thermal and RGB camera models, ground-truth flow and image statistics of the simulator."""
from __future__ import annotations

import dataclasses
import itertools

import numpy as np
import pytest

from hybrid_tio.core.conventions import R_from_euler, make_T
from hybrid_tio.core.sensors import CameraSensor
from hybrid_tio.sim.flow import flow_between
from hybrid_tio.sim.image_stats import corner_count, frame_hash, frozen_runs, gradient_energy, rms_contrast
from hybrid_tio.sim.raycast import cast
from hybrid_tio.sim.rgb_camera import RgbCamera, RgbCameraConfig
from hybrid_tio.sim.scene import build_scene, uniform_room
from hybrid_tio.sim.thermal_camera import ThermalCamera, ThermalCameraConfig, _band

R_LOOK_X = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
W, H = 64, 48
SENSOR = CameraSensor(rate_hz=15.0, width=W, height=H, intrinsics=[60.0, 60.0, 31.5, 23.5])
K = SENSOR.K
CLEAN = ThermalCameraConfig(fpn_gain_std=0.0, fpn_offset_std_counts=0.0, column_stripe_std_counts=0.0,
                            vignetting_counts=0.0, drift_counts_per_s_since_nuc=0.0, drift_pattern_counts_per_s=0.0,
                            nuc_offset_step_std_counts=0.0, nuc_pixel_step_std_counts=0.0, dead_pixel_fraction=0.0,
                            hot_pixel_fraction=0.0, nuc_interval_s=(1e4, 1e4), nuc_freeze_s=(0.5, 0.5))


# Depth pins from the raycaster of commit db3cec2 (64x48, K above; scene = build_scene(name, default_rng(11))):
# (scenario, t_s, roll-pitch-yaw of R_from_euler(rpy) @ R_LOOK_X, camera position (m), float64 sum of all depths (m),
# [(row, col, depth m)] at 10 pixels drawn where that raycaster agrees with a float64 slab test of every box).
DEPTH_PINS = [
    ("office", 2.0, (-0.24414673826398559, 0.1799707382720902, 1.4360881438650939),
     (6.839428245211245, 9.312567223508974, 1.5), 14547.161570310593,
     [(1, 6, 6.037728786468506), (2, 38, 6.328607559204102), (13, 45, 6.6332573890686035),
      (22, 29, 6.581297397613525), (24, 44, 6.883647441864014), (30, 13, 3.8147730827331543),
      (32, 5, 2.058403253555298), (38, 34, 3.037231683731079), (38, 44, 4.164741516113281),
      (47, 0, 1.8705568313598633)]),
    ("corridor", 2.0, (-0.24414673826398559, 0.1799707382720902, 1.4360881438650939),
     (16.438268408707035, 9.962781496361544, 1.5), 10841.23509478569,
     [(8, 33, 3.395188331604004), (9, 8, 5.821004390716553), (11, 14, 7.588179111480713),
      (12, 39, 3.4709391593933105), (13, 33, 3.452580690383911), (20, 54, 1.5908753871917725),
      (31, 15, 4.123865127563477), (35, 59, 1.6946649551391602), (46, 47, 1.7334086894989014),
      (47, 52, 1.7548454999923706)]),
    ("storage", 4.0, (-0.055382283642405244, 0.09775674511260357, -2.1987236456275907),
     (16.03626625130506, 19.153074196024626, 1.5), 5883.594042062759,
     [(2, 58, 1.5256757736206055), (3, 5, 3.2138400077819824), (8, 61, 1.6377475261688232),
      (13, 0, 4.6048808097839355), (17, 24, 1.529595971107483), (26, 41, 1.2664237022399902),
      (31, 47, 1.3997734785079956), (42, 13, 2.2414393424987793), (43, 19, 1.8008493185043335),
      (45, 59, 1.7996017932891846)]),
    ("firefighter", 6.0, (-0.009919805171738795, 0.05452887139646817, 1.150230201797279),
     (7.098207123149837, 4.8572717266785155, 1.5), 12129.953300714493,
     [(0, 3, 1.8079986572265625), (0, 58, 2.557326555252075), (1, 53, 2.449625253677368),
      (14, 42, 2.2674896717071533), (16, 4, 5.48825740814209), (24, 7, 5.628634452819824),
      (33, 58, 2.6620054244995117), (36, 63, 2.8042585849761963), (37, 19, 5.226989269256592),
      (41, 48, 2.455521821975708)]),
]


@pytest.mark.parametrize("name,t_s,rpy,position,depth_sum,pixels", DEPTH_PINS, ids=[p[0] for p in DEPTH_PINS])
def test_rendered_depth_of_known_scenes_is_unchanged(name, t_s, rpy, position, depth_sum, pixels):
    """Speed work on the raycaster must not move a single pixel: pinned depths to 1e-6 m, and the sum over all
    3072 pixels to 1e-6 m per pixel."""
    scene = build_scene(name, np.random.default_rng(11))
    T = make_T(R_from_euler(np.array(rpy)) @ R_LOOK_X, np.array(position))
    depth = cast(scene, T, K, W, H, t_s).depth
    for v, u, z in pixels:
        assert abs(float(depth[v, u]) - z) <= 1e-6, (v, u)
    assert np.isfinite(depth).all()
    assert abs(float(np.sum(depth, dtype=np.float64)) - depth_sum) <= 1e-6 * depth.size


def _room_view(temperature_k=300.0, emissivity=1.0):
    room = uniform_room((6.0, 4.0, 3.0), temperature_k=temperature_k, emissivity=emissivity)
    T = make_T(R_LOOK_X, np.array([1.0, 2.0, 1.5]))
    return room, cast(room, T, K, W, H, 0.0)


@pytest.fixture(scope="module")
def office_view():
    """Office scene and a pose looking along a route leg, with 3-8 m median range."""
    scene = build_scene("office", np.random.default_rng(21))
    route = scene.route(np.random.default_rng(22), 40.0)
    best = None
    for a, b in itertools.pairwise(route):
        yaw = np.arctan2(b[1] - a[1], b[0] - a[0])
        T = make_T(R_from_euler(np.array([0.0, 0.05, yaw])) @ R_LOOK_X, np.array([a[0], a[1], 1.5]))
        hit = cast(scene, T, K, W, H, 0.0)
        med = float(np.median(hit.range_m))
        if 3.0 < med < 8.0 and (best is None or med > best[0]):
            best = (med, T, hit)
    assert best is not None
    return scene, best[1], best[2]


def test_uniform_scene_counts_are_linear_radiometry_within_netd():
    room, hit = _room_view(300.0)
    cam = ThermalCamera(CLEAN, SENSOR, np.random.default_rng(0), 10.0)
    img = cam.render(1.0, hit, room).astype(np.float64)
    expect = 8192.0 + 50.0 * (300.0 - 293.15)
    sigma = np.hypot(0.045 * 50.0, np.sqrt(1 / 12))  # NETD in counts plus quantisation
    assert abs(img.mean() - expect) < 4 * sigma / np.sqrt(img.size)
    assert abs(img.std() / sigma - 1.0) < 0.1
    rad = cam.radiometry()
    assert rad.counts_per_kelvin == 50.0 and rad.offset_counts == 8192.0 and rad.planck is None
    assert img.max() < 2 ** 14


def test_emissivity_mixes_reflected_radiance():
    room, hit = _room_view(320.0, emissivity=0.5)
    cfg = dataclasses.replace(CLEAN, netd_k=0.0, reflected_k=290.0)
    img = ThermalCamera(cfg, SENSOR, np.random.default_rng(0), 10.0).render(1.0, hit, room)
    L = 0.5 * _band(320.0, 1428.0) + 0.5 * _band(290.0, 1428.0)
    T_app = 1428.0 / np.log1p(1.0 / L)
    assert 305.5 < T_app < 320.0  # radiance mixing (convex in T), not the temperature average 305 K
    assert np.abs(img.astype(np.float64) - (8192.0 + 50.0 * (T_app - 293.15))).max() <= 0.5 + 1e-6


def test_planck_radiometry_matches_slope_and_offset():
    cfg = dataclasses.replace(CLEAN, use_planck=True)
    rad = ThermalCamera(cfg, SENSOR, np.random.default_rng(0), 10.0).radiometry()
    assert set(rad.planck) == {"R", "B", "F", "O"}
    c0 = rad.counts_from_kelvin(np.array(293.15))
    slope = (rad.counts_from_kelvin(np.array(293.16)) - rad.counts_from_kelvin(np.array(293.14))) / 0.02
    assert abs(c0 - 8192.0) < 1e-6 and abs(slope - 50.0) < 0.01
    room, hit = _room_view(350.0)
    img = ThermalCamera(dataclasses.replace(cfg, netd_k=0.0), SENSOR, np.random.default_rng(0), 10.0).render(
        1.0, hit, room)
    assert np.all(np.abs(img - rad.counts_from_kelvin(np.array(350.0))) <= 0.5 + 1e-6)


def test_netd_measured_from_two_frames_matches_config():
    room, _ = _room_view(296.0)
    cfg = dataclasses.replace(ThermalCameraConfig(), nuc_interval_s=(1e4, 1e4))  # full fixed pattern, no NUC
    cam = ThermalCamera(cfg, dataclasses.replace(SENSOR, width=128, height=96), np.random.default_rng(1), 10.0)
    h2 = cast(room, make_T(R_LOOK_X, np.array([1.0, 2.0, 1.5])), SENSOR.K * [[2], [2], [1]], 128, 96, 0.0)
    a = cam.render(2.0, h2, room).astype(np.float64)
    b = cam.render(2.0 + 1 / 15, h2, room).astype(np.float64)
    good = (a > 0) & (a < 16383) & (b > 0) & (b < 16383)
    netd = np.std((a - b)[good]) / np.sqrt(2) / 50.0
    assert abs(netd - 0.045) < 0.003
    assert a.std() > 2 * 0.045 * 50  # fixed pattern present across pixels


def test_nuc_freezes_repeat_frames_and_follow_configured_ranges():
    room, hit = _room_view(300.0)
    cfg = dataclasses.replace(ThermalCameraConfig(), nuc_interval_s=(3.0, 5.0), nuc_freeze_s=(0.4, 1.0))
    dur = 40.0
    cam = ThermalCamera(cfg, SENSOR, np.random.default_rng(5), dur)
    starts = np.array([a for a, _ in cam.nuc_freezes])
    lengths = np.array([b - a for a, b in cam.nuc_freezes])
    assert 7 <= len(starts) <= 14 and 0.0 <= starts[0] <= 5.0 and starts[-1] < dur
    assert np.all((np.diff(starts) >= 3.0) & (np.diff(starts) <= 5.0))
    assert np.all((lengths >= 0.4) & (lengths <= 1.0))
    t = np.arange(1, int(dur * 15)) / 15.0
    frames = [cam.render(ti, hit, room) for ti in t]
    runs = frozen_runs(frames)
    expected = []
    for a, b in cam.nuc_freezes:
        inside = np.flatnonzero((t >= a) & (t < b))
        expected.append((int(inside[0]) - 1, int(inside[-1])))  # last frame before the freeze repeats
    assert runs == expected
    # the offset steps across each freeze: mean level before and after differ
    steps = [frames[j + 1].mean() - frames[i].mean() for i, j in expected]
    assert np.median(np.abs(steps)) > 1.0


def test_offset_drift_grows_linearly_since_nuc_and_resets():
    room, hit = _room_view(300.0)
    cfg = dataclasses.replace(CLEAN, netd_k=0.0, drift_counts_per_s_since_nuc=20.0, nuc_interval_s=(8.0, 8.0),
                              nuc_freeze_s=(0.5, 0.5))
    cam = ThermalCamera(cfg, SENSOR, np.random.default_rng(3), 30.0)
    _, b0 = cam.nuc_freezes[0]
    t = np.arange(1, 30 * 15) / 15.0
    level = {ti: cam.render(ti, hit, room).astype(np.float64).mean() for ti in t}
    after = [ti for ti in t if b0 <= ti < b0 + 6.0]
    x = np.array(after) - b0
    y = np.array([level[ti] for ti in after])
    slope, icpt = np.polyfit(x, y, 1)
    assert abs(slope) > 1.0 and np.abs(y - (slope * x + icpt)).max() <= 0.6  # linear in time since the NUC
    assert abs(icpt - (8192.0 + 50.0 * 6.85)) < 1.0  # restarts at zero drift after the NUC


def test_bolometer_lag_is_first_order():
    cold, hit_c = _room_view(300.0)
    hot, hit_h = _room_view(310.0)
    cfg = dataclasses.replace(CLEAN, netd_k=0.0, lag_tau_s=0.05, blur_sigma_px=0.0)
    cam = ThermalCamera(cfg, SENSOR, np.random.default_rng(0), 10.0)
    c0 = cam.render(1.0, hit_c, cold).mean()
    c1 = cam.render(1.02, hit_h, hot).mean()
    c2 = cam.render(1.04, hit_h, hot).mean()
    step = 50.0 * 10.0
    a = 1.0 - np.exp(-0.02 / 0.05)
    assert abs((c1 - c0) - a * step) <= 1.0  # two frames rounded to integer counts
    assert abs((c2 - c0) - (1 - (1 - a) ** 2) * step) <= 1.0


def test_lag_bins_split_the_first_order_step():
    cam = ThermalCamera(CLEAN, SENSOR, np.random.default_rng(0), 10.0)
    for dt in (1 / 60, 1 / 15, 0.003):
        offsets, weights = cam.lag_bins(dt)
        assert len(weights) == CLEAN.lag_subframes
        assert weights.sum() == pytest.approx(1.0 - np.exp(-dt / CLEAN.lag_tau_s), rel=1e-12)
        assert np.all(np.diff(offsets) > 0) and offsets[0] > 0 and offsets[-1] < min(dt, 4 * CLEAN.lag_tau_s)


def test_bolometer_lag_smears_a_rotating_view_by_omega_tau():
    """A still camera gets the first-order step exactly; turning at 100 deg/s smears a hot edge by about
    omega tau = 1.75 rad/s x 10 ms x 60 px/rad = 1 px (this 64 px / 56 deg view), trailing the motion."""
    cfg = dataclasses.replace(CLEAN, netd_k=0.0, blur_sigma_px=0.0)
    room = uniform_room((6.0, 4.0, 3.0), temperature_k=300.0)
    T = make_T(R_LOOK_X, np.array([1.0, 2.0, 1.5]))
    hit = cast(room, T, K, W, H, 0.0)
    x = np.full((H, W), 8192.0, np.float32)
    x[:, 32:] += 500.0  # a hot edge between columns 31 and 32
    omega = np.deg2rad(100.0)
    R0 = T[:3, :3]

    def turning(times):  # yaw about world z (camera -y) at omega, to the left: the scene moves right
        return np.array([R_from_euler(np.array([0.0, 0.0, omega * (t - 1.0)])) @ R0 for t in times])

    def still(times):
        return np.repeat(R0[None], len(times), axis=0)

    cam = ThermalCamera(cfg, SENSOR, np.random.default_rng(0), 10.0)
    dt = 1 / 15
    a = 1.0 - np.exp(-dt / cfg.lag_tau_s)
    np.testing.assert_allclose(cam._smeared(x, 1.0, dt, still), a * x, rtol=1e-5)
    smeared = cam._smeared(x, 1.0, dt, turning) / a
    row = smeared[H // 2]
    step = np.diff(row)
    edge = float(np.sum((np.arange(W - 1) + 0.5) * step) / np.sum(step))  # mean edge position, px (still: 31.5)
    offsets, weights = cam.lag_bins(dt)
    expected = 31.5 - K[0, 0] * omega * float(np.sum(offsets * weights) / np.sum(weights))  # earlier: further left
    assert edge == pytest.approx(expected, abs=0.05) and 31.5 - edge > 0.9
    width = np.interp(8192.0 + 450.0, row, np.arange(W)) - np.interp(8192.0 + 50.0, row, np.arange(W))
    assert width > 1.2  # a sharp edge, widened by the smear (a still view: 0.8 px of linear interpolation)
    assert cam.render(1.0, hit, room, 0.0, turning).shape == (H, W)  # the render path takes it


def test_render_requires_increasing_time():
    room, hit = _room_view()
    cam = ThermalCamera(CLEAN, SENSOR, np.random.default_rng(0), 10.0)
    cam.render(1.0, hit, room)
    with pytest.raises(ValueError, match="not after"):
        cam.render(1.0, hit, room)


def test_smoke_kills_rgb_contrast_but_not_thermal(office_view):
    scene, _, hit = office_view
    imgs = {}
    for smoke in (0.0, 1.0):
        rgb = RgbCamera(RgbCameraConfig(), SENSOR, np.random.default_rng(4), "benign", smoke)
        th = ThermalCamera(ThermalCameraConfig(), SENSOR, np.random.default_rng(4), 10.0)
        imgs[smoke] = (rgb.render(1.0, hit, scene), th.render(1.0, hit, scene, smoke).astype(np.float64))
    far = hit.range_m > 3.0  # "at a few metres"
    assert far.mean() > 0.3
    lum = {k: (v[0].astype(np.float64) @ [0.299, 0.587, 0.114])[far] for k, v in imgs.items()}
    assert lum[1.0].std() < 0.35 * lum[0.0].std()  # scene contrast is mostly gone (what is left is sensor noise)
    assert lum[1.0].mean() < 0.5 * lum[0.0].mean()  # fades towards black: AE runs out of gain
    th_ratio = np.std(imgs[1.0][1][far]) / np.std(imgs[0.0][1][far])
    assert 0.85 < th_ratio <= 1.0  # LWIR passes smoke: 1/50 of the visible extinction


def test_smoke_is_beer_lambert_with_airlight():
    room, hit = _room_view(300.0)
    cfg = RgbCameraConfig(airlight=0.05)
    clear = RgbCamera(cfg, SENSOR, np.random.default_rng(0), "benign", 0.0).radiance(1.0, hit, room)
    smoky = RgbCamera(cfg, SENSOR, np.random.default_rng(0), "benign", 0.7).radiance(1.0, hit, room)
    np.testing.assert_allclose(clear, 0.5 * cfg.ambient_light, rtol=1e-6)  # grey albedo 0.5, no lamps
    tau = np.exp(-0.7 * hit.range_m)[..., None]
    lit = clear * np.exp(-0.7 * cfg.fill_path_m)  # the fill light crosses smoke too
    np.testing.assert_allclose(smoky, tau * lit + (1 - tau) * 0.05, rtol=1e-5, atol=1e-7)
    room_hot, hit_hot = _room_view(310.0)
    room_hot = dataclasses.replace(room_hot, smoke_temperature_k=330.0)
    cam = ThermalCamera(dataclasses.replace(CLEAN, netd_k=0.0), SENSOR, np.random.default_rng(0), 10.0)
    ideal = cam.ideal_counts(1.0, hit_hot, room_hot, smoke_density_per_m=0.7)
    tau_l = np.exp(-0.7 * 0.02 * hit_hot.range_m.astype(np.float64))
    L = tau_l * _band(310.0, 1428.0) + (1 - tau_l) * _band(330.0, 1428.0)  # path radiance of hot smoke
    np.testing.assert_allclose(ideal, 8192.0 + 50.0 * (1428.0 / np.log1p(1 / L) - 293.15), atol=0.05)


def test_dark_condition_lowers_mean_and_raises_relative_noise(office_view):
    scene, _, hit = office_view
    stats = {}
    for cond in ("benign", "dark"):
        cam = RgbCamera(RgbCameraConfig(), SENSOR, np.random.default_rng(8), cond, 0.0)
        frames = [cam.render(1.0 + k / 15, hit, scene).astype(np.float64) for k in range(6)]
        a, b = frames[-1], frames[-2]
        stats[cond] = (a.mean(), np.std(a - b) / max(a.mean(), 1e-6))
    assert stats["dark"][0] < 0.5 * stats["benign"][0]
    assert stats["dark"][1] > 1.5 * stats["benign"][1]
    with pytest.raises(ValueError, match="condition"):
        RgbCamera(RgbCameraConfig(), SENSOR, np.random.default_rng(0), "foggy", 0.0)


def test_thermal_is_low_texture_rgb_is_rich(office_view):
    scene, _, hit = office_view
    th_cam = ThermalCamera(ThermalCameraConfig(), SENSOR, np.random.default_rng(1), 10.0)
    rgb_cam = RgbCamera(RgbCameraConfig(), SENSOR, np.random.default_rng(1), "benign", 0.0)
    th, rgb = th_cam.render(1.0, hit, scene), rgb_cam.render(1.0, hit, scene)
    assert th.dtype == np.uint16 and rgb.dtype == np.uint8 and rgb.shape == (H, W, 3)
    # passive surfaces stay within a few kelvin: most of the image spans a narrow count range
    lo, hi = np.percentile(th, [10, 90])
    assert hi - lo < 50.0 * 6.0
    # noise-free structure along a walk: few trackable corners in the temperature field, many in the albedo
    route = scene.route(np.random.default_rng(22), 40.0)
    counts = []
    for a, b in list(itertools.pairwise(route))[:6]:
        yaw = np.arctan2(b[1] - a[1], b[0] - a[0])
        view = make_T(R_from_euler(np.array([0.0, 0.05, yaw])) @ R_LOOK_X, np.array([a[0], a[1], 1.5]))
        h = cast(scene, view, K, W, H, 0.0)
        counts.append((corner_count(th_cam.ideal_counts(1.0, h, scene)),
                       corner_count(rgb_cam.radiance(1.0, h, scene) ** (1 / 2.2))))
    th_med, rgb_med = np.median(counts, axis=0)
    assert rgb_med >= 20 and th_med < 0.5 * rgb_med


def test_cameras_are_deterministic_under_seed(office_view):
    scene, _, hit = office_view

    def run():
        th = ThermalCamera(ThermalCameraConfig(), SENSOR, np.random.default_rng(7), 10.0)
        rgb = RgbCamera(RgbCameraConfig(), SENSOR, np.random.default_rng(7), "poor", 0.3)
        return [frame_hash(th.render(1.0 + k / 15, hit, scene)) + frame_hash(rgb.render(1.0 + k / 15, hit, scene))
                for k in range(3)]

    assert run() == run()


def test_flow_pure_translation_facing_wall():
    room = uniform_room((6.0, 4.0, 3.0))
    T0 = make_T(R_LOOK_X, np.array([1.0, 2.0, 1.5]))
    T1 = T0.copy()
    T1[:3, 3] += T0[:3, :3] @ np.array([0.2, 0.0, 0.0])  # 0.2 m along the camera x axis
    flow, valid = flow_between(room, T0, T1, K, W, H, 0.0)
    hit = cast(room, T0, K, W, H, 0.0)
    wall = valid & (hit.point_w[..., 0] > 5.999)
    assert wall.sum() > 0.4 * W * H
    np.testing.assert_allclose(flow[wall, 0], -60.0 * 0.2 / 5.0, atol=1e-3)  # -f t / z
    np.testing.assert_allclose(flow[wall, 1], 0.0, atol=1e-3)
    # du = -2.4 px: the two leftmost columns leave the image and are invalid, the rest of the wall stays valid
    assert not valid[:, :2].any()
    assert valid[:, 2:][(hit.point_w[..., 0] > 5.999)[:, 2:]].all()


def test_flow_marks_occluded_pixels_invalid():
    room = uniform_room((6.0, 4.0, 3.0))
    pillar = (np.array([[3.0, 1.9, 0.0]], np.float32), np.array([[3.3, 2.1, 3.0]], np.float32))
    room = dataclasses.replace(room, box_min=np.concatenate([room.box_min, pillar[0]]),
                               box_max=np.concatenate([room.box_max, pillar[1]]),
                               box_material=np.concatenate([room.box_material, room.box_material[:1]]),
                               box_blocks=np.concatenate([room.box_blocks, [True]]))
    T0 = make_T(R_LOOK_X, np.array([1.0, 2.0, 1.5]))
    T1 = T0.copy()
    T1[:3, 3] += T0[:3, :3] @ np.array([0.5, 0.0, 0.0])
    flow, valid = flow_between(room, T0, T1, K, W, H, 0.0)
    h0 = cast(room, T0, K, W, H, 0.0)
    # wall points behind the pillar as seen from the second camera (line of sight crosses the pillar)
    c1 = T1[:3, 3]
    p = h0.point_w.reshape(-1, 3).astype(np.float64)
    wall = p[:, 0] > 5.999
    s = (3.0 - c1[0]) / (p[:, 0] - c1[0])
    y_at = c1[1] + s * (p[:, 1] - c1[1])
    z_at = c1[2] + s * (p[:, 2] - c1[2])
    hidden = wall & (y_at > 1.9) & (y_at < 2.1) & (z_at < 3.0)
    assert hidden.sum() > 20
    assert not valid.ravel()[hidden].any()
    clear = wall & ((y_at < 1.8) | (y_at > 2.2)) & (np.abs(flow.reshape(-1, 2)[:, 0]) > 0)
    assert valid.ravel()[clear].all()


def test_image_stats_known_answers():
    step = np.zeros((10, 12))
    step[:, 6:] = 1.0
    assert abs(gradient_energy(step) - 2 * 0.25 * 8 / (8 * 10)) < 1e-9
    assert gradient_energy(np.full((8, 8), 5.0)) == 0.0
    half = np.ones((4, 4))
    half[:, 2:] = 3.0
    assert abs(rms_contrast(half) - 0.5) < 1e-12
    a, b, c = np.zeros((2, 2)), np.ones((2, 2)), np.full((2, 2), 2.0)
    assert frozen_runs([a, a, b, c, c, c, a]) == [(0, 1), (3, 5)]
    assert frozen_runs([frame_hash(a), frame_hash(b)]) == []
    square = np.zeros((40, 50))
    square[10:25, 15:35] = 1.0
    assert corner_count(square) == 4 and corner_count(np.tile(np.arange(50.0), (40, 1))) == 0


def test_impossible_configs_name_the_field():
    from hybrid_tio.core.errors import ConfigError
    with pytest.raises(ConfigError, match=r"ThermalCameraConfig\.nuc_freeze_s"):
        ThermalCamera(dataclasses.replace(CLEAN, nuc_interval_s=(1.0, 2.0), nuc_freeze_s=(0.5, 1.5)), SENSOR,
                      np.random.default_rng(0), 10.0)
    with pytest.raises(ConfigError, match=r"ThermalCameraConfig\.netd_k"):
        ThermalCamera(dataclasses.replace(CLEAN, netd_k=-0.01), SENSOR, np.random.default_rng(0), 10.0)
    with pytest.raises(ConfigError, match=r"RgbCameraConfig\.min_gain"):
        RgbCamera(RgbCameraConfig(min_gain=10.0), SENSOR, np.random.default_rng(0), "benign", 0.0)
