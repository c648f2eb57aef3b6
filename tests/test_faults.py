"""Every bad-input row of docs/format.md, from the command line as a user meets it: the exit code, a
message naming the place (file and line, or field), no traceback, and no stale or partial output.

The sequences are the tiny hand-written ones of ``tests/support/sequences.py`` (IMU at 100 Hz from
0.9 s, ``imu/data.csv`` line ``n`` holds t = 0.9 s + (n - 2) * 10 ms; thermal at 10 Hz from 1.0 s,
``thermal/data.csv`` line ``n`` holds frame ``n - 2``). ``run`` uses the IMU-only mode, which needs
no network; the one image case runs the graph. Importer faults are in ``test_importers.py``.
"""
from __future__ import annotations

import json
import os
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

from hybrid_tio.app import runner
from hybrid_tio.core.sequence import WHEEL_HEADER
from hybrid_tio.core.trajectory import read_tum
from tests.support.cli import run_cli
from tests.support.sequences import write_tiny_sequence

Edit = Callable[[Path], None]


def edit_lines(path: Path, fn: Callable[[list[str]], list[str]]) -> None:
    path.write_text("\n".join(fn(path.read_text().splitlines())) + "\n")


def set_cell(csv: Path, line: int, column: int, value: str) -> None:
    """Set 1-based ``column`` of file line ``line``."""
    def edit(lines: list[str]) -> list[str]:
        cells = lines[line - 1].split(",")
        cells[column - 1] = value
        lines[line - 1] = ",".join(cells)
        return lines
    edit_lines(csv, edit)


def edit_yaml(seq: Path, fn: Callable[[dict], None]) -> None:
    meta = yaml.safe_load((seq / "sequence.yaml").read_text())
    fn(meta)
    (seq / "sequence.yaml").write_text(yaml.safe_dump(meta, sort_keys=False))


def imu(seq: Path) -> Path:
    return seq / "imu" / "data.csv"


def thermal(seq: Path) -> Path:
    return seq / "thermal" / "data.csv"


def yaml_line_of(seq: Path, text: str) -> int:
    lines = (seq / "sequence.yaml").read_text().splitlines()
    return next(i for i, line in enumerate(lines, start=1) if line.strip() == text)


def set_imu_rate(seq: Path) -> None:
    edit_lines(seq / "sequence.yaml", lambda L: [x.replace("rate_hz: 100.0", "rate_hz: fast") for x in L])


