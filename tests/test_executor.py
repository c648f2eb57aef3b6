"""Executors: results by task name, a failed task reported by name without losing the others, and a
suite simulated on Ray writes the same files, byte for byte, as one simulated locally."""
from __future__ import annotations

import hashlib
import math
from pathlib import Path

import pytest
from click.testing import CliRunner

from hybrid_tio.app.executor import LocalExecutor, RayExecutor, TasksFailed, make_executor, run_tasks
from hybrid_tio.core.errors import ConfigError

TASKS = [("four", 4.0), ("negative", -1.0), ("nine", 9.0)]
"""math.sqrt of each: the middle one raises ValueError (importable by every worker, unlike a test function)."""


def _check_results(results: dict) -> None:
    assert set(results) == {name for name, _ in TASKS}
    assert results["four"].value == 2.0 and results["nine"].value == 3.0
    bad = results["negative"]
    assert not bad.ok and bad.error == "ValueError: math domain error" and "Traceback" in bad.traceback


@pytest.mark.parametrize("workers", [1, 2])
def test_local_executor_reports_a_failed_task_by_name_and_keeps_the_others(workers):
    with LocalExecutor(workers) as ex:
        _check_results({r.name: r for r in ex.map(math.sqrt, TASKS)})


def test_run_tasks_raises_after_all_tasks_naming_each_failure():
    seen = []
    with pytest.raises(TasksFailed, match=r"^1 roots failed: negative: ValueError: math domain error$") as err:
        run_tasks(LocalExecutor(1), math.sqrt, TASKS, what="roots", progress=False,
                  on_result=lambda r: seen.append(r.name))
    assert seen == ["four", "negative", "nine"] and [r.name for r in err.value.failed] == ["negative"]
    assert run_tasks(LocalExecutor(1), math.sqrt, [("a", 16.0), ("b", 1.0)], progress=False) == {"a": 4.0, "b": 1.0}


def test_make_executor_checks_its_arguments():
    assert isinstance(make_executor("local", 3), LocalExecutor) and make_executor("local", 3).workers == 3
    with pytest.raises(ConfigError, match="--ray-address needs --executor ray"):
        make_executor("local", ray_address="auto")
    with pytest.raises(ConfigError, match="unknown executor 'dask'"):
        make_executor("dask")


def test_ray_executor_reports_a_failed_task_by_name_and_keeps_the_others(ray_local):
    ray_local()
    with RayExecutor() as ex:
        _check_results({r.name: r for r in ex.map(math.sqrt, TASKS)})
    assert ray_local().is_initialized()  # joined, not started: left running for its owner


def _hashes(root: Path) -> dict[str, str]:
    files = (p for p in sorted(root.rglob("*")) if p.is_file())
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest() for p in files}


@pytest.mark.slow
def test_suite_on_ray_writes_the_same_files_as_local(ray_local, tmp_path):
    from hybrid_tio.app.cli import cli

    ray_local()
    args = ["simulate", "--suite", "smoke-mini", "--duration-scale", "0.05", "--workers", "2"]
    for kind in ("local", "ray"):
        res = CliRunner().invoke(cli, args + ["--executor", kind, "--out", str(tmp_path / kind)])
        assert res.exit_code == 0, res.output
    local, ray = _hashes(tmp_path / "local"), _hashes(tmp_path / "ray")
    assert len(local) > 4 * 10 and "manifest.yaml" in local  # 4 sequences with their images, CSVs and YAML
    assert ray == local


def test_a_failed_suite_sequence_is_named_and_the_others_are_kept(tmp_path, monkeypatch):
    from hybrid_tio.sim import suite

    real = suite.simulate_sequence

    def fail_one(cfg, out, progress=False):
        if cfg.name == "mini_rb_lab":
            raise RuntimeError("renderer crashed")
        return real(cfg, out, progress=progress)

    monkeypatch.setattr(suite, "simulate_sequence", fail_one)
    failed = r"1 suite smoke-mini sequences failed: mini_rb_lab: RuntimeError: renderer crashed"
    with pytest.raises(TasksFailed, match=failed):
        suite.run_suite("smoke-mini", tmp_path, duration_scale=0.05, executor=LocalExecutor(1), progress=False)
    done = sorted(p.parent.name for p in tmp_path.glob("*/sequence.yaml"))
    assert done == ["mini_hh_corridor", "mini_hh_smoke", "mini_rb_corridor"]
    assert not (tmp_path / "manifest.yaml").exists()  # a suite with a missing sequence gets no manifest


@pytest.mark.slow
def test_bench_model_on_ray_gives_the_local_rows(ray_local, tmp_path):
    import torch

    ray_local()
    from hybrid_tio.eval.studies.model_eval import evaluate_model
    from hybrid_tio.learned.bundle import BundleConfig, save_bundle
    from hybrid_tio.learned.dataset import DataConfig
    from hybrid_tio.learned.model import build
    from hybrid_tio.learned.normalisation import Normalisation
    from tests.support.models import tiny_model_config
    from tests.support.sequences import write_suite

    cfg = tiny_model_config()
    torch.manual_seed(0)
    norm = Normalisation(0.0, 1.0, [0.0] * 3, [1.0] * 3, [0.0] * 7, [1.0] * 7)
    save_bundle(tmp_path / "model", BundleConfig(model=cfg, data=DataConfig(target_fps=5.0)), build(cfg), norm)
    suite = write_suite(tmp_path / "suite", seconds=2.0)
    (suite / "manifest.yaml").write_text("train: [a]\nval: []\ntest: [b, c]\n")
    runs = {}
    for kind, ex in (("local", LocalExecutor(1)), ("ray", RayExecutor())):
        with ex:
            runs[kind] = evaluate_model(tmp_path / "model", suite, "test", tmp_path / kind, executor=ex)
    for res in runs.values():
        assert [r["name"] for r in res["sequences"]] == ["b", "c"]  # manifest order, whatever finished first
        for row in res["sequences"]:
            row.pop("fps")  # wall-clock
    assert runs["ray"] == runs["local"]
    for name in ("b", "c"):
        a, b = (tmp_path / kind / name / "trajectory.tum" for kind in ("local", "ray"))
        assert a.read_bytes() == b.read_bytes()
