"""Whether the planner chooses right on the states the tracking controller reaches.

    python docs/results/planner_states.py TEST_H5 PLANNER_CKPT [--workers N] [--limit N]
        [--out JSON]

The planner is trained on the demonstrations' states. Re-planned, it reads the states the
tracking controller reached while following a model's prediction, and those differ from the
demonstrations' in two ways: the model's prediction error, and the tracker's own lag and
contacts. This script removes the first: it executes each held-out start's own demonstration
through the tracking controller (the "expert (replayed)" row of the evaluations) and asks the
planner, at every boundary of the start's true order, what comes next, given

- the demonstration's states up to the boundary (what it was trained on), and
- the states the tracker reached following that demonstration, up to the same tick,

the primitives run so far being the true ones in both. Prints the share of right choices per
boundary, and writes them (with the commonest wrong choice) to ``--out``.
"""

from __future__ import annotations

import argparse
import collections
import json
import sys
from pathlib import Path

import numpy as np
import torch

from hdril.control.parallel import execute_many
from hdril.data.reader import DemoDataset
from hdril.data.spec import DataSpec
from hdril.models.loading import load_checkpoint


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("test", type=Path)
    parser.add_argument("planner", type=Path)
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--limit", type=int, help="only the first LIMIT starts (a quick check)")
    parser.add_argument("--out", type=Path, help="also write the counts here as JSON")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    dataset = DemoDataset(args.test)
    meta = dataset.meta
    arrays = dataset.load(("states", "parameters", "sequence"))
    spec = DataSpec.from_meta(meta)
    planner = load_checkpoint(args.planner).eval()
    starts = len(arrays.states) if args.limit is None else min(args.limit, len(arrays.states))
    jobs = []
    for i in range(starts):
        s = int(arrays.sequence[i])
        ticks = spec.sequence_ticks(s)
        primitive = spec.tick_primitives(s)[:ticks]
        jobs.append(
            (i, arrays.parameters[i], arrays.states[i][:ticks].astype(np.float64), primitive)
        )
    print(f"executing {starts} demonstrations ...", flush=True)
    executed = execute_many(meta, jobs, workers=args.workers)
    names = [*spec.primitive_names, "done"]
    right: dict[str, collections.Counter[str]] = {
        source: collections.Counter() for source in ("demonstration", "tracked")
    }
    wrong: dict[str, collections.Counter[tuple[str, str]]] = {
        source: collections.Counter() for source in right
    }
    boundaries: collections.Counter[str] = collections.Counter()
    successes = 0
    for i, result in enumerate(executed):
        successes += bool(result.success)
        s = int(arrays.sequence[i])
        order = spec.primitive_sequences[s]
        ends = [spec.observed] + [end for _, _, end in spec.sequence_bounds(s)]
        states = {
            "demonstration": arrays.states[i][: ends[-1]],
            "tracked": result.states[: ends[-1]],
        }
        for position, end in enumerate(ends):
            expected = names[order[position]] if position < len(order) else "done"
            ran = list(order[:position])
            label = f"{position + 1}: {expected}"
            boundaries[label] += 1
            for source, trajectory in states.items():
                batch = torch.as_tensor(np.asarray(trajectory), dtype=torch.float32).unsqueeze(0)
                with torch.no_grad():
                    choice = names[int(planner.predict_next(batch, end, ran=ran)[0].argmax())]
                if choice == expected:
                    right[source][label] += 1
                else:
                    wrong[source][(label, choice)] += 1
    print(f"replayed demonstrations succeeded on {successes} of {starts}")
    print(f"{'boundary (next primitive)':28s} {'demonstration':>14s} {'tracked':>9s}")
    for label in boundaries:
        shares = [right[src][label] / boundaries[label] for src in right]
        print(f"{label:28s} {100 * shares[0]:13.1f}% {100 * shares[1]:8.1f}%")
    total = sum(boundaries.values())
    for source in right:
        print(f"all boundaries, {source}: {100 * sum(right[source].values()) / total:.1f} %")
    if args.out:
        summary = {
            "test": str(args.test),
            "planner": str(args.planner),
            "starts": starts,
            "replay_successes": successes,
            "boundaries": {
                label: {
                    "decisions": boundaries[label],
                    **{f"right_{src}": right[src][label] for src in right},
                    **{
                        f"commonest_wrong_{src}": next(
                            (
                                f"{c} ({n})"
                                for (lb, c), n in wrong[src].most_common()
                                if lb == label
                            ),
                            None,
                        )
                        for src in right
                    },
                }
                for label in boundaries
            },
        }
        args.out.write_text(json.dumps(summary, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
