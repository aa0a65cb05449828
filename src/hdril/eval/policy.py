"""Evaluating an outside policy (one that acts on observations) on a test file's starts.

hdril's own models predict trajectories, which ``hdril evaluate`` scores twice: the prediction
against the demonstration, and its execution in the simulator. A policy trained elsewhere
(robomimic, LeRobot, ...) predicts nothing ahead; it acts tick by tick in the gymnasium
environment. Its closed-loop success is judged exactly as the models' (same environment, same
starts, same check), and its "errors" are those of the trajectory it *executed* against the
demonstration, per primitive or phase, over the same ticks as the models' (after the observed
first state). The record says so (``errors_of``), so no table mistakes one for the other.

Torch-free: it runs in a peer framework's own virtual environment, where only that framework's
torch is installed, and writes an evaluation directory the dashboard reads like any other.
"""

from __future__ import annotations

import datetime as dt
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from hdril.data.reader import DemoDataset
from hdril.data.spec import DataSpec
from hdril.envs.bimanual import BimanualEnv
from hdril.errors import HdrilError
from hdril.eval import results
from hdril.eval.hands import METRES_TO_CM, grouped_table, hand_error_table
from hdril.eval.stats import Rate

OBSERVED_TICKS = 1  # the models' default DataSpec.observed: errors start after it
EXECUTED = "executed trajectory (closed loop)"


class Policy(Protocol):
    """What is evaluated: reset at every start, then one action per observation."""

    def reset(self) -> None: ...

    def act(self, observation: dict[str, np.ndarray]) -> np.ndarray: ...


@dataclass
class PolicyRollout:
    index: int
    success: bool
    reason: str
    states: np.ndarray  # (T, F) achieved, recorded like the dataset's states
    frames: list[np.ndarray] | None = None


def run_policy(
    env: BimanualEnv,
    policy: Policy,
    parameters: np.ndarray,
    index: int,
    *,
    render: bool = False,
) -> PolicyRollout:
    """One episode from a stored start, to the demonstrations' length; the outcome at the end."""
    observation, _ = env.reset(options={"parameters": parameters})
    policy.reset()
    states, frames = [], []
    box = env.action_space
    info: dict[str, Any] = {"is_success": False, "reason": "no step taken"}
    for _ in range(env.num_ticks):
        action = np.asarray(policy.act(observation), dtype=np.float64)
        # a policy's output beyond the action box is held at its edge, as a robot's limits would
        observation, _, terminated, truncated, info = env.step(np.clip(action, box.low, box.high))
        states.append(observation["state"])
        if render:
            frames.append(env.render())
        if terminated or truncated:
            break
    return PolicyRollout(
        index, bool(info["is_success"]), str(info["reason"]), np.asarray(states), frames or None
    )


def error_table(
    executed: np.ndarray,
    demos: np.ndarray,
    groups: np.ndarray,
    names: list[str],
    position_indices: list[int],
) -> dict[str, Any]:
    """Per-group mean ± s.d. (cm) of the Euclidean distance of both grippers' positions
    together (the models' ``tick_error_cm``), over the ticks after the observed."""
    k = OBSERVED_TICKS
    diff = executed[:, k:, position_indices] - demos[:, k:, position_indices]
    errors = np.sqrt(np.square(diff).sum(axis=-1)) * METRES_TO_CM
    return grouped_table(errors, groups[:, k:], names)


def evaluate_policy(
    make_policy: Callable[[], Policy],
    test_path: Path,
    out: Path,
    *,
    variant: str,
    label: str,
    checkpoint: Path | None = None,
    command: str = "",
    limit: int | None = None,
    gifs: int = 0,
    extra: dict[str, Any] | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> dict[str, Any]:
    """Run ``make_policy()`` from every start of ``test_path`` and write an evaluation dir.

    ``extra`` goes into the record as it is (e.g. the policy's training budget).
    """
    if out.exists() and any(out.iterdir()):
        raise HdrilError(f"{out} exists and is not empty; choose another --out")
    started = time.perf_counter()
    dataset = DemoDataset(test_path)
    meta = dataset.meta
    arrays = dataset.load()
    n = len(arrays) if limit is None else min(limit, len(arrays))
    if n == 0:
        raise HdrilError(f"{test_path}: holds no demos to evaluate on")
    env = BimanualEnv.from_dataset(test_path, render_mode="rgb_array" if gifs else None)
    policy = make_policy()
    rollouts: list[PolicyRollout] = []
    try:
        for k in range(n):
            rollouts.append(
                run_policy(env, policy, arrays.parameters[k], int(arrays.index[k]), render=k < gifs)
            )
            if progress is not None:
                progress(k + 1, n)
    finally:
        env.close()
    features = list(meta.feature_names)
    spec = DataSpec.from_meta(meta)
    positions = spec.position_indices()
    executed = np.stack([_padded(r.states, meta.num_ticks) for r in rollouts])
    demos = arrays.states[:n]
    by_primitive = error_table(
        executed, demos, arrays.primitive[:n], list(meta.primitive_names), positions
    )
    by_phase = error_table(executed, demos, arrays.phase[:n], list(meta.phase_names), positions)
    multi_phase = len(meta.phase_names) > 1
    group_by = "phase" if multi_phase else "primitive"
    errors = {"group_by": group_by} | (by_phase if multi_phase else by_primitive)
    groups = (arrays.phase if multi_phase else arrays.primitive)[:n]
    between_hands = hand_error_table(spec, executed, demos, groups, group_by)
    record = {
        "schema": results.SCHEMA,
        "task": meta.task,
        "label": label,
        "variant": variant,
        "uses_planner": False,
        "checkpoint": None if checkpoint is None else str(checkpoint),
        "planner_checkpoint": None,
        "train_run": None,
        "planner_run": None,
        "test_path": str(test_path),
        "num_starts": n,
        "samples": 1,
        "seed": 0,
        "errors": errors,
        "errors_by_primitive": by_primitive,
        "errors_between_hands": between_hands,
        "errors_of": EXECUTED,
        "success": {
            "open_loop": Rate(sum(r.success for r in rollouts), n).to_dict(),
            "replanned": None,
        },
        "closed_loop_policy": True,
        "planner_accuracy": None,
        "planner_confusion": None,
        "baseline_fit": None,
        "rollouts": [
            {
                "index": r.index,
                "success": r.success,
                "reason": r.reason,
                "replanned_success": None,
                "replanned_reason": None,
                "gif": results.gif_name(r.index) if r.frames else None,
            }
            for r in rollouts
        ],
        "command": command,
        "versions": results.package_versions(),
        "created": dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds"),
        "wall_s": round(time.perf_counter() - started, 2),
        **(extra or {}),
    }
    projections = results.Projections(
        index=arrays.index[:n],
        demo=demos,
        mean=executed,
        std=np.zeros_like(executed),
        primitive=arrays.primitive[:n],
        true_primitive=arrays.primitive[:n],
        feature_names=tuple(features),
        primitive_names=tuple(meta.primitive_names),
    )
    gif_frames = {r.index: r.frames for r in rollouts if r.frames}
    results.write_evaluation(out, record, projections, gif_frames)
    return record


def _padded(states: np.ndarray, ticks: int) -> np.ndarray:
    """An episode that ended early (terminate_on_success) holds its last state to the end."""
    if len(states) >= ticks:
        return states[:ticks]
    return np.concatenate([states, np.repeat(states[-1:], ticks - len(states), axis=0)])
