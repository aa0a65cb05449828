"""Closed-loop execution of predicted trajectories in the simulator (torch-free).

Learned models predict states elsewhere; this package executes their gripper poses in PyBullet
with inverse kinematics, opens and closes the grippers by the task's declared schedule, and
judges the outcome with the task's own success test. ``TrajectoryExecutor`` is one simulator
with a stepwise API for re-planning; ``execute_many`` runs many rollouts in worker processes;
``TargetJitter`` moves the commanded positions by a seeded micrometre, for repeated executions.
"""

from hdril.control.executor import (
    RolloutResult,
    TrajectoryExecutor,
    check_parameters,
    check_targets,
)
from hdril.control.jitter import DEFAULT_JITTER_M, TargetJitter, execution_jitter
from hdril.control.parallel import ExecutorSpec, Job, execute_many
from hdril.control.tracking import Tracking

__all__ = [
    "DEFAULT_JITTER_M",
    "ExecutorSpec",
    "Job",
    "RolloutResult",
    "TargetJitter",
    "Tracking",
    "TrajectoryExecutor",
    "check_parameters",
    "check_targets",
    "execute_many",
    "execution_jitter",
]
