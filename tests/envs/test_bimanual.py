"""The gymnasium environments: API, seeding, expert replay, truncation and bad actions."""

from __future__ import annotations

from pathlib import Path

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import hdril.envs
from hdril.data.reader import DemoDataset
from hdril.envs import ACTION_SIZE, BimanualEnv, action_names, actions_from_demo, make_action
from hdril.errors import HdrilError
from hdril.sim.tasks import task_class
from tests.conftest import make_dataset


@pytest.fixture(scope="module")
def env() -> BimanualEnv:
    env = BimanualEnv("table_lift")
    yield env
    env.close()


@pytest.fixture(scope="module")
def peg_test(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return make_dataset(tmp_path_factory.mktemp("peg") / "test.h5", "peg_in_hole", "test", 2)


def _hold_still(env: BimanualEnv) -> np.ndarray:
    poses = env.grasp_poses()
    return make_action(
        np.array([p for p, _ in poses]), np.array([q for _, q in poses]), (False, False)
    )


@pytest.mark.parametrize(("task", "env_id"), sorted(hdril.envs.ENV_IDS.items()))
def test_registered_environments_pass_gymnasiums_checker(task: str, env_id: str) -> None:
    assert hdril.envs.env_id(task) == env_id
    env = gymnasium.make(env_id)
    try:
        assert env.spec.max_episode_steps == task_class(task).num_ticks()
        assert env.unwrapped.task.name == task
        check_env(env.unwrapped, skip_render_check=True)
    finally:
        env.close()


def test_module_colon_id_registers_without_an_import() -> None:
    env = gymnasium.make("hdril.envs:hdril/PegInHole-v0")
    try:
        assert env.unwrapped.task.name == "peg_in_hole"
    finally:
        env.close()


def test_spaces_name_every_component(env: BimanualEnv) -> None:
    assert env.action_space.shape == (ACTION_SIZE,) == (len(action_names()),)
    assert action_names()[:3] == ("right_target.x", "right_target.y", "right_target.z")
    assert action_names()[-2:] == ("right_close", "left_close")
    assert env.observation_space["state"].shape == (7 * len(env.task.entity_names()),)
    assert env.observation_space["joint_positions"].shape == (18,)
    # the quaternion and close components have the documented bounds
    low, high = env.action_space.low, env.action_space.high
    assert np.all(low[3:7] == -1) and np.all(high[3:7] == 1)
    assert np.all(low[-2:] == 0) and np.all(high[-2:] == 1)


def test_the_same_seed_draws_the_same_start(env: BimanualEnv) -> None:
    first, info_a = env.reset(seed=11)
    again, info_b = env.reset(seed=11)
    other, info_c = env.reset(seed=12)
    np.testing.assert_array_equal(info_a["parameters"], info_b["parameters"])
    np.testing.assert_array_equal(first["state"], again["state"])
    assert not np.array_equal(info_a["parameters"], info_c["parameters"])
    assert not np.array_equal(first["state"], other["state"])
    low, high = env.task.config.start_dx
    assert low <= info_a["parameters"][0] <= high  # drawn by the task's own sampler


@pytest.mark.parametrize("task", ["table_lift", "peg_in_hole"])
def test_the_experts_commands_replay_a_demo_bit_for_bit(
    task: str, table_lift_test: Path, peg_test: Path
) -> None:
    path = table_lift_test if task == "table_lift" else peg_test
    arrays = DemoDataset(path).load()
    env = BimanualEnv.from_dataset(path)
    try:
        for k in range(2):
            observation, info = env.reset(options={"parameters": arrays.parameters[k]})
            np.testing.assert_array_equal(info["parameters"], arrays.parameters[k])
            actions = actions_from_demo(arrays.ik_targets[k], arrays.gripper_closed[k])
            rewards, states, joints = [], [], []
            for t, action in enumerate(actions):
                observation, reward, terminated, truncated, info = env.step(action)
                states.append(observation["state"])
                joints.append(observation["joint_positions"])
                rewards.append(reward)
                assert not terminated
                assert truncated == (t == len(actions) - 1)
            np.testing.assert_array_equal(np.array(states), arrays.states[k])
            np.testing.assert_array_equal(
                np.array(joints), arrays.joint_positions[k].reshape(len(actions), 18)
            )
            assert info["is_success"] is True and info["tick"] == len(actions)
            assert rewards[-1] == 1.0 and sum(rewards) == 1.0  # sparse: only at the end
    finally:
        env.close()


def test_an_idle_policy_fails_and_earns_nothing(env: BimanualEnv) -> None:
    env.reset(seed=3)
    total = 0.0
    for _ in range(env.num_ticks):
        _, reward, terminated, truncated, info = env.step(_hold_still(env))
        total += reward
    assert truncated and not terminated
    assert info["is_success"] is False and total == 0.0
    # a policy may run past the demo length: allowed, still truncated, no reward
    _, reward, _, truncated, _ = env.step(_hold_still(env))
    assert truncated and reward == 0.0


def test_terminate_on_success_ends_at_the_first_success(table_lift_test: Path) -> None:
    arrays = DemoDataset(table_lift_test).load()
    env = BimanualEnv.from_dataset(table_lift_test, terminate_on_success=True)
    try:
        env.reset(options={"parameters": arrays.parameters[0]})
        actions = actions_from_demo(arrays.ik_targets[0], arrays.gripper_closed[0])
        for action in actions:
            _, reward, terminated, _, info = env.step(action)
            if terminated:
                break
        assert terminated and info["is_success"] and reward == 1.0
    finally:
        env.close()


def test_rgb_array_rendering() -> None:
    env = gymnasium.make("hdril/TableLift-v0", render_mode="rgb_array")
    try:
        env.reset(seed=0)
        frame = env.render()
        camera = env.unwrapped.camera
        assert frame.shape == (camera.height, camera.width, 3) and frame.dtype == np.uint8
        assert frame.std() > 0  # a picture, not a blank
    finally:
        env.close()
    assert BimanualEnv("table_lift").render() is None


def test_vector_env_over_processes() -> None:
    envs = gymnasium.make_vec("hdril/TableLift-v0", num_envs=2, vectorization_mode="async")
    try:
        observations, infos = envs.reset(seed=[1, 2])
        assert observations["state"].shape == (2, 21)
        assert not np.array_equal(infos["parameters"][0], infos["parameters"][1])
        single = BimanualEnv("table_lift")
        first, _ = single.reset(seed=1)
        np.testing.assert_array_equal(observations["state"][0], first["state"])
        action = _hold_still(single)
        single.close()
        observations, rewards, _, truncated, _ = envs.step(np.stack([action, action]))
        assert observations["state"].shape == (2, 21) and rewards.shape == (2,)
        assert not truncated.any()
    finally:
        envs.close()


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (lambda a: a[:15], r"shape \(16,\)"),
        (lambda a: np.append(a, 0.0), r"shape \(16,\)"),
        (lambda a: np.where(np.arange(16) == 1, np.nan, a), "right_target.y is not finite"),
        (lambda a: np.where(np.arange(16) == 9, 5.0, a), r"left_target.z = 5 is outside"),
        (lambda a: np.where(np.arange(16) == 15, 2.0, a), r"left_close = 2 is outside"),
        (lambda a: np.where((np.arange(16) >= 3) & (np.arange(16) < 7), 0.0, a), "zero"),
        (lambda a: "open", "16 numbers"),
    ],
)
def test_bad_actions_are_refused_with_the_component_named(
    env: BimanualEnv, change: object, message: str
) -> None:
    env.reset(seed=0)
    with pytest.raises(HdrilError, match=message):
        env.step(change(_hold_still(env)))  # type: ignore[operator]


def test_bad_reset_and_construction_are_refused(env: BimanualEnv) -> None:
    with pytest.raises(HdrilError, match="unknown reset option"):
        env.reset(options={"start": [0.0]})
    with pytest.raises(HdrilError, match=r"parameters must have shape \(\d+,\)"):
        env.reset(options={"parameters": [0.0, 1.0]})
    with pytest.raises(HdrilError, match="not finite"):
        env.reset(options={"parameters": np.full(len(env.task.parameter_names), np.nan)})
    with pytest.raises(HdrilError, match="render_mode"):
        BimanualEnv("table_lift", render_mode="human")
    with pytest.raises(HdrilError, match="bad environment configuration"):
        BimanualEnv("table_lift", physics={"substeps": -1})
    fresh = BimanualEnv("peg_in_hole")
    try:
        with pytest.raises(HdrilError, match="reset"):
            fresh.step(np.zeros(ACTION_SIZE))
    finally:
        fresh.close()
