"""Training and inference windows built from ``Sequence`` objects.

Frames are sub-sampled by a stride chosen from the camera rate so that pairs are about
``target_fps`` apart (paper: 4-5 fps). A pair (k-1, k) gets:
* the two thermal frames (and, for the teacher, the two RGB frames at the same stamps);
* ``imu_samples`` IMU samples linearly resampled at evenly spaced times from the stamp of frame k-1
  to that of frame k, oldest first, plus the explicit sample spacing dt (s) as a 7th channel;
* labels from ground truth interpolated at the two frame stamps (``hybrid_tio.learned.labels``).
A training sample is a cut of ``cut_length`` consecutive pairs (paper: 8).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from hybrid_tio.core.conventions import ns_to_s
from hybrid_tio.core.errors import DataError
from hybrid_tio.core.sequence import ImuData, Sequence
from hybrid_tio.learned.labels import labels_between
from hybrid_tio.learned.normalisation import Normalisation, ThermalMode


@dataclass
class DataConfig:
    """How pairs and cuts are formed."""

    target_fps: float = 4.5
    """Pair rate after sub-sampling, Hz (paper: about 4-5 fps); stride = max(1, round(rate / target_fps))."""
    cut_length: int = 8
    """Consecutive pairs per training cut (paper: n = 8)."""
    gap_factors: list[float] = field(default_factory=lambda: [1.0])
    """Frame gaps trained on, as multiples of the stride; ``--multi-rate`` uses [0.5, 1, 2]."""
    thermal_norm: ThermalMode = "global"
    """Thermal normalisation of the run (``hybrid_tio.learned.normalisation``): global statistics, per frame, or
    per frame after fixed-pattern suppression (``highpass``)."""


def frame_stride(rate_hz: float, target_fps: float) -> int:
    """Frames between the two frames of a pair."""
    return max(1, int(round(rate_hz / target_fps)))


def imu_window(imu: ImuData, t0_ns: int, t1_ns: int, samples: int) -> np.ndarray:
    """(samples, 7) [gyro, accel, dt] resampled chronologically from ``t0_ns`` to ``t1_ns``."""
    if t1_ns <= t0_ns:
        raise ValueError(f"IMU window needs t1 > t0, got {t0_ns} .. {t1_ns} ns")
    t = np.linspace(t0_ns, t1_ns, samples)
    g, a = imu.resample(t)
    dt = np.full((samples, 1), ns_to_s(int(t1_ns - t0_ns)) / (samples - 1))
    return np.concatenate([g, a, dt], axis=1)


class SequenceData:
    """One sequence's frames (decoded once, on demand), IMU, ground truth and extrinsics."""

    def __init__(self, seq: Sequence, width: int, height: int, need_rgb: bool = False):
        cam = seq.sensors.thermal
        if (cam.width, cam.height) != (width, height):
            raise DataError(
                seq.root / "sequence.yaml",
                f"thermal images are {cam.width}x{cam.height} px but the model input is {width}x{height} px",
            )
        if need_rgb:
            if seq.rgb is None or seq.sensors.rgb is None:
                raise DataError(seq.root / "sequence.yaml", "the teacher and hallucination stages need an rgb/ stream")
            if (seq.sensors.rgb.width, seq.sensors.rgb.height) != (width, height):
                raise DataError(
                    seq.root / "sequence.yaml",
                    f"rgb images are {seq.sensors.rgb.width}x{seq.sensors.rgb.height} px "
                    f"but the model input is {width}x{height} px",
                )
        self.seq = seq
        self.stamps_ns = seq.thermal.stamps_ns
        self._thermal: dict[int, np.ndarray] = {}
        self._rgb: dict[int, np.ndarray] = {}

    def thermal(self, i: int) -> np.ndarray:
        if i not in self._thermal:
            self._thermal[i] = self.seq.thermal.load(i)
        return self._thermal[i]

    def rgb(self, i: int) -> np.ndarray:
        if i not in self._rgb:
            self._rgb[i] = self.seq.rgb.load(self.seq.rgb.index_at(int(self.stamps_ns[i])))
        return self._rgb[i]

    def strides(self, cfg: DataConfig) -> list[int]:
        """Frame strides, one per gap factor."""
        base = frame_stride(self.seq.sensors.thermal.rate_hz, cfg.target_fps)
        return sorted({max(1, int(round(base * f))) for f in cfg.gap_factors})

    def chain(self, stride: int, offset: int = 0) -> np.ndarray:
        """Frame indices offset, offset + stride, ... among the frames ground truth covers (all without it)."""
        idx = np.arange(offset, len(self.stamps_ns), stride)
        gt = self.seq.groundtruth
        if gt is None:
            return idx
        t = ns_to_s(self.stamps_ns[idx])
        return idx[(t >= gt.stamps_s[0] - 1e-9) & (t <= gt.stamps_s[-1] + 1e-9)]


@dataclass
class Cut:
    """A cut of consecutive pairs: frame indices (S+1,) of one sequence."""

    seq: int
    frames: np.ndarray


@dataclass
class Batch:
    """Network inputs and labels for N cuts of S pairs (float32 numpy, normalised)."""

    thermal: np.ndarray
    """(N, S, 2, H, W)."""
    imu: np.ndarray
    """(N, S, samples, 7)."""
    y: np.ndarray
    """(N, S, 6) thermal-camera labels [t (m), euler (rad)]."""
    rgb: np.ndarray | None = None
    """(N, S, 6, H, W) for the teacher."""
    y_rgb: np.ndarray | None = None
    """(N, S, 6) RGB-camera labels."""


