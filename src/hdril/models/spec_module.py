"""What every model trained on the demo DataModule shares: the dynamics models and the planner.

Both take the data's layout as ``data`` (linked in by ``hdril fit``, saved in the checkpoint so
a model predicts without the data file), carry the normalisation statistics as buffers, check the
sizes, rates and options they are given the same way, are known by their catalogue name, and
train with Adam over two parameter groups (encoder and decoder, each with its own learning rate,
as in the paper's Table 1). Graph-attention options are one group: a model without a graph
refuses them instead of silently ignoring them.
"""

from __future__ import annotations

import inspect
import warnings
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from contextvars import ContextVar
from typing import Any, ClassVar, Literal, get_args

import lightning as L
import torch
from torch import Tensor, nn

from hdril.data.spec import DataSpec
from hdril.errors import HdrilError
from hdril.models.catalog import catalogue_name
from hdril.models.fc import Activation, FcInit
from hdril.models.graph import FeatureGraphAttention
from hdril.models.loading import CheckpointClassMixin

# The graph-attention options of the models' ``__init__`` (see ``FeatureGraphAttention``).
GRAPH_OPTIONS = (
    "gat_layers",
    "gat_heads",
    "gat_channels",
    "gat_node_embedding",
    "gat_skip",
    "gat_on_state",
)


# Options several models take, by what a valid value is.
SIZE_OPTIONS = (
    "hidden_size",
    "gru_layers",
    "encoder_fc_layers",
    "decoder_fc_layers",
    "gat_layers",
    "gat_heads",
    "gat_channels",
)
RATE_OPTIONS = ("encoder_lr", "decoder_lr")
NON_NEGATIVE_OPTIONS = (
    "kl_weight",
    "encoder_step_weight",
    "weight_decay",
    "gat_node_embedding",
    "state_noise",
)
# ``fused``: one multi-tensor kernel per step (PyTorch's ``fused=True``, CPU and CUDA); about a
# third of the default's time for a Multi model's 22.6 M parameters on this CPU (BENCHMARKS.md).
# ``default``: PyTorch's own choice, what checkpoints from before the option were trained with.
AdamImpl = Literal["fused", "default"]
CHOICE_OPTIONS: dict[str, Any] = {
    "fc_activation": Activation,
    "fc_init": FcInit,
    "adam_impl": AdamImpl,
}


# Set while a checkpoint is being loaded: what it was trained with is kept, not re-judged.
_LOADING: ContextVar[bool] = ContextVar("hdril_loading_checkpoint", default=False)


@contextmanager
def _loading() -> Iterator[None]:
    token = _LOADING.set(True)
    try:
        yield
    finally:
        _LOADING.reset(token)


def require(ok: bool, message: str) -> None:
    if not ok:
        raise HdrilError(message)


def allowed(literal: Any) -> tuple[str, ...]:
    """The values of a ``Literal`` type: the one list a check and its message read."""
    return tuple(str(v) for v in get_args(literal))


def spoken(values: Sequence[str], quote: bool = False) -> str:
    """``a, b or c`` (quoted with ``quote``): the alternatives of an error message."""
    words = [repr(v) if quote else str(v) for v in values]
    return words[0] if len(words) == 1 else ", ".join(words[:-1]) + " or " + words[-1]


def graph_options_unused(init: Callable[..., Any], values: Mapping[str, Any]) -> list[str]:
    """``name=value`` of each graph option in ``values`` that differs from ``init``'s default.

    A model without a graph attention layer is handed these only by mistake (a config copied
    from an Int variant); checkpoints and configs at the defaults load as before.
    """
    defaults = inspect.signature(init).parameters
    return [
        f"{name}={values[name]!r}"
        for name in GRAPH_OPTIONS
        if name in values and name in defaults and values[name] != defaults[name].default
    ]


