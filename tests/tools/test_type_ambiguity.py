"""reports/yardstick/probes/type_ambiguity.py: the best 'dir' fit recovers a 'dir' task and tells a near goal apart."""

import importlib.util
import math
from pathlib import Path

import gymnasium as gym
import numpy as np

import mtbench  # noqa: F401  (registers the ids)
from mtbench.task import Task

_PATH = Path(__file__).parents[2] / "reports" / "yardstick" / "probes" / "type_ambiguity.py"
_spec = importlib.util.spec_from_file_location("type_ambiguity", _PATH)
type_ambiguity = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(type_ambiguity)


def test_a_dir_tasks_own_rewards_give_its_direction_and_a_close_goal_is_told_apart():
    env = gym.make(type_ambiguity.ENV_ID, reward_mode="balanced", max_episode_steps=type_ambiguity.STEPS)
    try:
        dist, dt = env.unwrapped.task_distribution, env.unwrapped.dt
        direction = next(t for t in dist.test_tasks if t.type == "dir")
        positions, rewards = type_ambiguity.exploration(env, direction, seed=0)
        assert positions.shape == (type_ambiguity.STEPS + 1, 2) and rewards.shape == (type_ambiguity.STEPS,)
        theta, r2 = type_ambiguity.best_direction(positions, rewards, dt)
        assert r2 > 0.999  # a 'dir' task's progress term is exactly (p1 - p0).u / dt
        assert abs((math.degrees(theta - direction.params["direction"]) + 180) % 360 - 180) <= 1.0
        # Synthetic: a goal the path drives through leaves rewards no direction explains; a far one, nearly.
        speed = np.repeat(np.random.default_rng(0).uniform(0.0, 1.0, 8), 25) * dt  # held actions: the speed varies
        path = np.c_[np.r_[0.0, np.cumsum(speed)], np.zeros(201)]
        def goal_rewards(goal):
            d = np.linalg.norm(path - goal, axis=1)
            return (d[:-1] - d[1:]) / dt
        _, r2_near = type_ambiguity.best_direction(path, goal_rewards(np.array([path[100, 0], 0.05])), dt)
        _, r2_far = type_ambiguity.best_direction(path, goal_rewards(np.array([30.0, 1.0])), dt)
        assert r2_near < 0.5 < 0.99 < r2_far
    finally:
        env.close()
