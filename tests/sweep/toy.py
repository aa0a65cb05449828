"""A real dynamics model with two knobs the sweep tests turn to force an outcome."""

from __future__ import annotations

from typing import Any

from torch import Tensor

from hdril.models.variants import GruGru


class Scored(GruGru):
    """GruGru that also logs ``val/score`` (its validation loss plus ``penalty``), so a test
    decides which trial the pruner stops; whose training loss is NaN with ``nan_loss``; and
    which acts as if Ctrl-C was pressed during its first step with ``interrupt``."""

    def __init__(
        self, penalty: float = 0.0, nan_loss: bool = False, interrupt: bool = False, **kwargs: Any
    ) -> None:
        super().__init__(**kwargs)
        self.penalty = penalty
        self.nan_loss = nan_loss
        self.interrupt = interrupt

    def training_step(self, batch: dict[str, Any], batch_idx: int) -> Tensor:
        if self.interrupt:
            raise KeyboardInterrupt
        loss = super().training_step(batch, batch_idx)
        return loss * float("nan") if self.nan_loss else loss

    def validation_step(self, batch: dict[str, Any], batch_idx: int) -> None:
        super().validation_step(batch, batch_idx)
        score = self.objective(batch, sample=False)["loss"] + self.penalty
        self.log("val/score", score, batch_size=batch["states"].shape[0])
