"""Training throughput of each variant at the paper's sizes: the reference path beside the fast one.

For each variant config (``conf/<task>/<variant>.yaml``, Table 1 sizes) it builds two models of
the same weights: the **reference** path (``decoder_kernel: modules``, ``compute_dtype:
float32``, Multi sub-models one after another; the planner's ``kernel: modules``) and the
**new** path (the config as shipped, or with ``--new KEY=VALUE`` overrides; ``--old KEY=VALUE``
replaces the reference path by the config with those options, e.g. two decoder inputs at the
demo's hidden size, whose losses then need not agree). On the same data, batch
size and threads, it runs Lightning ``fit`` for a few batches per path, the two paths interleaved
``--repeats`` times so that load from other processes hits both alike, and reports medians:

* train demos/s (a demo is one sequence, or one demo's set of per-primitive windows for Multi;
  the first ``--warmup`` batches of each fit are not timed: the bfloat16 path builds a matmul
  kernel for each new shape, and a Multi batch's padded window lengths vary, so its first few
  batches ran up to 1.6x slower than its steady state);
* validation demos/s: the free-running rollout without gradients (planner: its boundary
  decisions), as ``hdril evaluate`` and the validation metric use it, median of 3 after a
  warm-up;
* the loss of both paths on one fixed batch with the same weights and no sampling, and their
  relative difference;
* the matmul work of one training demo (forward and backward of the loss on that batch, counted
  by ``torch.utils.flop_counter`` on the reference path), the matmul rate each path reaches with
  it, and the rate this CPU reaches on one GRU step's matmul in the new path's dtype
  (``bench/matmul_dtype.py``), measured in the same run. Their ratio bounds what any faster
  kernel in that dtype can still gain: a path already at the matmul rate has nothing left but
  less arithmetic or a cheaper dtype.

The load average before and after is printed: on a shared machine only the ratios mean much.

    .venv/bin/python bench/training.py --data train.h5 --batch-size 64 --warmup 6 --batches 4

It needs a dataset file; make one with ``hdril generate --task table_lift --split train ...``.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from pathlib import Path
from typing import Any

import lightning as L
import torch
import yaml
from torch.utils.flop_counter import FlopCounterMode

from hdril.data.datamodule import DemoDataModule
from hdril.models.planner import Planner
from matmul_dtype import gflops as matmul_gflops

ROOT = Path(__file__).resolve().parents[1]
VARIANTS = (
    "gru_gru",
    "res",
    "int",
    "resint",
    "ode",
    "gru_gru_multi",
    "res_multi",
    "int_multi",
    "resint_multi",
    "planner",
)
REFERENCE = {
    "decoder_kernel": "modules",
    "compute_dtype": "float32",
    "batch_sub_models": False,
    "adam_impl": "default",
}
PLANNER_REFERENCE = {"kernel": "modules", "compute_dtype": "float32", "adam_impl": "default"}


class _Timer(L.Callback):
    """Wall time of the training batches after the first ``warmup``."""

    def __init__(self, warmup: int) -> None:
        self.warmup = warmup
        self.start: float | None = None
        self.end: float | None = None
        self.batches = 0

    def on_train_batch_start(self, trainer: L.Trainer, *args: Any) -> None:
        if trainer.fit_loop.epoch_loop.batch_idx == self.warmup:
            self.start = time.perf_counter()

    def on_train_batch_end(self, trainer: L.Trainer, *args: Any) -> None:
        if self.start is not None:
            self.batches += 1
            self.end = time.perf_counter()


def _model_class(path: str) -> type[L.LightningModule]:
    module, name = path.rsplit(".", 1)
    return getattr(__import__(module, fromlist=[name]), name)


def _parse_overrides(items: list[str], option: str = "--new") -> dict[str, Any]:
    out = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep:
            raise SystemExit(f"{option} takes KEY=VALUE, got {item!r}")
        out[key] = yaml.safe_load(value)
    return out


def _train_rate(
    model: L.LightningModule, dm: DemoDataModule, warmup: int, batches: int, clip: float | None
) -> float:
    timer = _Timer(warmup)
    trainer = L.Trainer(
        max_epochs=1,
        limit_train_batches=warmup + batches,
        limit_val_batches=0,
        logger=False,
        enable_checkpointing=False,
        enable_progress_bar=False,
        enable_model_summary=False,
        gradient_clip_val=clip,
        callbacks=[timer],
    )
    trainer.fit(model, datamodule=dm)
    assert timer.start is not None and timer.end is not None
    return timer.batches * dm.batch_size / (timer.end - timer.start)


@torch.no_grad()
def _validation_rate(model: L.LightningModule, states: torch.Tensor, observed: int) -> float:
    model.eval()

    def run() -> None:
        if isinstance(model, Planner):
            windows, progress, _ = model.boundary_samples(states)
            model(windows, progress)
        else:
            model.rollout(states[:, :observed])

    run()  # warm-up
    times = []
    for _ in range(3):
        t0 = time.perf_counter()
        run()
        times.append(time.perf_counter() - t0)
    model.train()
    return states.shape[0] / statistics.median(times)


def _objective(model: L.LightningModule, batch: dict[str, Any], sample: bool) -> torch.Tensor:
    if isinstance(model, Planner):
        windows, progress, labels = model.boundary_samples(batch["states"])
        return model.loss(model(windows, progress), labels)
    return model.objective(batch, sample=sample)["loss"]


@torch.no_grad()
def _loss(model: L.LightningModule, batch: dict[str, Any]) -> float:
    return float(_objective(model, batch, sample=False))


def _train_flops(model: L.LightningModule, batch: dict[str, Any]) -> float:
    """Matmul FLOPs of one training step on ``batch`` (forward and backward of the loss)."""
    with FlopCounterMode(display=False) as counter:
        _objective(model, batch, sample=True).backward()
    model.zero_grad(set_to_none=True)
    return float(counter.get_total_flops())


def bench_variant(
    task: str,
    variant: str,
    data: Path,
    warmup: int,
    batches: int,
    batch_size: int,
    repeats: int,
    new: dict[str, Any],
    old: dict[str, Any] | None = None,
) -> dict[str, Any]:
    config = yaml.safe_load((ROOT / "conf" / task / f"{variant}.yaml").read_text())
    cls = _model_class(config["model"]["class_path"])
    init = dict(config["model"].get("init_args", {}))
    reference = PLANNER_REFERENCE if issubclass(cls, Planner) else REFERENCE
    if old is not None:  # --old: the config with these options instead of the reference path
        reference = old
    windows = config["data"].get("windows", "demo")
    clip = (config.get("trainer") or {}).get("gradient_clip_val")
    dm = DemoDataModule(data, windows=windows, batch_size=batch_size, val_fraction=0.1)
    dm.setup("fit")
    L.seed_everything(0, verbose=False)  # the shuffled loader's first batch: the same every run
    batch = next(iter(dm.train_dataloader()))
    rates: dict[str, dict[str, list[float]]] = {
        path: {"train": [], "val": []} for path in ("old", "new")
    }
    losses: dict[str, float] = {}
    for repeat in range(repeats):
        for path in ("old", "new"):
            L.seed_everything(repeat, verbose=False)
            options = {**init, **(reference if path == "old" else new)}
            model = cls(data=dm.spec_dict, **options)
            if repeat == 0:
                losses[path] = _loss(model, batch)  # same seed: the same weights in both paths
                if path == "old":
                    flops = _train_flops(model, batch) / batch["states"].shape[0]
            rates[path]["train"].append(_train_rate(model, dm, warmup, batches, clip))
            rates[path]["val"].append(_validation_rate(model, batch["states"], dm.spec.observed))
    params = sum(p.numel() for p in model.parameters())
    result = {
        "params": float(params),
        "loss_old": losses["old"],
        "loss_new": losses["new"],
        "gflop_per_demo": flops / 1e9,
        "dtype": model._kernel()[1],  # auto resolved; the module path runs in float32
    }
    for path in ("old", "new"):
        for stage in ("train", "val"):
            result[f"{stage}_{path}"] = statistics.median(rates[path][stage])
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--data", type=Path, required=True, help="a training dataset file")
    parser.add_argument("--task", default="table_lift")
    parser.add_argument("--variants", nargs="*", default=list(VARIANTS))
    parser.add_argument("--warmup", type=int, default=1, help="untimed batches per fit first")
    parser.add_argument("--batches", type=int, default=3, help="timed batches per fit")
    parser.add_argument("--batch-size", type=int, default=32)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--threads", type=int, default=1, help="torch intra-op threads")
    parser.add_argument(
        "--peak-batches",
        type=int,
        nargs="+",
        default=[16, 64, 256],
        help="batch sizes of the GRU-step matmul whose best rate is the CPU's reference rate",
    )
    parser.add_argument(
        "--new",
        nargs="*",
        default=[],
        metavar="KEY=VALUE",
        help="model options of the new path (default: the config as shipped)",
    )
    parser.add_argument(
        "--old",
        nargs="*",
        metavar="KEY=VALUE",
        help="model options of the old path instead of the reference path (the config as "
        "shipped with these), e.g. to compare two settings of one option",
    )
    args = parser.parse_args()
    new = _parse_overrides(args.new)
    old = None if args.old is None else _parse_overrides(args.old, "--old")
    torch.set_num_threads(args.threads)
    load = os.getloadavg()
    print(
        f"# {args.task}, batch {args.batch_size}, {args.warmup} untimed + {args.batches} timed "
        f"batches x {args.repeats} "
        f"interleaved runs per path (median), {args.threads} thread(s), {os.cpu_count()} CPUs; "
        f"new path: {new or 'config as shipped'}; "
        f"old path: {'the reference' if old is None else old or 'config as shipped'}; "
        f"load average {load[0]:.1f} / {load[1]:.1f}"
    )
    peaks = {
        dtype: max(matmul_gflops(b, dtype, calls=50, repeats=5) for b in args.peak_batches)
        for dtype in (torch.float32, torch.bfloat16)
    }
    print(
        "# GRU-step matmul, best of batches "
        f"{' / '.join(map(str, args.peak_batches))}: float32 {peaks[torch.float32]:.1f}, "
        f"bfloat16 {peaks[torch.bfloat16]:.1f} GFLOP/s"
    )
    print(
        "| variant | params | train old | train new | x | val old | val new | x "
        "| loss float32 | loss new | rel. diff | GFLOP / train demo | GFLOP/s old | GFLOP/s new "
        "| new dtype | matmul GFLOP/s in it | new / matmul |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for variant in args.variants:
        r = bench_variant(
            args.task,
            variant,
            args.data,
            args.warmup,
            args.batches,
            args.batch_size,
            args.repeats,
            new,
            old,
        )
        diff = abs(r["loss_new"] - r["loss_old"]) / max(abs(r["loss_old"]), 1e-12)
        dtype = r["dtype"]
        rate_old = r["gflop_per_demo"] * r["train_old"]
        rate_new = r["gflop_per_demo"] * r["train_new"]
        print(
            f"| {variant} | {r['params'] / 1e6:.2f} M | {r['train_old']:.1f} | "
            f"{r['train_new']:.1f} | {r['train_new'] / r['train_old']:.2f} | "
            f"{r['val_old']:.1f} | {r['val_new']:.1f} | {r['val_new'] / r['val_old']:.2f} | "
            f"{r['loss_old']:.5f} | {r['loss_new']:.5f} | {diff:.1e} | "
            f"{r['gflop_per_demo']:.3f} | {rate_old:.1f} | {rate_new:.1f} | "
            f"{str(dtype).removeprefix('torch.')} | {peaks[dtype]:.1f} | "
            f"{rate_new / peaks[dtype]:.2f} |",
            flush=True,
        )
    load = os.getloadavg()
    print(f"# load average after: {load[0]:.1f} / {load[1]:.1f}")


if __name__ == "__main__":
    main()
