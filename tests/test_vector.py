"""The batched vector env gives exactly what N single envs give, plus the task API as arrays."""

import gymnasium as gym
import numpy as np
import pytest

import mtbench
from mtbench.vector import TaskVectorEnv
from tests.conftest import ALL_IDS

NUM_ENVS = 5


def single_rollout(env_id, tasks, seed, actions, reward_mode):
    """What N single envs do with the same seeds (seed + i) and actions, autoresetting as SAME_STEP: per step and
    env (obs, reward, terminated, truncated, info, (last obs, last body pose) at an episode's end or None, pose)."""
    envs = [gym.make(env_id, reward_mode=reward_mode) for _ in tasks]
    obs = [env.reset(seed=seed + i, options={"task": t})[0] for i, (env, t) in enumerate(zip(envs, tasks))]
    steps = []
    for action in actions:
        row = []
        for i, env in enumerate(envs):
            o, r, term, trunc, info = env.step(action[i])
            final, pose = None, env.unwrapped.body_pose()
            if term or trunc:
                final, (o, _) = (o, pose), env.reset()
            row.append((o, r, term, trunc, info, final, env.unwrapped.body_pose()))
        steps.append(row)
    for env in envs:
        env.close()
    return np.array(obs), steps


@pytest.mark.parametrize("env_id", ALL_IDS)
def test_vector_env_matches_single_envs_exactly(env_id):
    reward_mode = "balanced"
    vec = gym.make_vec(env_id, num_envs=NUM_ENVS, reward_mode=reward_mode, num_threads=2)
    assert isinstance(vec, TaskVectorEnv)
    dist = vec.task_distribution
    tasks = list((dist.train_tasks + dist.test_tasks) * NUM_ENVS)[:NUM_ENVS]
    steps = mtbench.env_info(env_id).max_episode_steps + 30  # crosses an episode boundary
    actions = np.random.default_rng(1).uniform(-1.2, 1.2, (steps, *vec.action_space.shape))
    expected_obs, expected = single_rollout(env_id, tasks, 11, actions, reward_mode)
    obs, infos = vec.reset(seed=11, options={"tasks": tasks})
    np.testing.assert_array_equal(obs, expected_obs)
    assert list(infos["task_type"]) == [t.type for t in tasks]
    assert list(infos["task_index"]) == [t.index for t in tasks]
    ended = 0
    for action, row in zip(actions, expected):
        obs, rewards, terminated, truncated, infos = vec.step(action)
        np.testing.assert_array_equal(obs, np.array([r[0] for r in row]))
        np.testing.assert_array_equal(rewards, np.array([r[1] for r in row]))
        np.testing.assert_array_equal(terminated, [r[2] for r in row])
        np.testing.assert_array_equal(truncated, [r[3] for r in row])
        assert vec.body_poses() == [r[6] for r in row]
        for i, (_, _, _, _, info, final, _) in enumerate(row):
            for key, value in info.items():
                if key in ("task_type", "task_index") or key.startswith("reward_") or key == "success":
                    assert infos["_" + key][i], (key, i)
                    assert infos[key][i] == value, (key, i, infos[key][i], value)
            for key in infos:
                if not key.startswith("_") and key not in ("final_obs", "final_info") and infos["_" + key][i]:
                    assert key in info, f"the vector env has {key!r} for sub-env {i}, the single env does not"
            if final is not None:
                ended += 1
                assert infos["_final_obs"][i] and infos["final_info"]["_body_pose"][i]
                np.testing.assert_array_equal(infos["final_obs"][i], final[0])
                assert infos["final_info"]["body_pose"][i] == final[1], "the pose before the autoreset"
            else:
                assert "_final_obs" not in infos or not infos["_final_obs"][i]
    assert ended >= NUM_ENVS, "every sub-env should have finished an episode"
    vec.close()


def test_tasks_and_options(make_env):
    vec = gym.make_vec("mtbench/WheelDirGoal-v0", num_envs=3)
    dist = vec.task_distribution
    tasks = [dist.test_tasks[2], dist.train_tasks[5], dist.test_tasks[0]]
    vec.set_tasks(tasks)
    assert vec.tasks == tuple(tasks)
    _, infos = vec.reset(seed=0)
    assert list(infos["task_index"]) == [2, 5, 0]
    with pytest.raises(ValueError, match="one task per sub-env: 3, got 2"):
        vec.set_tasks(tasks[:2])
    with pytest.raises(ValueError, match=r"unknown reset option\(s\) \['task'\]; valid options: \['tasks', 'reset_mask'\]"):
        vec.reset(options={"task": tasks[0]})
    foreign = make_env("mtbench/PointDir-v0").unwrapped.task_distribution.train_tasks[0]
    with pytest.raises(ValueError, match="comes from distribution"):
        vec.reset(options={"tasks": [foreign] * 3})
    with pytest.raises(ValueError, match="one seed per sub-env"):
        vec.reset(seed=[1, 2])
    vec.close()


