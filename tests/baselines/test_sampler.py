import gymnasium as gym
import numpy as np
import pytest
import torch

from baselines import sampler


class CountingAgent:
    """Acts with a fixed action; records which codes it was asked for, and the contexts it saw."""

    def __init__(self, act_dim):
        self.act_dim, self.prior_calls, self.contexts, self.previous = act_dim, 0, [], []

    def prior_codes(self, n):
        self.prior_calls += n
        return torch.zeros(n, 1)

    def posterior_codes(self, contexts, previous=None):
        self.contexts += contexts
        self.previous.append(previous)
        return torch.ones(len(contexts), 1)

    def act(self, obs, codes, deterministic):
        # code 1 (posterior) moves right, code 0 (prior) moves left
        direction = np.where(codes.numpy()[:, :1] > 0, 1.0, -1.0)
        return np.repeat(direction, self.act_dim, axis=1) * np.array([1.0, 0.0])


@pytest.fixture
def vec():
    v = gym.make_vec("mtbench/PointDir-v0", num_envs=3)
    yield v
    v.close()


def test_evaluate_runs_the_protocol(vec):
    agent = CountingAgent(2)
    tasks = list(vec.task_distribution.test_tasks[:2])
    results = sampler.evaluate(vec, agent, tasks, num_episodes=3, num_exp_traj_eval=2, seed=0)
    assert len(results) == 2 and all(len(returns) == 3 for returns, _, _, _ in results)
    # After episode 1 the prior again, after episode 2 the posterior from both episodes' transitions,
    # told the code the task ran with so far; both tasks in one call, as their episodes end together.
    assert [len(c["obs"]) for c in agent.contexts] == [40, 40]
    assert {k: v.shape[1] for k, v in agent.contexts[0].items()} == \
        {"obs": 2, "actions": 2, "rewards": 1, "next_obs": 2, "terminals": 1}
    assert [p.tolist() for p in agent.previous] == [[[0.0], [0.0]]]
    for returns, _, final_code, kept in results:
        assert returns[0] == pytest.approx(returns[1]) and returns[2] == pytest.approx(-returns[0])
        assert final_code.tolist() == [1.0]  # the last episode ran on the posterior's code
        assert kept is None  # no task asked to be kept


def test_evaluate_keeps_whole_episodes_of_the_tasks_asked(vec):
    agent = CountingAgent(2)
    tasks = list(vec.task_distribution.test_tasks[:3])
    results = sampler.evaluate(vec, agent, tasks, num_episodes=3, num_exp_traj_eval=2, seed=0, keep=[1])
    assert [kept is None for *_, kept in results] == [True, False, True]
    returns, success, _, kept = results[1]
    assert kept["pose_fields"] == ["x", "y"] and kept["marks"] == {"direction": tasks[1].params["direction"]}
    assert [ep["code"] for ep in kept["episodes"]] == ["prior", "prior", "posterior"]
    # The point starts at the origin in every episode and moves 0.1 a step: left on the prior's code,
    # right on the posterior's. A pose recorded after the autoreset instead of before would end at 0.
    for ep, sign in zip(kept["episodes"], (-1, -1, 1)):
        assert ep["pose"] == [[round(sign * 0.1 * t, 3) + 0.0, 0.0] for t in range(21)]
        assert len(ep["rewards"]) == 20 and ep["success"] is None
    assert [ep["return"] for ep in kept["episodes"]] == pytest.approx(returns)


class ConstantAgent(CountingAgent):
    """Drives the wheels with one action on the prior's code and another on the posterior's."""

    def act(self, obs, codes, deterministic):
        return np.where(codes.numpy()[:, :1] > 0, [[-0.5, 1.0]], [[1.0, 0.6]])


def test_kept_poses_and_rewards_are_the_env_s_own():
    vec = gym.make_vec("mtbench/WheelDirGoal-v0", num_envs=3, max_episode_steps=30)
    tasks = list(vec.task_distribution.test_tasks[:2])
    results = sampler.evaluate(vec, ConstantAgent(2), tasks, num_episodes=3, num_exp_traj_eval=1, seed=5, keep=[0, 1])
    vec.close()
    for i, (task, (_, success, _, kept)) in enumerate(zip(tasks, results)):
        env = gym.make("mtbench/WheelDirGoal-v0", max_episode_steps=30)
        assert kept["pose_fields"] == ["x", "y", "heading"]
        for n, ep in enumerate(kept["episodes"]):  # the single env, seeded as sub-env i, resets on its own after
            env.reset(seed=5 + i, options={"task": task}) if n == 0 else env.reset()
            poses, rewards = [env.unwrapped.body_pose()], []
            action = np.array([1.0, 0.6]) if ep["code"] == "prior" else np.array([-0.5, 1.0])
            for _ in range(30):
                _, reward, _, _, info = env.step(action)
                poses.append(env.unwrapped.body_pose())
                rewards.append(reward)
            np.testing.assert_allclose(ep["pose"], [[p["x"], p["y"], p["heading"]] for p in poses], atol=5e-4)
            np.testing.assert_allclose(ep["rewards"], rewards, atol=5e-4)
            assert ep["success"] == info.get("success")
        assert [ep["code"] for ep in kept["episodes"]] == ["prior", "posterior", "posterior"]
        assert set(kept["marks"]) == ({"goal", "goal_radius"} if task.type == "goal" else {"direction"})
        env.close()


