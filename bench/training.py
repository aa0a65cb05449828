"""Training throughput of each dynamics-model variant at the paper's sizes, on this CPU.

For each variant config (``conf/<task>/<variant>.yaml``, Table 1 sizes unless overridden) it runs
Lightning ``fit`` for a few batches, ``--repeats`` times, and reports the median training
throughput (demos/s; a demo is one sequence, or one set of per-primitive windows for Multi), the
median free-running validation throughput, and the estimated epoch and total time for
``--demos`` demos (90/10 train/validation split, ``--epochs`` epochs).

    .venv/bin/python bench/training.py --data /tmp/m/train.h5 --repeats 3 --batches 4

It needs a dataset file; make one with ``hdril generate --task table_lift --split train ...``.
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path
from typing import Any

import lightning as L
import torch
import yaml

from hdril.data.datamodule import DemoDataModule
from hdril.models.base import DynamicsModel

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
)


class _Timer(L.Callback):
    """Wall time of the training batches after the first (which pays for warm-up)."""

    def __init__(self) -> None:
        self.start: float | None = None
        self.end: float | None = None
        self.batches = 0

    def on_train_batch_start(self, trainer: L.Trainer, *args: Any) -> None:
        if trainer.fit_loop.epoch_loop.batch_idx == 1:
            self.start = time.perf_counter()

    def on_train_batch_end(self, trainer: L.Trainer, *args: Any) -> None:
        if self.start is not None:
            self.batches += 1
            self.end = time.perf_counter()


def _model_class(path: str) -> type[DynamicsModel]:
    module, name = path.rsplit(".", 1)
    return getattr(__import__(module, fromlist=[name]), name)


def bench_variant(
    task: str, variant: str, data: Path, batches: int, batch_size: int, repeats: int
) -> dict[str, float]:
    config = yaml.safe_load((ROOT / "conf" / task / f"{variant}.yaml").read_text())
    cls = _model_class(config["model"]["class_path"])
    init = dict(config["model"].get("init_args", {}))
    windows = config["data"].get("windows", "demo")
    dm = DemoDataModule(data, windows=windows, batch_size=batch_size, val_fraction=0.1)
    train_rates, val_rates = [], []
    for repeat in range(repeats):
        L.seed_everything(repeat, verbose=False)
        model = cls(data=dm.spec_dict, **init)
        timer = _Timer()
        trainer = L.Trainer(
            max_epochs=1,
            limit_train_batches=batches + 1,
            limit_val_batches=0,
            logger=False,
            enable_checkpointing=False,
            enable_progress_bar=False,
            enable_model_summary=False,
            gradient_clip_val=config.get("trainer", {}).get("gradient_clip_val"),
            callbacks=[timer],
        )
        trainer.fit(model, datamodule=dm)
        assert timer.start is not None and timer.end is not None
        train_rates.append(timer.batches * batch_size / (timer.end - timer.start))
        states = next(iter(dm.train_dataloader()))["states"]
        model.eval()
        with torch.no_grad():
            model.rollout(states[:, : dm.spec.observed])  # warm-up
            t0 = time.perf_counter()
            model.rollout(states[:, : dm.spec.observed])
            val_rates.append(states.shape[0] / (time.perf_counter() - t0))
    params = sum(p.numel() for p in model.parameters())
    return {
        "params": float(params),
        "train_seq_s": statistics.median(train_rates),
        "val_seq_s": statistics.median(val_rates),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--data", type=Path, required=True, help="a training dataset file")
    parser.add_argument("--task", default="table_lift")
    parser.add_argument("--variants", nargs="*", default=list(VARIANTS))
    parser.add_argument("--batches", type=int, default=4, help="timed batches per run")
    parser.add_argument("--batch-size", type=int, default=32)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--threads", type=int, default=1, help="torch intra-op threads")
    parser.add_argument("--demos", type=int, default=2500, help="dataset size to extrapolate to")
    parser.add_argument("--epochs", type=int, default=200, help="epochs to extrapolate to")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    n_val = round(0.1 * args.demos)
    n_train = args.demos - n_val
    print(
        f"# {args.task}, batch {args.batch_size}, {args.batches} timed batches x {args.repeats} "
        f"runs (median), {args.threads} thread(s); estimate for {args.demos} demos "
        f"({n_train} train / {n_val} val), {args.epochs} epochs"
    )
    header = "| variant | params | train demos/s | val demos/s | epoch (s) | total (h) |"
    print(header)
    print("|---|---|---|---|---|---|")
    for variant in args.variants:
        r = bench_variant(
            args.task, variant, args.data, args.batches, args.batch_size, args.repeats
        )
        epoch = n_train / r["train_seq_s"] + n_val / r["val_seq_s"]
        print(
            f"| {variant} | {r['params'] / 1e6:.2f} M | {r['train_seq_s']:.1f} | "
            f"{r['val_seq_s']:.1f} | {epoch:.0f} | {epoch * args.epochs / 3600:.1f} |",
            flush=True,
        )


if __name__ == "__main__":
    main()
