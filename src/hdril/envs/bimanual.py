"""The bimanual tasks as gymnasium environments, so that any policy can be run on them.

One ``step`` is one recorded tick of the demonstrations: both arms are commanded by inverse
kinematics to the action's grasp-link poses, the fingers open or close as the action says, the
physics substeps run, a closed gripper holds whatever object both its fingers touch, and the
state is read exactly as the dataset records it. The scripted expert's recorded commands
(``ik_targets`` and ``gripper_closed`` of a demo), stepped from that demo's start, reproduce the
demo's states bit for bit, and hdril's own closed-loop evaluation (``hdril.control``) drives
this same class, so an outside policy and the paper's models are judged by one code path.

The action is the command, not the pose to reach: the arms trail their commands by a fraction
of a tick's motion (``hdril.control.tracking`` explains and compensates it for a policy that
predicts achieved poses, as hdril's models do).
"""

from __future__ import annotations

import dataclasses
from typing import Any, ClassVar, SupportsFloat

import gymnasium
import numpy as np
from gymnasium import spaces

from hdril.errors import HdrilError
from hdril.sim.episode import read_state
from hdril.sim.render import Camera
from hdril.sim.scene import LEFT, RIGHT, BimanualScene, PhysicsConfig, RigConfig
from hdril.sim.tasks import get_task, task_class
from hdril.sim.tasks.base import POSE_COMPONENTS, Success, Task

ARMS = ("right", "left")
POSE_SIZE = 7
ACTION_SIZE = len(ARMS) * POSE_SIZE + len(ARMS)
# The box every commanded grasp-link position must lie in (metres, world frame, arms at
# x = 0, y = -/+ 0.45 by default, base on the floor): each Panda reaches about 0.86 m from its
# shoulder, so the box holds every reachable pose with margin. Inside it, a target an arm
# cannot reach is approached as closely as the IK can.
POSITION_LOW = np.array([-0.6, -1.4, 0.0])
POSITION_HIGH = np.array([1.4, 1.4, 1.4])
CLOSE_THRESHOLD = 0.5
FINGER_JOINTS = ("finger_1", "finger_2")
ARM_JOINT_NAMES = tuple(f"joint_{i}" for i in range(1, 8))


def action_names() -> tuple[str, ...]:
    """The 16 action components: both grasp-link poses, then both close commands."""
    poses = tuple(f"{arm}_target.{c}" for arm in ARMS for c in POSE_COMPONENTS)
    return (*poses, *(f"{arm}_close" for arm in ARMS))


def joint_names() -> tuple[str, ...]:
    """The 18 joint-position components, right arm then left, 7 arm + 2 finger joints each."""
    return tuple(f"{arm}.{j}" for arm in ARMS for j in (*ARM_JOINT_NAMES, *FINGER_JOINTS))


def action_space() -> spaces.Box:
    """Positions in the reach box, quaternion components in [-1, 1], close commands in [0, 1]."""
    low = np.concatenate([POSITION_LOW, -np.ones(4)] * 2 + [np.zeros(2)])
    high = np.concatenate([POSITION_HIGH, np.ones(4)] * 2 + [np.ones(2)])
    return spaces.Box(low=low, high=high, dtype=np.float64)


def make_action(
    positions: np.ndarray, orientations: np.ndarray, closed: np.ndarray | tuple[bool, bool]
) -> np.ndarray:
    """An action from (2, 3) positions, (2, 4) xyzw quaternions and two close flags."""
    action = np.empty(ACTION_SIZE, dtype=np.float64)
    for arm in range(len(ARMS)):
        action[POSE_SIZE * arm : POSE_SIZE * arm + 3] = positions[arm]
        action[POSE_SIZE * arm + 3 : POSE_SIZE * (arm + 1)] = orientations[arm]
    action[-2:] = np.asarray(closed, dtype=np.float64)
    return action


def actions_from_demo(ik_targets: np.ndarray, gripper_closed: np.ndarray) -> np.ndarray:
    """(T, 16) actions of a demo from its recorded (T, 2, 7) commands and (T, 2) close flags."""
    ticks = ik_targets.shape[0]
    return np.concatenate(
        [ik_targets.reshape(ticks, -1), gripper_closed.astype(np.float64)], axis=1
    )


def check_parameters(task: Task, parameters: Any) -> np.ndarray:
    """A finite (P,) start vector in ``task``'s ``parameter_names`` order."""
    try:
        parameters = np.asarray(parameters, dtype=np.float64)
    except (TypeError, ValueError):
        raise HdrilError(f"start parameters must be numbers, got {parameters!r}") from None
    expected = len(task.parameter_names)
    if parameters.shape != (expected,):
        raise HdrilError(
            f"parameters must have shape ({expected},) for task {task.name!r} "
            f"({', '.join(task.parameter_names)}), got {parameters.shape}"
        )
    if not np.isfinite(parameters).all():
        raise HdrilError(f"start parameters are not finite: {parameters.tolist()}")
    return parameters


