"""Checkpoints: safetensors round trips and clear errors for files that do not fit the model."""
from __future__ import annotations

import pickle

import pytest
import torch

from hybrid_tio.core.errors import DataError
from hybrid_tio.learned import checkpoint
from hybrid_tio.learned.model import DeepTIO
from tests.support.models import tiny_model_config


def test_weights_round_trip(tmp_path):
    cfg = tiny_model_config()
    torch.manual_seed(0)
    a = DeepTIO(cfg)
    checkpoint.save_weights(tmp_path / "w.safetensors", a, cfg, stage="odometry")
    torch.manual_seed(1)
    b = DeepTIO(cfg)
    meta = checkpoint.load_weights(tmp_path / "w.safetensors", b, cfg)
    assert meta["stage"] == "odometry"
    for (k, v), (k2, v2) in zip(a.state_dict().items(), b.state_dict().items()):
        assert k == k2 and torch.equal(v, v2)
    assert checkpoint.read_config(tmp_path / "w.safetensors") == cfg


def test_mismatched_variant_names_the_tensors(tmp_path):
    cfg = tiny_model_config("all_sf")
    checkpoint.save_weights(tmp_path / "w.safetensors", DeepTIO(cfg), cfg)
    other = tiny_model_config("all")
    with pytest.raises(DataError,
                       match=r"w\.safetensors: checkpoint does not match the model: "
                             r"missing \[\], unexpected \['fusion\.masks\.weight'\]"):
        checkpoint.load_weights(tmp_path / "w.safetensors", DeepTIO(other), other)


def test_mismatched_shapes_and_input_size(tmp_path):
    cfg = tiny_model_config()
    checkpoint.save_weights(tmp_path / "w.safetensors", DeepTIO(cfg), cfg)
    wide = tiny_model_config(width=128, height=96)
    with pytest.raises(DataError, match="trained for input 64x48 px but the model is built for 128x96 px"):
        checkpoint.load_weights(tmp_path / "w.safetensors", DeepTIO(wide), wide)
    import dataclasses
    bigger = dataclasses.replace(cfg, regressor_hidden=16)
    with pytest.raises(DataError,
                       match=r"tensor regressor.lstm.weight_ih_l0 has shape \(32, 36\), the model needs \(64, 36\)"):
        checkpoint.load_weights(tmp_path / "w.safetensors", DeepTIO(bigger), bigger)


def test_corrupt_and_pickled_files_are_refused(tmp_path):
    cfg = tiny_model_config()
    bad = tmp_path / "bad.safetensors"
    bad.write_bytes(b"\x00" * 40)
    with pytest.raises(DataError, match="not a readable safetensors checkpoint"):
        checkpoint.load_weights(bad, DeepTIO(cfg), cfg)
    pkl = tmp_path / "model.safetensors"
    pkl.write_bytes(pickle.dumps({"weights": [1, 2, 3]}))
    with pytest.raises(DataError, match="not a readable safetensors checkpoint"):
        checkpoint.load_weights(pkl, DeepTIO(cfg), cfg)
    with pytest.raises(DataError, match="checkpoint not found"):
        checkpoint.load_weights(tmp_path / "none.safetensors", DeepTIO(cfg), cfg)


def test_train_state_round_trip(tmp_path):
    cfg = tiny_model_config()
    torch.manual_seed(0)
    m = DeepTIO(cfg)
    opt = torch.optim.RMSprop(m.parameters(), lr=1e-3)
    sched = torch.optim.lr_scheduler.StepLR(opt, 2, 0.75)
    for _ in range(2):
        out = m(torch.randn(1, 2, 2, 48, 64), torch.randn(1, 2, 5, 7))
        opt.zero_grad()
        out["t"].sum().backward()
        opt.step()
        sched.step()
    checkpoint.save_train_state(tmp_path / "s.safetensors", {"model": m}, opt, sched, {"epoch": 4})
    m2 = DeepTIO(cfg)
    opt2 = torch.optim.RMSprop(m2.parameters(), lr=1e-3)
    sched2 = torch.optim.lr_scheduler.StepLR(opt2, 2, 0.75)
    assert checkpoint.load_train_state(tmp_path / "s.safetensors", {"model": m2}, opt2, sched2)["epoch"] == 4
    assert opt2.param_groups[0]["lr"] == pytest.approx(0.75e-3)
    assert sched2.last_epoch == 2
    for k, st in opt.state_dict()["state"].items():
        for name, v in st.items():
            assert torch.equal(torch.as_tensor(v), torch.as_tensor(opt2.state_dict()["state"][k][name]))
    with pytest.raises(DataError, match="not a training-state checkpoint"):
        checkpoint.save_weights(tmp_path / "w.safetensors", m, cfg)
        checkpoint.load_train_state(tmp_path / "w.safetensors", {"model": m2}, opt2, sched2)


def test_train_state_models_alone_for_a_run_in_progress(tmp_path):
    cfg = tiny_model_config()
    torch.manual_seed(0)
    m = DeepTIO(cfg)
    opt = torch.optim.RMSprop(m.parameters(), lr=1e-3)
    checkpoint.save_train_state(tmp_path / "s.safetensors", {"model": m}, opt, None, {"epoch": 7})
    torch.manual_seed(1)
    m2 = DeepTIO(cfg)
    assert not torch.equal(m2.regressor.trans[-1].weight, m.regressor.trans[-1].weight)
    assert checkpoint.load_train_state_models(tmp_path / "s.safetensors", {"model": m2})["epoch"] == 7
    for k, v in m.state_dict().items():
        assert torch.equal(v, m2.state_dict()[k]), k
    with pytest.raises(DataError, match="does not match"):
        checkpoint.load_train_state_models(tmp_path / "s.safetensors", {"model": DeepTIO(tiny_model_config("imu"))})
