"""End-to-end simulation (hybrid_tio.sim.simulate), the suites (hybrid_tio.sim.suite) and ``hybrid-tio simulate``."""
from __future__ import annotations

import sys
from dataclasses import replace

import numpy as np
import pytest
import yaml
from click.testing import CliRunner

from hybrid_tio.app.commands.simulate import SCENARIOS as CLI_SCENARIOS
from hybrid_tio.app.commands.simulate import simulate as simulate_cmd
from hybrid_tio.core.conventions import s_to_ns, so3_exp, so3_log
from hybrid_tio.core.sequence import Sequence
from hybrid_tio.core.trajectory import interpolate_poses
from hybrid_tio.sim.config import CameraRigConfig, SimConfig
from hybrid_tio.sim.simulate import simulate_sequence
from hybrid_tio.sim.suite import plan_suite, run_suite

TINY = CameraRigConfig(width=32, height=24, thermal_rate_hz=5.0)


def _cfg(**kw) -> SimConfig:
    return SimConfig(**{"duration_s": 3.0, "seed": 11, "cameras": TINY, **kw})


@pytest.fixture(scope="module")
def handheld(tmp_path_factory):
    return Sequence.open(simulate_sequence(_cfg(time_offset_imu_s=1.5), tmp_path_factory.mktemp("hh") / "seq"))


@pytest.fixture(scope="module")
def robot(tmp_path_factory):
    return Sequence.open(simulate_sequence(_cfg(platform="robot", scenario="lab", condition="dark"),
                                           tmp_path_factory.mktemp("rb") / "seq"))


def _gyro_error_deg(seq, t0_ns, t1_ns, offset_ns):
    """Angle between the bias-corrected gyro integral over [t0, t1] (camera time) and the GT rotation."""
    imu = seq.imu.between(t0_ns + offset_ns, t1_ns + offset_ns)
    bias = np.array(seq.truth["imu"]["gyro_bias"])
    R = np.eye(3)
    for w0, w1, h in zip(imu.gyro[:-1], imu.gyro[1:], np.diff(imu.stamps_ns) / 1e9):
        R = R @ so3_exp((0.5 * (w0 + w1) - bias) * h)
    Ta, Tb = interpolate_poses(seq.groundtruth, (imu.stamps_ns[[0, -1]] - offset_ns) / 1e9)
    return float(np.rad2deg(np.linalg.norm(so3_log((Ta[:3, :3].T @ Tb[:3, :3]).T @ R))))


def test_handheld_sequence_has_all_streams(handheld):
    s = handheld
    assert s.platform == "handheld" and s.wheel is None
    assert len(s.thermal) == 16 and len(s.rgb) == 16  # 3 s at 5 Hz, both ends included
    np.testing.assert_array_equal(s.thermal.stamps_ns, s.rgb.stamps_ns)
    assert s.thermal.load(0).shape == (24, 32) and s.thermal.load(0).dtype == np.uint16
    assert s.rgb.load(3).shape == (24, 32, 3)
    assert s.foot_imu is not None and len(s.foot_imu) > 0
    np.testing.assert_allclose(np.diff(s.imu.stamps_ns), 5_000_000)
    # ground truth covers the camera span at >= 100 Hz
    gt = s.groundtruth
    assert gt.stamps_s[0] == pytest.approx(s.thermal.stamps_ns[0] / 1e9)
    assert gt.stamps_s[-1] >= s.thermal.stamps_ns[-1] / 1e9 - 1e-6
    assert np.median(np.diff(gt.stamps_s)) <= 0.01
    assert not [f for f in s.findings if f.level == "error"]
    # camera mounts: thermal looks along body +x, RGB 2.5 cm to its right (body -y)
    Tt, Tr = s.sensors.thermal.T_body_sensor, s.sensors.rgb.T_body_sensor
    np.testing.assert_allclose(Tt[:3, 2], [1, 0, 0])
    np.testing.assert_allclose(Tr[:3, 3] - Tt[:3, 3], [0, -0.025, 0], atol=1e-12)


