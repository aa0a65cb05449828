"""Table lift with wide starts, the goal in the state and pushes: a variant meant to tell models
apart.

In the paper-faithful task the start varies by a small translation and +-8 degrees of heading,
so the handle positions are nearly linear in the start, and after *move* every primitive is the
same for all episodes. A ridge regression from the first state then predicts the whole demo
about as well as any model. Here:

- the heading spans +-60 degrees (the handle offset turns with the sine and cosine of the
  heading) over the paper's translation region, but only where both arms reach both handles (a
  start out of reach is redrawn from the same generator, so the distribution stays seeded);
- the platform's pose (position and heading) is drawn per episode and recorded in the state as
  the entity ``platform``: *extend* and *place* depend on the episode too, and a policy that reads
  the platform's pose again after a disturbance can still succeed.

The primitive sequence is the faithful task's, so every model and the planner apply unchanged.

Measured (docs/results/table_lift_wide.md): undisturbed, ridge regression still succeeds on
126/127 starts, because the state records the heading as a quaternion and a handle's offset is
linear in its (qz, qw) to within about a centimetre over +-60 degrees. The pushes
(``push_rule``) are what open-loop predictions cannot survive.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from hdril.sim.geometry import rotate, yaw_of, yaw_quaternion
from hdril.sim.primitives import (
    EpisodeContext,
    Pose2,
    Primitive,
)
from hdril.sim.pushes import PushRule
from hdril.sim.scene import BimanualScene, RigConfig
from hdril.sim.tasks.base import check_config, redraw_until
from hdril.sim.tasks.table_lift import TableLiftConfig, TableLiftTask


@dataclass(frozen=True)
class TableLiftWideConfig(TableLiftConfig):
    """The faithful task's config with a wide heading, a drawn platform pose and a reach limit."""

    # the start region sits 5 cm further from the platform than the faithful one, so that a table
    # turned by 60 degrees does not stand on the platform
    start_dx: tuple[float, float] = (-0.15, 0.05)
    start_yaw: tuple[float, float] = (-math.radians(60.0), math.radians(60.0))
    platform_dx: tuple[float, float] = (-0.04, 0.04)
    platform_dy: tuple[float, float] = (-0.10, 0.10)
    platform_yaw: tuple[float, float] = (-math.radians(20.0), math.radians(20.0))
    # (nearest, farthest) horizontal distance from an arm's base to its handle: nearer, the arm
    # folds onto its own base; farther, it loses the handle
    reach: tuple[float, float] = (0.30, 0.76)
    # a start whose table legs come within this of the platform's footprint is redrawn
    platform_clearance: float = 0.03
    # approach and retreat heights over the handles: at wide headings the fingers pass over the
    # table top on their way to a far handle
    pregrasp_height: float = 0.12
    retract_rise: float = 0.12

    def __post_init__(self) -> None:
        super().__post_init__()
        check_config(
            self,
            ranges=("platform_dx", "platform_dy", "platform_yaw", "reach"),
            non_negative=("platform_clearance",),
        )
        if self.reach[0] < 0:
            raise ValueError(f"reach must be non-negative, got {self.reach}")


