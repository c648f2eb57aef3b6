"""The simulator's one config tree (``SimConfig``): scene, cameras, platform motion, IMUs and wheel.

``simulate_sequence(cfg, out)`` (``hybrid_tio.sim.simulate``) consumes it; the CLI's defaults are its
defaults; it is saved in ``sequence.yaml`` under ``simulator.config`` together with its hash.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from hybrid_tio.core.errors import ConfigError
from hybrid_tio.sim.foot import GaitConfig
from hybrid_tio.sim.inertial import ImuConfig
from hybrid_tio.sim.motion import RobotConfig, WalkerConfig
from hybrid_tio.sim.rgb_camera import RgbCameraConfig
from hybrid_tio.sim.scene import SceneConfig
from hybrid_tio.sim.thermal_camera import ThermalCameraConfig
from hybrid_tio.sim.wheel import WheelConfig

Platform = Literal["handheld", "robot"]
Condition = Literal["benign", "smoke", "dark", "poor"]
Scenario = Literal["corridor", "office", "library", "apartment", "storage", "firefighter", "lab"]

R_BODY_CAM: np.ndarray = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
"""Rotation of a forward-looking OpenCV camera (z forward = body x, x right = body -y) in the body frame."""


@dataclass
class CameraRigConfig:
    """Thermal and RGB camera geometry and rates. Compact defaults; ``paper_rig`` gives the paper's."""

    width: int = 128
    """Thermal image width, px (compact default; paper: 464 hand-held, 640 robot)."""
    height: int = 96
    """Thermal image height, px (compact default; paper: 348 hand-held, 512 robot)."""
    thermal_rate_hz: float = 15.0
    """Thermal frame rate, Hz (paper: 60)."""
    rgb_width: int | None = None
    """RGB width, px; None = same as thermal (paper: 848 hand-held RealSense, 640 robot)."""
    rgb_height: int | None = None
    """RGB height, px; None = same as thermal (paper: 480)."""
    rgb_every: int = 1
    """An RGB frame at every n-th thermal stamp (1 = same stamps; paper: 2, i.e. 30 Hz under 60 Hz)."""
    thermal_hfov_deg: float = 45.0
    """Thermal horizontal field of view, deg (FLIR E95 42 mm lens: 42; Boson 640: 50)."""
    rgb_hfov_deg: float = 55.0
    """RGB horizontal field of view, deg (RealSense D435 colour: 69)."""
    handheld_lever_arm_m: tuple[float, float, float] = (0.03, 0.0, 0.05)
    """Thermal camera position in the hand-held body (IMU) frame, m."""
    robot_lever_arm_m: tuple[float, float, float] = (0.05, 0.0, 0.10)
    """Thermal camera position in the robot body (IMU) frame, m."""
    handheld_rgb_baseline_m: float = 0.025
    """RGB camera offset to the right of the thermal camera, hand-held, m (paper: 2.5 cm)."""
    robot_rgb_baseline_m: float = 0.11
    """RGB camera offset to the right of the thermal camera, robot, m (paper: 11 cm)."""
    write_rgb: bool = True
    """Write the RGB stream (the hallucination network's teacher and the VIO baseline's input)."""


def paper_rig(platform: Platform) -> CameraRigConfig:
    """The paper's sensor sizes and rates: 464x348 (hand-held) / 640x512 (robot) thermal at 60 Hz, RGB at 30 Hz."""
    if platform == "handheld":
        return CameraRigConfig(width=464, height=348, thermal_rate_hz=60.0, rgb_width=848, rgb_height=480, rgb_every=2,
                               thermal_hfov_deg=42.0, rgb_hfov_deg=69.0)
    return CameraRigConfig(width=640, height=512, thermal_rate_hz=60.0, rgb_width=640, rgb_height=480, rgb_every=2,
                           thermal_hfov_deg=50.0, rgb_hfov_deg=69.0)


