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
    # Without the bottleneck's weighting (the mean of the factors' means) the same contexts are learnable too.
    held_out, _, constant = task_inference.supervised_goal_error(algo, cfg, tasks, rng, steps=300, bottleneck=False)
    assert held_out < 0.5 * constant, (held_out, constant)
    # A run with encoder=pooled is checked with a fresh encoder of its own form (a deep set), which learns too.
    algo.agent.encoder, cfg.encoder = PooledContextEncoder(3, (32,) * 3, 4), "pooled"
    held_out, _, constant = task_inference.supervised_goal_error(algo, cfg, tasks, rng, steps=300)
    assert held_out < 0.5 * constant, (held_out, constant)


def test_type_accuracy_reads_a_type_code_and_not_noise():
    rng = np.random.default_rng(0)
    labels = np.repeat([0, 1], 30)
    coded = rng.normal(size=(60, 5)) * 0.3
    coded[:, 2] += np.where(labels == 1, 1.0, -1.0)  # one latent dimension holds the type
    assert task_inference.type_accuracy(coded, labels) > 0.95
    assert task_inference.type_accuracy(rng.normal(size=(60, 5)), labels) < 0.75
    # One type on a ring round the other: no line separates them, the code's radius does.
    angle, radius = rng.uniform(0, 2 * np.pi, 60), np.where(labels == 1, 2.0, 0.5) + 0.1 * rng.normal(size=60)
    ring = np.c_[radius * np.cos(angle), radius * np.sin(angle), rng.normal(size=(60, 3))]
    assert task_inference.type_accuracy(ring, labels) > 0.9


def test_by_type_splits_returns_and_scores_each_type_on_its_own_block():
    from mtbench.tasks import wheel

    dist = wheel.task_distribution(("dir", "goal"))  # Wheel-Dir-Goal's
    tasks = list(dist.test_tasks)
    kinds = sorted({t.type for t in tasks})
    assert len(kinds) == 2
    refs = [{"random": 0.0, "oracle": 10.0} for _ in tasks]
    returns = [10.0 if t.type == "dir" else 0.0 for t in tasks]  # dir solved, goal at random
    # A posterior that holds each goal's (x, y) and nothing of the directions.
    mu = torch.tensor(np.stack([np.r_[t.params["goal"], 0.0, 0.0] if t.type == "goal" else
                                np.r_[0.0, 0.0, np.random.default_rng(t.index).normal(size=2)] for t in tasks]),
                      dtype=torch.float32)
    rows = {kind: (n, score, r2) for kind, n, score, r2 in task_inference.by_type(dist, tasks, returns, refs, mu)}
    assert set(rows) == {"dir", "goal"}
    assert rows["dir"][0] + rows["goal"][0] == len(tasks)
    assert rows["dir"][1] == 1.0 and rows["goal"][1] == 0.0
    assert rows["goal"][2] > 0.95 and rows["dir"][2] < 0.5
    assert all(r2 is None for *_, r2 in task_inference.by_type(dist, tasks, returns, refs, None))


def test_effective_transitions_counts_the_factors_a_product_listens_to():
    var = torch.ones(2, 64, 3)
    var[1, 0, 0] = 1e-4  # in the second context one factor is 10^4 times surer on the first dimension
    n_eff = task_inference.effective_transitions(var)
    np.testing.assert_allclose(n_eff[0].numpy(), 64.0, rtol=1e-5)
    assert 1.0 <= float(n_eff[1, 0]) < 1.02
    np.testing.assert_allclose(n_eff[1, 1:].numpy(), 64.0, rtol=1e-5)
