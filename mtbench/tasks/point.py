"""Point: a 2-D point with velocity actions that moves in a direction or to a goal and stays there.

The cheap distribution of mtbench (pure numpy, no MuJoCo), modelled on PEARL's point robot
(oyster ``rlkit/envs/point_robot.py``): baseline tests learn on it in minutes. Ids:
``mtbench/PointDir-v0`` (dir), ``mtbench/PointGoal-v0`` (goal), ``mtbench/PointDirGoal-v0``
(dir, goal, alternating within each split).

## Task types

| type | parameter and range | original reward | balanced reward | success |
| --- | --- | --- | --- | --- |
| dir | ``direction`` θ ~ U[0, 2π) | v·(cos θ, sin θ) | same | none |
| goal | ``goal`` ~ U[-1.0, 1.0]² | −‖p − g‖ | (d₀ − d₁)/dt while d₁ > 0.1; 1.0 once d₁ ≤ 0.1 | d₁ ≤ 0.1 |

p is the position after the step, v = (p₁ − p₀)/dt with dt = 0.1, d₀ and d₁ the distances to the
goal before and after the step. There is no control cost (PEARL's point robot has none). The
terms are in ``info["reward_progress"]``, ``info["reward_distance"]`` (original goal) and
``info["reward_at_goal"]`` (balanced goal); see :mod:`mtbench.tasks.planar`.

Defaults, and why: 20-step episodes, goals on U[-1, 1]² and 80 train / 20 test tasks, all as
PEARL's point-robot config; a step moves at most 0.1 (PEARL's action bound), so the farthest goal
is 15 steps away and a 'goal' task still has time to stop; ``goal_tolerance`` 0.1 is one full
step, so the oracle can always land inside; ``goal_bonus`` 1.0 is the top speed, so a solved goal
task and a solved dir task both earn about 20 per episode in balanced mode.

## Task features

``task_distribution.task_features(task)`` (what ``mtbench.TaskFeaturesObservation`` appends, for
known-task and multi-task agents; meta-RL agents never see it) is the one-hot of the type over
``types``, then one block per type in ``types`` order, the task's own filled and the others zero.
Blocks: dir (cos θ, sin θ); goal the goal's (x, y), in [-1, 1]². Lengths: ``mtbench/PointDir-v0`` 3,
``mtbench/PointGoal-v0`` 3, ``mtbench/PointDirGoal-v0`` 6.

## Observation (2)

| index | quantity |
| --- | --- |
| 0, 1 | position x, y |

## Action (2)

A velocity command a ∈ [-1, 1]²; the point moves by dt · 1.0 · a / max(1, ‖a‖), at most 0.1 per
step in any direction. Out-of-range finite actions are first clipped to the box; NaN, infinity or
the wrong shape raise ValueError.

## Episode

Starts at the origin (as PEARL's point robot); never terminates; truncated at 20 steps.

## Provenance and deliberate deviations

PEARL clips each action component to ±0.1, so it moves √2 faster along diagonals; mtbench caps the
speed instead, so every direction of a 'dir' task has the same best return. The original 'goal'
reward is PEARL's; 'dir' and the balanced goal reward are mtbench's, shared with the Wheel family.

## Rendering

No physics engine, so no MuJoCo frame: ``render_mode="rgb_array"`` draws a top-down picture with
numpy (``width`` × ``height`` pixels, default 240), the square ±2.2 of the start, which holds every
point a 20-step episode can reach: a 0.5 grid, the point (dark red), a 'goal' task's tolerance
disk (green) and a 'dir' task's direction as a blue arrow from the start. Drawing reads the state
only.

## Version history

- v0: first release.
"""

from __future__ import annotations

import math

import numpy as np
from gymnasium import spaces

from mtbench.task import Task, TaskDistribution, angle_task, square_goal_task
from mtbench.task_env import TaskEnv, family_options, float_option, int_option, type_names
from mtbench.tasks.planar import PlanarBatch, planar_marks, planar_reward

TYPES = ("dir", "goal")
OBS_DIM = 2
ACT_DIM = 2
DT = 0.1
MAX_SPEED = 1.0
MAX_EPISODE_STEPS = 20
GOAL_HALF_WIDTH = 1.0
GOAL_TOLERANCE = 0.1
GOAL_BONUS = 1.0
NUM_TRAIN_TASKS = 80
NUM_TEST_TASKS = 20

VIEW_HALF_WIDTH = 2.2  # the rendered square's half side: the reach of a 20-step episode (2.0), and a margin
_BACKGROUND, _GRID = (235, 235, 235), (205, 205, 205)
_GOAL, _DIRECTION, _POINT = (51, 204, 77), (51, 128, 230), (150, 30, 30)

_TASK_TYPES = {"dir": angle_task("dir"), "goal": square_goal_task("goal", GOAL_HALF_WIDTH)}


def task_distribution(types=TYPES, *, num_train_tasks=NUM_TRAIN_TASKS, num_test_tasks=NUM_TEST_TASKS,
                      seed=0) -> TaskDistribution:
    """The Point family's distribution over ``types`` (a subset of ``TYPES``)."""
    types = type_names(types)
    unknown = [t for t in types if t not in _TASK_TYPES]
    if unknown or not types:
        raise ValueError(f"Point task types {list(types)} must be a non-empty subset of {TYPES}")
    return TaskDistribution("point-" + "-".join(types), [_TASK_TYPES[t] for t in types],
                            num_train_tasks=num_train_tasks, num_test_tasks=num_test_tasks, seed=seed)


