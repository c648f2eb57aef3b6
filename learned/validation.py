"""Validation metrics of a DeepTIO (or VINet) model on a set of sequences, in label space ``[t, euler]``
(translation m, Euler rad; ``hybrid_tio.learned.labels``): per-pair errors and their covariances, RMSE and
covariance consistency (ANEES/d, 95 % coverage), and image dependence (the same errors with the thermal frames
shuffled in time)."""
from __future__ import annotations

import numpy as np
import torch
from torch import nn

from hybrid_tio.core.nees import consistency, nees
from hybrid_tio.core.sequence import Sequence
from hybrid_tio.learned.dataset import DataConfig, PairDataset
from hybrid_tio.learned.normalisation import Normalisation
from hybrid_tio.learned.perturb import perturbed
from hybrid_tio.learned.presets import ModelConfig


def as_tensor(x: np.ndarray | None, device: torch.device) -> torch.Tensor | None:
    """``x`` as a tensor on ``device`` (None stays None)."""
    return None if x is None else torch.from_numpy(x).to(device)


def spread(cuts: list, limit: int) -> list:
    """At most ``limit`` (0 = all) of ``cuts``, evenly spaced."""
    if not limit or len(cuts) <= limit:
        return cuts
    return [cuts[i] for i in np.linspace(0, len(cuts) - 1, limit).astype(int)]


def pose_errors(
    model: nn.Module,
    ds: PairDataset,
    norm: Normalisation,
    teacher: bool,
    device: torch.device,
    limit: int = 0,
    batch: int = 8,
    drop_imu: bool = False,
) -> tuple[np.ndarray, np.ndarray]:
    """Errors e (M, 6) and covariances (M, 6, 6) in label space over the deterministic cuts of ``ds``
    (at most ``limit`` of them, evenly spaced; 0 = all). ``drop_imu``: every normalised IMU window is 0, as in the
    training's IMU dropout (``augment.drop``)."""
    model.eval()
    es, covs = [], []
    cuts = spread(ds.all_cuts(), limit)
    with torch.no_grad():
        for i in range(0, len(cuts), batch):
            b = ds.batch(cuts[i : i + batch], norm)
            if drop_imu:
                b.imu = np.zeros_like(b.imu)
            if teacher:
                out, y = model(as_tensor(b.rgb, device), as_tensor(b.imu, device)), b.y_rgb
            else:
                out, y = model(as_tensor(b.thermal, device), as_tensor(b.imu, device)), b.y
            e = torch.cat([out["t"], out["r"]], -1).cpu().numpy() - y
            L = out["L"].cpu().double().numpy()
            es.append(e.reshape(-1, 6))
            covs.append((L @ np.swapaxes(L, -1, -2)).reshape(-1, 6, 6))
    return np.concatenate(es).astype(np.float64), np.concatenate(covs)


def image_dependence(
    model: nn.Module,
    seqs: list[Sequence],
    model_cfg: ModelConfig,
    data_cfg: DataConfig,
    seed: int,
    norm: Normalisation,
    device: torch.device,
    limit: int = 0,
) -> dict[str, float]:
    """Per-pair label-space RMSE of DeepTIO on ``seqs`` with the real thermal frames and with them shuffled
    in time (``hybrid_tio.learned.perturb``, with ``seed``), and their ratios (shuffled / real; 1 = the images
    are ignored): ``{t_rmse_m, r_rmse_deg, shuffled_t_rmse_m, shuffled_r_rmse_deg, t_ratio, r_ratio}``."""
    m = model_cfg
    real = calibration_metrics(
        *pose_errors(model, PairDataset(seqs, m.width, m.height, m.imu_samples, data_cfg), norm, False, device, limit)
    )
    views = [perturbed(s, "thermal_shuffled", 1, seed) for s in seqs]
    shuf = calibration_metrics(
        *pose_errors(model, PairDataset(views, m.width, m.height, m.imu_samples, data_cfg), norm, False, device, limit)
    )
    return {
        "t_rmse_m": real["t_rmse_m"],
        "r_rmse_deg": real["r_rmse_deg"],
        "shuffled_t_rmse_m": shuf["t_rmse_m"],
        "shuffled_r_rmse_deg": shuf["r_rmse_deg"],
        "t_ratio": shuf["t_rmse_m"] / real["t_rmse_m"],
        "r_ratio": shuf["r_rmse_deg"] / real["r_rmse_deg"],
    }


def label_rmse(e: np.ndarray) -> tuple[float, float]:
    """Per-pair RMSE of label-space errors (M, 6): translation (m), rotation (deg)."""
    return (float(np.sqrt((e[:, :3] ** 2).sum(1).mean())),
            float(np.degrees(np.sqrt((e[:, 3:] ** 2).sum(1).mean()))))


def calibration_metrics(e: np.ndarray, cov: np.ndarray) -> dict[str, float | None]:
    """RMSE of translation (m) and rotation (deg), ANEES/d and 95 % coverage of NEES (6 dof, ``core.nees``)."""
    t, r = label_rmse(e)
    return {"t_rmse_m": t, "r_rmse_deg": r, **consistency(nees(e, cov), 6)}