def test_task_features_are_the_stack_of_each_sub_env_s_and_follow_the_tasks():
    vec = gym.make_vec("mtbench/WheelDirGoal-v0", num_envs=3)
    dist = vec.task_distribution

    def stacked(tasks):
        return np.stack([dist.task_features(t) for t in tasks])

    np.testing.assert_array_equal(vec.task_features, stacked(vec.tasks))
    tasks = [dist.test_tasks[1], dist.train_tasks[4], dist.test_tasks[0]]
    vec.reset(seed=0, options={"tasks": tasks})
    features = vec.task_features
    assert features.dtype == np.float32 and features.shape == (3, dist.num_task_features)
    np.testing.assert_array_equal(features, stacked(tasks))
    others = [dist.train_tasks[1], dist.sample(1, seed=2)[0], dist.test_tasks[3]]
    vec.set_tasks(others)
    np.testing.assert_array_equal(vec.task_features, stacked(others))
    vec.step(np.zeros((3, 2)))
    np.testing.assert_array_equal(vec.task_features, stacked(others))
    features = vec.task_features
    features[:] = 7.0
    np.testing.assert_array_equal(vec.task_features, stacked(others))  # a copy, not the env's own array
    vec.close()


def test_bad_actions(make_env):
    vec = gym.make_vec("mtbench/AntDir-v0", num_envs=2)
    with pytest.raises(gym.error.ResetNeeded):
        vec.step(np.zeros((2, 8)))
    vec.reset(seed=0)
    with pytest.raises(ValueError, match=r"actions have shape \(8,\), expected \(2, 8\)"):
        vec.step(np.zeros(8))
    bad = np.zeros((2, 8))
    bad[1, 3] = np.nan
    with pytest.raises(ValueError, match=r"actions of sub-envs \[1\] contain NaN or infinity"):
        vec.step(bad)
    big = np.full((2, 8), 3.0)
    a = vec.step(big)
    vec.reset(seed=0)
    b = vec.step(np.ones((2, 8)))
    np.testing.assert_array_equal(a[0], b[0])
    vec.close()


def test_reset_mask_resets_only_the_masked_sub_envs():
    vec = gym.make_vec("mtbench/HalfCheetahVel-v0", num_envs=3)
    vec.reset(seed=0)
    for _ in range(5):
        obs, *_ = vec.step(np.ones((3, 6)))
    again, _ = vec.reset(options={"reset_mask": np.array([False, True, False])})
    np.testing.assert_array_equal(again[[0, 2]], obs[[0, 2]])
    assert not np.array_equal(again[1], obs[1])
    vec.close()


@pytest.mark.parametrize("env_id", ["mtbench/PointDirGoal-v0", "mtbench/MetaWorldReachPush-v0"])
def test_reset_mask_works_for_families_that_compute_no_observation_apart(env_id):
    """Point and Meta-World have no ``_observe``: a sub-env left out of the mask keeps its last observation
    (found by benchmarks/soak.py, where such a reset raised AttributeError)."""
    vec = gym.make_vec(env_id, num_envs=3)
    vec.reset(seed=0)
    for _ in range(3):
        obs, *_ = vec.step(np.full(vec.action_space.shape, 0.5))
    kept = obs.copy()
    obs[:] = np.nan  # what the caller does to its arrays is not the env's observation
    again, _ = vec.reset(options={"reset_mask": np.array([False, True, False])})
    np.testing.assert_array_equal(again[[0, 2]], kept[[0, 2]])
    assert not np.array_equal(again[1], kept[1])
    vec.close()


def test_divergence_in_one_sub_env():
    vec = gym.make_vec("mtbench/WheelDir-v0", num_envs=4)
    vec.reset(seed=0)
    vec.envs[2].data.qvel[:] = 1e30
    obs, rewards, terminated, truncated, infos = vec.step(np.zeros((4, 2)))
    assert list(truncated) == [False, False, True, False] and not terminated.any()
    assert infos["_physics_diverged"][2] and infos["physics_diverged"][2] and rewards[2] == 0.0
    assert not infos["_reward_progress"][2] and infos["_final_obs"][2]
    assert np.all(np.isfinite(obs))
    vec.close()


