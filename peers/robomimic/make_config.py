"""Write a robomimic BC-RNN config for one run, from ``bc_rnn.json`` beside this script.

Why a generator rather than the JSON alone: robomimic 0.3 resolves a relative
``train.output_dir`` against its own package folder (inside the virtual env), and asks on stdin
before replacing an experiment folder that exists, so every run needs an absolute, fresh output
folder written into its config. Short check runs also need the epoch and step counts changed.

Standard library only: it runs in either virtual env.

    python peers/robomimic/make_config.py --out cfg.json --output-dir runs/robomimic \\
        [--dataset export.hdf5] [--epochs 2] [--steps 5] [--valid-steps 2] [--batch-size 8]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

BASE = Path(__file__).with_name("bc_rnn.json")


def make_config(
    output_dir: Path,
    *,
    dataset: Path | None = None,
    name: str | None = None,
    epochs: int | None = None,
    steps: int | None = None,
    valid_steps: int | None = None,
    batch_size: int | None = None,
    cuda: bool | None = None,
) -> dict[str, Any]:
    """The base config with the run's own settings; ``None`` keeps the base value."""
    config: dict[str, Any] = json.loads(BASE.read_text())
    experiment, train = config["experiment"], config["train"]
    train["output_dir"] = str(output_dir.expanduser().resolve())
    if dataset is not None:
        train["data"] = str(dataset.expanduser().resolve())
    if name is not None:
        experiment["name"] = name
    if epochs is not None:
        train["num_epochs"] = epochs
    if steps is not None:
        experiment["epoch_every_n_steps"] = steps
    if valid_steps is not None:
        experiment["validation_epoch_every_n_steps"] = valid_steps
    if batch_size is not None:
        train["batch_size"] = batch_size
    if cuda is not None:
        train["cuda"] = cuda
    return config


def main(argv: list[str] | None = None) -> Path:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n", 1)[0])
    parser.add_argument("--out", type=Path, required=True, help="config file to write")
    parser.add_argument(
        "--output-dir", type=Path, required=True, help="robomimic's train.output_dir"
    )
    parser.add_argument("--dataset", type=Path, help="robomimic export (else pass --dataset)")
    parser.add_argument("--name", help="experiment name (a folder under --output-dir)")
    parser.add_argument("--epochs", type=int, help="train.num_epochs")
    parser.add_argument("--steps", type=int, help="gradient steps per training epoch")
    parser.add_argument("--valid-steps", type=int, help="batches per validation epoch")
    parser.add_argument("--batch-size", type=int, help="train.batch_size")
    parser.add_argument("--cpu", action="store_true", help="train on the CPU even with a GPU")
    args = parser.parse_args(argv)
    config = make_config(
        args.output_dir,
        dataset=args.dataset,
        name=args.name,
        epochs=args.epochs,
        steps=args.steps,
        valid_steps=args.valid_steps,
        batch_size=args.batch_size,
        cuda=False if args.cpu else None,
    )
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(config, indent=4) + "\n")
    return args.out


if __name__ == "__main__":
    main()