@dataclass
class SimConfig:
    """Everything that defines one simulated sequence; the same config and seed give identical output."""

    scenario: Scenario = "corridor"
    """Building type (see ``hybrid_tio.sim.scene.SCENARIOS``)."""
    platform: Platform = "handheld"
    """``handheld`` walker (with a foot IMU) or ``robot`` (Turtlebot-like, with wheel odometry)."""
    condition: Condition = "benign"
    """Visibility: ``benign``, ``smoke`` (RGB fades at a few metres), ``dark`` or ``poor`` lighting."""
    duration_s: float = 60.0
    """Length of the camera streams, s (paper sequences: about 60-120)."""
    seed: int = 0
    """Seed of every random choice (scene, route, motion, sensor noise)."""
    name: str | None = None
    """Sequence name; None = ``<scenario>_<platform>_<condition>_s<seed>``."""
    time_offset_imu_s: float = 0.0
    """Clock offset of the body IMU (and of the foot IMU unless ``foot_imu_time_offset_s`` is set): recorded IMU
    stamp = true time + this, s (paper's misaligned: 1-2)."""
    foot_imu_time_offset_s: float | None = None
    """Clock offset of the foot IMU, s: recorded foot-IMU stamp = true time + this (a shoe-mounted IMU logs on its
    own clock, e.g. its own logger or a wireless link); None: the body IMU's ``time_offset_imu_s``. Recorded in
    ``truth.foot_imu.time_offset_s``. Figure: ``python benchmarks/sim_fidelity.py`` writes
    ``runs/sim_fidelity/foot_clock_offset.png`` (the offset recovered by correlation)."""
    imu_margin_s: float = 1.0
    """Extra IMU coverage before and after the camera span (beyond the time offset), s."""
    smoke_density_per_m: float = 2.5
    """Smoke extinction coefficient for visible light when ``condition`` is smoke, m^-1: dense training-fire
    smoke (visibility 3/sigma = 1.2 m; RGB transmittance e^-5 at 2 m, the paper's RGB sees black frames);
    the thermal camera sees ``ThermalCameraConfig.lwir_smoke_ratio`` of it."""
    imu_rate_hz: float = 200.0
    """Body IMU rate, Hz (MTi-1: up to 100-1000; paper's data: 100)."""
    foot_imu_rate_hz: float = 200.0
    """Foot IMU rate, Hz (hand-held only)."""
    wheel_rate_hz: float = 50.0
    """Wheel odometry rate, Hz (robot only)."""
    groundtruth_rate_hz: float = 200.0
    """Rate of ``groundtruth.tum`` over the camera span, Hz (VICON-like; >= 100)."""
    route_clearance_m: float = 0.5
    """Minimum distance of the route from obstacles, m."""
    cameras: CameraRigConfig = field(default_factory=CameraRigConfig)
    """Camera geometry and rates."""
    scene: SceneConfig = field(default_factory=SceneConfig)
    """World geometry, materials and temperatures."""
    thermal: ThermalCameraConfig = field(default_factory=ThermalCameraConfig)
    """Thermal camera model (radiometry, noise, NUC)."""
    rgb: RgbCameraConfig = field(default_factory=RgbCameraConfig)
    """RGB camera model (exposure, noise, smoke, lighting)."""
    walker: WalkerConfig = field(default_factory=WalkerConfig)
    """Hand-held walker motion."""
    robot: RobotConfig = field(default_factory=RobotConfig)
    """Robot motion."""
    gait: GaitConfig = field(default_factory=GaitConfig)
    """Foot gait (foot IMU)."""
    imu: ImuConfig = field(default_factory=ImuConfig)
    """Body IMU (Xsens MTi-1)."""
    foot_imu: ImuConfig = field(default_factory=ImuConfig)
    """Foot IMU (an MTi-1 class MEMS IMU strapped to the right shoe)."""
    wheel: WheelConfig = field(default_factory=WheelConfig)
    """Wheel odometry errors."""

    def check(self) -> None:
        """Raise ``ConfigError`` naming the first field with an impossible value."""
        rig = self.cameras
        rules = [("duration_s", self.duration_s > 0, "must be > 0 s"),
                 ("imu_margin_s", self.imu_margin_s >= 0, "must be >= 0 s"),
                 ("smoke_density_per_m", self.smoke_density_per_m >= 0, "must be >= 0 m^-1"),
                 ("cameras.rgb_every", rig.rgb_every >= 1, "must be >= 1"),
                 ("cameras.width/height",
                  min(rig.width, rig.height, rig.rgb_width or 8, rig.rgb_height or 8) >= 8, "must be >= 8 px"),
                 ("cameras.*_hfov_deg",
                  0 < rig.thermal_hfov_deg < 180 and 0 < rig.rgb_hfov_deg < 180, "must be in (0, 180) deg")]
        rates = ("imu_rate_hz", "foot_imu_rate_hz", "wheel_rate_hz", "groundtruth_rate_hz")
        rules += [(name, getattr(self, name) > 0, "must be > 0 Hz") for name in rates]
        rules.append(("cameras.thermal_rate_hz", rig.thermal_rate_hz > 0, "must be > 0 Hz"))
        for name, ok, why in rules:
            if not ok:
                raise ConfigError(f"SimConfig.{name} {why}")

    def foot_clock_offset_s(self) -> float:
        """Recorded foot-IMU stamp - true time, s."""
        return self.time_offset_imu_s if self.foot_imu_time_offset_s is None else float(self.foot_imu_time_offset_s)

    def sequence_name(self) -> str:
        """``name`` or the default ``<scenario>_<platform>_<condition>_s<seed>``."""
        return self.name or f"{self.scenario}_{self.platform}_{self.condition}_s{self.seed}"


__all__ = ["R_BODY_CAM", "CameraRigConfig", "Condition", "Platform", "Scenario", "SimConfig", "paper_rig"]
