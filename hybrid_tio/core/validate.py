"""Check a sequence folder and summarise it: streams, rates, durations, gaps, frozen (NUC-like) runs.

``validate_sequence`` opens the sequence (structural faults raise ``DataError``), then decodes every
frame once to find unreadable files, wrong bit depth, channel count or size, and runs of
consecutive bit-identical or near-identical thermal frames (a NUC freeze repeats the last frame
for about 0.4-1 s). Identity is a BLAKE2 hash of the raw pixels; near-identity is the mean absolute
difference on a ``stride``-subsampled grid, far below the sensor's temporal noise.
"""
from __future__ import annotations

import hashlib
import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from hybrid_tio.core.errors import DataError
from hybrid_tio.core.sequence import GAP_FACTOR, Finding, ImageStream, Sequence

FROZEN_MAD_COUNTS = 0.5
"""Frames whose mean absolute difference (raw counts) is below this count as near-identical. Temporal
noise of 2-3 counts sigma (NETD ~40-50 mK at ~50 counts/K) gives about 2.5 counts between live frames."""
FROZEN_STRIDE = 4
"""Subsampling step (px) of the near-identity test."""
RATE_TOLERANCE = 0.05
"""A measured rate further than this fraction from ``rate_hz`` in sequence.yaml is a warning."""
DECODE_CHUNK = 64
"""Frames decoded per batch by the thread pool."""


@dataclass
class StreamSummary:
    """One stream. Times in s, rates in Hz; ``max_gap_s`` is the longest interval between samples."""

    name: str
    path: str
    count: int
    t_first_s: float
    t_last_s: float
    duration_s: float
    rate_nominal_hz: float | None
    rate_measured_hz: float | None
    n_gaps: int
    max_gap_s: float


@dataclass
class FrozenRun:
    """Consecutive frames ``i_first..i_last`` that repeat their predecessor (bit-identical if ``identical``)."""

    stream: str
    i_first: int
    i_last: int
    t_first_s: float
    t_last_s: float
    identical: bool

    @property
    def n_frames(self) -> int:
        return self.i_last - self.i_first + 1

    @property
    def duration_s(self) -> float:
        return self.t_last_s - self.t_first_s


@dataclass
class ValidationReport:
    """What ``hybrid-tio validate`` prints. ``ok`` is False when any finding is an error."""

    path: str
    name: str
    platform: str
    tags: list[str]
    streams: list[StreamSummary]
    frozen: list[FrozenRun] = field(default_factory=list)
    findings: list[Finding] = field(default_factory=list)
    frames_checked: bool = True
    truth_nuc_freezes: list[list[float]] | None = None
    """Simulator truth ``nuc_freezes`` [[t0_s, t1_s]] (camera clock), to compare with ``frozen``."""

    @property
    def ok(self) -> bool:
        return not any(f.level == "error" for f in self.findings)

    def to_dict(self) -> dict:
        """JSON-ready form (``hybrid-tio validate --json``)."""
        return {
            "path": self.path, "name": self.name, "platform": self.platform, "tags": self.tags, "ok": self.ok,
            "frames_checked": self.frames_checked, "truth_nuc_freezes": self.truth_nuc_freezes,
            "streams": [asdict(s) for s in self.streams],
            "frozen_runs": [asdict(r) | {"n_frames": r.n_frames, "duration_s": r.duration_s} for r in self.frozen],
            "findings": [{"level": f.level, "path": str(f.path), "line": f.line, "t_ns": f.t_ns, "message": f.message}
                         for f in self.findings],
        }

    def format_text(self) -> str:
        """Human-readable summary (findings are listed by the caller on stderr)."""
        tags = f"  tags: {', '.join(self.tags)}" if self.tags else ""
        lines = [f"sequence {self.name} ({self.platform}) at {self.path}{tags}",
                 f"  {'stream':<12}{'count':>8}{'duration s':>12}{'rate Hz':>10}{'nominal':>9}{'gaps':>6}"
                 f"{'max gap s':>11}"]
        for s in self.streams:
            rate = "-" if s.rate_measured_hz is None else f"{s.rate_measured_hz:.2f}"
            nominal = "-" if s.rate_nominal_hz is None else f"{s.rate_nominal_hz:g}"
            lines.append(f"  {s.name:<12}{s.count:>8}{s.duration_s:>12.3f}{rate:>10}{nominal:>9}{s.n_gaps:>6}"
                         f"{s.max_gap_s:>11.3f}")
        if not self.frames_checked:
            lines.append("  frames not decoded (--no-frames): no frozen-run or image check")
        else:
            total = f", {sum(r.duration_s for r in self.frozen):.2f} s in total" if self.frozen else ""
            lines.append(f"  frozen thermal runs: {len(self.frozen)}{total}")
            for r in self.frozen:
                lines.append(f"    frames {r.i_first}-{r.i_last} ({r.n_frames}), "
                             f"t {r.t_first_s:.3f}-{r.t_last_s:.3f} s, "
                             f"{r.duration_s:.3f} s, {'bit-identical' if r.identical else 'near-identical'}")
        if self.truth_nuc_freezes is not None:
            lines.append(f"  simulator truth: {len(self.truth_nuc_freezes)} NUC freeze(s)"
                         + "".join(f" [{a:.3f}, {b:.3f}]" for a, b in self.truth_nuc_freezes))
        n = {lvl: sum(f.level == lvl for f in self.findings) for lvl in ("error", "warning", "repair")}
        lines.append(f"  {n['error']} error(s), {n['warning']} warning(s), {n['repair']} repair(s): "
                     f"{'OK' if self.ok else 'FAILED'}")
        return "\n".join(lines)


