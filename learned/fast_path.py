"""Fast CPU inference: channels_last convolution weights and bfloat16 autocast where the CPU has
native bf16 (AVX512-BF16 or AMX-BF16); plain fp32 otherwise. Outputs are always float32."""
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


class FastModel(nn.Module):
    """Wraps an eval-mode model: ``forward`` runs under inference mode and, if available, bf16 autocast."""

    def __init__(self, model: nn.Module, bf16: bool | None = None):
        super().__init__()
        self.model = model.eval().to(memory_format=torch.channels_last)
        self.bf16 = cpu_has_bf16() if bf16 is None else bf16

    def forward(self, *args, **kwargs):
        ctx = torch.autocast("cpu", dtype=torch.bfloat16) if self.bf16 else contextlib.nullcontext()
        with torch.inference_mode(), ctx:
            return self.model(*args, **kwargs)
