"""Fast CPU inference: weights stored once in bfloat16 where the CPU has native bf16 (AVX512-BF16 or
AMX-BF16, fp32 otherwise), channels_last convolutions, and oneDNN kernels with pre-packed weights.

At one pair per call (online use) the eager model spends much of its time outside the arithmetic:
``nn.LSTM`` re-orders its weights into oneDNN's layout on every call (the paper model's 20 M-weight
pose LSTM, one pair, one core of the loaded project machine: 69 ms, against 6 ms with packed weights),
linear layers re-pack theirs, and every LeakyReLU is a separate pass over the activation. Two steps,
both in place, leave the model's own ``forward`` unchanged, so the fast path computes what the model
defines:

* ``share_inputs``: stacks applied to the same input (the thermal and hallucination encoders; the
  three regressor heads) run as one grouped / block-diagonal stack, with fewer, larger oneDNN calls;
* ``pack_for_inference``: Conv2d, Linear and LSTM become modules holding pre-packed weights, with a
  following LeakyReLU or ReLU fused into the oneDNN primitive.

Outputs t, r and L are always float32 (the covariance factor is assembled in fp32).
"""
from __future__ import annotations

import copy
import functools
from pathlib import Path

import torch
from torch import nn

from hybrid_tio.learned.model import VisualBranch
from hybrid_tio.learned.regressor import PoseRegressor

_mkldnn = torch.ops.mkldnn
_LSTM_MODE = 2
"""oneDNN's rnn_kind for LSTM (ideep ``rnn_kind::LSTM``)."""
MAX_PACKED_SHAPES = 4
"""Input shapes a convolution keeps packed weights for (the cache restarts beyond this)."""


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


class PackedConv2d(nn.Module):
    """``Conv2d`` (optionally followed by LeakyReLU, fused as a oneDNN post-op) with its weight packed
    once per input shape (online and batched calls differ in batch size); channels_last in and out."""

    def __init__(self, conv: nn.Conv2d, leaky_slope: float | None):
        super().__init__()
        if conv.padding_mode != "zeros" or isinstance(conv.padding, str):
            raise ValueError("PackedConv2d needs numeric zero padding")
        self.weight, self.bias = conv.weight.detach(), None if conv.bias is None else conv.bias.detach()
        self.geometry = (list(conv.padding), list(conv.stride), list(conv.dilation), conv.groups)
        self.post = ("leaky_relu", [leaky_slope]) if leaky_slope is not None else ("none", [])
        self._packed: dict[tuple[int, ...], torch.Tensor] = {}

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = x.to(self.weight.dtype).contiguous(memory_format=torch.channels_last)
        w = self._packed.get(tuple(x.shape))
        if w is None:
            if len(self._packed) >= MAX_PACKED_SHAPES:
                self._packed.clear()
            w = _mkldnn._reorder_convolution_weight(self.weight, *self.geometry, list(x.shape))
            self._packed[tuple(x.shape)] = w
        return _mkldnn._convolution_pointwise(x, w, self.bias, *self.geometry, self.post[0], self.post[1], "")


class PackedLinear(nn.Module):
    """``Linear`` (optionally followed by ReLU, fused) with its weight packed once for oneDNN."""

    def __init__(self, linear: nn.Linear, relu: bool):
        super().__init__()
        self.dtype = linear.weight.dtype
        self.weight = _mkldnn._reorder_linear_weight(linear.weight.detach(), 1)
        self.bias = None if linear.bias is None else linear.bias.detach()
        self.post = "relu" if relu else "none"

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return _mkldnn._linear_pointwise(x.to(self.dtype), self.weight, self.bias, self.post, [], "")


