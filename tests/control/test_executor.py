"""Closed-loop execution: the expert reproduced, success and failure, stepwise runs, errors."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from hdril.control import Tracking, TrajectoryExecutor, check_targets
from hdril.errors import HdrilError
from hdril.sim.render import Camera
from hdril.sim.tasks import get_task


def commands_as_targets(demo: dict[str, np.ndarray]) -> np.ndarray:
    """The expert's own IK commands, laid out as a (T, F) state trajectory."""
    targets = np.zeros_like(demo["states"])
    targets[:, :14] = demo["ik_targets"].reshape(len(targets), 14)
    return targets


@pytest.fixture(scope="module")
def table_lift(table_lift_demos):
    executor = TrajectoryExecutor.from_meta(table_lift_demos.meta)
    yield executor
    executor.close()


@pytest.fixture(scope="module")
def peg(peg_demos):
    executor = TrajectoryExecutor.from_meta(peg_demos.meta)
    yield executor
    executor.close()


@pytest.mark.parametrize("fixture", ["table_lift_demos", "peg_demos"])
def test_the_expert_commands_reproduce_the_demo_bit_for_bit(fixture: str, request) -> None:
    """Same commands, same schedule, same grasps: the executor's tick is the expert's tick."""
    demos = request.getfixturevalue(fixture)
    demo = demos.arrays.demo(0)
    exact = Tracking(compensate=False, ik_iterations=None)  # the expert's IK, nothing added
    with TrajectoryExecutor.from_meta(demos.meta, tracking=exact) as ex:
        result = ex.execute(demo["parameters"], commands_as_targets(demo), demo["primitive"])
    assert result.success, result.reason
    np.testing.assert_array_equal(result.states, demo["states"])


def test_the_recorded_table_lift_trajectories_succeed(table_lift, table_lift_demos) -> None:
    arrays = table_lift_demos.arrays
    for k in range(4):
        result = table_lift.execute(arrays.parameters[k], arrays.states[k], arrays.primitive[k])
        assert result.success, f"demo {k}: {result.reason}"
        assert result.states.shape == arrays.states[k].shape
        error = np.linalg.norm(result.states[:, :3] - arrays.states[k][:, :3], axis=1)
        assert np.median(error) < 0.01


def test_the_recorded_peg_in_hole_trajectories_mostly_succeed(peg, peg_demos) -> None:
    # measured ~86 % over 120 demos (peg tolerances are millimetres, and a replay cannot see
    # where the tables really are); of these three, demo 1 is a known miss
    arrays = peg_demos.arrays
    results = [
        peg.execute(arrays.parameters[k], arrays.states[k], arrays.primitive[k]) for k in range(3)
    ]
    assert sum(r.success for r in results) >= 2, [r.reason for r in results]


def test_without_compensation_the_lag_adds_up(table_lift, table_lift_demos) -> None:
    arrays = table_lift_demos.arrays
    with TrajectoryExecutor.from_meta(
        table_lift_demos.meta, tracking=Tracking(compensate=False)
    ) as plain:
        raw = plain.execute(arrays.parameters[0], arrays.states[0], arrays.primitive[0]).states
    tracked = table_lift.execute(arrays.parameters[0], arrays.states[0], arrays.primitive[0])
    grippers = np.r_[0:3, 7:10]

    def error(states: np.ndarray) -> float:
        return float(np.abs(states[:, grippers] - arrays.states[0][:, grippers]).mean())

    assert error(tracked.states) < 0.6 * error(raw)


def test_opening_the_grippers_mid_lift_drops_the_table(table_lift, table_lift_demos) -> None:
    arrays = table_lift_demos.arrays
    names = table_lift_demos.meta.primitive_names
    primitives = arrays.primitive[0].copy()
    lift_start = int(np.argmax(primitives == names.index("lift")))
    primitives[lift_start + 6 :] = names.index("retract")  # open from the middle of the lift on
    result = table_lift.execute(arrays.parameters[0], arrays.states[0], primitives)
    assert not result.success
    dropped = result.states[lift_start + 8 :, 16]  # table z after the release
    assert dropped.max() < arrays.states[0][lift_start + 8 :, 16].max() - 0.03


def test_targets_that_never_grasp_fail(table_lift, table_lift_demos) -> None:
    arrays = table_lift_demos.arrays
    hover = np.repeat(arrays.states[0][:1], len(arrays.states[0]), axis=0)
    result = table_lift.execute(arrays.parameters[0], hover, arrays.primitive[0])
    assert not result.success
    assert "platform" in result.reason or "height" in result.reason


def test_segments_give_the_same_result_as_one_execution(table_lift, table_lift_demos) -> None:
    arrays = table_lift_demos.arrays
    whole = table_lift.execute(arrays.parameters[1], arrays.states[1], arrays.primitive[1])
    table_lift.reset(arrays.parameters[1])
    pieces = []
    for start, stop in ((0, 7), (7, 8), (8, 33), (33, 70)):  # cuts inside primitives too
        pieces.append(table_lift.run(arrays.states[1][start:stop], arrays.primitive[1][start:stop]))
    np.testing.assert_array_equal(np.concatenate(pieces), whole.states)
    np.testing.assert_array_equal(table_lift.states, whole.states)
    assert table_lift.outcome().ok == whole.success


