"""Ant: PEARL's Ant-Dir, Ant-Forward-Backward and Ant-Goal, and their mix, Ant-Dir-Goal.

The MuJoCo Ant (``mtbench/assets/ant.xml``, gym's ant model: a 0.25 m torso sphere on a free
joint, four two-segment legs, 8 hip/ankle motors with gear 150, RK4 at timestep 0.01) with PEARL's
tasks (oyster ``rlkit/envs/ant.py``, ``ant_dir.py``, ``ant_goal.py``, ``configs/ant-*.json``).
Ant-Dir-Goal is the Modular PEARL paper's mixed-type distribution (``modular_meta_rl.txt``,
section 4): half 'dir' tasks, half 'goal' tasks.

Ids: ``mtbench/AntForwardBackward-v0`` (forward, backward), ``mtbench/AntDir-v0`` (dir),
``mtbench/AntGoal-v0`` (goal), ``mtbench/AntDirGoal-v0`` (dir, goal).

## Task types

| type | parameter and range | original reward | balanced reward | success |
| --- | --- | --- | --- | --- |
| forward | none (θ = 0) | v·(cos θ, sin θ) − 0.5‖a‖² − 0.5e-3·C + 1.0 | same | none |
| backward | none (θ = π) | same as forward | same | none |
| dir | ``direction`` θ ~ U[0, 2π) | same as forward | same | none |
| goal | ``goal`` uniform on the disk of radius 3.0 | −‖xy − g‖₁ − 0.1‖a‖² − 0.5e-3·C | (d₀ − d₁)/dt − 0.5‖a‖² − 0.5e-3·C + 1.0 while d₁ > 0.5; 1.0 − 0.5‖a‖² − 0.5e-3·C + 1.0 once d₁ ≤ 0.5 | d₁ ≤ 0.5 |

v is the torso's xy displacement over the step divided by dt = 0.05 (PEARL's convention); d₀, d₁
are the Euclidean distances from the torso to the goal before and after the step; C =
Σ clip(cfrc_ext, −1, 1)² over every body's external force/torque (the contact cost). Terms:
``info["reward_progress"]`` (the velocity or progress term), ``info["reward_distance"]`` (original
goal), ``info["reward_at_goal"]`` (balanced goal), ``info["reward_ctrl"]``,
``info["reward_contact"]``, ``info["reward_survive"]``; they add up to the reward.

The balanced goal reward puts 'goal' on the 'dir' scale, as the paper did: the velocity toward the
goal in place of the negative distance, the same control cost, survive bonus and termination as
'dir', and a stay-at-goal bonus of 1.0 per step (any positive bonus makes stopping optimal,
because the progress term telescopes; 1.0 is the reward of a 1 m/s 'dir' gait). See
:mod:`mtbench.tasks.planar`.

Task counts (``num_train_tasks`` / ``num_test_tasks``): Ant-Forward-Backward 2 / 2, the test tasks
being the train tasks, as in PEARL and the paper; Ant-Dir, Ant-Goal and Ant-Dir-Goal 150 / 30,
PEARL's ant-goal split (its ant-dir config has 2 tasks), so Ant-Dir-Goal is an even mix of the
other two.

## Task features

``task_distribution.task_features(task)`` (what ``mtbench.TaskFeaturesObservation`` appends, for
known-task and multi-task agents; meta-RL agents never see it) is the one-hot of the type over
``types``, then one block per type in ``types`` order, the task's own filled and the others zero.
Blocks: forward and backward none (the one-hot alone); dir (cos θ, sin θ); goal the goal's (x, y),
on the disk of radius 3.0. Lengths: ``mtbench/AntForwardBackward-v0`` 2, ``mtbench/AntDir-v0`` 3,
``mtbench/AntGoal-v0`` 3, ``mtbench/AntDirGoal-v0`` 6.

## Observation (27): forward, backward, dir

PEARL's ant-dir observation, qpos without the torso's x, y, then qvel:

| index | quantity |
| --- | --- |
| 0 | torso z |
| 1-4 | torso orientation quaternion (w, x, y, z) |
| 5-12 | joint angles: hip_1, ankle_1, hip_2, ankle_2, hip_3, ankle_3, hip_4, ankle_4 |
| 13-18 | torso linear and angular velocity |
| 19-26 | joint velocities |

## Observation (113): goal, and dir with goal

PEARL's ant-goal observation, which a goal task needs for the torso's x, y:

| index | quantity |
| --- | --- |
| 0, 1 | torso x, y |
| 2-14 | torso z, orientation, joint angles (indices 0-12 above) |
| 15-28 | qvel (indices 13-26 above) |
| 29-112 | clip(cfrc_ext, −1, 1) of the 14 bodies, world body first, 6 values each |

## Action (8)

Torques for hip_4, ankle_4, hip_1, ankle_1, hip_2, ankle_2, hip_3, ankle_3 (the model's actuator
order), each in [−1, 1]; out-of-range finite values are clipped (the control cost sees the clipped
action); NaN, infinity or the wrong shape raise ValueError.

## Episode

Starts at the model's rest pose with qpos perturbed by U(−0.1, 0.1) and qvel by 0.1·N(0, 1)
(``reset_noise_scale``), as PEARL. A 'dir', 'forward', 'backward' or balanced 'goal' episode
terminates when the torso height leaves [0.2, 1.0] (or the state is not finite); an original
'goal' episode never terminates, as PEARL's ant-goal. TimeLimit truncates at 200 steps. A step
whose physics diverges ends it with ``info["physics_diverged"]``.

## Provenance and deliberate deviations

- Contact forces are real. Since MuJoCo 2.0, ``cfrc_ext`` stays zero unless
  ``mj_rnePostConstraint`` runs; oyster never called it, so its contact cost and its ant-goal
  contact observations were zero (its README says ant-goal is "not reproduced correctly").
  mtbench calls ``mj_rnePostConstraint`` after every step, as gymnasium's MuJoCo envs do, so the
  cost and the observation hold the forces of the step's last physics substep.
- Velocity and goal distance use the torso position in qpos after the step; oyster read
  ``get_body_com`` (body positions from the last substep's kinematics, one substep behind).
- Tasks come from explicit seeds, never the global ``np.random``; Ant-Forward-Backward really has
  θ ∈ {0, π} (oyster's ant-dir config forgot its ``forward_backward`` flag and sampled two random
  directions).
- The balanced 'goal' reward and Ant-Dir-Goal are the paper's, not PEARL's; Ant-Dir-Goal observes
  the 113 values of ant-goal for both types, since a goal task needs the torso's xy.

## Rendering

``render_mode="rgb_array"`` looks down on the torso from 9 m and follows it (the default ``camera``;
``camera="track"`` is gymnasium's side view, which cannot show a goal 3 m away). A 'goal' task is a
green disk of the success radius at the goal, a direction (dir, forward, backward) a blue arrow
above the torso; both are drawn into the frame, not the model (:mod:`mtbench.mujoco_env`), so the
observation's 14 bodies and their contact forces are those of an env that never renders.

## Version history

- v0: first release.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import mujoco
import numpy as np
from gymnasium import spaces

from mtbench.mujoco_env import DIRECTION_RGBA, GOAL_RGBA, MujocoEnv, draw_arrow, draw_disk, follow_camera
from mtbench.task import Task, TaskDistribution, angle_task, disk_goal_task, fixed_task
from mtbench.task_env import batch_sum_of_squares, family_options, float_option, sum_of_squares, type_names
from mtbench.tasks.planar import PlanarBatch, planar_marks, planar_reward

try:  # the clip ufunc itself: np.clip's Python-level argument handling costs three times as much
    from numpy._core.umath import clip as _clip
except ImportError:  # pragma: no cover - a numpy that moved it
    _clip = np.clip

TYPES = ("forward", "backward", "dir", "goal")
ACT_DIM = 8
OBS_DIM_DIR = 27
OBS_DIM_GOAL = 113
FRAME_SKIP = 5
MAX_EPISODE_STEPS = 200
GOAL_RADIUS = 3.0
GOAL_TOLERANCE = 0.5
GOAL_BONUS = 1.0
CTRL_COST_WEIGHT = 0.5
GOAL_CTRL_COST_WEIGHT = 0.1
CONTACT_COST_WEIGHT = 0.5e-3
SURVIVE_REWARD = 1.0
HEALTHY_Z_RANGE = (0.2, 1.0)
RESET_NOISE_SCALE = 0.1
TORSO = 1  # the torso's body id
NUM_TRAIN_TASKS = 150
NUM_TEST_TASKS = 30

_TASK_TYPES = {"forward": fixed_task("forward"), "backward": fixed_task("backward"),
               "dir": angle_task("dir"), "goal": disk_goal_task("goal", GOAL_RADIUS)}
_NUM_BODIES = 14  # the ant model's bodies, world included: the contact observation and cost


def task_distribution(types=("dir", "goal"), *, num_train_tasks=NUM_TRAIN_TASKS, num_test_tasks=NUM_TEST_TASKS,
                      seed=0) -> TaskDistribution:
    """The Ant family's distribution over ``types``: forward and backward, or a subset of dir, goal."""
    types = type_names(types)
    valid = (("forward", "backward"), ("dir",), ("goal",), ("dir", "goal"))
    if types not in valid:
        raise ValueError(f"Ant task types {list(types)} must be one of {[list(v) for v in valid]}")
    fixed = types == ("forward", "backward")
    return TaskDistribution("ant-" + "-".join(types), [_TASK_TYPES[t] for t in types],
                            num_train_tasks=num_train_tasks, num_test_tasks=num_test_tasks, seed=seed,
                            test_is_train=fixed)


