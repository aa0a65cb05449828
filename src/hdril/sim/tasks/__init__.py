"""Registry of tasks by name; a new task is one module plus one line here."""

from __future__ import annotations

from typing import Any

from hdril.sim.config import build_config
from hdril.sim.scene import RigConfig
from hdril.sim.tasks.base import Success, Task
from hdril.sim.tasks.peg_in_hole import PegInHoleConfig, PegInHoleTask
from hdril.sim.tasks.peg_in_hole_wide import PegInHoleWideConfig, PegInHoleWideTask
from hdril.sim.tasks.table_lift import TableLiftConfig, TableLiftTask
from hdril.sim.tasks.table_lift_turn import TableLiftTurnConfig, TableLiftTurnTask
from hdril.sim.tasks.table_lift_wide import TableLiftWideConfig, TableLiftWideTask

TASKS: dict[str, tuple[type[Task], type]] = {
    TableLiftTask.name: (TableLiftTask, TableLiftConfig),
    PegInHoleTask.name: (PegInHoleTask, PegInHoleConfig),
    TableLiftWideTask.name: (TableLiftWideTask, TableLiftWideConfig),
    PegInHoleWideTask.name: (PegInHoleWideTask, PegInHoleWideConfig),
    TableLiftTurnTask.name: (TableLiftTurnTask, TableLiftTurnConfig),
}


def task_class(name: str) -> type[Task]:
    try:
        return TASKS[name][0]
    except KeyError:
        raise ValueError(f"unknown task {name!r}; available: {', '.join(sorted(TASKS))}") from None


def get_task(name: str, config: dict[str, Any] | None = None, rig: RigConfig | None = None) -> Task:
    """Task ``name`` with ``config`` over its defaults, for a scene built with ``rig`` (default:
    the task's own rig)."""
    task_cls = task_class(name)
    return task_cls(build_config(TASKS[name][1], config), rig)


__all__ = ["TASKS", "Success", "Task", "build_config", "get_task", "task_class"]
