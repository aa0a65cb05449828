"""Closed-loop execution speed: rollouts/s with 1 and 2 workers, and the time for N starts.

Each rollout executes one demo's own recorded state trajectory through ``hdril.control`` (IK
tracking, gripper schedule, physics, task success check), exactly as a model's prediction would
be executed; the dataset's demos are cycled when ``--starts`` exceeds their number. The timed
span includes starting the worker processes. Prints a Markdown table of medians over
``--repeats`` runs, the success rate, and the command.

    .venv/bin/python bench/rollouts.py --dataset data/table_lift/test.h5 --starts 127 --repeats 3
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time

from hdril.control import Tracking, execute_many
from hdril.data.reader import DemoDataset


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dataset", required=True, help="dataset file whose demos are executed")
    parser.add_argument("--starts", type=int, default=127, help="rollouts per run (paper: 127)")
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--no-compensation", action="store_true", help="track targets as given")
    args = parser.parse_args(argv)

    dataset = DemoDataset(args.dataset)
    arrays = dataset.load(("states", "primitive", "parameters"))
    if len(arrays) == 0:
        parser.error(f"{args.dataset} holds no demos")
    jobs = [
        (k, arrays.parameters[k % len(arrays)], arrays.states[k % len(arrays)],
         arrays.primitive[k % len(arrays)])
        for k in range(args.starts)
    ]  # fmt: skip
    tracking = Tracking(compensate=not args.no_compensation)
    rows = []
    for workers in args.workers:
        seconds, successes = [], 0
        for _ in range(args.repeats):
            start = time.perf_counter()
            results = execute_many(dataset.meta, jobs, workers=workers, tracking=tracking)
            seconds.append(time.perf_counter() - start)
            successes = sum(r.success for r in results)
        median = statistics.median(seconds)
        rows.append((workers, len(jobs) / median, median, seconds, successes))

    print(f"task {dataset.meta.task}, {len(jobs)} starts from {len(arrays)} demos, "
          f"compensation {'off' if args.no_compensation else 'on'}")  # fmt: skip
    print()
    print(f"| workers | rollouts/s | {len(jobs)} starts (s) | runs (s) | success |")
    print("|---|---|---|---|---|")
    for workers, rate, median, seconds, successes in rows:
        runs = ", ".join(f"{s:.1f}" for s in seconds)
        print(f"| {workers} | {rate:.2f} | {median:.1f} | {runs} | {successes}/{len(jobs)} |")
    print()
    print("command: .venv/bin/python bench/rollouts.py " + " ".join(argv or sys.argv[1:]))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
