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


def test_composing_a_rotation_error_before_a_step_moves_its_end_sideways():
    """a: yaw noise of variance s, no motion; b: 1 m forward, exact. A yaw error d before the step ends it
    (0, d, 0) off: the composite has rot-z and trans-y variance s, fully correlated."""
    from hybrid_tio.core.relpose import compose

    s = 1e-4
    a = RelativePose(0, 10, np.eye(4), np.diag([0, 0, s, 0, 0, 0.0]))
    b = RelativePose(10, 25, make_T(np.eye(3), [1.0, 0.0, 0.0]), np.zeros((6, 6)))
    c = compose(a, b)
    assert (c.t0_ns, c.t1_ns) == (0, 25)
    np.testing.assert_allclose(c.T, b.T, atol=0)
    want = np.zeros((6, 6))
    want[2, 2] = want[4, 4] = want[2, 4] = want[4, 2] = s
    np.testing.assert_allclose(c.cov, want, atol=1e-18)


def test_composition_uses_the_jacobians_of_gtsam_pose3_compose(rng):
    import gtsam

    from hybrid_tio.core.relpose import compose

    Ta = make_T(so3_exp([0.1, -0.2, 0.3]), [1.0, 2.0, 3.0])
    Tb = make_T(so3_exp([0.0, 0.25, -0.1]), [0.5, -1.0, 0.2])
    Ca, Cb = (L @ L.T for L in rng.normal(size=(2, 6, 6)) * 0.01)
    c = compose(RelativePose(0, 5, Ta, Ca), RelativePose(5, 9, Tb, Cb))
    H1, H2 = np.zeros((6, 6), order="F"), np.zeros((6, 6), order="F")
    T = gtsam.Pose3(Ta).compose(gtsam.Pose3(Tb), H1, H2)
    np.testing.assert_allclose(c.T, T.matrix(), atol=1e-14)
    np.testing.assert_allclose(c.cov, H1 @ Ca @ H1.T + H2 @ Cb @ H2.T, rtol=1e-12, atol=1e-18)
    with pytest.raises(ValueError, match="do not chain: 5-9 ns then 0-5 ns"):
        compose(RelativePose(5, 9, Tb, Cb), RelativePose(0, 5, Ta, Ca))


def test_runs_are_composed_in_groups_and_a_break_ends_a_group():
    from hybrid_tio.core.relpose import compose_runs

    step = make_T(np.eye(3), [1.0, 0.0, 0.0])
    spans = [(0, 1), (1, 2), (2, 3), (3, 4), (4, 5), (6, 7), (7, 8)]  # the chain breaks between 5 and 6
    meas = [RelativePose(a, b, step, np.eye(6) * 1e-4) for a, b in spans]
    got = compose_runs(meas, 2)
    assert [(m.t0_ns, m.t1_ns) for m in got] == [(0, 2), (2, 4), (4, 5), (6, 8)]
    np.testing.assert_allclose(got[0].T[:3, 3], [2.0, 0.0, 0.0])
    assert compose_runs(meas, 1) == meas
    assert [(m.t0_ns, m.t1_ns) for m in compose_runs(meas, 3)] == [(0, 3), (3, 5), (6, 8)]
    with pytest.raises(ValueError, match="n >= 1"):
        compose_runs(meas, 0)


def test_key_values_split_at_the_first_equals_and_name_a_bad_item():
    from hybrid_tio.core.config_tree import parse_key_values

    assert parse_key_values([" a.b = 1 ", "c=x=y"]) == {"a.b": "1", "c": "x=y"}
    with pytest.raises(ValueError, match="'oops' is not KEY=VALUE"):
        parse_key_values(["a=1", "oops"])
