"""Procedurally built rigid objects, so no mesh or URDF files have to ship with the package.

Every object is a single rigid body made of boxes; its frame is the one whose pose is recorded.
"""

from __future__ import annotations

from dataclasses import dataclass

import pybullet
from pybullet_utils.bullet_client import BulletClient

Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class Box:
    half_extents: Vec3
    offset: Vec3 = (0.0, 0.0, 0.0)
    rgba: tuple[float, float, float, float] = (0.6, 0.6, 0.6, 1.0)


def create_compound(
    client: BulletClient,
    boxes: list[Box],
    *,
    mass: float,
    position: Vec3,
    orientation: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 1.0),
    lateral_friction: float = 0.8,
) -> int:
    """One rigid body from several boxes; mass 0 makes it static."""
    shapes = [pybullet.GEOM_BOX] * len(boxes)
    collision = client.createCollisionShapeArray(
        shapeTypes=shapes,
        halfExtents=[b.half_extents for b in boxes],
        collisionFramePositions=[b.offset for b in boxes],
    )
    visual = client.createVisualShapeArray(
        shapeTypes=shapes,
        halfExtents=[b.half_extents for b in boxes],
        visualFramePositions=[b.offset for b in boxes],
        rgbaColors=[b.rgba for b in boxes],
    )
    body = client.createMultiBody(
        baseMass=mass,
        baseCollisionShapeIndex=collision,
        baseVisualShapeIndex=visual,
        basePosition=position,
        baseOrientation=orientation,
    )
    client.changeDynamics(body, -1, lateralFriction=lateral_friction)
    return body


def create_marker(
    client: BulletClient,
    boxes: list[Box],
    *,
    position: Vec3,
    orientation: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 1.0),
) -> int:
    """A static body that is only seen, never touched: a goal drawn on the floor whose pose is
    recorded in the state like any object's."""
    visual = client.createVisualShapeArray(
        shapeTypes=[pybullet.GEOM_BOX] * len(boxes),
        halfExtents=[b.half_extents for b in boxes],
        visualFramePositions=[b.offset for b in boxes],
        rgbaColors=[b.rgba for b in boxes],
    )
    return client.createMultiBody(
        baseMass=0.0,
        baseCollisionShapeIndex=-1,
        baseVisualShapeIndex=visual,
        basePosition=position,
        baseOrientation=orientation,
    )


@dataclass(frozen=True)
class TableGeometry:
    """A small table: top, four legs and a handle bar sticking out of each short side.

    The frame is the centre of the top. The handles run along y so that top-down Panda fingers
    (8 cm opening at most) pinch their ``handle_width`` along x.
    """

    top_half: Vec3 = (0.08, 0.20, 0.01)
    leg_half: Vec3 = (0.012, 0.012, 0.05)
    handle_half: Vec3 = (0.0125, 0.03, 0.015)
    mass: float = 1.0

    @property
    def rest_height(self) -> float:
        """Height of the frame above a surface the legs stand on."""
        return self.top_half[2] + 2.0 * self.leg_half[2]

    @property
    def handle_offsets(self) -> tuple[Vec3, Vec3]:
        """Centres of the (right, left) handles in the table frame: right is -y, left is +y."""
        y = self.top_half[1] + self.handle_half[1]
        return (0.0, -y, 0.0), (0.0, y, 0.0)

    @property
    def leg_foot_offsets(self) -> list[Vec3]:
        """Bottom centre of each leg in the table frame."""
        x = self.top_half[0] - self.leg_half[0]
        y = self.top_half[1] - self.leg_half[1]
        z = -self.rest_height
        return [(sx * x, sy * y, z) for sx in (-1, 1) for sy in (-1, 1)]

    def boxes(self) -> list[Box]:
        wood = (0.55, 0.35, 0.2, 1.0)
        handle = (0.15, 0.15, 0.15, 1.0)
        top = Box(self.top_half, (0.0, 0.0, 0.0), wood)
        leg_z = -self.top_half[2] - self.leg_half[2]
        legs = [Box(self.leg_half, (fx, fy, leg_z), wood) for fx, fy, _ in self.leg_foot_offsets]
        handles = [Box(self.handle_half, offset, handle) for offset in self.handle_offsets]
        return [top, *legs, *handles]


@dataclass(frozen=True)
class PlatformGeometry:
    """The static raised target the table must end up standing on."""

    center_xy: tuple[float, float] = (0.66, 0.0)
    half_extents: Vec3 = (0.10, 0.27, 0.04)

    @property
    def top_height(self) -> float:
        return 2.0 * self.half_extents[2]

    def create(self, client: BulletClient) -> int:
        box = Box(self.half_extents, rgba=(0.3, 0.45, 0.7, 1.0))
        position = (self.center_xy[0], self.center_xy[1], self.half_extents[2])
        return create_compound(client, [box], mass=0.0, position=position)
