"""Our ATE/RPE/alignment agree with evo (test-only, GPL-3) to 1e-6, and our metre-based RPE pairs are evo's.

Kept apart from test_metrics.py so that the known-answer metric tests still run where evo is not installed.
"""
from __future__ import annotations

import copy

import numpy as np
import pytest
from evo.core import filters
from evo.core import metrics as evo_metrics
from evo.core import sync as evo_sync
from evo.core.trajectory import PoseTrajectory3D

from hybrid_tio.core.conventions import make_T
from hybrid_tio.core.trajectory import Trajectory
from hybrid_tio.eval.metrics import Alignment, evaluate, rpe_pairs
from tests.support.trajectories import SIMILARITY, figure_eight, perturbed


def _evo(traj: Trajectory) -> PoseTrajectory3D:
    return PoseTrajectory3D(poses_se3=list(traj.poses), timestamps=traj.stamps_s.copy())


def _evo_numbers(gt: Trajectory, est: Trajectory, align: str, max_dt: float, delta: float, unit: str,
                 all_pairs: bool) -> dict[str, float]:
    """evo's ATE (m), RPE (m, deg), Sim(3) scale and matched count, configured as our ``evaluate``."""
    ref, e = evo_sync.associate_trajectories(_evo(gt), _evo(est), max_diff=max_dt)
    e = copy.deepcopy(e)
    s = 1.0
    if align != "none":
        s = e.align(ref, correct_scale=(align == "sim3"))[2]
    ape = evo_metrics.APE(evo_metrics.PoseRelation.translation_part)
    ape.process_data((ref, e))
    out = {"ate": ape.get_statistic(evo_metrics.StatisticsType.rmse), "scale": s, "n": ref.num_poses}
    evo_unit = {"frames": evo_metrics.Unit.frames, "m": evo_metrics.Unit.meters}[unit]
    for rel, key in [(evo_metrics.PoseRelation.translation_part, "rt"),
                     (evo_metrics.PoseRelation.rotation_angle_deg, "rr")]:
        m = evo_metrics.RPE(rel, delta, evo_unit, 0.1, all_pairs, pairs_from_reference=True)
        m.process_data((ref, e))
        out[key] = m.get_statistic(evo_metrics.StatisticsType.rmse)
    return out


@pytest.mark.parametrize("align", ["se3", "sim3", "none"])
@pytest.mark.parametrize("delta,unit,all_pairs",
                         [(1, "frames", False), (5, "frames", True), (2.0, "m", False), (1.5, "m", True)])
def test_agrees_with_evo(align, delta, unit, all_pairs, rng):
    gt = figure_eight(n=150, rate=20.0)
    noisy = perturbed(gt, 0.05, 0.02, rng)
    # the estimate runs at its own clock: jittered stamps, a dropped stretch, a similarity offset
    keep = np.r_[0:60, 75:150]
    est = Trajectory(noisy.stamps_s[keep] + rng.uniform(-0.008, 0.008, len(keep)),
                     Alignment(SIMILARITY.R, SIMILARITY.t, 1.0 if align != "sim3" else SIMILARITY.s)
                     .apply(noisy.poses[keep]))
    ours = evaluate(gt, est, align=align, max_dt=0.01, delta=delta, delta_unit=unit, all_pairs=all_pairs)
    ref = _evo_numbers(gt, est, align, 0.01, delta, unit, all_pairs)
    assert ours["n_matched"] == ref["n"]
    assert ours["ate_rmse_m"] == pytest.approx(ref["ate"], abs=1e-6)
    assert ours["rpe_trans_m"] == pytest.approx(ref["rt"], abs=1e-6)
    assert ours["rpe_rot_deg"] == pytest.approx(ref["rr"], abs=1e-6)
    assert ours["scale"] == pytest.approx(ref["scale"], abs=1e-6)


def test_metre_pairs_match_evo_on_stop_and_go(rng):
    steps = rng.uniform(0.0, 0.2, 400) * (rng.random(400) > 0.3)  # ~30 % of steps are standstill
    p = np.zeros((401, 3))
    p[1:, 0] = np.cumsum(steps)
    poses = np.array([make_T(np.eye(3), x) for x in p])
    for delta in (0.5, 1.0, 3.7):
        ours = rpe_pairs(poses, np.arange(401.0), delta, "m", all_pairs=True, rel_tol=0.1)
        ref = filters.filter_pairs_by_path(list(poses), delta, 0.1 * delta, all_pairs=True)
        assert ours.tolist() == [list(x) for x in ref]
        ours = rpe_pairs(poses, np.arange(401.0), delta, "m", all_pairs=False)
        ref = filters.filter_pairs_by_path(list(poses), delta, 0.0, all_pairs=False)
        assert ours.tolist() == [list(x) for x in ref]