# (case, edit, the place the message must name (with {seq}), and the text after it)
FATAL: list[tuple[str, Edit, str, str]] = [
    ("missing sequence.yaml", lambda s: (s / "sequence.yaml").unlink(), "{seq}/sequence.yaml",
     "not a sequence folder: sequence.yaml not found"),
    ("invalid YAML", lambda s: (s / "sequence.yaml").write_text("name: tiny\nsensors: [unclosed\n"),
     "{seq}/sequence.yaml:3", "invalid YAML"),
    ("missing sensors.imu", lambda s: edit_yaml(s, lambda m: m["sensors"].pop("imu")), "{seq}/sequence.yaml",
     "sensors must contain at least 'thermal' and 'imu'"),
    ("missing sensors.thermal", lambda s: edit_yaml(s, lambda m: m["sensors"].pop("thermal")), "{seq}/sequence.yaml",
     "sensors must contain at least 'thermal' and 'imu'"),
    ("a sensor field that is not a number", set_imu_rate, "{seq}/sequence.yaml:{rate_line}",
     "sensors.imu.rate_hz: expected a number, got 'fast'"),
    ("wrong column count", lambda s: edit_lines(imu(s), lambda L: L[:4] + ["123,1,2"] + L[5:]), "{seq}/imu/data.csv:5",
     "expected 7 columns, got 3"),
    ("unparsable value", lambda s: set_cell(imu(s), 5, 3, "0.0x"), "{seq}/imu/data.csv:5 (t=930000000 ns)",
     "column 3: unparsable value '0.0x'"),
    ("non-unit quaternion in the ground truth",
     lambda s: edit_lines(s / "groundtruth.tum", lambda L: L[:2] + [L[2].rsplit(" ", 1)[0] + " 2.0"] + L[3:]),
     "{seq}/groundtruth.tum:3", "quaternion norm 2.0000 is not 1"),
    ("non-monotonic timestamp", lambda s: edit_lines(imu(s), lambda L: L[:10] + [L[11], L[10]] + L[12:]),
     "{seq}/imu/data.csv:12 (t=990000000 ns)", "non-monotonic timestamp 990000000 after 1000000000"),
    ("repeated IMU timestamp with different values",
     lambda s: edit_lines(imu(s), lambda L: L[:6] + [L[5].replace(",0,", ",0.5,", 1)] + L[6:]),
     "{seq}/imu/data.csv:7 (t=940000000 ns)", "duplicate timestamp with different values"),
    ("repeated image timestamp", lambda s: edit_lines(thermal(s), lambda L: L[:3] + [L[2]] + L[3:]),
     "{seq}/thermal/data.csv:4 (t=1100000000 ns)", "duplicate timestamp 1100000000 after 1100000000"),
    ("filename outside the stream folder",
     lambda s: edit_lines(thermal(s), lambda L: L[:2] + ["1100000000,../../sequence.yaml"] + L[3:]),
     "{seq}/thermal/data.csv:3 (t=1100000000 ns)", "filename '../../sequence.yaml' points outside thermal/data/"),
    ("empty stream", lambda s: edit_lines(imu(s), lambda L: L[:1]), "{seq}/imu/data.csv", "empty stream: no data rows"),
]


@pytest.mark.parametrize("case,edit,place,text", FATAL, ids=[c[0] for c in FATAL])
def test_a_fatal_fault_stops_validate_and_run_naming_the_place(tmp_path, capsys, case, edit, place, text):
    seq = write_tiny_sequence(tmp_path / "seq")
    rate_line = yaml_line_of(seq, "rate_hz: 100.0")
    edit(seq)
    where = place.format(seq=seq, rate_line=rate_line)
    code, out, err = run_cli(["validate", str(seq)], capsys)
    assert code == 2 and f"{where}: {text}" in err and out == ""
    code, _, err = run_cli(["run", "--mode", "imu", "--sequence", str(seq), "--out", str(tmp_path / "runs" / "imu")],
                           capsys)
    assert code == 2 and f"{where}: {text}" in err
    assert not (tmp_path / "runs").exists()  # a run that cannot read its input writes nothing


def test_a_rerun_on_an_unreadable_sequence_replaces_the_earlier_record(tmp_path, capsys):
    good, bad = write_tiny_sequence(tmp_path / "good"), write_tiny_sequence(tmp_path / "bad")
    set_cell(imu(bad), 5, 3, "0.0x")
    out = tmp_path / "out"
    run_imu(good, out, capsys)
    code, _, err = run_cli(["run", "--mode", "imu", "--sequence", str(bad), "--out", str(out)], capsys)
    assert code == 2 and f"{imu(bad)}:5 (t=930000000 ns): column 3: unparsable value" in err
    rec = json.loads((out / "run.json").read_text())
    assert (rec["sequence"], rec["status"], rec["frames"]) == (str(bad), "failed", None)
    assert "unparsable value" in rec["events"][-1]["message"] and [p.name for p in out.iterdir()] == ["run.json"]


def test_a_byte_order_mark_is_read_as_utf8(tmp_path, capsys):
    seq = write_tiny_sequence(tmp_path / "seq")
    for f in (imu(seq), thermal(seq), seq / "sequence.yaml", seq / "groundtruth.tum"):
        f.write_bytes(b"\xef\xbb\xbf" + f.read_bytes())
    code, out, err = run_cli(["validate", str(seq)], capsys)
    assert code == 0 and err == "" and "0 error(s), 0 warning(s), 0 repair(s): OK" in out


