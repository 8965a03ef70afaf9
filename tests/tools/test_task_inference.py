"""reports/tools/task_inference.py: the probe's own arithmetic (its PEARL side needs a checkpoint)."""

import importlib.util
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import torch

from baselines.networks import ContextEncoder, PooledContextEncoder
from mtbench.task import Task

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



def test_supervised_goal_error_learns_goals_from_informative_contexts():
    # Contexts spread over metres determine the goal: the supervised encoder must beat the constant guess.
    rng = np.random.default_rng(0)
    goals = rng.uniform(-2, 2, size=(60, 2))
    tasks = [Task("goal", {"goal": [float(x), float(y)]}, index=i, split="train") for i, (x, y) in enumerate(goals)]

    class Replay:
        def sample(self, indices, n, rng):
            xy = rng.uniform(-3, 3, size=(len(indices), n, 2)).astype(np.float32)
            rewards = -np.linalg.norm(xy - goals[indices][:, None], axis=-1, keepdims=True).astype(np.float32)
            return {"obs": xy, "actions": np.zeros((len(indices), n, 0), np.float32), "rewards": rewards}

    encoder = ContextEncoder(3, (32,) * 3, 4)  # the run's encoder: its form and input width are read
    algo = SimpleNamespace(enc_replay=Replay(), agent=SimpleNamespace(encoder=encoder))
    cfg = SimpleNamespace(embedding_batch_size=16, encoder_size=32, latent_size=4, use_next_obs_in_context=False,
                          encoder="product")
    held_out, _, constant = task_inference.supervised_goal_error(algo, cfg, tasks, rng, steps=300)
    assert held_out < 0.5 * constant, (held_out, constant)
    # A run with encoder=pooled is checked with a fresh encoder of its own form (a deep set), which learns too.
    algo.agent.encoder, cfg.encoder = PooledContextEncoder(3, (32,) * 3, 4), "pooled"
    held_out, _, constant = task_inference.supervised_goal_error(algo, cfg, tasks, rng, steps=300)
    assert held_out < 0.5 * constant, (held_out, constant)
