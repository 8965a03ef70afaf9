"""reports/yardstick/probes/goal_error.py: the oracle told the true goal scores 1, and a wrong goal costs it."""

import importlib.util
from pathlib import Path

import gymnasium as gym
import numpy as np

import mtbench  # noqa: F401  (registers the ids)
from baselines import runner

_PATH = Path(__file__).parents[2] / "reports" / "yardstick" / "probes" / "goal_error.py"
_spec = importlib.util.spec_from_file_location("goal_error", _PATH)
goal_error = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(goal_error)


def test_the_told_oracle_is_the_reference_and_an_error_lowers_its_score():
    env = gym.make(goal_error.ENV_ID, max_episode_steps=200)
    try:
        tasks = env.unwrapped.task_distribution.test_tasks[:3]
        refs = runner.reference_returns(goal_error.ENV_ID, "original", tasks, 200)["tasks"]
        rng = np.random.default_rng(0)
        exact = goal_error.normalised_with_error(env, tasks, refs, 0.0, 3, rng)
        np.testing.assert_allclose(exact, 1.0, atol=1e-9)  # the same episodes as the references' oracle
        wrong = goal_error.normalised_with_error(env, tasks, refs, 2.0, 2, rng)
        assert np.mean(wrong) < 0.8 and all(w < 1.0 for w in wrong), wrong
        assert env.unwrapped.task.params["goal"] == tasks[-1].params["goal"]  # the env itself was never told the error
    finally:
        env.close()
