"""Re-train a single model from a recipe, tracing its latent (``hdril.eval.latent_trace``).

    python docs/results/latent_trace.py TRAIN.h5 TEST.h5 CKPT --steps 400 [--every 25]
        [--set OPTION=VALUE ...] [--scale PARAMETER=FACTOR ...] [--no-sample] [--seed 0]
        [--out TRACE.json]

The model is a fresh one of ``CKPT``'s class and hyperparameters (``--set`` changes one, its
value read as YAML); ``--scale`` multiplies a parameter (``model.named_parameters()`` name)
after initialisation; ``--no-sample`` trains on the latent's mean. Prints one line per probe
(on the test demos) and writes the records with the arguments to ``--out``.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path
from typing import Any

import torch
import yaml

from hdril.errors import HdrilError
from hdril.eval.latent_trace import load_demos, model_from_recipe, trace_training


def pairs(items: list[str], flag: str, convert: Any) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise SystemExit(f"{flag} {item!r}: expected NAME=VALUE")
        try:
            out[key] = convert(value)
        except (ValueError, yaml.YAMLError):
            raise SystemExit(f"{flag} {item!r}: {value!r} is not a valid value") from None
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("train", type=Path)
    parser.add_argument("test", type=Path)
    parser.add_argument("checkpoint", type=Path)
    parser.add_argument("--steps", type=int, required=True)
    parser.add_argument("--every", type=int, default=25)
    parser.add_argument("--batch-size", type=int, default=16)
    parser.add_argument("--clip", type=float, default=1.0, help="gradient norm clip (0: none)")
    parser.add_argument("--set", action="append", default=[], metavar="OPTION=VALUE")
    parser.add_argument("--scale", action="append", default=[], metavar="PARAMETER=FACTOR")
    parser.add_argument("--no-sample", action="store_true")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path)
    args = parser.parse_args()
    overrides = pairs(args.set, "--set", yaml.safe_load)
    scales = pairs(args.scale, "--scale", float)
    torch.set_num_threads(1)
    try:
        model = model_from_recipe(args.checkpoint, overrides, scales, args.seed)
        train, _ = load_demos(args.train)
        test, test_primitive = load_demos(args.test)
        start = time.perf_counter()
        records = trace_training(
            model,
            train,
            test,
            args.steps,
            every=args.every,
            batch_size=args.batch_size,
            sample=not args.no_sample,
            clip=args.clip or None,
            seed=args.seed,
            probe_primitive=test_primitive,
        )
    except HdrilError as exc:
        raise SystemExit(f"error: {exc}") from None
    for r in records:
        loss = "" if math.isnan(r["loss"]) else f"{r['loss']:.3f}"
        per_primitive = "".join(
            f"{k.removeprefix('err_cm/')} {v:.2f}  "
            for k, v in r.items()
            if k.startswith("err_cm/")
        )
        print(
            f"step {r['step']:5d}  loss {loss:>7}  err {r['err_cm']:.2f} cm  {per_primitive}"
            f"between-start sd {r['between_sd']:.4f}  std {r['std']:.3f}  snr {r['snr']:.3f}  "
            f"|mean| {r['mean_norm']:.1f}"
        )
    if args.out:
        record = {
            "train": str(args.train),
            "test": str(args.test),
            "checkpoint": str(args.checkpoint),
            "steps": args.steps,
            "every": args.every,
            "batch_size": args.batch_size,
            "clip": args.clip,
            "set": overrides,
            "scale": scales,
            "sample": not args.no_sample,
            "seed": args.seed,
            "seconds": time.perf_counter() - start,
            "records": records,
        }
        args.out.write_text(json.dumps(record, indent=1) + "\n")


if __name__ == "__main__":
    main()
