"""The sequence reader and writer: a round trip, and every kind of bad input gets a clear error naming
the file and the line or timestamp, from the library and from the CLI (exit 2, stderr, no traceback)."""
from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from hybrid_tio.core.errors import DataError
from hybrid_tio.core.sequence import ImuData, Sequence
from tests.support.cli import run_cli
from tests.support.sequences import write_tiny_sequence


def edit_lines(path: Path, fn) -> None:
    lines = path.read_text().splitlines()
    path.write_text("\n".join(fn(lines)) + "\n")


@pytest.fixture
def seq(tmp_path) -> Path:
    return write_tiny_sequence(tmp_path / "seq")


def test_round_trip_and_lazy_access(seq):
    s = Sequence.open(seq)
    assert (s.name, s.platform, s.tags, len(s.thermal), len(s.imu)) == ("tiny", "handheld", ["test"], 6, 70)
    assert s.findings == []
    img = s.thermal.load(2)
    assert img.dtype == np.uint16 and img.shape == (12, 16)
    assert s.thermal.index_at(int(s.thermal.stamps_ns[3]) + 40_000_000) == 3
    w = s.imu_between(1_000_000_000, 1_100_000_000)
    assert len(w) == 11 and w.stamps_ns[0] == 1_000_000_000 and w.stamps_ns[-1] == 1_100_000_000
    np.testing.assert_allclose(w.accel, np.tile([0, 0, 9.80665], (11, 1)))
    assert len(s.groundtruth) == 6 and s.groundtruth.stamps_s[0] == pytest.approx(1.0)


def test_kept_frames_are_decoded_once_read_only_and_within_the_budget(seq):
    s = Sequence.open(seq)
    frame_bytes = s.thermal.load(0).nbytes
    fresh = s.thermal.load(0)
    assert fresh is not s.thermal.load(0) and fresh.flags.writeable  # nothing kept by default
    s.thermal.keep_decoded(2 * frame_bytes)
    first = [s.thermal.load(i) for i in range(3)]
    assert s.thermal.load(0) is first[0] and s.thermal.load(1) is first[1]
    assert s.thermal.load(2) is not first[2]  # the budget held two frames
    assert not first[0].flags.writeable and first[2].flags.writeable
    np.testing.assert_array_equal(first[0], fresh)
    s.thermal.keep_decoded(0)
    assert s.thermal.load(0) is not first[0]


def _thermal_file(seq: Path, i: int) -> Path:
    return sorted((seq / "thermal" / "data").glob("*.png"))[i]


def test_missing_png(seq, capsys):
    f = _thermal_file(seq, 3)
    f.unlink()
    s = Sequence.open(seq)
    assert [x.level for x in s.findings] == ["error"] and s.findings[0].line == 5  # header + 4 rows
    with pytest.raises(DataError, match=rf"thermal/data.csv:5 \(t={f.stem} ns\): image {f.name} is missing"):
        s.thermal.load(3)
    code, _, err = run_cli(["validate", str(seq)], capsys)
    assert code == 2 and "thermal/data.csv:5" in err and "missing" in err


def test_corrupt_png(seq, capsys):
    f = _thermal_file(seq, 1)
    f.write_bytes(f.read_bytes()[:40])  # truncated file
    with pytest.raises(DataError, match=rf"thermal/data.csv:3 \(t={f.stem} ns\): image .*{f.name}: corrupt"):
        Sequence.open(seq).thermal.load(1)
    code, _, err = run_cli(["validate", str(seq)], capsys)
    assert code == 2 and f.name in err and "corrupt" in err


@pytest.mark.parametrize("img,match", [(np.zeros((12, 16), np.uint8), "16-bit"),
                                       (np.zeros((12, 16, 3), np.uint16), "1 channel"),
                                       (np.zeros((10, 16), np.uint16), "16x10 px")])
def test_wrong_bit_depth_channels_or_size(seq, capsys, img, match):
    f = _thermal_file(seq, 0)
    cv2.imwrite(str(f), img)
    with pytest.raises(DataError, match=match):
        Sequence.open(seq).thermal.load(0)
    code, _, err = run_cli(["validate", str(seq)], capsys)
    assert code == 2 and f"thermal/data.csv:2 (t={f.stem} ns): image {f}: " in err and match in err


def test_non_monotonic_and_duplicate_timestamps(seq, capsys):
    imu = seq / "imu" / "data.csv"
    edit_lines(imu, lambda L: L[:10] + [L[11], L[10]] + L[12:])
    with pytest.raises(DataError,
                       match=r"imu/data.csv:12 \(t=990000000 ns\): non-monotonic timestamp 990000000 after 1000000000"):
        Sequence.open(seq)
    code, _, err = run_cli(["validate", str(seq)], capsys)
    assert code == 2 and "imu/data.csv:12" in err and "non-monotonic" in err

    seq2 = write_tiny_sequence(seq.parent / "b")
    csv = seq2 / "thermal" / "data.csv"
    edit_lines(csv, lambda L: L[:3] + [L[2]] + L[3:])
    with pytest.raises(DataError, match=r"thermal/data.csv:4 .*duplicate timestamp"):
        Sequence.open(seq2)