def _summary(name: str, path: Path, stamps_ns: np.ndarray, rate_nominal: float | None) -> StreamSummary:
    t = stamps_ns.astype(np.float64) / 1e9
    d = np.diff(t)
    measured = float(1.0 / np.median(d)) if len(d) and np.median(d) > 0 else None
    n_gaps = int(np.sum(d > GAP_FACTOR / rate_nominal)) if rate_nominal and len(d) else 0
    return StreamSummary(name, str(path), len(t), float(t[0]), float(t[-1]), float(t[-1] - t[0]), rate_nominal,
                         measured, n_gaps, float(d.max()) if len(d) else 0.0)


def _digest(stream: ImageStream, i: int, stride: int) -> tuple[bytes, np.ndarray] | Finding | None:
    """Decode frame ``i``: (BLAKE2 hash of the pixels, subsampled float32 copy), a ``Finding`` for a bad
    frame, or None for a missing file (``Sequence.open`` reported it already)."""
    if not stream.files[i].is_file():
        return None
    try:
        img = stream.load(i)
    except DataError as exc:
        return Finding("error", exc.path, _message(exc), exc.line, exc.t_ns)
    digest = hashlib.blake2b(np.ascontiguousarray(img).data, digest_size=16).digest()
    return digest, img[::stride, ::stride].astype(np.float32)


def check_frames(stream: ImageStream, name: str, *, mad_counts: float = FROZEN_MAD_COUNTS,
                 stride: int = FROZEN_STRIDE, detect_frozen: bool = True) -> tuple[list[FrozenRun], list[Finding]]:
    """Decode every frame once (a few threads; PNG decoding releases the GIL): unreadable or malformed
    frames become error findings; with ``detect_frozen``, runs of frames repeating their predecessor
    become ``FrozenRun`` records."""
    findings: list[Finding] = []
    runs: list[FrozenRun] = []
    prev: tuple[bytes, np.ndarray] | None = None
    run_start, run_identical = None, True
    t_s = stream.stamps_ns.astype(np.float64) / 1e9

    def close_run(i_last: int) -> None:
        if run_start is not None:
            runs.append(FrozenRun(name, run_start, i_last, float(t_s[run_start]), float(t_s[i_last]), run_identical))

    with ThreadPoolExecutor(max_workers=min(4, os.cpu_count() or 1)) as pool:
        for start in range(0, len(stream), DECODE_CHUNK):  # chunks keep memory bounded
            idx = range(start, min(start + DECODE_CHUNK, len(stream)))
            for i, d in zip(idx, pool.map(lambda k: _digest(stream, k, stride), idx)):
                if not isinstance(d, tuple):
                    if d is not None:
                        findings.append(d)
                    close_run(i - 1)
                    run_start, prev = None, None
                    continue
                if not detect_frozen:
                    continue
                identical = prev is not None and d[0] == prev[0]
                repeat = identical or (prev is not None and prev[1].shape == d[1].shape
                                       and float(np.mean(np.abs(d[1] - prev[1]))) < mad_counts)
                if repeat:
                    if run_start is None:
                        run_start, run_identical = i - 1, True
                    run_identical = run_identical and identical
                else:
                    close_run(i - 1)
                    run_start = None
                prev = d
    close_run(len(stream) - 1)
    return runs, findings


