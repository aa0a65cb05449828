"""How accurate must a predicted trajectory be? Task success of perturbed expert trajectories.

Each rollout executes one demo's recorded gripper trajectory through ``hdril.control`` (as
``bench/rollouts.py`` does) after adding an error of a chosen size to each gripper's positions,
the kind of error a learned model makes: an offset of ``d`` cm in a random horizontal direction,
drawn per demo and per gripper (so the two hands also end up at the wrong distance from each
other), growing linearly from zero over the first primitive and constant afterwards. ``d = 0`` is
the expert upper bound. The offsets come from ``numpy.random.default_rng(seed + demo index)``, so
every size uses the same directions. Prints a Markdown table of success against ``d``.

    .venv/bin/python bench/tolerance.py --dataset data/table_lift/test.h5 --offsets 0 0.5 1 2 3 4
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

from hdril.control import execute_many
from hdril.data.reader import DemoDataset
from hdril.data.spec import DataSpec
from hdril.eval.stats import wilson_interval


def perturbed(
    states: np.ndarray,
    primitives: np.ndarray,
    offset_cm: float,
    position_columns: list[int],
    rng: np.random.Generator,
) -> np.ndarray:
    """``states`` (T, F) with each gripper's positions shifted as described in the module doc.

    ``position_columns``: x, y, z of every gripper in turn (``DataSpec.position_indices``).
    """
    out = states.copy()
    first_end = int(np.argmax(primitives != primitives[0])) or len(primitives)
    ramp = np.minimum(1.0, np.arange(1, len(states) + 1) / first_end)[:, None]
    for xyz in np.reshape(position_columns, (-1, 3)):
        angle = rng.uniform(0.0, 2.0 * np.pi)
        shift = offset_cm / 100.0 * np.array([np.cos(angle), np.sin(angle), 0.0])
        out[:, xyz] += ramp * shift
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dataset", required=True, help="dataset file whose demos are executed")
    parser.add_argument("--offsets", type=float, nargs="+", default=[0.0, 1.0, 2.0, 3.0])
    parser.add_argument("--starts", type=int, default=None, help="first N demos (default: all)")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)

    dataset = DemoDataset(args.dataset)
    arrays = dataset.load(("states", "primitive", "parameters"))
    count = len(arrays) if args.starts is None else min(args.starts, len(arrays))
    if count == 0:
        parser.error(f"{args.dataset} holds no demos")
    columns = DataSpec.from_meta(dataset.meta).position_indices()
    rows = []
    for offset in args.offsets:
        jobs = []
        for k in range(count):
            rng = np.random.default_rng(args.seed + k)
            targets = perturbed(arrays.states[k], arrays.primitive[k], offset, columns, rng)
            jobs.append((k, arrays.parameters[k], targets, arrays.primitive[k]))
        start = time.perf_counter()
        results = execute_many(dataset.meta, jobs, workers=args.workers)
        seconds = time.perf_counter() - start
        ok = sum(r.success for r in results)
        low, high = wilson_interval(ok, count)
        rows.append((offset, ok, low, high, seconds))
        print(f"offset {offset:g} cm: {ok}/{count} in {seconds:.0f} s", file=sys.stderr)

    print(f"task {dataset.meta.task}, {count} demos, per-gripper horizontal offsets")
    print()
    print("| offset (cm) | success | 95 % interval |")
    print("|---|---|---|")
    for offset, ok, low, high, _ in rows:
        print(f"| {offset:g} | {100 * ok / count:.0f} % ({ok}/{count}) | "
              f"[{100 * low:.0f}, {100 * high:.0f}] |")  # fmt: skip
    print()
    print("command: .venv/bin/python bench/tolerance.py " + " ".join(argv or sys.argv[1:]))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
