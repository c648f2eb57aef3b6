"""Config tree, measurement records and the runner: round trips and error contracts."""
import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest

from hybrid_tio.app import runner
from hybrid_tio.core import config_tree as ct
from hybrid_tio.core.conventions import make_T, so3_exp
from hybrid_tio.core.errors import ConfigError
from hybrid_tio.core.relpose import RelativePose, cov_to_upper, read_measurements, upper_to_cov, write_measurements


@dataclass
class _Inner:
    lag_s: float = 5.0
    """Smoother lag, s."""
    kernel: str = "huber"
    """Robust kernel name."""


@dataclass
class _Outer:
    inner: _Inner = field(default_factory=_Inner)
    """Nested block."""
    sizes: list[int] = field(default_factory=lambda: [1, 2])
    """Some sizes, px."""
    path: Path | None = None
    """Optional path."""


def test_config_round_trip_and_hash(tmp_path):
    cfg = _Outer(inner=_Inner(lag_s=3.0), sizes=[4], path=Path("a/b"))
    ct.save_yaml(tmp_path / "c.yaml", cfg)
    back = ct.load_yaml(tmp_path / "c.yaml", _Outer)
    assert back == cfg
    assert ct.config_hash(cfg) == ct.config_hash(back)
    assert ct.config_hash(cfg) != ct.config_hash(_Outer())
    assert ct.config_hash(cfg, "rev1") != ct.config_hash(cfg, "rev2")


def test_config_rejects_unknown_and_mistyped_keys():
    with pytest.raises(ConfigError, match=r"config\.inner: unknown key\(s\) \['lagg_s'\]"):
        ct.from_dict(_Outer, {"inner": {"lagg_s": 1.0}})
    with pytest.raises(ConfigError, match=r"config\.inner\.lag_s: expected a number"):
        ct.from_dict(_Outer, {"inner": {"lag_s": "fast"}})


def test_field_docs_are_read():
    assert ct.field_docs(_Inner) == {"lag_s": "Smoother lag, s.", "kernel": "Robust kernel name."}


def test_measurements_round_trip_and_skips(tmp_path):
    rng = np.random.default_rng(0)
    A = rng.normal(size=(6, 6))
    cov = A @ A.T + 6 * np.eye(6)
    m = RelativePose(10, 20, make_T(so3_exp([0.1, -0.2, 0.3]), [1.0, 2.0, -0.5]), cov)
    np.testing.assert_allclose(upper_to_cov(cov_to_upper(cov)), cov)
    p = tmp_path / "measurements.csv"
    write_measurements(p, [m])
    lines = p.read_text().splitlines()
    assert lines[0].startswith("t0_ns,t1_ns,rx,ry,rz,tx,ty,tz,c00,c01")
    bad_nan = lines[1].replace(lines[1].split(",")[3], "nan", 1)
    bad_pd = ",".join(lines[1].split(",")[:8] + ["-1"] + lines[1].split(",")[9:])
    p.write_text("\n".join([lines[0], lines[1], bad_nan, bad_pd]) + "\n")
    meas, skipped = read_measurements(p)
    assert len(meas) == 1 and len(skipped) == 2
    assert "NaN" in skipped[0] and ":3" in skipped[0]
    assert "positive definite" in skipped[1] and ":4" in skipped[1]
    np.testing.assert_allclose(meas[0].T, m.T, atol=1e-9)
    np.testing.assert_allclose(meas[0].cov, cov, rtol=1e-9)


def test_runner_writes_failed_record_and_reraises(tmp_path, monkeypatch, tiny_sequence):
    def boom(seq, opts):
        raise RuntimeError("estimator exploded")

    monkeypatch.setitem(runner.MODES, "boom", "tests._boom:boom")
    monkeypatch.setattr(runner, "resolve_mode", lambda mode: boom)
    with pytest.raises(RuntimeError):
        runner.run("boom", tiny_sequence, tmp_path / "out")
    rec = json.loads((tmp_path / "out" / "run.json").read_text())
    assert rec["status"] == "failed" and "estimator exploded" in rec["events"][0]["message"]


def test_runner_rejects_unknown_mode():
    with pytest.raises(ValueError, match="unknown mode"):
        runner.resolve_mode("nope")
