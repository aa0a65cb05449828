"""The planner's trivial baseline: the primitive order of the training demo that started closest.

Where a task's expert chooses its primitive order from the start (a primitive inserted when the
start demands it), what HDR-IL's learned planner buys has to be measured against the simplest
rule that could make the same choice. This one is a closed-form nearest neighbour: the training
demo whose observed start states are closest in normalised units gives its order, and at every
boundary the next primitive of that order (then "done") is the answer. It reads the first
states only, so unlike the planner it cannot react to what execution did after the start; the
projection and closed loop call it exactly as they call the planner (``predict_next``).

Fitted by ``hdril fit`` in one pass, like the trajectory baselines, into a checkpoint ``hdril
evaluate --planner`` takes.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, ClassVar

import lightning as L
import numpy as np
import torch
from torch import Tensor

from hdril.data.spec import DataSpec
from hdril.errors import HdrilError
from hdril.models.baselines import collect_demos, prepare_closed_form, resize_fitted_buffers
from hdril.models.loading import CheckpointClassMixin
from hdril.models.planner import DONE, boundary_labels, boundary_ticks


class NearestOrder(CheckpointClassMixin, L.LightningModule):
    """The nearest training start's primitive order, at every boundary.

    Args:
        data: layout and normalisation of the data (a ``DataSpec`` as a dict); ``hdril fit``
            links it from the DataModule, as for the planner.
    """

    variant: ClassVar[str] = "nearest_order"

    def __init__(self, data: dict[str, Any] | None = None) -> None:
        super().__init__()
        if data is None:
            raise HdrilError(
                "NearestOrder: 'data' (the dataset layout) is missing; hdril fit links it from "
                "the DataModule, by hand pass DemoDataModule(...).spec_dict"
            )
        self.spec = DataSpec.from_dict(data)
        self.save_hyperparameters()
        prepare_closed_form(self, self.spec)
        self.register_buffer("seeds", torch.zeros(0))  # (n, k * F) normalised training starts
        self.register_buffer("orders", torch.zeros(0, dtype=torch.long))  # (n,) their orders
        self.register_buffer("fitted", torch.zeros((), dtype=torch.bool))
        self.register_load_state_dict_pre_hook(resize_fitted_buffers)
        self.labels = [*self.spec.primitive_names, DONE]
        self._val_hits: list[Tensor] = []

    def normalize(self, states: Tensor) -> Tensor:
        return (states - self.norm_mean) / self.norm_std

    # -- fitting -------------------------------------------------------------------------------
    def fit_arrays(self, states: np.ndarray, sequence: np.ndarray) -> None:
        """Keep every training demo's observed start (raw (n, T, F)) and its order (n,)."""
        k = self.spec.observed
        sequence = np.asarray(sequence, dtype=np.int64)
        if states.ndim != 3 or len(states) == 0 or sequence.shape != (len(states),):
            raise HdrilError(
                f"NearestOrder: needs (n, T, F) training demos and one order each, got "
                f"{states.shape} and {sequence.shape}"
            )
        if ((sequence < 0) | (sequence >= self.spec.num_sequences)).any():
            raise HdrilError(
                f"NearestOrder: primitive orders outside the {self.spec.num_sequences} declared"
            )
        start = self.normalize(torch.as_tensor(states[:, :k], dtype=torch.float32))
        self.seeds = start.flatten(1)
        self.orders = torch.as_tensor(sequence)
        self.fitted.fill_(True)

    def on_fit_start(self) -> None:
        datamodule = getattr(self.trainer, "datamodule", None)
        if datamodule is None:
            raise HdrilError("NearestOrder: fitting needs a DataModule")
        states, index, sequence = collect_demos(datamodule.train_dataloader())
        if states is None:
            raise HdrilError("NearestOrder: the training loader gave no demos")
        rows = np.argsort(index)  # the same fit whatever the loader's order
        self.fit_arrays(states[rows], sequence[rows])

    def training_step(self, batch: dict[str, Any], batch_idx: int) -> None:
        if batch_idx == 0:  # a step that changes nothing, so checkpointing runs as for any model
            self.optimizers().step()

    def configure_optimizers(self) -> torch.optim.Optimizer:
        return torch.optim.SGD([self.step_marker], lr=0.0)

    # -- prediction ------------------------------------------------------------------------------
    def order_of(self, trajectory: Tensor) -> Tensor:
        """(B,) the order of the training demo nearest to each trajectory's observed start."""
        if not bool(self.fitted):
            raise HdrilError("NearestOrder: not fitted yet (run hdril fit first)")
        k = self.spec.observed
        start = self.normalize(trajectory[:, :k].float()).flatten(1)
        return self.orders[torch.cdist(start.double(), self.seeds.double()).argmin(dim=1)]

    @torch.no_grad()
    def predict_next(
        self, trajectory: Tensor, end: int, ran: Sequence[int] | None = None
    ) -> Tensor:
        """One-hot (B, P + 1) of what follows tick ``end`` in each start's nearest order: the
        primitive whose first tick is ``end`` (the one running there, between boundaries), or
        "done" from the order's end on. ``ran`` (the primitives run so far) is not read: the
        tick already gives the position in the order."""
        out = torch.zeros(trajectory.shape[0], len(self.labels))
        for row, order in enumerate(self.order_of(trajectory).tolist()):
            ticks, labels = boundary_ticks(self.spec, order), boundary_labels(self.spec, order)
            at = max(j for j, tick in enumerate(ticks) if tick <= max(end, 0))
            out[row, labels[at]] = 1.0
        return out

    # -- validation: how often the nearest order is the demo's own -----------------------------
    def validation_step(self, batch: dict[str, Any], batch_idx: int) -> None:
        self._val_hits.append(self.order_of(batch["states"]) == batch["sequence"])

    def on_validation_epoch_end(self) -> None:
        hits = torch.cat(self._val_hits) if self._val_hits else torch.zeros(0, dtype=torch.bool)
        self._val_hits = []
        if len(hits) and bool(self.fitted):
            accuracy = hits.float().mean()
            self.log_dict({"val/accuracy": accuracy, "val/loss": 1.0 - accuracy})
