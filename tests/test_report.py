"""``hybrid-tio report`` on a tiny synthetic runs folder built here: exact ATE cells, marks, plots."""
import json

import numpy as np
import pytest
from click.testing import CliRunner

from hybrid_tio.app.cli import cli
from hybrid_tio.core.conventions import make_T, so3_exp
from hybrid_tio.core.errors import DataError
from hybrid_tio.core.sensors import CameraSensor, ImuSensor, Radiometry, Sensors
from hybrid_tio.core.trajectory import Trajectory, write_tum
from hybrid_tio.core.writer import SequenceWriter
from hybrid_tio.eval import run_index
from hybrid_tio.eval.report import ReportConfig, build_report

T = 1.0 + 0.1 * np.arange(21)
CIRCLE = Trajectory(T, np.array([make_T(so3_exp([0, 0, a + np.pi / 2]), [2 * np.cos(a), 2 * np.sin(a), 0.0])
                                 for a in np.linspace(0, 3, 21)]))


def _sequence(root, name, platform, truth=None):
    sensors = Sensors(thermal=CameraSensor(rate_hz=10.0, width=8, height=6, intrinsics=[5.0, 5.0, 4.0, 3.0],
                                           radiometry=Radiometry()),
                      imu=ImuSensor(rate_hz=100.0, gyro_noise_density=1e-4, gyro_random_walk=1e-5,
                                    accel_noise_density=1e-3, accel_random_walk=1e-4))
    w = SequenceWriter(root / name, name=name, platform=platform, sensors=sensors)
    for t in (T * 1e9).astype(np.int64)[:3]:
        w.add_frame("thermal", int(t), np.full((6, 8), 16000, np.uint16))
    imu_t = np.arange(int(0.9e9), int(3.1e9), 10_000_000, dtype=np.int64)
    w.write_imu("imu", imu_t, np.zeros((len(imu_t), 3)), np.tile([0, 0, 9.80665], (len(imu_t), 1)))
    w.write_groundtruth(CIRCLE)
    return w.close(truth=truth)


def _run(folder, mode, seq, offset=(0.0, 0.0, 0.0), **extra):
    folder.mkdir(parents=True)
    poses = CIRCLE.poses.copy()
    poses[:, :3, 3] += offset
    write_tum(folder / "trajectory.tum", Trajectory(CIRCLE.stamps_s, poses))
    (folder / "run.json").write_text(json.dumps({"mode": mode, "sequence": str(seq), "status": "ok", **extra}))


@pytest.fixture
def runs(tmp_path):
    seqs = tmp_path / "seqs"
    a = _sequence(seqs, "seqA", "handheld", truth={"time_offset_imu_s": 1.5})
    b = _sequence(seqs, "seqB", "handheld")
    c = _sequence(seqs, "seqC", "robot")
    r = tmp_path / "runs"
    (r / "seqA" / "vio").mkdir(parents=True)
    (r / "seqA" / "vio" / "run.json").write_text(json.dumps({"mode": "vio", "sequence": str(a), "status": "failed"}))
    _run(r / "seqA" / "deeptio", "end2end", a, (0.1, 0, 0))
    _run(r / "seqA" / "vanilla", "end2end", a, (0.2, 0, 0), label="Vanilla DeepTIO", status="lost",
         lost_intervals_s=[[1.5, 1.8]])
    _run(r / "seqB" / "deeptio", "end2end", b, (0.3, 0, 0))
    _run(r / "seqB" / "graph", "graph", b, (0, 0.05, 0))
    _run(r / "robot" / "deep" / "er" / "wheel", "wheel", c, (0, 0, 0.01))
    _run(r / "robot" / "e2e", "end2end", "seqs/seqC")  # relative: resolves only from the working directory tmp_path
    return tmp_path


