"""``run --mode end2end`` (DeepTIO) and ``run --mode vinet`` (the RGB teacher): chained relative poses.

Pairs are the frames sub-sampled with the stride used in training; the pose LSTM's state is carried
through the whole sequence. Each pair's camera motion ``T_c(k-1)^-1 T_c(k)`` and its covariance
(label space, times the recalibration of the sequence's platform, ``bundle.cov_scale_for``) become the body motion
``T_body_cam T_c T_body_cam^-1`` and its covariance in GTSAM's tangent space at that motion
([rotation, translation]), through ``hybrid_tio.core.conventions``.

The IMU is first moved onto the camera clock (``InferenceConfig.clock``: by default the image-based offset
estimate every mode shares, ``factors.clock.on_camera_clock``), so the network's IMU window is the one of its
image pair on a misaligned sequence; the applied offset is in ``run.json`` and the ``time_offset`` event.

Start pose (no ground truth is used): position 0, yaw 0, roll and pitch from the mean of the
accelerometer over the first 0.2 s from the first network frame (``gravity_aligned_rotation``).
The trajectory holds the body pose at every network frame.
"""
from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import torch

from hybrid_tio.core.conventions import conjugate_relative_pose, gravity_aligned_rotation, make_T, ns_to_s
from hybrid_tio.core.errors import DataError
from hybrid_tio.core.estimator import EstimatorOutput, RunOptions
from hybrid_tio.core.relpose import RelativePose
from hybrid_tio.core.sequence import ImuData, Sequence
from hybrid_tio.core.trajectory import Trajectory
from hybrid_tio.factors.clock import on_camera_clock
from hybrid_tio.factors.graph_config import TimeOffsetConfig
from hybrid_tio.factors.time_offset import body_twists, offset_relative_covariance
from hybrid_tio.learned.bundle import calibrated_covariance, cov_scale_for, load_bundle
from hybrid_tio.learned.covariance import label_cov_to_gtsam
from hybrid_tio.learned.dataset import Cut, PairDataset, frame_stride
from hybrid_tio.learned.fast_path import FastModel
from hybrid_tio.learned.inference_config import inference_config_from_params
from hybrid_tio.learned.labels import T_from_label

DEFAULT_MODEL = Path(__file__).resolve().parents[1] / "models" / "compact"
"""The shipped model folder."""


def with_offset_covariance(meas: list[RelativePose], stamps_ns: np.ndarray, poses: np.ndarray, imu: ImuData,
                           sigma_s: float) -> list[RelativePose]:
    """The chained pairs ``meas`` (pair k from pose k to pose k + 1: world poses ``poses`` (K, 4, 4) at camera times
    ``stamps_ns`` (K,)) with the covariance an offset error of ``sigma_s`` (s) adds
    (``time_offset.offset_relative_covariance``; the twists from the poses and ``imu``, on the camera clock)."""
    xi = body_twists(stamps_ns, poses, imu)
    extra = offset_relative_covariance(np.stack([m.T for m in meas]), xi[:-1], xi[1:], sigma_s)
    return [dataclasses.replace(m, cov=m.cov + c) for m, c in zip(meas, extra)]


