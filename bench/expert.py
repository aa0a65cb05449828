"""The scripted expert on many starts: success undisturbed and under pushes, and time per tick.

A task variant is only a benchmark if its expert succeeds (the upper bound every model is
measured against) and generating it costs about what the faithful task costs. For each task
named, the same start indices are run in one process: once undisturbed, once with the push that
``hdril evaluate --pushes SEED`` would draw for that start (tasks with a push rule only). The
expert re-plans each primitive from the scene, so under pushes this is the reactive bound.
Times are medians over ``--repeats`` passes of the undisturbed runs; the ratio to the first
task is taken within each pass, so machine noise cancels.

    .venv/bin/python bench/expert.py --tasks table_lift table_lift_wide --starts 300
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections import Counter

from hdril.eval.results import success_cell
from hdril.eval.stats import Rate
from hdril.sim.episode import DemoGenerator
from hdril.sim.pushes import push_rng
from hdril.sim.tasks import task_class


def reason_kind(reason: str) -> str:
    """The failure reason without its numbers ("leg 2 off the platform at (...)" -> "leg off")."""
    words = [w for w in reason.split() if not any(c.isdigit() for c in w)]
    return " ".join(words[:4])


def run(task: str, starts: int, seed: int, push_seed: int) -> dict:
    generator = DemoGenerator(task)
    try:
        plain: list[bool] = []
        reasons: Counter[str] = Counter()
        orders: Counter[int] = Counter()
        ticks = 0
        started = time.perf_counter()
        for index in range(starts):
            episode = generator.run(seed, "test", index, 0)
            ticks += episode.states.shape[0]  # the order's own length: tasks differ in it
            orders[episode.sequence] += 1
            plain.append(episode.success)
            if not episode.success:
                reasons[reason_kind(episode.reason)] += 1
        seconds = time.perf_counter() - started
        pushed: list[bool] = []
        if generator.task.push_rule is not None:
            for index in range(starts):
                push = generator.task.draw_push(push_rng(push_seed, index))
                pushed.append(generator.run(seed, "test", index, 0, push=push).success)
        return {
            "orders": orders,
            "plain": Rate(sum(plain), starts),
            "pushed": Rate(sum(pushed), starts) if pushed else None,
            "reasons": reasons,
            "ms_per_tick": 1000.0 * seconds / ticks,
        }
    finally:
        generator.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tasks", nargs="+", default=["table_lift", "table_lift_wide"])
    parser.add_argument("--starts", type=int, default=300)
    parser.add_argument("--seed", type=int, default=1, help="root seed of the starts")
    parser.add_argument("--pushes", type=int, default=0, help="push seed")
    parser.add_argument("--repeats", type=int, default=1, help="passes timed (success: pass 1)")
    args = parser.parse_args()
    results = {task: [] for task in args.tasks}
    for _ in range(args.repeats):
        for task in args.tasks:
            results[task].append(run(task, args.starts, args.seed, args.pushes))
    first = args.tasks[0]
    print(
        f"starts {args.starts} (test split, root seed {args.seed}); push seed {args.pushes}; "
        f"{args.repeats} pass(es)\n"
    )
    print("| task | expert success | under pushes | ms per tick (median) | ÷ first task |")
    print("|---|---|---|---|---|")
    for task in args.tasks:
        runs = results[task]
        ratios = [r["ms_per_tick"] / f["ms_per_tick"] for r, f in zip(runs, results[first])]
        print(
            f"| {task} | {success_cell(runs[0]['plain'])} | {success_cell(runs[0]['pushed'])} | "
            f"{statistics.median(r['ms_per_tick'] for r in runs):.2f} | "
            f"{statistics.median(ratios):.2f} |"
        )
    print()
    for task in args.tasks:
        reasons = ", ".join(f"{k}: {v}" for k, v in results[task][0]["reasons"].most_common())
        print(f"- {task} failures: {reasons or 'none'}")
        orders = results[task][0]["orders"]
        if len(orders) > 1:
            names = task_class(task).order_names()
            counts = ", ".join(f"{names[s]}: {n}" for s, n in sorted(orders.items()))
            print(f"- {task} orders: {counts}")


if __name__ == "__main__":
    main()
