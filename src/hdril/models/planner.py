"""The planning model: which primitive comes next, read from the states observed so far.

HDR-IL asks the planner at every primitive boundary: given the trajectory up to here (the start
state at the first boundary, the previous primitive's states later), which primitive runs next,
or is the task done. The samples are built from whole demonstrations, so the planner shares the
DataModule of the single dynamics models: one sample per boundary of every demo (the start, each
primitive's first tick, and the end, labelled "done"), its input the last ``history`` states
before the boundary.

Architecture (paper, design §5): the dynamics encoder (graph attention over the state's feature
nodes, GRU, FC layers; no Res skip) into a deterministic latent, a one-step GRU decoder whose
initial state is that latent, and FC layers to one logit per primitive plus "done". The decoder
reads the window's last state (a zero input, as in the dynamics decoder, would leave its input
weights without any use or gradient).

The original's flaws, each a named option defaulting to the fix:

* ``softmax_before_loss`` (default False): the original applied cross-entropy to softmax
  outputs, which squashes the gradients; True keeps that.
* ``first_state_only`` (default False): the original read only the first state of its input
  sequence; True keeps that.

Beyond the paper, ``progress_input`` (default False) also gives the decoder the primitives run
so far (how often each ran). The paper's window of recent states does not say which primitive
produced them, so a re-planning planner can choose the same primitive again and again (measured
on ``table_lift_turn``); with the count it can tell "after *turn*" from "after *move*" even where
the states look alike.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, ClassVar

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from hdril.data.spec import DataSpec
from hdril.errors import HdrilError
from hdril.models.fc import Activation, mlp
from hdril.models.fused import (
    COMPUTE_DTYPES,
    DECODER_KERNELS,
    ComputeDtype,
    DecoderKernel,
    encode_gru,
    gru_cell,
    stacked_gru,
    stacked_stack,
    torch_dtype,
)
from hdril.models.spec_module import AdamImpl, SpecModule

DONE = "done"


def boundary_ticks(spec: DataSpec, sequence: int = 0) -> list[int]:
    """Ticks at which the planner decides in a demo of order ``sequence``: each primitive's
    first tick, then the demo's end."""
    return [start for _, start, _ in spec.sequence_bounds(sequence)] + [
        spec.sequence_ticks(sequence)
    ]


def boundary_labels(spec: DataSpec, sequence: int = 0) -> list[int]:
    """The right decision at each of ``boundary_ticks``: the order's primitives, then "done"
    (label ``num_primitives``)."""
    return [*spec.primitive_sequences[sequence], spec.num_primitives]


def history_window(trajectory: Tensor, end: int, history: int, observed: int) -> Tensor:
    """The ``history`` states before tick ``end`` of ``trajectory`` (B, T, F), left-padded.

    At the first boundary (``end == 0``) only the observed start states exist. Missing early
    states are filled with the first state, so every window has the same length.
    """
    stop = max(end, observed)
    window = trajectory[:, max(0, stop - history) : stop]
    missing = history - window.shape[1]
    if missing > 0:
        window = torch.cat([window[:, :1].expand(-1, missing, -1), window], dim=1)
    return window


