"""Table lift-and-place: both arms grasp a 1 kg table, drag it to a canonical spot, lift it,
carry it forward over a raised platform and set it down there (design §3.1).

Primitive lengths follow the original (grasp 10, then 12 each: 70 ticks). The start region is
the paper's 20 cm x 60 cm, centred on the canonical spot, which the Panda rig reaches.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from hdril.sim.bodies import PlatformGeometry, TableGeometry, create_compound
from hdril.sim.geometry import rotate, tilt_angle, yaw_of, yaw_quaternion
from hdril.sim.primitives import (
    CarryObject,
    EpisodeContext,
    GoalFn,
    GraspPoint,
    Pose2,
    Primitive,
    ReachAndGrasp,
    Retract,
)
from hdril.sim.scene import BimanualScene
from hdril.sim.tasks.base import (
    HOLD,
    OPEN,
    GripperAction,
    Success,
    Task,
    check_config,
    close_at_end,
    release_at_end,
)


@dataclass(frozen=True)
class TableLiftConfig:
    """Scene geometry, start region and expert noise. Lengths in metres, angles in radians."""

    table: TableGeometry = field(default_factory=TableGeometry)
    platform: PlatformGeometry = field(default_factory=PlatformGeometry)
    canonical_xy: tuple[float, float] = (0.40, 0.0)
    start_dx: tuple[float, float] = (-0.10, 0.10)
    start_dy: tuple[float, float] = (-0.30, 0.30)
    start_yaw: tuple[float, float] = (-0.14, 0.14)
    grasp_height_noise: float = 0.004
    place_noise: float = 0.01
    move_clearance: float = 0.01
    lift_height: float = 0.15
    place_gap: float = 0.002
    action_noise: float = 0.001
    release_ticks: int = 3
    # success: every leg foot on the platform top, table upright and at rest
    success_height_tolerance: float = 0.015
    success_max_tilt: float = math.radians(5.0)
    success_max_speed: float = 0.05

    def __post_init__(self) -> None:
        check_config(
            self,
            ranges=("start_dx", "start_dy", "start_yaw"),
            non_negative=("grasp_height_noise", "place_noise", "action_noise", "move_clearance"),
        )
        if self.lift_height <= self.platform.top_height:
            raise ValueError(
                f"lift_height {self.lift_height} must exceed the platform height "
                f"{self.platform.top_height} or the table hits the platform"
            )
        if not 0 <= self.release_ticks < 12:
            raise ValueError(f"release_ticks must be in [0, 12), got {self.release_ticks}")


class TableLiftTask(Task):
    name: ClassVar[str] = "table_lift"
    object_names: ClassVar[tuple[str, ...]] = ("table",)
    primitive_names: ClassVar[tuple[str, ...]] = (
        "grasp",
        "move",
        "lift",
        "extend",
        "place",
        "retract",
    )
    primitive_ticks: ClassVar[tuple[int, ...]] = (10, 12, 12, 12, 12, 12)
    phase_names: ClassVar[tuple[str, ...]] = ("lift_and_place",)
    primitive_phases: ClassVar[tuple[int, ...]] = (0, 0, 0, 0, 0, 0)
    # both arms alike: close on the handles in the grasp's last 2 ticks (ReachAndGrasp's
    # close_ticks), hold while carrying, open in the place's last release_ticks, stay open
    gripper_schedule: ClassVar[tuple[tuple[GripperAction, GripperAction], ...]] = (
        (close_at_end(2), close_at_end(2)),
        (HOLD, HOLD),
        (HOLD, HOLD),
        (HOLD, HOLD),
        (release_at_end("release_ticks"), release_at_end("release_ticks")),
        (OPEN, OPEN),
    )
    parameter_names: ClassVar[tuple[str, ...]] = (
        "start_dx",
        "start_dy",
        "start_yaw",
        "grasp_dz_right",
        "grasp_dz_left",
        "place_dx",
        "place_dy",
    )

    config: TableLiftConfig

    def build(self, scene: BimanualScene) -> None:
        cfg = self.config
        self.platform = cfg.platform.create(scene.client)
        position = (*cfg.canonical_xy, cfg.table.rest_height)
        self.table = create_compound(
            scene.client, cfg.table.boxes(), mass=cfg.table.mass, position=position
        )

    def object_bodies(self) -> tuple[int, ...]:
        return (self.table,)

    def sample_parameters(self, rng: np.random.Generator) -> np.ndarray:
        cfg = self.config
        h, p = cfg.grasp_height_noise, cfg.place_noise
        return np.array(
            [
                rng.uniform(*cfg.start_dx),
                rng.uniform(*cfg.start_dy),
                rng.uniform(*cfg.start_yaw),
                rng.uniform(-h, h),
                rng.uniform(-h, h),
                rng.uniform(-p, p),
                rng.uniform(-p, p),
            ]
        )

    def setup(self, scene: BimanualScene, parameters: np.ndarray) -> None:
        cfg = self.config
        dx, dy, yaw = parameters[:3]
        position = np.array(
            [cfg.canonical_xy[0] + dx, cfg.canonical_xy[1] + dy, cfg.table.rest_height]
        )
        scene.place_body(self.table, position, yaw_quaternion(float(yaw)))

    @property
    def lifted_z(self) -> float:
        """Height of the table's frame while carried."""
        return self.config.table.rest_height + self.config.lift_height

    def primitives(self, scene: BimanualScene, parameters: np.ndarray) -> list[Primitive]:
        cfg = self.config
        place_dx, place_dy = parameters[5:7]
        over = np.array(
            [
                cfg.platform.center_xy[0] + place_dx,
                cfg.platform.center_xy[1] + place_dy,
                self.lifted_z,
            ]
        )

        def forward(ctx: EpisodeContext, start: Pose2) -> Pose2:
            return Pose2(over, start.yaw)

        return self.expert_chain(parameters, forward)

    def expert_chain(
        self,
        parameters: np.ndarray,
        extend_goal: GoalFn,
        *,
        pregrasp_height: float = 0.06,
        retract_rise: float = 0.08,
    ) -> list[Primitive]:
        """grasp, move, lift, extend (to ``extend_goal``), place, retract: the expert's chain."""
        cfg = self.config
        right, left = cfg.table.handle_offsets
        grasp_dz_right, grasp_dz_left = parameters[3:5]
        floor_z = cfg.table.rest_height
        platform_z = cfg.platform.top_height + cfg.table.rest_height + cfg.place_gap
        canonical = np.array([*cfg.canonical_xy, floor_z + cfg.move_clearance])
        lifted_z = self.lifted_z

        def to_canonical(ctx: EpisodeContext, start: Pose2) -> Pose2:
            return Pose2(canonical, 0.0)

        def up(ctx: EpisodeContext, start: Pose2) -> Pose2:
            return Pose2(np.array([*start.position[:2], lifted_z]), start.yaw)

        def down(ctx: EpisodeContext, start: Pose2) -> Pose2:
            return Pose2(np.array([*start.position[:2], platform_z]), start.yaw)

        t = dict(zip(self.primitive_names, self.primitive_ticks))
        points = (
            GraspPoint(self.table, right, float(grasp_dz_right)),
            GraspPoint(self.table, left, float(grasp_dz_left)),
        )
        return [
            ReachAndGrasp("grasp", t["grasp"], points, pregrasp_height=pregrasp_height),
            CarryObject("move", t["move"], self.table, to_canonical),
            CarryObject("lift", t["lift"], self.table, up),
            CarryObject("extend", t["extend"], self.table, extend_goal),
            CarryObject("place", t["place"], self.table, down, release_ticks=cfg.release_ticks),
            Retract("retract", t["retract"], rise=retract_rise),
        ]

    def check_success(self, scene: BimanualScene) -> Success:
        cfg = self.config
        if any(scene.gripped_body(arm) is not None for arm in (0, 1)):
            return Success(False, "table still held at the end")
        position, orientation = scene.body_pose(self.table)
        tilt = tilt_angle(orientation)
        if tilt > cfg.success_max_tilt:
            return Success(False, f"table tilted {math.degrees(tilt):.1f} deg")
        top = cfg.platform.top_height
        platform_position, platform_orientation = scene.body_pose(self.platform)
        into_platform = yaw_quaternion(-yaw_of(platform_orientation))
        hx, hy, _ = cfg.platform.half_extents
        for i, foot in enumerate(cfg.table.leg_foot_offsets):
            x, y, z = position + rotate(orientation, np.asarray(foot))
            local = rotate(into_platform, np.array([x, y, 0.0]) - platform_position)
            if abs(local[0]) > hx or abs(local[1]) > hy:
                return Success(False, f"leg {i} off the platform at ({x:.3f}, {y:.3f})")
            if abs(z - top) > cfg.success_height_tolerance:
                return Success(False, f"leg {i} at height {z:.3f}, platform top {top:.3f}")
        speed = float(np.linalg.norm(scene.body_velocity(self.table)[0]))
        if speed > cfg.success_max_speed:
            return Success(False, f"table still moving at {speed:.3f} m/s")
        return Success(True, "table rests on the platform")