def test_an_import_stamps_file_with_a_byte_order_mark_is_read_as_utf8(tmp_path):
    from hybrid_tio.importers.folder import read_stamps

    stamps = tmp_path / "stamps.txt"
    stamps.write_bytes(b"\xef\xbb\xbf1600000000.5 a.png\n1600000000.6 b.png\n")
    t, names, _ = read_stamps(stamps, "auto")
    assert t.tolist() == [1600000000500000000, 1600000000600000000] and names == ["a.png", "b.png"]


def run_imu(seq: Path, out: Path, capsys) -> dict:
    code, _, err = run_cli(["run", "--mode", "imu", "--sequence", str(seq), "--out", str(out)], capsys)
    assert code == 0, err
    return json.loads((out / "run.json").read_text())


# rows the reader drops and bridges: validate calls them errors (a repair for identical duplicates),
# and every run records them as the same typed event, whatever the mode
DROPPED: list[tuple[str, Edit, int, int, str, str, int]] = [  # case, edit, line, t (ns), level, reason, samples
    ("NaN in the body IMU", lambda s: set_cell(imu(s), 9, 5, "nan"), 9, 970_000_000, "error", "non-finite value", 1),
    ("inf in the body IMU", lambda s: set_cell(imu(s), 9, 2, "-inf"), 9, 970_000_000, "error", "non-finite value", 1),
    ("accelerometer sample beyond the range", lambda s: set_cell(imu(s), 9, 5, "1e6"), 9, 970_000_000, "error",
     "beyond the sensor range", 1),
    ("two gyro samples beyond the range", lambda s: (set_cell(imu(s), 9, 2, "1e20"), set_cell(imu(s), 10, 4, "-40")),
     9, 970_000_000, "error", "beyond the sensor range", 2),
    ("identical duplicated row", lambda s: edit_lines(imu(s), lambda L: L[:9] + [L[8]] + L[9:]), 10, 970_000_000,
     "repair", "duplicated row", 1),
]


@pytest.mark.parametrize("case,edit,line,t_ns,level,reason,samples", DROPPED, ids=[c[0] for c in DROPPED])
def test_unusable_imu_rows_are_dropped_reported_and_recorded_by_the_run(tmp_path, capsys, case, edit, line, t_ns, level,
                                                                        reason, samples):
    seq = write_tiny_sequence(tmp_path / "seq")
    edit(seq)
    code, _, err = run_cli(["validate", str(seq)], capsys)
    assert code == (2 if level == "error" else 0) and f"[{level}] {imu(seq)}:{line} (t={t_ns} ns): " in err
    rec = run_imu(seq, tmp_path / "out", capsys)
    dropped = [e for e in rec["events"] if e["type"] == "imu_samples_dropped"]
    assert rec["status"] == "ok" and dropped == [
        {"type": "imu_samples_dropped", "t_s": pytest.approx(t_ns / 1e9),
         **({"t_end_s": pytest.approx(t_ns / 1e9 + 0.01)} if samples > 1 else {}),
         "message": f"{imu(seq)}:{line}", "stream": "imu", "samples": samples, "reason": reason}]
    assert rec["imu_samples"] == 70 - (samples if level == "error" else 0)


def test_a_long_imu_gap_is_an_error_and_an_event_of_every_run(tmp_path, capsys):
    seq = write_tiny_sequence(tmp_path / "seq", n_frames=40)
    edit_lines(imu(seq), lambda L: [x for x in L if x.startswith("#") or not 2e9 < int(x.split(",")[0]) < 4e9])
    code, _, err = run_cli(["validate", "--no-frames", str(seq)], capsys)
    assert code == 2 and f"[error] {imu(seq)}:113 (t=4000000000 ns): gap of 2.000 s (200 periods)" in err
    rec = run_imu(seq, tmp_path / "out", capsys)
    assert [e for e in rec["events"] if e["type"] == "imu_gap"] == [
        {"type": "imu_gap", "t_s": 2.0, "t_end_s": 4.0, "stream": "imu", "duration_s": 2.0}]


