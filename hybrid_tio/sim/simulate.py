"""Simulate one sequence: scene -> route -> platform motion -> cameras, IMUs, wheel -> sequence folder.

``simulate_sequence(cfg, out) -> Path`` streams frames to disk through ``SequenceWriter`` (memory stays
bounded) and writes ``sequence.yaml`` last. Clocks: the camera clock is the true time; the trajectory
starts at t = 0 s and the first camera frame is at ``t_cam0 = max |offset| + imu_margin_s``; recorded body-IMU
stamps = true time + ``time_offset_imu_s``, recorded foot-IMU stamps = true time + ``foot_imu_time_offset_s``
(default: the body IMU's), and both cover the camera span.

Ground truth and truth files (every time below is in seconds or ns of the *camera* clock unless said):

* ``groundtruth.tum``: ``T_world_body`` of the body (= body IMU) frame at ``groundtruth_rate_hz`` over the camera
  span.
* ``truth/imu_bias.csv``: ``#timestamp [ns],bg_x [rad s^-1],bg_y,bg_z,ba_x [m s^-2],ba_y,ba_z``, the body IMU's true
  bias random walk at 10 Hz, stamped in *recorded IMU* time.
* ``truth/foot_imu_bias.csv`` (hand-held): the same for the foot IMU, in recorded foot-IMU time.
* ``truth/stance.csv`` (hand-held): ``#t_start [ns],t_end [ns]`` foot stance (zero-velocity) intervals in recorded
  foot-IMU time.
* ``truth/foot_groundtruth.tum`` (hand-held): ``T_world_foot`` (foot IMU frame) at ``groundtruth_rate_hz`` over the
  camera span.
* ``truth/wheel_slip.csv`` (robot): ``#t_start [ns],t_end [ns]`` wheel slip events, camera (= wheel) clock.

``truth`` in ``sequence.yaml``: ``time_offset_imu_s``; ``nuc_freezes`` [[t0_s, t1_s]] (camera clock);
``imu`` / ``foot_imu``: initial ``gyro_bias`` (rad s^-1), ``accel_bias`` (m s^-2) and the bias file, and for
``foot_imu`` its ``time_offset_s`` (recorded foot-IMU stamp - true time); ``smoke_density_per_m``; ``stationary``
[[t0_s, t1_s]] body at rest (camera clock); ``scenario``, ``seed``, ``condition``, ``platform``;
``path_length_m``; ``wheel`` scale errors (robot); ``files`` (the list above).
"""
from __future__ import annotations

import contextlib
import multiprocessing as mp
import shutil
import signal
import sys
import threading
import traceback
from dataclasses import dataclass, replace
from multiprocessing.connection import Connection, wait
from pathlib import Path

import numpy as np
from tqdm import tqdm

from hybrid_tio.core import atomic
from hybrid_tio.core.config_tree import config_hash, to_dict
from hybrid_tio.core.conventions import make_T, s_to_ns
from hybrid_tio.core.sensors import CameraSensor, Sensors
from hybrid_tio.core.trajectory import Trajectory, write_tum
from hybrid_tio.core.writer import SequenceWriter
from hybrid_tio.sim.config import R_BODY_CAM, SimConfig
from hybrid_tio.sim.foot import simulate_gait
from hybrid_tio.sim.inertial import (
    ImuConfig,
    ImuSamples,
    imu_from_trajectory,
    imu_sensor,
)
from hybrid_tio.sim.motion import (
    Motion,
    SmoothTrajectory,
    generate_robot,
    generate_walker,
    stationary_intervals,
)
from hybrid_tio.sim.raycast import cast
from hybrid_tio.sim.rgb_camera import RgbCamera
from hybrid_tio.sim.scene import Scene, build_scene
from hybrid_tio.sim.thermal_camera import ThermalCamera
from hybrid_tio.sim.wheel import wheel_from_trajectory, wheel_sensor

STREAM_DIRS = ("thermal", "rgb", "imu", "foot_imu", "wheel", "truth")
"""Sub-folders a previous (possibly half-written) run may have left; removed before writing."""
BIAS_RATE_HZ = 10.0
"""Rate of the bias truth files, Hz."""

# Independent random streams, so that e.g. changing the RGB model leaves the IMU noise unchanged.
_STREAMS = {"scene": 0, "route": 1, "motion": 2, "thermal": 3, "rgb": 4, "imu": 5, "gait": 6, "foot_imu": 7, "wheel": 8}


def _rng(cfg: SimConfig, part: str) -> np.random.Generator:
    return np.random.default_rng([cfg.seed, _STREAMS[part]])


