"""Fused recurrent kernels: the decoders' per-tick loops with fewer, larger and cheaper operations.

Why: a decoder applies the same weights at every one of its ~70 ticks. Run through ``nn.Module``
calls, autograd computes a weight gradient at every tick (a (B, in) x (B, out) product: small,
memory-bound) and adds it into the gradient buffer, and under ``torch.autocast`` every call
re-casts its weights. Here each weight is cast to the compute dtype **once per forward**, the
per-tick backward computes only the input gradient, and each weight's gradient is one product
over all ticks' inputs and output gradients, taken when autograd is done with every tick. The
master weights and their gradients stay float32.

The kernels take a *group* of same-shaped modules (one decoder per primitive for Multi models, one
for single models) and run them as one batched computation: weights stacked to (G, out, in),
activations (G, B, features), every matmul a ``bmm``.

Numerics: with ``float32`` the result equals the module path up to summation order. With
``bfloat16`` only the matmuls run in bfloat16, and not the last layer of an FC stack (the
predicted state, the latent statistics, the encoder's next-state head), so outputs are not
rounded to bfloat16; the GRU gates, the recurrent state, the ODE state and everything after the
decoder (loss, KL, normalisation, metrics) stay float32.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal, get_args

import torch
from torch import Tensor, nn
from torch.autograd import Function

ComputeDtype = Literal["auto", "float32", "bfloat16"]
COMPUTE_DTYPES: tuple[str, ...] = get_args(ComputeDtype)
DecoderKernel = Literal["modules", "fused"]
DECODER_KERNELS: tuple[str, ...] = get_args(DecoderKernel)
DecoderInput = Literal["fc_output", "gru_output"]
DECODER_INPUTS: tuple[str, ...] = get_args(DecoderInput)


@functools.cache
def native_bfloat16(device: torch.device) -> bool:
    """Whether ``device`` multiplies bfloat16 matrices in hardware: a CUDA GPU of compute
    capability 8.0 or later, or a CPU with AMX or AVX-512-BF16. Elsewhere bfloat16 matmuls are
    emulated, several times *slower* than float32 (measured on an AVX2-only CPU: about a fifth
    of float32's throughput, ``BENCHMARKS.md``), so ``auto`` must not pick it there."""
    if device.type == "cuda":
        return torch.cuda.get_device_capability(device)[0] >= 8
    if device.type == "cpu":
        return bool(torch.cpu._is_amx_tile_supported() or torch.cpu._is_avx512_bf16_supported())
    return False


def torch_dtype(name: ComputeDtype, device: torch.device | None = None) -> torch.dtype:
    """The dtype ``name`` means on ``device`` (default the CPU): ``auto`` is bfloat16 where the
    hardware has it and float32 elsewhere."""
    if name not in COMPUTE_DTYPES:
        raise ValueError(f"compute dtype must be one of {list(COMPUTE_DTYPES)}, got {name!r}")
    if name == "auto":
        name = "bfloat16" if native_bfloat16(device or torch.device("cpu")) else "float32"
    return torch.bfloat16 if name == "bfloat16" else torch.float32


@dataclass
class _Uses:
    """Every use of one shared Linear in a forward: its inputs and its outputs' gradients."""

    inputs: list[Tensor] = field(default_factory=list)
    grads: list[Tensor] = field(default_factory=list)


class _SharedLinear(Function):
    """Stacks G Linear layers' weights and biases, cast once; their gradients come from the uses.

    Autograd runs this node's backward only after the backward of every op that consumed its
    outputs, so by then ``uses`` holds all ticks' inputs and output gradients.
    """

    @staticmethod
    def forward(ctx: Any, uses: _Uses, dtype: torch.dtype, groups: int, *params: Tensor) -> Any:
        ctx.set_materialize_grads(False)
        ctx.uses = uses
        ctx.param_dtype = params[0].dtype
        ctx.groups = groups
        weights, biases = params[:groups], params[groups:]
        return _stack_as(weights, dtype), _stack_as(biases, dtype)

    @staticmethod
    def backward(ctx: Any, grad_weight: Tensor | None, grad_bias: Tensor | None) -> Any:
        uses: _Uses = ctx.uses
        dtype, groups = ctx.param_dtype, ctx.groups
        weight = None if grad_weight is None else grad_weight.to(dtype)
        bias = None if grad_bias is None else grad_bias.to(dtype)
        if uses.inputs:
            x = torch.cat(uses.inputs, dim=1)  # (G, N, in): every row that went through
            dy = torch.cat(uses.grads, dim=1)  # (G, N, out)
            uses.inputs.clear()
            uses.grads.clear()
            from_uses = torch.bmm(dy.transpose(1, 2), x).to(dtype)
            weight = from_uses if weight is None else weight + from_uses
            # The bias gradient as a product with ones: a bfloat16 sum over rows (or its cast to
            # float32 first) ran several times slower than this matmul on CPU.
            ones = dy.new_ones(dy.shape[0], 1, dy.shape[1])
            bias_from_uses = torch.bmm(ones, dy).squeeze(1).to(dtype)
            bias = bias_from_uses if bias is None else bias + bias_from_uses
        weights = (None,) * groups if weight is None else tuple(weight.unbind(0))
        biases = (None,) * groups if bias is None else tuple(bias.unbind(0))
        return (None, None, None, *weights, *biases)


def _stack_as(tensors: Sequence[Tensor], dtype: torch.dtype) -> Tensor:
    """``torch.stack(tensors).to(dtype)`` in one pass over memory."""
    out = tensors[0].new_empty((len(tensors), *tensors[0].shape), dtype=dtype)
    for slot, t in zip(out, tensors):
        slot.copy_(t.detach())
    return out


class _TappedLinear(Function):
    """``x @ W^T + b`` for stacked (G, B, in) inputs; backward records instead of summing dW."""

    @staticmethod
    def forward(ctx: Any, x: Tensor, weight: Tensor, bias: Tensor, uses: _Uses) -> Tensor:
        ctx.save_for_backward(x, weight)
        ctx.uses = uses
        return torch.baddbmm(bias.unsqueeze(1), x, weight.transpose(1, 2))

    @staticmethod
    def backward(ctx: Any, dy: Tensor) -> Any:
        x, weight = ctx.saved_tensors
        ctx.uses.inputs.append(x)
        ctx.uses.grads.append(dy)
        dx = torch.bmm(dy, weight) if ctx.needs_input_grad[0] else None
        return dx, None, None, None


class StackedLinear:
    """G same-shaped ``nn.Linear`` layers as one, weights cast once (see the module docstring).

    Without autograd (evaluation) the weights are simply stacked and cast.
    """

    def __init__(
        self, weights: Sequence[Tensor], biases: Sequence[Tensor | None], dtype: torch.dtype
    ) -> None:
        if any(b is None for b in biases):
            raise ValueError("fused kernels need Linear layers with a bias")
        params = [*weights, *biases]
        self.tracked = torch.is_grad_enabled() and any(p.requires_grad for p in params)
        self.uses = _Uses()
        if self.tracked:
            self.weight, self.bias = _SharedLinear.apply(self.uses, dtype, len(weights), *params)
        else:
            self.weight = torch.stack(list(weights)).to(dtype)
            self.bias = torch.stack(list(biases)).to(dtype)  # type: ignore[arg-type]
        self.dtype = dtype

    @classmethod
    def of(cls, layers: Sequence[nn.Linear], dtype: torch.dtype) -> StackedLinear:
        return cls([layer.weight for layer in layers], [layer.bias for layer in layers], dtype)

    def __call__(self, x: Tensor) -> Tensor:
        x = x.to(self.dtype)
        if self.tracked:
            return _TappedLinear.apply(x, self.weight, self.bias, self.uses)
        return torch.baddbmm(self.bias.unsqueeze(1), x, self.weight.transpose(1, 2))


def stacked_gru(grus: Sequence[nn.GRU], dtype: torch.dtype) -> list[tuple[StackedLinear, ...]]:
    """Per layer, (input-to-gates, hidden-to-gates) of G GRUs as stacked Linear layers."""
    return [
        tuple(
            StackedLinear(
                [getattr(g, f"weight_{kind}_l{k}") for g in grus],
                [getattr(g, f"bias_{kind}_l{k}") for g in grus],
                dtype,
            )
            for kind in ("ih", "hh")
        )
        for k in range(grus[0].num_layers)
    ]


def gru_cell(x: Tensor, h: Tensor, ih: StackedLinear, hh: StackedLinear) -> Tensor:
    """One GRU step (PyTorch's gate order r, z, n); gates and state in float32."""
    return _gru_gates(ih(x), hh(h), h)


def _gru_gates(gates_in: Tensor, gates_hidden: Tensor, h: Tensor) -> Tensor:
    """The GRU's gate arithmetic on the two gate products (any dtype), in float32."""
    return _GruGates.apply(gates_in, gates_hidden, h)


class _GruGates(Function):
    """The gate arithmetic as one autograd node with a hand-written backward.

    Why: left to autograd, the dozen elementwise ops of a step (plus the casts of both gate
    products to float32 and of their gradients back) each record a node and make their own
    passes over memory; at the per-tick sizes here those passes, not the matmuls, were a
    large share of a training step. The gradients are the same formulas, in fewer passes.
    """

    @staticmethod
    def forward(ctx: Any, gates_in: Tensor, gates_hidden: Tensor, h: Tensor) -> Tensor:
        hidden = h.shape[-1]
        compute = torch.promote_types(h.dtype, torch.float32)  # float32; float64 in checks
        gi, gh = gates_in.to(compute), gates_hidden.to(compute)
        rz = torch.sigmoid_(gi[..., : 2 * hidden] + gh[..., : 2 * hidden])
        r, z = rz[..., :hidden], rz[..., hidden:]
        h_n = gh[..., 2 * hidden :]
        n = torch.tanh_(torch.addcmul(gi[..., 2 * hidden :], r, h_n))
        ctx.save_for_backward(rz, n, h_n, h)
        ctx.dtypes = (gates_in.dtype, gates_hidden.dtype)
        return torch.lerp(n, h, z)  # n + z (h - n)

    @staticmethod
    def backward(ctx: Any, grad: Tensor) -> Any:
        rz, n, h_n, h = ctx.saved_tensors
        hidden = h.shape[-1]
        r, z = rz[..., :hidden], rz[..., hidden:]
        grad_h = grad * z
        grad_n = torch.ops.aten.tanh_backward(grad - grad_h, n)  # through n's tanh
        grad_rz = torch.empty_like(rz)
        torch.mul(grad_n, h_n, out=grad_rz[..., :hidden])
        torch.mul(grad, h - n, out=grad_rz[..., hidden:])
        grad_rz = torch.ops.aten.sigmoid_backward(grad_rz, rz)
        dtype_in, dtype_hidden = ctx.dtypes
        grad_in = grad_rz.new_empty((*rz.shape[:-1], 3 * hidden), dtype=dtype_in)
        grad_in[..., : 2 * hidden].copy_(grad_rz)
        grad_in[..., 2 * hidden :].copy_(grad_n)
        grad_hidden = grad_rz.new_empty(grad_in.shape, dtype=dtype_hidden)
        grad_hidden[..., : 2 * hidden].copy_(grad_rz)
        grad_hidden[..., 2 * hidden :].copy_(grad_n * r)
        return grad_in, grad_hidden, grad_h


def _flatten(module: nn.Module) -> list[nn.Module]:
    if isinstance(module, nn.Sequential):
        return [leaf for child in module for leaf in _flatten(child)]
    return [module]


def stacked_stack(
    stacks: Sequence[nn.Module], dtype: torch.dtype, float32_output: bool = True
) -> Callable[[Tensor], Tensor]:
    """G same-shaped FC stacks (Sequentials of Linear and parameter-free activations) as one.

    ``float32_output``: the last Linear layer runs in float32, so a predicted state or latent
    statistic is not rounded to bfloat16's 8 mantissa bits (a narrow layer: cheap).
    """
    columns = list(zip(*(_flatten(s) for s in stacks)))
    last = max(i for i, column in enumerate(columns) if isinstance(column[0], nn.Linear))
    steps: list[Callable[[Tensor], Tensor]] = []
    for i, column in enumerate(columns):
        if isinstance(column[0], nn.Linear):
            layer_dtype = torch.float32 if float32_output and i == last else dtype
            steps.append(StackedLinear.of(column, layer_dtype))  # type: ignore[arg-type]
        elif any(True for _ in column[0].parameters()):
            raise ValueError(f"fused FC stacks take Linear layers and activations, not {column[0]}")
        else:
            steps.append(column[0])

    def run(x: Tensor) -> Tensor:
        for step in steps:
            x = step(x)
        return x

    return run


def decode_gru(
    grus: Sequence[nn.GRU],
    fcs: Sequence[nn.Module],
    z: Tensor,
    steps: int,
    feed: DecoderInput,
    dtype: torch.dtype,
) -> Tensor:
    """G GRU decoders at once: latent ``z`` (G, B, H) -> states (G, B, steps, F), float32.

    ``feed="fc_output"``: each tick's input is the previous tick's state (the FC stack's output),
    zeros first; ``"gru_output"``: the top GRU layer's previous output, and the FC stack reads
    all ticks out at once after the loop.
    """
    gru_layers = stacked_gru(grus, dtype)
    fc = stacked_stack(fcs, dtype)
    z = z.float()
    h = [z for _ in gru_layers]
    inp = z.new_zeros(z.shape[0], z.shape[1], grus[0].input_size)
    outputs = []
    for _ in range(steps):
        x = inp
        for k, (ih, hh) in enumerate(gru_layers):
            h[k] = gru_cell(x, h[k], ih, hh)
            x = h[k]
        inp = fc(x).float() if feed == "fc_output" else x
        outputs.append(inp)
    out = torch.stack(outputs, dim=2)  # (G, B, steps, F or H)
    if feed == "gru_output":
        g, b = out.shape[:2]
        out = fc(out.reshape(g, b * steps, -1)).float().reshape(g, b, steps, -1)
    return out


def fused_field(
    field: nn.Module,
    dtype: torch.dtype,
    net_input: Callable[[Tensor, Tensor], Tensor] | None = None,
) -> Callable[[Tensor, Tensor], Tensor]:
    """An ODE vector field ``f(t, h)`` (a Sequential of Linear and activations) with weights
    cast once; the state ``h`` (B, H) stays float32. ``net_input(t, h)``, where given, builds
    the network's input from the time and the state (default: the state alone)."""
    run = stacked_stack([field], dtype, float32_output=False)  # inside the solver loop

    def f(t: Tensor, h: Tensor) -> Tensor:
        x = h if net_input is None else net_input(t, h)
        return run(x.unsqueeze(0)).float().squeeze(0)

    return f


def encode_gru(grus: Sequence[nn.GRU], inputs: Tensor, dtype: torch.dtype) -> Tensor:
    """G GRUs over known input sequences (G, B, S, in) from a zero state: the top layer's
    outputs (G, B, S, H), float32. Each layer's input-to-gate product is one matmul over all
    ticks; only the hidden-to-gate product runs per tick."""
    x = inputs
    g, b, s = x.shape[:3]
    for ih, hh in stacked_gru(grus, dtype):
        gates_in = ih(x.reshape(g, b * s, -1)).reshape(g, b, s, -1)  # cast per tick
        h = gates_in.new_zeros(g, b, grus[0].hidden_size, dtype=torch.float32)
        outputs = []
        for tick in gates_in.unbind(2):  # unbind, not indexing: one gradient buffer, not S
            h = _gru_gates(tick, hh(h), h)
            outputs.append(h)
        x = torch.stack(outputs, dim=2)
    return x