def test_collect_gives_whole_trajectories_until_the_quota(vec):
    agent = CountingAgent(2)
    tasks = list(vec.task_distribution.train_tasks[:3])
    out = sampler.collect(vec, agent, tasks, num_steps=30, seed=0)
    assert [[len(t["obs"]) for t in trajs] for trajs in out] == [[20, 20]] * 3
    t = out[0][0]
    np.testing.assert_array_equal(t["obs"][1:], t["next_obs"][:-1])
    assert t["terminals"].sum() == 0 and t["rewards"].shape == (20, 1)
    post = sampler.collect(vec, agent, tasks[:1], num_steps=40, seed=0, posterior=True,
                           context_for=lambda i: {"obs": np.zeros((4, 2), np.float32)})
    assert len(post[0]) == 2 and len(agent.contexts) == 1  # the first trajectory uses the prior
    assert agent.previous == [None]  # collection draws a fresh code
    with pytest.raises(ValueError, match="context_for"):
        sampler.collect(vec, agent, tasks, 10, 0, posterior=True)
    with pytest.raises(ValueError, match="4 tasks for a vector env of 3"):
        sampler.collect(vec, agent, tasks + tasks[:1], 10, 0)


class UniformPriorAgent(CountingAgent):
    """CountingAgent whose prior-code trajectories act uniformly at random (PEARL's prior_actions='uniform')."""

    prior_actions = "uniform"


def test_uniform_prior_actions_replace_the_policy_only_in_prior_trajectories():
    vec = gym.make_vec("mtbench/WheelDirGoal-v0", num_envs=3, max_episode_steps=25)
    try:
        tasks = list(vec.task_distribution.test_tasks[:2])
        runs = [sampler.evaluate(vec, UniformPriorAgent(2), tasks, num_episodes=3, num_exp_traj_eval=2, seed=s,
                                 keep=[0, 1]) for s in (3, 3, 4)]
        policy = sampler.evaluate(vec, CountingAgent(2), tasks, num_episodes=3, num_exp_traj_eval=2, seed=3)
        assert [r[0] for r in runs[0]] == [r[0] for r in runs[1]]  # the draws come from the rollout's seed
        assert [r[0][:2] for r in runs[0]] != [r[0][:2] for r in runs[2]]
        for uniform, fixed in zip(runs[0], policy):
            # the posterior episode is the policy's, from the same start: the same return as the policy's own
            assert uniform[0][2] == pytest.approx(fixed[0][2])
            assert [ep["code"] for ep in uniform[3]["episodes"]] == ["prior", "prior", "posterior"]
            assert uniform[0][:2] != pytest.approx(fixed[0][:2])
        collected = sampler.collect(vec, UniformPriorAgent(2), tasks, num_steps=50, seed=0)
        low, high = vec.single_action_space.low, vec.single_action_space.high
        for trajs in collected:
            actions = np.concatenate([t["actions"] for t in trajs])
            assert ((actions >= low) & (actions <= high)).all()
            assert len(np.unique(actions[:, 0])) == len(actions)  # not the policy's constant action
            assert actions[:, 0].min() < -0.5 and actions[:, 0].max() > 0.5  # spread over the box
    finally:
        vec.close()


def test_held_uniform_prior_actions_change_every_hold_steps():
    vec = gym.make_vec("mtbench/WheelDirGoal-v0", num_envs=2, max_episode_steps=25)
    try:
        agent = UniformPriorAgent(2)
        agent.prior_action_hold = 10
        tasks = list(vec.task_distribution.train_tasks[:2])
        for trajs in sampler.collect(vec, agent, tasks, num_steps=50, seed=0):
            for t in trajs:  # 25 steps: blocks of 10, 10 and 5, a fresh draw at each trajectory's start
                blocks = [t["actions"][a:a + 10] for a in (0, 10, 20)]
                assert all((b == b[0]).all() for b in blocks)
                assert len({tuple(b[0]) for b in blocks}) == 3
    finally:
        vec.close()