def test_threads_and_sizes():
    vec = TaskVectorEnv("mtbench.tasks.wheel:WheelEnv", 6, max_episode_steps=10, num_threads=2)
    assert [len(c) for c in vec._chunks] == [3, 3]
    assert vec.observation_space.shape == (6, 10) and vec.action_space.shape == (6, 2)
    vec.close()
    with pytest.raises(ValueError, match="num_envs must be a positive int"):
        TaskVectorEnv("mtbench.tasks.wheel:WheelEnv", 0)


BATCHED_IDS = ["mtbench/WheelDirGoal-v0", "mtbench/HalfCheetahVel-v0", "mtbench/AntDirGoal-v0", "mtbench/PusherBlocks-v0"]


@pytest.mark.parametrize("env_id", BATCHED_IDS)
def test_batched_step_on_three_threads_matches_single_envs_across_task_switches_and_masked_resets(env_id):
    """The inline physics loop (threads drawing sub-envs from one iterator, one shared model) against single envs
    given the same task switch at step 4 (no reset) and a masked reset of sub-envs 1 and 5 at step 9."""
    n, steps = 7, 14
    vec = gym.make_vec(env_id, num_envs=n, num_threads=3)
    assert vec._inline and len({id(env.model) for env in vec.envs}) == 1
    singles = [gym.make(env_id) for _ in range(n)]
    dist = vec.task_distribution
    first, second = list(dist.train_tasks[:n]), list(dist.test_tasks[:n] * n)[:n]
    actions = np.random.default_rng(3).uniform(-1, 1, (steps, *vec.action_space.shape))
    obs, _ = vec.reset(seed=5, options={"tasks": first})
    np.testing.assert_array_equal(obs, [env.reset(seed=5 + i, options={"task": t})[0]
                                        for i, (env, t) in enumerate(zip(singles, first))])
    for t, row in enumerate(actions):
        if t == 4:
            vec.set_tasks(second)
            for env, task in zip(singles, second):
                env.unwrapped.set_task(task)
        if t == 9:
            mask = np.isin(np.arange(n), [1, 5])
            obs, _ = vec.reset(seed=100, options={"reset_mask": mask})
            for i in np.flatnonzero(mask):
                np.testing.assert_array_equal(obs[i], singles[i].reset(seed=100 + int(i))[0])
        obs, rewards, terminated, truncated, infos = vec.step(row)
        for i, env in enumerate(singles):
            o, r, term, trunc, info = env.step(row[i])
            np.testing.assert_array_equal(obs[i], o)
            assert (rewards[i], terminated[i], truncated[i]) == (r, term, trunc)
            for key, value in info.items():
                if key.startswith("reward_"):
                    assert infos[key][i] == value, (key, i)
            if term or trunc:
                env.reset()
    vec.close()
    for env in singles:
        env.close()


def test_a_replaced_simulate_is_stepped_through_and_an_error_in_a_physics_thread_reaches_the_caller():
    """A sub-env whose _simulate is replaced (as tests inject faults) makes that step go through every sub-env's own
    _simulate; an exception in the worker thread is raised by step, and the next step works."""
    vec = gym.make_vec("mtbench/WheelDir-v0", num_envs=4, num_threads=2)
    vec.reset(seed=0)
    sub_env, calls = vec.envs[3], []
    simulate = sub_env._simulate

    def replaced(action):
        calls.append(action.copy())
        if len(calls) == 2:
            raise RuntimeError("injected")
        return simulate(action)

    sub_env._simulate = replaced
    vec.step(np.full((4, 2), 0.5))
    assert len(calls) == 1 and np.array_equal(calls[0], [0.5, 0.5])
    with pytest.raises(RuntimeError, match="injected"):
        vec.step(np.zeros((4, 2)))
    del sub_env._simulate
    obs, *_ = vec.step(np.zeros((4, 2)))
    assert len(calls) == 2 and np.isfinite(obs).all()
    vec.close()


def test_default_threads_follow_the_cores_this_process_may_use(monkeypatch):
    from mtbench import vector
    monkeypatch.setattr(vector.os, "sched_getaffinity", lambda pid: {0, 1, 2, 3, 4, 5}, raising=False)
    assert [vector.default_num_threads(n) for n in (1, 3, 4, 8, 16, 64)] == [1, 1, 2, 4, 6, 6]
    vec = TaskVectorEnv("mtbench.tasks.cheetah:HalfCheetahEnv", 16)
    assert len(vec._chunks) == 6 and len(vec._workers) == 5
    vec.close()
    assert not vec._workers
