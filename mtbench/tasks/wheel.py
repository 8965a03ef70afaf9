"""Wheel: a two-wheeled differential-drive robot that drives in a direction or to a goal and stops.

The Wheel-Dir-Goal distribution of the Modular PEARL paper (``modular_meta_rl.txt``, section 4):
the paper replaced the Ant with "a simple two-wheeled robot model, which has only 2 motor actuators
and 10 observation dimensions" so that the discrete difference between the task types (a 'goal'
task must stop at the goal, a 'dir' task never stops) is the hard part, not walking. The model is
``mtbench/assets/wheel.xml``: a 1.2 kg cart whose chassis slides in x, y, z and turns about z
(it cannot tip), moved only by the friction of two torque-driven wheels (radius 0.05 m, track
0.2 m). Full throttle on both wheels reaches the top speed of about 1.0 m/s in about 1 s.

Ids: ``mtbench/WheelDir-v0`` (dir), ``mtbench/WheelGoal-v0`` (goal), ``mtbench/WheelDirGoal-v0``
(dir, goal: half the train tasks of each type, likewise the test tasks, alternating).

## Task types

| type | parameter and range | original reward | balanced reward | success |
| --- | --- | --- | --- | --- |
| dir | ``direction`` θ ~ U[0, 2π) | v·(cos θ, sin θ) − 0.05‖a‖² | same | none |
| goal | ``goal`` uniform on the disk of radius 3.0 m | −‖xy − g‖ − 0.05‖a‖² | (d₀ − d₁)/dt − 0.05‖a‖² while d₁ > 0.2 m; 1.0 − 0.05‖a‖² once d₁ ≤ 0.2 m | d₁ ≤ 0.2 m |

v is the chassis's xy displacement over the step divided by dt = 0.05 s (PEARL's convention);
d₀, d₁ are the distances to the goal before and after the step. The reward terms are in
``info["reward_progress"]`` (dir, and balanced goal), ``info["reward_distance"]`` (original goal),
``info["reward_at_goal"]`` (balanced goal) and ``info["reward_ctrl"]``; they add up to the reward.
See :mod:`mtbench.tasks.planar` for why the balanced goal reward is a telescoping progress term
plus a stay-at-goal bonus.

Defaults, and why:
- episode length 200 steps (10 s), PEARL's ``max_path_length``: at 1 m/s the farthest goal (3 m)
  takes about 3.5 s to reach, leaving most of the episode for the 'stop and stay' behaviour;
- goals on the disk of radius 3.0 m, as PEARL's ant-goal and the paper's own wheel code;
- ``goal_tolerance`` 0.2 m, about the robot's size (PEARL's sparse point robot uses 0.2 too);
- ``goal_bonus`` 1.0 per step, the top speed, so a solved goal task earns what a solved dir task
  earns (both about 200 per episode in balanced mode): one scale and sign range for both types;
- ``ctrl_cost_weight`` 0.05, MAESN's wheeled robot: full throttle costs 0.1 per step, a tenth
  of the full-speed reward, so driving pays and idling at the goal is free;
- 150 train / 30 test tasks, PEARL's ant-goal split, which the paper used for Wheel-Dir-Goal.

## Task features

``task_distribution.task_features(task)`` (what ``mtbench.TaskFeaturesObservation`` appends, for
known-task and multi-task agents; meta-RL agents never see it) is the one-hot of the type over
``types``, then one block per type in ``types`` order, the task's own filled and the others zero.
Blocks: dir (cos θ, sin θ); goal the goal's (x, y) in m, on the disk of radius 3.0 m. Lengths:
``mtbench/WheelDir-v0`` 3, ``mtbench/WheelGoal-v0`` 3, ``mtbench/WheelDirGoal-v0`` 6.

## Observation (10)

| index | quantity | unit |
| --- | --- | --- |
| 0, 1 | chassis x, y | m |
| 2, 3 | cos, sin of the heading θ | |
| 4, 5 | chassis velocity ẋ, ẏ (world frame) | m/s |
| 6 | yaw rate θ̇ | rad/s |
| 7, 8 | left, right wheel speed | rad/s |
| 9 | forward speed ẋ cos θ + ẏ sin θ | m/s |

The goal and the direction are not observed: the agent must infer them from rewards. The heading
is given as (cos θ, sin θ) rather than an unbounded hinge angle; the wheel angles, which carry no
information for round wheels, are left out.

## Action (2)

Torque commands for the left and right wheel motors, each in [-1, 1] (gear 0.1 N m). Both
positive drive forward; left > right turns clockwise. Out-of-range finite actions are clipped to
[-1, 1] (the control cost sees the clipped action); NaN, infinity or the wrong shape raise
ValueError.

## Episode

Starts at the origin facing +x, with x, y, heading and every velocity perturbed by
U(-0.1, 0.1) (``reset_noise_scale``). Never terminates; gymnasium's TimeLimit truncates it at 200
steps. A step whose physics diverges ends it with ``info["physics_diverged"]`` (see
:mod:`mtbench.mujoco_env`).

## Provenance and deliberate deviations

The paper's code (a ``wheel-dir-goal`` env on gymnasium's MujocoEnv) used an L1 goal distance,
an Ant-style contact cost on the wheels and a 0.1‖a‖² control cost, and its balanced goal reward
was the distance drop per second with no reward for staying. mtbench uses MAESN's wheeled-robot
L2 distance and 0.05‖a‖² control cost, drops the contact cost (it measures nothing on a wheeled
cart), and adds the stay-at-goal bonus so that stopping, the discrete difference the paper names,
is still what the balanced goal reward asks for.

## Version history

- v0: first release.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from gymnasium import spaces

from mtbench.mujoco_env import MujocoEnv
from mtbench.task import Task, TaskDistribution, angle_task, disk_goal_task
from mtbench.task_env import family_options, float_option, type_names
from mtbench.tasks.planar import PlanarBatch, planar_marks, planar_reward, wrap_angle

TYPES = ("dir", "goal")
OBS_DIM = 10
ACT_DIM = 2
FRAME_SKIP = 5
MAX_EPISODE_STEPS = 200
GOAL_RADIUS = 3.0
GOAL_TOLERANCE = 0.2
GOAL_BONUS = 1.0
CTRL_COST_WEIGHT = 0.05
RESET_NOISE_SCALE = 0.1
NUM_TRAIN_TASKS = 150
NUM_TEST_TASKS = 30
TOP_SPEED = 1.0  # m/s: gear 0.1 / damping 0.005 = 20 rad/s at radius 0.05 m (wheel.xml)

_TASK_TYPES = {"dir": angle_task("dir"), "goal": disk_goal_task("goal", GOAL_RADIUS)}


def task_distribution(types=TYPES, *, num_train_tasks=NUM_TRAIN_TASKS, num_test_tasks=NUM_TEST_TASKS,
                      seed=0) -> TaskDistribution:
    """The Wheel family's distribution over ``types`` (a subset of ``TYPES``)."""
    types = type_names(types)
    unknown = [t for t in types if t not in _TASK_TYPES]
    if unknown or not types:
        raise ValueError(f"Wheel task types {list(types)} must be a non-empty subset of {TYPES}")
    return TaskDistribution("wheel-" + "-".join(types), [_TASK_TYPES[t] for t in types],
                            num_train_tasks=num_train_tasks, num_test_tasks=num_test_tasks, seed=seed)


