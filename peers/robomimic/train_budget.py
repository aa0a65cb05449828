"""Train a robomimic policy with robomimic's own ``train.py`` for a wall-clock budget.

robomimic counts epochs, not seconds; an equal-budget comparison needs seconds. This runs
``python -m robomimic.scripts.train`` in the robomimic venv with one torch thread, stops it when
the budget is spent (robomimic has saved its best-validation checkpoint by then), and writes
``training.json`` beside the run: the budget, the wall time, the epochs and optimiser steps
completed, the checkpoint chosen (lowest validation loss, else the last saved) and the command.

Standard library only (it starts robomimic, it does not import it).

    python peers/robomimic/train_budget.py --dataset export.hdf5 --output-dir runs/robomimic \\
        --name bc_rnn_seed0 --budget-s 1800 [--seed 0]
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shlex
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from make_config import make_config

ROOT = Path(__file__).resolve().parents[2]
PEER_PYTHON = ROOT / ".venv-robomimic" / "bin" / "python"
BEST = re.compile(r"model_epoch_(\d+)_best_validation_(-?[0-9.e+-]+)\.pth$")
EPOCH = re.compile(r"model_epoch_(\d+)\.pth$")


def choose_checkpoint(models: Path) -> Path | None:
    """The best-validation checkpoint with the lowest loss, else the latest epoch's."""
    best = [(float(m.group(2)), p) for p in models.glob("*.pth") if (m := BEST.search(p.name))]
    if best:
        return min(best)[1]
    saved = [(int(m.group(1)), p) for p in models.glob("*.pth") if (m := EPOCH.search(p.name))]
    return max(saved)[1] if saved else None


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dataset", type=Path, required=True)
    parser.add_argument("--output-dir", type=Path, required=True)
    parser.add_argument("--name", required=True, help="experiment name (a fresh folder)")
    parser.add_argument("--budget-s", type=float, required=True)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--epochs", type=int, default=100000, help="cap, if the budget allows")
    args = parser.parse_args()
    if (args.output_dir / args.name).exists():
        sys.exit(f"{args.output_dir / args.name} exists; robomimic would ask to replace it")
    config = make_config(
        args.output_dir, dataset=args.dataset, name=args.name, epochs=args.epochs, cuda=False
    )
    config["train"]["seed"] = args.seed
    args.output_dir.mkdir(parents=True, exist_ok=True)
    config_path = args.output_dir / f"{args.name}.json"
    config_path.write_text(json.dumps(config, indent=4) + "\n")
    command = [str(PEER_PYTHON), "-m", "robomimic.scripts.train", "--config", str(config_path)]
    env = dict(os.environ, OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
    log_path = args.output_dir / f"{args.name}.log"
    started = time.monotonic()
    with log_path.open("w") as log:
        process = subprocess.Popen(
            command, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, env=env
        )
        try:
            process.wait(timeout=args.budget_s)
            stopped = False
        except subprocess.TimeoutExpired:
            process.terminate()
            process.wait(timeout=60)
            stopped = True
    wall = time.monotonic() - started
    text = log_path.read_text(errors="replace")
    epochs = [int(e) for e in re.findall(r"Train Epoch (\d+)", text)]
    run_dirs = sorted((args.output_dir / args.name).glob("*/models"))
    checkpoint = choose_checkpoint(run_dirs[-1]) if run_dirs else None
    steps_per_epoch = config["experiment"]["epoch_every_n_steps"]
    summary = {
        "framework": "robomimic",
        "algorithm": "BC-RNN",
        "budget_s": args.budget_s,
        "wall_s": round(wall, 1),
        "stopped_by_budget": stopped,
        "epochs_completed": max(epochs, default=0),
        "optimiser_steps": max(epochs, default=0) * steps_per_epoch,
        "batch_size": config["train"]["batch_size"],
        "seed": args.seed,
        "threads": 1,
        "checkpoint": None if checkpoint is None else str(checkpoint),
        "config": str(config_path),
        "log": str(log_path),
        "command": shlex.join([str(PEER_PYTHON.relative_to(ROOT)), *command[1:]]),
    }
    (args.output_dir / f"{args.name}.training.json").write_text(json.dumps(summary, indent=2))
    print(json.dumps(summary, indent=2))
    if "run failed with error" in text:  # robomimic reports its own errors and exits 0
        sys.exit(f"robomimic's training failed; see {log_path}")
    if checkpoint is None:
        sys.exit(f"no checkpoint was saved; see {log_path}")


if __name__ == "__main__":
    main()
