"""The peg-in-hole simulator: state layout, script timing, determinism, expert success and the
geometric success test (peg tip inside the dock's slot, both tables lifted and upright)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from hdril.sim.episode import DemoGenerator, Episode
from hdril.sim.geometry import yaw_quaternion
from hdril.sim.tasks import get_task
from hdril.sim.tasks.base import Success
from hdril.sim.tasks.peg_in_hole import PegInHoleTask


@dataclass
class Outcome:
    """A demo and the geometric verdicts taken right after it, before the scene moves on."""

    episode: Episode
    peg_in_dock: bool
    insertion: float
    verdict: Success


def run_and_inspect(generator: DemoGenerator, index: int) -> Outcome:
    episode = generator.run(0, "train", index, 0)
    task, scene = generator.task, generator.scene
    assert isinstance(task, PegInHoleTask)
    return Outcome(
        episode, task.peg_in_dock(scene), task.insertion(scene), task.check_success(scene)
    )


@pytest.fixture(scope="module")
def generator() -> DemoGenerator:
    g = DemoGenerator("peg_in_hole")
    yield g
    g.close()


@pytest.fixture(scope="module")
def outcome(generator: DemoGenerator) -> Outcome:
    return run_and_inspect(generator, 0)


def test_layout_is_28_features_grippers_then_two_tables(outcome: Outcome) -> None:
    episode = outcome.episode
    names = PegInHoleTask.feature_names()
    assert episode.states.shape == (130, 28) == (PegInHoleTask.num_ticks(), len(names))
    assert names[0] == "right_gripper.x" and names[7] == "left_gripper.x"
    assert names[14] == "table1.x" and names[21] == "table2.x" and names[-1] == "table2.qw"
    quats = episode.states.reshape(130, 4, 7)[..., 3:]
    np.testing.assert_allclose(np.linalg.norm(quats, axis=-1), 1.0, atol=1e-6)
    assert episode.joint_positions.shape == (130, 2, 9)
    assert episode.ik_targets.shape == (130, 2, 7)
    assert len(episode.parameters) == len(PegInHoleTask.parameter_names)


def test_each_arm_stays_on_its_side_and_grippers_differ(outcome: Outcome) -> None:
    states = outcome.episode.states
    right, left = states[:, 0:7], states[:, 7:14]
    assert np.all(right[:, 1] < 0.0) and np.all(left[:, 1] > 0.0)
    assert np.abs(right - left).max() > 0.2
    # table 1 (peg) stays right of table 2 (dock) throughout
    assert np.all(states[:, 15] < states[:, 22])


def test_primitive_and_phase_ids_per_tick(outcome: Outcome) -> None:
    episode = outcome.episode
    assert len(PegInHoleTask.primitive_names) == 13
    assert len(set(PegInHoleTask.primitive_names)) == 13
    np.testing.assert_array_equal(episode.primitive, np.repeat(np.arange(13), 10))
    np.testing.assert_array_equal(episode.phase, np.repeat([0, 1, 2], [40, 40, 50]))
    assert PegInHoleTask.phase_names == (
        "table1_positioning",
        "table2_positioning",
        "connect_and_lift",
    )


def test_gripper_commands_follow_the_script(outcome: Outcome) -> None:
    closed = outcome.episode.gripper_closed
    right, left = closed[:, 0], closed[:, 1]
    assert right[10:27].all() and not left[:48].any(), "table 1 is positioned by the right arm"
    assert left[50:67].all() and not right[30:88].any(), "table 2 is positioned by the left arm"
    assert not right[:8].any() and not left[80:88].any(), "open while reaching"
    assert closed[90:].all(), "both hold their table from raise to lift"


def test_same_seed_gives_bit_identical_demo_whatever_ran_before(generator, outcome) -> None:
    generator.run(0, "train", 5, 0)
    again = generator.run(0, "train", 0, 0)
    other = DemoGenerator("peg_in_hole")
    try:
        fresh = other.run(0, "train", 0, 0)
    finally:
        other.close()
    for run in (again, fresh):
        np.testing.assert_array_equal(outcome.episode.states, run.states)
        np.testing.assert_array_equal(outcome.episode.joint_positions, run.joint_positions)
        np.testing.assert_array_equal(outcome.episode.parameters, run.parameters)


def test_different_seeds_give_different_demos(generator, outcome) -> None:
    a = outcome.episode
    b = generator.run(0, "train", 1, 0)
    c = generator.run(0, "test", 0, 0)
    for other in (b, c):
        assert not np.array_equal(a.parameters, other.parameters)
        assert np.abs(a.states - other.states).max() > 1e-3


def test_expert_succeeds_with_the_peg_in_the_dock(generator, outcome) -> None:
    outcomes = [outcome] + [run_and_inspect(generator, i) for i in range(1, 8)]
    successes = [o for o in outcomes if o.episode.success]
    assert len(successes) >= 7, [o.episode.reason for o in outcomes if not o.episode.success]
    for o in successes:
        assert o.verdict.ok and o.peg_in_dock
        assert o.insertion >= generator.task.config.success_min_insertion
    # lifted together: both tables end well above their resting height
    final = outcome.episode.states[-1]
    rest = generator.task.config.peg_table.rest_height
    assert final[16] > rest + 0.05 and final[23] > rest + 0.05


def test_misaligned_connect_misses_the_dock_and_fails() -> None:
    # table 1's connect goal 4 cm sideways: the peg passes beside the dock
    g = DemoGenerator("peg_in_hole", {"connect_offset_x": 0.04})
    try:
        missed = run_and_inspect(g, 0)
    finally:
        g.close()
    assert not missed.peg_in_dock
    assert not missed.verdict.ok and "peg not in the dock" in missed.verdict.reason
    assert not missed.episode.success


def test_success_check_needs_lifted_upright_tables(generator) -> None:
    scene, task = generator.scene, generator.task
    result = run_and_inspect(generator, 0)
    assert result.verdict.ok, result.verdict.reason
    (p1, q1), (p2, q2) = scene.body_pose(task.table1), scene.body_pose(task.table2)
    # the joined pair set back down on the floor: the peg is in, but nothing is lifted
    down = np.array([0.0, 0.0, task.config.peg_table.rest_height - p1[2]])
    scene.place_body(task.table1, p1 + down, q1)
    scene.place_body(task.table2, p2 + down, q2)
    assert task.peg_in_dock(scene)
    verdict = task.check_success(scene)
    assert not verdict.ok and "above the floor" in verdict.reason
    # lifted but table 2 tipped
    scene.place_body(task.table1, p1, q1)
    scene.place_body(task.table2, p2, np.array([np.sin(0.2), 0.0, 0.0, np.cos(0.2)]))
    verdict = task.check_success(scene)
    assert not verdict.ok and "tilted" in verdict.reason
    # upright and lifted but pulled apart: the peg is out of the slot
    scene.place_body(task.table2, p2 + np.array([0.0, 0.06, 0.0]), yaw_quaternion(0.0))
    assert not task.peg_in_dock(scene) and task.insertion(scene) < 0.0
    assert not task.check_success(scene).ok


def test_start_offsets_span_10_cm_each_way(generator) -> None:
    cfg = generator.task.config
    assert cfg.start_dx == (-0.10, 0.10) and cfg.start_dy == (-0.10, 0.10)
    assert PegInHoleTask.parameter_names[:4] == (
        "t1_start_dx",
        "t1_start_dy",
        "t2_start_dx",
        "t2_start_dy",
    )
    rng = np.random.default_rng(0)
    samples = np.stack([generator.task.sample_parameters(rng) for _ in range(500)])
    assert samples[:, :4].min() >= -0.10 and samples[:, :4].max() <= 0.10
    assert (samples[:, :4].max(axis=0) - samples[:, :4].min(axis=0) > 0.18).all()


def test_bad_configuration_is_named() -> None:
    with pytest.raises(ValueError, match="start_dy range"):
        get_task("peg_in_hole", {"start_dy": [0.1, -0.1]})
    with pytest.raises(ValueError, match="insertion_depth"):
        get_task("peg_in_hole", {"insertion_depth": 0.08})
    with pytest.raises(ValueError, match="start regions"):
        get_task("peg_in_hole", {"table2_start_xy": [0.45, 0.10]})
    with pytest.raises(ValueError, match="lift_hieght"):
        get_task("peg_in_hole", {"lift_hieght": 0.2})
