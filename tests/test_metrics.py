"""ATE/RPE/alignment: known answers and invariants (the cross-checks against evo are in test_metrics_vs_evo.py)."""
from __future__ import annotations

import numpy as np
import pytest

from hybrid_tio.core.conventions import make_T
from hybrid_tio.core.trajectory import Trajectory
from hybrid_tio.eval.metrics import (
    Alignment,
    DegenerateAlignmentError,
    MetricsError,
    associate,
    evaluate,
    evaluate_result,
    rpe_pairs,
    umeyama,
)
from tests.support.cli import run_cli
from tests.support.trajectories import SIMILARITY, figure_eight


def test_similarity_transformed_copy_has_zero_ate_after_sim3_and_known_ate_without():
    gt = figure_eight()
    est = Trajectory(gt.stamps_s, SIMILARITY.apply(gt.poses))
    r = evaluate_result(gt, est, align="sim3")
    assert r.summary()["ate_rmse_m"] < 1e-9
    assert r.summary()["rpe_trans_m"] < 1e-9 and r.summary()["rpe_rot_deg"] < 1e-6
    assert r.alignment.s == pytest.approx(1 / 1.7, rel=1e-12)
    # se3 cannot undo the scale: RPE keeps it; no alignment: ATE is the RMS displacement
    shifted = Trajectory(gt.stamps_s, Alignment(np.eye(3), np.array([3.0, 4.0, 0.0])).apply(gt.poses))
    assert evaluate(gt, shifted, align="none")["ate_rmse_m"] == pytest.approx(5.0, abs=1e-12)
    assert evaluate(gt, shifted, align="se3")["ate_rmse_m"] < 1e-9
    assert evaluate(gt, shifted, align="none")["rpe_trans_m"] < 1e-12  # RPE is invariant to a rigid offset
    assert evaluate(gt, est, align="se3")["scale"] == 1.0


def test_constant_position_offset_known_ate_and_rpe():
    gt = figure_eight()
    off = np.array([0.0, 0.0, 0.25])
    poses = gt.poses.copy()
    poses[::2, :3, 3] += off  # every other pose shifted up 0.25 m
    d = evaluate(gt, Trajectory(gt.stamps_s, poses), align="none", delta=1, delta_unit="frames")
    assert d["ate_rmse_m"] == pytest.approx(np.sqrt(0.5) * 0.25, abs=1e-12)
    assert d["rpe_trans_m"] == pytest.approx(0.25, abs=1e-12)  # every consecutive pair differs by 0.25 m
    assert d["rpe_rot_deg"] == pytest.approx(0.0, abs=1e-9)
    assert d["n_matched"] == len(gt)
    assert d["path_length_m"] == pytest.approx(gt.path_length(), rel=1e-12)


def test_umeyama_recovers_similarity():
    rng = np.random.default_rng(1)
    x = rng.standard_normal((50, 3))
    y = SIMILARITY.s * x @ SIMILARITY.R.T + SIMILARITY.t
    A = umeyama(x, y, with_scale=True)
    np.testing.assert_allclose(A.R, SIMILARITY.R, atol=1e-12)
    np.testing.assert_allclose(A.t, SIMILARITY.t, atol=1e-12)
    assert A.s == pytest.approx(SIMILARITY.s, rel=1e-12)


@pytest.mark.parametrize("kind", ["static", "straight"])
def test_degenerate_alignment_is_refused(kind):
    t = np.arange(30) * 0.1
    p = np.zeros((30, 3)) if kind == "static" else np.outer(t, [1.0, 0.5, 0.0])
    gt = Trajectory(t, np.array([make_T(np.eye(3), x) for x in p]))
    est = Trajectory(t, SIMILARITY.apply(gt.poses))
    with pytest.raises(DegenerateAlignmentError, match="degenerate"):
        evaluate(gt, est, align="se3")
    assert evaluate(gt, gt, align="none")["ate_rmse_m"] == 0.0  # without alignment it is well defined