def _message(exc: DataError) -> str:
    """The message of a ``DataError`` without the location prefix its constructor adds."""
    where = (str(exc.path) + (f":{exc.line}" if exc.line is not None else "")
             + (f" (t={exc.t_ns} ns)" if exc.t_ns is not None else ""))
    return str(exc).removeprefix(where + ": ")


def _coverage(seq: Sequence) -> list[Finding]:
    """Warnings where the IMU or ground truth does not span the thermal stream."""
    out = []
    t0, t1 = int(seq.thermal.stamps_ns[0]), int(seq.thermal.stamps_ns[-1])
    imu = seq.imu.stamps_ns
    if imu[0] > t0 or imu[-1] < t1:
        out.append(Finding("warning", seq.root / "imu" / "data.csv",
                           f"IMU spans {imu[0]}..{imu[-1]} ns but thermal spans {t0}..{t1} ns"))
    if seq.groundtruth is not None:
        g = seq.groundtruth.stamps_s
        if g[0] > t0 / 1e9 + 1e-6 or g[-1] < t1 / 1e9 - 1e-6:
            out.append(Finding("warning", seq.root / "groundtruth.tum",
                               f"ground truth spans {g[0]:.6f}..{g[-1]:.6f} s but thermal spans "
                               f"{t0 / 1e9:.6f}..{t1 / 1e9:.6f} s"))
    return out


def _rates(streams: list[StreamSummary]) -> list[Finding]:
    """Warnings for measured rates off the nominal ones (IMU range and saturation are checked on reading)."""
    return [Finding("warning", Path(st.path),
                    f"measured rate {st.rate_measured_hz:.3f} Hz but sequence.yaml says {st.rate_nominal_hz:g} Hz")
            for st in streams
            if st.rate_nominal_hz and st.rate_measured_hz
            and abs(st.rate_measured_hz / st.rate_nominal_hz - 1) > RATE_TOLERANCE]


def validate_sequence(path: str | Path, *, frames: bool = True, mad_counts: float = FROZEN_MAD_COUNTS,
                      stride: int = FROZEN_STRIDE) -> ValidationReport:
    """Open and check the sequence at ``path``. Raises ``DataError`` for faults that stop it opening;
    everything else is a finding in the report (``report.ok`` is False on any error)."""
    seq = Sequence.open(path)
    s = seq.sensors
    streams = [_summary("thermal", seq.thermal.folder / "data.csv", seq.thermal.stamps_ns, s.thermal.rate_hz)]
    if seq.rgb is not None:
        streams.append(_summary("rgb", seq.rgb.folder / "data.csv", seq.rgb.stamps_ns, s.rgb.rate_hz))
    streams.append(_summary("imu", seq.root / "imu" / "data.csv", seq.imu.stamps_ns, s.imu.rate_hz))
    if seq.foot_imu is not None:
        rate = (s.foot_imu or s.imu).rate_hz
        streams.append(_summary("foot_imu", seq.root / "foot_imu" / "data.csv", seq.foot_imu.stamps_ns, rate))
    if seq.wheel is not None:
        streams.append(_summary("wheel", seq.root / "wheel" / "data.csv", seq.wheel.stamps_ns,
                                s.wheel.rate_hz if s.wheel else None))
    if seq.groundtruth is not None:
        streams.append(_summary("groundtruth", seq.root / "groundtruth.tum",
                                np.round(seq.groundtruth.stamps_s * 1e9).astype(np.int64), None))
    findings = list(seq.findings) + _coverage(seq) + _rates(streams)
    frozen: list[FrozenRun] = []
    if frames:
        runs, bad = check_frames(seq.thermal, "thermal", mad_counts=mad_counts, stride=stride)
        frozen += runs
        findings += bad
        if seq.rgb is not None:
            findings += check_frames(seq.rgb, "rgb", detect_frozen=False)[1]
    truth_nuc = (seq.truth or {}).get("nuc_freezes") if isinstance(seq.truth, dict) else None
    return ValidationReport(str(seq.root), seq.name, seq.platform, seq.tags, streams, frozen, findings, frames,
                            None if truth_nuc is None else [[float(a), float(b)] for a, b in truth_nuc])
