"""reports/tools/task_inference.py: the probe's own arithmetic (its PEARL side needs a checkpoint)."""

import importlib.util
from pathlib import Path

import numpy as np

_PATH = Path(__file__).parents[2] / "reports" / "tools" / "task_inference.py"
_spec = importlib.util.spec_from_file_location("task_inference", _PATH)
task_inference = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(task_inference)


def test_goal_from_context_solves_exact_distance_rewards():
    rng = np.random.default_rng(0)
    goal = np.array([1.3, -2.1])
    xy = rng.normal(scale=0.15, size=(64, 2))  # positions as close together as PEARL's contexts
    rewards = -np.linalg.norm(xy - goal, axis=1)
    np.testing.assert_allclose(task_inference.goal_from_context(xy, rewards), goal, atol=1e-4)


def test_r2_finds_a_linear_code_and_not_noise():
    rng = np.random.default_rng(0)
    x = rng.normal(size=(60, 5))
    y = x[:, :2] @ np.array([[1.0, -0.5], [0.3, 2.0]]) + 0.01 * rng.normal(size=(60, 2))
    assert task_inference.linear_r2(x, y) > 0.99
    assert task_inference.loo_r2(x, y) > 0.9
    assert task_inference.linear_r2(x, rng.normal(size=(60, 2))) < 0.1
