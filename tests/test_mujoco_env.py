import os
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest


def test_diverging_physics_ends_the_episode_without_nan(make_env):
    env = make_env("mtbench/WheelDirGoal-v0")
    env.reset(seed=0)
    env.unwrapped.data.qvel[:] = 1e30
    obs, reward, terminated, truncated, info = env.step(np.zeros(2))
    assert info["physics_diverged"] is True
    assert truncated and not terminated and reward == 0.0
    assert np.all(np.isfinite(obs))
    env.reset(seed=0)  # usable again
    obs, reward, *_ , info = env.step(np.ones(2))
    assert "physics_diverged" not in info and np.isfinite(reward)


def test_conventions_of_gymnasium_mujoco_envs(make_env):
    base = make_env("mtbench/WheelDir-v0").unwrapped
    assert base.frame_skip == 5 and base.dt == pytest.approx(0.05)
    assert base.model.nu == 2 and base.data.qpos.shape == base.init_qpos.shape
    base.set_state(base.init_qpos + 0.5, base.init_qvel)
    assert base.data.qpos[0] == pytest.approx(0.5)
    assert base.metadata["render_fps"] == 20


def _render_or_skip(env):
    try:
        return env.render()
    except Exception as error:  # no EGL on this machine: the rest of the suite still holds
        pytest.skip(f"headless rendering unavailable here: {error}")


def test_headless_rgb_rendering_shows_the_task():
    env = gym.make("mtbench/WheelGoal-v0", render_mode="rgb_array", width=96, height=64)
    try:
        env.reset(seed=0)
        frame = _render_or_skip(env)
        assert frame.shape == (64, 96, 3) and frame.dtype == np.uint8
        assert frame.std() > 0
        dist = env.unwrapped.task_distribution
        env.reset(options={"task": dist.train_tasks[1]})
        assert not np.array_equal(frame, env.render()), "moving the goal marker changes the frame"
    finally:
        env.close()


def test_depth_rendering():
    env = gym.make("mtbench/WheelDir-v0", render_mode="depth_array", width=32, height=32)
    try:
        env.reset(seed=0)
        depth = _render_or_skip(env)
        assert depth.shape == (32, 32) and np.all(np.isfinite(depth))
    finally:
        env.close()


_UNCLOSED = """
import gc, tempfile, weakref
weakref.finalize(tempfile, print, "", end="")  # a finalizer made before any renderer, as libraries do
import gymnasium as gym, mtbench
for env_id in ("mtbench/WheelGoal-v0", "mtbench/DMCWalker-v0", "mtbench/MetaWorldReachPush-v0"):
    kept = gym.make(env_id, render_mode="rgb_array")
    kept.reset(seed=0)
    kept.render()  # never closed: released at interpreter exit
dropped = gym.make("mtbench/AntGoal-v0", render_mode="rgb_array", width=32, height=32)
dropped.reset(seed=0)
dropped.render()
renderer = dropped.unwrapped._renderer
del dropped
gc.collect()
assert renderer._gl_context is None, "a collected env released its renderer"
"""


def test_an_env_never_closed_renders_and_exits_cleanly():
    probe = gym.make("mtbench/WheelGoal-v0", render_mode="rgb_array", width=8, height=8)
    probe.reset(seed=0)
    try:
        _render_or_skip(probe)
    finally:
        probe.close()
    result = subprocess.run([sys.executable, "-c", _UNCLOSED], capture_output=True, text=True,
                            env={**os.environ, "MUJOCO_GL": "egl"})
    assert result.returncode == 0, result.stderr
    assert result.stderr == ""


@pytest.mark.filterwarnings("ignore:.*render_mode.*not in the possible render_modes")
def test_bad_render_arguments(make_env):
    with pytest.raises(ValueError, match=r"render_mode 'ansi' is not one of \['rgb_array', 'depth_array', None\]"):
        gym.make("mtbench/WheelDir-v0", render_mode="ansi")
    with pytest.raises(ValueError, match=r"camera 'side' is not in the model; cameras: \['top', 'track', -1\]"):
        gym.make("mtbench/WheelDir-v0", camera="side")
    env = make_env("mtbench/WheelDir-v0")
    env.reset(seed=0)
    with pytest.raises(RuntimeError, match="render_mode"):
        env.unwrapped.render()


# One id per family that renders through mtbench's own code (dm-control and Meta-World render with theirs).
RENDERED = ["mtbench/PointDirGoal-v0", "mtbench/WheelDirGoal-v0", "mtbench/AntDirGoal-v0",
            "mtbench/AntForwardBackward-v0", "mtbench/PusherBlocks-v0", "mtbench/HalfCheetahVel-v0"]


def _filmed_rollout(env, task, steps: int, render: bool):
    obs, _ = env.reset(seed=3, options={"task": task})
    rng = np.random.default_rng(0)
    observations, rewards, frames = [obs], [], [env.render()] if render else []
    for _ in range(steps):
        obs, reward, *_ = env.step(rng.uniform(-1, 1, env.action_space.shape))
        observations.append(obs)
        rewards.append(reward)
        if render:
            frames.append(env.render())
    return np.array(observations), np.array(rewards), frames


@pytest.mark.parametrize("env_id", RENDERED)
def test_rendering_changes_no_observation_or_reward(env_id, make_env):
    plain, filmed = make_env(env_id), make_env(env_id, render_mode="rgb_array", width=48, height=48)
    dist = plain.unwrapped.task_distribution
    for task in dist.test_tasks[:len(dist.test_types)]:  # one of each type
        obs, rewards, _ = _filmed_rollout(plain, task, 8, render=False)
        try:
            filmed_obs, filmed_rewards, frames = _filmed_rollout(filmed, task, 8, render=True)
        except Exception as error:  # no EGL on this machine
            pytest.skip(f"headless rendering unavailable here: {error}")
        np.testing.assert_array_equal(filmed_obs, obs)
        np.testing.assert_array_equal(filmed_rewards, rewards)
        assert frames[0].shape == (48, 48, 3) and frames[0].dtype == np.uint8


@pytest.mark.parametrize("env_id", ["mtbench/PointDirGoal-v0", "mtbench/WheelDirGoal-v0", "mtbench/AntDirGoal-v0",
                                    "mtbench/AntForwardBackward-v0"])
def test_the_frame_shows_the_task(env_id, make_env):
    """Two tasks from the same reset seed: the same state, so only what the frame shows of the task differs."""
    env = make_env(env_id, render_mode="rgb_array", width=64, height=64)
    frames = []
    for task in env.unwrapped.task_distribution.test_tasks[:2]:
        env.reset(seed=0, options={"task": task})
        frames.append(_render_or_skip(env))
    assert not np.array_equal(*frames)


@pytest.mark.parametrize("env_id", ["mtbench/AntDirGoal-v0", "mtbench/PusherBlocks-v0"])
def test_families_without_marker_bodies_draw_their_task_into_the_frame(env_id, make_env, monkeypatch):
    env = make_env(env_id, render_mode="rgb_array", width=64, height=64)
    base = env.unwrapped
    ngeom = base.model.ngeom
    for task in base.task_distribution.test_tasks[:2]:
        env.reset(seed=0, options={"task": task})
        marked = _render_or_skip(env)
        assert base._renderer.scene.ngeom > ngeom
        with monkeypatch.context() as m:
            m.setattr(base, "_draw_task", lambda scene: None)
            assert not np.array_equal(marked, env.render())
    assert base.model.ngeom == ngeom, "drawn into the frame, never added to the model"
