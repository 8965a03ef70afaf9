"""Every scripted oracle beats a random policy by a wide margin on every task type and reward mode."""

import gymnasium as gym
import numpy as np
import pytest

import mtbench
from mtbench.rollout import episode_return, random_policy
from tests.conftest import ORACLE_IDS

TASKS_PER_TYPE = 4
# Meta-World: 500-step episodes of its own Python rewards, and both reward modes are Meta-World's
# own reward (tests/tasks/test_metaworld.py checks that), so one mode and two tasks per type.
CASES = [(env_id, mode) for env_id in ORACLE_IDS for mode in mtbench.REWARD_MODES
         if mtbench.env_info(env_id).family != "metaworld" or mode == "original"]
# The margin, as a fraction of an episode's largest per-step reward scale (steps × top speed):
# the oracle's mean return beats the random mean by at least this much.
MIN_MARGIN = 0.25


@pytest.mark.parametrize("env_id, reward_mode", CASES)
def test_oracle_beats_random_on_every_type(env_id, reward_mode, make_env):
    env = make_env(env_id, reward_mode=reward_mode)
    oracle = mtbench.oracle_policy(env)
    dist = env.unwrapped.task_distribution
    scale = mtbench.env_info(env_id).max_episode_steps * 1.0  # top speed is 1 per second in both families
    per_type = 2 if mtbench.env_info(env_id).family == "metaworld" else TASKS_PER_TYPE
    for task_type in dist.test_types:
        tasks = [t for t in dist.test_tasks if t.type == task_type][:per_type]
        oracle_results = [episode_return(env, oracle, t, seed=i) for i, t in enumerate(tasks)]
        random_returns = [episode_return(env, random_policy(env, i), t, seed=i)[0] for i, t in enumerate(tasks)]
        oracle_returns = [r for r, _ in oracle_results]
        if mtbench.env_info(env_id).family == "metaworld":
            # Random flailing closes an open drawer now and then (drawer-close-v3: 4741 against the
            # scripted policy's 4221 on one test task), so per task only success is asked of it.
            assert all(success for _, success in oracle_results), (task_type, oracle_results)
        else:
            assert min(oracle_returns) > max(random_returns), (task_type, oracle_returns, random_returns)
        assert np.mean(oracle_returns) - np.mean(random_returns) >= MIN_MARGIN * scale, (
            task_type, oracle_returns, random_returns)
        if task_type == "goal":
            assert all(success for _, success in oracle_results), "the oracle must end every goal episode at the goal"


def test_oracle_follows_task_switches(make_env):
    env = make_env("mtbench/PointDirGoal-v0")
    policy = mtbench.oracle_policy(env)
    dist = env.unwrapped.task_distribution
    obs, _ = env.reset(options={"task": dist.train_tasks[0]})
    dir_action = policy(obs)
    obs, _ = env.reset(options={"task": dist.train_tasks[1]})
    assert not np.allclose(dir_action, policy(obs))


def test_a_family_without_an_oracle_gets_a_clear_error():
    env = gym.make("CartPole-v1")
    with pytest.raises(ValueError, match=r"CartPoleEnv has no scripted oracle; families with one: \['metaworld', 'point', 'pusher', 'wheel'\]"):
        mtbench.oracle_policy(env)