def test_non_unit_quaternions_are_normalised(table_lift_demos) -> None:
    task = get_task("table_lift")
    states = table_lift_demos.arrays.states[0].copy()
    primitives = table_lift_demos.arrays.primitive[0]
    twice, four = states.copy(), states.copy()
    for column in (3, 10):
        twice[:, column : column + 4] *= 2.0
        four[:, column : column + 4] *= 4.0
    _, orientations = check_targets(task, twice, primitives)
    np.testing.assert_allclose(np.linalg.norm(orientations, axis=2), 1.0, atol=1e-12)
    np.testing.assert_array_equal(orientations, check_targets(task, four, primitives)[1])


def test_bad_targets_are_named(table_lift, table_lift_demos) -> None:
    arrays = table_lift_demos.arrays
    states, primitives = arrays.states[0].copy(), arrays.primitive[0]
    table_lift.reset(arrays.parameters[0])
    states[12, 8] = np.nan
    with pytest.raises(HdrilError, match=r"not finite.*tick 12, left arm"):
        table_lift.run(states, primitives)
    states[12, 8] = np.inf
    with pytest.raises(HdrilError, match="not finite"):
        table_lift.execute(arrays.parameters[0], states, primitives)
    with pytest.raises(HdrilError, match=r"shape \(ticks, 21\)"):
        table_lift.run(arrays.states[0][:, :14], primitives)
    with pytest.raises(HdrilError, match="one id per target tick"):
        table_lift.run(arrays.states[0], primitives[:-1])
    bad = primitives.copy()
    bad[3] = 6
    with pytest.raises(HdrilError, match="primitive id 6 at tick 3"):
        table_lift.run(arrays.states[0], bad)
    zero = arrays.states[0].copy()
    zero[5, 3:7] = 0.0
    with pytest.raises(HdrilError, match="right arm at tick 5 is zero"):
        table_lift.run(zero, primitives)
    with pytest.raises(HdrilError, match=r"parameters must have shape \(7,\)"):
        table_lift.reset(arrays.parameters[0][:3])


def test_run_before_reset_is_an_error(table_lift_demos) -> None:
    arrays = table_lift_demos.arrays
    with TrajectoryExecutor("table_lift") as fresh, pytest.raises(HdrilError, match="reset"):
        fresh.run(arrays.states[0][:2], arrays.primitive[0][:2])


def test_the_simulator_config_comes_from_the_dataset(table_lift, peg) -> None:
    assert peg.scene.physics.time_step == 0.02 and peg.scene.physics.substeps == 5
    assert table_lift.scene.physics.substeps == 10
    with pytest.raises(HdrilError, match="no 'task' entry"):
        TrajectoryExecutor.from_config({})
    with pytest.raises(HdrilError, match="lift_hieght"):
        TrajectoryExecutor.from_config({"task": "table_lift", "task_config": {"lift_hieght": 1}})
    with pytest.raises(HdrilError, match="unknown task 'stack'"):
        TrajectoryExecutor("stack")
    with pytest.raises(HdrilError, match=r"bad rig configuration: .*ik_iterations"):
        TrajectoryExecutor("table_lift_wide", rig={"ik_iterations": 0})


def test_rendering_gives_one_frame_per_tick(table_lift_demos) -> None:
    arrays = table_lift_demos.arrays
    camera = Camera(width=32, height=24)
    with TrajectoryExecutor.from_meta(table_lift_demos.meta, render=True, camera=camera) as ex:
        ex.reset(arrays.parameters[0])
        ex.run(arrays.states[0][:3], arrays.primitive[0][:3])
        assert len(ex.frames) == 3 and ex.frames[0].shape == (24, 32, 3)
        assert ex.frames[0].dtype == np.uint8 and ex.frames[0].std() > 0


def test_the_control_layer_does_not_import_torch() -> None:
    code = "import sys, hdril.control; print('torch' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


@pytest.fixture(scope="module")
def wide_demos(tmp_path_factory: pytest.TempPathFactory):
    from tests.conftest import make_dataset

    path = make_dataset(tmp_path_factory.mktemp("wide") / "test.h5", "table_lift_wide", "test", 2)
    from hdril.data.reader import DemoDataset

    dataset = DemoDataset(path)
    return dataset.meta, dataset.load()


def test_a_push_moves_the_object_at_its_tick_once_and_only_then(wide_demos) -> None:
    from hdril.sim.pushes import Push

    meta, arrays = wide_demos
    lift = list(meta.primitive_names).index("lift")
    push = Push(lift, 3, "platform", 0.06, 0.0, 0.0)
    at = sum(meta.primitive_ticks[:lift]) + push.tick
    with TrajectoryExecutor.from_meta(meta) as ex:
        plain = ex.execute(arrays.parameters[0], arrays.states[0], arrays.primitive[0])
        assert not ex.pushed
        pushed = ex.execute(arrays.parameters[0], arrays.states[0], arrays.primitive[0], push)
        assert ex.pushed
        again = ex.execute(arrays.parameters[0], arrays.states[0], arrays.primitive[0])
        assert not ex.pushed, "a reset clears the push"
        with pytest.raises(HdrilError, match="no object 'lamp'"):
            ex.reset(arrays.parameters[0], Push(lift, 0, "lamp", 0.0, 0.0, 0.0))
        with pytest.raises(HdrilError, match="primitive 9"):
            ex.reset(arrays.parameters[0], Push(9, 0, "platform", 0.0, 0.0, 0.0))
    np.testing.assert_array_equal(again.states, plain.states)
    platform_x = 21
    np.testing.assert_array_equal(pushed.states[:at], plain.states[:at])
    shift = pushed.states[at:, platform_x] - plain.states[at:, platform_x]
    np.testing.assert_allclose(shift, 0.06, atol=1e-9)
    assert plain.success, plain.reason
    assert not pushed.success, "replaying the recorded demo puts the table where it used to be"
