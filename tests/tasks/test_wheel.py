import math

import numpy as np
import pytest

import mtbench
from tests.helpers import task
from mtbench.tasks import wheel

FORWARD, BACKWARD, SPIN_LEFT = np.array([1.0, 1.0]), np.array([-1.0, -1.0]), np.array([-1.0, 1.0])


def drive(env, action, steps):
    total, info = 0.0, {}
    for _ in range(steps):
        obs, reward, _, _, info = env.step(action)
        total += reward
    return obs, total, info


@pytest.fixture
def quiet(make_env):
    """A Wheel env that starts exactly at the origin facing +x."""
    def make(env_id, **kwargs):
        return make_env(env_id, reset_noise_scale=0.0, **kwargs)
    return make


def test_constants_are_the_docstring_s():
    doc = wheel.__doc__
    assert f"disk of radius {wheel.GOAL_RADIUS} m" in doc
    assert f"d₁ ≤ {wheel.GOAL_TOLERANCE} m" in doc and f"{wheel.GOAL_BONUS} − " in doc
    assert f"{wheel.CTRL_COST_WEIGHT}‖a‖²" in doc and f"``ctrl_cost_weight`` {wheel.CTRL_COST_WEIGHT}" in doc
    assert f"{wheel.NUM_TRAIN_TASKS} train / {wheel.NUM_TEST_TASKS} test" in doc
    assert f"episode length {wheel.MAX_EPISODE_STEPS} steps" in doc
    assert f"U(-{wheel.RESET_NOISE_SCALE}, {wheel.RESET_NOISE_SCALE})" in doc
    dist = wheel.task_distribution()
    goals = np.array([t.params["goal"] for t in dist.train_tasks if t.type == "goal"])
    assert np.linalg.norm(goals, axis=1).max() <= wheel.GOAL_RADIUS


def test_the_model_is_what_the_docstring_says(quiet):
    env = quiet("mtbench/WheelDir-v0")
    base = env.unwrapped
    assert base.model.nu == 2 and base.dt == pytest.approx(0.05)
    env.reset(seed=0)
    obs, _, _ = drive(env, FORWARD, 60)
    assert obs[9] == pytest.approx(wheel.TOP_SPEED, rel=0.05), "full throttle reaches the top speed"
    assert obs[7] == pytest.approx(obs[8]) and obs[7] == pytest.approx(20.0, rel=0.05)
    assert obs[0] > 2.0 and abs(obs[1]) < 1e-6 and obs[2] == pytest.approx(1.0)
    np.testing.assert_allclose(obs[:2], base.xy())
    env.reset(seed=0)
    obs, _, _ = drive(env, SPIN_LEFT, 10)
    assert obs[6] > 1.0 and np.linalg.norm(obs[:2]) < 0.05, "opposite wheels spin it on the spot"


@pytest.mark.parametrize("reward_mode", mtbench.REWARD_MODES)
def test_dir_reward_follows_the_velocity_along_the_direction(reward_mode, quiet):
    env = quiet("mtbench/WheelDir-v0", reward_mode=reward_mode)
    env.reset(options={"task": task(env, "dir", direction=0.0)})
    _, ahead, info = drive(env, FORWARD, 40)
    assert ahead > 20 and info["reward_progress"] > 0.9
    env.reset()
    _, behind, _ = drive(env, BACKWARD, 40)
    assert behind < -20
    env.reset(options={"task": task(env, "dir", direction=math.pi / 2)})
    _, across, _ = drive(env, FORWARD, 40)
    assert across == pytest.approx(-40 * 2 * wheel.CTRL_COST_WEIGHT, abs=0.5), "only the control cost is left"
    env.reset(options={"task": task(env, "dir", direction=math.pi)})
    _, reversed_, _ = drive(env, FORWARD, 40)
    assert reversed_ < -20


def test_original_goal_reward_rises_as_the_robot_closes_in(quiet):
    env = quiet("mtbench/WheelGoal-v0", reward_mode="original")
    env.reset(options={"task": task(env, "goal", goal=(2.0, 0.0))})
    rewards = [env.step(FORWARD)[1] for _ in range(30)]
    assert rewards[0] == pytest.approx(-2.0 - 2 * wheel.CTRL_COST_WEIGHT, abs=0.05)
    assert np.all(np.diff(rewards) > 0)
    env.reset()
    assert drive(env, BACKWARD, 30)[1] < sum(rewards)


def test_balanced_goal_reward_pays_for_approach_and_for_staying(quiet):
    env = quiet("mtbench/WheelGoal-v0", reward_mode="balanced")
    env.reset(options={"task": task(env, "goal", goal=(2.0, 0.0))})
    _, toward, info = drive(env, FORWARD, 30)
    assert toward > 10 and info["reward_progress"] > 0.8 and not info["success"]
    env.reset()
    _, away, _ = drive(env, BACKWARD, 30)
    assert away < -10
    env.reset(options={"task": task(env, "goal", goal=(0.1, 0.0))})   # starts at the goal
    obs, reward, _, _, info = env.step(np.zeros(2))
    assert info["success"] and reward == pytest.approx(wheel.GOAL_BONUS)
    _, leaving, info = drive(env, FORWARD, 20)
    assert not info["success"] and leaving < 20 * wheel.GOAL_BONUS - 5, "driving off the goal earns less than staying"


def test_the_two_types_earn_the_same_scale_in_balanced_mode(make_env):
    env = make_env("mtbench/WheelDirGoal-v0", reward_mode="balanced")
    policy = mtbench.oracle_policy(env)
    dist = env.unwrapped.task_distribution
    returns = {}
    for t in dist.test_tasks[:6]:
        obs, _ = env.reset(seed=0, options={"task": t})
        total = 0.0
        for _ in range(wheel.MAX_EPISODE_STEPS):
            obs, reward, *_ = env.step(policy(obs))
            total += reward
        returns.setdefault(t.type, []).append(total)
    dir_mean, goal_mean = np.mean(returns["dir"]), np.mean(returns["goal"])
    assert 0.8 < goal_mean / dir_mean < 1.25, returns


def test_markers_show_the_current_task(quiet):
    env = quiet("mtbench/WheelDirGoal-v0")
    base = env.unwrapped
    goal_id = base.model.body("goal_marker").mocapid[0]
    env.reset(options={"task": task(env, "goal", goal=(1.5, -0.5))})
    np.testing.assert_allclose(base.data.mocap_pos[goal_id][:2], (1.5, -0.5))
    env.reset(options={"task": task(env, "dir", direction=1.0)})
    assert base.data.mocap_pos[goal_id][2] < 0, "the goal marker hides under the floor for a dir task"


def test_task_features_are_the_direction_s_cos_and_sin_or_the_goal(make_env):
    env = make_env("mtbench/WheelDirGoal-v0")
    dist = env.unwrapped.task_distribution
    np.testing.assert_allclose(dist.task_features(task(env, "dir", direction=math.pi / 3)),
                               [1.0, 0.0, 0.5, math.sqrt(3) / 2, 0.0, 0.0], atol=1e-7)
    np.testing.assert_allclose(dist.task_features(task(env, "goal", goal=(1.5, -0.5))), [0.0, 1.0, 0.0, 0.0, 1.5, -0.5])
    for t in dist.train_tasks:
        features = dist.task_features(t)
        if t.type == "dir":
            np.testing.assert_allclose(features[2:4], (math.cos(t.params["direction"]), math.sin(t.params["direction"])),
                                       atol=1e-7)
        else:
            np.testing.assert_allclose(features[4:], t.params["goal"], rtol=1e-6)
