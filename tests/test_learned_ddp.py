"""Distributed training: ``hybrid-tio train`` under torchrun with 2 gloo CPU processes takes the same
SGD steps as one process on the same global batches, i.e. the averaged gradients agree."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from safetensors.torch import load_file

from tests.support.sequences import write_suite

TINY = ["model.width=64", "model.height=48", "model.encoder.channels=[4,4,8,8,8,8,8,8,8]",
        "model.encoder.pooled_cols=1", "model.imu_samples=5", "model.imu_hidden=4", "model.regressor_hidden=8",
        "model.head_dims=[8]", "model.dropout=0.0", "data.cut_length=4", "teacher.optimizer=sgd", "teacher.lr=0.05",
        "teacher.batch_cuts=4", "teacher.epochs=2", "max_cuts_per_epoch=8"]


def _train(cmd_prefix: list[str], suite: Path, out: Path) -> None:
    args = ["-m", "hybrid_tio.app.cli", "train", "--stage", "teacher", "--data", str(suite), "--out", str(out)]
    for s in TINY:
        args += ["--set", s]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    proc = subprocess.run(cmd_prefix + args, capture_output=True, text=True, timeout=300, env=env)
    assert proc.returncode == 0, proc.stderr[-3000:]


@pytest.mark.slow
def test_two_process_ddp_matches_one_process(tmp_path):
    suite = write_suite(tmp_path / "suite", seconds=4.0, rgb=True)
    _train([sys.executable], suite, tmp_path / "one")
    _train([sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "2"], suite,
           tmp_path / "two")
    a, b = (load_file(str(tmp_path / run / "teacher.safetensors")) for run in ("one", "two"))
    for k in a:
        torch.testing.assert_close(a[k], b[k], rtol=1e-4, atol=1e-6, msg=k)
    one, two = _val(tmp_path / "one"), _val(tmp_path / "two")
    assert len(one) == 2 and one[0] != one[1]  # real steps were taken
    assert two == pytest.approx(one, rel=1e-4)


def _val(run: Path) -> list[float]:
    """Validation translation RMSE per epoch (every rank validates on the whole split)."""
    lines = (run / "metrics.csv").read_text().splitlines()
    col = lines[0].split(",").index("val_t_rmse_m")
    return [float(r.split(",")[col]) for r in lines[1:]]