class PackedLSTM(nn.Module):
    """Unidirectional, batch-first ``nn.LSTM`` (any layers, no projection) on oneDNN with its weights
    packed once; same call signature and outputs ``(out (N, T, H), (h, c) each (layers, N, H))``."""

    def __init__(self, lstm: nn.LSTM):
        super().__init__()
        if lstm.bidirectional or lstm.proj_size or not lstm.batch_first or not lstm.bias:
            raise ValueError("PackedLSTM supports unidirectional batch-first LSTMs with biases and no projection")
        self.hidden, self.layers = lstm.hidden_size, lstm.num_layers
        self.dtype = lstm.weight_ih_l0.dtype
        self.params: list[tuple[torch.Tensor, ...]] = []
        for k in range(self.layers):
            w_ih, w_hh = getattr(lstm, f"weight_ih_l{k}").detach(), getattr(lstm, f"weight_hh_l{k}").detach()
            packed = _mkldnn._reorder_mkldnn_rnn_layer_weight(w_ih, w_hh, self.hidden, False, True, False)
            biases = (getattr(lstm, f"bias_ih_l{k}").detach(), getattr(lstm, f"bias_hh_l{k}").detach())
            self.params.append((*packed, *biases))

    def forward(self, x: torch.Tensor, state: tuple[torch.Tensor, torch.Tensor] | None = None):
        y = x.to(self.dtype).transpose(0, 1).contiguous()  # (T, N, C)
        if state is None:
            zeros = y.new_zeros(self.layers, y.shape[1], self.hidden)
            state = (zeros, zeros)
        h0, c0 = (s.to(self.dtype) for s in state)
        hs, cs = [], []
        for k, (w0, w1, b_ih, b_hh) in enumerate(self.params):
            y, h, c, _ = torch.ops.aten.mkldnn_rnn_layer(y, w0, w1, b_ih, b_hh, h0[k:k + 1].contiguous(),
                                                         c0[k:k + 1].contiguous(), False, [], _LSTM_MODE, self.hidden,
                                                         1, True, False, False, False)
            hs.append(h)
            cs.append(c)
        return y.transpose(0, 1).contiguous(), (torch.cat(hs), torch.cat(cs))


def _packed(mod: nn.Module, after: nn.Module | None) -> tuple[nn.Module, bool] | None:
    """The packed replacement of ``mod`` and whether it absorbed the activation module ``after``."""
    if isinstance(mod, nn.Conv2d) and mod.padding_mode == "zeros" and not isinstance(mod.padding, str):
        slope = after.negative_slope if isinstance(after, nn.LeakyReLU) else None
        return PackedConv2d(mod, slope), slope is not None
    if isinstance(mod, nn.Linear):
        relu = isinstance(after, nn.ReLU)
        return PackedLinear(mod, relu), relu
    if isinstance(mod, nn.LSTM) and not (mod.bidirectional or mod.proj_size) and mod.batch_first and mod.bias:
        return PackedLSTM(mod), False
    return None


def pack_for_inference(model: nn.Module) -> int:
    """Swap, **in place**, every Conv2d, Linear and LSTM of an eval-mode ``model`` (already in its
    inference dtype) for its pre-packed oneDNN twin, fusing a directly following LeakyReLU or ReLU
    inside ``nn.Sequential``; returns the number of modules swapped (0 without oneDNN)."""
    if not torch.backends.mkldnn.is_available():
        return 0
    swapped = 0
    for parent in list(model.modules()):
        names = list(parent._modules)
        for i, name in enumerate(names):
            child = parent._modules[name]
            after = parent._modules[names[i + 1]] if isinstance(parent, nn.Sequential) and i + 1 < len(names) else None
            rep = _packed(child, after) if child is not None else None
            if rep is None:
                continue
            parent._modules[name] = rep[0]
            if rep[1]:
                parent._modules[names[i + 1]] = nn.Identity()
            swapped += 1
    return swapped


def _joint_layer(mods: tuple[nn.Module, ...], first: bool) -> nn.Module:
    """One layer computing ``mods`` (the same layer of several stacks) side by side: the first layer
    stacks their filters; later convolutions are grouped (group k = stack k), later linear layers
    block-diagonal. Element-wise layers (activations, dropout) are shared as they are."""
    m0 = mods[0]
    if isinstance(m0, nn.Conv2d):
        n = len(mods)
        joint = nn.Conv2d(m0.in_channels * (1 if first else n), m0.out_channels * n, m0.kernel_size, m0.stride,
                          m0.padding, groups=1 if first else n, bias=m0.bias is not None, dtype=m0.weight.dtype)
        joint.weight.copy_(torch.cat([m.weight for m in mods]))
        joint = joint.to(memory_format=torch.channels_last)
    elif isinstance(m0, nn.Linear):
        outs, ins = [m.out_features for m in mods], [m.in_features for m in mods]
        joint = nn.Linear(ins[0] if first else sum(ins), sum(outs), bias=m0.bias is not None, dtype=m0.weight.dtype)
        joint.weight.zero_()
        for k, m in enumerate(mods):
            rows = slice(sum(outs[:k]), sum(outs[:k + 1]))
            cols = slice(None) if first else slice(sum(ins[:k]), sum(ins[:k + 1]))
            joint.weight[rows, cols] = m.weight
    else:
        return copy.deepcopy(m0)
    if m0.bias is not None:
        joint.bias.copy_(torch.cat([m.bias for m in mods]))
    return joint


def _weighted(stack: nn.Sequential) -> list[nn.Module]:
    return [m for m in stack if isinstance(m, (nn.Conv2d, nn.Linear))]


