"""The benchmark scripts run on the project's own data layout: a suite is read through its manifest."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import yaml

from tests.support.sequences import write_tiny_sequence

ROOT = Path(__file__).resolve().parents[1]


def test_bench_baselines_runs_the_manifest_split_of_a_suite(tmp_path):
    suite = tmp_path / "suite"
    for name in ("tr_a", "te_b"):
        yml = write_tiny_sequence(suite / name) / "sequence.yaml"
        yml.write_text(yml.read_text().replace("name: tiny", f"name: {name}"))
    (suite / "manifest.yaml").write_text(yaml.safe_dump({"splits": {"train": ["tr_a"], "val": [], "test": ["te_b"]}}))
    proc = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "bench_baselines.py"), "--suite", str(suite),
                           "--out", str(tmp_path / "out")], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    rows = json.loads((tmp_path / "out" / "results.json").read_text())
    assert {r["sequence"] for r in rows} == {"te_b"} and {r["mode"] for r in rows} == {"imu", "vio_thermal"}
    assert sorted(p.name for p in (tmp_path / "out" / "runs" / "te_b").iterdir()) == ["imu", "vio_thermal"]