class TableLiftWideTask(TableLiftTask):
    name: ClassVar[str] = "table_lift_wide"
    config_family: ClassVar[str | None] = "table_lift"
    object_names: ClassVar[tuple[str, ...]] = ("table", "platform")
    parameter_names: ClassVar[tuple[str, ...]] = (
        *TableLiftTask.parameter_names,
        "platform_dx",
        "platform_dy",
        "platform_yaw",
    )

    # far, turned handles: with the default 20 IK iterations per tick an arm can stall behind its
    # target while carrying (measured: 90 of 100 expert demos succeed; 40 iterations: 100 of 100)
    default_rig: ClassVar[dict[str, Any]] = {"ik_iterations": 40}
    # The platform slides 4-7 cm away from the robot side and turns up to 10 degrees while the
    # table is being lifted (legs clear of its top by then), after the model saw it and before
    # *extend*, the first primitive that goes to it.
    push_rule: ClassVar[PushRule | None] = PushRule(
        "platform",
        ("lift",),
        distance=(0.04, 0.07),
        direction=(-math.pi / 2, math.pi / 2),
        turn=(-math.radians(10.0), math.radians(10.0)),
    )

    config: TableLiftWideConfig

    def object_bodies(self) -> tuple[int, ...]:
        return (self.table, self.platform)

    # -- start -----------------------------------------------------------------------------
    def handle_positions(self, dx: float, dy: float, yaw: float) -> np.ndarray:
        """(2, 2) floor positions of the (right, left) handles of the start (dx, dy, yaw)."""
        cfg = self.config
        centre = np.array([cfg.canonical_xy[0] + dx, cfg.canonical_xy[1] + dy, 0.0])
        turn = yaw_quaternion(yaw)
        handles = [centre + rotate(turn, np.asarray(h)) for h in cfg.table.handle_offsets]
        return np.stack([h[:2] for h in handles])

    def reachable(self, dx: float, dy: float, yaw: float, rig: RigConfig | None = None) -> bool:
        """Each handle of this start within ``reach`` of its arm's base (right arm at -y)."""
        rig = rig or self.rig_config
        bases = np.array([[rig.arm_x, -rig.arm_y], [rig.arm_x, rig.arm_y]])
        distances = np.linalg.norm(self.handle_positions(dx, dy, yaw) - bases, axis=1)
        nearest, farthest = self.config.reach
        return bool(np.all((distances >= nearest) & (distances <= farthest)))

    def clear_of_platform(self, parameters: np.ndarray) -> bool:
        """No table leg of this start stands on or near the platform drawn with it.

        At wide headings a leg can land inside the platform's footprint; such a start would
        begin with the two bodies interpenetrating. The table top and handles ride above the
        platform's top, so only the legs count.
        """
        cfg = self.config
        dx, dy, yaw = parameters[:3]
        centre = np.array([cfg.canonical_xy[0] + dx, cfg.canonical_xy[1] + dy, 0.0])
        turn = yaw_quaternion(float(yaw))
        platform_centre, platform_yaw = self.platform_pose(parameters)
        into_platform = yaw_quaternion(-platform_yaw)
        margin = cfg.platform_clearance + max(cfg.table.leg_half[:2])
        hx, hy, _ = cfg.platform.half_extents
        for foot in cfg.table.leg_foot_offsets:
            world = centre + rotate(turn, np.asarray(foot))
            local = rotate(into_platform, world - np.array([*platform_centre, 0.0]))
            if abs(local[0]) < hx + margin and abs(local[1]) < hy + margin:
                return False
        return True

    def sample_parameters(self, rng: np.random.Generator) -> np.ndarray:
        cfg = self.config
        sample_start = super().sample_parameters

        def draw() -> np.ndarray:
            start = sample_start(rng)
            platform = [
                rng.uniform(*cfg.platform_dx),
                rng.uniform(*cfg.platform_dy),
                rng.uniform(*cfg.platform_yaw),
            ]
            return np.concatenate([start, platform])

        return redraw_until(
            draw,
            lambda p: self.reachable(*p[:3]) and self.clear_of_platform(p),
            failure=f"within reach {cfg.reach} m and clear of the platform (start region "
            f"{cfg.start_dx} x {cfg.start_dy} x {cfg.start_yaw})",
        )

    def platform_pose(self, parameters: np.ndarray) -> tuple[np.ndarray, float]:
        """Centre (x, y) and heading of the platform drawn by ``parameters``."""
        cfg = self.config
        dx, dy, yaw = parameters[7:10]
        centre = np.array([cfg.platform.center_xy[0] + dx, cfg.platform.center_xy[1] + dy])
        return centre, float(yaw)

    def setup(self, scene: BimanualScene, parameters: np.ndarray) -> None:
        super().setup(scene, parameters)
        centre, yaw = self.platform_pose(parameters)
        position = np.array([*centre, self.config.platform.half_extents[2]])
        scene.place_body(self.platform, position, yaw_quaternion(yaw))

    # -- expert ----------------------------------------------------------------------------
    def primitives(self, scene: BimanualScene, parameters: np.ndarray) -> list[Primitive]:
        cfg = self.config
        place = np.array([*parameters[5:7], 0.0])

        def onto_platform(ctx: EpisodeContext, start: Pose2) -> Pose2:
            # the platform as it stands now, so that the expert follows a push
            position, orientation = ctx.scene.body_pose(self.platform)
            yaw = yaw_of(orientation)
            over = position[:2] + rotate(yaw_quaternion(yaw), place)[:2]
            return Pose2(np.array([*over, self.lifted_z]), yaw)

        return self.expert_chain(
            parameters,
            onto_platform,
            pregrasp_height=cfg.pregrasp_height,
            retract_rise=cfg.retract_rise,
        )
