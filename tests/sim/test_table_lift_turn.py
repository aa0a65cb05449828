"""The turn-first table lift: its two primitive orders, the rule choosing between them, the
expert's turn, and the start rules along the turn."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hdril.sim.episode import DemoGenerator
from hdril.sim.geometry import yaw_of
from hdril.sim.seeding import demo_rng
from hdril.sim.tasks import get_task
from hdril.sim.tasks.table_lift_turn import TURN_CHECKS, TableLiftTurnTask
from hdril.sim.tasks.table_lift_wide import TableLiftWideTask

TABLE_YAW = slice(14 + 3, 14 + 7)  # the table's quaternion in the state


@pytest.fixture(scope="module")
def generator() -> DemoGenerator:
    g = DemoGenerator("table_lift_turn")
    yield g
    g.close()


def start_where(generator: DemoGenerator, turned: bool) -> int:
    """The first val index whose start the expert turns (or does not turn)."""
    for index in range(200):
        parameters = generator.task.sample_parameters(demo_rng(3, "val", index, 0))
        if generator.task.turns(float(parameters[2])) == turned:
            return index
    raise AssertionError("no such start among 200 draws")


def test_two_declared_orders_and_their_layouts() -> None:
    task = TableLiftTurnTask
    assert task.sequences() == ((0, 2, 3, 4, 5, 6), (0, 1, 2, 3, 4, 5, 6))
    assert (task.sequence_ticks(0), task.sequence_ticks(1), task.num_ticks()) == (70, 82, 82)
    turned = task.tick_primitives(1)
    assert turned.shape == (82,) and set(turned[10:22]) == {1} and turned[22] == 2
    straight = task.tick_primitives(0)
    assert straight.shape == (70,) and 1 not in straight and straight[10] == 2
    assert task.feature_names() == TableLiftWideTask.feature_names()
    wide = get_task("table_lift_wide").tick_gripper_closed()
    schedule = get_task("table_lift_turn").tick_gripper_closed(1)
    # the turn holds both handles: the wide schedule with 12 closed ticks after the grasp
    held = np.ones((12, 2))
    np.testing.assert_array_equal(schedule, np.concatenate([wide[:10], held, wide[10:]]))
    np.testing.assert_array_equal(get_task("table_lift_turn").tick_gripper_closed(0), wide)


def test_the_rule_picks_the_turn_past_the_threshold() -> None:
    task = get_task("table_lift_turn")
    above = math.radians(20.0)
    for yaw, expected in ((0.0, 0), (above - 0.01, 0), (above + 0.01, 1), (-above - 0.01, 1)):
        parameters = np.zeros(len(task.parameter_names))
        parameters[2] = yaw
        assert task.sequence_for(parameters) == expected, math.degrees(yaw)
    stricter = get_task("table_lift_turn", {"turn_above": math.radians(50.0)})
    parameters[2] = math.radians(40.0)
    assert stricter.sequence_for(parameters) == 0


def test_starts_stay_reachable_and_clear_over_the_turn_and_both_orders_occur() -> None:
    task = get_task("table_lift_turn")
    draws = np.stack([task.sample_parameters(demo_rng(0, "train", i, 0)) for i in range(300)])
    turned = [p for p in draws if task.turns(float(p[2]))]
    assert 0.3 < len(turned) / len(draws) < 0.6
    for p in turned:
        for heading in np.linspace(p[2], 0.0, TURN_CHECKS):
            assert task.reachable(p[0], p[1], float(heading))
            q = p.copy()
            q[2] = heading
            assert task.clear_of_platform(q)


def test_the_expert_turns_first_only_when_the_rule_says(generator: DemoGenerator) -> None:
    turned = generator.run(3, "val", start_where(generator, True), 0)
    assert turned.success, turned.reason
    assert turned.sequence == 1 and turned.states.shape[0] == 82
    np.testing.assert_array_equal(turned.primitive, TableLiftTurnTask.tick_primitives(1))
    start_yaw = yaw_of(turned.states[9, TABLE_YAW])
    after_turn = yaw_of(turned.states[21, TABLE_YAW])
    assert abs(math.degrees(start_yaw)) > 20.0
    assert abs(math.degrees(after_turn)) < 5.0, "the turn ends near heading 0"
    moved = np.linalg.norm(turned.states[21, 14:16] - turned.states[9, 14:16])
    assert moved < 0.03, "the turn is in place; move does the travel"

    straight = generator.run(3, "val", start_where(generator, False), 0)
    assert straight.success, straight.reason
    assert straight.sequence == 0 and straight.states.shape[0] == 70
    np.testing.assert_array_equal(straight.primitive, TableLiftTurnTask.tick_primitives(0))


def test_bad_threshold_is_named() -> None:
    with pytest.raises(ValueError, match="turn_above"):
        get_task("table_lift_turn", {"turn_above": -0.1})
