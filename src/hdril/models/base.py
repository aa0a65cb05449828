"""LightningModules for the dynamics models: the shared config schema, losses, metrics, rollout.

A variant is a subclass that sets a few class attributes (graph attention or not, Res skip or
not, one network or one per primitive) or overrides ``build_decoder``; its typed ``__init__``
(inherited, or extended with ``**kwargs``) is its config schema for LightningCLI.

Deliberate choices about the original models' flaws (design §5), each a named option:

* ``kl_weight`` (default 1e-3): the original had no KL term, so it was not a VAE; 0.0 keeps that.
* ``log_variance_as_std`` (default False): the original used the "log-variance" output directly as
  a standard deviation; True keeps that. Either way the spread is softly bounded
  (``logvar_bound``), so a bad learning rate cannot make the loss NaN through ``exp``/``log``.
* ``fc_activation`` (default ``relu``): the original had no non-linearity between FC layers;
  ``none`` keeps that (and makes 18 stacked layers one linear map).
* ``encoder_step_weight`` (default 1.0): the encoder's output-to-next-input head was never trained
  under teacher forcing but used free-running at test; a one-step prediction loss trains it.
  0.0 keeps the flaw. ``teacher_forcing: false`` (free-running in training too) and
  ``encoder_reads: observed`` (the encoder reads only the observed states) are the other ways out.
* batch size 1: a DataModule option (``data.batch_size``), 32 in the shipped configs.
* The planner's flaws (cross-entropy on softmax outputs, first state only) belong to the planning
  model, which is not among these classes.
"""

from __future__ import annotations

from typing import Any, ClassVar, Literal

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor, nn

from hdril.errors import HdrilError
from hdril.models.chain import by_sequence
from hdril.models.decoder import RecurrentDecoder
from hdril.models.encoder import RecurrentEncoder
from hdril.models.fc import Activation, FcInit
from hdril.models.fused import (
    COMPUTE_DTYPES,
    DECODER_INPUTS,
    DECODER_KERNELS,
    ComputeDtype,
    DecoderInput,
    DecoderKernel,
    torch_dtype,
)
from hdril.models.graph import FeatureGraphAttention
from hdril.models.latent import GaussianLatent
from hdril.models.net import DynamicsNet, EncoderReads, NetOutput, Output
from hdril.models.spec_module import AdamImpl, SpecModule, allowed, require, spoken
from hdril.models.trajectory_metrics import TrajectoryMetrics, error_metrics

LrSchedule = Literal["constant", "plateau", "cosine"]