def test_time_offset_applied_exactly_and_imu_covers_cameras(handheld):
    s, truth = handheld, handheld.truth
    assert truth["time_offset_imu_s"] == 1.5
    off = s_to_ns(1.5)
    assert (s.imu.stamps_ns[0] - off) % 5_000_000 == 0  # recorded = true grid + offset, to the ns
    assert s.imu.stamps_ns[0] <= s.thermal.stamps_ns[0] and s.imu.stamps_ns[-1] >= s.thermal.stamps_ns[-1]
    # the IMU agrees with the GT once the offset is removed: bias-corrected gyro integral = GT rotation
    t0, t1 = int(s.thermal.stamps_ns[0]), int(s.thermal.stamps_ns[-1])
    assert _gyro_error_deg(s, t0, t1, off) < 0.1 < _gyro_error_deg(s, t0, t1, 0)
    stance = np.loadtxt(s.root / "truth" / "stance.csv", delimiter=",", dtype=np.int64, ndmin=2)
    assert stance.shape[1] == 2 and np.all(stance[:, 1] > stance[:, 0])
    assert stance[0, 0] == off  # the first stance starts at true time 0, stamped in recorded foot-IMU time


def test_truth_records(handheld, robot):
    t = handheld.truth
    for key in ("time_offset_imu_s", "nuc_freezes", "imu", "smoke_density_per_m", "stationary", "scenario", "seed",
                "condition", "files"):
        assert key in t
    assert len(t["imu"]["gyro_bias"]) == 3 and len(t["foot_imu"]["accel_bias"]) == 3
    bias = np.loadtxt(handheld.root / t["imu"]["file"], delimiter=",")
    np.testing.assert_allclose(bias[0, 1:4], t["imu"]["gyro_bias"], rtol=1e-6)
    for f in t["files"].values():
        assert (handheld.root / f).is_file()
    assert t["stationary"] and t["stationary"][0][1] > t["stationary"][0][0]
    assert robot.truth["wheel"]["speed_scale"] > 0 and robot.truth["condition"] == "dark"
    assert "misaligned" in handheld.tags and "misaligned" not in robot.tags


def test_robot_sequence_has_wheel_and_is_planar(robot):
    s = robot
    assert s.platform == "robot" and s.foot_imu is None and s.wheel is not None
    z = s.groundtruth.positions[:, 2]
    np.testing.assert_allclose(z, 0.3, atol=1e-4)  # chassis vibration: micrometres
    Tt, Tr = s.sensors.thermal.T_body_sensor, s.sensors.rgb.T_body_sensor
    assert np.linalg.norm(Tr[:3, 3] - Tt[:3, 3]) == pytest.approx(0.11)
    np.testing.assert_allclose(np.diff(s.wheel.stamps_ns), 20_000_000)


def test_deterministic_under_seed(tmp_path):
    a = simulate_sequence(_cfg(duration_s=1.0), tmp_path / "a")
    b = simulate_sequence(_cfg(duration_s=1.0), tmp_path / "b")
    c = simulate_sequence(_cfg(duration_s=1.0, seed=12), tmp_path / "c")
    for rel in ("imu/data.csv", "foot_imu/data.csv", "groundtruth.tum", "thermal/data.csv"):
        assert (a / rel).read_bytes() == (b / rel).read_bytes()
    sa, sb = Sequence.open(a), Sequence.open(b)
    assert np.array_equal(sa.thermal.load(2), sb.thermal.load(2)) and np.array_equal(sa.rgb.load(2), sb.rgb.load(2))
    assert (a / "imu/data.csv").read_bytes() != (c / "imu/data.csv").read_bytes()