@family_options
class WheelEnv(MujocoEnv):
    """The Wheel family (module docstring: the spec). Options are keyword arguments of gym.make."""

    def __init__(self, types=TYPES, *, reward_mode: str = "original", num_train_tasks: int = NUM_TRAIN_TASKS,
                 num_test_tasks: int = NUM_TEST_TASKS, task_seed: int = 0,
                 ctrl_cost_weight: float = CTRL_COST_WEIGHT, goal_tolerance: float = GOAL_TOLERANCE,
                 goal_bonus: float = GOAL_BONUS, reset_noise_scale: float = RESET_NOISE_SCALE,
                 render_mode: str | None = None, width: int = 480, height: int = 480, camera: str | int = "top"):
        self.ctrl_cost_weight = float_option("ctrl_cost_weight", ctrl_cost_weight)
        self.goal_tolerance = float_option("goal_tolerance", goal_tolerance)
        self.goal_bonus = float_option("goal_bonus", goal_bonus)
        self.reset_noise_scale = float_option("reset_noise_scale", reset_noise_scale)
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(OBS_DIM,), dtype=np.float64)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(ACT_DIM,), dtype=np.float64)
        dist = task_distribution(types, num_train_tasks=num_train_tasks, num_test_tasks=num_test_tasks, seed=task_seed)
        self._reward = None
        self._markers = {}
        super().__init__("wheel.xml", FRAME_SKIP, task_distribution=dist, reward_mode=reward_mode,
                         render_mode=render_mode, width=width, height=height, camera=camera)

    # Readouts.
    def xy(self) -> tuple[float, float]:
        """Chassis position (m)."""
        return float(self.data.qpos[0]), float(self.data.qpos[1])

    def heading(self) -> float:
        """Chassis heading θ (rad, unwrapped)."""
        return float(self.data.qpos[3])

    def xy_velocity(self) -> tuple[float, float]:
        """Chassis velocity (m/s, world frame)."""
        return float(self.data.qvel[0]), float(self.data.qvel[1])

    def body_pose(self) -> dict[str, float]:
        x, y, _, heading = self._qpos[:4].tolist()
        return {"x": x, "y": y, "heading": heading}

    def task_marks(self) -> dict:
        return planar_marks(self.task, self.goal_tolerance)

    def _observe(self) -> np.ndarray:
        return self._observation(self._qpos.tolist(), self._qvel.tolist())

    @staticmethod
    def _observation(qpos: list[float], qvel: list[float]) -> np.ndarray:
        x, y, _, yaw, _, _ = qpos
        vx, vy, _, yaw_rate, left, right = qvel
        c, s = math.cos(yaw), math.sin(yaw)
        return np.array([x, y, c, s, vx, vy, yaw_rate, left, right, vx * c + vy * s])

    def _apply_task(self, task: Task) -> None:
        self._reward = planar_reward(task, self.reward_mode, dt=self.dt, goal_tolerance=self.goal_tolerance,
                                     goal_bonus=self.goal_bonus)
        hidden = ((0.0, 0.0, -1.0), (1.0, 0.0, 0.0, 0.0))
        if task.type == "goal":
            self._markers = {"goal_marker": ((*task.params["goal"], 0.002), (1.0, 0.0, 0.0, 0.0)),
                             "dir_marker": hidden}
        else:
            half = task.params["direction"] / 2
            self._markers = {"goal_marker": hidden,
                             "dir_marker": ((0.0, 0.0, 0.0), (math.cos(half), 0.0, 0.0, math.sin(half)))}
        self._place_markers()

    def _place_markers(self) -> None:
        """Show the task: a green disk at the goal, or a blue arrow along the direction."""
        for name, (pos, quat) in self._markers.items():
            mocap = self.model.body(name).mocapid[0]
            self.data.mocap_pos[mocap] = pos
            self.data.mocap_quat[mocap] = quat

    def _reset_state(self) -> np.ndarray:
        self._reset_physics()
        noise = self.reset_noise_scale
        qpos, qvel = self.init_qpos.copy(), self.init_qvel.copy()
        for i in (0, 1, 3):  # x, y, heading; z rests on the wheels
            qpos[i] += self.np_random.uniform(-noise, noise)
        for i in (0, 1, 3, 4, 5):
            qvel[i] += self.np_random.uniform(-noise, noise)
        self._place_markers()
        self.set_state(qpos, qvel)
        return self._observe()

    def _transition(self, action: np.ndarray):
        qpos = self._qpos
        x0, y0 = self._qpos_xy.tolist()
        if self._simulate(action):
            return self._diverged()
        position = qpos.tolist()
        reward, info = self._reward(x0, y0, position[0], position[1])
        left, right = action.tolist()
        ctrl = self.ctrl_cost_weight * (left * left + right * right)
        info["reward_ctrl"] = -ctrl
        return self._observation(position, self._qvel.tolist()), reward - ctrl, False, False, info

    def oracle(self):
        """The scripted controller for the current task (see :func:`mtbench.oracle_policy`)."""
        return WheelOracle(self)

    def relabel_rewards(self, tasks, obs, actions, next_obs) -> np.ndarray:
        """See :meth:`mtbench.TaskEnv.relabel_rewards`: the planar reward of the observations' (x, y), less the control cost."""
        tasks, obs, actions, next_obs = self._relabel_inputs(tasks, obs, actions, next_obs)
        t, n = obs.shape[:2]
        planar = PlanarBatch.relabelled(tasks, n, self.reward_mode, dt=self.dt, goal_tolerance=self.goal_tolerance,
                                        goal_bonus=self.goal_bonus)
        reward, _ = planar.reward(obs[:, :, :2].reshape(t * n, 2), next_obs[:, :, :2].reshape(t * n, 2))
        ctrl = self.ctrl_cost_weight * (actions[:, :, 0] * actions[:, :, 0] + actions[:, :, 1] * actions[:, :, 1])
        return reward.reshape(t, n) - ctrl

    # The vector env's path: the same step for a batch of envs, as arrays.
    @classmethod
    def batch_tasks(cls, envs: Sequence[WheelEnv]) -> dict:
        first = envs[0]
        return {"planar": PlanarBatch([env.task for env in envs], first.reward_mode, dt=first.dt,
                                      goal_tolerance=first.goal_tolerance, goal_bonus=first.goal_bonus),
                "ctrl_weight": np.array([env.ctrl_cost_weight for env in envs])}

    @classmethod
    def batch_transition(cls, envs, tasks: dict, qpos0, qpos, qvel, actions, readouts):
        reward, info = tasks["planar"].reward(qpos0[:, :2], qpos[:, :2])
        ctrl = tasks["ctrl_weight"] * (actions[:, 0] * actions[:, 0] + actions[:, 1] * actions[:, 1])
        info["reward_ctrl"], info["_reward_ctrl"] = -ctrl, np.ones(len(envs), bool)
        yaw = qpos[:, 3]
        c, s = np.cos(yaw), np.sin(yaw)
        vx, vy = qvel[:, 0], qvel[:, 1]
        obs = np.stack((qpos[:, 0], qpos[:, 1], c, s, vx, vy, qvel[:, 3], qvel[:, 4], qvel[:, 5], vx * c + vy * s), axis=1)
        return obs, reward - ctrl, np.zeros(len(envs), bool), info


