"""``core.child_process``: a project function in a fresh interpreter gives the same result as in the caller,
its errors come back with their type and fields, and a child that dies is an error that says so."""
from __future__ import annotations

import pickle
import sys
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest

from hybrid_tio.core import child_process
from hybrid_tio.core.conventions import so3_exp
from hybrid_tio.core.errors import DataError
from hybrid_tio.core.relpose import read_measurements
from hybrid_tio.core.sequence import Sequence
from hybrid_tio.factors.graph.foot_config import FootFactorConfig
from hybrid_tio.factors.graph.sensor_sources import start_foot_stances
from hybrid_tio.sim.config import CameraRigConfig, SimConfig
from hybrid_tio.sim.simulate import simulate_sequence


def test_a_child_computes_what_the_caller_would():
    w = np.array([0.1, -0.2, 0.3])
    with ThreadPoolExecutor(1) as pool:
        R = child_process.submit(pool, so3_exp, w).result(timeout=120)
    np.testing.assert_array_equal(R, so3_exp(w))


def test_an_error_in_the_child_comes_back_with_its_file_and_line(tmp_path):
    bad = tmp_path / "measurements.csv"
    bad.write_text("not,a,header\n")
    with pytest.raises(DataError) as caller:
        read_measurements(bad)
    with ThreadPoolExecutor(1) as pool, pytest.raises(DataError) as child:
        child_process.submit(pool, read_measurements, bad).result(timeout=120)
    assert str(child.value) == str(caller.value) and child.value.path == bad
    assert (child.value.line, child.value.t_ns) == (caller.value.line, caller.value.t_ns)


def test_data_errors_pickle_with_their_fields():
    e = DataError("x/data.csv", "bad stamp", line=7, t_ns=12)
    back = pickle.loads(pickle.dumps(e))
    assert type(back) is DataError and str(back) == str(e) == "x/data.csv:7 (t=12 ns): bad stamp"
    assert (back.path, back.message, back.line, back.t_ns) == (e.path, "bad stamp", 7, 12)


def test_only_module_level_project_functions_run_in_a_child():
    with ThreadPoolExecutor(1) as pool:
        with pytest.raises(ValueError, match="module-level functions of hybrid_tio"):
            child_process.submit(pool, np.sum, [1, 2])
        with pytest.raises(ValueError, match="module-level functions of hybrid_tio"):
            child_process.submit(pool, lambda: 1)


def test_a_child_that_dies_without_answering_is_an_error(monkeypatch):
    monkeypatch.setattr(sys, "executable", "false")
    with ThreadPoolExecutor(1) as pool, pytest.raises(RuntimeError, match="exited with code 1 and no answer"):
        child_process.submit(pool, so3_exp, np.zeros(3)).result(timeout=60)


def test_the_foot_zupt_ins_gives_the_same_stances_in_a_child_and_in_a_thread(tmp_path):
    cfg = SimConfig(duration_s=10.0, seed=5, cameras=CameraRigConfig(width=32, height=24, write_rgb=False))
    seq = Sequence.open(simulate_sequence(cfg, tmp_path / "walk", progress=False))
    results = {}
    with ThreadPoolExecutor(2) as pool:
        for name, threshold in (("child", 0), ("thread", len(seq.foot_imu) + 1)):
            results[name] = start_foot_stances(seq, ("imu", "foot"), pool,
                                               FootFactorConfig(process_min_samples=threshold)).result(timeout=120)
    assert len(results["child"].t_ns) > 3
    for field in ("t_ns", "p", "sigma"):
        np.testing.assert_array_equal(getattr(results["child"], field), getattr(results["thread"], field))
    assert start_foot_stances(seq, ("imu",), pool, FootFactorConfig()) is None