def test_association_nearest_within_max_dt_one_to_one():
    gt = Trajectory(np.array([0.0, 0.1, 0.2, 0.3]), np.tile(np.eye(4), (4, 1, 1)))
    est = Trajectory(np.array([0.011, 0.13, 0.16, 0.31, 0.5]), np.tile(np.eye(4), (5, 1, 1)))
    i_gt, i_est = associate(gt, est, max_dt=0.02)
    assert i_gt.tolist() == [0, 3] and i_est.tolist() == [0, 3]
    i_gt, i_est = associate(gt, est, max_dt=0.05)
    assert i_gt.tolist() == [0, 1, 2, 3] and i_est.tolist() == [0, 1, 2, 3]
    # three GT poses have the same nearest estimate: only the closest one keeps it
    i_gt, i_est = associate(Trajectory(np.array([0.0, 0.1, 0.2]), np.tile(np.eye(4), (3, 1, 1))),
                            Trajectory(np.array([0.09, 0.5, 0.6, 0.7]), np.tile(np.eye(4), (4, 1, 1))), max_dt=0.2)
    assert i_gt.tolist() == [1] and i_est.tolist() == [0]
    with pytest.raises(MetricsError, match="max_dt"):
        associate(gt, Trajectory(np.array([9.0]), np.eye(4)[None]), 0.02)


def test_rpe_pairs_by_frames_seconds_and_metres():
    gt = figure_eight(n=41, rate=10.0)
    assert rpe_pairs(gt.poses, gt.stamps_s, 10, "frames").tolist()[:2] == [[0, 10], [1, 11]]
    disjoint = rpe_pairs(gt.poses, gt.stamps_s, 10, "frames", all_pairs=False)
    assert disjoint.tolist() == [[0, 10], [10, 20], [20, 30], [30, 40]]
    np.testing.assert_array_equal(rpe_pairs(gt.poses, gt.stamps_s, 1.0, "s", rel_tol=0.05),
                                  rpe_pairs(gt.poses, gt.stamps_s, 10, "frames"))
    line = Trajectory(np.arange(11.0), np.array([make_T(np.eye(3), [0.5 * k, 0, 0]) for k in range(11)]))
    assert rpe_pairs(line.poses, line.stamps_s, 2.0, "m", all_pairs=False).tolist() == [[0, 4], [4, 8]]
    with pytest.raises(ValueError):
        rpe_pairs(gt.poses, gt.stamps_s, 1.5, "frames")


# ------------------------------------------------------------------------------------------ CLI
def test_eval_cli_json_and_errors(tmp_path, capsys):
    import json

    from hybrid_tio.core.trajectory import write_tum

    gt = figure_eight()
    write_tum(tmp_path / "gt.tum", gt)
    write_tum(tmp_path / "est.tum", Trajectory(gt.stamps_s, SIMILARITY.apply(gt.poses)))
    gt_est = ["--gt", str(tmp_path / "gt.tum"), "--est", str(tmp_path / "est.tum")]
    code, out, _ = run_cli(["eval", *gt_est, "--align", "sim3", "--json"], capsys)
    d = json.loads(out)
    assert code == 0 and set(d) == {"ate_rmse_m", "rpe_trans_m", "rpe_rot_deg", "scale", "n_matched", "path_length_m"}
    assert d["ate_rmse_m"] < 1e-5 and d["scale"] == pytest.approx(1 / 1.7, rel=1e-6) and d["n_matched"] == len(gt)
    code, out, _ = run_cli(["eval", *gt_est, "--align", "none"], capsys)
    assert code == 0 and "ATE rmse" in out
    line = Trajectory(gt.stamps_s, np.array([make_T(np.eye(3), [0.1 * k, 0, 0]) for k in range(len(gt))]))
    write_tum(tmp_path / "line.tum", line)
    code, _, err = run_cli(["eval", "--gt", str(tmp_path / "line.tum"), "--est", str(tmp_path / "line.tum")], capsys)
    assert code == 2 and "line.tum" in err and "degenerate" in err
    code, _, err = run_cli(["eval", *gt_est, "--delta", "1.5", "--delta-unit", "frames"], capsys)
    assert code == 2 and "integer" in err
    (tmp_path / "bad.tum").write_text("0 0 0 0 0 0 0 1\n0.1 0 0 0 0 0 1\n")
    code, _, err = run_cli(["eval", "--gt", str(tmp_path / "gt.tum"), "--est", str(tmp_path / "bad.tum")], capsys)
    assert code == 2 and "bad.tum:2: expected 8 columns" in err
