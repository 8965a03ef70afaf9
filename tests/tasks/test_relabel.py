"""TaskEnv.relabel_rewards: the rewards transitions would have earned under other tasks (Point, Wheel)."""

import gymnasium as gym
import numpy as np
import pytest

import mtbench

RELABEL_IDS = ["mtbench/PointDirGoal-v0", "mtbench/WheelDirGoal-v0", "mtbench/WheelGoal-v0"]


def rollout(env, task, actions, seed):
    """Transitions and rewards of ``actions`` from a reset under ``task``, as (1, n, dim) arrays."""
    obs, _ = env.reset(seed=seed, options={"task": task})
    rows = {"obs": [], "actions": [], "next_obs": [], "rewards": []}
    for action in actions:
        next_obs, reward, terminated, truncated, _ = env.step(action)
        for name, value in zip(rows, (obs, action, next_obs, reward)):
            rows[name].append(value)
        obs = next_obs
    return {name: np.array(values)[None] for name, values in rows.items()}


@pytest.mark.parametrize("env_id", RELABEL_IDS)
@pytest.mark.parametrize("reward_mode", mtbench.REWARD_MODES)
def test_relabelled_rewards_are_what_the_other_task_paid(env_id, reward_mode):
    env = gym.make(env_id, reward_mode=reward_mode).unwrapped
    dist = env.task_distribution
    tasks = dist.train_tasks[:3] + dist.sample(3, seed=1)
    rng = np.random.default_rng(0)
    # Drive toward the first goal at full throttle and then jitter, so that goal tasks see their bonus region too.
    actions = np.clip(rng.normal(0.5, 0.5, (60, env.action_space.shape[0])), -1, 1)
    source = rollout(env, tasks[0], actions, seed=3)
    for task in tasks:
        truth = rollout(env, task, actions, seed=3)  # the dynamics ignore the task: the same states
        np.testing.assert_array_equal(truth["next_obs"], source["next_obs"])
        got = env.relabel_rewards([task], source["obs"], source["actions"], source["next_obs"])
        assert got.shape == (1, len(actions)) and got.dtype == np.float64
        np.testing.assert_allclose(got, truth["rewards"], rtol=1e-12, atol=1e-12)


def test_relabelling_a_batch_scores_row_i_under_task_i_and_float32_transitions_agree():
    env = gym.make("mtbench/WheelDirGoal-v0", reward_mode="balanced").unwrapped
    tasks = env.task_distribution.sample(4, seed=2)
    rng = np.random.default_rng(1)
    parts = [rollout(env, env.task_distribution.train_tasks[i], rng.uniform(-1, 1, (40, 2)), seed=i) for i in range(4)]
    batch = {name: np.concatenate([p[name] for p in parts]) for name in ("obs", "actions", "next_obs")}
    together = env.relabel_rewards(tasks, batch["obs"], batch["actions"], batch["next_obs"])
    for i, task in enumerate(tasks):
        alone = env.relabel_rewards([task], *(batch[name][i:i + 1] for name in ("obs", "actions", "next_obs")))
        np.testing.assert_array_equal(together[i:i + 1], alone)
    # PEARL's replay stores float32: the rewards from it differ from float64's only by that rounding.
    single = env.relabel_rewards(tasks, *(batch[name].astype(np.float32) for name in ("obs", "actions", "next_obs")))
    np.testing.assert_allclose(single, together, atol=1e-3)


def test_relabel_refuses_bad_shapes_and_foreign_tasks():
    env = gym.make("mtbench/WheelGoal-v0").unwrapped
    tasks = env.task_distribution.train_tasks[:2]
    obs, actions = np.zeros((2, 5, 10)), np.zeros((2, 5, 2))
    with pytest.raises(ValueError, match=r"actions must have shape \(len\(tasks\)=2, n, 2\)"):
        env.relabel_rewards(tasks, obs, np.zeros((2, 4, 2)), obs)
    with pytest.raises(ValueError, match=r"obs must have shape"):
        env.relabel_rewards(tasks[:1], obs, actions, obs)
    other = gym.make("mtbench/WheelDir-v0").unwrapped.task_distribution.train_tasks[0]
    with pytest.raises(ValueError):
        env.relabel_rewards([other, tasks[0]], obs, actions, obs)


@pytest.mark.parametrize("env_id", ["mtbench/HalfCheetahForwardBackward-v0", "mtbench/AntDirGoal-v0",
                                    "mtbench/PusherBlocks-v0"])
def test_families_whose_observation_omits_what_their_reward_reads_say_so(env_id):
    env = gym.make(env_id).unwrapped
    with pytest.raises(NotImplementedError, match=r"cannot relabel rewards.*\['PointEnv', 'WheelEnv'\]"):
        env.relabel_rewards(env.task_distribution.train_tasks[:1], None, None, None)
