"""Sweep throughput: trials/hour of a small space with 1 and 2 workers on this machine.

Each configuration runs a fresh study of the same small space (ResInt Multi on table lift, a
reduced Table 1 range, short trials) to ``--trials`` trials through ``run_sweep``, the code
``hdril sweep`` runs, and reports wall-clock trials/hour, including the workers' start-up. The
sampler is Optuna's random sampler seeded per trial number, so trial *n* has the same
hyperparameters in every configuration; the pruner is off, so every trial runs its full length.

    .venv/bin/python bench/sweep.py --data data/table_lift/train.h5 --trials 6

Configurations: 1 worker x 1 thread, 1 worker x 2 threads, 2 workers x 1 thread (the default
``hdril sweep --workers 2`` on 2 cores). Results go to stdout as a Markdown table.
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

import optuna
import yaml

from hdril.sweep.storage import open_storage
from hdril.sweep.workers import SweepRequest, available_cores, run_sweep

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = ((1, 1), (1, 2), (2, 1))  # (workers, threads per worker)


def small_space(data: Path, demos: int, epochs: int, batches: int) -> dict[str, Any]:
    return {
        "description": "bench: a small space of ResInt Multi, short trials",
        "base": str(ROOT / "conf/table_lift/resint_multi.yaml"),
        "metric": "val/err_cm/all",
        "sampler": {"name": "random", "seed": 0},
        "pruner": {"name": "nop"},
        "trial_args": {
            "data.train_path": str(data),
            "data.max_demos": demos,
            "data.batch_size": 16,
            "trainer.max_epochs": epochs,
            "trainer.limit_train_batches": batches,
            "trainer.limit_val_batches": 1,
            "trainer.num_sanity_val_steps": 0,
            "checkpoint.save_top_k": 0,
            "checkpoint.save_last": False,
        },
        "params": {
            "model.init_args.encoder_lr": {"type": "float", "low": 1e-5, "high": 2e-4, "log": True},
            "model.init_args.decoder_lr": {"type": "float", "low": 1e-5, "high": 2e-4, "log": True},
            "model.init_args.hidden_size": {"type": "int", "low": 100, "high": 256},
            "model.init_args.encoder_fc_layers": {"type": "int", "low": 3, "high": 6},
            "model.init_args.decoder_fc_layers": {"type": "int", "low": 3, "high": 6},
            "model.init_args.gat_layers": {"type": "categorical", "choices": [1, 2]},
        },
    }


def run_once(space: Path, workdir: Path, trials: int, workers: int, threads: int) -> dict:
    name = f"bench-w{workers}-t{threads}"
    storage = str(workdir / f"{name}.db")
    request = SweepRequest(
        str(space), trials=trials, workers=workers, storage=storage, study=name,
        run_root=str(workdir / "runs"), threads=threads,
    )  # fmt: skip
    cpu0 = os.times()
    start = time.perf_counter()
    run_sweep(request)
    wall = time.perf_counter() - start
    cpu1 = os.times()
    study = optuna.load_study(study_name=name, storage=open_storage(storage, heartbeat=False))
    done = [t for t in study.trials if t.datetime_complete and t.datetime_start]
    durations = [(t.datetime_complete - t.datetime_start).total_seconds() for t in done]
    # From the first trial's start to the last one's end: without the workers' start-up.
    span = max(t.datetime_complete for t in done) - min(t.datetime_start for t in done)
    cpu = (cpu1.children_user + cpu1.children_system + cpu1.user + cpu1.system) - (
        cpu0.children_user + cpu0.children_system + cpu0.user + cpu0.system
    )
    return {
        "wall": wall,
        "per_hour": trials / wall * 3600,
        "span_per_hour": len(done) / span.total_seconds() * 3600,
        "trial_s": statistics.median(durations),
        "cpu_s": cpu,
        "load": os.getloadavg()[0],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=ROOT / "data/table_lift/train.h5")
    parser.add_argument("--trials", type=int, default=6)
    parser.add_argument("--demos", type=int, default=64, help="data.max_demos per trial")
    parser.add_argument("--epochs", type=int, default=2)
    parser.add_argument("--batches", type=int, default=4, help="training batches per epoch")
    parser.add_argument("--repeats", type=int, default=1)
    args = parser.parse_args()
    if not args.data.is_file():
        parser.error(f"{args.data}: no dataset; make one with hdril generate (see README)")
    os.environ.setdefault("WANDB_MODE", "disabled")
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    with tempfile.TemporaryDirectory(prefix="hdril-bench-sweep-") as tmp:
        workdir = Path(tmp)
        space = workdir / "space.yaml"
        space.write_text(
            yaml.safe_dump(small_space(args.data, args.demos, args.epochs, args.batches))
        )
        results: dict[tuple[int, int], list[dict]] = {c: [] for c in CONFIGS}
        print("run | workers x threads | trials/hour (wall) | trials/hour (trials only) | load")
        for repeat in range(args.repeats):
            shift = repeat % len(CONFIGS)  # rotate the order: load drifts on a shared machine
            for workers, threads in CONFIGS[shift:] + CONFIGS[:shift]:
                sub = workdir / f"r{repeat}"
                sub.mkdir(exist_ok=True)
                r = run_once(space, sub, args.trials, workers, threads)
                results[(workers, threads)].append(r)
                print(
                    f"{repeat} | {workers} x {threads} | {r['per_hour']:.0f} | "
                    f"{r['span_per_hour']:.0f} | {r['load']:.1f}",
                    flush=True,
                )
    print(
        f"\n{args.trials} trials per run, {args.demos} demos, {args.epochs} epochs x "
        f"{args.batches} batches, {available_cores()} cores\n"
    )
    print("| workers x threads | trials/hour (median) | runs | median trial (s) | CPU s | load |")
    print("|---|---|---|---|---|---|")
    for (workers, threads), runs in results.items():
        rate = statistics.median(r["per_hour"] for r in runs)
        shown = ", ".join(f"{r['per_hour']:.0f}" for r in runs)
        trial = statistics.median(r["trial_s"] for r in runs)
        cpu = statistics.median(r["cpu_s"] for r in runs)
        load = max(r["load"] for r in runs)
        print(
            f"| {workers} x {threads} | {rate:.0f} | {shown} | {trial:.1f} | {cpu:.0f} | "
            f"{load:.1f} |"
        )


if __name__ == "__main__":
    main()