class SharedInputStacks(nn.Module):
    """Several ``nn.Sequential`` stacks of one structure, applied to the same input, run as one stack
    (see ``_joint_layer``). DeepTIO's thermal and hallucination encoders both see the thermal pair, and
    the pose regressor's three heads the LSTM output: at the compact size the oneDNN calls, not the
    arithmetic, dominate, and this halves (encoders) or thirds (heads) them."""

    def __init__(self, stacks: list[nn.Sequential]):
        super().__init__()
        weighted = [_weighted(s) for s in stacks]
        with torch.no_grad():
            self.net = nn.Sequential(*(_joint_layer(mods, k == 0) for k, mods in enumerate(zip(*stacks)))).eval()
        self.dim = 1 if isinstance(weighted[0][-1], nn.Conv2d) else -1
        self.splits = [w[-1].weight.shape[0] for w in weighted]
        self.users = len(stacks)
        self._input: torch.Tensor | None = None
        self._outputs: tuple[torch.Tensor, ...] = ()
        self._left = 0

    @staticmethod
    def compatible(stacks: list[nn.Sequential]) -> bool:
        """Same layer types; convolutions of equal shapes; linear layers chained on a common input."""
        if len({tuple(type(m) for m in s) for s in stacks}) != 1:
            return False
        for k, mods in enumerate(zip(*(_weighted(s) for s in stacks))):
            if isinstance(mods[0], nn.Conv2d) and len({tuple(m.weight.shape) for m in mods}) != 1:
                return False
            if k == 0 and len({m.weight.shape[1] for m in mods}) != 1:
                return False
        return True

    def output(self, x: torch.Tensor, index: int) -> torch.Tensor:
        """Stack ``index``'s output for ``x``; all stacks run on the first request for an input, and the
        result is dropped once every stack has fetched its share."""
        if self._input is not x:
            self._input, self._outputs, self._left = x, self.net(x).split(self.splits, dim=self.dim), self.users
        out = self._outputs[index]
        self._left -= 1
        if self._left == 0:
            self._input, self._outputs = None, ()
        return out


class StackView(nn.Module):
    """Stands in for one stack of a :class:`SharedInputStacks`."""

    def __init__(self, shared: SharedInputStacks, index: int):
        super().__init__()
        self.shared, self.index = shared, index

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.shared.output(x, self.index)


def share_inputs(model: nn.Module) -> int:
    """Run, **in place**, the stacks that DeepTIO / VINet apply to one input as one
    :class:`SharedInputStacks` each: the thermal and hallucination encoders, and the regressor's
    translation, rotation and covariance heads. Returns the number of shared groups formed."""
    groups: list[tuple[list[nn.Module], list[str]]] = []
    thermal, halluc = getattr(model, "thermal", None), getattr(model, "halluc", None)
    if isinstance(thermal, VisualBranch) and isinstance(halluc, VisualBranch):
        groups.append(([model.thermal.encoder, model.halluc.encoder], ["net", "net"]))
    regressor = getattr(model, "regressor", None)
    if isinstance(regressor, PoseRegressor):
        groups.append(([regressor, regressor, regressor], ["trans", "rot", "cov"]))
    formed = 0
    for owners, attrs in groups:
        stacks = [getattr(o, a) for o, a in zip(owners, attrs)]
        if not SharedInputStacks.compatible(stacks):
            continue
        shared = SharedInputStacks(stacks)
        for k, (owner, attr) in enumerate(zip(owners, attrs)):
            setattr(owner, attr, StackView(shared, k))
        formed += 1
    return formed


class FastModel(nn.Module):
    """Converts an eval-mode model **in place** (bf16 weights where available, channels_last, packed
    oneDNN kernels unless ``pack`` is False) and runs it under inference mode, on its arguments cast to
    that dtype, including a carried LSTM state. Weights are cast once (re-casting 136 M fp32 weights on
    every call under autocast cost about 30 % of the paper model's time), so no autocast is needed; the
    converted model no longer trains."""

    def __init__(self, model: nn.Module, bf16: bool | None = None, pack: bool = True):
        super().__init__()
        self.bf16 = cpu_has_bf16() if bf16 is None else bf16
        self.dtype = torch.bfloat16 if self.bf16 else torch.float32
        self.model = model.eval().to(dtype=self.dtype, memory_format=torch.channels_last)
        with torch.no_grad():
            self.shared_groups = share_inputs(self.model) if pack and torch.backends.mkldnn.is_available() else 0
            self.packed_modules = pack_for_inference(self.model) if pack else 0

    def forward(self, *args, **kwargs):
        with torch.inference_mode():
            return self.model(*_cast(args, self.dtype), **{k: _cast(v, self.dtype) for k, v in kwargs.items()})