def test_duplicated_imu_row_is_a_reported_repair(seq, capsys):
    edit_lines(seq / "imu" / "data.csv", lambda L: L[:6] + [L[5]] + L[6:])
    s = Sequence.open(seq)
    assert len(s.imu) == 70
    assert [(f.level, f.line) for f in s.findings] == [("repair", 7)]
    code, out, err = run_cli(["validate", str(seq)], capsys)
    assert code == 0 and "1 repair(s)" in out and "dropped 1 duplicated row" in err
    edit_lines(seq / "imu" / "data.csv", lambda L: L[:6] + [L[5].replace(",0,", ",0.5,", 1)] + L[7:])
    with pytest.raises(DataError, match=r"imu/data\.csv:7 .*duplicate timestamp with different values"):
        Sequence.open(seq)


def test_imu_gap_of_two_seconds(tmp_path, capsys):
    seq = write_tiny_sequence(tmp_path / "s", n_frames=40)  # 4 s of data
    imu = seq / "imu" / "data.csv"
    lines = imu.read_text().splitlines()
    t = np.array([int(x.split(",")[0]) for x in lines[1:]])
    hole = (t > 2_000_000_000) & (t < 4_000_000_000)
    imu.write_text("\n".join([lines[0]] + [x for x, h in zip(lines[1:], hole) if not h]) + "\n")
    s = Sequence.open(seq)
    assert s.imu.gaps == [(2_000_000_000, 4_000_000_000)]
    err = [f for f in s.findings if f.level == "error"]
    assert len(err) == 1 and err[0].t_ns == 4_000_000_000 and "gap of 2.000 s" in err[0].message
    code, _, stderr = run_cli(["validate", str(seq)], capsys)
    assert code == 2 and "t=4000000000 ns" in stderr and "gap of 2.000 s" in stderr


def test_nan_row(seq, capsys):
    edit_lines(seq / "imu" / "data.csv", lambda L: L[:8] + [L[8].replace(",9.80665", ",nan", 1)] + L[9:])
    s = Sequence.open(seq)
    assert len(s.imu) == 69 and np.all(np.isfinite(s.imu.accel))
    f = s.findings[0]
    assert (f.level, f.line) == ("error", 9) and "NaN" in f.message
    code, _, err = run_cli(["validate", "--no-frames", str(seq)], capsys)
    assert code == 2 and "imu/data.csv:9" in err


@pytest.mark.parametrize("name", ["../../sequence.yaml", "/etc/hostname", "../data.csv", ""])
def test_filename_outside_the_folder(seq, capsys, name):
    edit_lines(seq / "thermal" / "data.csv", lambda L: L[:2] + [L[2].split(",")[0] + "," + name] + L[3:])
    with pytest.raises(DataError, match=r"thermal/data.csv:3 .*points outside thermal/data/"):
        Sequence.open(seq)
    code, _, err = run_cli(["validate", str(seq)], capsys)
    assert code == 2 and "thermal/data.csv:3" in err


@pytest.mark.parametrize("stream", ["thermal", "imu"])
def test_empty_stream(seq, capsys, stream):
    edit_lines(seq / stream / "data.csv", lambda L: L[:1])
    with pytest.raises(DataError, match=rf"{stream}/data.csv: empty stream"):
        Sequence.open(seq)
    code, _, err = run_cli(["validate", str(seq)], capsys)
    assert code == 2 and "empty stream" in err


def test_bad_rows_and_yaml(seq, capsys):
    edit_lines(seq / "imu" / "data.csv", lambda L: L[:4] + ["123,1,2"] + L[5:])
    with pytest.raises(DataError, match=r"imu/data.csv:5: expected 7 columns, got 3"):
        Sequence.open(seq)
    (seq / "sequence.yaml").write_text("name: [unclosed\n")
    with pytest.raises(DataError, match=r"sequence.yaml:\d+: invalid YAML"):
        Sequence.open(seq)
    (seq / "sequence.yaml").unlink()
    code, _, err = run_cli(["validate", str(seq)], capsys)
    assert code == 2 and "sequence.yaml not found" in err


def test_writer_orders_rows_refuses_duplicates_and_takes_sensors_at_close(tmp_path):
    from hybrid_tio.core.sensors import CameraSensor, ImuSensor, Sensors
    from hybrid_tio.core.writer import SequenceWriter

    w = SequenceWriter(tmp_path / "w", name="w", platform="robot", sensors=None)
    for t in (300, 100, 200):  # out of order, as bags deliver them
        w.add_frame("thermal", t, np.full((4, 5), t, np.uint16))
    with pytest.raises(ValueError, match="already added"):
        w.add_frame("thermal", 200, np.zeros((4, 5), np.uint16))
    w.write_imu("imu", np.array([50, 150, 250, 350]), np.zeros((4, 3)), np.zeros((4, 3)))
    assert not (tmp_path / "w" / "sequence.yaml").exists()  # unfinished until close()
    with pytest.raises(ValueError, match="no sensors"):
        w.close()
    sensors = Sensors(thermal=CameraSensor(1e7, 5, 4, [1.0, 1.0, 2.5, 2.0]), imu=ImuSensor(1e7, 1e-4, 1e-5, 1e-3, 1e-4))
    w.close(sensors=sensors)
    s = Sequence.open(tmp_path / "w")
    assert s.thermal.stamps_ns.tolist() == [100, 200, 300] and s.thermal.load(2)[0, 0] == 300
    assert s.platform == "robot" and s.sensors.thermal.intrinsics == [1.0, 1.0, 2.5, 2.0]