class PairDataset:
    """Cuts over a list of sequences, with batch assembly."""

    def __init__(
        self, seqs: list[Sequence], width: int, height: int, imu_samples: int, cfg: DataConfig, need_rgb: bool = False
    ):
        if not seqs:
            raise ValueError("no sequences given")
        self.data = [SequenceData(s, width, height, need_rgb) for s in seqs]
        self.cfg = cfg
        self.imu_samples = imu_samples
        self.need_rgb = need_rgb
        self.strides = [d.strides(cfg) for d in self.data]
        self._labels: dict[tuple[int, int, int, str], np.ndarray] = {}

    def epoch_cuts(self, rng: np.random.Generator) -> list[Cut]:
        """Non-overlapping cuts of every chain (random first frame within the stride, random first
        pair within the cut length), in random order."""
        L = self.cfg.cut_length
        cuts: list[Cut] = []
        for si, strides in enumerate(self.strides):
            for s in strides:
                chain = self.data[si].chain(s, int(rng.integers(0, s)))
                n_pairs = len(chain) - 1
                if n_pairs < L:
                    continue
                start = int(rng.integers(0, min(L, n_pairs - L + 1)))
                for j in range(start, n_pairs - L + 1, L):
                    cuts.append(Cut(si, chain[j : j + L + 1]))
        order = rng.permutation(len(cuts))
        return [cuts[i] for i in order]

    def all_cuts(self) -> list[Cut]:
        """Deterministic non-overlapping cuts from offset 0 (validation)."""
        L = self.cfg.cut_length
        out = []
        for si, strides in enumerate(self.strides):
            for s in strides:
                chain = self.data[si].chain(s)
                out += [Cut(si, chain[j : j + L + 1]) for j in range(0, len(chain) - L, L)]
        return out

    def _pair_labels(self, si: int, i0: int, i1: int, camera: str) -> np.ndarray:
        key = (si, i0, i1, camera)
        if key not in self._labels:
            d = self.data[si]
            seq = d.seq
            gt = seq.groundtruth_or_raise()
            T_bc = (seq.sensors.rgb if camera == "rgb" else seq.sensors.thermal).T_body_sensor
            t = ns_to_s(d.stamps_ns[[i0, i1]])
            if t[0] < gt.stamps_s[0] - 1e-9 or t[1] > gt.stamps_s[-1] + 1e-9:
                raise DataError(
                    seq.root / "groundtruth.tum",
                    "ground truth does not cover the frame stamps",
                    t_ns=int(d.stamps_ns[i0]),
                )
            self._labels[key] = labels_between(gt, t[:1], t[1:], T_bc)[0]
        return self._labels[key]

    def raw_imu_windows(self, cuts: list[Cut]) -> np.ndarray:
        """Unnormalised IMU windows (M, samples, 7) of all pairs of ``cuts`` (for statistics)."""
        out = [
            imu_window(
                self.data[c.seq].seq.imu,
                int(self.data[c.seq].stamps_ns[a]),
                int(self.data[c.seq].stamps_ns[b]),
                self.imu_samples,
            )
            for c in cuts
            for a, b in zip(c.frames[:-1], c.frames[1:])
        ]
        return np.stack(out)

    def cut_labels(self, cut: Cut, camera: str = "thermal") -> np.ndarray:
        """(S, 6) labels [t (m), euler (rad)] of the ``camera``'s relative poses over the pairs of ``cut``."""
        return np.stack(
            [self._pair_labels(cut.seq, int(a), int(b), camera) for a, b in zip(cut.frames[:-1], cut.frames[1:])]
        )

    def batch(
        self, cuts: list[Cut], norm: Normalisation, labels: bool = True, imu_shift_ns: np.ndarray | None = None
    ) -> Batch:
        """Assemble normalised inputs (and labels) for ``cuts``; ``imu_shift_ns[j]`` (ns) moves the IMU
        windows of cut j along the IMU clock (clock-offset augmentation; labels stay on the frames)."""
        th, imu, ys, rgb, ysr = [], [], [], [], []
        for j, c in enumerate(cuts):
            d = self.data[c.seq]
            frames = norm.thermal(np.stack([d.thermal(int(i)) for i in c.frames]))
            th.append(np.stack([frames[:-1], frames[1:]], axis=1))
            st = d.stamps_ns + (0 if imu_shift_ns is None else int(imu_shift_ns[j]))
            w = np.stack(
                [
                    imu_window(d.seq.imu, int(st[a]), int(st[b]), self.imu_samples)
                    for a, b in zip(c.frames[:-1], c.frames[1:])
                ]
            )
            imu.append(norm.imu(w))
            if labels:
                ys.append(self.cut_labels(c, "thermal"))
            if self.need_rgb:
                r = norm.rgb(np.stack([d.rgb(int(i)) for i in c.frames]))
                rgb.append(np.concatenate([r[:-1], r[1:]], axis=1))
                if labels:
                    ysr.append(self.cut_labels(c, "rgb"))
        f32 = lambda xs: np.stack(xs).astype(np.float32) if xs else None  # noqa: E731
        return Batch(f32(th), f32(imu), f32(ys) if labels else None, f32(rgb), f32(ysr))
