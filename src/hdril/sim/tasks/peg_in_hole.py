"""Peg-in-hole: two small tables, one with a peg and one with a dock, are positioned one after the
other, then pushed together so that the peg enters the dock and lifted together (design §3.2).

Layout: the tables stand side by side along y between the arms. Table 1 (right, -y) carries a
horizontal peg on its +y face and a handle on its -y face; table 2 (left, +y) carries the dock on
its -y face and a handle on its +y face. Each table is positioned by the arm on its side alone
(grasp its handle, carry it 1 cm above the floor to its canonical spot, set it down, retract);
then each arm grasps its own table's handle, both raise their tables 1 cm, line the peg up with
the slot, push the tables together and lift them. 13 primitives x 10 ticks = 130 ticks.
One arm per table (rather than two per table as in table lift) because the tables are small and
light (14 cm, 0.6 kg) and it keeps each arm on its own side: the handle an arm positions its
table by is the one it later connects and lifts it by, and the arms never cross.

Success is geometric: every foot of both tables well above the floor, both upright, and the peg
tip, expressed in table 2's frame, inside the slot's volume at least 2 cm past the mouth.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from hdril.sim.bodies import Box, create_compound
from hdril.sim.geometry import quaternion_multiply, rotate, tilt_angle, yaw_quaternion
from hdril.sim.primitives import (
    CarryEach,
    CarryObject,
    EpisodeContext,
    GoalFn,
    GraspPoint,
    PairGoalFn,
    Pose2,
    Primitive,
    ReachAndGrasp,
    Retract,
    top_down,
)
from hdril.sim.scene import LEFT, RIGHT, BimanualScene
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

Vec3 = tuple[float, float, float]
WOOD = (0.55, 0.35, 0.2, 1.0)
DARK = (0.15, 0.15, 0.15, 1.0)


@dataclass(frozen=True)
class SmallTableGeometry:
    """A small table: square top on four legs with one handle bar on its outer side.

    The frame is the centre of the top. The handle runs along y so that top-down Panda fingers
    pinch its ``handle_half[0] * 2`` width along x. ``handle_side`` is -1 for a handle on the -y
    face, +1 for the +y face; the peg or dock goes on the opposite face.
    """

    top_half: Vec3 = (0.07, 0.07, 0.01)
    leg_half: Vec3 = (0.01, 0.01, 0.04)
    handle_half: Vec3 = (0.0125, 0.03, 0.015)
    mass: float = 0.6
    handle_side: float = -1.0

    @property
    def rest_height(self) -> float:
        """Height of the frame above the floor the legs stand on."""
        return self.top_half[2] + 2.0 * self.leg_half[2]

    @property
    def handle_offset(self) -> Vec3:
        return (0.0, self.handle_side * (self.top_half[1] + self.handle_half[1]), 0.0)

    @property
    def leg_foot_offsets(self) -> list[Vec3]:
        """Bottom centre of each leg in the table frame."""
        x = self.top_half[0] - self.leg_half[0]
        y = self.top_half[1] - self.leg_half[1]
        return [(sx * x, sy * y, -self.rest_height) for sx in (-1, 1) for sy in (-1, 1)]

    def base_boxes(self) -> list[Box]:
        top = Box(self.top_half, (0.0, 0.0, 0.0), WOOD)
        leg_z = -self.top_half[2] - self.leg_half[2]
        legs = [Box(self.leg_half, (fx, fy, leg_z), WOOD) for fx, fy, _ in self.leg_foot_offsets]
        return [top, *legs, Box(self.handle_half, self.handle_offset, DARK)]


@dataclass(frozen=True)
class PegTableGeometry(SmallTableGeometry):
    """Table 1: handle on -y, a square peg sticking out of the +y face at the top's mid-plane."""

    handle_side: float = -1.0
    peg_half: Vec3 = (0.01, 0.025, 0.01)  # 2 x 2 cm cross-section, 5 cm long

    @property
    def peg_center(self) -> Vec3:
        return (0.0, self.top_half[1] + self.peg_half[1], 0.0)

    @property
    def peg_tip(self) -> Vec3:
        """Centre of the peg's free end face in the table frame."""
        return (0.0, self.top_half[1] + 2.0 * self.peg_half[1], 0.0)

    def boxes(self) -> list[Box]:
        return [*self.base_boxes(), Box(self.peg_half, self.peg_center, (0.8, 0.2, 0.2, 1.0))]


