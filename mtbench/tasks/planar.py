"""The planar navigation task types, 'dir' and 'goal', shared by the point, wheel and ant families.

Each family's docstring is the spec of its own coefficients; this module is the one implementation
of the reward formulas they share, for one env (Python floats, :func:`planar_reward`) and for a
batch of envs (numpy arrays, :class:`PlanarBatch`); a test checks that the two agree. A reward
function takes the body's xy position before and after a step and returns ``(reward, info)``,
where ``info`` holds the ``reward_<term>`` entries (they add up to the reward) and, for 'goal',
``success``. Control and contact costs are the family's, added on top.

| type | parameter | original reward | balanced reward |
| --- | --- | --- | --- |
| dir | ``direction`` θ | v·(cos θ, sin θ) | same |
| goal | ``goal`` g (x, y) | −‖xy − g‖ (L2, or L1 for the Ant as PEARL) | (‖xy₀ − g‖ − ‖xy₁ − g‖)/dt outside the goal; ``goal_bonus`` inside |

v is the position change over the step divided by dt, as in PEARL's ant-dir. The balanced goal
reward is the velocity component toward the goal, measured as the drop in distance per second so
that it telescopes (driving away and back again earns nothing); once within ``goal_tolerance`` of
the goal it is a constant ``goal_bonus`` per step, set by each family to its top speed, so staying
at the goal earns what full-speed driving earns and stopping is the optimal behaviour there.
A consequence for meta-learners: far from its goal a balanced 'goal' task rewards the same
transitions as the 'dir' task along the goal's bearing, so the type shows in a context only near
the goal (on Wheel-Dir-Goal, exploration episodes from the start are a median R² 0.985 explained by
the best 'dir' task: ``reports/yardstick/probes/type_ambiguity.txt``); in original mode a 'goal'
reward is a negative distance, unlike any 'dir' reward wherever the body is.
Forward/backward types are 'dir' with θ fixed to 0 or π (:data:`FIXED_DIRECTIONS`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np

from mtbench.task import Task

PlanarReward = Callable[[float, float, float, float], tuple[float, dict]]
FIXED_DIRECTIONS = {"forward": 0.0, "backward": math.pi}


def direction_of(task: Task) -> float | None:
    """θ of a 'dir', 'forward' or 'backward' task; None for a 'goal' task."""
    if task.type == "dir":
        return task.params["direction"]
    return FIXED_DIRECTIONS.get(task.type)


def planar_marks(task: Task, goal_tolerance: float) -> dict:
    """What a planar task points at (``TaskEnv.task_marks``): its direction, or its goal and tolerance."""
    theta = direction_of(task)
    if theta is not None:
        return {"direction": theta}
    return {"goal": list(task.params["goal"]), "goal_radius": goal_tolerance}


def planar_reward(task: Task, reward_mode: str, *, dt: float, goal_tolerance: float, goal_bonus: float,
                  goal_norm: int = 2) -> PlanarReward:
    """The reward function ``(x0, y0, x1, y1) -> (reward, info)`` of a planar task."""
    theta = direction_of(task)
    if theta is not None:
        cx, cy = math.cos(theta) / dt, math.sin(theta) / dt

        def dir_reward(x0, y0, x1, y1):
            progress = (x1 - x0) * cx + (y1 - y0) * cy
            return progress, {"reward_progress": progress}
        return dir_reward

    if task.type != "goal":
        raise ValueError(f"planar task type {task.type!r} is not one of ('dir', 'goal', 'forward', 'backward')")
    gx, gy = task.params["goal"]

    if reward_mode == "original":
        def goal_distance_reward(x0, y0, x1, y1):
            dx, dy = x1 - gx, y1 - gy
            distance = math.sqrt(dx * dx + dy * dy)
            cost = distance if goal_norm == 2 else abs(dx) + abs(dy)
            return -cost, {"reward_distance": -cost, "success": distance <= goal_tolerance}
        return goal_distance_reward

    def goal_progress_reward(x0, y0, x1, y1):
        dx, dy, dx0, dy0 = x1 - gx, y1 - gy, x0 - gx, y0 - gy
        distance = math.sqrt(dx * dx + dy * dy)
        if distance <= goal_tolerance:
            return goal_bonus, {"reward_progress": 0.0, "reward_at_goal": goal_bonus, "success": True}
        progress = (math.sqrt(dx0 * dx0 + dy0 * dy0) - distance) / dt
        return progress, {"reward_progress": progress, "reward_at_goal": 0.0, "success": False}
    return goal_progress_reward


class PlanarBatch:
    """The planar rewards of a batch of tasks, as arrays (the vector env's path).

    Built once per task assignment; :meth:`reward` then costs a handful of numpy operations for
    the whole batch. Infos follow gymnasium's vector convention: ``info[key]`` is an array over
    envs and ``info["_" + key]`` masks the envs that have the key.
    """

    def __init__(self, tasks: Sequence[Task], reward_mode: str, *, dt: float, goal_tolerance: float,
                 goal_bonus: float, goal_norm: int = 2):
        n = len(tasks)
        self.dt, self.goal_tolerance, self.goal_bonus, self.goal_norm = dt, goal_tolerance, goal_bonus, goal_norm
        self.is_goal = np.array([t.type == "goal" for t in tasks])
        self.is_dir = ~self.is_goal
        self.balanced = reward_mode == "balanced"
        self.direction = np.zeros((n, 2))
        self.goal = np.zeros((n, 2))
        for i, task in enumerate(tasks):
            theta = direction_of(task)
            if theta is None:
                self.goal[i] = task.params["goal"]
            else:
                self.direction[i] = (math.cos(theta) / dt, math.sin(theta) / dt)

    @classmethod
    def relabelled(cls, tasks: Sequence[Task], n: int, reward_mode: str, **coefficients) -> PlanarBatch:
        """The batch of ``len(tasks) * n`` rows whose rows ``i*n`` to ``i*n + n - 1`` are ``tasks[i]``
        (:meth:`mtbench.TaskEnv.relabel_rewards`' layout), built from ``len(tasks)`` tasks."""
        batch = cls(tasks, reward_mode, **coefficients)
        for name in ("is_goal", "is_dir", "direction", "goal"):
            setattr(batch, name, np.repeat(getattr(batch, name), n, axis=0))
        return batch

    def reward(self, xy0: np.ndarray, xy1: np.ndarray) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """``(reward, info)`` for positions ``xy0`` and ``xy1`` of shape (n, 2)."""
        delta = xy1 - xy0
        progress_dir = delta[:, 0] * self.direction[:, 0] + delta[:, 1] * self.direction[:, 1]
        offset = xy1 - self.goal
        distance = _norm(offset)
        success = distance <= self.goal_tolerance
        info = {}
        if self.balanced:
            before = xy0 - self.goal
            progress_goal = (_norm(before) - distance) / self.dt
            progress_goal[success] = 0.0
            at_goal = np.where(success, self.goal_bonus, 0.0)
            progress = np.where(self.is_goal, progress_goal, progress_dir)
            reward = progress + np.where(self.is_goal, at_goal, 0.0)
            info["reward_progress"], info["_reward_progress"] = progress, np.ones(len(progress), bool)
            info["reward_at_goal"], info["_reward_at_goal"] = np.where(self.is_goal, at_goal, 0.0), self.is_goal
        else:
            cost = distance if self.goal_norm == 2 else np.abs(offset[:, 0]) + np.abs(offset[:, 1])
            reward = np.where(self.is_goal, -cost, progress_dir)
            info["reward_progress"], info["_reward_progress"] = np.where(self.is_dir, progress_dir, 0.0), self.is_dir
            info["reward_distance"], info["_reward_distance"] = np.where(self.is_goal, -cost, 0.0), self.is_goal
        info["success"], info["_success"] = success & self.is_goal, self.is_goal
        return reward, info


def _norm(xy: np.ndarray) -> np.ndarray:
    # sqrt(x*x + y*y) rather than hypot: numpy's and Python's hypot differ in the last bit, and the
    # batch path must give exactly what one env gives.
    return np.sqrt(xy[:, 0] * xy[:, 0] + xy[:, 1] * xy[:, 1])


def wrap_angle(angle: float) -> float:
    """``angle`` in [-π, π)."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi
