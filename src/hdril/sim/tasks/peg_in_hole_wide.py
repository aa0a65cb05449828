"""Peg-in-hole with wide starts, the meeting point in the state and pushes: a variant meant to
tell models apart.

In the paper-faithful task each table starts within +-10 cm and +-6 degrees of its nominal spot
and both are always positioned at the same two canonical spots, so after the positioning phase
every episode is the same, and a ridge regression from the first state predicts the whole demo
about as well as any model. Here:

- each table's heading spans +-60 degrees (its handle, 10 cm from its centre, turns with the sine
  and cosine of the heading), only where the arm on its side reaches the handle (a start out of
  reach is redrawn from the same generator, so the distribution stays seeded);
- the meeting point, where the tables are positioned and joined, is drawn per episode (position
  and heading) and recorded in the state as the entity ``meeting``, a mark on the floor that
  nothing collides with: the positioning, the join and the lift depend on the episode too;
- table 1 may be pushed (``push_rule``) while the left arm positions table 2, after table 1 was
  set down: a policy that predicted the whole episode from its first state grasps table 1 where
  it no longer stands, one that reads the state again at the next primitive can still succeed.

The primitive sequence is the faithful task's, so every model and the planner apply unchanged.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from hdril.sim.bodies import Box, create_marker
from hdril.sim.geometry import rotate, yaw_quaternion
from hdril.sim.pushes import PushRule
from hdril.sim.scene import BimanualScene, RigConfig
from hdril.sim.tasks.base import check_config, redraw_until
from hdril.sim.tasks.peg_in_hole import PegInHoleConfig, PegInHoleTask

MARK_COLOUR = (0.9, 0.8, 0.2, 1.0)


@dataclass(frozen=True)
class PegInHoleWideConfig(PegInHoleConfig):
    """The faithful task's config with wide headings, a drawn meeting point and reach limits."""

    start_yaw: tuple[float, float] = (-math.radians(60.0), math.radians(60.0))
    # the meeting point: offset of the midpoint between the canonical spots, and the heading the
    # joined pair is lined up at (the peg's axis turned from world y by it)
    meet_dx: tuple[float, float] = (-0.05, 0.05)
    meet_dy: tuple[float, float] = (-0.03, 0.03)
    meet_yaw: tuple[float, float] = (-math.radians(15.0), math.radians(15.0))
    # (nearest, farthest) horizontal distance from an arm's base to its table's handle, at the
    # start and at the spot the table is positioned at
    reach: tuple[float, float] = (0.30, 0.76)
    # least gap between the two tables' footprints (over every heading) at the start, and
    # between table 1 at its spot and table 2 still at its start
    clearance: float = 0.02

    def __post_init__(self) -> None:
        super().__post_init__()
        check_config(
            self,
            ranges=("meet_dx", "meet_dy", "meet_yaw", "reach"),
            non_negative=("clearance",),
        )
        if self.reach[0] < 0:
            raise ValueError(f"reach must be non-negative, got {self.reach}")


