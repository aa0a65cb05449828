"""Registry of tasks by name; a new task is one module plus one line here."""

from __future__ import annotations

import dataclasses
import typing
from typing import Any

from hdril.sim.tasks.base import Success, Task
from hdril.sim.tasks.peg_in_hole import PegInHoleConfig, PegInHoleTask
from hdril.sim.tasks.table_lift import TableLiftConfig, TableLiftTask

TASKS: dict[str, tuple[type[Task], type]] = {
    TableLiftTask.name: (TableLiftTask, TableLiftConfig),
    PegInHoleTask.name: (PegInHoleTask, PegInHoleConfig),
}


def task_class(name: str) -> type[Task]:
    try:
        return TASKS[name][0]
    except KeyError:
        raise ValueError(f"unknown task {name!r}; available: {', '.join(sorted(TASKS))}") from None


def build_config(cls: type, values: dict[str, Any] | None) -> Any:
    """A (possibly nested) config dataclass from plain values, rejecting unknown keys by name."""
    values = dict(values or {})
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(values) - set(fields))
    if unknown:
        raise ValueError(f"unknown {cls.__name__} option(s): {', '.join(unknown)}")
    hints = typing.get_type_hints(cls)
    kwargs = {}
    for key, value in values.items():
        hint = hints[key]
        if dataclasses.is_dataclass(hint) and isinstance(value, dict):
            kwargs[key] = build_config(hint, value)
        elif isinstance(value, list):
            kwargs[key] = tuple(tuple(v) if isinstance(v, list) else v for v in value)
        else:
            kwargs[key] = value
    return cls(**kwargs)


def get_task(name: str, config: dict[str, Any] | None = None) -> Task:
    task_cls = task_class(name)
    return task_cls(build_config(TASKS[name][1], config))


__all__ = ["TASKS", "Success", "Task", "build_config", "get_task", "task_class"]
