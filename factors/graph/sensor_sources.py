"""The factor sources of the optional sensors the graph fuses (``sensor_selection.sensors_to_use``), by name."""
from __future__ import annotations

from concurrent.futures import Executor, Future

from hybrid_tio.core import child_process
from hybrid_tio.core.sequence import ImuData, Sequence
from hybrid_tio.factors.graph.camera_source import CameraSource, camera_source
from hybrid_tio.factors.graph.direction_source import DirectionSource
from hybrid_tio.factors.graph.foot_config import FootFactorConfig
from hybrid_tio.factors.graph.foot_source import FootSource, FootStances, stance_positions
from hybrid_tio.factors.graph.wheel_source import WheelSource
from hybrid_tio.factors.graph_config import GraphConfig

SensorSource = WheelSource | CameraSource | DirectionSource | FootSource
"""A factor source of an optional sensor."""


def sensor_sources(seq: Sequence, used: tuple[str, ...], cfg: GraphConfig, imu: ImuData,
                   foot: Future[FootStances] | None) -> dict[str, SensorSource]:
    """Name -> factor source for each used optional sensor (``wheel``: camera clock already; ``rgb``: the
    ``cfg.camera`` tracks, as directions or smart factors by ``cfg.camera.factors``, ``imu`` the body IMU on the
    camera clock; ``foot``: the foot ZUPT-INS stances on the foot IMU's clock, ``foot`` from
    :func:`start_foot_stances` (None when the foot is not used), moved by the body IMU's shift, the two sharing a
    clock)."""
    sources: dict[str, SensorSource] = {}
    if "wheel" in used:
        sources["wheel"] = WheelSource(seq.wheel, seq.sensors.wheel, cfg.wheel)
    if "rgb" in used:
        sources["rgb"] = camera_source(seq, imu, cfg.camera)
    if "foot" in used:
        if foot is None:
            raise ValueError("sensor_sources: the foot is used but its ZUPT-INS was not started (start_foot_stances)")
        offset_ns = int(seq.imu.stamps_ns[0] - imu.stamps_ns[0])
        sources["foot"] = FootSource(lambda: foot.result().shifted(offset_ns), cfg.foot)
    return sources


def start_foot_stances(seq: Sequence, used: tuple[str, ...], pool: Executor,
                       cfg: FootFactorConfig) -> Future[FootStances] | None:
    """The foot ZUPT-INS started when the graph fuses the foot (it needs nothing the rest of graph mode computes,
    so it runs beside the network), else None: in a child process for a foot IMU of at least
    ``cfg.process_min_samples`` samples, else on a thread of ``pool`` (which also waits on the child)."""
    if "foot" not in used:
        return None
    args = (seq.foot_imu, seq.sensors.foot_imu, str(seq.root / "foot_imu" / "data.csv"))
    if len(seq.foot_imu) >= cfg.process_min_samples:
        return child_process.submit(pool, stance_positions, *args)
    return pool.submit(stance_positions, *args)
