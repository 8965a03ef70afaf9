import math

import numpy as np
import pytest

import mtbench
from tests.helpers import task
from mtbench.tasks import point


def test_constants_are_the_docstring_s():
    doc = point.__doc__
    assert f"U[-{point.GOAL_HALF_WIDTH}, {point.GOAL_HALF_WIDTH}]²" in doc
    assert f"d₁ ≤ {point.GOAL_TOLERANCE}" in doc and f"{point.GOAL_BONUS} once" in doc
    assert f"dt = {point.DT}" in doc and f"{point.MAX_EPISODE_STEPS}-step episodes" in doc
    assert f"{point.NUM_TRAIN_TASKS} train / {point.NUM_TEST_TASKS} test" in doc
    dist = point.task_distribution()
    assert len(dist.train_tasks) == point.NUM_TRAIN_TASKS and len(dist.test_tasks) == point.NUM_TEST_TASKS
    goals = np.array([t.params["goal"] for t in dist.train_tasks + dist.test_tasks if t.type == "goal"])
    assert np.abs(goals).max() <= point.GOAL_HALF_WIDTH


@pytest.mark.parametrize("reward_mode", mtbench.REWARD_MODES)
def test_dir_reward_is_the_velocity_along_the_direction(reward_mode, make_env):
    env = make_env("mtbench/PointDir-v0", reward_mode=reward_mode)
    env.reset(options={"task": task(env, "dir", direction=math.pi / 2)})
    assert env.step(np.array([0.0, 1.0]))[1] == pytest.approx(1.0)
    assert env.step(np.array([0.0, -0.5]))[1] == pytest.approx(-0.5)
    assert env.step(np.array([1.0, 0.0]))[1] == pytest.approx(0.0)


def test_speed_is_capped_in_every_direction(make_env):
    env = make_env("mtbench/PointDir-v0")
    env.reset(options={"task": task(env, "dir", direction=math.pi / 4)})
    obs, reward, *_ = env.step(np.array([1.0, 1.0]))
    assert reward == pytest.approx(1.0) and np.linalg.norm(obs) == pytest.approx(0.1)


def test_original_goal_reward_is_the_negative_distance(make_env):
    env = make_env("mtbench/PointGoal-v0", reward_mode="original")
    env.reset(options={"task": task(env, "goal", goal=(0.5, 0.0))})
    obs, reward, _, _, info = env.step(np.array([1.0, 0.0]))
    assert reward == pytest.approx(-0.4) and not info["success"]
    rewards = [env.step(np.array([1.0, 0.0]))[1] for _ in range(4)]
    assert rewards == pytest.approx([-0.3, -0.2, -0.1, 0.0])
    assert env.step(np.array([-1.0, 0.0]))[1] == pytest.approx(-0.1)


def test_balanced_goal_reward_is_progress_then_a_bonus_for_staying(make_env):
    env = make_env("mtbench/PointGoal-v0", reward_mode="balanced")
    env.reset(options={"task": task(env, "goal", goal=(0.5, 0.0))})
    assert env.step(np.array([1.0, 0.0]))[1] == pytest.approx(1.0)      # toward at top speed
    assert env.step(np.array([-1.0, 0.0]))[1] == pytest.approx(-1.0)    # away
    assert env.step(np.array([0.0, 1.0]))[1] < 0.1                      # sideways: little progress
    env.reset()
    for _ in range(5):
        obs, reward, _, _, info = env.step(np.array([1.0, 0.0]))
    assert info["success"] and reward == pytest.approx(point.GOAL_BONUS)
    obs, reward, _, _, info = env.step(np.zeros(2))                       # staying keeps the bonus
    assert info["success"] and info["reward_at_goal"] == pytest.approx(point.GOAL_BONUS)


def test_the_top_down_frame_draws_the_point_and_the_goal_where_they_are(make_env):
    env = make_env("mtbench/PointGoal-v0", render_mode="rgb_array", width=88, height=88)
    task = env.unwrapped.task_distribution.test_tasks[0]
    env.reset(options={"task": task})
    frame = env.render()
    assert frame.shape == (88, 88, 3) and frame.dtype == np.uint8
    pixel = 88 / (2 * point.VIEW_HALF_WIDTH)  # pixels per unit, the start at the centre

    def at(x, y):
        return tuple(frame[int(44 - y * pixel), int(44 + x * pixel)])

    gx, gy = task.params["goal"]
    assert at(gx, gy) == point._GOAL and at(0.0, 0.0) == point._POINT
    with pytest.raises(RuntimeError, match="render_mode"):
        make_env("mtbench/PointGoal-v0").unwrapped.render()