def test_report_tables_plots_and_json(runs, monkeypatch):
    monkeypatch.chdir(runs)  # the relative sequence path resolves against the working directory
    out = runs / "out"
    rep = build_report(runs / "runs", out, ReportConfig(align="none"))
    md = (out / "report.md").read_text()
    assert "| seqA* | failed | – | 0.2000† | **0.1000** | – |" in md
    assert "| seqB | – | – | – | 0.3000 | **0.0500** |" in md
    assert "| Mean | – | – | 0.2000 (1/2) | **0.2000** | 0.0500 (1/2) |" in md
    assert "| seqC | – | **0.0000** | – | 0.0100 |" in md  # robot: VINet, DeepTIO, graph | wheel (reference)
    assert "\\* sensor time misalignment" in md and "† the method reported" in md and "## Caveats" in md
    for name in ("handheld_seqA.png", "handheld_seqB.png", "robot_seqC.png"):
        data = (out / "plots" / name).read_bytes()
        assert data[:4] == b"\x89PNG" and len(data) > 5000
        assert f"(plots/{name})" in md
    j = json.loads((out / "report.json").read_text())
    assert j == rep and j["tables"]["handheld"]["cells"]["seqA"]["VIO"]["status"] == "failed"
    assert j["tables"]["robot"]["columns"] == ["VINet", "DeepTIO", "hybrid-tio graph", "Inertial+Wheel"]
    assert len(j["runs"]) == 7 and j["skipped"] == []
    methods = {r["method"] for r in j["runs"]}
    assert methods >= {"VIO", "DeepTIO", "Vanilla DeepTIO", "hybrid-tio graph", "Inertial+Wheel"}


def test_report_se3_alignment_absorbs_constant_offsets(runs, monkeypatch):
    monkeypatch.chdir(runs)
    rep = build_report(runs / "runs", runs / "out", ReportConfig(plots=False))
    cells = rep["tables"]["handheld"]["cells"]
    assert cells["seqB"]["DeepTIO"]["value"] == pytest.approx(0.0, abs=1e-5)
    # A run whose stamps never meet the ground truth is n/a, with the reason in the Markdown.
    _run(runs / "runs" / "seqB" / "late", "vinet", runs / "seqs" / "seqB")
    late = runs / "runs" / "seqB" / "late" / "trajectory.tum"
    write_tum(late, Trajectory(CIRCLE.stamps_s + 100.0, CIRCLE.poses))
    build_report(runs / "runs", runs / "out", ReportConfig(plots=False))
    md = (runs / "out" / "report.md").read_text()
    assert "| seqB | – | n/a |" in md and "- n/a seqB / VINet: no pose of the estimate is within max_dt=0.02 s" in md
    assert not (runs / "out" / "plots").exists()


def test_report_unknown_sequence_is_skipped_and_duplicates_rejected(runs):
    # Without chdir the relative path of the robot DeepTIO run does not resolve.
    rep = build_report(runs / "runs", runs / "out", ReportConfig(plots=False))
    assert len(rep["skipped"]) == 1 and "seqs/seqC" in rep["skipped"][0]
    _run(runs / "runs" / "seqB" / "again", "end2end", runs / "seqs" / "seqB")
    with pytest.raises(DataError, match="second run of 'DeepTIO' on 'seqB'"):
        build_report(runs / "runs", runs / "out2")
    (runs / "runs" / "seqB" / "again" / "run.json").unlink()
    _sequence(runs / "copy", "seqB", "handheld")
    _run(runs / "runs" / "seqB" / "copy", "vio", runs / "copy" / "seqB")
    with pytest.raises(DataError, match="sequence name 'seqB' is also the name of"):
        build_report(runs / "runs", runs / "out2")


@pytest.mark.parametrize("record,method", [
    ({"mode": "end2end", "variant": "all_sf"}, "DeepTIO"),
    ({"mode": "end2end", "variant": "imu_thermal_sf"}, "Vanilla DeepTIO"),
    ({"mode": "end2end", "variant": "thermal"}, "DeepTIO (thermal)"),
    ({"mode": "end2end", "variant": "thermal", "label": "mine"}, "mine"),
    ({"mode": "graph", "model": "oracle:0.01,0.02"}, "hybrid-tio graph (oracle)"),
    ({"mode": "graph", "model": "model:models/compact"}, "hybrid-tio graph"),
    ({"mode": "vio"}, "VIO"),
    ({"mode": "newmode"}, "newmode"),
])
def test_method_names(record, method, tmp_path):
    assert run_index.RunRecord(tmp_path, record, None).method == method