def scene_for(cfg: SimConfig) -> Scene:
    """The scene ``simulate_sequence(cfg, ...)`` renders (e.g. for floor-plan plots of a simulated sequence)."""
    return build_scene(cfg.scenario, _rng(cfg, "scene"), cfg.scene)


def camera_sensors(cfg: SimConfig) -> tuple[CameraSensor, CameraSensor]:
    """Thermal and RGB ``CameraSensor`` (radiometry unset) for ``cfg``: intrinsics from the HFOV, mounts from the
    platform."""
    rig = cfg.cameras
    handheld = cfg.platform == "handheld"
    lever = np.array(rig.handheld_lever_arm_m if handheld else rig.robot_lever_arm_m)
    baseline = rig.handheld_rgb_baseline_m if handheld else rig.robot_rgb_baseline_m

    def cam(w: int, h: int, hfov: float, p: np.ndarray) -> CameraSensor:
        f = float(0.5 * w / np.tan(np.deg2rad(hfov) / 2))
        return CameraSensor(rate_hz=rig.thermal_rate_hz, width=w, height=h, intrinsics=[f, f, (w - 1) / 2, (h - 1) / 2],
                            T_body_sensor=make_T(R_BODY_CAM, p))

    thermal = cam(rig.width, rig.height, rig.thermal_hfov_deg, lever)
    rgb = cam(rig.rgb_width or rig.width, rig.rgb_height or rig.height, rig.rgb_hfov_deg,
              lever + R_BODY_CAM @ [baseline, 0.0, 0.0])
    rgb.rate_hz = rig.thermal_rate_hz / rig.rgb_every
    return thermal, rgb


def _motion(cfg: SimConfig, scene: Scene, total_s: float, t_cam0: float) -> Motion:
    """Platform motion from t = 0 to ``total_s``; its start hold counts from the first camera frame ``t_cam0``."""
    fast = max(cfg.walker.cruise_speed_mps) if cfg.platform == "handheld" else max(cfg.robot.speed_mps)
    route = scene.route(_rng(cfg, "route"), length_m=1.2 * fast * total_s + 10.0, clearance_m=cfg.route_clearance_m)
    if cfg.platform == "handheld":
        walker = replace(cfg.walker, start_hold_s=t_cam0 + cfg.walker.start_hold_s)
        return generate_walker(route, total_s, walker, _rng(cfg, "motion"))
    return generate_robot(route, total_s, replace(cfg.robot, start_hold_s=t_cam0 + cfg.robot.start_hold_s),
                          _rng(cfg, "motion"))


def _bias_csv(path: Path, imu: ImuSamples, offset_ns: int) -> None:
    step = max(int(round((len(imu.t_s) - 1) / (imu.t_s[-1] - imu.t_s[0]) / BIAS_RATE_HZ)), 1)
    idx = np.arange(0, len(imu.t_s), step)
    rows = ["#timestamp [ns],bg_x [rad s^-1],bg_y [rad s^-1],bg_z [rad s^-1],ba_x [m s^-2],ba_y [m s^-2],ba_z [m s^-2]"]
    for t, g, a in zip(s_to_ns(imu.t_s[idx]) + offset_ns, imu.gyro_bias[idx], imu.accel_bias[idx]):
        rows.append(f"{t}," + ",".join(f"{x:.9g}" for x in (*g, *a)))
    atomic.write_text(path, "\n".join(rows) + "\n")


def _intervals_csv(path: Path, intervals: list[tuple[float, float]], offset_ns: int) -> None:
    rows = ["#t_start [ns],t_end [ns]"] + [f"{s_to_ns(a) + offset_ns},{s_to_ns(b) + offset_ns}" for a, b in intervals]
    atomic.write_text(path, "\n".join(rows) + "\n")


def _clean(out: Path) -> None:
    """Remove what an earlier run may have left in ``out`` (only the sequence's own entries)."""
    for d in STREAM_DIRS:
        if (out / d).is_dir():
            shutil.rmtree(out / d)
    for f in ("sequence.yaml", "groundtruth.tum"):
        (out / f).unlink(missing_ok=True)