class PegInHoleWideTask(PegInHoleTask):
    name: ClassVar[str] = "peg_in_hole_wide"
    config_family: ClassVar[str | None] = "peg_in_hole"
    object_names: ClassVar[tuple[str, ...]] = ("table1", "table2", "meeting")
    parameter_names: ClassVar[tuple[str, ...]] = (
        *PegInHoleTask.parameter_names,
        "meet_dx",
        "meet_dy",
        "meet_yaw",
    )
    # Table 1 slides 3-6 cm, away from table 2 (the -y half-plane, within 60 degrees of -y) and
    # turns up to 10 degrees while the left arm positions table 2: table 1 stands released on
    # the floor, and the next primitive that touches it is *handles_grasp*.
    push_rule: ClassVar[PushRule | None] = PushRule(
        "table1",
        ("t2_grasp", "t2_move", "t2_lower"),
        distance=(0.03, 0.06),
        direction=(-math.radians(150.0), -math.radians(30.0)),
        turn=(-math.radians(10.0), math.radians(10.0)),
    )

    config: PegInHoleWideConfig

    def build(self, scene: BimanualScene) -> None:
        super().build(scene)
        cfg = self.config
        half = cfg.canonical_xy()[1][1]
        self.meeting = create_marker(
            scene.client,
            [Box((0.02, half, 0.0005), rgba=MARK_COLOUR)],
            position=(cfg.canonical_x, 0.0, 0.0005),
        )

    def object_bodies(self) -> tuple[int, ...]:
        return (self.table1, self.table2, self.meeting)

    # -- start -----------------------------------------------------------------------------
    def meeting_pose(self, parameters: np.ndarray) -> tuple[np.ndarray, float]:
        """Centre (x, y) and heading of the meeting point drawn by ``parameters``."""
        dx, dy, yaw = (float(v) for v in parameters[14:17])
        return np.array([self.config.canonical_x + dx, dy]), yaw

    def meeting_spots(
        self, parameters: np.ndarray
    ) -> tuple[tuple[float, float], tuple[float, float], float]:
        centre, heading = self.meeting_pose(parameters)
        half = self.config.canonical_xy()[1][1]
        turn = yaw_quaternion(heading)
        first, second = (
            centre + rotate(turn, np.array([0.0, side * half, 0.0]))[:2] for side in (-1.0, 1.0)
        )
        return (float(first[0]), float(first[1])), (float(second[0]), float(second[1])), heading

    def start_poses(self, parameters: np.ndarray) -> tuple[np.ndarray, np.ndarray, float, float]:
        """Centres (x, y) of tables 1 and 2 at the start, and their headings."""
        cfg = self.config
        d1x, d1y, d2x, d2y, yaw1, yaw2 = (float(v) for v in parameters[:6])
        start1 = np.array([cfg.table1_start_xy[0] + d1x, cfg.table1_start_xy[1] + d1y])
        start2 = np.array([cfg.table2_start_xy[0] + d2x, cfg.table2_start_xy[1] + d2y])
        return start1, start2, yaw1, yaw2

    def handle_distance(self, table: int, centre: np.ndarray, yaw: float, rig: RigConfig) -> float:
        """Horizontal distance from the base of table ``table``'s arm (1: right, 2: left) to that
        table's handle, the table standing at ``centre`` with heading ``yaw``."""
        cfg = self.config
        geometry, side = (cfg.peg_table, -1.0) if table == 1 else (cfg.dock_table, 1.0)
        handle = centre + rotate(yaw_quaternion(yaw), np.asarray(geometry.handle_offset))[:2]
        return float(np.linalg.norm(handle - np.array([rig.arm_x, side * rig.arm_y])))

    def admissible(self, parameters: np.ndarray, rig: RigConfig | None = None) -> bool:
        """Both handles within reach at the start and at the spots, and table 1 (always on the
        -y side) at least ``clearance`` short of table 2 along y, at the start and while it
        stands at its spot before table 2 moves."""
        cfg = self.config
        rig = rig or self.rig_config
        start1, start2, yaw1, yaw2 = self.start_poses(parameters)
        first, second, heading = self.meeting_spots(parameters)
        spot1, spot2 = np.asarray(first), np.asarray(second)
        nearest, farthest = cfg.reach
        for table, centre, yaw in (
            (1, start1, yaw1),
            (2, start2, yaw2),
            (1, spot1, heading),
            (2, spot2, heading),
        ):
            if not nearest <= self.handle_distance(table, centre, yaw, rig) <= farthest:
                return False
        table2_low = _corners(cfg.dock_table.boxes(), start2, yaw2)[:, 1].min()
        return all(
            _corners(cfg.peg_table.boxes(), centre, yaw)[:, 1].max() + cfg.clearance <= table2_low
            for centre, yaw in ((start1, yaw1), (spot1, heading))
        )

    def sample_parameters(self, rng: np.random.Generator) -> np.ndarray:
        cfg = self.config
        sample_start = super().sample_parameters

        def draw() -> np.ndarray:
            start = sample_start(rng)
            meeting = [
                rng.uniform(*cfg.meet_dx),
                rng.uniform(*cfg.meet_dy),
                rng.uniform(*cfg.meet_yaw),
            ]
            return np.concatenate([start, meeting])

        return redraw_until(
            draw,
            self.admissible,
            failure=f"within reach {cfg.reach} m and with the tables {cfg.clearance} m apart",
        )

    def setup(self, scene: BimanualScene, parameters: np.ndarray) -> None:
        super().setup(scene, parameters)
        centre, heading = self.meeting_pose(parameters)
        scene.place_body(self.meeting, np.array([*centre, 0.0005]), yaw_quaternion(heading))


def _corners(boxes: list[Box], centre: np.ndarray, yaw: float) -> np.ndarray:
    """(4 * len(boxes), 2) horizontal corners of a body's boxes, the body at ``centre``, ``yaw``."""
    cos, sin = math.cos(yaw), math.sin(yaw)
    turn = np.array([[cos, -sin], [sin, cos]])
    corners = [
        np.asarray(b.offset[:2]) + np.array([sx * b.half_extents[0], sy * b.half_extents[1]])
        for b in boxes
        for sx in (-1.0, 1.0)
        for sy in (-1.0, 1.0)
    ]
    return centre + np.stack(corners) @ turn.T
