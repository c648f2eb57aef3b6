"""Checkpoints as safetensors (no pickle): model weights with their config, and resumable training states.

A weights file carries ``model_config`` (the ``ModelConfig`` tree as JSON) in its metadata. Loading
checks the file against the model it is loaded into: input size, missing/unexpected tensors and
shapes; any mismatch is a ``DataError`` naming the file and the difference.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import torch
from safetensors import SafetensorError
from safetensors.torch import load_file, safe_open, save_file
from torch import nn

from hybrid_tio.core import atomic
from hybrid_tio.core.config_tree import from_dict, to_dict
from hybrid_tio.core.errors import ConfigError, DataError
from hybrid_tio.learned.presets import ModelConfig


def _save(path: Path, tensors: dict[str, torch.Tensor], meta: dict[str, Any]) -> None:
    tensors = {k: v.detach().contiguous().cpu() for k, v in tensors.items()}
    with atomic.atomic_path(path) as tmp:
        save_file(tensors, str(tmp), metadata={k: json.dumps(v) for k, v in meta.items()})


def _read(path: Path) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
    if not path.is_file():
        raise DataError(path, "checkpoint not found")
    try:
        with safe_open(str(path), framework="pt") as fh:
            raw_meta = fh.metadata() or {}
        tensors = load_file(str(path))
        meta = {k: json.loads(v) for k, v in raw_meta.items()}
    except (SafetensorError, OSError, ValueError) as exc:
        raise DataError(path, f"not a readable safetensors checkpoint: {exc}") from None
    return tensors, meta


def save_weights(path: str | Path, model: nn.Module, cfg: ModelConfig, **meta: Any) -> None:
    """Write the model's weights and its config atomically."""
    _save(Path(path), model.state_dict(), {"kind": "weights", "model_config": to_dict(cfg), **meta})


def read_config(path: str | Path) -> ModelConfig:
    """The ``ModelConfig`` a weights file was saved with."""
    path = Path(path)
    _, meta = _read(path)
    return _config_from_meta(path, meta)


def _config_from_meta(path: Path, meta: dict) -> ModelConfig:
    if "model_config" not in meta:
        raise DataError(path, "checkpoint has no model_config metadata")
    try:
        return from_dict(ModelConfig, meta["model_config"], f"{path}:model_config")
    except ConfigError as exc:
        raise DataError(path, str(exc)) from None


def check_state(path: Path, model: nn.Module, state: dict[str, torch.Tensor]) -> None:
    """Raise ``DataError`` unless ``state`` has exactly the model's tensor names and shapes."""
    want = model.state_dict()
    missing = sorted(set(want) - set(state))
    extra = sorted(set(state) - set(want))
    if missing or extra:
        raise DataError(
            path,
            f"checkpoint does not match the model: missing {missing[:5]}{'...' if len(missing) > 5 else ''}, "
            f"unexpected {extra[:5]}{'...' if len(extra) > 5 else ''}",
        )
    for k, v in want.items():
        if tuple(state[k].shape) != tuple(v.shape):
            raise DataError(
                path, f"checkpoint tensor {k} has shape {tuple(state[k].shape)}, the model needs {tuple(v.shape)}"
            )


def load_weights(path: str | Path, model: nn.Module, cfg: ModelConfig) -> dict[str, Any]:
    """Load weights into ``model`` (built from ``cfg``) after checking them; returns the metadata."""
    path = Path(path)
    state, meta = _read(path)
    saved = _config_from_meta(path, meta)
    if (saved.width, saved.height) != (cfg.width, cfg.height):
        raise DataError(
            path,
            f"checkpoint was trained for input {saved.width}x{saved.height} px "
            f"but the model is built for {cfg.width}x{cfg.height} px",
        )
    check_state(path, model, state)
    model.load_state_dict(state)
    return meta


def _flatten_optim(sd: dict) -> tuple[dict[str, torch.Tensor], dict]:
    tensors: dict[str, torch.Tensor] = {}
    scalars: dict[str, dict[str, Any]] = {}
    for idx, st in sd["state"].items():
        for name, v in st.items():
            if torch.is_tensor(v):
                tensors[f"optim/{idx}/{name}"] = v
            else:
                scalars.setdefault(str(idx), {})[name] = v
    return tensors, {"param_groups": sd["param_groups"], "scalars": scalars}


def save_train_state(
    path: str | Path,
    models: dict[str, nn.Module],
    optimizer: torch.optim.Optimizer,
    scheduler: Any,
    meta: dict[str, Any],
) -> None:
    """Resumable state: several models' weights, optimizer and LR-scheduler state, and ``meta`` (epoch ...)."""
    tensors = {f"model/{name}/{k}": v for name, m in models.items() for k, v in m.state_dict().items()}
    opt_tensors, opt_meta = _flatten_optim(optimizer.state_dict())
    tensors.update(opt_tensors)
    _save(
        Path(path),
        tensors,
        {"kind": "train_state", "optim": opt_meta, "scheduler": scheduler.state_dict() if scheduler else None, **meta},
    )


def _read_train_state(path: Path, models: dict[str, nn.Module]) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
    """Tensors and metadata of a training state, with its model weights loaded into ``models``."""
    tensors, meta = _read(path)
    if meta.get("kind") != "train_state":
        raise DataError(path, "not a training-state checkpoint")
    for name, m in models.items():
        pre = f"model/{name}/"
        state = {k[len(pre) :]: v for k, v in tensors.items() if k.startswith(pre)}
        check_state(path, m, state)
        m.load_state_dict(state)
    return tensors, meta


def load_train_state_models(path: str | Path, models: dict[str, nn.Module]) -> dict[str, Any]:
    """Only the model weights of a training state (a run in progress, for evaluation); returns the metadata."""
    return _read_train_state(Path(path), models)[1]


def load_train_state(
    path: str | Path, models: dict[str, nn.Module], optimizer: torch.optim.Optimizer, scheduler: Any
) -> dict[str, Any]:
    """Restore what ``save_train_state`` wrote into freshly built objects; returns the metadata."""
    path = Path(path)
    tensors, meta = _read_train_state(path, models)
    om = meta["optim"]
    st: dict[int, dict[str, Any]] = {}
    for k, v in tensors.items():
        if k.startswith("optim/"):
            _, idx, name = k.split("/", 2)
            st.setdefault(int(idx), {})[name] = v
    for idx, sc in om["scalars"].items():
        st.setdefault(int(idx), {}).update(sc)
    optimizer.load_state_dict({"state": st, "param_groups": om["param_groups"]})
    if scheduler is not None and meta.get("scheduler") is not None:
        scheduler.load_state_dict(meta["scheduler"])
    return meta