@dataclass
class _Clock:
    """Time layout of one sequence (s on the true = camera clock, starting at the trajectory start)."""

    offset_ns: int
    """Recorded body-IMU stamp - true time, ns."""
    foot_offset_ns: int
    """Recorded foot-IMU stamp - true time, ns."""
    t_cam0: float
    """First camera frame, s."""
    total: float
    """Trajectory length, s."""
    t_frames: np.ndarray
    """Thermal frame times, s."""

    @classmethod
    def of(cls, cfg: SimConfig) -> _Clock:
        foot = cfg.foot_clock_offset_s()
        t_cam0 = max(abs(cfg.time_offset_imu_s), abs(foot)) + cfg.imu_margin_s
        n = int(np.floor(cfg.duration_s * cfg.cameras.thermal_rate_hz + 1e-9)) + 1
        return cls(s_to_ns(cfg.time_offset_imu_s), s_to_ns(foot), t_cam0, cfg.duration_s + 2 * t_cam0,
                   t_cam0 + np.arange(n) / cfg.cameras.thermal_rate_hz)

    def span_grid(self, rate_hz: float) -> np.ndarray:
        """Times (s) at ``rate_hz`` from the first camera frame, ending exactly at the last one (so that
        every frame has ground truth around it)."""
        t = np.arange(self.t_frames[0], self.t_frames[-1] + 1e-9, 1.0 / rate_hz)
        return t if self.t_frames[-1] - t[-1] < 1e-9 else np.append(t, self.t_frames[-1])

    def in_span(self, intervals) -> list[list[float]]:
        """``[(a, b)]`` clipped to the camera span (intervals outside it dropped)."""
        lo, hi = float(self.t_frames[0]), float(self.t_frames[-1])
        return [[max(float(a), lo), min(float(b), hi)] for a, b in intervals if b > lo and a < hi]


def _chain(conn: Connection, stop, scene: Scene, T_world_body: np.ndarray, t_frames: np.ndarray, stamps: np.ndarray,
           sensor: CameraSensor, render, every: int, in_process: bool) -> None:
    """One camera chain, in time order (the cameras keep state): cast, render and send ``(stamp_ns, image)`` per frame,
    then ``None``; on an error its traceback text. A chain thread stops between frames once ``stop`` is set."""
    if in_process:
        signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C reaches the whole process group: the parent stops us
    try:
        for i in range(0, len(stamps), every):
            if stop.is_set():
                return
            t = float(t_frames[i])
            hit = cast(scene, T_world_body[i] @ sensor.T_body_sensor, sensor.K, sensor.width, sensor.height, t)
            conn.send((int(stamps[i]), render(t, hit)))
        conn.send(None)
    except (BrokenPipeError, EOFError):  # the parent stopped listening
        pass
    except Exception:  # relayed: the parent raises it with this traceback
        with contextlib.suppress(OSError):
            conn.send(traceback.format_exc())
    finally:
        conn.close()


PIPE_BYTES = 1 << 20
"""Pipe buffer asked for per camera chain (Linux' default maximum): about 30 compact frames, so that a chain does not
wait for this process to be scheduled at every frame on a loaded machine (the default 64 KiB holds two)."""


def _widen(conn: Connection) -> None:
    """Ask for a ``PIPE_BYTES`` pipe buffer where the system offers it (Linux); else keep the default."""
    try:
        import fcntl
    except ImportError:  # not POSIX: the chains run in threads there anyway
        return
    if hasattr(fcntl, "F_SETPIPE_SZ"):
        with contextlib.suppress(OSError):
            fcntl.fcntl(conn.fileno(), fcntl.F_SETPIPE_SZ, PIPE_BYTES)


def chains_in_processes() -> bool:
    """Camera chains in forked processes where that is safe; in threads where ``fork`` does not exist, inside
    daemonic pool workers (which may not have children) and in a process already running other threads (a fork
    copies only the calling thread, and with it any lock another thread held)."""
    return ("fork" in mp.get_all_start_methods() and not mp.current_process().daemon
            and threading.active_count() == 1)


