"""The IMU skip's closed-form prior: exact recovery of a linear map, the fit on a dataset, and freezing."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from hybrid_tio.core.sequence import Sequence
from hybrid_tio.learned.dataset import DataConfig, PairDataset
from hybrid_tio.learned.imu_prior import fit_imu_skip, fit_linear, fit_trimmed
from hybrid_tio.learned.model import build
from hybrid_tio.learned.normalisation import Normalisation
from tests.support.models import tiny_model_config
from tests.support.sequences import write_moving_sequence


def test_fit_linear_recovers_a_known_map_and_refuses_no_data(rng):
    x = rng.normal(size=(4000, 12))
    W, b = rng.normal(size=(6, 12)), rng.normal(size=6)
    W_hat, b_hat = fit_linear(x, x @ W.T + b, ridge=0.0)
    np.testing.assert_allclose(W_hat, W, atol=1e-9)
    np.testing.assert_allclose(b_hat, b, atol=1e-9)
    shrunk, _ = fit_linear(x, x @ W.T + b, ridge=1.0)  # ridge n |W|^2 with unit-variance inputs halves W
    np.testing.assert_allclose(shrunk, W / 2, rtol=0.1, atol=0.05)
    with pytest.raises(ValueError, match="no pairs"):
        fit_linear(np.zeros((0, 3)), np.zeros((0, 6)))


def test_trimmed_fit_ignores_pairs_with_the_wrong_window(rng):
    """A fifth of the pairs with labels unrelated to their inputs (an offset IMU clock): the plain fit is pulled
    away, the trimmed one recovers the map and flags them."""
    x = rng.normal(size=(5000, 10))
    W = rng.normal(size=(6, 10))
    y = x @ W.T + 0.01 * rng.normal(size=(5000, 6))
    bad = rng.random(5000) < 0.2
    y[bad] = rng.normal(size=(int(bad.sum()), 6)) * 3.0
    plain, _ = fit_linear(x, y, ridge=0.0)
    W_hat, _, keep = fit_trimmed(x, y, ridge=0.0)
    assert np.abs(plain - W).max() > 0.1
    np.testing.assert_allclose(W_hat, W, atol=0.01)
    assert keep[~bad].mean() > 0.99 and keep[bad].mean() < 0.2


def test_fit_imu_skip_predicts_the_rotation_of_turning_walks_and_freezes(tmp_path):
    """Two circles turning at +0.6 and -0.3 rad/s: the bias alone cannot fit both, the gyro samples can."""
    seqs = [Sequence.open(write_moving_sequence(tmp_path / f"s{k}", seconds=4.0, seed=k, yaw_rate=w))
            for k, w in enumerate((0.6, -0.3))]
    cfg = dataclasses.replace(tiny_model_config(), imu_skip=True)
    ds = PairDataset(seqs, cfg.width, cfg.height, cfg.imu_samples, DataConfig(target_fps=5.0, cut_length=2))
    norm = Normalisation(16000.0, 400.0, [128.0] * 3, [40.0] * 3, [0.0] * 6 + [0.013], [1.0] * 6 + [0.01])
    model = build(cfg)
    fit = fit_imu_skip(model.imu_skip, ds, norm)
    ys = np.concatenate([ds.cut_labels(c) for c in ds.all_cuts()])
    spread = float(np.degrees(np.sqrt(((ys[:, 3:] - ys[:, 3:].mean(0)) ** 2).sum(1).mean())))
    assert fit["r_rmse_deg"] < 0.1 * spread  # the gyro explains the rotation
    assert not any(p.requires_grad for p in model.imu_skip.parameters())
    assert torch.count_nonzero(model.imu_skip.weight) > 0
