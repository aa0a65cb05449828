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

import torch

from hdril.control.parallel import execute_many
from hdril.eval.evaluate import EvaluationRequest, project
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
    # the demonstrations as ``hdril evaluate --expert`` executes them; ``project`` only reads,
    # so its ``out`` is never written
    request = EvaluationRequest(args.test, out=args.test.parent / "unused", max_starts=args.limit)
    replay = project(request)
    spec, starts = replay.spec, replay.num_starts
    planner = load_checkpoint(args.planner).eval()
    print(f"executing {starts} demonstrations ...", flush=True)
    executed = execute_many(replay.meta, replay.jobs(), workers=args.workers)
    names = [*spec.primitive_names, "done"]
    sources = ("demonstration", "tracked")
    decisions: collections.Counter[str] = collections.Counter()
    # per source and boundary, what the planner chose
    chosen = {src: collections.defaultdict(collections.Counter) for src in sources}
    for i, result in enumerate(executed):
        s = int(replay.sequence[i])
        order = spec.primitive_sequences[s]
        ends = [spec.observed] + [end for _, _, end in spec.sequence_bounds(s)]
        states = {"demonstration": replay.demos[i][: ends[-1]], "tracked": result.states}
        for position, end in enumerate(ends):
            expected = names[order[position]] if position < len(order) else "done"
            label = f"{position + 1}: {expected}"
            decisions[label] += 1
            for source, trajectory in states.items():
                batch = torch.as_tensor(trajectory[:end], dtype=torch.float32).unsqueeze(0)
                with torch.no_grad():
                    probs = planner.predict_next(batch, end, ran=list(order[:position]))
                chosen[source][label][names[int(probs[0].argmax())]] += 1

    def right(source: str, label: str) -> int:
        return chosen[source][label][label.split(": ", 1)[1]]

    def commonest_wrong(source: str, label: str) -> str | None:
        expected = label.split(": ", 1)[1]
        wrong = [(c, n) for c, n in chosen[source][label].most_common() if c != expected]
        return f"{wrong[0][0]} ({wrong[0][1]})" if wrong else None

    successes = sum(bool(r.success) for r in executed)
    print(f"replayed demonstrations succeeded on {successes} of {starts}")
    print(f"{'boundary (next primitive)':28s} {'demonstration':>14s} {'tracked':>9s}")
    for label, n in decisions.items():
        shares = [100 * right(src, label) / n for src in sources]
        print(f"{label:28s} {shares[0]:13.1f}% {shares[1]:8.1f}%")
    total = sum(decisions.values())
    for src in sources:
        share = 100 * sum(right(src, label) for label in decisions) / total
        print(f"all boundaries, {src}: {share:.1f} %")
    if args.out:
        boundaries = {
            label: {
                "decisions": n,
                **{f"right_{src}": right(src, label) for src in sources},
                **{f"commonest_wrong_{src}": commonest_wrong(src, label) for src in sources},
            }
            for label, n in decisions.items()
        }
        summary = {
            "test": str(args.test),
            "planner": str(args.planner),
            "starts": starts,
            "replay_successes": successes,
            "boundaries": boundaries,
        }
        args.out.write_text(json.dumps(summary, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
