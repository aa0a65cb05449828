"""Config dataclasses from plain values (YAML, JSON, CLI), with unknown keys named."""

from __future__ import annotations

import dataclasses
import typing
from typing import Any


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