def add_wheel(seq: Path) -> Path:
    """A wheel stream at 50 Hz (and its sensors.wheel entry); returns its CSV."""
    csv = seq / "wheel" / "data.csv"
    csv.parent.mkdir()
    rows = [f"{t},0.3,0" for t in range(900_000_000, 1_600_000_000, 20_000_000)]
    csv.write_text("\n".join([WHEEL_HEADER, *rows]) + "\n")
    edit_yaml(seq, lambda m: m["sensors"].update(wheel={"rate_hz": 50.0}))
    return csv


def test_a_nan_wheel_row_is_dropped_reported_and_recorded(tmp_path, capsys):
    seq = write_tiny_sequence(tmp_path / "seq")
    set_cell(add_wheel(seq), 4, 2, "nan")
    code, _, err = run_cli(["validate", "--no-frames", str(seq)], capsys)
    assert code == 2 and f"[error] {seq}/wheel/data.csv:4 (t=940000000 ns): 1 row(s) with NaN/inf dropped" in err
    rec = run_imu(seq, tmp_path / "out", capsys)
    assert [e for e in rec["events"] if e["type"] == "wheel_samples_dropped"] == [
        {"type": "wheel_samples_dropped", "t_s": 0.94, "message": f"{seq}/wheel/data.csv:4", "stream": "wheel",
         "samples": 1, "reason": "non-finite value"}]


WARNINGS: list[tuple[str, Edit, str]] = [
    ("a thermal gap of 3 periods", lambda s: edit_lines(thermal(s), lambda L: L[:3] + L[5:]),
     "{seq}/thermal/data.csv:4 (t=1400000000 ns): gap of 0.300 s (3 periods)"),
    ("IMU not spanning the thermal stream", lambda s: edit_lines(imu(s), lambda L: L[:60]),
     "{seq}/imu/data.csv: IMU spans 900000000..1480000000 ns but thermal spans"),
    ("ground truth not spanning the thermal stream", lambda s: edit_lines(s / "groundtruth.tum", lambda L: L[:-2]),
     "{seq}/groundtruth.tum: ground truth spans 1.000000..1.300000 s but thermal spans 1.000000..1.500000 s"),
    ("a measured rate off rate_hz",
     lambda s: edit_lines(s / "sequence.yaml", lambda L: [x.replace("rate_hz: 10.0", "rate_hz: 12.0") for x in L]),
     "{seq}/thermal/data.csv: measured rate 10.000 Hz but sequence.yaml says 12 Hz"),
    ("a gyro sample at the range", lambda s: set_cell(imu(s), 20, 3, "34.9"),
     "{seq}/imu/data.csv:20 (t=1080000000 ns): 1 gyro sample(s) at the sensor range 34.9 rad s^-1 (saturated)"),
]


@pytest.mark.parametrize("case,edit,finding", WARNINGS, ids=[c[0] for c in WARNINGS])
def test_a_warning_names_the_place_and_passes(tmp_path, capsys, case, edit, finding):
    seq = write_tiny_sequence(tmp_path / "seq")
    edit(seq)
    code, out, err = run_cli(["validate", str(seq)], capsys)
    assert code == 0 and "OK" in out and f"[warning] {finding.format(seq=seq)}" in err


def test_a_rerun_that_fails_leaves_only_its_own_failed_record(tmp_path, capsys):
    first, second = write_tiny_sequence(tmp_path / "a"), write_tiny_sequence(tmp_path / "b")
    out = tmp_path / "out"
    run_imu(first, out, capsys)
    (out / "covariance.csv").write_text("# from an earlier graph run\n")
    (out / "notes.txt").write_text("mine")
    assert {"trajectory.tum", "config.yaml"} <= {p.name for p in out.iterdir()}
    code, _, err = run_cli(["run", "--mode", "zupt", "--sequence", str(second), "--out", str(out)], capsys)
    assert code == 2 and f"{second}/foot_imu/data.csv: zupt mode needs a foot-mounted IMU" in err
    rec = json.loads((out / "run.json").read_text())
    assert (rec["mode"], rec["sequence"], rec["status"]) == ("zupt", str(second), "failed")
    assert "needs a foot-mounted IMU" in rec["events"][-1]["message"]
    assert sorted(p.name for p in out.iterdir()) == ["notes.txt", "run.json"]  # the user's own file stays


