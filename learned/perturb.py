"""Perturbed views of a ``Sequence`` for input-sensitivity checks (``hybrid-tio study sensitivity``).

A view is a shallow copy of the sequence with one stream replaced; nothing is written to disk, and
every estimator reads the view exactly as it reads the original. Cases (``CASES``):

* ``real``: the sequence itself.
* ``thermal_shuffled`` / ``rgb_shuffled``: the same frames at the same stamps, in a random order in
  time (same pixels, no motion between consecutive frames).
* ``thermal_static`` / ``rgb_static``: the first frame at every stamp plus independent temporal noise
  per frame (thermal: ``THERMAL_NOISE_COUNTS``, the simulator's NETD 45 mK x 50 counts/K; RGB:
  ``RGB_NOISE_LEVELS``), clipped to the stream's integer range.
* ``imu_zeroed``: every body-IMU sample carries no motion: angular rate 0 and the specific force fixed
  at the sequence mean (a still IMU; raw zeros would also remove gravity, which leaves the start
  attitude undefined).
* ``imu_shuffled``: the IMU windows between consecutive network frames (the pairs' intervals) permuted
  across pairs, each window's samples re-stamped into the interval it now fills.

Randomness comes from ``seed`` only, so a view is reproducible and a frame decodes to the same pixels
every time it is loaded.
"""

from __future__ import annotations

import copy
from typing import Literal, get_args

import numpy as np

from hybrid_tio.core.sequence import ImageStream, ImuData, Sequence

Case = Literal["real", "thermal_shuffled", "thermal_static", "rgb_shuffled", "rgb_static", "imu_zeroed", "imu_shuffled"]
CASES: tuple[str, ...] = get_args(Case)
"""Every perturbation, ``real`` first."""
THERMAL_NOISE_COUNTS = 2.25
"""Temporal noise std of a static thermal view, raw counts (NETD 0.045 K x 50 counts/K of the simulator)."""
RGB_NOISE_LEVELS = 2.0
"""Temporal noise std of a static RGB view, 8-bit levels."""


class ReorderedStream(ImageStream):
    """``source`` with frame ``order[i]`` decoded at index ``i`` (stamps unchanged)."""

    def __init__(self, source: ImageStream, order: np.ndarray):
        super().__init__(source.folder, source.stamps_ns, source.files, source.lines, source.kind, source.shape)
        if sorted(np.asarray(order).tolist()) != list(range(len(source))):
            raise ValueError("order must be a permutation of the frame indices")
        self.source = source
        self.order = np.asarray(order, dtype=np.int64)

    def load(self, i: int) -> np.ndarray:
        return self.source.load(int(self.order[i]))


class StaticStream(ImageStream):
    """Frame 0 of ``source`` at every stamp plus Gaussian noise of std ``noise`` (pixel units), drawn
    from ``(seed, i)`` so that frame ``i`` is the same on every load."""

    def __init__(self, source: ImageStream, noise: float, seed: int):
        super().__init__(source.folder, source.stamps_ns, source.files, source.lines, source.kind, source.shape)
        self.source = source
        self.noise = float(noise)
        self.seed = int(seed)
        self._first: np.ndarray | None = None

    def load(self, i: int) -> np.ndarray:
        if self._first is None:
            self._first = self.source.load(0)
        first = self._first
        rng = np.random.default_rng([self.seed, int(i)])
        noisy = first.astype(np.float64) + self.noise * rng.standard_normal(first.shape)
        info = np.iinfo(first.dtype)
        return np.clip(np.rint(noisy), info.min, info.max).astype(first.dtype)


def still_imu(imu: ImuData) -> ImuData:
    """Same stamps; gyro 0 rad/s and the specific force held at its mean (m/s^2) at every sample."""
    return ImuData(
        imu.stamps_ns.copy(),
        np.zeros_like(imu.gyro),
        np.repeat(imu.accel.mean(0, keepdims=True), len(imu), 0),
        list(imu.gaps),
    )


def shuffle_imu_windows(imu: ImuData, edges_ns: np.ndarray, rng: np.random.Generator) -> ImuData:
    """Permute the samples of the windows ``[edges[k], edges[k+1])`` across k.

    Window k of the result holds the samples of window ``perm[k]``, shifted by ``edges[k] -
    edges[perm[k]]`` ns, and keeps those that fall before ``edges[k+1]`` (equal-length windows lose
    none). Samples before ``edges[0]`` and from ``edges[-1]`` on are unchanged.
    """
    edges = np.asarray(edges_ns, dtype=np.int64)
    if len(edges) < 2 or np.any(np.diff(edges) <= 0):
        raise ValueError("window edges must be at least 2 strictly increasing stamps")
    st = imu.stamps_ns
    cut = np.searchsorted(st, edges, side="left")
    perm = rng.permutation(len(edges) - 1)
    stamps, gyro, accel = [st[: cut[0]]], [imu.gyro[: cut[0]]], [imu.accel[: cut[0]]]
    for k, src in enumerate(perm):
        sl = slice(cut[src], cut[src + 1])
        t = st[sl] - edges[src] + edges[k]
        keep = t < edges[k + 1]
        stamps.append(t[keep])
        gyro.append(imu.gyro[sl][keep])
        accel.append(imu.accel[sl][keep])
    stamps.append(st[cut[-1] :])
    gyro.append(imu.gyro[cut[-1] :])
    accel.append(imu.accel[cut[-1] :])
    return ImuData(np.concatenate(stamps), np.concatenate(gyro), np.concatenate(accel), [])


def network_edges(seq: Sequence, stride: int) -> np.ndarray:
    """Stamps (ns) of the network frames 0, stride, 2 stride, ... of the thermal stream."""
    return seq.thermal.stamps_ns[:: max(1, int(stride))]


def perturbed(seq: Sequence, case: str, stride: int, seed: int = 0) -> Sequence:
    """A view of ``seq`` with ``case`` applied (see the module docstring); ``stride`` is the network's
    frame stride (IMU windows of ``imu_shuffled``)."""
    if case not in CASES:
        raise ValueError(f"unknown perturbation {case!r}; choose from {list(CASES)}")
    if case == "real":
        return seq
    view = copy.copy(seq)
    rng = np.random.default_rng(seed)
    stream_name = case.split("_")[0]
    if stream_name in ("thermal", "rgb"):
        stream = getattr(seq, stream_name)
        if stream is None:
            raise ValueError(f"{seq.root}: perturbation {case} needs an {stream_name}/ stream")
        if case.endswith("shuffled"):
            new: ImageStream = ReorderedStream(stream, rng.permutation(len(stream)))
        else:
            new = StaticStream(stream, THERMAL_NOISE_COUNTS if stream_name == "thermal" else RGB_NOISE_LEVELS, seed)
        setattr(view, stream_name, new)
    elif case == "imu_zeroed":
        view.imu = still_imu(seq.imu)
    else:
        view.imu = shuffle_imu_windows(seq.imu, network_edges(seq, stride), rng)
    return view


def describe(case: str) -> str:
    """One line for tables: what the case changes."""
    return {
        "real": "unchanged",
        "thermal_shuffled": "thermal frames in random time order",
        "thermal_static": f"first thermal frame + noise ({THERMAL_NOISE_COUNTS} counts)",
        "rgb_shuffled": "RGB frames in random time order",
        "rgb_static": f"first RGB frame + noise ({RGB_NOISE_LEVELS} levels)",
        "imu_zeroed": "IMU still: gyro 0, specific force at its mean",
        "imu_shuffled": "IMU windows permuted across pairs",
    }[case]
