"""Sensor descriptions stored under ``sensors:`` in ``sequence.yaml`` (see ``docs/format.md``)."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from hybrid_tio.core.errors import ConfigError


class SensorFieldError(ConfigError):
    """A missing or bad field of ``sensors:``; ``keys`` is its path below ``sensors`` (e.g. ``("imu", "rate_hz")``)."""

    def __init__(self, where: str, keys: tuple[str, ...], message: str):
        self.keys = keys
        self.message = f"sensors.{'.'.join(keys)}: {message}"
        super().__init__(f"{where}: {self.message}")


def _number(d: dict, key: str, where: str, keys: tuple[str, ...], cast: type = float, default: Any = None) -> Any:
    """``d[key]`` as a finite ``cast`` (float or int); ``default`` when absent and a default is given."""
    if key not in d:
        if default is not None:
            return default
        raise SensorFieldError(where, (*keys, key), "missing")
    v = d[key]
    if not (_is_number(v) and (cast is float or float(v).is_integer())):
        raise SensorFieldError(where, (*keys, key),
                               f"expected {'a number' if cast is float else 'an integer'}, got {v!r}")
    return cast(v)


def _matrix4(value: Any, where: str) -> np.ndarray:
    T = np.asarray(value, dtype=np.float64)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise ConfigError(f"{where}: T_body_sensor must be a finite 4x4 matrix")
    R = T[:3, :3]
    if not np.allclose(R.T @ R, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0 or not np.allclose(T[3], [0, 0, 0, 1]):
        raise ConfigError(f"{where}: T_body_sensor is not a rigid transform")
    return T


@dataclass
class Radiometry:
    """Thermal counts <-> scene temperature. Either linear (counts_per_kelvin around offset) or Planck.

    Planck form: ``counts = R / (exp(B / T_K) - F) + O``.
    """

    counts_per_kelvin: float | None = 50.0
    """Linear responsivity near ambient, counts K^-1 (used when ``planck`` is None)."""
    offset_counts: float = 8192.0
    """Counts at ``reference_kelvin`` (linear model): mid-range of a 14-bit sensor in 16-bit words."""
    reference_kelvin: float = 293.15
    """Temperature that maps to ``offset_counts`` (linear model), K."""
    planck: dict[str, float] | None = None
    """Optional Planck constants ``{R, B, F, O}``."""

    def counts_from_kelvin(self, T: np.ndarray) -> np.ndarray:
        """Scene temperature (K) -> raw counts (float)."""
        if self.planck:
            p = self.planck
            return p["R"] / (np.exp(p["B"] / T) - p["F"]) + p["O"]
        return self.offset_counts + self.counts_per_kelvin * (T - self.reference_kelvin)


@dataclass
class CameraSensor:
    """A pinhole camera, OpenCV frame (x right, y down, z forward)."""

    rate_hz: float
    """Nominal frame rate, Hz."""
    width: int
    """Image width, px."""
    height: int
    """Image height, px."""
    intrinsics: list[float]
    """[fx, fy, cx, cy] in px."""
    T_body_sensor: np.ndarray = field(default_factory=lambda: np.eye(4))
    """Pose of the camera in the body (IMU) frame."""
    radiometry: Radiometry | None = None
    """Counts <-> kelvin for a thermal camera; None for RGB."""

    @property
    def K(self) -> np.ndarray:
        """3x3 intrinsic matrix."""
        fx, fy, cx, cy = self.intrinsics
        return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])


@dataclass
class ImuSensor:
    """An IMU with continuous-time noise parameters (Kalibr/EuRoC convention)."""

    rate_hz: float
    """Nominal sample rate, Hz."""
    gyro_noise_density: float
    """Gyro white noise, rad s^-1 Hz^-1/2."""
    gyro_random_walk: float
    """Gyro bias random walk, rad s^-2 Hz^-1/2."""
    accel_noise_density: float
    """Accelerometer white noise, m s^-2 Hz^-1/2."""
    accel_random_walk: float
    """Accelerometer bias random walk, m s^-3 Hz^-1/2."""
    T_body_sensor: np.ndarray = field(default_factory=lambda: np.eye(4))
    """Pose of the IMU in the body frame (identity for the body IMU; for the foot IMU, its mounting
    relative to the foot, which is not rigid with the body)."""
    saturation_gyro: float = 34.9
    """Gyro range, rad s^-1 (2000 deg/s)."""
    saturation_accel: float = 156.9
    """Accelerometer range, m s^-2 (16 g)."""


@dataclass
class WheelSensor:
    """Differential-drive wheel odometry giving forward speed and yaw rate of the base."""

    rate_hz: float
    """Sample rate, Hz."""
    T_body_sensor: np.ndarray = field(default_factory=lambda: np.eye(4))
    """Pose of the base frame (x forward, z up) in the body frame."""
    speed_noise: float = 0.02
    """Speed white noise, m s^-1."""
    yaw_rate_noise: float = 0.02
    """Yaw-rate white noise, rad s^-1."""


@dataclass
class Sensors:
    """All sensors of a sequence; optional ones are None."""

    thermal: CameraSensor
    imu: ImuSensor
    rgb: CameraSensor | None = None
    foot_imu: ImuSensor | None = None
    wheel: WheelSensor | None = None


def _camera_from_dict(d: dict, where: str, name: str) -> CameraSensor:
    keys = (name,)
    if not isinstance(d, dict):
        raise SensorFieldError(where, keys, f"expected a mapping, got {d!r}")
    intr = d.get("intrinsics")
    if not isinstance(intr, list) or len(intr) != 4 or not all(_is_number(x) for x in intr):
        raise SensorFieldError(where, (*keys, "intrinsics"), f"expected [fx, fy, cx, cy] in px, got {intr!r}")
    rad = d.get("radiometry")
    try:
        radiometry = Radiometry(**rad) if rad else None
    except TypeError as exc:
        raise SensorFieldError(where, (*keys, "radiometry"), str(exc)) from None
    return CameraSensor(
        rate_hz=_number(d, "rate_hz", where, keys),
        width=_number(d, "width", where, keys, int),
        height=_number(d, "height", where, keys, int),
        intrinsics=[float(x) for x in intr],
        T_body_sensor=_matrix4(d.get("T_body_sensor", np.eye(4).tolist()), f"{where}: sensors.{name}"),
        radiometry=radiometry,
    )


def _is_number(x: Any) -> bool:
    return not isinstance(x, bool) and isinstance(x, (int, float)) and bool(np.isfinite(x))


def _imu_from_dict(d: dict, where: str, name: str) -> ImuSensor:
    keys = (name,)
    if not isinstance(d, dict):
        raise SensorFieldError(where, keys, f"expected a mapping, got {d!r}")
    kw = {k: _number(d, k, where, keys) for k in ("rate_hz", "gyro_noise_density", "gyro_random_walk",
                                                  "accel_noise_density", "accel_random_walk")}
    for k in ("saturation_gyro", "saturation_accel"):
        if k in d:
            kw[k] = _number(d, k, where, keys)
    return ImuSensor(T_body_sensor=_matrix4(d.get("T_body_sensor", np.eye(4).tolist()), f"{where}: sensors.{name}"),
                     **kw)


def sensors_from_dict(d: dict, where: str = "sequence.yaml") -> Sensors:
    """Parse the ``sensors`` mapping of ``sequence.yaml``. A bad field raises ``SensorFieldError`` naming it."""
    if not isinstance(d, dict) or "thermal" not in d or "imu" not in d:
        raise ConfigError(f"{where}: sensors must contain at least 'thermal' and 'imu'")
    wheel = None
    if d.get("wheel"):
        w = d["wheel"]
        if not isinstance(w, dict):
            raise SensorFieldError(where, ("wheel",), f"expected a mapping, got {w!r}")
        wheel = WheelSensor(
            rate_hz=_number(w, "rate_hz", where, ("wheel",)),
            T_body_sensor=_matrix4(w.get("T_body_sensor", np.eye(4).tolist()), f"{where}: sensors.wheel"),
            speed_noise=_number(w, "speed_noise", where, ("wheel",), default=0.02),
            yaw_rate_noise=_number(w, "yaw_rate_noise", where, ("wheel",), default=0.02),
        )
    return Sensors(
        thermal=_camera_from_dict(d["thermal"], where, "thermal"),
        imu=_imu_from_dict(d["imu"], where, "imu"),
        rgb=_camera_from_dict(d["rgb"], where, "rgb") if d.get("rgb") else None,
        foot_imu=_imu_from_dict(d["foot_imu"], where, "foot_imu") if d.get("foot_imu") else None,
        wheel=wheel,
    )


def sensors_to_dict(s: Sensors) -> dict:
    """Inverse of ``sensors_from_dict`` (plain YAML-safe types)."""
    from dataclasses import asdict

    def clean(x):
        if isinstance(x, np.ndarray):
            return x.tolist()
        if isinstance(x, dict):
            return {k: clean(v) for k, v in x.items()}
        if isinstance(x, (list, tuple)):
            return [clean(v) for v in x]
        if isinstance(x, (np.floating, np.integer)):
            return x.item()
        return x

    out = {}
    for name in ("thermal", "imu", "rgb", "foot_imu", "wheel"):
        v = getattr(s, name)
        if v is not None:
            out[name] = clean(asdict(v))
    return out
