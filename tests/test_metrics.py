"""ATE/RPE/alignment: known answers, invariants, and agreement with evo (test-only, GPL-3) to 1e-6."""
from __future__ import annotations

import copy

import numpy as np
import pytest

from hybrid_tio.core.conventions import R_from_euler, make_T, se3_exp
from hybrid_tio.core.trajectory import Trajectory
from hybrid_tio.eval.metrics import (Alignment, DegenerateAlignmentError, MetricsError, associate, evaluate,
                                     evaluate_result, rpe_pairs, umeyama)


def _curve(n: int = 120, rate: float = 10.0, t0: float = 100.0) -> Trajectory:
    """A 3-D figure-of-eight with changing attitude (non-degenerate for alignment)."""
    t = t0 + np.arange(n) / rate
    u = (t - t0) * 0.4
    p = np.stack([3 * np.sin(u), 1.5 * np.sin(2 * u), 0.3 * np.cos(0.7 * u)], axis=1)
    poses = [make_T(R_from_euler(np.array([0.1 * np.sin(a), 0.05 * np.cos(a), a])), x) for a, x in zip(u, p)]
    return Trajectory(t, np.array(poses))


def _perturb(traj: Trajectory, sigma_t: float, sigma_r: float, seed: int = 0) -> Trajectory:
    rng = np.random.default_rng(seed)
    poses = np.array([T @ se3_exp(np.concatenate([sigma_r * rng.standard_normal(3), sigma_t * rng.standard_normal(3)]))
                      for T in traj.poses])
    return Trajectory(traj.stamps_s.copy(), poses)


SIM = Alignment(R_from_euler(np.array([0.3, -0.2, 1.1])), np.array([5.0, -2.0, 0.7]), 1.7)


def test_similarity_transformed_copy_has_zero_ate_after_sim3_and_known_ate_without():
    gt = _curve()
    est = Trajectory(gt.stamps_s, SIM.apply(gt.poses))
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
    gt = _curve()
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
    y = SIM.s * x @ SIM.R.T + SIM.t
    A = umeyama(x, y, with_scale=True)
    np.testing.assert_allclose(A.R, SIM.R, atol=1e-12)
    np.testing.assert_allclose(A.t, SIM.t, atol=1e-12)
    assert A.s == pytest.approx(SIM.s, rel=1e-12)


@pytest.mark.parametrize("kind", ["static", "straight"])
def test_degenerate_alignment_is_refused(kind):
    t = np.arange(30) * 0.1
    p = np.zeros((30, 3)) if kind == "static" else np.outer(t, [1.0, 0.5, 0.0])
    gt = Trajectory(t, np.array([make_T(np.eye(3), x) for x in p]))
    est = Trajectory(t, SIM.apply(gt.poses))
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
    gt = _curve(n=41, rate=10.0)
    assert rpe_pairs(gt.poses, gt.stamps_s, 10, "frames").tolist()[:2] == [[0, 10], [1, 11]]
    assert rpe_pairs(gt.poses, gt.stamps_s, 10, "frames", all_pairs=False).tolist() == [[0, 10], [10, 20], [20, 30], [30, 40]]
    np.testing.assert_array_equal(rpe_pairs(gt.poses, gt.stamps_s, 1.0, "s", rel_tol=0.05), rpe_pairs(gt.poses, gt.stamps_s, 10, "frames"))
    line = Trajectory(np.arange(11.0), np.array([make_T(np.eye(3), [0.5 * k, 0, 0]) for k in range(11)]))
    assert rpe_pairs(line.poses, line.stamps_s, 2.0, "m", all_pairs=False).tolist() == [[0, 4], [4, 8]]
    with pytest.raises(ValueError):
        rpe_pairs(gt.poses, gt.stamps_s, 1.5, "frames")


# ----------------------------------------------------------------------------------- evo parity
evo_sync = pytest.importorskip("evo.core.sync")
from evo.core import metrics as evo_metrics  # noqa: E402
from evo.core.trajectory import PoseTrajectory3D  # noqa: E402


def _evo(traj: Trajectory) -> PoseTrajectory3D:
    return PoseTrajectory3D(poses_se3=list(traj.poses), timestamps=traj.stamps_s.copy())


def _evo_numbers(gt, est, align, max_dt, delta, unit, all_pairs):
    ref, e = evo_sync.associate_trajectories(_evo(gt), _evo(est), max_diff=max_dt)
    e = copy.deepcopy(e)
    s = 1.0
    if align != "none":
        s = e.align(ref, correct_scale=(align == "sim3"))[2]
    ape = evo_metrics.APE(evo_metrics.PoseRelation.translation_part)
    ape.process_data((ref, e))
    out = {"ate": ape.get_statistic(evo_metrics.StatisticsType.rmse), "scale": s, "n": ref.num_poses}
    evo_unit = {"frames": evo_metrics.Unit.frames, "m": evo_metrics.Unit.meters}[unit]
    for rel, key in [(evo_metrics.PoseRelation.translation_part, "rt"), (evo_metrics.PoseRelation.rotation_angle_deg, "rr")]:
        m = evo_metrics.RPE(rel, delta, evo_unit, 0.1, all_pairs, pairs_from_reference=True)
        m.process_data((ref, e))
        out[key] = m.get_statistic(evo_metrics.StatisticsType.rmse)
    return out


