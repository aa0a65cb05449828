"""Which part of a prediction an open-loop failure comes from: the evaluation's projected
trajectories executed again with one part swapped for the demonstration's.

    python docs/results/ablate.py TEST_H5 EVAL_DIR SPLIT_PRIMITIVE [--workers N] [--out JSON]

EVAL_DIR is a finished ``hdril evaluate`` directory (its ``projections.npz`` and rollouts);
TEST_H5 the test file it was evaluated on. Each start's projection is executed open loop, along
the primitives the evaluation executed, as it is and then with:

- the demonstration's gripper orientations (the predicted positions kept);
- the demonstration's gripper positions (the predicted orientations kept);
- the demonstration up to SPLIT_PRIMITIVE, the prediction from it on;
- the prediction up to SPLIT_PRIMITIVE, the demonstration from it on;
- the prediction with every gripper position moved by a seeded normal draw of 1e-6 m
  (``perturbed``): how many outcomes a micrometre turns.

``--variants`` runs only some of these (by the names printed).

Only the grippers' poses are executed (``hdril.control``), so these swaps cover everything the
simulator is given. The demonstration is swapped in tick by tick, so on a start whose executed
order differs from its demonstration's (a planner's wrong choice) the swaps mix primitives.
Prints the successes of each and the commonest failure reasons.

"As it is" is not the evaluation's own execution bit for bit: ``projections.npz`` stores the
trajectories in float32 (the evaluation executed float64), a change of about 1e-8 m, and the
task's contacts are sensitive enough that it changes some starts' outcomes. How many agree with
the recorded ones is printed: it measures that sensitivity.
"""

from __future__ import annotations

import argparse
import collections
import json
import re
import sys
from pathlib import Path

import numpy as np

from hdril.control.parallel import execute_many
from hdril.data.reader import DemoDataset
from hdril.data.spec import DataSpec
from hdril.eval.results import load_projections


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("test", type=Path)
    parser.add_argument("eval_dir", type=Path)
    parser.add_argument("split", help="the primitive at which the prefix swaps end")
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--limit", type=int, help="only the first LIMIT starts (a quick check)")
    parser.add_argument("--out", type=Path, help="also write the counts here as JSON")
    parser.add_argument("--variants", nargs="+", help="only these (default: all)")
    args = parser.parse_args(argv)
    dataset = DemoDataset(args.test)
    meta, arrays = dataset.meta, dataset.load()
    spec = DataSpec.from_meta(meta)
    p = load_projections(args.eval_dir / "projections.npz")
    record = json.loads((args.eval_dir / "evaluation.json").read_text())
    if args.split not in spec.primitive_names:
        print(f"no primitive {args.split!r}; the task has {list(spec.primitive_names)}")
        return 2
    row_of = {int(i): k for k, i in enumerate(arrays.index)}
    rows = [row_of[int(i)] for i in p.index][: args.limit]
    parameters = arrays.parameters[rows]
    names = list(spec.feature_names)
    position = [names.index(f"{g}.{c}") for g in spec.gripper_entities for c in "xyz"]
    orientation = [names.index(f"{g}.q{c}") for g in spec.gripper_entities for c in "xyzw"]
    split = spec.primitive_names.index(args.split)

    def variant(i: int, how: str) -> tuple[np.ndarray, np.ndarray]:
        ran = p.primitive[i] >= 0
        predicted, demo = p.mean[i][ran].astype(np.float64), p.demo[i][ran].astype(np.float64)
        primitive = p.primitive[i][ran]
        out = predicted.copy()
        first = int(np.argmax(primitive == split)) if (primitive == split).any() else len(out)
        if how == "demo orientations":
            out[:, orientation] = demo[:, orientation]
        elif how == "demo positions":
            out[:, position] = demo[:, position]
        elif how == f"demo before {args.split}":
            out[:first] = demo[:first]
        elif how == f"demo from {args.split}":
            out[first:] = demo[first:]
        elif how == "perturbed":
            rng = np.random.default_rng(int(p.index[i]))  # seeded per start: reproducible
            out[:, position] += rng.normal(0.0, 1e-6, (len(out), len(position)))
        return out, primitive

    hows = ["as predicted", "demo orientations", "demo positions",
            f"demo before {args.split}", f"demo from {args.split}", "perturbed"]  # fmt: skip
    if args.variants:
        unknown = sorted(set(args.variants) - set(hows))
        if unknown:
            print(f"unknown variants {unknown}; choose from {hows}")
            return 2
        hows = [h for h in hows if h in args.variants or h == "as predicted"]
    recorded = [bool(r["success"]) for r in record["rollouts"]][: len(rows)]
    counts: dict[str, dict[str, object]] = {}
    as_predicted: list[bool] = []
    for how in hows:
        jobs = [(int(p.index[i]), parameters[i], *variant(i, how)) for i in range(len(rows))]
        outcomes = execute_many(meta, jobs, workers=args.workers)
        won = [bool(o.success) for o in outcomes]
        reasons = collections.Counter(re.sub(r"-?\d+\.\d+", "#", o.reason) for o in outcomes)
        counts[how] = {
            "successes": sum(won),
            "starts": len(won),
            "reasons": dict(reasons.most_common(3)),
        }
        if how == "as predicted":
            counts[how]["same_as_recorded"] = sum(a == b for a, b in zip(won, recorded))
            as_predicted = won
        if how == "perturbed":
            counts[how]["same_as_predicted"] = sum(a == b for a, b in zip(won, as_predicted))
        print(f"{how}: {sum(won)} / {len(won)}  {dict(reasons.most_common(3))}", flush=True)
    same = counts["as predicted"]["same_as_recorded"]
    print(f"recorded open loop: {sum(recorded)} / {len(recorded)}; as predicted here, the same "
          f"outcome on {same} of {len(recorded)} starts")  # fmt: skip
    if args.out:
        summary = {"eval_dir": args.eval_dir.name, "split": args.split, "counts": counts}
        args.out.write_text(json.dumps(summary, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
