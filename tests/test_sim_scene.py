"""Scenes, routes, people and ray casting of the simulator."""
from __future__ import annotations

import hashlib

import numpy as np
import pytest

from hybrid_tio.core.conventions import R_from_euler, make_T
from hybrid_tio.sim.raycast import camera_rays, cast
from hybrid_tio.sim.scene import SCENARIOS, SceneConfig, build_scene, uniform_room

# camera looking along body/world +x: camera z = world x, camera x = world -y, camera y = world -z
R_LOOK_X = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
K = np.array([[60.0, 0.0, 31.5], [0.0, 60.0, 23.5], [0.0, 0.0, 1.0]])
W, H = 64, 48


def _brute_depth(scene, T, t_s):
    """Reference: slab test of every pixel ray against every box, plus floor/ceiling."""
    R, o = T[:3, :3], T[:3, 3]
    rays, _ = camera_rays(K, W, H)
    d = rays.astype(np.float64) @ R.T
    lo_d, hi_d, _ = scene.dynamic_boxes(t_s)
    lo = np.concatenate([scene.box_min, lo_d]).astype(np.float64)
    hi = np.concatenate([scene.box_max, hi_d]).astype(np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        tz = np.where(d[:, 2] < 0, -o[2] / d[:, 2], (scene.ceiling_height_m - o[2]) / d[:, 2])
        best = np.where(tz > 0, tz, np.inf)
        inv = 1.0 / d
        for b in range(len(lo)):
            if np.all((lo[b] < o) & (o < hi[b])):
                continue
            t1, t2 = (lo[b] - o) * inv, (hi[b] - o) * inv
            tn = np.nanmax(np.minimum(t1, t2), 1)
            tf = np.nanmin(np.maximum(t1, t2), 1)
            best = np.where((tn <= tf) & (tn > 0) & (tn < best), tn, best)
    return best.reshape(H, W)


@pytest.fixture(scope="module")
def office():
    return build_scene("office", np.random.default_rng(11))


def test_every_scenario_builds_deterministically():
    for name in SCENARIOS:
        a = build_scene(name, np.random.default_rng(3))
        b = build_scene(name, np.random.default_rng(3))
        assert a.scenario == name and len(a.box_min) > 20
        np.testing.assert_array_equal(a.box_min, b.box_min)
        np.testing.assert_array_equal(a.box_max, b.box_max)
        np.testing.assert_array_equal(a.materials.temperature_k, b.materials.temperature_k)
        np.testing.assert_array_equal(a.people_positions(7.3), b.people_positions(7.3))
        assert np.all(a.box_max > a.box_min)
        # walls and passive objects stay within a few kelvin of ambient; hot objects exist
        T = a.materials.temperature_k[a.materials.passive]
        assert np.all(np.abs(T - a.cfg.ambient_k) < 3.0)
        assert a.materials.temperature_k.max() > a.cfg.ambient_k + 8.0
    fire = build_scene("firefighter", np.random.default_rng(3))
    assert len(fire.fire_materials) == 2 and fire.smoke_density_per_m > 0
    assert fire.materials.temperature_k[fire.fire_materials].min() >= 650.0


SCENE_FINGERPRINTS = {
    "corridor": "478d933168f56a1c",
    "office": "cd3c616277ab6d5c",
    "library": "c6cf8f186a9e7c96",
    "apartment": "14100802f2250a18",
    "storage": "47c35afa08781b02",
    "firefighter": "455645329e9b34e3",
    "lab": "6399ff87fc50951a",
}
"""sha256 prefixes of each scenario's scene (seed 2024) and a 30 m route (seed 11), taken from scene.py before it was
split by job into layout, furnish, routes, builder and materials: every simulated sequence depends on these bytes."""
SMALL_OFFICE_FINGERPRINT = "2c4de4d8a65a47cb"
"""The same for a non-default config (seed 5; size_scale 0.8, 2 people, 1 fire)."""


def _fingerprint(scene) -> str:
    """Hash of everything a scene holds: boxes, materials, sources, lamps, regions, people, and one route."""
    h = hashlib.sha256()
    m = scene.materials
    for a in (scene.box_min, scene.box_max, scene.box_material, scene.box_blocks, scene.heat_sources, scene.lamps,
              scene.fire_materials, m.temperature_k, m.emissivity, m.albedo, m.texture, m.emission,
              m.thermal_texture_k, m.flicker_k, m.passive):
        h.update(np.ascontiguousarray(a).tobytes())
    h.update(repr((scene.regions, scene.floor_material, scene.ceiling_material, scene.texture_seed,
                   scene.ceiling_height_m, scene.smoke_density_per_m, scene.smoke_temperature_k,
                   scene.lamp_temperature_k)).encode())
    for w in scene.walkers:
        h.update(w.path.tobytes())
        h.update(w.cum.tobytes())
        h.update(repr((w.speed, w.phase_m, w.body_material, w.head_material)).encode())
    h.update(scene.route(np.random.default_rng(11), 30.0, clearance_m=0.5).tobytes())
    return h.hexdigest()[:16]


def test_scenes_and_routes_are_bit_identical_to_the_known_answer():
    got = {name: _fingerprint(build_scene(name, np.random.default_rng(2024))) for name in SCENARIOS}
    assert got == SCENE_FINGERPRINTS
    cfg = SceneConfig(size_scale=0.8, n_people=2, n_fires=1)
    assert _fingerprint(build_scene("office", np.random.default_rng(5), cfg)) == SMALL_OFFICE_FINGERPRINT


def test_unknown_scenario_is_rejected():
    with pytest.raises(ValueError, match="unknown scenario"):
        build_scene("moon", np.random.default_rng(0))


def test_distance_to_obstacles_known_room():
    room = uniform_room((6.0, 4.0, 3.0))
    d = room.distance_to_obstacles(np.array([[3.0, 2.0], [1.0, 2.0], [0.5, 0.5], [-0.05, 2.0], [7.0, 5.0]]))
    np.testing.assert_allclose(d, [2.0, 1.0, 0.5, 0.0, np.hypot(0.9, 0.9)], atol=1e-6)


@pytest.mark.parametrize("name", ["corridor", "library", "apartment"])
def test_route_keeps_clearance_and_length(name):
    scene = build_scene(name, np.random.default_rng(5))
    route = scene.route(np.random.default_rng(9), 60.0, clearance_m=0.5)
    seg = np.diff(route, axis=0)
    length = np.linalg.norm(seg, axis=1)
    assert length.sum() >= 60.0
    dense = np.concatenate([route[i] + np.linspace(0, 1, max(2, int(L / 0.02)))[:, None] * seg[i]
                            for i, L in enumerate(length)])
    assert scene.distance_to_obstacles(dense).min() >= 0.5
    (x0, y0), (x1, y1) = scene.bounds_xy
    assert np.all((dense[:, 0] > x0) & (dense[:, 0] < x1) & (dense[:, 1] > y0) & (dense[:, 1] < y1))
    # it goes through doors into many rooms, turns at junctions, and is deterministic in the rng
    visited = sum(np.any((dense[:, 0] > x0) & (dense[:, 0] < x1) & (dense[:, 1] > y0) & (dense[:, 1] < y1))
                  for x0, y0, x1, y1, _ in scene.regions)
    assert visited >= min(10, 0.5 * len(scene.regions))
    heading = np.arctan2(seg[:, 1], seg[:, 0])
    assert np.ptp(np.unwrap(heading)) > np.pi / 2
    np.testing.assert_array_equal(route, scene.route(np.random.default_rng(9), 60.0, clearance_m=0.5))


def test_people_walk_continuously_with_clearance(office):
    t = np.arange(0.0, 30.0, 0.1)
    P = np.stack([office.people_positions(ti) for ti in t])  # (T, P, 2)
    assert P.shape[1] == 3
    step = np.linalg.norm(np.diff(P, axis=0), axis=2)
    assert step.max() <= office.cfg.person_speed_mps[1] * 0.1 + 1e-9
    assert step.mean() > 0.05
    assert office.distance_to_obstacles(P.reshape(-1, 2)).min() >= 0.4


def test_floor_plan_segments_outline_obstacles(office):
    segs = office.floor_plan_segments()
    assert segs.shape == (4 * int(office.box_blocks.sum()), 2, 2)
    np.testing.assert_allclose(np.linalg.norm(segs[:, 1] - segs[:, 0], axis=1).min() > 0, True)


def test_cast_known_wall_depth():
    room = uniform_room((6.0, 4.0, 3.0))
    T = make_T(R_LOOK_X, np.array([1.0, 2.0, 1.5]))
    hit = cast(room, T, K, W, H, 0.0)
    wall = hit.point_w[..., 0] > 5.999
    assert wall.mean() > 0.5
    # z-depth on a fronto-parallel wall 5 m ahead is exactly 5 for every pixel that sees it
    np.testing.assert_allclose(hit.depth[wall], 5.0, rtol=1e-6)
    np.testing.assert_allclose(hit.normal_w[wall], np.tile([-1.0, 0.0, 0.0], (wall.sum(), 1)))
    rays, norm = camera_rays(K, W, H)
    np.testing.assert_allclose(hit.range_m, hit.depth * norm.reshape(H, W), rtol=1e-6)
    # the hit point lies on the pixel's ray
    pc = (hit.point_w.reshape(-1, 3) - T[:3, 3]) @ T[:3, :3]
    np.testing.assert_allclose(pc[:, :2] / pc[:, 2:], rays[:, :2], atol=1e-5)
    # centre row, centre pixel: straight ahead
    assert abs(hit.depth[23, 31] - 5.0) < 1e-5 and np.all(hit.material == room.floor_material)


@pytest.mark.parametrize("name", ["office", "corridor"])
def test_cast_matches_brute_force(name):
    scene = build_scene(name, np.random.default_rng(11))
    rng = np.random.default_rng(2)
    route = scene.route(np.random.default_rng(1), 30.0)
    for i in range(4):
        p = route[i]
        rpy = np.array([rng.normal(0, 0.1), rng.normal(0, 0.1), rng.uniform(-np.pi, np.pi)])
        T = make_T(R_from_euler(rpy) @ R_LOOK_X, np.array([p[0], p[1], 1.5]))
        hit = cast(scene, T, K, W, H, 1.0 + i)
        ref = _brute_depth(scene, T, 1.0 + i)
        rel = np.abs(hit.depth - ref) / ref
        # identical except on rare sub-pixel slivers at face boundaries (wall culling and ordering included)
        assert np.median(rel) < 1e-5
        assert np.mean(rel > 1e-3) < 0.01


def test_cast_sees_people_move():
    scene = build_scene("corridor", np.random.default_rng(4), SceneConfig(n_people=1))
    body = scene.walkers[0].body_material
    seen = 0
    for t in (3.0, 11.0, 19.0):
        p, ahead = scene.people_positions(t)[0], scene.people_positions(t + 1.5)[0]
        if np.linalg.norm(ahead - p) < 1.0:  # turning round at the end of its path
            continue
        yaw = np.arctan2(p[1] - ahead[1], p[0] - ahead[0])  # stand on its path ahead of it, look back at it
        T = make_T(R_from_euler(np.array([0.0, 0.0, yaw])) @ R_LOOK_X, np.array([ahead[0], ahead[1], 1.0]))
        h0 = cast(scene, T, K, W, H, t)
        assert (h0.material[20:28, 28:36] == body).all()
        assert (cast(scene, T, K, W, H, t + 60.0).material[20:28, 28:36] != body).any()
        seen += 1
    assert seen >= 2


def test_impossible_scene_config_names_the_field():
    from hybrid_tio.core.errors import ConfigError
    with pytest.raises(ConfigError, match=r"SceneConfig\.emissivity_glass"):
        build_scene("office", np.random.default_rng(0), SceneConfig(emissivity_glass=1.5))
    with pytest.raises(ConfigError, match=r"SceneConfig\.radiator_k"):
        build_scene("office", np.random.default_rng(0), SceneConfig(radiator_k=(330.0, 310.0)))
