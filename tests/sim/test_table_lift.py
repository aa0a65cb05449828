"""The table-lift simulator: layout of the recorded state, determinism, expert success, checks."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from hdril.sim.episode import DemoGenerator, read_state
from hdril.sim.geometry import yaw_quaternion
from hdril.sim.scene import LEFT, RIGHT, PhysicsConfig, RigConfig
from hdril.sim.tasks import get_task, task_class
from hdril.sim.tasks.table_lift import TableLiftTask


@pytest.fixture(scope="module")
def generator() -> DemoGenerator:
    g = DemoGenerator("table_lift")
    yield g
    g.close()


@pytest.fixture(scope="module")
def episode(generator: DemoGenerator):
    return generator.run(0, "train", 0, 0)


def test_layout_is_21_features_in_right_left_table_order(episode) -> None:
    names = TableLiftTask.feature_names()
    assert episode.states.shape == (70, 21) == (TableLiftTask.num_ticks(), len(names))
    assert names[:7] == tuple(f"right_gripper.{c}" for c in ("x", "y", "z", "qx", "qy", "qz", "qw"))
    assert names[7] == "left_gripper.x" and names[14] == "table.x" and names[-1] == "table.qw"
    quats = episode.states.reshape(70, 3, 7)[..., 3:]
    np.testing.assert_allclose(np.linalg.norm(quats, axis=-1), 1.0, atol=1e-6)
    assert episode.joint_positions.shape == (70, 2, 9)
    assert episode.ik_targets.shape == (70, 2, 7)
    assert episode.gripper_closed.shape == (70, 2)


def test_each_gripper_pose_is_read_from_its_own_link(generator: DemoGenerator) -> None:
    scene, task = generator.scene, generator.task
    scene.rebuild()
    task.build(scene)
    task.setup(scene, task.sample_parameters(np.random.default_rng(1)))
    # put the arms in visibly different configurations
    scene.client.resetJointState(scene.arms[LEFT].body, 6, 0.3)
    scene.client.resetJointState(scene.arms[RIGHT].body, 0, -0.4)
    row = read_state(scene, task, task.reference_orientations)
    for arm, offset in ((RIGHT, 0), (LEFT, 7)):
        position, orientation = scene.arms[arm].grasp_pose()
        np.testing.assert_allclose(row[offset : offset + 3], position)
        assert abs(abs(np.dot(row[offset + 3 : offset + 7], orientation)) - 1.0) < 1e-6
    assert not np.allclose(row[3:7], row[10:14]), "left quaternion must not copy the right's"


def test_left_and_right_gripper_trajectories_differ(episode) -> None:
    right, left = episode.states[:, 0:7], episode.states[:, 7:14]
    assert np.all(right[:, 1] < 0.0) and np.all(left[:, 1] > 0.0)
    assert np.abs(right - left).max() > 0.2


def test_primitive_ids_and_gripper_commands_follow_the_script(episode) -> None:
    expected = np.repeat(np.arange(6), [10, 12, 12, 12, 12, 12])
    np.testing.assert_array_equal(episode.primitive, expected)
    closed = episode.gripper_closed
    move_to_place = slice(10, 58 - 3)  # held from move until the release ticks of place
    assert closed[move_to_place].all()
    assert not closed[:8].any(), "grippers open while reaching"
    assert not closed[58:].any(), "grippers open while retracting"


def test_same_seed_gives_bit_identical_demo_whatever_ran_before(generator) -> None:
    first = generator.run(7, "train", 3, 0)
    generator.run(7, "train", 4, 0)
    again = generator.run(7, "train", 3, 0)
    other = DemoGenerator("table_lift")
    try:
        fresh = other.run(7, "train", 3, 0)
    finally:
        other.close()
    for a, b in ((first, again), (first, fresh)):
        np.testing.assert_array_equal(a.states, b.states)
        np.testing.assert_array_equal(a.joint_positions, b.joint_positions)
        np.testing.assert_array_equal(a.parameters, b.parameters)


def test_different_seeds_give_different_demos(generator) -> None:
    a = generator.run(0, "train", 1, 0)
    b = generator.run(0, "train", 2, 0)
    c = generator.run(0, "test", 1, 0)
    d = generator.run(0, "train", 1, 1)
    for other in (b, c, d):
        assert not np.array_equal(a.parameters, other.parameters)
        assert np.abs(a.states - other.states).max() > 1e-3


def test_expert_succeeds_on_random_starts(generator) -> None:
    outcomes = [generator.run(11, "train", i, 0) for i in range(20)]
    successes = sum(e.success for e in outcomes)
    assert successes >= 19, [e.reason for e in outcomes if not e.success]


@pytest.mark.slow
def test_expert_success_rate_at_least_95_percent_over_200_starts(generator) -> None:
    successes = sum(generator.run(12, "train", i, 0).success for i in range(200))
    assert successes >= 190


def test_start_region_is_the_papers_20_by_60_cm(generator) -> None:
    cfg = generator.task.config
    assert cfg.start_dx[1] - cfg.start_dx[0] == pytest.approx(0.20)
    assert cfg.start_dy[1] - cfg.start_dy[0] == pytest.approx(0.60)
    rng = np.random.default_rng(0)
    samples = np.stack([generator.task.sample_parameters(rng) for _ in range(500)])
    assert samples[:, 0].min() >= cfg.start_dx[0] and samples[:, 0].max() <= cfg.start_dx[1]
    assert samples[:, 1].min() >= cfg.start_dy[0] and samples[:, 1].max() <= cfg.start_dy[1]
    assert samples[:, 1].max() - samples[:, 1].min() > 0.5  # the whole region gets used


def test_success_check_tracks_the_table_not_the_clock(generator) -> None:
    scene, task = generator.scene, generator.task
    result = generator.run(0, "train", 0, 0)
    assert result.success, result.reason
    assert task.check_success(scene).ok
    position, orientation = scene.body_pose(task.table)
    cfg = task.config
    # dropped next to the platform
    scene.place_body(task.table, np.array([0.40, 0.0, cfg.table.rest_height]), orientation)
    verdict = task.check_success(scene)
    assert not verdict.ok and "off the platform" in verdict.reason
    # on the platform but tipped over
    tipped = np.array([np.sin(0.3), 0.0, 0.0, np.cos(0.3)])
    scene.place_body(task.table, position, tipped)
    verdict = task.check_success(scene)
    assert not verdict.ok and "tilted" in verdict.reason
    # one pair of legs hanging over the platform's edge
    edge = position + np.array([0.0, cfg.platform.half_extents[1], 0.0])
    scene.place_body(task.table, edge, yaw_quaternion(0.0))
    assert not task.check_success(scene).ok


def test_friction_grasp_mode_runs_and_is_recorded_as_such() -> None:
    generator = DemoGenerator("table_lift", rig=RigConfig(grasp_mode="friction"))
    try:
        episode = generator.run(0, "train", 0, 0)
        assert generator.scene.rig.grasp_mode.value == "friction"
        assert generator.scene.gripped_body(RIGHT) is None
    finally:
        generator.close()
    assert episode.states.shape == (70, 21)
    assert np.isfinite(episode.states).all()


def test_bad_task_configuration_is_named() -> None:
    with pytest.raises(ValueError, match="unknown task 'stack'"):
        task_class("stack")
    with pytest.raises(ValueError, match="lift_hieght"):
        get_task("table_lift", {"lift_hieght": 0.2})
    with pytest.raises(ValueError, match="grasp_mode 'glue'"):
        RigConfig(grasp_mode="glue")
    with pytest.raises(ValueError, match="start_dy range"):
        get_task("table_lift", {"start_dy": [0.3, -0.3]})
    with pytest.raises(ValueError, match="lift_height"):
        get_task("table_lift", {"lift_height": 0.05})
    with pytest.raises(ValueError, match="substeps must be at least 1"):
        PhysicsConfig(substeps=0)


def test_simulator_does_not_import_torch() -> None:
    code = "import sys, hdril.sim.episode, hdril.data.generate; print('torch' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