class DynamicsModel(TrajectoryMetrics, SpecModule):
    """Base of every dynamics model. Not a variant itself: configs pick a subclass.

    Args:
        data: layout and normalisation of the data (a ``DataSpec`` as a dict). ``hdril fit``
            fills it from the DataModule; by hand, pass ``DemoDataModule(...).spec_dict``.
        hidden_size: GRU hidden size, FC width and latent size (paper: 512).
        gru_layers: stacked GRU layers in encoder and decoder (paper: 1; the paper's "layers"
            are the time steps of the unrolled GRU).
        encoder_fc_layers: Linear layers after the encoder GRU, the last one doubling the width
            into latent mean and spread (paper: 18 single, 3 multi).
        decoder_fc_layers: Linear layers from decoder GRU output to a state (paper: 19 / 5).
        fc_activation: non-linearity between FC layers; ``none`` is the original's flaw.
        fc_init: ``torch`` (PyTorch's default Linear initialisation) or ``kaiming`` (variance
            kept through depth; see ``hdril.models.fc``). With a non-linearity the single
            models' 18/19-layer stacks need ``kaiming``: under ``torch`` they did not leave the
            mean trajectory.
        encoder_lr: Adam learning rate of the encoder parameter group (GAT, GRU, heads, FC).
        decoder_lr: Adam learning rate of the decoder parameter group.
        weight_decay: Adam weight decay, both groups.
        kl_weight: weight of KL(q(z) || N(0, I)) per sample; 0.0 is the original (no KL).
        log_variance_as_std: read the spread output as a standard deviation (the original).
        logvar_bound: soft bound of the latent log-variance.
        sample_at_eval: sample the latent in validation/test/predict; False uses its mean, so
            predictions are deterministic.
        teacher_forcing: feed the encoder the true states in training (paper); False makes it
            free-run in training as it does at test.
        encoder_reads: ``window`` (paper) or ``observed`` (see ``DynamicsNet``).
        encoder_step_weight: weight of the encoder's next-state loss; 0.0 is the original.
        gat_layers: graph attention layers (paper: 1). The ``gat_*`` options apply to Int
            variants only; the others refuse values other than the defaults.
        gat_heads: attention heads (paper: 1).
        gat_channels: output channels per node and head.
        gat_node_embedding: learned node-identity size appended to node values (0: paper).
        gat_skip: also feed the raw state to the GRU next to the attention output.
        gat_on_state: also attend over the encoder's recurrent state after every step (Int
            variants only; see ``hdril.models.encoder``); slower, a per-step loop.
        output: ``absolute`` states (paper) or ``delta``: offsets from the last observed state.
        latent_init_std: start the latent's spread near this value (the spread half of the
            encoder's last layer starts with this bias and small weights). None: PyTorch's
            default initialisation, a spread near 1, so the decoder first sees mostly noise and
            learns the average trajectory before it learns to use the start state. It must lie
            within the spreads ``logvar_bound`` allows, e^(±logvar_bound / 2).
        lr_schedule: ``constant`` (paper); ``plateau`` multiplies both learning rates by
            ``lr_factor`` when ``val/err_cm/all`` has not improved for ``lr_patience`` epochs
            (works with a time budget); ``cosine`` decays them to ``lr_min`` over
            ``trainer.max_epochs``.
        lr_factor: plateau decay factor.
        lr_patience: plateau patience, in validation epochs.
        lr_min: floor of the decayed learning rates.
        decoder_input: what a GRU decoder feeds back as its next input: ``fc_output`` (the FC
            stack's output, a state: every FC layer inside every recurrent step; this
            package's original reading) or ``gru_output`` (the paper's: the GRU's own output,
            the FC stack a read-out of every tick). GRU decoders only.
        decoder_kernel: ``fused`` runs the decoder's per-tick loop through
            ``hdril.models.fused`` (weights cast once per forward, weight gradients once per
            sequence); ``modules`` through its ``nn.Module`` calls, the reference. The same
            function either way (float32: equal up to summation order).
        compute_dtype: dtype of the fused decoder's matmuls, in training and evaluation;
            ``bfloat16`` keeps float32 master weights and gradients, and the recurrent state,
            loss, KL, normalisation and metrics in float32, and needs ``decoder_kernel:
            fused``. ``auto``: bfloat16 on hardware that multiplies it natively (a CUDA GPU of
            compute capability 8+, a CPU with AMX or AVX-512-BF16), float32 elsewhere, where
            bfloat16 is emulated and slower (``hdril.models.fused.native_bfloat16``).
        batch_sub_models: Multi models only: in the training and validation objective the
            per-primitive encoders and decoders run as one batched computation (stacked
            weights; shorter windows padded, the padding left out of the loss) instead of one
            after another. On the fused kernel only: with ``decoder_kernel: modules`` the
            sub-models run one after another whatever this says. Prediction (``rollout``)
            chains the sub-models, so it never batches them.
        adam_impl: ``fused`` (one multi-tensor Adam kernel per step; the same update up to
            rounding) or ``default`` (PyTorch's own choice, the reference path's).
    """

    variant: ClassVar[str] = "dynamics"  # a variant's own is its catalogue name
    uses_graph: ClassVar[bool] = False
    uses_residual: ClassVar[bool] = False
    per_primitive: ClassVar[bool] = False

    def __init__(
        self,
        data: dict[str, Any] | None = None,
        hidden_size: int = 512,
        gru_layers: int = 1,
        encoder_fc_layers: int = 3,
        decoder_fc_layers: int = 3,
        fc_activation: Activation = "relu",
        fc_init: FcInit = "torch",
        encoder_lr: float = 2e-4,
        decoder_lr: float = 4e-5,
        weight_decay: float = 0.0,
        kl_weight: float = 1e-3,
        log_variance_as_std: bool = False,
        logvar_bound: float = 6.0,
        sample_at_eval: bool = False,
        teacher_forcing: bool = True,
        encoder_reads: EncoderReads = "window",
        encoder_step_weight: float = 1.0,
        gat_layers: int = 1,
        gat_heads: int = 1,
        gat_channels: int = 1,
        gat_node_embedding: int = 0,
        gat_skip: bool = False,
        gat_on_state: bool = False,
        output: Output = "absolute",
        latent_init_std: float | None = None,
        lr_schedule: LrSchedule = "constant",
        lr_factor: float = 0.5,
        lr_patience: int = 2,
        lr_min: float = 1e-6,
        decoder_input: DecoderInput = "fc_output",
        decoder_kernel: DecoderKernel = "fused",
        compute_dtype: ComputeDtype = "auto",
        batch_sub_models: bool = True,
        adam_impl: AdamImpl = "fused",
    ) -> None:
        super().__init__()
        name = type(self).__name__
        for arg, value, options in (
            ("decoder_input", decoder_input, DECODER_INPUTS),
            ("decoder_kernel", decoder_kernel, DECODER_KERNELS),
            ("compute_dtype", compute_dtype, COMPUTE_DTYPES),
        ):
            require(
                value in options, f"{name}: {arg} must be one of {list(options)}, got {value!r}"
            )
        require(
            decoder_kernel == "fused" or compute_dtype != "bfloat16",
            f"{name}: compute_dtype {compute_dtype!r} needs decoder_kernel: fused "
            "(the module path runs in float32)",
        )
        require(
            lr_schedule in allowed(LrSchedule),
            f"{name}: lr_schedule must be {spoken(allowed(LrSchedule))}, got {lr_schedule!r}",
        )
        require(
            output in allowed(Output),
            f"{name}: output must be {spoken(allowed(Output), quote=True)}, got {output!r}",
        )
        # a log-variance bounded to +-logvar_bound allows spreads within e^(+-logvar_bound / 2)
        lowest = 0.0 if log_variance_as_std else float(np.exp(-logvar_bound / 2))
        highest = float(np.exp(logvar_bound / 2))
        require(
            latent_init_std is None or lowest < latent_init_std < highest,
            f"{name}: latent_init_std must lie in ({lowest:.4g}, {highest:.4g}), the spreads "
            f"logvar_bound {logvar_bound:g} allows, got {latent_init_std}",
        )
        require(0 < lr_factor < 1, f"{name}: lr_factor must be in (0, 1), got {lr_factor}")
        require(lr_patience >= 0 and lr_min >= 0, f"{name}: lr_patience, lr_min must be >= 0")
        self.check_options(locals())
        require(logvar_bound > 0, f"{name}: logvar_bound must be positive, got {logvar_bound}")
        require(
            encoder_reads in allowed(EncoderReads),
            f"{name}: encoder_reads must be {spoken(allowed(EncoderReads), quote=True)}, "
            f"got {encoder_reads!r}",
        )
        self.check_graph_options(self.uses_graph, DynamicsModel.__init__, locals())
        self.setup_data(data)
        want = "primitive" if self.per_primitive else "demo"
        require(
            self.spec.windows == want,
            f"{name} trains on {'per-primitive windows' if self.per_primitive else 'whole demos'}"
            f": set data.windows: {want} (got {self.spec.windows!r})",
        )
        self.save_hyperparameters()
        self.position_indices = self.spec.position_indices()  # a list: no device sync per step
        self.nets = nn.ModuleList(
            [self.build_net() for _ in range(self.spec.num_primitives if self.per_primitive else 1)]
        )
        self.metrics = error_metrics(self.spec)

    # -- building --------------------------------------------------------------------------
    def build_graph(self) -> FeatureGraphAttention | None:
        return self.graph_attention() if self.uses_graph else None

    def build_encoder(self) -> RecurrentEncoder:
        hp = self.hparams
        return RecurrentEncoder(
            self.spec.num_features,
            hp.hidden_size,
            hp.hidden_size,
            hp.gru_layers,
            hp.encoder_fc_layers,
            hp.fc_activation,
            graph=self.build_graph(),
            residual_indices=self.spec.object_indices() if self.uses_residual else None,
            state_graph=self.build_graph() if self.uses_graph and hp.gat_on_state else None,
            fc_init=hp.get("fc_init", "torch"),
        )

    def build_decoder(self) -> nn.Module:
        hp = self.hparams
        return RecurrentDecoder(
            self.spec.num_features,
            hp.hidden_size,
            hp.gru_layers,
            hp.decoder_fc_layers,
            hp.fc_activation,
            fc_init=hp.get("fc_init", "torch"),
            decoder_input=hp.get("decoder_input", "fc_output"),
        )

    def build_net(self) -> DynamicsNet:
        hp = self.hparams
        encoder = self.build_encoder()
        latent = GaussianLatent(hp.log_variance_as_std, hp.logvar_bound)
        init_std = hp.get("latent_init_std")
        if init_std is not None:
            head = encoder.fc[-1]
            half = head.out_features // 2
            with torch.no_grad():
                head.weight[half:].mul_(0.1)
                head.bias[half:].fill_(latent.raw_for_std(init_std))
        return DynamicsNet(
            encoder,
            latent,
            self.build_decoder(),
            encoder_reads=hp.encoder_reads,
            output=hp.get("output", "absolute"),
        )

    # -- losses ----------------------------------------------------------------------------
    # Checkpoints from before these options were written with the module path in float32.
    LEGACY_HPARAMS: ClassVar[dict[str, Any]] = {
        "decoder_kernel": "modules",
        "compute_dtype": "float32",
        "batch_sub_models": False,
        "adam_impl": "default",
    }

    def _kernel(self) -> tuple[DecoderKernel, torch.dtype]:
        hp = self.hparams
        kernel = hp.get("decoder_kernel", "modules")
        if kernel == "modules":
            return kernel, torch.float32  # the module path runs in float32 (``auto`` included)
        return kernel, torch_dtype(hp.get("compute_dtype", "float32"), self.device)

    def run_net(
        self, net: DynamicsNet, observed: Tensor, target: Tensor | None, steps: int, **kw: Any
    ) -> NetOutput:
        kernel, dtype = self._kernel()
        return net(observed, target, steps, kernel=kernel, dtype=dtype, **kw)

    def window_loss(
        self, net: DynamicsNet, window: Tensor, sample: bool, weight: Tensor | None = None
    ) -> dict[str, Tensor]:
        """Objective on one normalised window (B, k + m, F): k observed, m to predict."""
        k = self.spec.observed
        observed, target = window[:, :k], window[:, k:]
        teacher_forcing = self.hparams.teacher_forcing
        out = self.run_net(
            net, observed, target, target.shape[1], teacher_forcing=teacher_forcing, sample=sample
        )
        return self.loss_of(out, window, weight)

    def loss_of(
        self, out: NetOutput, window: Tensor, weight: Tensor | None = None
    ) -> dict[str, Tensor]:
        """Reconstruction, KL and encoder-step terms of ``out`` against its ``window``, float32.

        ``weight`` (B, L), 1 on the window ticks that count and 0 elsewhere, leaves out what a
        demo did not run: a shorter order's padding, or a primitive the demo's order skips (a
        sample without any counted tick also leaves its KL term out). None: everything counts.
        """
        hp = self.hparams
        k = self.spec.observed
        target = window[:, k:]
        n = out.next_states.shape[1]
        if weight is None:
            recon = F.mse_loss(out.pred.float(), target)
            step = F.mse_loss(out.next_states.float(), window[:, 1 : 1 + n]) if n else None
            kl = out.kl
        else:
            recon = masked_mse(out.pred.float(), target, weight[:, k:])
            step = masked_mse(out.next_states.float(), window[:, 1 : 1 + n], weight[:, 1 : 1 + n])
            step = step if n else None
            rows = weight.amax(dim=1)
            kl = (out.kl_each * rows).sum() / rows.sum().clamp_min(1.0)
        if step is None:
            step = recon.new_zeros(())
        loss = recon + hp.kl_weight * kl + hp.encoder_step_weight * step
        return {"loss": loss, "recon": recon, "kl": kl, "encoder_step": step}

    def batched_window_losses(
        self, windows: list[Tensor], sample: bool, weights: list[Tensor | None] | None = None
    ) -> list[dict[str, Tensor]]:
        """``window_loss`` of every sub-model, their decoders run as one batched computation.

        Each sub-model's encoder and latent run as in ``window_loss`` (in the same order, so
        the same random draws); the decoders then decode the longest window's length together,
        and each keeps the ticks of its own window: a decoder is causal, so the padding ticks
        after them change nothing before them, and they are left out of the loss.
        """
        k = self.spec.observed
        _, dtype = self._kernel()
        encoded = DynamicsNet.encode_group(
            list(self.nets),  # type: ignore[arg-type]
            [w[:, :k] for w in windows],
            [w[:, k:] for w in windows],
            [w.shape[1] - k for w in windows],
            self.hparams.teacher_forcing,
            sample,
            None,
            dtype,
        )
        longest = max(w.shape[1] - k for w in windows)
        decoders = [net.decoder for net in self.nets]
        z = torch.stack([lat.z for _, lat in encoded])
        pred = RecurrentDecoder.fused(decoders, z, longest, dtype)  # type: ignore[arg-type]
        weights = weights or [None] * len(windows)
        parts = []
        for net, window, weight, (enc, lat), decoded in zip(
            self.nets, windows, weights, encoded, pred.unbind(0)
        ):
            out = net.finish(decoded[:, : window.shape[1] - k], window[:, :k], enc, lat)
            parts.append(self.loss_of(out, window, weight))
        return parts

    def batches_sub_models(self) -> bool:
        kernel, _ = self._kernel()
        return (
            self.per_primitive
            and bool(self.hparams.get("batch_sub_models", False))
            and kernel == "fused"
            and all(isinstance(net.decoder, RecurrentDecoder) for net in self.nets)
        )

    def windows_of(self, batch: dict[str, Any]) -> list[Tensor]:
        """The normalised training windows of a batch: the demo, or one per primitive."""
        if not self.per_primitive:
            return [self.normalize(batch["states"])]
        if "windows" not in batch:
            raise HdrilError(
                f"{type(self).__name__}: batch has no windows; use data.windows: primitive"
            )
        return [self.normalize(w) for w in batch["windows"]]

    def weights_of(self, batch: dict[str, Any], windows: list[Tensor]) -> list[Tensor | None]:
        """Per window, which of its ticks count (``loss_of``); None for data of one order,
        where every tick of every window does."""
        if self.spec.fixed_sequence:
            return [None] * len(windows)
        if not self.per_primitive:
            return [batch["valid"].to(windows[0].dtype)]
        mask = batch["window_mask"].to(windows[0].dtype)  # (B, P): the demo runs primitive p
        return [mask[:, p : p + 1].expand(-1, w.shape[1]) for p, w in enumerate(windows)]

    def objective(self, batch: dict[str, Any], sample: bool) -> dict[str, Tensor]:
        windows = self.windows_of(batch)
        weights = self.weights_of(batch, windows)
        if self.batches_sub_models():
            parts = self.batched_window_losses(windows, sample, weights)
        else:
            parts = [
                self.window_loss(net, w, sample, weight)
                for net, w, weight in zip(self.nets, windows, weights)
            ]
        if weights[0] is None:
            out = {key: torch.stack([p[key] for p in parts]).mean() for key in parts[0]}
        else:  # the mean over the sub-models some demo of the batch ran
            present = torch.stack([w.amax() for w in weights])  # type: ignore[union-attr]
            share = present / present.sum().clamp_min(1.0)
            out = {key: (torch.stack([p[key] for p in parts]) * share).sum() for key in parts[0]}
        if self.per_primitive:
            for name, part in zip(self.spec.primitive_names, parts):
                out[f"loss/{name}"] = part["loss"]
        return out

    # -- prediction ------------------------------------------------------------------------
    def rollout(self, observed: Tensor, sequence: Tensor | None = None) -> Tensor:
        """Free-running prediction of the rest of the demo from raw ``observed`` (B, k, F).

        Returns raw states (B, T - k, F). Multi models chain their sub-models along each
        demo's primitive order ``sequence`` (B,) (default: the first declared order): each is
        seeded by the last ``observed`` states before its primitive, predicted ones where those
        exist; a shorter order's prediction is padded by holding its last state.
        """
        k = self.spec.observed
        if observed.shape[1] != k:
            raise HdrilError(f"rollout needs {k} observed states, got {observed.shape[1]}")
        sample = bool(self.hparams.sample_at_eval)
        trajectory = self.normalize(observed)
        if not self.per_primitive:
            steps = self.spec.num_ticks - k
            pred = self.run_net(
                self.nets[0], trajectory, None, steps, teacher_forcing=False, sample=sample
            ).pred
            return self.denormalize(pred)

        def chain(seed: Tensor, bounds: list[tuple[int, int, int]]) -> Tensor:
            for p, start, end in bounds:
                window = seed[:, :k] if start == 0 else seed[:, start - k : start]
                steps = end - max(start, k)
                pred = self.run_net(
                    self.nets[p], window, None, steps, teacher_forcing=False, sample=sample
                ).pred
                seed = torch.cat([seed, pred.to(seed.dtype)], dim=1)
            return seed

        return self.denormalize(by_sequence(self.spec, trajectory, sequence, chain)[:, k:])

    # -- Lightning hooks -------------------------------------------------------------------
    def training_step(self, batch: dict[str, Any], batch_idx: int) -> Tensor:
        out = self.objective(batch, sample=True)
        size = batch["states"].shape[0]
        self.log("train/loss", out["loss"], prog_bar=True, batch_size=size)
        self.log_dict(
            {f"train/{k}": v for k, v in out.items() if k != "loss"},
            batch_size=size,
            on_step=False,
            on_epoch=True,
        )
        return out["loss"]

    def _evaluate(self, batch: dict[str, Any], stage: str) -> None:
        out = self.objective(batch, sample=False)
        size = batch["states"].shape[0]
        self.log(f"{stage}/loss", out["loss"], prog_bar=True, batch_size=size, sync_dist=True)
        self.log(f"{stage}/recon", out["recon"], batch_size=size, sync_dist=True)
        self.update_rollout_errors(batch, stage)

    # -- optimisation ----------------------------------------------------------------------
    def param_groups(self) -> tuple[list[nn.Parameter], list[nn.Parameter]]:
        encoder = [p for net in self.nets for p in net.encoder.parameters()]
        decoder = [p for net in self.nets for p in net.decoder.parameters()]
        return encoder, decoder

    def configure_optimizers(self) -> Any:
        optimizer = self.two_group_adam(*self.param_groups())
        hp = self.hparams
        if hp.lr_schedule == "plateau":
            scheduler = torch.optim.lr_scheduler.ReduceLROnPlateau(
                optimizer, factor=hp.lr_factor, patience=hp.lr_patience, min_lr=hp.lr_min
            )
            config = {"scheduler": scheduler, "monitor": "val/err_cm/all", "strict": False}
            return {"optimizer": optimizer, "lr_scheduler": config}
        if hp.lr_schedule == "cosine":
            epochs = self.trainer.max_epochs if self.trainer.max_epochs not in (None, -1) else 100
            cosine = torch.optim.lr_scheduler.CosineAnnealingLR(
                optimizer, T_max=max(1, epochs), eta_min=hp.lr_min
            )
            return {"optimizer": optimizer, "lr_scheduler": cosine}
        return optimizer


def masked_mse(pred: Tensor, target: Tensor, weight: Tensor) -> Tensor:
    """Mean squared error over the ticks ``weight`` (B, L) counts, every feature alike."""
    counted = weight.sum() * pred.shape[-1]
    return ((pred - target).square() * weight.unsqueeze(-1)).sum() / counted.clamp_min(1.0)
