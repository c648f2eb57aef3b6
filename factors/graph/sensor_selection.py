"""Which sensors ``run --mode graph`` fuses: declared (``GraphConfig.sensors``, ``run --sensors``), never guessed.

By default every sensor of ``DEFAULT_SENSORS[platform]`` the sequence has (RGB on foot, not on wheels); a
declared sensor the sequence lacks is a ``DataError`` naming it and the ``sequence.yaml``; an unknown name or a
list without the body IMU is a ``ConfigError``.
"""
from __future__ import annotations

from hybrid_tio.core.errors import ConfigError, DataError
from hybrid_tio.core.sequence import Sequence
from hybrid_tio.factors.graph.sensor_config import DEFAULT_SENSORS, GRAPH_SENSORS

KNOWN_SENSORS = GRAPH_SENSORS
"""Every sensor a sequence can carry (``docs/format.md``); the graph fuses them all."""


def available_sensors(seq: Sequence) -> tuple[str, ...]:
    """The sensors of ``seq`` with data and a ``sensors.*`` description, in ``KNOWN_SENSORS`` order."""
    s = seq.sensors
    has = {"imu": seq.imu is not None and len(seq.imu) > 0,
           "thermal": seq.thermal is not None and len(seq.thermal) > 0,
           "wheel": seq.wheel is not None and s.wheel is not None,
           "foot": seq.foot_imu is not None and len(seq.foot_imu) > 0 and s.foot_imu is not None,
           "rgb": seq.rgb is not None and len(seq.rgb) > 0 and s.rgb is not None}
    return tuple(name for name in KNOWN_SENSORS if has[name])


def parse_sensors(text: str) -> tuple[str, ...]:
    """``"imu, wheel"`` -> ``("imu", "wheel")``; unknown or repeated names are a ``ConfigError``."""
    names = tuple(n.strip() for n in text.split(",") if n.strip())
    unknown = [n for n in names if n not in KNOWN_SENSORS]
    if unknown:
        raise ConfigError(f"graph sensors: unknown {unknown}; known: {', '.join(KNOWN_SENSORS)}")
    if len(set(names)) != len(names):
        raise ConfigError(f"graph sensors: {text!r} names a sensor twice")
    return names


def sensors_to_use(seq: Sequence, declared: str | None) -> tuple[str, ...]:
    """The sensors the graph fuses on ``seq``: ``declared`` (comma-separated) checked against the sequence, or,
    when None, every sensor of ``DEFAULT_SENSORS`` for its platform it has. Always includes the body IMU."""
    have = available_sensors(seq)
    if declared is None:
        return tuple(n for n in GRAPH_SENSORS if n in DEFAULT_SENSORS[seq.platform] and n in have)
    names = parse_sensors(declared)
    if "imu" not in names:
        raise ConfigError(f"graph sensors {declared!r}: the graph needs the body IMU (add imu)")
    for name in names:
        if name not in have:
            raise DataError(seq.root / "sequence.yaml", f"sensor {name!r} was declared (--sensors {declared}) but "
                            f"this sequence has no usable {name} stream (it has: {', '.join(have)})")
    return tuple(n for n in GRAPH_SENSORS if n in names)