def test_a_run_records_its_resolved_config(tmp_path, capsys):
    seq = write_tiny_sequence(tmp_path / "seq")
    code, _, _ = run_cli(["run", "--mode", "imu", "--sequence", str(seq), "--out", str(tmp_path / "o"),
                          "--set", "output_rate_hz=20"], capsys)
    rec = json.loads((tmp_path / "o" / "run.json").read_text())
    assert code == 0 and rec["config"]["output_rate_hz"] == 20.0
    assert yaml.safe_load((tmp_path / "o" / "config.yaml").read_text()) == rec["config"]


def test_an_interrupted_run_leaves_a_failed_record_and_no_results(tmp_path, monkeypatch):
    seq = write_tiny_sequence(tmp_path / "seq")
    runner.run("imu", seq, tmp_path / "out")

    def interrupted(seq, opts):
        raise KeyboardInterrupt

    monkeypatch.setattr(runner, "resolve_mode", lambda mode: interrupted)
    with pytest.raises(KeyboardInterrupt):
        runner.run("imu", seq, tmp_path / "out")
    rec = json.loads((tmp_path / "out" / "run.json").read_text())
    assert rec["status"] == "failed" and rec["events"][-1]["message"] == "interrupted (KeyboardInterrupt)"
    assert [p.name for p in (tmp_path / "out").iterdir()] == ["run.json"]


def test_an_output_that_cannot_be_created_is_refused_before_the_work(tmp_path, capsys):
    seq = write_tiny_sequence(tmp_path / "seq")
    (tmp_path / "file").write_text("")
    out = tmp_path / "file" / "runs" / "imu"
    code, _, err = run_cli(["run", "--mode", "imu", "--sequence", str(seq), "--out", str(out)], capsys)
    assert code == 2 and f"error: {out}: cannot write here (Not a directory)" in err


def test_an_output_the_system_refuses_is_refused_before_the_estimate(tmp_path, capsys, monkeypatch):
    """A refusal made by the OS call the write probe uses, into a folder holding an earlier run: its results stay as
    they were and the estimator never starts (the next test meets a real refusal)."""
    import tempfile

    seq = write_tiny_sequence(tmp_path / "seq")
    out = tmp_path / "out"
    run_imu(seq, out, capsys)
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    calls = []
    monkeypatch.setattr(runner, "resolve_mode", lambda mode: lambda seq, opts: calls.append(mode))

    def refuse(*args, **kwargs):
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(tempfile, "TemporaryFile", refuse)
    code, _, err = run_cli(["run", "--mode", "imu", "--sequence", str(seq), "--out", str(out)], capsys)
    assert code == 2 and f"error: {out}: cannot write here (Permission denied)" in err
    assert calls == [] and {p.name: p.read_bytes() for p in out.iterdir()} == before


def test_a_read_only_output_is_refused_before_the_work(tmp_path, capsys):
    """A folder the OS refuses to write into: read-only permission bits, or, for root (whom permission bits do not
    stop), sysfs, which refuses new files to everyone."""
    seq = write_tiny_sequence(tmp_path / "seq")
    if os.geteuid() != 0:
        out = tmp_path / "ro"
        out.mkdir()
        out.chmod(0o555)
    elif Path("/sys/kernel").is_dir():
        out = Path("/sys/kernel")
    else:
        pytest.skip("running as root without sysfs: no folder refuses root's writes")
    before = sorted(p.name for p in out.iterdir())
    try:
        code, _, err = run_cli(["run", "--mode", "imu", "--sequence", str(seq), "--out", str(out)], capsys)
    finally:
        if out.is_relative_to(tmp_path):
            out.chmod(0o755)
    assert code == 2 and f"error: {out}: cannot write here (Permission denied)" in err, err
    assert sorted(p.name for p in out.iterdir()) == before