class SpecModule(CheckpointClassMixin, L.LightningModule):
    """Base of the LightningModules trained on the demo DataModule.

    A subclass calls :meth:`setup_data` in its ``__init__`` and :meth:`two_group_adam` in
    ``configure_optimizers``. Its ``variant`` is its catalogue name unless the class sets one; a
    subclass of no entry inherits its parent's.
    """

    variant: ClassVar[str] = "model"

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        name = catalogue_name(cls)
        if "variant" not in cls.__dict__ and name is not None:
            cls.variant = name  # a class of no entry keeps its parent's (a tweaked GruGru)

    @classmethod
    def load_from_checkpoint(cls, *args: Any, **kwargs: Any) -> Any:  # type: ignore[override]
        """Lightning's loader; options once accepted and ignored only warn (see
        :meth:`check_graph_options`)."""
        with _loading():
            return super().load_from_checkpoint(*args, **kwargs)

    # Options added after checkpoints were already written, with the value those checkpoints
    # were trained with: a checkpoint that lacks one loads with that value, not the new default.
    LEGACY_HPARAMS: ClassVar[dict[str, Any]] = {}

    def on_load_checkpoint(self, checkpoint: dict[str, Any]) -> None:
        saved = checkpoint.get("hyper_parameters") or {}
        for key, legacy in self.LEGACY_HPARAMS.items():
            if key not in saved:
                self.hparams[key] = legacy

    # -- checks ----------------------------------------------------------------------------
    def check_options(self, values: Mapping[str, Any]) -> None:
        """Check the options in ``values`` (an ``__init__``'s locals) that this base knows:
        sizes, learning rates, weights and the FC layers' choices, each named on failure."""
        name = type(self).__name__
        for arg in (a for a in SIZE_OPTIONS if a in values):
            value = values[arg]
            require(
                isinstance(value, int) and not isinstance(value, bool) and value >= 1,
                f"{name}: {arg} must be >= 1, got {value}",
            )
        for arg in (a for a in RATE_OPTIONS if a in values):
            require(values[arg] > 0, f"{name}: {arg} must be positive, got {values[arg]}")
        for arg in (a for a in NON_NEGATIVE_OPTIONS if a in values):
            require(values[arg] >= 0, f"{name}: {arg} must be >= 0, got {values[arg]}")
        for arg, literal in CHOICE_OPTIONS.items():
            if arg in values:
                require(
                    values[arg] in allowed(literal),
                    f"{name}: {arg} must be one of {list(allowed(literal))}, got {values[arg]!r}",
                )

    def check_graph_options(
        self, has_graph: bool, init: Callable[..., Any], values: Mapping[str, Any]
    ) -> None:
        """Refuse graph options (``init``'s defaults aside) that a model without graph
        attention would ignore."""
        if has_graph:
            return
        unused = graph_options_unused(init, values)
        if not unused:
            return
        message = (
            f"{type(self).__name__} has no graph attention, so {', '.join(unused)} would have no "
            "effect; remove the gat_* options (or pick an Int / ResInt variant)"
        )
        if _LOADING.get():  # a checkpoint trained before these were refused: it loads as it was
            warnings.warn(message, stacklevel=2)
            return
        raise HdrilError(message)

    def graph_attention(self) -> FeatureGraphAttention:
        """Graph attention over the state's feature nodes, as the ``gat_*`` options say."""
        hp = self.hparams
        return FeatureGraphAttention(
            self.spec.num_features,
            layers=hp.gat_layers,
            heads=hp.gat_heads,
            channels=hp.gat_channels,
            node_embedding=hp.gat_node_embedding,
            skip=hp.gat_skip,
        )

    # -- data and normalisation ------------------------------------------------------------
    def setup_data(self, data: dict[str, Any] | None) -> DataSpec:
        """The data's layout from ``data``, and its normalisation statistics as buffers."""
        require(
            data is not None,
            f"{type(self).__name__}: 'data' (the dataset layout) is missing; hdril fit links it "
            "from the DataModule, by hand pass DemoDataModule(...).spec_dict",
        )
        assert data is not None
        self.spec = DataSpec.from_dict(data)
        f = self.spec.num_features
        mean = torch.zeros(f) if self.spec.norm_mean is None else torch.tensor(self.spec.norm_mean)
        std = torch.ones(f) if self.spec.norm_std is None else torch.tensor(self.spec.norm_std)
        self.register_buffer("norm_mean", mean.float())
        self.register_buffer("norm_std", std.float())
        return self.spec

    def normalize(self, states: Tensor) -> Tensor:
        return (states - self.norm_mean) / self.norm_std

    def denormalize(self, states: Tensor) -> Tensor:
        return states * self.norm_std + self.norm_mean

    # -- optimisation ----------------------------------------------------------------------
    def two_group_adam(
        self, encoder: list[nn.Parameter], decoder: list[nn.Parameter]
    ) -> torch.optim.Adam:
        """Adam with the encoder and decoder learning rates; every parameter in one group."""
        grouped = {id(p) for p in encoder + decoder}
        missing = [n for n, p in self.named_parameters() if id(p) not in grouped]
        assert not missing, f"parameters in no optimiser group: {missing}"
        hp = self.hparams
        return torch.optim.Adam(
            [
                {"params": encoder, "lr": hp.encoder_lr, "name": "encoder"},
                {"params": decoder, "lr": hp.decoder_lr, "name": "decoder"},
            ],
            weight_decay=hp.weight_decay,
            fused=True if hp.get("adam_impl", "default") == "fused" else None,
        )