def _render_frames(writer: SequenceWriter, scene: Scene, body: SmoothTrajectory, clock: _Clock, cameras: list,
                   progress: bool | None, desc: str) -> None:
    """Cast, render and write every camera's frames. ``cameras``: [(stream, sensor, render(t, hit), every)].

    Each camera chain runs in its own forked process (threads where ``chains_in_processes`` says no): the chains are
    mostly short numpy calls, which in threads queue for the GIL. A chain sends its frames through a pipe, whose
    buffer (``PIPE_BYTES``) bounds the frames in flight; this process encodes and writes them. Each camera has its own
    random stream, so the output does not depend on timing. Ctrl-C or an error stops the chains at once (threads:
    after their frame), and the folder stays unfinished (no ``sequence.yaml``).
    """
    stamps = s_to_ns(clock.t_frames)
    T_wb = body.poses(clock.t_frames)
    in_process = chains_in_processes()
    ctx = mp.get_context("fork") if in_process else None
    stop = threading.Event()  # stops chain threads; chain processes are terminated
    streams: dict[Connection, str] = {}
    workers: list = []
    try:
        for stream, sensor, render, every in cameras:
            recv, send = mp.Pipe(duplex=False)
            _widen(send)
            args = (send, stop, scene, T_wb, clock.t_frames, stamps, sensor, render, every, in_process)
            worker = (ctx.Process(target=_chain, args=args, daemon=True) if in_process
                      else threading.Thread(target=_chain, args=args, daemon=True))
            worker.start()
            if in_process:
                send.close()  # the child holds its own copy: EOF here once it exits
            workers.append(worker)
            streams[recv] = stream
        # no tqdm object unless shown: even a disabled one starts tqdm's monitor thread, after which this process
        # would no longer fork its chains (chains_in_processes)
        show = sys.stderr.isatty() if progress is None else progress
        with tqdm(total=len(stamps), desc=desc, unit="frame", leave=False) if show else contextlib.nullcontext() as bar:
            while streams:
                for conn in wait(list(streams), timeout=0.5):
                    stream = streams[conn]
                    try:
                        msg = conn.recv()
                    except EOFError:
                        raise RuntimeError(f"the {stream} camera chain ended without finishing") from None
                    if msg is None:
                        del streams[conn]
                        conn.close()
                    elif isinstance(msg, str):
                        raise RuntimeError(f"the {stream} camera chain failed:\n{msg}")
                    else:
                        writer.add_frame(stream, *msg)
                        if stream == "thermal" and bar is not None:
                            bar.update()
    finally:  # done, interrupted or failed: stop every chain now (a process holds nothing this one needs)
        stop.set()
        for conn in streams:
            conn.close()  # a chain thread blocked on a full pipe gets BrokenPipeError
        for worker in workers:
            if in_process:
                worker.terminate()
            worker.join()


def _write_imu(writer: SequenceWriter, stream: str, traj: SmoothTrajectory, imu_cfg: ImuConfig, rate_hz: float,
               clock: _Clock, offset_ns: int, rng: np.random.Generator) -> tuple[ImuSamples, dict]:
    """Synthesise and write one IMU stream (recorded stamp = true time + ``offset_ns``) and its bias truth file;
    returns the samples and its truth entry."""
    t_ns = np.arange(0, s_to_ns(clock.total), s_to_ns(1.0 / rate_hz), dtype=np.int64)
    t_ns = t_ns[t_ns + offset_ns >= 0]  # recorded stamps stay >= 0; the camera span stays covered
    imu = imu_from_trajectory(traj, t_ns / 1e9, imu_cfg, rng)
    writer.write_imu(stream, t_ns + offset_ns, imu.gyro, imu.accel)
    rel = f"truth/{stream}_bias.csv"
    _bias_csv(writer.root / rel, imu, offset_ns)
    return imu, {"gyro_bias": imu.gyro_bias[0].tolist(), "accel_bias": imu.accel_bias[0].tolist(), "file": rel}


