"""Fast CPU inference: channels_last convolution weights and, where the CPU has native bf16 (AVX512-BF16
or AMX-BF16), weights stored in bfloat16 and the forward pass under bf16 autocast; plain fp32 otherwise.
Outputs t, r and L are always float32 (the covariance factor is assembled in fp32)."""
from __future__ import annotations

import contextlib
import functools
from pathlib import Path

import torch
from torch import nn


@functools.lru_cache(maxsize=1)
def cpu_has_bf16() -> bool:
    """True when /proc/cpuinfo lists ``avx512_bf16`` or ``amx_bf16`` (Linux); False elsewhere."""
    try:
        flags = Path("/proc/cpuinfo").read_text()
    except OSError:
        return False
    return " avx512_bf16" in flags or " amx_bf16" in flags


def _cast(x, dtype: torch.dtype):
    if torch.is_tensor(x) and x.is_floating_point():
        return x.to(dtype)
    if isinstance(x, (tuple, list)):
        return type(x)(_cast(v, dtype) for v in x)
    return x


class FastModel(nn.Module):
    """Converts an eval-mode model **in place** (channels_last; bf16 weights where available) and runs
    it under inference mode. Weights cast once: re-casting 136 M fp32 weights on every call under
    autocast cost about 30 % of the paper model's time (21.9 vs 30.2 pairs/s measured)."""

    def __init__(self, model: nn.Module, bf16: bool | None = None):
        super().__init__()
        self.bf16 = cpu_has_bf16() if bf16 is None else bf16
        self.dtype = torch.bfloat16 if self.bf16 else torch.float32
        self.model = model.eval().to(dtype=self.dtype, memory_format=torch.channels_last)

    def forward(self, *args, **kwargs):
        ctx = torch.autocast("cpu", dtype=torch.bfloat16) if self.bf16 else contextlib.nullcontext()
        with torch.inference_mode(), ctx:
            return self.model(*_cast(args, self.dtype), **{k: _cast(v, self.dtype) for k, v in kwargs.items()})
