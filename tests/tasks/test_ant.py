import math

import gymnasium as gym
import numpy as np
import pytest

import mtbench
from tests.helpers import task
from mtbench.tasks import ant


def test_constants_are_the_docstring_s():
    doc = ant.__doc__
    assert f"disk of radius {ant.GOAL_RADIUS}" in doc and f"d₁ ≤ {ant.GOAL_TOLERANCE}" in doc
    assert f"− {ant.CTRL_COST_WEIGHT}‖a‖²" in doc and f"− {ant.GOAL_CTRL_COST_WEIGHT}‖a‖²" in doc
    assert ant.CONTACT_COST_WEIGHT == 0.5e-3 and "− 0.5e-3·C" in doc
    assert f"+ {ant.SURVIVE_REWARD}" in doc and "[0.2, 1.0]" in doc and ant.HEALTHY_Z_RANGE == (0.2, 1.0)
    assert f"{ant.NUM_TRAIN_TASKS} / {ant.NUM_TEST_TASKS}" in doc
    assert f"U(−{ant.RESET_NOISE_SCALE}, {ant.RESET_NOISE_SCALE})" in doc


def test_forward_backward_is_the_two_fixed_directions_and_tests_on_them(make_env):
    dist = make_env("mtbench/AntForwardBackward-v0").unwrapped.task_distribution
    assert [t.type for t in dist.train_tasks] == ["forward", "backward"]
    assert [(t.type, t.params) for t in dist.test_tasks] == [(t.type, t.params) for t in dist.train_tasks]


def test_contact_forces_are_real(make_env):
    env = make_env("mtbench/AntGoal-v0")
    obs, _ = env.reset(seed=0)
    for _ in range(20):  # the ant settles on its legs: the feet push on the floor
        obs, _, _, _, info = env.step(np.zeros(8))
    contact = obs[29:]
    assert np.abs(contact).max() > 0.1, "cfrc_ext reads zeros: mj_rnePostConstraint did not run"
    np.testing.assert_array_equal(contact, env.unwrapped.contact_forces().ravel())
    assert info["reward_contact"] < 0


def test_observation_layouts(make_env):
    env = make_env("mtbench/AntDirGoal-v0")
    obs, _ = env.reset(seed=0)
    base = env.unwrapped
    np.testing.assert_array_equal(obs[:15], base.data.qpos)
    np.testing.assert_array_equal(obs[15:29], base.data.qvel)
    env = make_env("mtbench/AntDir-v0")
    obs, _ = env.reset(seed=0)
    np.testing.assert_array_equal(obs, np.concatenate((env.unwrapped.data.qpos[2:], env.unwrapped.data.qvel)))


def push(env, velocity, steps=5):
    """Move the torso at a set xy velocity (joints still) and return the last step's info."""
    base = env.unwrapped
    for _ in range(steps):
        qvel = base.data.qvel.copy()
        qvel[:2] = velocity
        qvel[2:] = 0.0
        base.set_state(base.data.qpos, qvel)
        _, reward, terminated, _, info = env.step(np.zeros(8))
    return reward, terminated, info


@pytest.mark.parametrize("reward_mode", mtbench.REWARD_MODES)
def test_direction_rewards_follow_the_torso_velocity(reward_mode, make_env):
    env = make_env("mtbench/AntDir-v0", reward_mode=reward_mode)
    env.reset(seed=0, options={"task": task(env, "dir", direction=math.pi / 2)})
    _, _, info = push(env, (0.0, 1.0))
    assert info["reward_progress"] > 0.5 and info["reward_survive"] == ant.SURVIVE_REWARD
    _, _, info = push(env, (0.0, -1.0))
    assert info["reward_progress"] < -0.5
    env = make_env("mtbench/AntForwardBackward-v0", reward_mode=reward_mode)
    dist = env.unwrapped.task_distribution
    env.reset(seed=0, options={"task": dist.train_tasks[1]})  # backward
    _, _, info = push(env, (-1.0, 0.0))
    assert info["reward_progress"] > 0.5


def test_goal_rewards(make_env):
    env = make_env("mtbench/AntGoal-v0", reward_mode="original")
    env.reset(seed=0, options={"task": task(env, "goal", goal=(2.0, 1.0))})
    x, y = env.unwrapped.xy()
    _, _, info = push(env, (0.0, 0.0), steps=1)
    x, y = env.unwrapped.xy()
    assert info["reward_distance"] == pytest.approx(-(abs(x - 2.0) + abs(y - 1.0)), abs=1e-9), "L1, as PEARL"
    assert info["reward_survive"] == 0.0 and not info["success"]
    balanced = make_env("mtbench/AntGoal-v0", reward_mode="balanced")
    balanced.reset(seed=0, options={"task": task(balanced, "goal", goal=(2.0, 0.0))})
    _, _, info = push(balanced, (1.0, 0.0))
    assert info["reward_progress"] > 0.5 and info["reward_at_goal"] == 0.0
    _, _, info = push(balanced, (-1.0, 0.0))
    assert info["reward_progress"] < -0.5
    balanced.reset(seed=0, options={"task": task(balanced, "goal", goal=(0.0, 0.0))})
    _, _, info = push(balanced, (0.0, 0.0), steps=1)
    assert info["success"] and info["reward_at_goal"] == ant.GOAL_BONUS


def test_unhealthy_torso_terminates_dir_but_not_original_goal(make_env):
    for env_id, mode, ends in [("mtbench/AntDir-v0", "original", True), ("mtbench/AntGoal-v0", "original", False),
                               ("mtbench/AntGoal-v0", "balanced", True)]:
        env = make_env(env_id, reward_mode=mode)
        env.reset(seed=0)
        base = env.unwrapped
        qpos = base.data.qpos.copy()
        qpos[2] = 1.5  # torso high in the air
        base.set_state(qpos, base.data.qvel)
        _, _, terminated, _, _ = env.step(np.zeros(8))
        assert terminated is ends, (env_id, mode)


def test_bad_type_sets():
    with pytest.raises(ValueError, match=r"Ant task types \['forward'\] must be one of"):
        gym.make("mtbench/AntDir-v0", types=("forward",))


def test_heading_is_the_torso_yaw(make_env):
    base = make_env("mtbench/AntDirGoal-v0").unwrapped
    base.reset(seed=0)
    for yaw in (0.7, -2.5, math.pi / 2):
        qpos = base.init_qpos.copy()
        qpos[3:7] = (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))
        base.set_state(qpos, base.init_qvel)
        assert math.isclose(base.heading(), yaw, abs_tol=1e-12)
        assert base.body_pose() == {"x": float(qpos[0]), "y": float(qpos[1]), "heading": base.heading()}