@dataclass(frozen=True)
class DockTableGeometry(SmallTableGeometry):
    """Table 2: handle on +y, a dock on the -y face: four walls around a slot open towards -y.

    The table's own -y face closes the slot's far end. The slot is centred on the top's
    mid-plane, so with both tables standing on the floor it is level with table 1's peg.
    """

    handle_side: float = 1.0
    slot_half: Vec3 = (0.014, 0.0225, 0.014)  # 2.8 x 2.8 cm opening, 4.5 cm deep
    wall: float = 0.008

    @property
    def slot_center(self) -> Vec3:
        return (0.0, -(self.top_half[1] + self.slot_half[1]), 0.0)

    @property
    def mouth_y(self) -> float:
        """y of the slot's open end in the table frame."""
        return -(self.top_half[1] + 2.0 * self.slot_half[1])

    def boxes(self) -> list[Box]:
        sx, sy, sz = self.slot_half
        w = self.wall / 2.0
        _, cy, _ = self.slot_center
        blue = (0.3, 0.45, 0.7, 1.0)
        walls = [
            Box((sx + 2 * w, sy, w), (0.0, cy, sz + w), blue),  # roof
            Box((sx + 2 * w, sy, w), (0.0, cy, -sz - w), blue),  # floor
            Box((w, sy, sz), (sx + w, cy, 0.0), blue),  # sides
            Box((w, sy, sz), (-sx - w, cy, 0.0), blue),
        ]
        return [*self.base_boxes(), *walls]


@dataclass(frozen=True)
class PegInHoleConfig:
    """Scene geometry, start regions and expert noise. Lengths in metres, angles in radians.

    Clearance: the 2.0 x 2.0 cm peg enters a 2.8 x 2.8 cm slot, 8 mm in total (4 mm a side) in
    both x and z. Canonical spots leave ``position_gap`` between peg tip and slot mouth; after
    raising both tables ``connect_clearance`` off the floor, *align* lines the peg up with the slot
    ``align_gap`` short of the mouth and *connect* inserts it ``insertion_depth`` deep (slot depth
    4.5 cm). Both re-plan from the tables' measured poses, meeting halfway between them.
    Each table starts at its nominal start plus a uniform offset in ``start_dx`` x ``start_dy``
    (the paper's +-10 cm each, not scaled down) and a yaw in ``start_yaw``: table 1 over
    x 0.35..0.55, y -0.34..-0.14, table 2 over x 0.35..0.55, y 0.14..0.34, canonical spots
    (0.45, -0.13) and (0.45, 0.13). The nominal starts are far enough apart that the tables
    never touch before *connect* (checked below), and all of it is comfortable top-down reach
    for the arm on that side.
    ``connect_offset_x`` shifts table 1's connect goal sideways; it is zero except to produce
    deliberate misses (tests).
    Grasp yaws: the left arm grasps turned by pi (the same pinch, fingers swapped), the mirror
    image of the right arm's wrist; at yaw 0 the left wrist turns the long way and the IK lags by
    up to 3 cm near the handles. The left gripper's quaternion reference is turned to match.
    """

    peg_table: PegTableGeometry = field(default_factory=PegTableGeometry)
    dock_table: DockTableGeometry = field(default_factory=DockTableGeometry)
    canonical_x: float = 0.45
    position_gap: float = 0.025
    insertion_depth: float = 0.035
    table1_start_xy: tuple[float, float] = (0.45, -0.24)
    table2_start_xy: tuple[float, float] = (0.45, 0.24)
    start_dx: tuple[float, float] = (-0.10, 0.10)
    start_dy: tuple[float, float] = (-0.10, 0.10)
    start_yaw: tuple[float, float] = (-0.10, 0.10)
    grasp_height_noise: float = 0.004
    grasp_yaw_right: float = 0.0
    grasp_yaw_left: float = math.pi
    place_noise: float = 0.004
    move_clearance: float = 0.01
    connect_clearance: float = 0.01
    align_gap: float = 0.01
    connect_offset_x: float = 0.0
    lift_height: float = 0.12
    place_gap: float = 0.002
    release_ticks: int = 3
    action_noise: float = 0.001
    # success: every foot this high above the floor, tables upright, peg this deep in the slot
    success_min_foot_height: float = 0.03
    success_max_tilt: float = math.radians(8.0)
    success_min_insertion: float = 0.02

    def __post_init__(self) -> None:
        check_config(
            self,
            ranges=("start_dx", "start_dy", "start_yaw"),
            non_negative=("grasp_height_noise", "place_noise", "action_noise", "move_clearance"),
        )
        if not 0 < self.insertion_depth < 2.0 * self.dock_table.slot_half[1]:
            raise ValueError(
                f"insertion_depth {self.insertion_depth} must be in (0, slot depth "
                f"{2.0 * self.dock_table.slot_half[1]})"
            )
        if self.position_gap <= self.align_gap or self.align_gap <= 0:
            raise ValueError("need 0 < align_gap < position_gap: the peg must start outside")
        if self.lift_height - self.connect_clearance < self.success_min_foot_height:
            raise ValueError(f"lift_height {self.lift_height} cannot meet the success height")
        if not 0 <= self.release_ticks < 10:
            raise ValueError(f"release_ticks must be in [0, 10), got {self.release_ticks}")
        # the closest the start regions allow, frame to frame, versus peg tip touching the mouth
        closest = (self.table2_start_xy[1] + self.start_dy[0]) - (
            self.table1_start_xy[1] + self.start_dy[1]
        )
        touching = self.peg_table.peg_tip[1] - self.dock_table.mouth_y
        if closest < touching + 0.02:
            raise ValueError(
                f"start regions let the tables come within {closest:.3f} m (frames); the peg "
                f"reaches the dock at {touching:.3f} m: move the nominal starts apart"
            )

    @property
    def docked_dy(self) -> float:
        """y distance table 2 - table 1 (frames) with the peg ``insertion_depth`` into the slot."""
        return self.peg_table.peg_tip[1] - self.dock_table.mouth_y - self.insertion_depth

    def canonical_xy(self) -> tuple[tuple[float, float], tuple[float, float]]:
        """Canonical (x, y) of tables 1 and 2, symmetric about y = 0."""
        half = (self.docked_dy + self.insertion_depth + self.position_gap) / 2.0
        return (self.canonical_x, -half), (self.canonical_x, half)