@pytest.mark.parametrize("align", ["se3", "sim3", "none"])
@pytest.mark.parametrize("delta,unit,all_pairs", [(1, "frames", False), (5, "frames", True), (2.0, "m", False), (1.5, "m", True)])
def test_agrees_with_evo(align, delta, unit, all_pairs):
    gt = _curve(n=150, rate=20.0)
    noisy = _perturb(gt, 0.05, 0.02, seed=3)
    # the estimate runs at its own clock: jittered stamps, a dropped stretch, a similarity offset
    rng = np.random.default_rng(4)
    keep = np.r_[0:60, 75:150]
    est = Trajectory(noisy.stamps_s[keep] + rng.uniform(-0.008, 0.008, len(keep)),
                     Alignment(SIM.R, SIM.t, 1.0 if align != "sim3" else SIM.s).apply(noisy.poses[keep]))
    ours = evaluate(gt, est, align=align, max_dt=0.01, delta=delta, delta_unit=unit, all_pairs=all_pairs)
    ref = _evo_numbers(gt, est, align, 0.01, delta, unit, all_pairs)
    assert ours["n_matched"] == ref["n"]
    assert ours["ate_rmse_m"] == pytest.approx(ref["ate"], abs=1e-6)
    assert ours["rpe_trans_m"] == pytest.approx(ref["rt"], abs=1e-6)
    assert ours["rpe_rot_deg"] == pytest.approx(ref["rr"], abs=1e-6)
    assert ours["scale"] == pytest.approx(ref["scale"], abs=1e-6)


# ------------------------------------------------------------------------------------------ CLI
def test_eval_cli_json_and_errors(tmp_path, capsys):
    import json

    from hybrid_tio.core.trajectory import write_tum
    from test_sequence_io import run_cli

    gt = _curve()
    write_tum(tmp_path / "gt.tum", gt)
    write_tum(tmp_path / "est.tum", Trajectory(gt.stamps_s, SIM.apply(gt.poses)))
    code, out, _ = run_cli(["eval", "--gt", str(tmp_path / "gt.tum"), "--est", str(tmp_path / "est.tum"), "--align", "sim3", "--json"], capsys)
    d = json.loads(out)
    assert code == 0 and set(d) == {"ate_rmse_m", "rpe_trans_m", "rpe_rot_deg", "scale", "n_matched", "path_length_m"}
    assert d["ate_rmse_m"] < 1e-5 and d["scale"] == pytest.approx(1 / 1.7, rel=1e-6) and d["n_matched"] == len(gt)
    code, out, _ = run_cli(["eval", "--gt", str(tmp_path / "gt.tum"), "--est", str(tmp_path / "est.tum"), "--align", "none"], capsys)
    assert code == 0 and "ATE rmse" in out
    line = Trajectory(gt.stamps_s, np.array([make_T(np.eye(3), [0.1 * k, 0, 0]) for k in range(len(gt))]))
    write_tum(tmp_path / "line.tum", line)
    code, _, err = run_cli(["eval", "--gt", str(tmp_path / "line.tum"), "--est", str(tmp_path / "line.tum")], capsys)
    assert code == 2 and "line.tum" in err and "degenerate" in err
    code, _, err = run_cli(["eval", "--gt", str(tmp_path / "gt.tum"), "--est", str(tmp_path / "est.tum"), "--delta", "1.5", "--delta-unit", "frames"], capsys)
    assert code == 2 and "integer" in err
    (tmp_path / "bad.tum").write_text("0 0 0 0 0 0 0 1\n0.1 0 0 0 0 0 1\n")
    code, _, err = run_cli(["eval", "--gt", str(tmp_path / "gt.tum"), "--est", str(tmp_path / "bad.tum")], capsys)
    assert code == 2 and "bad.tum:2: expected 8 columns" in err


def test_metre_pairs_match_evo_on_stop_and_go():
    from evo.core import filters

    rng = np.random.default_rng(7)
    steps = rng.uniform(0.0, 0.2, 400) * (rng.random(400) > 0.3)  # ~30 % of steps are standstill
    p = np.zeros((401, 3))
    p[1:, 0] = np.cumsum(steps)
    poses = np.array([make_T(np.eye(3), x) for x in p])
    for delta in (0.5, 1.0, 3.7):
        ours = rpe_pairs(poses, np.arange(401.0), delta, "m", all_pairs=True, rel_tol=0.1)
        ref = filters.filter_pairs_by_path(list(poses), delta, 0.1 * delta, all_pairs=True)
        assert ours.tolist() == [list(x) for x in ref]
        ours = rpe_pairs(poses, np.arange(401.0), delta, "m", all_pairs=False)
        assert ours.tolist() == [list(x) for x in filters.filter_pairs_by_path(list(poses), delta, 0.0, all_pairs=False)]