class Planner(SpecModule):
    """Predicts the next primitive (or "done") from a window of raw states.

    Args:
        data: layout and normalisation of the data (filled by ``hdril fit`` from the DataModule).
        hidden_size: GRU hidden size, FC width and latent size (paper: 512).
        encoder_fc_layers: FC layers after the encoder GRU (paper: table lift 3, peg 9).
        decoder_fc_layers: FC layers from the decoder GRU to the logits (paper: 4 / 8).
        fc_activation: non-linearity between FC layers (``none``: the original's flaw).
        encoder_lr: Adam learning rate of the encoder group (graph, GRU, FC).
        decoder_lr: Adam learning rate of the decoder group.
        weight_decay: Adam weight decay.
        history: states the planner reads before each boundary (default: the longest primitive).
        state_noise: standard deviation of Gaussian noise added to the normalised input states
            in training, so the planner tolerates the dynamics models' prediction errors.
        use_graph: graph attention over the feature nodes before the GRU (paper: yes); without
            it the ``gat_*`` options must stay at their defaults.
        gat_layers: attention layers (paper: 1).
        gat_heads: attention heads (paper: 1).
        gat_channels: channels per node and head.
        gat_node_embedding: learned node identity appended to node values (0: paper).
        gat_skip: also feed the raw state to the GRU next to the attention output.
        softmax_before_loss: the original's flaw (see module docstring).
        first_state_only: the original's flaw (see module docstring).
        progress_input: also read the primitives run before the boundary (a count per
            primitive, beside the window's last state at the decoder GRU); ``predict_next`` then
            needs them (``ran``). The training samples take them from each demo's own order.
        kernel: ``fused`` runs the network through ``hdril.models.fused`` (weights cast once per
            forward, the encoder GRU's weight gradients once per window); ``modules`` through
            its ``nn.Module`` calls, the reference. The same function either way.
        compute_dtype: dtype of the fused kernel's matmuls (``bfloat16``: float32 master
            weights, GRU state, logits and loss; needs ``kernel: fused``). ``auto``: bfloat16
            where the hardware has it, float32 elsewhere (as the dynamics models').
        adam_impl: ``fused`` (one multi-tensor Adam kernel per step) or ``default``
            (PyTorch's own choice, the reference path's).
    """

    def __init__(
        self,
        data: dict[str, Any] | None = None,
        hidden_size: int = 512,
        encoder_fc_layers: int = 3,
        decoder_fc_layers: int = 4,
        fc_activation: Activation = "relu",
        encoder_lr: float = 5e-5,
        decoder_lr: float = 5e-5,
        weight_decay: float = 0.0,
        history: int | None = None,
        state_noise: float = 0.05,
        use_graph: bool = True,
        gat_layers: int = 1,
        gat_heads: int = 1,
        gat_channels: int = 1,
        gat_node_embedding: int = 0,
        gat_skip: bool = False,
        softmax_before_loss: bool = False,
        first_state_only: bool = False,
        progress_input: bool = False,
        kernel: DecoderKernel = "fused",
        compute_dtype: ComputeDtype = "auto",
        adam_impl: AdamImpl = "fused",
    ) -> None:
        super().__init__()
        if kernel not in DECODER_KERNELS or compute_dtype not in COMPUTE_DTYPES:
            raise HdrilError(
                f"Planner: kernel must be one of {list(DECODER_KERNELS)} and compute_dtype one of "
                f"{list(COMPUTE_DTYPES)}, got {kernel!r}, {compute_dtype!r}"
            )
        if kernel == "modules" and compute_dtype == "bfloat16":
            raise HdrilError(
                f"Planner: compute_dtype {compute_dtype!r} needs kernel: fused "
                "(the module path runs in float32)"
            )
        self.setup_data(data)
        self.check_options(locals())
        if history is not None and history < 1:
            raise HdrilError(f"Planner: history must be >= 1 state, got {history}")
        self.check_graph_options(use_graph, Planner.__init__, locals())
        self.history = int(history or max(self.spec.primitive_ticks))
        self.save_hyperparameters()
        f = self.spec.num_features
        self.labels = [*self.spec.primitive_names, DONE]
        self.graph = self.graph_attention() if use_graph else None
        gru_in = self.graph.out_dim if self.graph is not None else f
        self.encoder_gru = nn.GRU(gru_in, hidden_size, batch_first=True)
        self.encoder_fc = mlp(
            hidden_size, hidden_size, hidden_size, encoder_fc_layers, fc_activation
        )
        progress = self.spec.num_primitives if progress_input else 0
        self.decoder_gru = nn.GRU(f + progress, hidden_size, batch_first=True)
        self.decoder_fc = mlp(
            hidden_size, hidden_size, len(self.labels), decoder_fc_layers, fc_activation
        )
        n = len(self.labels)
        for stage in ("val", "test"):
            self.register_buffer(f"{stage}_confusion", torch.zeros(n, n), persistent=False)

    # -- the network -----------------------------------------------------------------------
    @property
    def reads_progress(self) -> bool:
        return bool(self.hparams.get("progress_input", False))

    def forward(self, window: Tensor, progress: Tensor | None = None) -> Tensor:
        """Logits (B, P + 1) from a window of normalised states (B, H, F) and the primitives run
        before it (B, P): how often each ran, read only with ``progress_input``."""
        if self.hparams.first_state_only:
            window = window[:, :1]
        last = window[:, -1]
        if self.reads_progress:
            if progress is None or progress.shape != (window.shape[0], self.spec.num_primitives):
                got = None if progress is None else tuple(progress.shape)
                raise HdrilError(
                    "Planner: this planner reads the primitives run so far (progress_input); "
                    f"pass a ({window.shape[0]}, {self.spec.num_primitives}) count, got {got}"
                )
            last = torch.cat([last, progress.to(last)], dim=-1)
        x = self.graph(window) if self.graph is not None else window
        kernel, dtype = self._kernel()
        if kernel == "fused":
            return self._fused(x, last, dtype)
        _, h = self.encoder_gru(x)
        latent = self.encoder_fc(h[-1])
        out, _ = self.decoder_gru(last.unsqueeze(1), latent.unsqueeze(0))
        return self.decoder_fc(out[:, 0])

    def _fused(self, x: Tensor, last: Tensor, dtype: torch.dtype) -> Tensor:
        """``forward``'s network through ``hdril.models.fused``; float32 logits."""
        out = encode_gru([self.encoder_gru], x.unsqueeze(0), dtype)  # (1, B, H, hidden)
        latent = stacked_stack([self.encoder_fc], dtype)(out[:, :, -1]).float()
        ((ih, hh),) = stacked_gru([self.decoder_gru], dtype)
        h = gru_cell(last.unsqueeze(0), latent, ih, hh)
        return stacked_stack([self.decoder_fc], dtype)(h).float().squeeze(0)

    def _kernel(self) -> tuple[DecoderKernel, torch.dtype]:
        """The network's path and its matmuls' dtype (the module path runs in float32)."""
        kernel = self.hparams.get("kernel", "modules")
        if kernel == "modules":
            return kernel, torch.float32
        return kernel, torch_dtype(self.hparams.compute_dtype, self.device)

    # Checkpoints from before these options were written with the module path in float32.
    LEGACY_HPARAMS: ClassVar[dict[str, Any]] = {
        "kernel": "modules",
        "compute_dtype": "float32",
        "adam_impl": "default",
    }

    def progress_counts(self, ran: Sequence[int], rows: int = 1) -> Tensor:
        """(rows, P) how often each primitive occurs in ``ran``, the same for every row."""
        counts = torch.zeros(self.spec.num_primitives)
        for primitive in ran:
            counts[primitive] += 1.0
        return counts.expand(rows, -1)

    @torch.no_grad()
    def predict_next(
        self, trajectory: Tensor, end: int, ran: Sequence[int] | None = None
    ) -> Tensor:
        """Probabilities (B, P + 1) of what follows tick ``end`` of raw ``trajectory`` (B, T, F),
        the primitives ``ran`` so far having run (read only with ``progress_input``)."""
        window = history_window(self.normalize(trajectory), end, self.history, self.spec.observed)
        progress = None
        if self.reads_progress:
            if ran is None:
                raise HdrilError(
                    "Planner: this planner reads the primitives run so far (progress_input); "
                    "predict_next needs ran="
                )
            progress = self.progress_counts(ran, window.shape[0]).to(window.device)
        return self(window, progress).softmax(dim=-1)

    # -- samples ---------------------------------------------------------------------------
    def boundary_samples(
        self, states: Tensor, sequence: Tensor | None = None
    ) -> tuple[Tensor, Tensor, Tensor]:
        """Windows (S, H, F), the primitives run before each (S, P: how often each ran) and
        labels (S,) from whole demos (B, T, F), raw states, that run the primitive orders
        ``sequence`` (B,) (default: the first declared): one sample per boundary of each demo's
        own order (B * (P + 1) samples for data of one order)."""
        normalised = self.normalize(states)
        if sequence is None:
            sequence = torch.zeros(states.shape[0], dtype=torch.long)
        windows, progress, labels = [], [], []
        for s in sorted(set(sequence.tolist())):
            rows = (sequence == s).nonzero().squeeze(1).to(states.device)
            demos = normalised[rows]
            ticks, decisions = boundary_ticks(self.spec, s), boundary_labels(self.spec, s)
            order = self.spec.primitive_sequences[s]
            for j, (label, tick) in enumerate(zip(decisions, ticks)):
                windows.append(history_window(demos, tick, self.history, self.spec.observed))
                progress.append(self.progress_counts(order[:j], len(rows)))
                labels.append(torch.full((len(rows),), label, dtype=torch.long))
        device = states.device
        return torch.cat(windows), torch.cat(progress).to(device), torch.cat(labels).to(device)

    def loss(self, logits: Tensor, labels: Tensor) -> Tensor:
        if self.hparams.softmax_before_loss:
            return F.cross_entropy(logits.softmax(dim=-1), labels)
        return F.cross_entropy(logits, labels)

    # -- Lightning hooks -------------------------------------------------------------------
    def training_step(self, batch: dict[str, Any], batch_idx: int) -> Tensor:
        windows, progress, labels = self.boundary_samples(batch["states"], batch.get("sequence"))
        noise = self.hparams.state_noise
        if noise > 0:
            windows = windows + noise * torch.randn_like(windows)
        logits = self(windows, progress)
        loss = self.loss(logits, labels)
        accuracy = (logits.argmax(dim=-1) == labels).float().mean()
        size = batch["states"].shape[0]
        self.log("train/loss", loss, prog_bar=True, batch_size=size)
        self.log("train/accuracy", accuracy, batch_size=size, on_step=False, on_epoch=True)
        return loss

    def _evaluate(self, batch: dict[str, Any], stage: str) -> None:
        windows, progress, labels = self.boundary_samples(batch["states"], batch.get("sequence"))
        logits = self(windows, progress)
        predicted = logits.argmax(dim=-1)
        size = batch["states"].shape[0]
        self.log(f"{stage}/loss", self.loss(logits, labels), batch_size=size, sync_dist=True)
        self.log(
            f"{stage}/accuracy",
            (predicted == labels).float().mean(),
            prog_bar=True,
            batch_size=size,
            sync_dist=True,
        )
        n = len(self.labels)
        counts = torch.bincount(labels * n + predicted, minlength=n * n).reshape(n, n)
        confusion = getattr(self, f"{stage}_confusion")
        confusion += counts.to(confusion)

    def _end(self, stage: str) -> None:
        confusion = getattr(self, f"{stage}_confusion")
        if self.trainer.world_size > 1:
            confusion = self.trainer.strategy.reduce(confusion, reduce_op="sum")
        self.confusion = {"labels": list(self.labels), "matrix": confusion.long().tolist()}
        getattr(self, f"{stage}_confusion").zero_()

    def validation_step(self, batch: dict[str, Any], batch_idx: int) -> None:
        self._evaluate(batch, "val")

    def on_validation_epoch_end(self) -> None:
        self._end("val")

    def test_step(self, batch: dict[str, Any], batch_idx: int) -> None:
        self._evaluate(batch, "test")

    def on_test_epoch_end(self) -> None:
        self._end("test")
        if self.trainer.is_global_zero:
            print(format_confusion(self.confusion["labels"], self.confusion["matrix"]))

    def configure_optimizers(self) -> torch.optim.Optimizer:
        encoder = [*self.encoder_gru.parameters(), *self.encoder_fc.parameters()]
        if self.graph is not None:
            encoder += list(self.graph.parameters())
        decoder = [*self.decoder_gru.parameters(), *self.decoder_fc.parameters()]
        return self.two_group_adam(encoder, decoder)


def format_confusion(labels: list[str], matrix: list[list[int]]) -> str:
    """A plain-text confusion matrix: rows are the true label, columns the predicted one."""
    width = max(6, *(len(name) for name in labels)) + 1
    head = "true \\ pred".ljust(width) + "".join(name[:width].rjust(width) for name in labels)
    rows = [
        name.ljust(width) + "".join(str(v).rjust(width) for v in row)
        for name, row in zip(labels, matrix)
    ]
    return "\n".join([head, *rows])