def _cost_terms(task_type: str, reward_mode: str) -> tuple[float, float, bool]:
    """(control cost weight, survive reward, terminates when unhealthy) of a type and mode."""
    if task_type == "goal" and reward_mode == "original":
        return GOAL_CTRL_COST_WEIGHT, 0.0, False
    return CTRL_COST_WEIGHT, SURVIVE_REWARD, True


@family_options
class AntEnv(MujocoEnv):
    """The Ant family (module docstring: the spec). Options are keyword arguments of gym.make."""

    def __init__(self, types=("dir", "goal"), *, reward_mode: str = "original", num_train_tasks: int | None = None,
                 num_test_tasks: int | None = None, task_seed: int = 0,
                 reset_noise_scale: float = RESET_NOISE_SCALE, render_mode: str | None = None,
                 width: int = 480, height: int = 480, camera: str | int | mujoco.MjvCamera | None = None):
        types = type_names(types)
        fixed = types == ("forward", "backward")
        if num_train_tasks is None:
            num_train_tasks = 2 if fixed else NUM_TRAIN_TASKS
        if num_test_tasks is None:
            num_test_tasks = 2 if fixed else NUM_TEST_TASKS
        dist = task_distribution(types, num_train_tasks=num_train_tasks, num_test_tasks=num_test_tasks, seed=task_seed)
        self.observe_position = "goal" in types
        self.reset_noise_scale = float_option("reset_noise_scale", reset_noise_scale)
        obs_dim = OBS_DIM_GOAL if self.observe_position else OBS_DIM_DIR
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(obs_dim,), dtype=np.float64)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(ACT_DIM,), dtype=np.float64)
        self._reward = None
        camera = follow_camera(TORSO, distance=9.0, elevation=-80.0) if camera is None else camera
        super().__init__("ant.xml", FRAME_SKIP, task_distribution=dist, reward_mode=reward_mode,
                         render_mode=render_mode, width=width, height=height, camera=camera,
                         post_step=mujoco.mj_rnePostConstraint)  # cfrc_ext stays zero without it
        assert self.model.nbody == _NUM_BODIES
        self._cfrc = self.data.cfrc_ext
        # The clipped contact forces, refilled in place every step; `_contact_flat` is a view of it.
        self._contact = np.empty_like(self._cfrc)
        self._contact_flat = self._contact.ravel()
        self._qpos_head, self._qpos_tail = self._qpos[:3], self._qpos[2:]

    # Readouts.
    def xy(self) -> tuple[float, float]:
        """Torso position (m)."""
        return float(self._qpos[0]), float(self._qpos[1])

    def torso_height(self) -> float:
        return float(self._qpos[2])

    def heading(self) -> float:
        """The torso's yaw (rad, in [-π, π]): where its x axis points in the x-y plane."""
        w, x, y, z = self._qpos[3:7].tolist()
        return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))

    def body_pose(self) -> dict[str, float]:
        x, y = self.xy()
        return {"x": x, "y": y, "heading": self.heading()}

    def task_marks(self) -> dict:
        return planar_marks(self.task, GOAL_TOLERANCE)

    def _draw_task(self, scene: mujoco.MjvScene) -> None:
        """The goal as a disk of the success radius; a direction as an arrow above the torso, which it follows."""
        marks = self.task_marks()
        if "goal" in marks:
            draw_disk(scene, marks["goal"], marks["goal_radius"], GOAL_RGBA)
        if "direction" in marks:
            x, y = self.xy()
            draw_arrow(scene, (x, y, 1.2), marks["direction"], length=1.0, width=0.04, rgba=DIRECTION_RGBA)

    def contact_forces(self) -> np.ndarray:
        """clip(cfrc_ext, −1, 1) after the last step, shape (14, 6)."""
        return self._contact.copy()

    def _refresh_contact(self) -> None:
        _clip(self._cfrc, -1.0, 1.0, out=self._contact)

    def _observe(self) -> np.ndarray:
        self._refresh_contact()
        return self._observation()

    def _observation(self) -> np.ndarray:
        """The observation from qpos, qvel and the clipped contact forces (already refreshed)."""
        if self.observe_position:
            return np.concatenate((self._qpos, self._qvel, self._contact_flat))
        return np.concatenate((self._qpos_tail, self._qvel))

    def _apply_task(self, task: Task) -> None:
        self._reward = planar_reward(task, self.reward_mode, dt=self.dt, goal_tolerance=GOAL_TOLERANCE,
                                     goal_bonus=GOAL_BONUS, goal_norm=1)
        self._ctrl_weight, self._survive, self._terminates = _cost_terms(task.type, self.reward_mode)

    def _reset_state(self) -> np.ndarray:
        self._reset_with_noise(self.reset_noise_scale)
        mujoco.mj_rnePostConstraint(self.model, self.data)
        return self._observe()

    def _transition(self, action: np.ndarray):
        x0, y0 = self._qpos_xy.tolist()
        if self._simulate(action):
            return self._diverged()
        contact = self._contact_flat
        self._refresh_contact()
        x1, y1, z = self._qpos_head.tolist()
        reward, info = self._reward(x0, y0, x1, y1)
        ctrl = self._ctrl_weight * sum_of_squares(action.tolist())
        contact_cost = CONTACT_COST_WEIGHT * float(contact.dot(contact))
        info["reward_ctrl"] = -ctrl
        info["reward_contact"] = -contact_cost
        info["reward_survive"] = self._survive
        reward = reward - ctrl - contact_cost + self._survive
        terminated = self._terminates and not (HEALTHY_Z_RANGE[0] <= z <= HEALTHY_Z_RANGE[1])
        return self._observation(), reward, terminated, False, info

    # The vector env's path: the same step for a batch of envs, as arrays.
    @classmethod
    def batch_tasks(cls, envs: Sequence[AntEnv]) -> dict:
        first = envs[0]
        terms = np.array([_cost_terms(env.task.type, first.reward_mode) for env in envs])
        return {"planar": PlanarBatch([env.task for env in envs], first.reward_mode, dt=first.dt,
                                      goal_tolerance=GOAL_TOLERANCE, goal_bonus=GOAL_BONUS, goal_norm=1),
                "ctrl_weight": terms[:, 0], "survive": terms[:, 1], "terminates": terms[:, 2].astype(bool)}

    @classmethod
    def batch_readouts(cls, env: AntEnv) -> list[np.ndarray]:
        return [env._cfrc]

    @classmethod
    def batch_transition(cls, envs, tasks: dict, qpos0, qpos, qvel, actions, readouts):
        contact = _clip(readouts, -1.0, 1.0)  # readouts: cfrc_ext, (n, 84)
        reward, info = tasks["planar"].reward(qpos0[:, :2], qpos[:, :2])
        ctrl = tasks["ctrl_weight"] * batch_sum_of_squares(actions)
        # A batched matmul of each row with itself: the same bits as one env's `contact.dot(contact)`.
        contact_cost = CONTACT_COST_WEIGHT * np.matmul(contact[:, None, :], contact[:, :, None])[:, 0, 0]
        everyone = np.ones(len(envs), bool)
        info.update(reward_ctrl=-ctrl, _reward_ctrl=everyone, reward_contact=-contact_cost,
                    _reward_contact=everyone, reward_survive=tasks["survive"], _reward_survive=everyone)
        reward = reward - ctrl - contact_cost + tasks["survive"]
        z = qpos[:, 2]
        terminated = tasks["terminates"] & ~((HEALTHY_Z_RANGE[0] <= z) & (z <= HEALTHY_Z_RANGE[1]))
        if envs[0].observe_position:
            obs = np.concatenate((qpos, qvel, contact), axis=1)
        else:
            obs = np.concatenate((qpos[:, 2:], qvel), axis=1)
        return obs, reward, terminated, info