def _estimate(seq: Sequence, opts: RunOptions, teacher: bool) -> EstimatorOutput:
    run_cfg = inference_config_from_params(opts.params)
    folder = Path(opts.model) if opts.model else DEFAULT_MODEL
    cfg, model, norm = load_bundle(folder, teacher=teacher)
    cam = seq.sensors.rgb if teacher else seq.sensors.thermal
    if cam is None or (teacher and seq.rgb is None):
        raise DataError(seq.root / "sequence.yaml", "mode vinet needs an rgb/ stream")
    if (cam.width, cam.height) != (cfg.model.width, cfg.model.height):
        raise DataError(seq.root / "sequence.yaml",
                        f"{'rgb' if teacher else 'thermal'} images are {cam.width}x{cam.height} px but model "
                        f"{folder} takes {cfg.model.width}x{cfg.model.height} px")
    clock = on_camera_clock(seq, run_cfg.clock)
    seq = clock.seq
    fast = run_cfg.fast
    net = FastModel(model) if fast else model
    ds = PairDataset([seq], cfg.model.width, cfg.model.height, cfg.model.imu_samples, cfg.data, need_rgb=teacher)
    stride = run_cfg.stride or frame_stride(seq.sensors.thermal.rate_hz, cfg.data.target_fps)
    if stride < 1:
        raise DataError(seq.root / "sequence.yaml", f"the model's frame stride is {stride}: must be >= 1")
    chain = np.arange(0, len(seq.thermal), stride)
    if len(chain) < 2:
        raise DataError(seq.root / "thermal" / "data.csv",
                        f"only {len(chain)} network frame(s) at stride {stride}: need at least 2")
    T_bc = cam.T_body_sensor
    # the recalibration was fitted on DeepTIO, not on the teacher
    calib = {"platform": seq.platform, "scale": 1.0, "axis_sigma": None, "source": "none (teacher)"} if teacher \
        else cov_scale_for(cfg, seq.platform)
    scale = float(calib["scale"])
    stamps = seq.thermal.stamps_ns[chain]
    first = seq.imu_between(int(stamps[0]), int(stamps[0]) + int(run_cfg.start_window_s * 1e9))
    if len(first) == 0:
        raise DataError(seq.root / "imu" / "data.csv", "no IMU samples at the first network frame", t_ns=int(stamps[0]))
    pose = make_T(gravity_aligned_rotation(first.accel.mean(axis=0)), np.zeros(3))
    poses, meas = [pose], []
    state = None
    with torch.no_grad():
        for j in range(0, len(chain) - 1, run_cfg.chunk_pairs):
            frames = chain[j:j + run_cfg.chunk_pairs + 1]
            b = ds.batch([Cut(0, frames)], norm, labels=False)
            x = torch.from_numpy(b.rgb if teacher else b.thermal)
            out = net(x, torch.from_numpy(b.imu), state)
            state = out["state"]
            y = torch.cat([out["t"], out["r"]], -1)[0].double().numpy()
            L = out["L"][0].double().numpy()
            for k in range(len(frames) - 1):
                T_cam = T_from_label(y[k])
                T_body = conjugate_relative_pose(T_cam, T_bc)
                cov = calibrated_covariance(label_cov_to_gtsam(L[k] @ L[k].T, T_cam, y[k, 3:], T_bc), scale,
                                            calib["axis_sigma"])
                meas.append(RelativePose(int(seq.thermal.stamps_ns[frames[k]]),
                                         int(seq.thermal.stamps_ns[frames[k + 1]]), T_body, cov))
                pose = pose @ T_body
                poses.append(pose)
    traj = Trajectory(ns_to_s(stamps), np.stack(poses))
    offset_sigma = clock.error_sigma_s(TimeOffsetConfig()) if run_cfg.offset_covariance else 0.0
    if offset_sigma > 0:
        meas = with_offset_covariance(meas, stamps, traj.poses, seq.imu, offset_sigma)
    info = {"model": str(folder), "frames": int(len(chain)), "stride": stride,
            "pair_rate_hz": float(seq.sensors.thermal.rate_hz / stride), "fast_path": bool(fast),
            "bf16": bool(fast and net.bf16), "cov_scale": scale, "cov_calibration": calib,
            "variant": cfg.model.variant, "offset_covariance_sigma_s": offset_sigma, **clock.info()}
    return EstimatorOutput(trajectory=traj, measurements=meas, events=[clock.event], info=info, config=run_cfg)


def estimate_end2end(seq: Sequence, opts: RunOptions) -> EstimatorOutput:
    """DeepTIO end to end on thermal + IMU, with the ``InferenceConfig`` of ``opts.params``
    (``--set fast=false``: the fp32 path; ``--set stride=N``: pair frames N apart instead of the
    training stride, for models trained with ``--multi-rate``)."""
    return _estimate(seq, opts, teacher=False)


def estimate_vinet(seq: Sequence, opts: RunOptions) -> EstimatorOutput:
    """The VINet teacher end to end on RGB + IMU (needs ``teacher.safetensors`` in the model folder);
    its covariance is not recalibrated (``cov_scale`` belongs to DeepTIO)."""
    return _estimate(seq, opts, teacher=True)
