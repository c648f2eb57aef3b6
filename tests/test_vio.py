"""Classical VIO: thermal 16->8 bit conversion, KLT and RANSAC known answers, and the full pipeline on
a short simulated walk (benign RGB: ATE <= 1 % of the path; a dark interval: honest ``lost``)."""
import json
import shutil
from dataclasses import replace

import cv2
import numpy as np
import pytest

from hybrid_tio.app.runner import RunOptions, run
from hybrid_tio.core.conventions import so3_exp
from hybrid_tio.core.errors import DataError, EstimationError
from hybrid_tio.core.sequence import Sequence
from hybrid_tio.core.trajectory import read_tum
from hybrid_tio.eval.metrics import evaluate
from hybrid_tio.factors import vio
from hybrid_tio.factors.baseline_config import FrontendConfig
from hybrid_tio.factors.vio_frontend import KltTracker, ransac_known_rotation, thermal_to_u8, to_gray
from hybrid_tio.sim.config import CameraRigConfig, SimConfig
from hybrid_tio.sim.simulate import simulate_sequence
from hybrid_tio.sim.textures import fbm

W, H = 96, 72
K = np.array([[70.0, 0, W / 2], [0, 70.0, H / 2], [0, 0, 1]])


def texture(seed: int = 0) -> np.ndarray:
    """A (H, W) uint8 fbm texture (the simulator's noise), for front-end known answers."""
    v, u = np.mgrid[0:H, 0:W] / 12.0
    return np.clip(128 + 110 * fbm(u, v, seed, octaves=3), 0, 255).astype(np.uint8)


def simulate(root, seed: int, duration_s: float = 15.0):
    """A short hand-held corridor walk from the project's simulator at 96x72 px."""
    cfg = SimConfig(duration_s=duration_s, seed=seed, cameras=replace(CameraRigConfig(), width=W, height=H))
    return simulate_sequence(cfg, root, progress=False)


def black_out(root, camera: str, t0_s: float, t1_s: float, seed: int = 0) -> None:
    """Replace the frames of ``camera`` in [t0, t1] (s) by sensor noise on black (a dark interval)."""
    rng = np.random.default_rng(seed)
    stream = getattr(Sequence.open(root), camera)
    for t, f in zip(stream.stamps_ns, stream.files):
        if t0_s <= t * 1e-9 <= t1_s:
            cv2.imwrite(str(f), rng.integers(0, 3, (H, W, 3), dtype=np.uint8))


def test_thermal_conversion_is_robust():
    rng = np.random.default_rng(0)
    img = (20000 + 200 * rng.random((40, 50))).astype(np.uint16)
    img[3, 4] = 60000  # a hot pixel must not squash the contrast of the rest
    out = thermal_to_u8(img, 1.0, 2.0, 4)
    assert out.dtype == np.uint8 and out.shape == img.shape
    assert np.percentile(out, 95) - np.percentile(out, 5) > 150
    np.testing.assert_array_equal(thermal_to_u8(np.full((8, 8), 1234, np.uint16), 1.0, 2.0, 4), 128)


def test_klt_follows_a_known_shift():
    img = texture()
    cfg = FrontendConfig()
    tr = KltTracker(K, cfg)
    f0 = tr.track(img)
    assert len(f0.ids) > 40 and f0.tracked == 0
    shifted = np.roll(img, (1, 2), axis=(0, 1))
    f1 = tr.track(shifted)
    common, i0, i1 = np.intersect1d(f0.ids, f1.ids, return_indices=True)
    assert len(common) > 0.7 * len(f0.ids)
    inner = (f0.pts[i0, 0] > 4) & (f0.pts[i0, 1] > 4)  # away from the wrapped border
    np.testing.assert_allclose(np.median(f1.pts[i1][inner] - f0.pts[i0][inner], axis=0), [2.0, 1.0], atol=0.1)
    assert to_gray(np.repeat(img[:, :, None], 3, 2), cfg).dtype == np.uint8


def test_the_frame_to_frame_ransac_can_be_switched_off_and_then_keeps_every_checked_track(monkeypatch):
    img = texture()
    calls = []
    for frame_ransac in (True, False):
        tr = KltTracker(K, FrontendConfig())
        tr.frame_ransac = frame_ransac
        monkeypatch.setattr(tr, "_ransac", lambda p0, p1: calls.append(len(p0)) or np.zeros(len(p0), bool))
        f0 = tr.track(img)
        f1 = tr.track(np.roll(img, (1, 2), axis=(0, 1)))
        # the stand-in RANSAC rejects everything: on, no track survives; off, it is never asked
        assert f1.tracked == 0 if frame_ransac else f1.tracked > 0.7 * len(f0.ids)
    assert len(calls) == 1