def test_paper_suite_plan_counts_and_splits():
    entries = plan_suite("paper")
    hh = [e for e in entries if e.config.platform == "handheld"]
    rb = [e for e in entries if e.config.platform == "robot"]
    assert len(hh) == 19 and len({e.building for e in hh}) == 5
    assert len(rb) == 30 and len({e.building for e in rb}) == 3
    assert sum(e.split == "test" for e in hh) == 6 and sum(e.split != "test" for e in hh) == 13
    assert sum(e.split == "test" for e in rb) == 7 and sum(e.split != "test" for e in rb) == 23
    assert {e.split for e in entries} == {"train", "validation", "test"}
    test_hh = {e.mirrors: e for e in hh if e.split == "test"}
    assert {"Corridor 1", "Corridor 2", "Large Office*", "Library 1*", "Library 2*"} <= set(test_hh)
    for name, e in test_hh.items():
        assert (1.0 <= e.config.time_offset_imu_s <= 2.0) == name.endswith("*")
    assert [e.config.condition for e in hh if e.split == "test" and e.config.condition == "smoke"] == ["smoke"]
    lab = sorted((e.mirrors, e.config.condition) for e in rb if e.split == "test" and e.config.scenario == "lab")
    assert [c for _, c in lab] == ["benign", "benign", "poor", "dark"]
    assert all(60.0 <= e.config.duration_s <= 120.0 for e in entries)
    assert len({e.config.seed for e in entries}) == 49 and len({e.name for e in entries}) == 49
    assert [e.config.seed for e in plan_suite("paper")] == [e.config.seed for e in entries]  # fixed seeds


def test_mini_suite_runs_resumes_and_writes_manifest(tmp_path):
    rig = CameraRigConfig(width=16, height=12, thermal_rate_hz=4.0)
    path = run_suite("smoke-mini", tmp_path, rig=rig, duration_scale=0.25, workers=2, progress=False)  # in 2 processes
    man = yaml.safe_load(path.read_text())
    assert len(man["sequences"]) == 4 and sum(len(v) for v in man["splits"].values()) == 4
    for e in man["sequences"]:
        assert Sequence.open(tmp_path / e["path"]).name == e["name"]
    done = tmp_path / man["sequences"][0]["path"] / "sequence.yaml"
    half = tmp_path / man["sequences"][1]["path"] / "sequence.yaml"
    stamp = done.stat().st_mtime_ns
    half.unlink()  # a half-written sequence: redone; a finished one: skipped
    run_suite("smoke-mini", tmp_path, rig=rig, duration_scale=0.25, workers=1, progress=False)
    assert done.stat().st_mtime_ns == stamp and half.is_file()


def test_cli_simulate_writes_a_sequence(tmp_path):
    out = tmp_path / "cli"
    res = CliRunner().invoke(simulate_cmd, ["--scenario", "office", "--platform", "robot", "--duration", "1",
                                            "--seed", "3", "--size", "16x12", "--thermal-rate", "4",
                                            "--time-offset", "1.2", "--out", str(out)])
    assert res.exit_code == 0, res.output
    s = Sequence.open(out)
    assert s.thermal.load(0).shape == (12, 16) and len(s.thermal) == 5 and s.truth["time_offset_imu_s"] == 1.2
    assert s.meta["simulator"]["config"]["scenario"] == "office"
    bad = CliRunner().invoke(simulate_cmd, ["--size", "16by12", "--out", str(tmp_path / "x")])
    assert bad.exit_code != 0 and "WxH" in bad.output


def test_config_round_trips_through_yaml(tmp_path):
    from hybrid_tio.core.config_tree import config_hash, load_yaml, save_yaml

    cfg = replace(_cfg(), cameras=replace(TINY, rgb_every=2))
    save_yaml(tmp_path / "c.yaml", cfg)
    back = load_yaml(tmp_path / "c.yaml", SimConfig)
    assert config_hash(back) == config_hash(cfg) and back.cameras.rgb_every == 2


