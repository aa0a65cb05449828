"""The wide table-lift task: state layout with the platform, start rules, expert, configuration."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hdril.data.generate import GeneratorSpec
from hdril.sim.episode import DemoGenerator
from hdril.sim.geometry import yaw_of
from hdril.sim.scene import RigConfig
from hdril.sim.seeding import demo_rng
from hdril.sim.tasks import get_task, task_class
from hdril.sim.tasks.table_lift import TableLiftTask
from hdril.sim.tasks.table_lift_wide import TableLiftWideTask


@pytest.fixture(scope="module")
def generator() -> DemoGenerator:
    g = DemoGenerator("table_lift_wide")
    yield g
    g.close()


def wide_start(generator: DemoGenerator, min_degrees: float) -> tuple[int, np.ndarray]:
    """The first val index whose drawn heading is at least ``min_degrees`` away from zero."""
    for index in range(200):
        parameters = generator.task.sample_parameters(demo_rng(3, "val", index, 0))
        if abs(math.degrees(parameters[2])) >= min_degrees:
            return index, parameters
    raise AssertionError("no wide start among 200 draws")


def test_layout_appends_the_platform_entity() -> None:
    names = TableLiftWideTask.feature_names()
    assert TableLiftWideTask.entity_names()[-2:] == ("table", "platform")
    assert len(names) == 28 and names[21] == "platform.x" and names[-1] == "platform.qw"
    assert TableLiftWideTask.primitive_names == TableLiftTask.primitive_names
    assert TableLiftWideTask.parameter_names[-3:] == ("platform_dx", "platform_dy", "platform_yaw")
    assert task_class("table_lift_wide").configs_name() == "table_lift"
    assert TableLiftTask.configs_name() == "table_lift"


def test_starts_are_seeded_reachable_clear_and_span_the_heading_range() -> None:
    task = get_task("table_lift_wide")
    cfg = task.config
    draws = np.stack([task.sample_parameters(demo_rng(0, "train", i, 0)) for i in range(400)])
    again = np.stack([task.sample_parameters(demo_rng(0, "train", i, 0)) for i in range(400)])
    np.testing.assert_array_equal(draws, again)
    assert all(task.reachable(*p[:3]) and task.clear_of_platform(p) for p in draws)
    yaw = np.degrees(draws[:, 2])
    assert yaw.min() < -45 and yaw.max() > 45 and np.all(np.abs(yaw) <= 60)
    assert np.all((draws[:, 0] >= cfg.start_dx[0]) & (draws[:, 0] <= cfg.start_dx[1]))
    for column, name in ((7, "platform_dx"), (8, "platform_dy"), (9, "platform_yaw")):
        low, high = getattr(cfg, name)
        assert low <= draws[:, column].min() < draws[:, column].max() <= high


def test_handles_turn_with_the_heading_non_linearly() -> None:
    task = get_task("table_lift_wide")
    y = task.config.table.handle_offsets[1][1]
    for yaw in (0.0, math.radians(30.0), math.radians(60.0)):
        handles = task.handle_positions(0.0, 0.0, yaw)
        centre = np.asarray(task.config.canonical_xy)
        np.testing.assert_allclose(handles[1] - centre, [-y * math.sin(yaw), y * math.cos(yaw)])
        np.testing.assert_allclose(handles[0] - centre, [y * math.sin(yaw), -y * math.cos(yaw)])


def test_reach_and_platform_rules_reject_what_they_name() -> None:
    task = get_task("table_lift_wide")
    assert not task.reachable(0.45, 0.0, 0.0), "a table 85 cm out is beyond both arms"
    on_platform = np.zeros(10)
    on_platform[0] = task.config.platform.center_xy[0] - task.config.canonical_xy[0]
    assert not task.clear_of_platform(on_platform)
    at_canonical = np.zeros(10)
    assert task.clear_of_platform(at_canonical)
    far = get_task("table_lift_wide", {"start_dx": (0.5, 0.6)})
    with pytest.raises(ValueError, match="no start within reach"):
        far.sample_parameters(np.random.default_rng(0))


@pytest.mark.parametrize(
    ("config", "message"),
    [
        ({"reach": (0.8, 0.3)}, "reach range"),
        ({"platform_yaw": (0.2, -0.2)}, "platform_yaw range"),
        ({"platform_clearance": -0.01}, "platform_clearance must be non-negative"),
    ],
)
def test_bad_config_is_named(config: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        get_task("table_lift_wide", config)


def test_the_task_raises_the_ik_iterations_and_the_faithful_one_does_not() -> None:
    assert TableLiftWideTask.rig().ik_iterations == 40
    assert TableLiftTask.rig().ik_iterations == 20
    assert TableLiftWideTask.rig({"ik_iterations": 7}).ik_iterations == 7
    resolved = GeneratorSpec("table_lift_wide").resolved()
    assert resolved["rig"]["ik_iterations"] == 40


def test_the_reach_rule_reads_the_rig_the_demos_are_made_with() -> None:
    back = RigConfig(arm_x=-0.25, ik_iterations=40)
    moved = get_task("table_lift_wide", rig=back)
    default = get_task("table_lift_wide")
    assert moved.rig_config is back and default.rig_config == TableLiftWideTask.rig()
    draws = [moved.sample_parameters(demo_rng(0, "train", i, 0)) for i in range(100)]
    usual = [default.sample_parameters(demo_rng(0, "train", i, 0)) for i in range(100)]
    assert all(moved.reachable(*p[:3]) for p in draws)
    assert any(not moved.reachable(*p[:3]) for p in usual), "arms 25 cm back reach less"
    generator = DemoGenerator("table_lift_wide", rig=back)
    try:
        assert generator.task.rig_config is back and generator.scene.rig is back
    finally:
        generator.close()


def test_expert_lifts_a_widely_turned_table_onto_the_drawn_platform(
    generator: DemoGenerator,
) -> None:
    index, parameters = wide_start(generator, 40.0)
    episode = generator.run(3, "val", index, 0)
    np.testing.assert_array_equal(episode.parameters, parameters)
    assert episode.states.shape == (70, 28)
    assert episode.success, episode.reason
    centre, platform_yaw = generator.task.platform_pose(parameters)
    platform = episode.states[:, 21:28]
    np.testing.assert_allclose(platform[:, :2], np.broadcast_to(centre, (70, 2)), atol=1e-9)
    assert abs(yaw_of(platform[0, 3:]) - platform_yaw) < 1e-9
    start_yaw = yaw_of(episode.states[0, 17:21])
    assert abs(start_yaw - parameters[2]) < math.radians(3.0)
    final = episode.states[-1, 14:16]
    assert np.linalg.norm(final - centre) < 0.03, "the table ends on the drawn platform"
