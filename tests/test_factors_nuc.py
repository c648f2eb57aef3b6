"""NUC freeze detection on a synthetic thermal stream with known freezes; effect on learned factors."""
from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
import pytest

from hybrid_tio.core.errors import DataError
from hybrid_tio.core.relpose import RelativePose
from hybrid_tio.core.sensors import CameraSensor, ImuSensor, Radiometry, Sensors
from hybrid_tio.core.sequence import ImageStream, Sequence
from hybrid_tio.core.writer import SequenceWriter
from hybrid_tio.factors import nuc
from hybrid_tio.factors.graph_config import NucConfig
from hybrid_tio.factors.nuc import apply_freezes, detect_freezes, frame_changes, precision_recall, widen

RATE = 10.0
T0_NS = 1_000_000_000


def write_stream(root, n=160, freezes=((30, 8), (90, 5), (130, 12)), static=(50, 75), seed=0):
    """Moving texture with 2-count temporal noise. ``freezes``: (first frozen frame, length): those
    frames repeat the previous one exactly, then the offsets step by +40 counts. Frames in ``static``
    see a still scene (noise only), which must not look frozen. Returns (folder, true freezes in s)."""
    rng = np.random.default_rng(seed)
    H, W = 24, 32
    tex = rng.normal(0, 200, (H, 4 * W + n))
    sensors = Sensors(thermal=CameraSensor(RATE, W, H, [20.0, 20.0, W / 2, H / 2], radiometry=Radiometry()),
                      imu=ImuSensor(200.0, 1e-4, 1e-5, 1e-3, 1e-4))
    w = SequenceWriter(root, name="nuc", platform="handheld", sensors=sensors)
    offset, frozen_left, shift, last = 16000.0, 0, 0, None
    starts = {s: L for s, L in freezes}
    truth = []
    for i in range(n):
        t = T0_NS + int(i * 1e9 / RATE)
        if i in starts:
            frozen_left = starts[i]
            truth.append([t / 1e9, (t + (starts[i] - 1) * 1e9 / RATE) / 1e9])
        if frozen_left:
            img = last
            frozen_left -= 1
            if frozen_left == 0:
                offset += 40.0
        else:
            if not (static[0] <= i < static[1]):
                shift += 1
            img = np.clip(offset + tex[:, shift : shift + W] + rng.normal(0, 2.0, (H, W)), 0, 65535).astype(np.uint16)
        w.add_frame("thermal", t, img)
        last = img
    st = np.arange(T0_NS - 10**8, T0_NS + int(n * 1e8) + 10**8, 5_000_000)
    w.write_imu("imu", st, np.zeros((len(st), 3)), np.tile([0, 0, 9.81], (len(st), 1)))
    return w.close(truth={"nuc_freezes": truth}), truth


def test_detects_known_freezes_with_full_precision_and_recall(tmp_path):
    root, truth = write_stream(tmp_path / "seq")
    seq = Sequence.open(root)
    cfg = NucConfig(stride=1)  # every pixel: consecutive frames then share most of the texture
    mad, level = frame_changes(seq.thermal, cfg.stride)
    found = detect_freezes(seq.thermal.stamps_ns, mad, cfg, level)
    detected = [(f.t_start_ns / 1e9, f.t_end_ns / 1e9) for f in found]
    p, r = precision_recall(detected, [tuple(t) for t in seq.truth["nuc_freezes"]])
    assert (p, r) == (1.0, 1.0)
    coarse = detect_freezes(seq.thermal.stamps_ns, frame_changes(seq.thermal, 4)[0], NucConfig(stride=4))
    assert [(f.t_start_ns, f.t_end_ns) for f in coarse] == [(f.t_start_ns, f.t_end_ns) for f in found]
    assert [f.frames for f in found] == [8, 5, 12]
    for f, (a, b) in zip(found, truth):  # from the last live frame to the first new one
        assert f.t_start_ns == pytest.approx(a * 1e9 - 1e8, abs=1) and f.t_end_ns == pytest.approx(b * 1e9 + 1e8, abs=1)
        assert f.offset_step_counts == pytest.approx(40.0, abs=8.0)  # plus the texture's level change


def test_precision_recall_counts_misses_and_false_alarms():
    truth = [(1.0, 2.0), (5.0, 6.0)]
    assert precision_recall([(1.5, 1.6), (3.0, 3.2)], truth) == (0.5, 0.5)
    assert precision_recall([], truth)[1] == 0.0
    assert np.isnan(precision_recall([], truth)[0])


def test_factors_spanning_a_freeze_are_dropped_or_inflated():
    meas = [RelativePose(t, t + 100, np.eye(4), np.eye(6)) for t in range(0, 1000, 100)]
    iv = [(250, 420)]
    kept, hit = apply_freezes(meas, iv, NucConfig(action="drop"))
    assert [m.t0_ns for m in hit] == [200, 300, 400] and len(kept) == 7
    kept, hit = apply_freezes(meas, iv, NucConfig(action="inflate", inflate=100.0))
    assert len(kept) == 10 and [m.cov[0, 0] for m in kept][2:5] == [100.0, 100.0, 100.0]
    assert widen([type("F", (), {"t_start_ns": 1000, "t_end_ns": 2000})()], 1e-6) == [(0, 3000)]


class _ArrayStream(ImageStream):
    """Frames from memory (a test stand-in for a decoded stream)."""

    def __init__(self, frames: list[np.ndarray]):
        stamps = np.arange(len(frames), dtype=np.int64) * 10**8
        super().__init__(Path("mem/thermal"), stamps, [], np.zeros(0), "thermal")
        self.frames = frames

    def load(self, i: int) -> np.ndarray:
        return self.frames[i]


def test_frame_changes_in_chunks_are_the_per_frame_values_exactly(monkeypatch):
    rng = np.random.default_rng(3)
    frames = [rng.integers(16000, 17000, (12, 16)).astype(np.uint16) for _ in range(11)]
    mad_ref = [np.nan] + [float(np.mean(np.abs(b[::2, ::2].astype(np.float32) - a[::2, ::2].astype(np.float32))))
                          for a, b in itertools.pairwise(frames)]
    level_ref = [float(np.median(f[::2, ::2].astype(np.float32))) for f in frames]
    for chunk in (1, 3, 11, 256):
        monkeypatch.setattr(nuc, "FRAME_CHUNK", chunk)
        mad, level = frame_changes(_ArrayStream(frames), 2)
        np.testing.assert_array_equal(mad, mad_ref)
        np.testing.assert_array_equal(level, level_ref)
    frames[7] = frames[7][:, :8]
    monkeypatch.setattr(nuc, "FRAME_CHUNK", 7)  # the odd frame opens a chunk: compared with the last one before
    with pytest.raises(DataError, match=r"mem/thermal/data.csv \(t=700000000 ns\): frame 7 has shape \(6, 4\), "
                                        r"previous \(6, 8\)"):
        frame_changes(_ArrayStream(frames), 2)
