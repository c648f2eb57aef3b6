"""``study sensors``: the combinations it runs and its records on a tiny folder of sequences."""
from __future__ import annotations

import json

from hybrid_tio.core.sequence import Sequence
from hybrid_tio.core.trajectory import read_tum
from hybrid_tio.eval.metrics import evaluate
from hybrid_tio.eval.studies.sensors import SensorStudyConfig, combinations, run_study, score_run
from tests.support.cli import run_cli
from tests.support.sequences import write_moving_sequence


def test_combinations_add_each_sensor_alone_then_all():
    assert combinations(("imu", "thermal")) == ["imu,thermal"]
    assert combinations(("imu", "thermal", "wheel")) == ["imu,thermal", "imu,thermal,wheel"]
    assert combinations(("imu", "thermal", "foot", "rgb")) == ["imu,thermal", "imu,thermal,foot", "imu,thermal,rgb",
                                                               "imu,thermal,foot,rgb"]
    assert combinations(("imu", "wheel")) == ["imu", "imu,wheel"]


def test_study_records_ate_nees_and_time_per_combination_and_reuses_runs(tmp_path, capsys):
    write_moving_sequence(tmp_path / "data" / "a", seconds=2.0, rgb=False)
    cfg = SensorStudyConfig(oracle="0.005,0.02")
    res = run_study(tmp_path / "data", None, tmp_path / "out", cfg)
    row = res["sequences"]["a"]["graph imu,thermal"]
    assert list(res["sequences"]["a"]) == ["graph imu,thermal"]  # no foot, wheel or RGB: no baseline
    traj = read_tum(tmp_path / "out" / "runs" / "a" / "graph_imu,thermal" / "trajectory.tum")
    gt = read_tum(tmp_path / "data" / "a" / "groundtruth.tum")
    assert row["status"] == "ok" and row["ate_m"] == evaluate(gt, traj)["ate_rmse_m"] and row["pose_anees_over_6"] > 0
    assert row["wall_s"] > 0 and row["update_ms_p95"] > 0 and not row["reused"]
    assert json.loads((tmp_path / "out" / "sensors.json").read_text()) == res
    md = (tmp_path / "out" / "sensors.md").read_text()
    assert "| graph imu,thermal |" in md and f"The sequences below `{tmp_path / 'data'}`" in md  # a folder: no split
    assert res["config"]["split"] is None
    code, out, _ = run_cli(["study", "sensors", "--data", str(tmp_path / "data"), "--out", str(tmp_path / "out"),
                            "--oracle", "0.005,0.02"], capsys)
    assert code == 0 and "1 sequences, 1 runs (0 failed)" in out
    assert json.loads((tmp_path / "out" / "sensors.json").read_text())["sequences"]["a"]["graph imu,thermal"]["reused"]


def test_a_run_without_marginals_keeps_its_ate(tmp_path):
    write_moving_sequence(tmp_path / "data" / "a", seconds=2.0, rgb=False)
    cfg = SensorStudyConfig(oracle="0.005,0.02")
    row = run_study(tmp_path / "data", None, tmp_path / "out", cfg)["sequences"]["a"]["graph imu,thermal"]
    rdir = tmp_path / "out" / "runs" / "a" / "graph_imu,thermal"
    lines = (rdir / "covariance.csv").read_text().splitlines()
    first = lines[1].split(",")
    lines[1] = ",".join([first[0], "nan", *first[2:]])  # a keyframe whose marginal GTSAM could not give
    (rdir / "covariance.csv").write_text("\n".join(lines) + "\n")
    record = json.loads((rdir / "run.json").read_text())
    scored = score_run(Sequence.open(tmp_path / "data" / "a"), rdir, record, cfg, graph=True)
    assert scored["ate_m"] == row["ate_m"] and scored["pose_anees_over_6"] is None and "NaN" in scored["nees_note"]


def _without_timing(result: dict) -> dict:
    """The study's rows less what depends on the machine and the cache: wall and update times, reuse."""
    timing = ("wall_s", "update_ms_p95", "reused")
    return {name: {run: {k: v for k, v in row.items() if k not in timing} for run, row in rows.items()}
            for name, rows in result["sequences"].items()}


def test_study_on_ray_gives_the_local_rows_in_the_local_order(tmp_path, ray_local):
    from hybrid_tio.app.executor import RayExecutor

    write_moving_sequence(tmp_path / "data" / "a", seconds=2.0, rgb=False)
    write_moving_sequence(tmp_path / "data" / "b", seconds=2.0, seed=1)
    cfg = SensorStudyConfig(oracle="0.005,0.02")
    local = run_study(tmp_path / "data", None, tmp_path / "local", cfg)
    ray_local()
    with RayExecutor() as ex:
        on_ray = run_study(tmp_path / "data", None, tmp_path / "ray", cfg, executor=ex)
    rows = {"a": ["graph imu,thermal"], "b": ["graph imu,thermal", "graph imu,thermal,rgb", "vio"]}
    assert {name: list(r) for name, r in on_ray["sequences"].items()} == rows
    assert list(on_ray["sequences"]) == list(local["sequences"]) == ["a", "b"]
    assert _without_timing(on_ray) == _without_timing(local)
    statuses = [r["status"] for rs in on_ray["sequences"].values() for r in rs.values()]
    assert statuses == ["ok", "ok", "ok", "failed"]  # vio needs a still start: the same failure, in place, on both
    assert not any(r["reused"] for rs in on_ray["sequences"].values() for r in rs.values())  # its own cache
