"""ONNX export: onnxruntime reproduces the PyTorch outputs, including the carried LSTM state."""
from __future__ import annotations

import numpy as np
import torch
from click.testing import CliRunner

from hybrid_tio.learned.export import example_inputs, export_onnx
from hybrid_tio.learned.model import DeepTIO
from tests.support.models import tiny_model_config


def test_onnx_matches_torch(tmp_path):
    import onnxruntime as ort

    torch.manual_seed(0)
    model = DeepTIO(tiny_model_config()).eval()
    path = export_onnx(model, tmp_path / "m.onnx", pairs=3)
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    th, imu, h0, c0 = example_inputs(model, 3)
    h0 = torch.randn_like(h0)  # a non-zero carried state must flow through
    with torch.no_grad():
        ref = model(th, imu, (h0, c0))
    t, r, L, h1, c1 = sess.run(None, {"thermal": th.numpy(), "imu": imu.numpy(), "h0": h0.numpy(), "c0": c0.numpy()})
    np.testing.assert_allclose(t, ref["t"].numpy(), rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(r, ref["r"].numpy(), rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(L, ref["L"].numpy(), rtol=1e-4, atol=1e-6)
    np.testing.assert_allclose(h1, ref["state"][0].numpy(), rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(c1, ref["state"][1].numpy(), rtol=1e-4, atol=1e-5)


def test_export_cli(tmp_path):
    from hybrid_tio.app.cli import cli
    from hybrid_tio.learned.bundle import BundleConfig, save_bundle
    from hybrid_tio.learned.normalisation import Normalisation

    cfg = tiny_model_config()
    save_bundle(tmp_path / "model", BundleConfig(model=cfg), DeepTIO(cfg),
                Normalisation(0.0, 1.0, [0.0] * 3, [1.0] * 3, [0.0] * 7, [1.0] * 7))
    args = ["--model", str(tmp_path / "model"), "--pairs", "2", "--out", str(tmp_path / "x.onnx")]
    res = CliRunner().invoke(cli, ["export", "onnx", *args])
    assert res.exit_code == 0, res.output
    import onnx
    m = onnx.load(str(tmp_path / "x.onnx"))
    assert [i.name for i in m.graph.input] == ["thermal", "imu", "h0", "c0"]
    assert [d.dim_value for d in m.graph.input[0].type.tensor_type.shape.dim] == [1, 2, 2, 48, 64]