def test_a_byte_order_mark_is_accepted(seq):
    for csv in (seq / "imu" / "data.csv", seq / "thermal" / "data.csv"):
        csv.write_bytes(b"\xef\xbb\xbf" + csv.read_bytes())
    (seq / "sequence.yaml").write_bytes(b"\xef\xbb\xbf" + (seq / "sequence.yaml").read_bytes())
    s = Sequence.open(seq)
    assert (len(s.imu), len(s.thermal), s.findings) == (70, 6, [])


def test_an_unparsable_value_names_its_column(seq):
    edit_lines(seq / "imu" / "data.csv", lambda L: L[:4] + [L[4].replace(",9.80665", ",9.8O665", 1)] + L[5:])
    with pytest.raises(DataError, match=r"imu/data.csv:5 \(t=\d+ ns\): column 7: unparsable value '9.8O665'"):
        Sequence.open(seq)


@pytest.mark.parametrize("field,value",
                         [("rate_hz", "fast"), ("gyro_noise_density", "[1, 2]"), ("saturation_accel", "true")])
def test_a_bad_sensor_field_names_the_field_and_its_line(seq, capsys, field, value):
    yml = seq / "sequence.yaml"
    lines = yml.read_text().splitlines()
    imu_at = lines.index("  imu:")
    k = next(i for i in range(imu_at, len(lines)) if lines[i].strip().startswith(f"{field}:"))
    lines[k] = f"    {field}: {value}"
    yml.write_text("\n".join(lines) + "\n")
    with pytest.raises(DataError, match=rf"sequence.yaml:{k + 1}: sensors.imu.{field}: expected a number, got "):
        Sequence.open(seq)
    code, _, err = run_cli(["validate", str(seq)], capsys)
    assert code == 2 and f"sequence.yaml:{k + 1}: sensors.imu.{field}" in err


def test_unusable_imu_rows_are_dropped_and_become_input_events(seq):
    def edit(L):
        for row, accel_x in ((6, "1e6"), (7, "1e20"), (12, "nan")):  # file lines 7, 8 and 13
            cells = L[row].split(",")
            cells[4] = accel_x
            L[row] = ",".join(cells)
        return L
    edit_lines(seq / "imu" / "data.csv", edit)
    s = Sequence.open(seq)
    assert len(s.imu) == 67 and np.abs(s.imu.accel).max() < 10
    events = [e.to_dict() for e in s.input_events()]
    csv = seq / "imu" / "data.csv"
    assert events == [
        {"type": "imu_samples_dropped", "t_s": 0.95, "t_end_s": 0.96, "message": f"{csv}:7", "stream": "imu",
         "samples": 2,
         "reason": "beyond the sensor range"},
        {"type": "imu_samples_dropped", "t_s": 1.01, "message": f"{csv}:13", "stream": "imu", "samples": 1,
         "reason": "non-finite value"},
    ]
    assert [(f.level, f.line) for f in s.findings if f.level == "error"] == [("error", 13), ("error", 7)]


def test_a_long_imu_hole_is_an_input_event(tmp_path):
    seq = write_tiny_sequence(tmp_path / "s", n_frames=40)
    edit_lines(seq / "imu" / "data.csv",
               lambda L: [x for x in L if x.startswith("#") or not 2e9 < int(x.split(",")[0]) < 4e9])
    assert [e.to_dict() for e in Sequence.open(seq).input_events()] == [
        {"type": "imu_gap", "t_s": 2.0, "t_end_s": 4.0, "stream": "imu", "duration_s": 2.0}]


def test_resample_of_a_window_equals_interpolating_the_whole_stream_exactly():
    rng = np.random.default_rng(5)
    t = np.cumsum(rng.integers(4_000_000, 6_000_000, 500)).astype(np.int64)
    imu = ImuData(t, rng.normal(size=(500, 3)), rng.normal(size=(500, 3)))
    ts = t.astype(np.float64)
    for start in (-3, 0, 100, 497, 510):  # before the stream, inside it, past its end (clamped)
        idx = np.clip(np.arange(start, start + 12), 0, 499)
        q = np.r_[t[idx] + rng.integers(-2_000_000, 2_000_000, 12), t[idx]]  # between samples and on them
        g, a = imu.resample(q)
        np.testing.assert_array_equal(g, np.stack([np.interp(q, ts, imu.gyro[:, k]) for k in range(3)], axis=1))
        np.testing.assert_array_equal(a, np.stack([np.interp(q, ts, imu.accel[:, k]) for k in range(3)], axis=1))
    assert imu.resample(np.zeros(0, np.int64))[0].shape == (0, 3)