def test_paper_plus_suite_is_paper_plus_hand_held_training_walks():
    paper, plus = plan_suite("paper"), plan_suite("paper-plus")
    assert plus[:len(paper)] == paper  # the paper suite unchanged: seeds, durations, splits, offsets
    extra = plus[len(paper):]
    assert len(extra) == 12 and {e.split for e in extra} == {"train"}
    assert {e.config.platform for e in extra} == {"handheld"}
    assert len({e.name for e in plus}) == len(plus) and len({e.config.seed for e in plus}) == len(plus)
    assert sum(e.config.time_offset_imu_s > 0 for e in extra) == 3
    assert all(1.0 <= e.config.time_offset_imu_s <= 2.0 for e in extra if e.config.time_offset_imu_s > 0)
    assert [e.config.condition for e in extra].count("smoke") == 1
    assert {e.config.scenario for e in extra} == {e.config.scenario for e in paper
                                                  if e.split == "train" and e.config.platform == "handheld"}


def test_cli_suite_choices_are_the_planned_suites():
    from hybrid_tio.sim.suite import SUITES

    suite_option = next(p for p in simulate_cmd.params if p.name == "suite")
    assert tuple(suite_option.type.choices) == SUITES


def test_cli_scenarios_match_the_scene_module_and_suite_rejects_sequence_options(tmp_path):
    from hybrid_tio.sim.scene import SCENARIOS as SCENE_SCENARIOS

    assert CLI_SCENARIOS == SCENE_SCENARIOS
    res = CliRunner().invoke(simulate_cmd, ["--suite", "smoke-mini", "--seed", "3", "--out", str(tmp_path)])
    assert res.exit_code != 0 and "--seed" in res.output


def test_scene_for_rebuilds_the_simulated_scene(handheld):
    from hybrid_tio.core.config_tree import from_dict
    from hybrid_tio.sim.simulate import scene_for

    cfg = from_dict(SimConfig, handheld.meta["simulator"]["config"])
    plan = scene_for(cfg).floor_plan_segments()
    assert np.array_equal(plan, scene_for(_cfg(time_offset_imu_s=1.5)).floor_plan_segments()) and len(plan) > 4
    # the ground truth stays clear of the walls it was planned around
    assert scene_for(cfg).distance_to_obstacles(handheld.groundtruth.positions[:, :2]).min() > 0.3


def test_bad_configs_are_rejected_with_the_field_named(tmp_path):
    from hybrid_tio.core.errors import ConfigError

    with pytest.raises(ConfigError, match="duration_s"):
        simulate_sequence(_cfg(duration_s=0.0), tmp_path / "a")
    with pytest.raises(ConfigError, match="rgb_every"):
        simulate_sequence(_cfg(cameras=replace(TINY, rgb_every=0)), tmp_path / "b")
    with pytest.raises(ConfigError, match="imu_rate_hz"):
        simulate_sequence(_cfg(imu_rate_hz=-1.0), tmp_path / "c")
    (tmp_path / "bad.yaml").write_text("walker:\n  cruise_speed: 1.0\n")
    res = CliRunner().invoke(simulate_cmd, ["--config", str(tmp_path / "bad.yaml"), "--out", str(tmp_path / "d")])
    assert res.exit_code != 0 and "cruise_speed" in str(res.exception)


def test_negative_time_offset_keeps_stamps_positive_and_covers_cameras(tmp_path):
    s = Sequence.open(simulate_sequence(_cfg(duration_s=1.0, time_offset_imu_s=-1.25,
                                             cameras=replace(TINY, write_rgb=False)), tmp_path / "n"))
    assert s.rgb is None and s.sensors.rgb is None
    assert s.imu.stamps_ns[0] >= 0 and s.foot_imu.stamps_ns[0] >= 0
    assert s.imu.stamps_ns[0] <= s.thermal.stamps_ns[0] and s.imu.stamps_ns[-1] >= s.thermal.stamps_ns[-1]
    assert (s.imu.stamps_ns[0] - s_to_ns(-1.25)) % 5_000_000 == 0