class PegInHoleTask(Task):
    name: ClassVar[str] = "peg_in_hole"
    object_names: ClassVar[tuple[str, ...]] = ("table1", "table2")
    primitive_names: ClassVar[tuple[str, ...]] = (
        "t1_grasp",
        "t1_move",
        "t1_lower",
        "t1_retract",
        "t2_grasp",
        "t2_move",
        "t2_lower",
        "t2_retract",
        "handles_grasp",
        "raise",
        "align",
        "connect",
        "lift",
    )
    primitive_ticks: ClassVar[tuple[int, ...]] = (10,) * 13
    phase_names: ClassVar[tuple[str, ...]] = (
        "table1_positioning",
        "table2_positioning",
        "connect_and_lift",
    )
    primitive_phases: ClassVar[tuple[int, ...]] = (0, 0, 0, 0, 1, 1, 1, 1, 2, 2, 2, 2, 2)
    # right arm positions table 1, then the left arm table 2 (the other arm stays open); both
    # close on their handles at the end of handles_grasp and hold through the lift
    gripper_schedule: ClassVar[tuple[tuple[GripperAction, GripperAction], ...]] = (
        (close_at_end(2), OPEN),
        (HOLD, OPEN),
        (release_at_end("release_ticks"), OPEN),
        (OPEN, OPEN),
        (OPEN, close_at_end(2)),
        (OPEN, HOLD),
        (OPEN, release_at_end("release_ticks")),
        (OPEN, OPEN),
        (close_at_end(2), close_at_end(2)),
        (HOLD, HOLD),
        (HOLD, HOLD),
        (HOLD, HOLD),
        (HOLD, HOLD),
    )
    parameter_names: ClassVar[tuple[str, ...]] = (
        "t1_start_dx",
        "t1_start_dy",
        "t2_start_dx",
        "t2_start_dy",
        "t1_start_yaw",
        "t2_start_yaw",
        "t1_grasp_dz",
        "t2_grasp_dz",
        "handle_dz_right",
        "handle_dz_left",
        "t1_place_dx",
        "t1_place_dy",
        "t2_place_dx",
        "t2_place_dy",
    )

    # 5 steps of 0.02 s per tick instead of 10 of 0.01 s: measured 40 % faster with the expert
    # still succeeding on 200 of 200 starts (table lift, with its heavier carried table, dropped
    # to 20 of 25 at 0.02 s and keeps the default).
    default_physics: ClassVar[dict[str, Any]] = {"time_step": 0.02, "substeps": 5}

    config: PegInHoleConfig

    def build(self, scene: BimanualScene) -> None:
        cfg = self.config
        c1, c2 = cfg.canonical_xy()
        self.table1 = create_compound(
            scene.client,
            cfg.peg_table.boxes(),
            mass=cfg.peg_table.mass,
            position=(*c1, cfg.peg_table.rest_height),
        )
        self.table2 = create_compound(
            scene.client,
            cfg.dock_table.boxes(),
            mass=cfg.dock_table.mass,
            position=(*c2, cfg.dock_table.rest_height),
        )

    def object_bodies(self) -> tuple[int, ...]:
        return (self.table1, self.table2)

    @property
    def reference_orientations(self) -> np.ndarray:
        refs = super().reference_orientations.copy()
        refs[0] = top_down(self.config.grasp_yaw_right)
        refs[1] = top_down(self.config.grasp_yaw_left)
        return refs

    def sample_parameters(self, rng: np.random.Generator) -> np.ndarray:
        cfg = self.config
        h, p = cfg.grasp_height_noise, cfg.place_noise
        return np.array(
            [
                rng.uniform(*cfg.start_dx),
                rng.uniform(*cfg.start_dy),
                rng.uniform(*cfg.start_dx),
                rng.uniform(*cfg.start_dy),
                rng.uniform(*cfg.start_yaw),
                rng.uniform(*cfg.start_yaw),
                *rng.uniform(-h, h, size=4),
                *rng.uniform(-p, p, size=4),
            ]
        )

    def setup(self, scene: BimanualScene, parameters: np.ndarray) -> None:
        cfg = self.config
        d1x, d1y, d2x, d2y, yaw1, yaw2 = (float(v) for v in parameters[:6])
        x1, y1 = cfg.table1_start_xy
        x2, y2 = cfg.table2_start_xy
        scene.place_body(
            self.table1,
            np.array([x1 + d1x, y1 + d1y, cfg.peg_table.rest_height]),
            yaw_quaternion(yaw1),
        )
        scene.place_body(
            self.table2,
            np.array([x2 + d2x, y2 + d2y, cfg.dock_table.rest_height]),
            yaw_quaternion(yaw2),
        )

    def meeting_spots(
        self, parameters: np.ndarray
    ) -> tuple[tuple[float, float], tuple[float, float], float]:
        """Where tables 1 and 2 are positioned (x, y) and the heading they meet at."""
        c1, c2 = self.config.canonical_xy()
        return c1, c2, 0.0

    def primitives(self, scene: BimanualScene, parameters: np.ndarray) -> list[Primitive]:
        cfg = self.config
        dz1, dz2, dz_right, dz_left = (float(v) for v in parameters[6:10])
        p1x, p1y, p2x, p2y = (float(v) for v in parameters[10:14])
        (c1x, c1y), (c2x, c2y), heading = self.meeting_spots(parameters)
        floor_z = cfg.peg_table.rest_height  # both tables share the leg length
        spot1 = np.array([c1x + p1x, c1y + p1y, floor_z + cfg.move_clearance])
        spot2 = np.array([c2x + p2x, c2y + p2y, floor_z + cfg.move_clearance])
        raised_z = floor_z + cfg.connect_clearance
        t1, t2 = self.table1, self.table2
        bodies = {RIGHT: t1, LEFT: t2}

        def to_spot(spot: np.ndarray) -> GoalFn:
            def goal(ctx: EpisodeContext, start: Pose2) -> Pose2:
                return Pose2(spot, heading)

            return goal

        def down(ctx: EpisodeContext, start: Pose2) -> Pose2:
            return Pose2(np.array([*start.position[:2], floor_z + cfg.place_gap]), start.yaw)

        def raise_both(ctx: EpisodeContext, starts: dict[int, Pose2]) -> dict[int, Pose2]:
            return {
                arm: Pose2(np.array([*s.position[:2], raised_z]), s.yaw)
                for arm, s in starts.items()
            }

        def meet(depth: float) -> PairGoalFn:
            """Both tables squared to the meeting heading and moved, sharing the way, so that the
            peg tip ends on the slot's axis ``depth`` past its mouth (negative: short of it).

            Measured tip and slot positions are used, so the tilt and sag of the tables under
            load (each hangs from one handle) are compensated, not just their frames lined up.
            """

            def goal(ctx: EpisodeContext, starts: dict[int, Pose2]) -> dict[int, Pose2]:
                (p1, q1), (p2, q2) = ctx.scene.body_pose(t1), ctx.scene.body_pose(t2)
                square1 = quaternion_multiply(yaw_quaternion(heading - starts[RIGHT].yaw), q1)
                square2 = quaternion_multiply(yaw_quaternion(heading - starts[LEFT].yaw), q2)
                tip = rotate(square1, np.asarray(cfg.peg_table.peg_tip))
                cx, _, cz = cfg.dock_table.slot_center
                slot = rotate(square2, np.array([cx, cfg.dock_table.mouth_y + depth, cz]))
                # frames: g1 + tip = g2 + slot, centroid kept in x, y, mean height raised_z
                total = p1 + p2
                total[2] = 2.0 * raised_z
                g1 = (total + slot - tip) / 2.0
                g2 = (total - slot + tip) / 2.0
                g1[0] += cfg.connect_offset_x
                return {RIGHT: Pose2(g1, heading), LEFT: Pose2(g2, heading)}

            return goal

        def lift(ctx: EpisodeContext, starts: dict[int, Pose2]) -> dict[int, Pose2]:
            # the same rise for both keeps the joined pair's relative pose
            up = np.array([0.0, 0.0, cfg.lift_height - cfg.connect_clearance])
            return {arm: Pose2(s.position + up, s.yaw) for arm, s in starts.items()}

        t = self.primitive_ticks
        r = cfg.release_ticks
        handle1 = GraspPoint(t1, cfg.peg_table.handle_offset, dz1, cfg.grasp_yaw_right)
        handle2 = GraspPoint(t2, cfg.dock_table.handle_offset, dz2, cfg.grasp_yaw_left)
        return [
            ReachAndGrasp("t1_grasp", t[0], (handle1, None)),
            CarryObject("t1_move", t[1], t1, to_spot(spot1)),
            CarryObject("t1_lower", t[2], t1, down, release_ticks=r),
            Retract("t1_retract", t[3], arms=(RIGHT,)),
            ReachAndGrasp("t2_grasp", t[4], (None, handle2)),
            CarryObject("t2_move", t[5], t2, to_spot(spot2)),
            CarryObject("t2_lower", t[6], t2, down, release_ticks=r),
            Retract("t2_retract", t[7], arms=(LEFT,)),
            ReachAndGrasp(
                "handles_grasp",
                t[8],
                (
                    GraspPoint(t1, cfg.peg_table.handle_offset, dz_right, cfg.grasp_yaw_right),
                    GraspPoint(t2, cfg.dock_table.handle_offset, dz_left, cfg.grasp_yaw_left),
                ),
            ),
            CarryEach("raise", t[9], bodies, raise_both),
            CarryEach("align", t[10], bodies, meet(-cfg.align_gap)),
            CarryEach("connect", t[11], bodies, meet(cfg.insertion_depth)),
            CarryEach("lift", t[12], bodies, lift),
        ]

    # -- outcome ------------------------------------------------------------------------------
    def peg_tip_in_dock_frame(self, scene: BimanualScene) -> np.ndarray:
        """The peg tip's centre expressed in table 2's frame."""
        p1, q1 = scene.body_pose(self.table1)
        p2, q2 = scene.body_pose(self.table2)
        tip = p1 + rotate(q1, np.asarray(self.config.peg_table.peg_tip))
        inverse = np.array([-q2[0], -q2[1], -q2[2], q2[3]])
        return rotate(inverse, tip - p2)

    def insertion(self, scene: BimanualScene) -> float:
        """How far (m) the peg tip is past the slot mouth; negative while outside."""
        return float(self.peg_tip_in_dock_frame(scene)[1] - self.config.dock_table.mouth_y)

    def peg_in_dock(self, scene: BimanualScene) -> bool:
        """Peg tip inside the slot volume and at least ``success_min_insertion`` deep."""
        cfg = self.config
        x, y, z = self.peg_tip_in_dock_frame(scene)
        cx, cy, cz = cfg.dock_table.slot_center
        hx, hy, hz = cfg.dock_table.slot_half
        inside = abs(x - cx) <= hx and abs(z - cz) <= hz and y <= cy + hy + 0.002
        return inside and self.insertion(scene) >= cfg.success_min_insertion

    def check_success(self, scene: BimanualScene) -> Success:
        cfg = self.config
        tables = (("table1", self.table1, cfg.peg_table), ("table2", self.table2, cfg.dock_table))
        for name, body, geometry in tables:
            position, orientation = scene.body_pose(body)
            tilt = tilt_angle(orientation)
            if tilt > cfg.success_max_tilt:
                return Success(False, f"{name} tilted {math.degrees(tilt):.1f} deg")
            for i, foot in enumerate(geometry.leg_foot_offsets):
                z = float((position + rotate(orientation, np.asarray(foot)))[2])
                if z < cfg.success_min_foot_height:
                    return Success(False, f"{name} leg {i} only {z:.3f} m above the floor")
        if not self.peg_in_dock(scene):
            x, _, z = self.peg_tip_in_dock_frame(scene)
            return Success(
                False,
                f"peg not in the dock (depth {self.insertion(scene):.3f}, "
                f"off-axis x {x:.3f} z {z:.3f})",
            )
        return Success(True, "tables lifted together with the peg in the dock")
