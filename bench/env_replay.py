"""The scripted expert through the gymnasium environment: same outcomes as generation?

For each of ``--starts`` fresh starts (attempt 0 of validation-split indices 0..,
failures included), the expert runs once as generation runs it (``DemoGenerator.run``) and
once more as its recorded commands stepped through ``BimanualEnv`` from the same start.
Prints both success rates, how many starts agree, how many replays are bit-identical, and the
time per tick of each path.

    .venv/bin/python bench/env_replay.py --task table_lift --starts 150
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from hdril.envs import BimanualEnv, actions_from_demo
from hdril.sim.episode import DemoGenerator


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="table_lift", choices=("table_lift", "peg_in_hole"))
    parser.add_argument("--starts", type=int, default=150)
    parser.add_argument("--seed", type=int, default=2026, help="root seed of the starts")
    args = parser.parse_args()

    generator = DemoGenerator(args.task)
    env = BimanualEnv(args.task)
    generated = replayed = agree = identical = 0
    generation_s = env_s = 0.0
    ticks = env.num_ticks
    for index in range(args.starts):
        start = time.perf_counter()
        episode = generator.run(args.seed, "val", index, 0)
        generation_s += time.perf_counter() - start
        start = time.perf_counter()
        env.reset(options={"parameters": episode.parameters})
        states = []
        for action in actions_from_demo(episode.ik_targets, episode.gripper_closed):
            observation, _, _, _, info = env.step(action)
            states.append(observation["state"])
        env_s += time.perf_counter() - start
        generated += episode.success
        replayed += info["is_success"]
        agree += episode.success == info["is_success"]
        identical += np.array_equal(np.asarray(states), episode.states)
    n = args.starts
    print(f"| {args.task}: {n} starts (root seed {args.seed}) | value |")
    print("|---|---|")
    print(f"| expert success, generation | {generated}/{n} ({100 * generated / n:.1f} %) |")
    print(
        f"| expert success, replayed through `step` | {replayed}/{n} ({100 * replayed / n:.1f} %) |"
    )
    print(f"| starts with the same outcome | {agree}/{n} |")
    print(f"| replays bit-identical to the generated states | {identical}/{n} |")
    generation_ms = 1e3 * generation_s / (n * ticks)
    env_ms = 1e3 * env_s / (n * ticks)
    print(f"| ms per tick, generation (expert + IK + physics) | {generation_ms:.2f} |")
    print(f"| ms per tick, `env.step` (IK + physics + observation + check) | {env_ms:.2f} |")
    env.close()
    generator.close()


if __name__ == "__main__":
    main()