def test_camera_chains_in_threads_write_the_same_files_as_in_processes(tmp_path, monkeypatch):
    from hybrid_tio.sim import simulate as sim_mod

    cfg = _cfg(duration_s=1.0)
    monkeypatch.setattr(sim_mod, "chains_in_processes", lambda: True)
    simulate_sequence(cfg, tmp_path / "procs")
    monkeypatch.setattr(sim_mod, "chains_in_processes", lambda: False)
    simulate_sequence(cfg, tmp_path / "threads")
    files = sorted(p.relative_to(tmp_path / "procs") for p in (tmp_path / "procs").rglob("*") if p.is_file())
    assert len(files) > 20
    for rel in files:
        assert (tmp_path / "procs" / rel).read_bytes() == (tmp_path / "threads" / rel).read_bytes(), rel


def test_a_failing_camera_chain_is_an_error_naming_it_and_leaves_no_sequence_yaml(tmp_path, monkeypatch):
    from hybrid_tio.sim import simulate as sim_mod

    def broken(self, *a, **k):
        raise ValueError("lens fell off")

    monkeypatch.setattr(sim_mod.RgbCamera, "render", broken)
    with pytest.raises(RuntimeError, match=r"rgb camera chain failed(.|\n)*lens fell off"):
        simulate_sequence(_cfg(duration_s=1.0), tmp_path / "seq")
    assert not (tmp_path / "seq" / "sequence.yaml").exists()


def test_ctrl_c_stops_simulate_at_once_leaving_the_folder_unfinished(tmp_path):
    """Ctrl-C reaches the whole foreground process group (the CLI and its camera-chain children)."""
    import os
    import signal
    import subprocess
    import sys
    import time

    out = tmp_path / "seq"
    cmd = [sys.executable, "-m", "hybrid_tio.app.cli", "simulate", "--duration", "60", "--out", str(out)]
    # a child inherits an ignored SIGINT (a shell's background job; here, whatever an earlier test left in this
    # process), and Python then installs no handler: start it as a terminal would, with SIGINT at its default
    inherited = signal.getsignal(signal.SIGINT)
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    frames = out / "thermal" / "data"
    deadline = time.monotonic() + 120.0
    while not (frames.is_dir() and len(list(frames.glob("*.png"))) >= 3):
        assert proc.poll() is None and time.monotonic() < deadline, "simulate did not start rendering"
        time.sleep(0.05)
    at_signal = len(list(frames.glob("*.png")))
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    # stopped at once, measured in frames rather than seconds (a loaded machine stretches both alike): a chain
    # may finish the frames in flight, not the 60 s; wall time was 0.3 s at load 17 alone, 7.6 s in a full suite
    # run after the Ray tests
    assert len(list(frames.glob("*.png"))) - at_signal <= 30, f"SIGINT in the test process: {inherited}"
    assert proc.returncode == 130
    assert f"interrupted: {out} is left unfinished (no sequence.yaml)" in err and "Traceback" not in err
    assert not (out / "sequence.yaml").exists()
    assert len(list(frames.glob("*.png"))) < 900  # 60 s at 15 Hz is 901 frames