class BimanualEnv(gymnasium.Env[dict[str, np.ndarray], np.ndarray]):
    """One task in one headless PyBullet client; ``gymnasium.make("hdril/TableLift-v0")``.

    Observation: ``{"state": (F,), "joint_positions": (18,)}``: the dataset's state features
    (both grasp-link poses, then each object's, xyz + canonical xyzw quaternion) and both
    arms' joint positions. Action: see ``action_names``; a close command >= 0.5 closes. The
    reward is sparse: 1 on the step that ends the demo's length if the task's own check
    passes, else 0; ``info["is_success"]`` is that check on every step. An episode is
    truncated at the demonstrations' length (``terminate_on_success`` ends it at the first
    success instead). Stepping past the length is allowed (a policy may run a primitive longer
    than the expert did); those steps stay truncated and earn no reward.

    ``task_config``, ``physics`` and ``rig`` are the dataset's generator config
    (``from_dataset`` reads them), so that the scene is the one the demonstrations came from.
    ``reset(options={"parameters": p})`` places a stored demo's start ``p`` (the dataset's
    ``parameters`` row) instead of sampling one from ``self.np_random``.
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(
        self,
        task: str = "table_lift",
        task_config: dict[str, Any] | None = None,
        physics: PhysicsConfig | dict[str, Any] | None = None,
        rig: RigConfig | dict[str, Any] | None = None,
        *,
        render_mode: str | None = None,
        camera: Camera | None = None,
        terminate_on_success: bool = False,
    ) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise HdrilError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        try:
            task_cls = task_class(task)
            if not isinstance(physics, PhysicsConfig):
                physics = task_cls.physics(physics)
            if not isinstance(rig, RigConfig):
                rig = task_cls.rig(rig)
            self.task = get_task(task, task_config, rig)
        except (TypeError, ValueError) as exc:
            raise HdrilError(f"bad environment configuration: {exc}") from None
        self.render_mode = render_mode
        self.camera = camera or Camera()
        self.terminate_on_success = terminate_on_success
        self.physics, self.rig = physics, rig
        self.scene = BimanualScene(physics, rig, visual=render_mode is not None)
        self.num_ticks = self.task.num_ticks()
        features = POSE_SIZE * len(self.task.entity_names())
        self.observation_space = spaces.Dict(
            {
                "state": spaces.Box(-np.inf, np.inf, shape=(features,), dtype=np.float64),
                "joint_positions": spaces.Box(
                    -np.inf, np.inf, shape=(len(joint_names()),), dtype=np.float64
                ),
            }
        )
        self.action_space = action_space()
        self._bodies: tuple[int, ...] = ()
        self._tick = 0
        self._parameters: np.ndarray | None = None

    @classmethod
    def from_config(cls, generator_config: dict[str, Any], **kwargs: Any) -> BimanualEnv:
        """The scene a dataset was generated in, from its ``meta.generator_config``."""
        try:
            task = generator_config["task"]
        except (KeyError, TypeError):
            raise HdrilError("generator config has no 'task' entry") from None
        return cls(
            task,
            generator_config.get("task_config"),
            generator_config.get("physics"),
            generator_config.get("rig"),
            **kwargs,
        )

    @classmethod
    def from_dataset(cls, path: Any, **kwargs: Any) -> BimanualEnv:
        """The environment of a dataset file, for replaying its starts exactly."""
        from hdril.data.reader import check_header

        return cls.from_config(check_header(path).generator_config, **kwargs)

    # -- gymnasium API ---------------------------------------------------------------------
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        super().reset(seed=seed)
        options = dict(options or {})
        unknown = sorted(set(options) - {"parameters"})
        if unknown:
            raise HdrilError(f"unknown reset option(s) {', '.join(unknown)}; known: parameters")
        if "parameters" in options:
            parameters = self.check_parameters(options["parameters"])
        else:
            parameters = self.task.sample_parameters(self.np_random)
        scene = self.scene
        scene.rebuild()
        self.task.build(scene)
        self.task.setup(scene, parameters)
        self._bodies = self.task.object_bodies()
        self._tick = 0
        self._parameters = parameters
        return self._observation(), {"parameters": parameters.copy(), "tick": 0}

    def step(
        self, action: Any
    ) -> tuple[dict[str, np.ndarray], SupportsFloat, bool, bool, dict[str, Any]]:
        if self._parameters is None:
            raise HdrilError("reset() must be called before step()")
        positions, orientations, closed = self.check_action(action)
        scene = self.scene
        for arm in (RIGHT, LEFT):
            scene.command(arm, positions[arm], orientations[arm], closed=bool(closed[arm]))
        scene.step()
        for arm in (RIGHT, LEFT):
            if closed[arm]:
                for body in self._bodies:
                    if scene.try_attach(arm, body):
                        break
        self._tick += 1
        observation = self._observation()
        verdict = self.judge(observation["state"])
        at_end = self._tick == self.num_ticks
        truncated = self._tick >= self.num_ticks
        terminated = self.terminate_on_success and verdict.ok
        reward = 1.0 if verdict.ok and (at_end or terminated) else 0.0
        info = {"is_success": verdict.ok, "reason": verdict.reason, "tick": self._tick}
        return observation, reward, terminated, truncated, info

    def render(self) -> np.ndarray | None:  # type: ignore[override]
        if self.render_mode is None:
            return None
        return self.camera.render(self.scene.client)

    def close(self) -> None:
        if getattr(self, "scene", None) is not None and self.scene.client is not None:
            self.scene.close()

    # -- hdril's own use -------------------------------------------------------------------
    @property
    def tick(self) -> int:
        """Steps taken since the last reset."""
        return self._tick

    def grasp_poses(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """Each arm's achieved grasp-link pose as PyBullet reports it (not canonicalised)."""
        return [arm.grasp_pose() for arm in self.scene.arms]

    def judge(self, state: np.ndarray | None = None) -> Success:
        """The task's own check on the scene as it is now (a non-finite state fails it)."""
        if self._parameters is None:
            raise HdrilError("reset() must be called before the outcome can be judged")
        if state is not None and not np.isfinite(state).all():
            return Success(False, "non-finite state recorded")
        return self.task.check_success(self.scene)

    def check_parameters(self, parameters: Any) -> np.ndarray:
        """A finite (P,) start vector in the task's ``parameter_names`` order."""
        return check_parameters(self.task, parameters)

    def check_action(self, action: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(2, 3) positions, (2, 4) unit quaternions and (2,) close flags of a valid action."""
        try:
            action = np.asarray(action, dtype=np.float64)
        except (TypeError, ValueError):
            raise HdrilError(f"action must be {ACTION_SIZE} numbers, got {action!r}") from None
        if action.shape != (ACTION_SIZE,):
            raise HdrilError(
                f"action must have shape ({ACTION_SIZE},): {', '.join(action_names())}; "
                f"got {action.shape}"
            )
        names = action_names()
        if not np.isfinite(action).all():
            bad = int(np.argmax(~np.isfinite(action)))
            raise HdrilError(f"action component {names[bad]} is not finite ({action[bad]})")
        box = self.action_space
        outside = (action < box.low) | (action > box.high)
        if outside.any():
            bad = int(np.argmax(outside))
            raise HdrilError(
                f"action component {names[bad]} = {action[bad]:.6g} is outside "
                f"[{box.low[bad]:.6g}, {box.high[bad]:.6g}]"
            )
        poses = action[: len(ARMS) * POSE_SIZE].reshape(len(ARMS), POSE_SIZE)
        norms = np.linalg.norm(poses[:, 3:], axis=1)
        if (norms < 1e-6).any():
            arm = ARMS[int(np.argmax(norms < 1e-6))]
            raise HdrilError(f"the {arm} arm's target quaternion is zero; it is no rotation")
        # Quaternions unit to single precision are kept bit for bit (re-normalising changes the
        # last bits, which the simulation amplifies); others are normalised.
        scale = np.where(np.abs(norms - 1.0) > 1e-6, norms, 1.0)
        closed = action[-len(ARMS) :] >= CLOSE_THRESHOLD
        return poses[:, :3].copy(), poses[:, 3:] / scale[:, None], closed

    def _observation(self) -> dict[str, np.ndarray]:
        scene, task = self.scene, self.task
        joints = np.concatenate(
            [scene.arms[RIGHT].joint_positions(), scene.arms[LEFT].joint_positions()]
        )
        return {
            "state": read_state(scene, task, task.reference_orientations),
            "joint_positions": np.asarray(joints, dtype=np.float64),
        }


def with_ik_iterations(rig: RigConfig, iterations: int | None) -> RigConfig:
    """``rig`` with another IK iteration limit (None keeps the rig's)."""
    return rig if iterations is None else dataclasses.replace(rig, ik_iterations=iterations)