def test_image_faults_name_the_csv_line_and_the_png_and_clear_an_earlier_graph_run(tmp_path, capsys):
    seq = write_tiny_sequence(tmp_path / "seq", width=128, height=96, n_frames=12)  # the shipped model's input size
    set_cell(imu(seq), 30, 5, "1e20")  # the graph killer: dropped before any estimator sees it
    out = tmp_path / "out"
    code, _, err = run_cli(["run", "--mode", "graph", "--sequence", str(seq), "--out", str(out)], capsys)
    rec = json.loads((out / "run.json").read_text())
    assert code == 0 and rec["status"] == "ok" and (out / "covariance.csv").is_file(), err
    assert [e["samples"] for e in rec["events"] if e["type"] == "imu_samples_dropped"] == [1]
    est = read_tum(out / "trajectory.tum")
    assert np.abs(est.positions).max() < 0.05  # the body is at rest: a bridged sample leaves no trace
    png = sorted((seq / "thermal" / "data").glob("*.png"))[4]
    png.write_bytes(png.read_bytes()[:40])
    place = f"{thermal(seq)}:6 (t={png.stem} ns): image {png}: corrupt or unreadable"
    code, _, err = run_cli(["validate", str(seq)], capsys)
    assert code == 2 and f"[error] {place}" in err
    code, _, err = run_cli(["run", "--mode", "graph", "--sequence", str(seq), "--out", str(out)], capsys)
    assert code == 2 and place in err
    assert json.loads((out / "run.json").read_text())["status"] == "failed"
    assert [p.name for p in out.iterdir()] == ["run.json"]  # no trajectory or covariance of the earlier run
    png.unlink()
    code, _, err = run_cli(["validate", "--no-frames", str(seq)], capsys)
    assert code == 2 and f"[error] {thermal(seq)}:6 (t={png.stem} ns): 1 image file(s) missing, first {png.name}" in err


@pytest.mark.parametrize("image,problem", [
    (np.zeros((12, 16), np.uint8), "thermal frames must be 16-bit raw counts, got uint8"),
    (np.zeros((12, 16, 3), np.uint16), "thermal frames must have 1 channel, got 3"),
    (np.zeros((10, 16), np.uint16), "frame is 16x10 px, sequence.yaml says 16x12"),
], ids=["bit depth", "channels", "size"])
def test_a_malformed_frame_names_its_csv_line_and_its_png(tmp_path, capsys, image, problem):
    seq = write_tiny_sequence(tmp_path / "seq")
    png = sorted((seq / "thermal" / "data").glob("*.png"))[2]
    cv2.imwrite(str(png), image)
    code, _, err = run_cli(["validate", str(seq)], capsys)
    assert code == 2 and f"[error] {thermal(seq)}:4 (t={png.stem} ns): image {png}: {problem}" in err


def test_end2end_records_the_input_repairs_as_every_mode_does(tmp_path, capsys):
    seq = write_tiny_sequence(tmp_path / "seq", width=128, height=96, n_frames=12)  # the shipped model's input size
    set_cell(imu(seq), 9, 5, "nan")
    edit_lines(imu(seq), lambda L: [x for x in L if x.startswith("#") or not 1.2e9 < int(x.split(",")[0]) < 1.8e9])
    out = tmp_path / "out"
    code, _, err = run_cli(["run", "--mode", "end2end", "--sequence", str(seq), "--out", str(out)], capsys)
    assert code == 0, err
    events = json.loads((out / "run.json").read_text())["events"]
    kept = {"imu_samples_dropped", "imu_gap"}
    inputs = [(e["type"], e["t_s"], e.get("t_end_s")) for e in events if e["type"] in kept]
    assert inputs == [("imu_samples_dropped", 0.97, None), ("imu_gap", 1.2, 1.8)]