def test_foot_imu_can_run_on_its_own_clock(tmp_path):
    cams = replace(TINY, write_rgb=False)
    same = Sequence.open(simulate_sequence(_cfg(duration_s=2.0, time_offset_imu_s=1.0, cameras=cams), tmp_path / "a"))
    own = Sequence.open(simulate_sequence(_cfg(duration_s=2.0, time_offset_imu_s=1.0, foot_imu_time_offset_s=0.4,
                                               cameras=cams), tmp_path / "b"))
    assert same.truth["foot_imu"]["time_offset_s"] == 1.0 and own.truth["foot_imu"]["time_offset_s"] == 0.4
    # the same samples, recorded 0.6 s earlier on the foot's clock; the body IMU is untouched
    np.testing.assert_array_equal(same.foot_imu.stamps_ns - own.foot_imu.stamps_ns, 600_000_000)
    np.testing.assert_array_equal(same.foot_imu.gyro, own.foot_imu.gyro)
    np.testing.assert_array_equal(same.imu.stamps_ns, own.imu.stamps_ns)
    stance = [np.loadtxt(s.root / "truth" / "stance.csv", delimiter=",", dtype=np.int64, ndmin=2) for s in (same, own)]
    np.testing.assert_array_equal(stance[0] - stance[1], 600_000_000)
    assert "misaligned" in own.tags


def test_frames_are_written_losslessly(tmp_path):
    """The writer's fast PNG settings (Huffman only, fixed row filter) still decode bit-identically."""
    import cv2

    from hybrid_tio.core.writer import SequenceWriter

    rng = np.random.default_rng(0)
    ramp = np.add.outer(np.arange(96), np.arange(128)).astype(np.uint16) * 130
    thermal = [rng.integers(0, 2**14, (96, 128), dtype=np.uint16), ramp, np.full((96, 128), 16383, np.uint16)]
    rgb = [rng.integers(0, 256, (96, 128, 3), dtype=np.uint8), np.dstack([(ramp // 64).astype(np.uint8)] * 3)]
    w = SequenceWriter(tmp_path / "s", name="s", platform="handheld", sensors=None)
    for i, im in enumerate(thermal):
        w.add_frame("thermal", i, im)
    for i, im in enumerate(rgb):
        w.add_frame("rgb", i, im)
    for i, im in enumerate(thermal):
        back = cv2.imread(str(tmp_path / "s" / "thermal" / "data" / f"{i}.png"), cv2.IMREAD_UNCHANGED)
        assert back.dtype == np.uint16 and np.array_equal(back, im)
    for i, im in enumerate(rgb):
        back = cv2.imread(str(tmp_path / "s" / "rgb" / "data" / f"{i}.png"), cv2.IMREAD_UNCHANGED)
        assert np.array_equal(back[..., ::-1], im)  # stored BGR


def test_chains_fork_only_from_a_single_threaded_process():
    import threading

    from hybrid_tio.sim import simulate as sim_mod

    single = threading.active_count() == 1
    assert sim_mod.chains_in_processes() == single
    stop = threading.Event()
    helper = threading.Thread(target=stop.wait, daemon=True)
    helper.start()
    try:
        assert not sim_mod.chains_in_processes()
    finally:
        stop.set()
        helper.join()


@pytest.mark.skipif(sys.platform != "linux", reason="pipe buffer sizes (fcntl F_GETPIPE_SZ) exist only on Linux; "
                    "elsewhere _widen keeps the default and there is nothing to measure")
def test_chain_pipes_hold_many_frames_on_linux():
    import fcntl
    import multiprocessing as mp

    from hybrid_tio.sim import simulate as sim_mod

    recv, send = mp.Pipe(duplex=False)
    before = fcntl.fcntl(send.fileno(), fcntl.F_GETPIPE_SZ)
    sim_mod._widen(send)
    after = fcntl.fcntl(send.fileno(), fcntl.F_GETPIPE_SZ)
    recv.close()
    send.close()
    assert before < after <= sim_mod.PIPE_BYTES and after >= 25 * 96 * 128 * 3  # 25 compact RGB frames


def test_simulate_leaves_no_thread_behind(tmp_path):
    """A later sequence in the same process may fork its chains again (a tqdm object, even disabled, would leave
    tqdm's monitor thread running)."""
    import threading

    before = {t.ident for t in threading.enumerate()}
    simulate_sequence(_cfg(duration_s=1.0), tmp_path / "a", progress=False)
    assert {t.ident for t in threading.enumerate()} == before
