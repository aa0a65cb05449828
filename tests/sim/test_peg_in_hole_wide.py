"""The wide peg-in-hole task: state layout with the meeting point, start rules, the expert at
wide headings and a drawn meeting point, pushes of table 1, configuration."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hdril.sim.episode import DemoGenerator
from hdril.sim.geometry import yaw_of
from hdril.sim.pushes import Push, push_rng
from hdril.sim.seeding import demo_rng
from hdril.sim.tasks import get_task, task_class
from hdril.sim.tasks.peg_in_hole import PegInHoleTask
from hdril.sim.tasks.peg_in_hole_wide import PegInHoleWideTask

TABLE1, TABLE2, MEETING = slice(14, 21), slice(21, 28), slice(28, 35)


@pytest.fixture(scope="module")
def generator() -> DemoGenerator:
    g = DemoGenerator("peg_in_hole_wide")
    yield g
    g.close()


def wide_start(generator: DemoGenerator, min_degrees: float) -> tuple[int, np.ndarray]:
    """The first val index whose two tables are both turned at least ``min_degrees``."""
    for index in range(400):
        parameters = generator.task.sample_parameters(demo_rng(3, "val", index, 0))
        if min(abs(math.degrees(parameters[4])), abs(math.degrees(parameters[5]))) >= min_degrees:
            return index, parameters
    raise AssertionError("no wide start among 400 draws")


def test_layout_appends_the_meeting_entity() -> None:
    names = PegInHoleWideTask.feature_names()
    assert PegInHoleWideTask.entity_names()[-3:] == ("table1", "table2", "meeting")
    assert len(names) == 35 and names[28] == "meeting.x" and names[-1] == "meeting.qw"
    assert PegInHoleWideTask.primitive_names == PegInHoleTask.primitive_names
    assert PegInHoleWideTask.parameter_names[-3:] == ("meet_dx", "meet_dy", "meet_yaw")
    assert task_class("peg_in_hole_wide").configs_name() == "peg_in_hole"


def test_starts_are_seeded_admissible_and_span_the_ranges() -> None:
    task = get_task("peg_in_hole_wide")
    cfg = task.config
    draws = np.stack([task.sample_parameters(demo_rng(0, "train", i, 0)) for i in range(400)])
    again = np.stack([task.sample_parameters(demo_rng(0, "train", i, 0)) for i in range(400)])
    np.testing.assert_array_equal(draws, again)
    assert all(task.admissible(p) for p in draws)
    yaws = np.degrees(draws[:, 4:6])
    assert yaws.min() < -45 and yaws.max() > 45 and np.all(np.abs(yaws) <= 60)
    for column, name in ((14, "meet_dx"), (15, "meet_dy"), (16, "meet_yaw")):
        low, high = getattr(cfg, name)
        assert low <= draws[:, column].min() < draws[:, column].max() <= high


def test_the_spots_turn_about_the_meeting_point() -> None:
    task = get_task("peg_in_hole_wide")
    half = task.config.canonical_xy()[1][1]
    parameters = np.zeros(17)
    (x1, y1), (x2, y2), heading = task.meeting_spots(parameters)
    assert ((x1, y1), (x2, y2)) == task.config.canonical_xy() and heading == 0.0
    parameters[14:17] = [0.03, -0.02, math.radians(15.0)]
    spot1, spot2 = (np.asarray(s) for s in task.meeting_spots(parameters)[:2])
    centre, heading = task.meeting_pose(parameters)
    np.testing.assert_allclose((spot1 + spot2) / 2, centre, atol=1e-12)
    np.testing.assert_allclose(centre, [task.config.canonical_x + 0.03, -0.02])
    np.testing.assert_allclose(np.linalg.norm(spot2 - spot1), 2 * half, atol=1e-12)
    axis = spot2 - spot1
    assert math.atan2(-axis[0], axis[1]) == pytest.approx(math.radians(15.0))


def test_the_rules_reject_what_they_name() -> None:
    task = get_task("peg_in_hole_wide")
    assert task.admissible(np.zeros(17))
    far = np.zeros(17)
    far[0] = 0.45  # table 1 at x 0.90: its handle out of the right arm's reach
    assert not task.admissible(far)
    crowded = np.zeros(17)
    crowded[3] = -0.10  # table 2 starts at y 0.14
    crowded[15] = 0.03  # and the meeting point moves table 1's spot towards it
    assert not task.admissible(crowded)
    with pytest.raises(ValueError, match="no start within reach"):
        get_task("peg_in_hole_wide", {"reach": (0.0, 0.2)}).sample_parameters(
            np.random.default_rng(0)
        )


@pytest.mark.parametrize(
    ("config", "message"),
    [
        ({"reach": (0.8, 0.3)}, "reach range"),
        ({"meet_yaw": (0.2, -0.2)}, "meet_yaw range"),
        ({"clearance": -0.01}, "clearance must be non-negative"),
        ({"start_dy": (0.1, -0.1)}, "start_dy range"),
    ],
)
def test_bad_config_is_named(config: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        get_task("peg_in_hole_wide", config)


def test_expert_joins_widely_turned_tables_at_the_drawn_meeting_point(
    generator: DemoGenerator,
) -> None:
    index, parameters = wide_start(generator, 35.0)
    episode = generator.run(3, "val", index, 0)
    np.testing.assert_array_equal(episode.parameters, parameters)
    assert episode.states.shape == (130, 35)
    assert episode.success, episode.reason
    centre, heading = generator.task.meeting_pose(parameters)
    meeting = episode.states[:, MEETING]
    np.testing.assert_allclose(meeting[:, :2], np.broadcast_to(centre, (130, 2)), atol=1e-9)
    assert abs(yaw_of(meeting[0, 3:]) - heading) < 1e-9
    for column, entity in ((4, TABLE1), (5, TABLE2)):
        assert abs(yaw_of(episode.states[0, entity][3:]) - parameters[column]) < math.radians(3)
    joined = (episode.states[-1, TABLE1][:2] + episode.states[-1, TABLE2][:2]) / 2
    assert np.linalg.norm(joined - centre) < 0.03, "the pair is joined at the meeting point"
    for entity in (TABLE1, TABLE2):
        turned = math.remainder(yaw_of(episode.states[-1, entity][3:]) - heading, math.tau)
        assert abs(turned) < math.radians(5.0), "lined up at the meeting heading"


def test_pushes_move_table1_away_from_table2_while_table2_is_positioned() -> None:
    task = get_task("peg_in_hole_wide")
    pushes = [task.draw_push(push_rng(2, i)) for i in range(300)]
    names = PegInHoleWideTask.primitive_names
    assert {names[p.primitive] for p in pushes} == {"t2_grasp", "t2_move", "t2_lower"}
    assert all(p.entity == "table1" for p in pushes)
    assert max(p.dy for p in pushes) < 0.0, "never towards table 2"
    distance = np.array([math.hypot(p.dx, p.dy) for p in pushes])
    assert distance.min() >= 0.03 - 1e-12 and distance.max() <= 0.06


def test_the_expert_grasps_table1_where_the_push_left_it(generator: DemoGenerator) -> None:
    move = PegInHoleWideTask.primitive_names.index("t2_move")
    push = Push(move, 3, "table1", -0.02, -0.04, math.radians(-8.0))
    still = generator.run(4, "val", 1, 0)
    pushed = generator.run(4, "val", 1, 0, push=push)
    at = sum(PegInHoleWideTask.primitive_ticks[:move]) + push.tick
    np.testing.assert_array_equal(pushed.states[:at], still.states[:at])
    moved = pushed.states[at, TABLE1][:2] - still.states[at, TABLE1][:2]
    np.testing.assert_allclose(moved, [-0.02, -0.04], atol=1e-3)
    assert still.success, still.reason
    assert pushed.success, pushed.reason
    grasp = PegInHoleWideTask.primitive_names.index("handles_grasp")
    closed = sum(PegInHoleWideTask.primitive_ticks[: grasp + 1]) - 1
    reach = pushed.states[closed, 0:2] - still.states[closed, 0:2]
    assert np.linalg.norm(reach - [-0.02, -0.04]) < 0.02, "the right hand follows table 1"


def test_nothing_collides_with_the_meeting_mark(generator: DemoGenerator) -> None:
    scene, task = generator.scene, generator.task
    scene.rebuild()
    task.build(scene)
    parameters = np.zeros(17)
    task.setup(scene, parameters)
    centre, _ = task.meeting_pose(parameters)
    position, orientation = scene.body_pose(task.table1)
    scene.place_body(task.table1, np.array([*centre, position[2]]), orientation)
    for _ in range(5):
        scene.step()
    assert not scene.client.getContactPoints(bodyA=task.meeting)
    assert scene.client.getContactPoints(bodyA=task.table1), "the table stands on the floor"
    np.testing.assert_allclose(scene.body_pose(task.meeting)[0], [*centre, 0.0005], atol=1e-12)
