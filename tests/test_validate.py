"""``validate``: stream summary, frozen (NUC-like) thermal runs with known positions, JSON output, exit codes."""
from __future__ import annotations

import json

import numpy as np
import pytest

from hybrid_tio.core.sensors import (
    CameraSensor,
    ImuSensor,
    Radiometry,
    Sensors,
    WheelSensor,
)
from hybrid_tio.core.trajectory import Trajectory
from hybrid_tio.core.validate import validate_sequence
from hybrid_tio.core.writer import SequenceWriter
from tests.support.cli import run_cli

N, RATE, H, W = 24, 20.0, 24, 32


def _write(root, frozen_identical=(4, 9), frozen_near=(14, 17), gt_end_frame=N):
    """Thermal at 20 Hz with live noise (sigma 3 counts), a bit-identical run and a near-identical run."""
    rng = np.random.default_rng(0)
    cam = CameraSensor(RATE, W, H, [20.0, 20.0, W / 2, H / 2], radiometry=Radiometry())
    sensors = Sensors(thermal=cam, imu=ImuSensor(200.0, 1e-4, 1e-5, 1e-3, 1e-4),
                      rgb=CameraSensor(10.0, W, H, [20.0, 20.0, W / 2, H / 2]),
                      foot_imu=ImuSensor(100.0, 1e-4, 1e-5, 1e-3, 1e-4), wheel=WheelSensor(50.0))
    w = SequenceWriter(root, name="val", platform="robot", sensors=sensors)
    t_ns = 2_000_000_000 + (np.arange(N) * 50_000_000).astype(np.int64)
    scene = 20000 + rng.normal(0, 200, (H, W))
    prev = None
    for i, t in enumerate(t_ns):
        if frozen_identical[0] < i <= frozen_identical[1]:
            img = prev
        elif frozen_near[0] < i <= frozen_near[1]:
            img = prev.copy()
            img[rng.integers(0, H, 3), rng.integers(0, W, 3)] += 1  # a few LSBs differ
        else:
            img = np.round(scene + rng.normal(0, 3.0, (H, W))).astype(np.uint16)
        w.add_frame("thermal", int(t), img)
        prev = img
    for t in t_ns[::2]:
        w.add_frame("rgb", int(t), rng.integers(0, 255, (H, W, 3), dtype=np.uint8))
    imu_t = np.arange(t_ns[0] - 50_000_000, t_ns[-1] + 50_000_000, 5_000_000, dtype=np.int64)
    w.write_imu("imu", imu_t, np.zeros((len(imu_t), 3)), np.tile([0, 0, 9.81], (len(imu_t), 1)))
    w.write_imu("foot_imu", imu_t[::2], np.zeros((len(imu_t[::2]), 3)), np.tile([0, 0, 9.81], (len(imu_t[::2]), 1)))
    w.write_wheel(imu_t[::4], np.full(len(imu_t[::4]), 0.3), np.zeros(len(imu_t[::4])))
    w.write_groundtruth(Trajectory(t_ns[:gt_end_frame] / 1e9, np.repeat(np.eye(4)[None], gt_end_frame, axis=0)))
    return w.close(tags=["nuc"], truth={"time_offset_imu_s": 0.0, "nuc_freezes": [[2.2, 2.45]]})


def test_summary_and_frozen_runs(tmp_path):
    rep = validate_sequence(_write(tmp_path / "s"))
    assert rep.ok and rep.findings == []
    by = {s.name: s for s in rep.streams}
    assert list(by) == ["thermal", "rgb", "imu", "foot_imu", "wheel", "groundtruth"]
    assert by["thermal"].count == N and by["thermal"].duration_s == pytest.approx((N - 1) * 0.05)
    assert by["thermal"].rate_measured_hz == pytest.approx(20.0) and by["rgb"].rate_measured_hz == pytest.approx(10.0)
    assert by["imu"].rate_measured_hz == pytest.approx(200.0) and by["wheel"].rate_measured_hz == pytest.approx(50.0)
    assert all(s.n_gaps == 0 for s in rep.streams)
    got = [(r.i_first, r.i_last, r.identical) for r in rep.frozen]
    assert got == [(4, 9, True), (14, 17, False)]
    assert rep.frozen[0].duration_s == pytest.approx(0.25) and rep.frozen[0].n_frames == 6
    assert rep.truth_nuc_freezes == [[2.2, 2.45]]
    assert "simulator truth: 1 NUC freeze(s) [2.200, 2.450]" in rep.format_text()


