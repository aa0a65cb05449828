"""Wide table lift whose primitive order depends on the start: a far-turned table is first
turned in place.

On the wide table lift every episode runs the same six primitives, so the planner's choice is
trivially right and a model of the whole demo never has to decide anything. Here the expert
inserts *turn* after *grasp* whenever the start heading exceeds ``turn_above``: holding both
handles, it turns the table about its own centre to heading 0 before *move* drags it to the
canonical spot. The demos then come in two lengths (70 and 82 ticks), every later primitive
starts at a tick that depends on the start, and whoever predicts the episode must decide, from
the state, whether the turn comes — a step in the heading that no linear map of the first
state draws.

Everything else (wide starts, the platform's pose in the state, pushes during *lift*) is the
wide table lift's. A start is kept only if both arms reach both handles over the whole turn,
and the turning table stays clear of the platform.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from hdril.sim.primitives import CarryObject, EpisodeContext, Pose2, Primitive
from hdril.sim.scene import BimanualScene
from hdril.sim.tasks.base import HOLD, GripperAction, redraw_until
from hdril.sim.tasks.table_lift import TableLiftTask
from hdril.sim.tasks.table_lift_wide import TableLiftWideConfig, TableLiftWideTask

# headings checked along a turn (reach and platform clearance), ends included
TURN_CHECKS = 7


@dataclass(frozen=True)
class TableLiftTurnConfig(TableLiftWideConfig):
    """The wide table lift's config and the heading past which the expert turns first."""

    turn_above: float = math.radians(20.0)

    def __post_init__(self) -> None:
        super().__post_init__()
        if not 0.0 <= self.turn_above <= math.pi:
            raise ValueError(f"turn_above must be in [0, pi] radians, got {self.turn_above}")


class TableLiftTurnTask(TableLiftWideTask):
    name: ClassVar[str] = "table_lift_turn"
    primitive_names: ClassVar[tuple[str, ...]] = (
        "grasp",
        "turn",
        "move",
        "lift",
        "extend",
        "place",
        "retract",
    )
    primitive_ticks: ClassVar[tuple[int, ...]] = (10, 12, 12, 12, 12, 12, 12)
    primitive_phases: ClassVar[tuple[int, ...]] = (0,) * 7
    primitive_sequences: ClassVar[tuple[tuple[str, ...], ...]] = (
        ("grasp", "move", "lift", "extend", "place", "retract"),
        ("grasp", "turn", "move", "lift", "extend", "place", "retract"),
    )
    gripper_schedule: ClassVar[tuple[tuple[GripperAction, GripperAction], ...]] = (
        TableLiftTask.gripper_schedule[0],
        (HOLD, HOLD),
        *TableLiftTask.gripper_schedule[1:],
    )

    config: TableLiftTurnConfig

    def turns(self, yaw: float) -> bool:
        """Whether the expert turns a table that starts at heading ``yaw``."""
        return abs(yaw) > self.config.turn_above

    def sequence_for(self, parameters: np.ndarray) -> int:
        return 1 if self.turns(float(parameters[2])) else 0

    def sample_parameters(self, rng: np.random.Generator) -> np.ndarray:
        cfg = self.config
        sample_wide = super().sample_parameters

        def admissible(parameters: np.ndarray) -> bool:
            dx, dy, yaw = (float(v) for v in parameters[:3])
            if not self.turns(yaw):
                return True  # the wide table lift's rules already hold
            for heading in np.linspace(yaw, 0.0, TURN_CHECKS):
                turned = parameters.copy()
                turned[2] = heading
                if not (self.reachable(dx, dy, float(heading)) and self.clear_of_platform(turned)):
                    return False
            return True

        return redraw_until(
            lambda: sample_wide(rng),
            admissible,
            failure=f"whose turn to heading 0 stays within reach {cfg.reach} m and clear of the "
            "platform",
        )

    def primitives(self, scene: BimanualScene, parameters: np.ndarray) -> list[Primitive]:
        chain = super().primitives(scene, parameters)
        if not self.sequence_for(parameters):
            return chain
        carried_z = self.config.table.rest_height + self.config.move_clearance

        def in_place(ctx: EpisodeContext, start: Pose2) -> Pose2:
            return Pose2(np.array([*start.position[:2], carried_z]), 0.0)

        ticks = self.primitive_ticks[self.primitive_names.index("turn")]
        turn = CarryObject("turn", ticks, self.table, in_place)
        return [chain[0], turn, *chain[1:]]
