"""Demonstration-generation speed: demos/s with 1 and 2 workers, and the bare-physics floor.

Bare physics = each demo's own physics alone: the joint targets and grasps it commanded,
replayed through the same number of ``stepSimulation`` calls, with no IK, no recording, no
primitives and no file I/O (world rebuilding is not counted; generation pays for it).
Prints a Markdown table of medians over
``--repeats`` runs; ratios are taken within the same repeat so machine noise cancels.

    .venv/bin/python bench/generation.py --task table_lift --demos 100 --repeats 3
"""

from __future__ import annotations

import argparse
import resource
import statistics
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hdril.data.generate import GenerateRequest, GeneratorSpec, generate
from hdril.sim.episode import DemoGenerator, Episode
from hdril.sim.robot import PandaArm
from hdril.sim.seeding import demo_rng


class CommandLog:
    """Records the joint targets each arm is sent, so the same episode can be re-stepped."""

    def __init__(self, generator: DemoGenerator) -> None:
        self.targets: list[list[np.ndarray]] = [[], []]
        for arm, panda in enumerate(generator.scene.arms):
            self._wrap(panda, arm)

    def _wrap(self, panda: PandaArm, arm: int) -> None:
        original = panda.command_joints

        def logged(targets: np.ndarray) -> None:
            self.targets[arm].append(np.array(targets))
            original(targets)

        panda.command_joints = logged  # type: ignore[method-assign]


def episode_and_commands(generator: DemoGenerator, seed: int, index: int):
    """Run one demo in-process (no file), returning it, its wall time and its joint targets."""
    scene = generator.scene
    original_rebuild = scene.rebuild
    log: list[CommandLog] = []

    def rebuild() -> None:
        original_rebuild()
        log.append(CommandLog(generator))

    scene.rebuild = rebuild  # type: ignore[method-assign]
    start = time.perf_counter()
    try:
        episode = generator.run(seed, "train", index, 0)
    finally:
        scene.rebuild = original_rebuild  # type: ignore[method-assign]
    seconds = time.perf_counter() - start
    targets = np.stack([np.stack(t) for t in log[-1].targets], axis=1)  # (T, 2, 7)
    if targets.shape[0] != episode.states.shape[0]:
        raise RuntimeError(f"logged {len(targets)} joint targets for {len(episode.states)} ticks")
    return episode, seconds, targets


def bare_physics_seconds(
    generator: DemoGenerator, episode: Episode, targets: np.ndarray, seed: int, index: int
) -> tuple[float, bool]:
    """The same episode's physics alone: its joint targets and grasps replayed, no IK, no
    recording, no primitives, no file; only the stepping (and the motor calls) is timed."""
    scene, task = generator.scene, generator.task
    scene.rebuild()
    task.build(scene)
    task.setup(scene, task.sample_parameters(demo_rng(seed, "train", index, 0)))
    bodies = task.object_bodies()
    start = time.perf_counter()
    for tick in range(targets.shape[0]):
        for arm, panda in enumerate(scene.arms):
            closed = bool(episode.gripper_closed[tick, arm])
            panda.command_joints(targets[tick, arm])
            panda.command_fingers(closed=closed)
            if not closed:
                scene.release(arm)
        scene.step()
        for arm in (0, 1):
            if episode.gripper_closed[tick, arm]:
                for body in bodies:  # the one its fingers touch (the recording has no body ids)
                    if scene.try_attach(arm, body):
                        break
    seconds = time.perf_counter() - start
    # Is it really the same episode? Every object's final position must match the recording.
    final = episode.states[-1].reshape(-1, 7)[2:, :3]
    positions = np.stack([scene.body_pose(body)[0] for body in bodies])
    return seconds, bool(np.array_equal(positions, final))


def _cpu_seconds() -> float:
    """CPU time of this process and its finished children (the worker processes)."""
    me, children = (
        resource.getrusage(resource.RUSAGE_SELF),
        resource.getrusage(resource.RUSAGE_CHILDREN),
    )
    return me.ru_utime + me.ru_stime + children.ru_utime + children.ru_stime


def _steal_jiffies() -> tuple[int, int]:
    """(stolen, total) CPU jiffies of the machine so far; (0, 0) where /proc/stat is missing.

    On a virtual machine the hypervisor may run other guests on our cores: that time is
    'steal', and it is why two workers can fall well short of twice one worker's rate here.
    """
    try:
        fields = Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:]
    except OSError:
        return 0, 0
    values = [int(v) for v in fields]
    return (values[7] if len(values) > 7 else 0), sum(values[:8])


@dataclass
class EndToEnd:
    seconds: float
    cpu_seconds: float
    steal_share: float
    attempts: int


def end_to_end(task: str, demos: int, workers: int, seed: int) -> EndToEnd:
    with tempfile.TemporaryDirectory() as tmp:
        request = GenerateRequest(
            GeneratorSpec(task), "train", demos, Path(tmp) / "bench.h5", seed, workers
        )
        steal0, total0 = _steal_jiffies()
        cpu0, start = _cpu_seconds(), time.perf_counter()
        result = generate(request)
        seconds, cpu = time.perf_counter() - start, _cpu_seconds() - cpu0
        steal1, total1 = _steal_jiffies()
        share = (steal1 - steal0) / (total1 - total0) if total1 > total0 else float("nan")
        return EndToEnd(seconds, cpu, share, result.attempts)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="table_lift")
    parser.add_argument("--demos", type=int, default=100)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--target", type=int, default=2500, help="demos to project a time for")
    args = parser.parse_args()

    generator = DemoGenerator(args.task)
    rows: dict[str, list[float]] = {}
    for repeat in range(args.repeats):
        seed = 1000 + repeat
        total = bare = 0.0
        same = 0
        for index in range(args.demos):
            episode, seconds, targets = episode_and_commands(generator, seed, index)
            total += seconds
            bare_seconds, identical = bare_physics_seconds(generator, episode, targets, seed, index)
            bare += bare_seconds
            same += identical
        rows.setdefault("bare replay ended where the demo did (share of demos)", []).append(
            same / args.demos
        )
        rows.setdefault("bare physics s/demo", []).append(bare / args.demos)
        rows.setdefault("in-process generation s/demo", []).append(total / args.demos)
        rows.setdefault("generation / bare physics", []).append(total / bare)
        for workers in args.workers:
            run = end_to_end(args.task, args.demos, workers, seed)
            label = f"`hdril generate` {workers} worker(s)"
            rows.setdefault(f"{label}: demos/s", []).append(args.demos / run.seconds)
            rows.setdefault(f"{label}: min for {args.target} demos", []).append(
                args.target * run.seconds / args.demos / 60
            )
            rows.setdefault(f"{label}: CPU s/demo (all processes)", []).append(
                run.cpu_seconds / args.demos
            )
            rows.setdefault(f"{label}: share of machine time stolen by the host", []).append(
                run.steal_share
            )
            rows.setdefault(f"expert success, {workers} worker(s)", []).append(
                args.demos / run.attempts
            )
    generator.close()
    print(f"task {args.task}, {args.demos} demos x {args.repeats} repeats")
    print()
    print("| measure | median | all runs |")
    print("|---|---|---|")
    for name, values in rows.items():
        runs = ", ".join(f"{v:.3f}" for v in values)
        print(f"| {name} | {statistics.median(values):.3f} | {runs} |")
    print()
    print(f"numpy {np.__version__}")


if __name__ == "__main__":
    main()