def simulate_sequence(cfg: SimConfig, out: str | Path, *, progress: bool | None = None) -> Path:
    """Simulate ``cfg`` into the folder ``out`` (created; earlier sequence contents replaced). Returns ``out``.

    Raises ``ConfigError`` for an impossible config (``SimConfig.check``).

    ``progress``: tqdm bar; None = only on a terminal.
    """
    cfg.check()
    out = Path(out)
    _clean(out)
    clock = _Clock.of(cfg)
    handheld = cfg.platform == "handheld"
    scene = scene_for(cfg)
    motion = _motion(cfg, scene, clock.total, clock.t_cam0)
    smoke = cfg.smoke_density_per_m if cfg.condition == "smoke" else 0.0

    thermal_s, rgb_s = camera_sensors(cfg)
    thermal_cam = ThermalCamera(cfg.thermal, thermal_s, _rng(cfg, "thermal"), clock.total)
    thermal_s.radiometry = thermal_cam.radiometry()
    def thermal_rotation(t_s: np.ndarray) -> np.ndarray:  # R_world_cam within a frame, for the bolometer lag's smear
        return (motion.body.poses(t_s) @ thermal_s.T_body_sensor)[:, :3, :3]

    cameras = [("thermal", thermal_s, lambda t, hit: thermal_cam.render(t, hit, scene, smoke, thermal_rotation), 1)]
    if cfg.cameras.write_rgb:
        lighting = "benign" if cfg.condition == "smoke" else cfg.condition  # smoke is the extinction, not a lighting
        rgb_cam = RgbCamera(cfg.rgb, rgb_s, _rng(cfg, "rgb"), lighting, smoke)
        cameras.append(("rgb", rgb_s, lambda t, hit: rgb_cam.render(t, hit, scene), cfg.cameras.rgb_every))
    wheel_s = None
    if not handheld:
        wheel_s = wheel_sensor(cfg.wheel, cfg.wheel_rate_hz)
        wheel_s.T_body_sensor = make_T(np.eye(3), [0.0, 0.0, -cfg.robot.height_m])  # the base, below the rig
    sensors = Sensors(thermal=thermal_s, imu=imu_sensor(cfg.imu, cfg.imu_rate_hz),
                      rgb=rgb_s if cfg.cameras.write_rgb else None,
                      foot_imu=imu_sensor(cfg.foot_imu, cfg.foot_imu_rate_hz) if handheld else None, wheel=wheel_s)
    writer = SequenceWriter(out, name=cfg.sequence_name(), platform=cfg.platform, sensors=sensors)
    try:
        _render_frames(writer, scene, motion.body, clock, cameras, progress, cfg.sequence_name())
    except KeyboardInterrupt:
        print(f"interrupted: {out} is left unfinished (no sequence.yaml)", file=sys.stderr)
        raise

    t_gt = clock.span_grid(cfg.groundtruth_rate_hz)
    gt = Trajectory(t_gt, motion.body.poses(t_gt))
    writer.write_groundtruth(gt)
    truth: dict = {"time_offset_imu_s": cfg.time_offset_imu_s, "nuc_freezes": clock.in_span(thermal_cam.nuc_freezes),
                   "smoke_density_per_m": smoke, "stationary": clock.in_span(stationary_intervals(motion.body)),
                   "scenario": cfg.scenario, "seed": cfg.seed, "condition": cfg.condition, "platform": cfg.platform,
                   "camera_start_s": float(clock.t_frames[0]), "path_length_m": gt.path_length()}
    _, truth["imu"] = _write_imu(writer, "imu", motion.body, cfg.imu, cfg.imu_rate_hz, clock, clock.offset_ns,
                                 _rng(cfg, "imu"))
    files = {"imu_bias": truth["imu"]["file"]}
    if handheld:
        foot = simulate_gait(motion.ground, cfg.gait, _rng(cfg, "gait"))
        _, truth["foot_imu"] = _write_imu(writer, "foot_imu", foot, cfg.foot_imu, cfg.foot_imu_rate_hz, clock,
                                          clock.foot_offset_ns, _rng(cfg, "foot_imu"))
        truth["foot_imu"]["time_offset_s"] = cfg.foot_clock_offset_s()
        _intervals_csv(out / "truth" / "stance.csv", foot.stance, clock.foot_offset_ns)
        t_foot = clock.span_grid(cfg.groundtruth_rate_hz)
        write_tum(out / "truth" / "foot_groundtruth.tum", Trajectory(t_foot, foot.poses(t_foot)))
        files.update(foot_imu_bias=truth["foot_imu"]["file"], stance="truth/stance.csv",
                     foot_groundtruth="truth/foot_groundtruth.tum")
    else:
        wheel_t = np.arange(clock.t_cam0 - cfg.imu_margin_s, clock.t_frames[-1] + cfg.imu_margin_s,
                            1.0 / cfg.wheel_rate_hz)
        wheel = wheel_from_trajectory(motion.ground, wheel_t, cfg.wheel, _rng(cfg, "wheel"))  # no vibration
        writer.write_wheel(s_to_ns(wheel.t_s), wheel.v, wheel.omega)
        _intervals_csv(out / "truth" / "wheel_slip.csv", wheel.slips, 0)
        truth["wheel"] = {"speed_scale": wheel.speed_scale, "yaw_rate_scale": wheel.yaw_rate_scale,
                          "file": "truth/wheel_slip.csv"}
        files["wheel_slip"] = "truth/wheel_slip.csv"
    truth["files"] = files
    misaligned = cfg.time_offset_imu_s != 0 or (handheld and cfg.foot_clock_offset_s() != 0)
    tags = ["simulated", cfg.scenario, cfg.platform, cfg.condition] + (["misaligned"] if misaligned else [])
    return writer.close(tags=tags, truth=truth,
                        extra={"simulator": {"config": to_dict(cfg), "config_hash": config_hash(cfg)}})


__all__ = ["camera_sensors", "chains_in_processes", "scene_for", "simulate_sequence"]