def test_run_index_errors_name_the_file(tmp_path):
    with pytest.raises(DataError, match=r"no run\.json"):
        run_index.find_runs(tmp_path)
    bad = tmp_path / "x" / "run.json"
    bad.parent.mkdir()
    bad.write_text('{"mode": "vio",\n "sequence": }')
    with pytest.raises(DataError, match=r"run.json:2: invalid JSON"):
        run_index.find_runs(tmp_path)
    bad.write_text('{"mode": "vio"}')
    with pytest.raises(DataError, match="missing key 'sequence'"):
        run_index.find_runs(tmp_path)


def test_covariance_csv_round_trip(tmp_path):
    from hybrid_tio.core.covariance_file import read_covariance_csv, write_covariance_csv

    rng = np.random.default_rng(0)
    P, V = rng.normal(size=(3, 6, 6)), rng.normal(size=(3, 3, 3))
    write_covariance_csv(tmp_path / "covariance.csv", np.array([0.5, 1.0, 1.5]), P, V)
    t, P2, V2 = read_covariance_csv(tmp_path / "covariance.csv")
    np.testing.assert_allclose(t, [0.5, 1.0, 1.5])
    np.testing.assert_allclose(P2, P, rtol=1e-9)
    np.testing.assert_allclose(V2, V, rtol=1e-9)
    (tmp_path / "covariance.csv").write_text("t_s\n1.0,2.0\n")
    with pytest.raises(DataError, match=r"covariance.csv:2: expected 46 columns"):
        read_covariance_csv(tmp_path / "covariance.csv")


def test_cli_report(runs, monkeypatch):
    monkeypatch.chdir(runs)
    res = CliRunner().invoke(cli, ["report", "--runs", "runs", "--out", "o", "--no-plots", "--align", "none"])
    assert res.exit_code == 0, res.output
    assert "7 runs, 2 table(s)" in res.output and (runs / "o" / "report.md").is_file()


def test_floor_plan_rebuilt_from_a_simulated_sequence(tmp_path):
    from hybrid_tio.core.sequence import Sequence
    from hybrid_tio.eval.report import floor_plan

    args = ["--duration", "1", "--size", "32x24", "--thermal-rate", "5", "--seed", "2", "--out", str(tmp_path / "sim")]
    res = CliRunner().invoke(cli, ["simulate", *args])
    assert res.exit_code == 0, res.output
    seq = Sequence.open(tmp_path / "sim")
    fp = floor_plan(seq)
    assert fp.ndim == 3 and fp.shape[1:] == (2, 2) and len(fp) > 4
    lo, hi = fp.reshape(-1, 2).min(0), fp.reshape(-1, 2).max(0)
    xy = seq.groundtruth.positions[:, :2]
    assert np.all(xy > lo) and np.all(xy < hi)  # the walk happens inside the building
    assert floor_plan(Sequence.open(_sequence(tmp_path, "plain", "handheld"))) is None  # no simulator record


def test_the_report_names_the_runs_that_moved_onto_the_camera_clock(tmp_path):
    a = _sequence(tmp_path / "seqs", "seqA", "handheld", truth={"time_offset_imu_s": 1.5})
    r = tmp_path / "runs"
    _run(r / "zupt", "zupt", a, time_offset_s=1.4981)
    _run(r / "imu", "imu", a, time_offset_s=0.0)
    _run(r / "deeptio", "end2end", a)
    report = build_report(r, tmp_path / "out", ReportConfig(plots=False))
    md = (tmp_path / "out" / "report.md").read_text()
    assert "- seqA / ZUPT-INS: +1.498 s" in md
    assert "IMU only:" not in md and "DeepTIO:" not in md
    assert {e["method"]: e["time_offset_s"] for e in report["runs"]} == {"ZUPT-INS": 1.4981, "IMU only": 0.0,
                                                                          "DeepTIO": None}
