"""Pushes: drawn reproducibly within the task's rule, applied at the named tick, followed by the
reactive expert."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hdril.sim.episode import DemoGenerator
from hdril.sim.geometry import yaw_of
from hdril.sim.pushes import Push, PushRule, apply_push, draw_push, push_rng
from hdril.sim.tasks import get_task
from hdril.sim.tasks.table_lift_wide import TableLiftWideTask

PLATFORM = slice(21, 28)


@pytest.fixture(scope="module")
def generator() -> DemoGenerator:
    g = DemoGenerator("table_lift_wide")
    yield g
    g.close()


def test_pushes_are_reproducible_from_their_seed_and_inside_the_rule() -> None:
    task = get_task("table_lift_wide")
    rule = TableLiftWideTask.push_rule
    assert rule is not None
    pushes = [task.draw_push(push_rng(5, i)) for i in range(300)]
    assert pushes == [task.draw_push(push_rng(5, i)) for i in range(300)]
    assert pushes != [task.draw_push(push_rng(6, i)) for i in range(300)]
    lift = task.primitive_names.index("lift")
    assert {p.primitive for p in pushes} == {lift}
    assert {p.tick for p in pushes} == set(range(task.primitive_ticks[lift]))
    distance = np.array([math.hypot(p.dx, p.dy) for p in pushes])
    assert distance.min() >= rule.distance[0] - 1e-12 and distance.max() <= rule.distance[1]
    assert min(p.dx for p in pushes) >= 0.0, "pushed away from the robot side, never towards"
    turns = np.array([p.dyaw for p in pushes])
    assert np.all(np.abs(turns) <= math.radians(10.0) + 1e-12) and turns.std() > 0.02
    assert all(p.entity == "platform" for p in pushes)
    assert Push.from_dict(pushes[0].to_dict()) == pushes[0]


def test_a_push_draws_its_tick_uniformly_over_several_primitives() -> None:
    rule = PushRule("box", ("b", "c"), distance=(0.01, 0.01))
    drawn = [draw_push(rule, ("a", "b", "c"), (3, 2, 4), push_rng(0, i)) for i in range(600)]
    slots = {(p.primitive, p.tick) for p in drawn}
    assert slots == {(1, 0), (1, 1), (2, 0), (2, 1), (2, 2), (2, 3)}
    assert all(math.hypot(p.dx, p.dy) == pytest.approx(0.01) for p in drawn)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"primitives": ()}, "at least one primitive"),
        ({"distance": (0.05, 0.01)}, "distance range"),
        ({"distance": (-0.01, 0.01)}, "must be non-negative"),
        ({"turn": (0.1, -0.1)}, "turn range"),
    ],
)
def test_bad_push_rules_are_named(kwargs: dict, message: str) -> None:
    values = {"entity": "platform", "primitives": ("lift",), "distance": (0.01, 0.02)} | kwargs
    with pytest.raises(ValueError, match=message):
        PushRule(**values)


def test_unknown_primitives_and_tasks_without_pushes_are_named() -> None:
    rule = PushRule("platform", ("spin",), distance=(0.01, 0.02))
    with pytest.raises(ValueError, match="unknown primitive"):
        draw_push(rule, ("grasp", "lift"), (10, 12), push_rng(0, 0))
    with pytest.raises(ValueError, match="declares no pushes"):
        get_task("table_lift").draw_push(push_rng(0, 0))
    with pytest.raises(ValueError, match="has no object 'hammer'"):
        get_task("table_lift").object_body("hammer")


def test_apply_push_moves_and_turns_the_body(generator: DemoGenerator) -> None:
    scene, task = generator.scene, generator.task
    scene.rebuild()
    task.build(scene)
    task.setup(scene, task.sample_parameters(np.random.default_rng(0)))
    body = task.object_body("platform")
    before, orientation = scene.body_pose(body)
    apply_push(scene, body, Push(0, 0, "platform", 0.03, -0.02, 0.1))
    after, turned = scene.body_pose(body)
    np.testing.assert_allclose(after - before, [0.03, -0.02, 0.0], atol=1e-9)
    assert math.remainder(yaw_of(turned) - yaw_of(orientation) - 0.1, math.tau) == pytest.approx(
        0.0, abs=1e-9
    )


def test_the_expert_follows_a_push_of_the_platform(generator: DemoGenerator) -> None:
    lift = TableLiftWideTask.primitive_names.index("lift")
    push = Push(lift, 4, "platform", 0.05, 0.03, math.radians(8.0))
    still = generator.run(1, "val", 0, 0)
    pushed = generator.run(1, "val", 0, 0, push=push)
    at = sum(TableLiftWideTask.primitive_ticks[:lift]) + push.tick
    np.testing.assert_array_equal(pushed.states[:at], still.states[:at])
    moved = pushed.states[at:, PLATFORM][:, :2] - still.states[at:, PLATFORM][:, :2]
    np.testing.assert_allclose(moved, np.broadcast_to([0.05, 0.03], moved.shape), atol=1e-9)
    assert still.success, still.reason
    assert pushed.success, pushed.reason
    shift = pushed.states[-1, 14:16] - still.states[-1, 14:16]
    assert np.linalg.norm(shift - [0.05, 0.03]) < 0.02, "the table lands on the moved platform"
