"""The tasks' declared gripper schedules: what the scripted expert commands, per primitive."""

from __future__ import annotations

import numpy as np
import pytest

from hdril.sim.tasks import TASKS, get_task
from hdril.sim.tasks.base import HOLD, OPEN, close_at_end, release_at_end


@pytest.mark.parametrize("name", sorted(TASKS))
def test_every_task_declares_one_pair_per_primitive(name: str) -> None:
    task = get_task(name)
    assert len(task.gripper_schedule) == len(task.primitive_names)
    lengths = [task.sequence_ticks(s) for s in range(len(task.sequences()))]
    for sequence, ticks in enumerate(lengths):
        assert task.tick_gripper_closed(sequence).shape == (ticks, 2)
    assert max(lengths) == task.num_ticks()


@pytest.mark.parametrize("fixture", ["table_lift_demos", "peg_demos"])
def test_schedule_matches_the_recorded_close_commands(fixture: str, request) -> None:
    demos = request.getfixturevalue(fixture)
    task = get_task(demos.meta.task, demos.meta.generator_config["task_config"])
    expected = task.tick_gripper_closed()
    assert expected.any() and not expected.all()
    np.testing.assert_array_equal(
        demos.arrays.gripper_closed, np.broadcast_to(expected, demos.arrays.gripper_closed.shape)
    )


def test_schedule_follows_the_configured_release_ticks() -> None:
    task = get_task("table_lift", {"release_ticks": 5})
    place = task.primitive_names.index("place")
    closed = [task.gripper_closed(place, tick)[0] for tick in range(12)]
    assert closed == [True] * 7 + [False] * 5


def test_actions_keep_the_last_state_past_the_declared_length() -> None:
    # a model may run a primitive longer than the expert did
    assert [close_at_end(2).closed(t, 4, 2) for t in range(7)] == [0, 0, 1, 1, 1, 1, 1]
    assert [release_at_end(1).closed(t, 3, 1) for t in range(5)] == [1, 1, 0, 0, 0]
    assert not OPEN.closed(9, 3, 0) and HOLD.closed(0, 3, 0)


def test_a_misnamed_config_field_is_named() -> None:
    task = get_task("table_lift")
    with pytest.raises(ValueError, match="no task-config field 'release_tiks'"):
        release_at_end("release_tiks").resolve(task.config)