class WheelOracle:
    """Turn toward the target heading and drive; for 'goal', slow down on approach and stop.

    A proportional heading controller (with yaw-rate damping) sets the wheel-speed difference; the
    forward command tracks a desired speed (top speed for 'dir'; for 'goal' it falls linearly to
    zero at the goal), scaled by cos(heading error) so the robot turns before it drives.
    """

    HEADING_GAIN = 2.0
    YAW_RATE_GAIN = 0.1
    SPEED_GAIN = 2.0
    APPROACH_GAIN = 1.5  # desired speed (m/s) per metre to the goal

    def __init__(self, env: WheelEnv):
        self.env = env

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        x, y, c, s, _, _, yaw_rate, _, _, forward_speed = np.asarray(obs, dtype=np.float64).tolist()
        task = self.env.task
        if task.type == "dir":
            target, speed = task.params["direction"], TOP_SPEED
        else:
            gx, gy = task.params["goal"]
            distance = math.hypot(gx - x, gy - y)
            target = math.atan2(gy - y, gx - x)
            speed = min(TOP_SPEED, self.APPROACH_GAIN * distance)
            if distance < 0.5 * self.env.goal_tolerance:
                target, speed = math.atan2(s, c), 0.0  # hold the heading and brake
        error = wrap_angle(target - math.atan2(s, c))
        turn = self.HEADING_GAIN * error - self.YAW_RATE_GAIN * yaw_rate
        drive = max(math.cos(error), 0.0) * speed
        drive = drive / TOP_SPEED + self.SPEED_GAIN * (drive - forward_speed)
        return np.clip(np.array([drive - turn, drive + turn]), -1.0, 1.0)