@family_options
class PointEnv(TaskEnv):
    """The Point family (module docstring: the spec). Options are keyword arguments of gym.make."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": int(1 / DT)}

    def __init__(self, types=TYPES, *, reward_mode: str = "original", num_train_tasks: int = NUM_TRAIN_TASKS,
                 num_test_tasks: int = NUM_TEST_TASKS, task_seed: int = 0,
                 goal_tolerance: float = GOAL_TOLERANCE, goal_bonus: float = GOAL_BONUS,
                 render_mode: str | None = None, width: int = 240, height: int = 240):
        self._width, self._height = int_option("width", width), int_option("height", height)
        self.goal_tolerance = float_option("goal_tolerance", goal_tolerance)
        self.goal_bonus = float_option("goal_bonus", goal_bonus)
        self.dt = DT
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(OBS_DIM,), dtype=np.float64)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(ACT_DIM,), dtype=np.float64)
        self._position = (0.0, 0.0)
        self._reward = None
        dist = task_distribution(types, num_train_tasks=num_train_tasks, num_test_tasks=num_test_tasks, seed=task_seed)
        super().__init__(dist, reward_mode, render_mode)

    def xy(self) -> tuple[float, float]:
        """The point's position."""
        return self._position

    def body_pose(self) -> dict[str, float]:
        x, y = self._position
        return {"x": x, "y": y}

    def task_marks(self) -> dict:
        return planar_marks(self.task, self.goal_tolerance)

    def _apply_task(self, task: Task) -> None:
        self._reward = planar_reward(task, self.reward_mode, dt=DT, goal_tolerance=self.goal_tolerance,
                                     goal_bonus=self.goal_bonus)

    def _reset_state(self) -> np.ndarray:
        self._position = (0.0, 0.0)
        return np.array(self._position)

    def _transition(self, action: np.ndarray):
        ax, ay = action.tolist()
        scale = DT * MAX_SPEED / max(1.0, math.hypot(ax, ay))
        x0, y0 = self._position
        x1, y1 = x0 + scale * ax, y0 + scale * ay
        self._position = (x1, y1)
        reward, info = self._reward(x0, y0, x1, y1)
        return np.array(self._position), reward, False, False, info

    def render(self) -> np.ndarray:
        """The top-down picture of the module docstring's "Rendering", (height, width, 3) uint8."""
        if self.render_mode is None:
            raise RuntimeError("render() needs a render_mode; make the env with render_mode='rgb_array'")
        w, h = self._width, self._height
        metres = 2 * VIEW_HALF_WIDTH / min(w, h)  # per pixel
        x = (np.arange(w) + 0.5 - w / 2) * metres
        y = (h / 2 - np.arange(h) - 0.5) * metres
        x, y = np.meshgrid(x, y)
        frame = np.empty((h, w, 3), np.uint8)
        frame[:] = _BACKGROUND
        grid = (np.abs(x - 0.5 * np.round(x / 0.5)) < metres / 2) | (np.abs(y - 0.5 * np.round(y / 0.5)) < metres / 2)
        frame[grid] = _GRID
        marks = self.task_marks()
        if "goal" in marks:
            gx, gy = marks["goal"]
            frame[(x - gx) ** 2 + (y - gy) ** 2 <= max(marks["goal_radius"], 2 * metres) ** 2] = _GOAL
        if "direction" in marks:
            cx, cy = math.cos(marks["direction"]), math.sin(marks["direction"])
            along, across = x * cx + y * cy, np.abs(y * cx - x * cy)
            shaft = (along >= 0) & (along <= 0.8) & (across <= max(0.03, metres))
            head = (along > 0.8) & (along <= 1.0) & (across <= 0.5 * (1.0 - along))  # a triangle, 0.2 long
            frame[shaft | head] = _DIRECTION
        px, py = self._position
        frame[(x - px) ** 2 + (y - py) ** 2 <= max(0.07, 2 * metres) ** 2] = _POINT
        return frame

    def oracle(self):
        """The scripted controller for the current task (see :func:`mtbench.oracle_policy`)."""
        return PointOracle(self)

    def relabel_rewards(self, tasks, obs, actions, next_obs) -> np.ndarray:
        """See :meth:`mtbench.TaskEnv.relabel_rewards`: the planar reward of the observed positions."""
        tasks, obs, actions, next_obs = self._relabel_inputs(tasks, obs, actions, next_obs)
        t, n = obs.shape[:2]
        planar = PlanarBatch.relabelled(tasks, n, self.reward_mode, dt=DT, goal_tolerance=self.goal_tolerance,
                                        goal_bonus=self.goal_bonus)
        return planar.reward(obs.reshape(t * n, 2), next_obs.reshape(t * n, 2))[0].reshape(t, n)


class PointOracle:
    """Move at top speed along the direction, or straight to the goal, landing on it exactly."""

    def __init__(self, env: PointEnv):
        self.env = env

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        task = self.env.task
        if task.type == "dir":
            theta = task.params["direction"]
            return np.array([math.cos(theta), math.sin(theta)])
        x, y = np.asarray(obs, dtype=np.float64).tolist()
        gx, gy = task.params["goal"]
        dx, dy = (gx - x) / (DT * MAX_SPEED), (gy - y) / (DT * MAX_SPEED)
        norm = max(1.0, math.hypot(dx, dy))
        return np.array([dx / norm, dy / norm])