@pytest.fixture(scope="module")
def walk(tmp_path_factory):
    return simulate(tmp_path_factory.mktemp("vio") / "walk", seed=11)


def test_benign_rgb_accuracy(walk, tmp_path):
    rec = run("vio", walk, tmp_path / "out", RunOptions(camera="rgb"))
    assert rec["status"] in ("ok", "lost") and rec["lost_s"] < 2.0, rec["events"]
    m = evaluate(Sequence.open(walk).groundtruth, read_tum(tmp_path / "out" / "trajectory.tum"), max_dt=0.03)
    assert m["path_length_m"] > 8
    assert m["ate_rmse_m"] < 0.01 * m["path_length_m"], m  # measured 0.32 %


def test_dark_interval_is_reported_lost(walk, tmp_path):
    root = tmp_path / "dark"
    shutil.copytree(walk, root)
    black_out(root, "rgb", 7.0, 9.0)
    rec = run("vio", root, tmp_path / "out", RunOptions(camera="rgb"))
    assert rec["status"] == "lost"
    dark = [(a, b) for a, b in rec["lost_intervals_s"] if a < 9.0 and b > 7.0]
    assert len(dark) == 1 and 6.9 <= dark[0][0] <= 7.5 and 9.0 <= dark[0][1] <= 10.0, rec["lost_intervals_s"]
    types = [e["type"] for e in rec["events"]]
    assert "lost" in types and "recovered" in types
    m = evaluate(Sequence.open(root).groundtruth, read_tum(tmp_path / "out" / "trajectory.tum"), max_dt=0.03)
    assert m["ate_rmse_m"] < 0.03 * m["path_length_m"], m  # carried on the IMU through 2 s of darkness


def test_failed_restart_is_an_estimation_error_and_a_failed_run(walk, tmp_path, monkeypatch):
    def indeterminant(self, graph, values, stamps, remove):
        raise RuntimeError("Indeterminant linear system detected while working near variable 0")

    monkeypatch.setattr(vio.VioBackend, "_update", indeterminant)
    with pytest.raises(EstimationError, match=r"could not be restarted at t=.*Indeterminant"):
        run("vio", walk, tmp_path / "out", RunOptions(camera="rgb"))
    assert json.loads((tmp_path / "out" / "run.json").read_text())["status"] == "failed"


def test_missing_rgb_is_a_clear_error(tiny_sequence):
    with pytest.raises(DataError, match=r"rgb.*needs a rgb stream"):
        vio.estimate_vio(Sequence.open(tiny_sequence), RunOptions(camera="rgb"))


def test_two_point_ransac_rejects_outliers_and_fixed_pattern():
    rng = np.random.default_rng(3)
    P = np.c_[rng.uniform(-2, 2, (60, 2)), rng.uniform(2, 8, 60)]  # points in camera 0
    R = so3_exp(np.array([0.02, -0.05, 0.01]))  # R_c0_c1
    t = np.array([0.3, 0.05, 0.1])
    P1 = (P - t) @ R  # camera-1 coordinates: P = R P1 + t
    p0 = P @ K.T
    p0 = p0[:, :2] / p0[:, 2:]
    p1 = P1 @ K.T
    p1 = p1[:, :2] / p1[:, 2:]
    p1[:6] += rng.uniform(4, 8, (6, 2))  # KLT outliers
    p1[6:9] = p0[6:9]  # features stuck to the image while the camera turns and moves
    inl = ransac_known_rotation(p0, p1, K, R, 0.5, 100)
    np.testing.assert_array_equal(inl, np.r_[np.zeros(9, bool), np.ones(51, bool)])
    # no translation: only the rotation-compensated flow decides
    p1r = P @ R @ K.T
    p1r = p1r[:, :2] / p1r[:, 2:]
    p1r[:3] += 5.0
    inl = ransac_known_rotation(p0, p1r, K, R, 0.5, 100)
    np.testing.assert_array_equal(inl, np.r_[np.zeros(3, bool), np.ones(57, bool)])


def test_loss_monitor_state_machine():
    events = []
    m = vio.LossMonitor(2, events)
    seq = [True, False, False, True, True, True, False]
    use = [m.step(int(i * 1e8), good, "few_features") for i, good in enumerate(seq)]
    assert use == [True, False, False, False, True, True, False]
    assert m.close(int(9e8)) == [(0.1, 0.4), (0.6, 0.9)]
    assert [e.type for e in events] == ["lost", "recovered", "lost", "lost_until_end"]
