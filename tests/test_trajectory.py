"""TUM trajectory I/O and pose interpolation: round trips, exact values, bad rows."""
from __future__ import annotations

import numpy as np
import pytest

from hybrid_tio.core.conventions import R_from_euler, make_T, so3_log
from hybrid_tio.core.errors import DataError
from hybrid_tio.core.trajectory import Trajectory, format_tum, interpolate_poses, read_tum, write_tum


def _traj(n: int = 8) -> Trajectory:
    t = 1700000000.0 + 0.25 * np.arange(n)
    poses = [make_T(R_from_euler(np.array([0.1 * k, -0.05 * k, 0.4 * k])), np.array([k, 2.0 * k, -0.5 * k]))
             for k in range(n)]
    return Trajectory(t, np.array(poses))


def test_tum_round_trip(tmp_path):
    tr = _traj()
    write_tum(tmp_path / "a.tum", tr)
    back = read_tum(tmp_path / "a.tum")
    np.testing.assert_allclose(back.stamps_s, tr.stamps_s, rtol=0, atol=1e-6)
    np.testing.assert_allclose(back.poses, tr.poses, atol=1e-6)
    assert format_tum(back) == format_tum(tr)
    assert tr.path_length() == pytest.approx(7 * np.sqrt(1 + 4 + 0.25), rel=1e-12)


def test_tum_known_line(tmp_path):
    p = tmp_path / "b.tum"
    # 90 deg about z: q = (0, 0, sin 45, cos 45), w last
    p.write_text("# t tx ty tz qx qy qz qw\n1.5 1 2 3 0 0 0.7071067811865476 0.7071067811865476\n")
    tr = read_tum(p)
    np.testing.assert_allclose(tr.poses[0][:3, :3], [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-12)
    np.testing.assert_allclose(tr.positions[0], [1, 2, 3])


@pytest.mark.parametrize("body,match", [
    ("0 0 0 0 0 0 0 1\n1 0 0 0 0 0 1\n", r"b.tum:2: expected 8 columns"),
    ("0 0 0 0 0 0 0 1\n1 0 0 x 0 0 0 1\n", r"b.tum:2: not a number"),
    ("0 0 0 0 0 0 0 1\n1 0 nan 0 0 0 0 1\n", r"b.tum:2: NaN"),
    ("0 0 0 0 0 0 0 2\n", r"b.tum:1: quaternion norm 2.0000"),
    ("1 0 0 0 0 0 0 1\n1 0 0 0 0 0 0 1\n", r"b.tum:2: timestamp 1.0 not after 1.0"),
    ("# header only\n", r"b.tum: no poses"),
])
def test_tum_bad_rows(tmp_path, body, match):
    p = tmp_path / "b.tum"
    p.write_text(body)
    with pytest.raises(DataError, match=match):
        read_tum(p)


def test_interpolation_midpoint_and_ends():
    tr = _traj()
    mid = interpolate_poses(tr, np.array([tr.stamps_s[2] + 0.125]))[0]
    np.testing.assert_allclose(mid[:3, 3], 0.5 * (tr.positions[2] + tr.positions[3]), atol=1e-12)
    # SLERP midpoint: equal angles to both neighbours
    a = np.linalg.norm(so3_log(tr.poses[2][:3, :3].T @ mid[:3, :3]))
    b = np.linalg.norm(so3_log(mid[:3, :3].T @ tr.poses[3][:3, :3]))
    assert a == pytest.approx(b, abs=1e-9)
    np.testing.assert_allclose(interpolate_poses(tr, tr.stamps_s[[0, -1]]), tr.poses[[0, -1]], atol=1e-12)
    with pytest.raises(ValueError):
        interpolate_poses(tr, np.array([tr.stamps_s[-1] + 1.0]))