def test_strict_threshold_finds_only_identical_run(tmp_path):
    rep = validate_sequence(_write(tmp_path / "s"), mad_counts=0.0)
    assert [(r.i_first, r.i_last) for r in rep.frozen] == [(4, 9)]


def test_gaps_and_coverage_warnings(tmp_path):
    seq = _write(tmp_path / "s", gt_end_frame=12)
    csv = seq / "thermal" / "data.csv"
    lines = csv.read_text().splitlines()
    csv.write_text("\n".join(lines[:11] + lines[15:]) + "\n")  # frames 10..13 gone: a 0.25 s gap
    rep = validate_sequence(seq)
    assert rep.ok  # warnings only
    msgs = [(f.level, f.line, f.message) for f in rep.findings]
    assert ("warning", 12, "gap of 0.250 s (5 periods)") in msgs
    assert any(f.path.name == "groundtruth.tum" and "ground truth spans" in f.message for f in rep.findings)
    assert {s.name: s.n_gaps for s in rep.streams}["thermal"] == 1


def test_cli_text_and_json(tmp_path, capsys):
    seq = _write(tmp_path / "s")
    code, out, err = run_cli(["validate", str(seq)], capsys)
    assert code == 0 and err == ""
    assert "frames 4-9 (6), t 2.200-2.450 s, 0.250 s, bit-identical" in out and "OK" in out
    code, out, _ = run_cli(["validate", "--json", str(seq)], capsys)
    d = json.loads(out)
    assert code == 0 and d["ok"] is True and len(d["frozen_runs"]) == 2 and d["frozen_runs"][1]["identical"] is False
    assert [s["name"] for s in d["streams"]][:3] == ["thermal", "rgb", "imu"]
    code, out, _ = run_cli(["validate", "--json", "--no-frames", str(seq)], capsys)
    assert json.loads(out)["frozen_runs"] == [] and json.loads(out)["frames_checked"] is False


def test_bad_rgb_frame_is_reported(tmp_path, capsys):
    import cv2

    seq = _write(tmp_path / "s")
    f = sorted((seq / "rgb" / "data").glob("*.png"))[2]
    cv2.imwrite(str(f), np.zeros((H, W), np.uint8))
    rep = validate_sequence(seq)
    assert not rep.ok and len(rep.findings) == 1
    assert "3 channels" in rep.findings[0].message and rep.findings[0].line == 4
    code, _, err = run_cli(["validate", "--json", str(seq)], capsys)
    assert code == 2 and f.name in err


def _set_gyro_x(seq, row: int, value: str) -> None:
    csv = seq / "imu" / "data.csv"
    lines = csv.read_text().splitlines()
    cells = lines[row].split(",")
    cells[1] = value
    lines[row] = ",".join(cells)
    csv.write_text("\n".join(lines) + "\n")


def test_rate_mismatch_and_saturation_warnings(tmp_path):
    seq = _write(tmp_path / "s")
    _set_gyro_x(seq, 20, "34.9")  # at the 34.9 rad/s gyro range: saturated, still used
    text = (seq / "sequence.yaml").read_text().replace("rate_hz: 50.0", "rate_hz: 40.0")  # the wheel
    (seq / "sequence.yaml").write_text(text)
    rep = validate_sequence(seq, frames=False)
    found = [(f.level, f.line, f.message) for f in rep.findings]
    assert rep.ok and ("warning", 21, "1 gyro sample(s) at the sensor range 34.9 rad s^-1 (saturated)") in found
    assert ("warning", None, "measured rate 50.000 Hz but sequence.yaml says 40 Hz") in found


@pytest.mark.parametrize("value", ["40.0", "1e20", "-1e6"])
def test_a_sample_beyond_the_range_is_an_error_with_its_line(tmp_path, capsys, value):
    seq = _write(tmp_path / "s")
    _set_gyro_x(seq, 20, value)
    rep = validate_sequence(seq, frames=False)
    errors = [f for f in rep.findings if f.level == "error"]
    assert not rep.ok and len(errors) == 1 and errors[0].line == 21 and errors[0].path.name == "data.csv"
    assert errors[0].message.startswith("1 gyro sample(s) beyond the sensor range 34.9 rad s^-1")
    assert "dropped" in errors[0].message
    assert not any("saturated" in f.message for f in rep.findings)
    code, _, err = run_cli(["validate", "--no-frames", str(seq)], capsys)
    assert code == 2 and "imu/data.csv:21" in err and "beyond the sensor range" in err
