"""TaskFeaturesObservation on every id: the env's observation with the current task's features appended."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces

import mtbench
from tests.conftest import ALL_IDS
from tests.helpers import check_env_strictly, rollout


@pytest.mark.parametrize("env_id", ALL_IDS)
def test_the_space_is_the_env_s_widened_by_the_features(env_id, make_env):
    inner = make_env(env_id)
    env = mtbench.TaskFeaturesObservation(inner)
    dist, obs_dim = env.unwrapped.task_distribution, mtbench.env_info(env_id).obs_dim
    n_types, n = len(dist.types), dist.num_task_features
    space, base = env.observation_space, inner.observation_space
    assert isinstance(space, spaces.Box) and space.shape == (obs_dim + n,) and space.dtype == base.dtype
    np.testing.assert_array_equal(space.low[:obs_dim], base.low)
    np.testing.assert_array_equal(space.high[:obs_dim], base.high)
    one_hot, blocks = slice(obs_dim, obs_dim + n_types), slice(obs_dim + n_types, None)
    assert np.all(space.low[one_hot] == 0) and np.all(space.high[one_hot] == 1)
    assert np.all(np.isneginf(space.low[blocks])) and np.all(np.isposinf(space.high[blocks]))


@pytest.mark.parametrize("env_id", ALL_IDS)
def test_the_observation_is_the_env_s_then_the_task_features(env_id, make_env):
    plain = make_env(env_id)
    env = mtbench.TaskFeaturesObservation(make_env(env_id))
    dist = plain.unwrapped.task_distribution
    for task in (dist.train_tasks[0], dist.test_tasks[-1]):
        expected, *_ = rollout(plain, seed=3, steps=5, task=task)
        observations, *_ = rollout(env, seed=3, steps=5, task=task)
        features = np.tile(dist.task_features(task), (len(expected), 1))
        np.testing.assert_array_equal(observations, np.hstack([expected, features]))
        assert observations.dtype == env.observation_space.dtype
        assert all(obs in env.observation_space for obs in observations)


@pytest.mark.parametrize("env_id", ALL_IDS)
def test_the_features_follow_set_task_and_the_reset_option(env_id, make_env):
    env = mtbench.TaskFeaturesObservation(make_env(env_id))
    base = env.unwrapped
    dist = base.task_distribution
    first, other, sampled = dist.train_tasks[0], dist.test_tasks[-1], dist.sample(1, seed=5)[0]
    assert not np.array_equal(dist.task_features(first), dist.task_features(other))

    def shown(obs):
        return obs[-dist.num_task_features:]

    obs, _ = env.reset(seed=0, options={"task": other})
    np.testing.assert_array_equal(shown(obs), dist.task_features(other))
    obs, _ = env.reset(seed=0)
    np.testing.assert_array_equal(shown(obs), dist.task_features(other))  # the task stays until changed
    base.set_task(first)
    obs, *_ = env.step(env.action_space.sample())
    np.testing.assert_array_equal(shown(obs), dist.task_features(first))
    obs, _ = env.reset(options={"task": sampled})
    np.testing.assert_array_equal(shown(obs), dist.task_features(sampled))


@pytest.mark.parametrize("env_id", ["mtbench/PointDirGoal-v0", "mtbench/WheelDirGoal-v0"])
def test_gymnasium_check_env_passes_on_the_wrapped_env(env_id, make_env):
    env = mtbench.TaskFeaturesObservation(make_env(env_id).unwrapped)
    check_env_strictly(env, ".*is different from the unwrapped version")  # it is: that is the point
    remade = gym.make(env.spec)
    assert isinstance(remade, mtbench.TaskFeaturesObservation) and remade.observation_space == env.observation_space
    remade.close()


@pytest.mark.parametrize("space", [spaces.Box(0.0, 1.0, (2, 2)), spaces.Discrete(3)])
def test_only_a_flat_box_observation_can_be_widened(space):
    class Other(gym.Env):
        observation_space = space
        action_space = spaces.Discrete(2)

    with pytest.raises(ValueError, match="needs a flat Box observation space"):
        mtbench.TaskFeaturesObservation(Other())
