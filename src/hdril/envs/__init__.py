"""Gymnasium environments of hdril's tasks, registered when this package is imported.

    import gymnasium
    import hdril.envs  # noqa: F401  (registers hdril/TableLift-v0 and hdril/PegInHole-v0)

    env = gymnasium.make("hdril/TableLift-v0")

``gymnasium.make("hdril.envs:hdril/TableLift-v0")`` works without the import. The package needs
neither torch nor Lightning: only the simulator and gymnasium.
"""

from __future__ import annotations

import gymnasium

from hdril.envs.bimanual import (
    ACTION_SIZE,
    BimanualEnv,
    action_names,
    action_space,
    actions_from_demo,
    joint_names,
    make_action,
)
from hdril.sim.tasks import task_class

ENV_IDS = {
    "table_lift": "hdril/TableLift-v0",
    "peg_in_hole": "hdril/PegInHole-v0",
    "table_lift_wide": "hdril/TableLiftWide-v0",
    "peg_in_hole_wide": "hdril/PegInHoleWide-v0",
    "table_lift_turn": "hdril/TableLiftTurn-v0",
}


def env_id(task: str) -> str:
    """The gymnasium id of a task's environment."""
    try:
        return ENV_IDS[task]
    except KeyError:
        raise ValueError(f"no environment for task {task!r}; one of {sorted(ENV_IDS)}") from None


for _task, _id in ENV_IDS.items():
    if _id not in gymnasium.registry:
        gymnasium.register(
            id=_id,
            entry_point="hdril.envs.bimanual:BimanualEnv",
            kwargs={"task": _task},
            max_episode_steps=task_class(_task).num_ticks(),
        )

__all__ = [
    "ACTION_SIZE",
    "ENV_IDS",
    "BimanualEnv",
    "action_names",
    "action_space",
    "actions_from_demo",
    "env_id",
    "joint_names",
    "make_action",
]
