"""The planar navigation task types, 'dir' and 'goal', shared by the point, wheel and ant families.

Each family's docstring is the spec of its own coefficients; this module is the one implementation
of the reward formulas they share. A reward function takes the body's xy position before and after
a step and returns ``(reward, info)``, where ``info`` holds the ``reward_<term>`` entries (they add
up to the reward) and, for 'goal', ``success``. The control cost is the family's, added on top.

| type | parameter | original reward | balanced reward |
| --- | --- | --- | --- |
| dir | ``direction`` θ | v·(cos θ, sin θ) | same |
| goal | ``goal`` g (x, y) | −‖xy − g‖ | (‖xy₀ − g‖ − ‖xy₁ − g‖)/dt outside the goal; ``goal_bonus`` inside |

v is the position change over the step divided by dt, as in PEARL's ant-dir. The balanced goal
reward is the velocity component toward the goal, measured as the drop in distance per second so
that it telescopes (driving away and back again earns nothing); once within ``goal_tolerance`` of
the goal it is a constant ``goal_bonus`` per step, set by each family to its top speed, so staying
at the goal earns what full-speed driving earns and stopping is the optimal behaviour there.
"""

from __future__ import annotations

import math
from collections.abc import Callable

from mtbench.task import Task

PlanarReward = Callable[[float, float, float, float], tuple[float, dict]]


def planar_reward(task: Task, reward_mode: str, *, dt: float, goal_tolerance: float,
                  goal_bonus: float) -> PlanarReward:
    """The reward function ``(x0, y0, x1, y1) -> (reward, info)`` of a 'dir' or 'goal' task."""
    if task.type == "dir":
        theta = task.params["direction"]
        cx, cy = math.cos(theta) / dt, math.sin(theta) / dt

        def dir_reward(x0, y0, x1, y1):
            progress = (x1 - x0) * cx + (y1 - y0) * cy
            return progress, {"reward_progress": progress}
        return dir_reward

    if task.type != "goal":
        raise ValueError(f"planar task type {task.type!r} is not one of ('dir', 'goal')")
    gx, gy = task.params["goal"]

    if reward_mode == "original":
        def goal_distance_reward(x0, y0, x1, y1):
            distance = math.hypot(x1 - gx, y1 - gy)
            return -distance, {"reward_distance": -distance, "success": distance <= goal_tolerance}
        return goal_distance_reward

    def goal_progress_reward(x0, y0, x1, y1):
        distance = math.hypot(x1 - gx, y1 - gy)
        if distance <= goal_tolerance:
            return goal_bonus, {"reward_progress": 0.0, "reward_at_goal": goal_bonus, "success": True}
        progress = (math.hypot(x0 - gx, y0 - gy) - distance) / dt
        return progress, {"reward_progress": progress, "reward_at_goal": 0.0, "success": False}
    return goal_progress_reward


def wrap_angle(angle: float) -> float:
    """``angle`` in [-π, π)."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi
