"""HalfCheetah: PEARL's HalfCheetah-Vel and HalfCheetah-Forward-Backward.

The MuJoCo HalfCheetah (``mtbench/assets/half_cheetah.xml``, gym's half_cheetah model: a planar
runner with a torso on root x/z slides and a y hinge, six leg joints, Euler at timestep 0.01) with
PEARL's tasks (oyster ``rlkit/envs/half_cheetah_vel.py``, ``half_cheetah_dir.py``,
``configs/cheetah-vel.json``, ``configs/cheetah-dir.json``), which follow MAML's
``half_cheetah_env_rand.py`` and ``half_cheetah_env_rand_direc.py``.

Ids: ``mtbench/HalfCheetahVel-v0`` (vel), ``mtbench/HalfCheetahForwardBackward-v0`` (forward,
backward).

## Task types

| type | parameter and range | original reward | balanced reward | success |
| --- | --- | --- | --- | --- |
| vel | ``velocity`` v* ~ U[0.0, 3.0] | −\\|v − v*\\| − 0.05‖a‖² | same | none |
| forward | none (d = +1) | d·v − 0.05‖a‖² | same | none |
| backward | none (d = −1) | d·v − 0.05‖a‖² | same | none |

v is the root's x displacement over the step divided by dt = 0.05. Terms:
``info["reward_progress"]`` (−|v − v*| or d·v) and ``info["reward_ctrl"]``; they add up to the
reward. Both reward modes coincide: 'forward' and 'backward' are already velocities, and
HalfCheetah-Vel has one type, so there is nothing to balance.

Task counts: HalfCheetah-Vel 100 train / 30 test (PEARL's cheetah-vel config);
HalfCheetah-Forward-Backward 2 / 2, the test tasks being the train tasks (PEARL's cheetah-dir).

## Task features

``task_distribution.task_features(task)`` (what ``mtbench.TaskFeaturesObservation`` appends, for
known-task and multi-task agents; meta-RL agents never see it) is the one-hot of the type over
``types``, then one block per type in ``types`` order, the task's own filled and the others zero.
Blocks: vel the target velocity v* as it is (one value in [0.0, 3.0] m/s); forward and backward
none (the one-hot alone). Lengths: ``mtbench/HalfCheetahVel-v0`` 2,
``mtbench/HalfCheetahForwardBackward-v0`` 2.

## Observation (20)

| index | quantity |
| --- | --- |
| 0 | root z |
| 1 | root angle (pitch) |
| 2-7 | joint angles: bthigh, bshin, bfoot, fthigh, fshin, ffoot |
| 8-16 | qvel: root x, z, pitch velocities, then the six joint velocities |
| 17-19 | torso position (x, y, z) from the last physics substep's kinematics |

## Action (6)

Torques for bthigh, bshin, bfoot, fthigh, fshin, ffoot, each in [−1, 1]; out-of-range finite values
are clipped (the control cost sees the clipped action); NaN, infinity or the wrong shape raise
ValueError.

## Episode

Starts at rest with qpos perturbed by U(−0.1, 0.1) and qvel by 0.1·N(0, 1)
(``reset_noise_scale``); never terminates; TimeLimit truncates at 200 steps. A step whose physics
diverges ends it with ``info["physics_diverged"]``.

## Provenance and deliberate deviations

- v* ~ U[0, 3], as oyster's code samples (its docstring, copied from MAML, says [0, 2]).
- Tasks come from explicit seeds: oyster reseeds the global ``np.random`` with 1337 inside
  ``sample_tasks``, so its train and test velocities were one fixed draw of that global RNG.
- Types are named: task 0 is 'forward' and task 1 'backward' (oyster's list is [−1, +1]).

## Version history

- v0: first release.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from gymnasium import spaces

from mtbench.mujoco_env import MujocoEnv
from mtbench.task import Task, TaskDistribution, TaskType, fixed_task
from mtbench.task_env import batch_sum_of_squares, family_options, float_option, sum_of_squares, type_names

TYPES = ("vel", "forward", "backward")
OBS_DIM = 20
ACT_DIM = 6
FRAME_SKIP = 5
MAX_EPISODE_STEPS = 200
VELOCITY_RANGE = (0.0, 3.0)
CTRL_COST_WEIGHT = 0.05
RESET_NOISE_SCALE = 0.1
NUM_TRAIN_TASKS = 100
NUM_TEST_TASKS = 30

_TASK_TYPES = {
    "vel": TaskType("vel", ("velocity",), lambda rng: {"velocity": float(rng.uniform(*VELOCITY_RANGE))}),
    "forward": fixed_task("forward"),
    "backward": fixed_task("backward"),
}
_DIRECTIONS = {"forward": 1.0, "backward": -1.0}


def task_distribution(types=("vel",), *, num_train_tasks=None, num_test_tasks=None, seed=0) -> TaskDistribution:
    """The HalfCheetah family's distribution: ('vel',) or ('forward', 'backward')."""
    types = type_names(types)
    valid = (("vel",), ("forward", "backward"))
    if types not in valid:
        raise ValueError(f"HalfCheetah task types {list(types)} must be one of {[list(v) for v in valid]}")
    fixed = types == ("forward", "backward")
    return TaskDistribution(
        "halfcheetah-" + "-".join(types), [_TASK_TYPES[t] for t in types],
        num_train_tasks=(2 if fixed else NUM_TRAIN_TASKS) if num_train_tasks is None else num_train_tasks,
        num_test_tasks=(2 if fixed else NUM_TEST_TASKS) if num_test_tasks is None else num_test_tasks,
        seed=seed, test_is_train=fixed)


@family_options
class HalfCheetahEnv(MujocoEnv):
    """The HalfCheetah family (module docstring: the spec). Options are keyword arguments of gym.make."""

    def __init__(self, types=("vel",), *, reward_mode: str = "original", num_train_tasks: int | None = None,
                 num_test_tasks: int | None = None, task_seed: int = 0,
                 ctrl_cost_weight: float = CTRL_COST_WEIGHT, reset_noise_scale: float = RESET_NOISE_SCALE,
                 render_mode: str | None = None, width: int = 480, height: int = 480, camera: str | int = -1):
        dist = task_distribution(types, num_train_tasks=num_train_tasks, num_test_tasks=num_test_tasks, seed=task_seed)
        self.ctrl_cost_weight = float_option("ctrl_cost_weight", ctrl_cost_weight)
        self.reset_noise_scale = float_option("reset_noise_scale", reset_noise_scale)
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(OBS_DIM,), dtype=np.float64)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(ACT_DIM,), dtype=np.float64)
        super().__init__("half_cheetah.xml", FRAME_SKIP, task_distribution=dist, reward_mode=reward_mode,
                         render_mode=render_mode, width=width, height=height, camera=camera)
        self._torso = self.data.body("torso").xpos  # a live view

    def forward_velocity(self) -> float:
        """The root's x velocity (m/s)."""
        return float(self._qvel[0])

    def body_pose(self) -> dict[str, float]:
        """The root's x alone: the runner moves forward and backward in its x-z plane."""
        return {"x": float(self._qpos[0])}

    def _observe(self) -> np.ndarray:
        return np.concatenate((self._qpos[1:], self._qvel, self._torso))

    def _apply_task(self, task: Task) -> None:
        # The reward is -|v - target| for 'vel' and sign * v for forward/backward.
        if task.type == "vel":
            self._target, self._sign = task.params["velocity"], None
        else:
            self._target, self._sign = None, _DIRECTIONS[task.type]

    def _reset_state(self) -> np.ndarray:
        self._reset_with_noise(self.reset_noise_scale)
        return self._observe()

    def _transition(self, action: np.ndarray):
        x0 = float(self._qpos[0])
        if self._simulate(action):
            return self._diverged()
        velocity = (float(self._qpos[0]) - x0) / self.dt
        progress = -abs(velocity - self._target) if self._sign is None else self._sign * velocity
        ctrl = self.ctrl_cost_weight * sum_of_squares(action.tolist())
        info = {"reward_progress": progress, "reward_ctrl": -ctrl}
        return self._observe(), progress - ctrl, False, False, info

    # The vector env's path: the same step for a batch of envs, as arrays.
    @classmethod
    def batch_tasks(cls, envs: Sequence[HalfCheetahEnv]) -> dict:
        is_vel = np.array([env.task.type == "vel" for env in envs])
        target = np.array([env._target if env._sign is None else 0.0 for env in envs])
        sign = np.array([0.0 if env._sign is None else env._sign for env in envs])
        return {"is_vel": is_vel, "target": target, "sign": sign,
                "ctrl_weight": np.array([env.ctrl_cost_weight for env in envs]), "dt": envs[0].dt}

    @classmethod
    def batch_readouts(cls, env: HalfCheetahEnv) -> list[np.ndarray]:
        return [env._torso]

    @classmethod
    def batch_transition(cls, envs, tasks: dict, qpos0, qpos, qvel, actions, readouts):
        velocity = (qpos[:, 0] - qpos0[:, 0]) / tasks["dt"]
        progress = np.where(tasks["is_vel"], -np.abs(velocity - tasks["target"]), tasks["sign"] * velocity)
        ctrl = tasks["ctrl_weight"] * batch_sum_of_squares(actions)
        everyone = np.ones(len(envs), bool)
        info = {"reward_progress": progress, "_reward_progress": everyone, "reward_ctrl": -ctrl, "_reward_ctrl": everyone}
        obs = np.concatenate((qpos[:, 1:], qvel, readouts), axis=1)  # readouts: the torso's xpos
        return obs, progress - ctrl, np.zeros(len(envs), bool), info
