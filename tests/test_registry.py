"""Tests over every registered id: the registry-wide contract of DESIGN.md."""

import importlib
import json
import math
import subprocess
import sys
import re

import gymnasium as gym
import numpy as np
import pytest

import mtbench
from tests.conftest import ALL_IDS
from tests.helpers import check_env_strictly, observation_tables, rollout


def test_every_id_is_registered_with_its_metadata():
    assert ALL_IDS, "no ids registered"
    for info in mtbench.list_envs():
        spec = gym.spec(info.id)
        assert spec.max_episode_steps == info.max_episode_steps
        assert isinstance(spec.entry_point, str)
        assert info.reward_modes == mtbench.REWARD_MODES


@pytest.mark.parametrize("env_id", ALL_IDS)
def test_gymnasium_check_env_passes(env_id, make_env):
    check_env_strictly(make_env(env_id).unwrapped)


@pytest.mark.parametrize("env_id", ALL_IDS)
def test_metadata_matches_the_env_and_its_docstring(env_id, make_env):
    info = mtbench.env_info(env_id)
    env = make_env(env_id)
    base = env.unwrapped
    assert base.task_distribution.types == info.types
    assert env.observation_space.shape == (info.obs_dim,)
    assert env.action_space.shape == (info.act_dim,)
    module = importlib.import_module(type(base).__module__)
    tables = observation_tables(module.__doc__)
    assert tables.get(info.obs_dim) == info.obs_dim, f"no observation table of {info.obs_dim} rows: {tables}"
    assert all(declared == listed for declared, listed in tables.items()), tables
    assert module.MAX_EPISODE_STEPS == info.max_episode_steps
    for task_type in info.types:
        assert f"| {task_type} |" in module.__doc__, f"no row for {task_type!r} in the task-type table"
    assert info.id in module.__doc__
    length = base.task_distribution.num_task_features
    assert f"``{info.id}`` {length}" in module.__doc__, f"the Task features section does not give {info.id}'s length {length}"


@pytest.mark.parametrize("env_id", ALL_IDS)
@pytest.mark.parametrize("reward_mode", mtbench.REWARD_MODES)
def test_same_seed_and_actions_give_identical_episodes(env_id, reward_mode, make_env):
    task = make_env(env_id).unwrapped.task_distribution.test_tasks[-1]
    a = rollout(make_env(env_id, reward_mode=reward_mode), seed=7, steps=50, task=task)
    b = rollout(make_env(env_id, reward_mode=reward_mode), seed=7, steps=50, task=task)
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])


@pytest.mark.parametrize("env_id", ALL_IDS)
@pytest.mark.parametrize("reward_mode", mtbench.REWARD_MODES)
def test_rewards_are_finite_and_sum_of_terms_and_infos_carry_the_task(env_id, reward_mode, make_env):
    env = make_env(env_id, reward_mode=reward_mode)
    dist = env.unwrapped.task_distribution
    for task in dist.train_tasks[:2] + dist.test_tasks[:2]:
        observations, rewards, infos = rollout(env, seed=1, steps=10_000, task=task)
        # Only TimeLimit ends an episode, unless the env terminated it (an Ant that flipped over).
        assert len(rewards) == mtbench.env_info(env_id).max_episode_steps or infos[-1]["terminated"]
        assert np.all(np.isfinite(observations)) and np.all(np.isfinite(rewards))
        assert observations.std(axis=0).max() > 0, "the observation never changes"
        for reward, info in zip(rewards, infos[1:]):
            terms = {k: v for k, v in info.items() if k.startswith("reward_")}
            info.pop("terminated")
            assert terms, "no reward_<term> entries in info"
            assert math.isclose(sum(terms.values()), reward, rel_tol=1e-9, abs_tol=1e-9)
        for info in infos:
            assert info["task_type"] == task.type and info["task_index"] == task.index
        if task.type == "goal":
            assert all(isinstance(info["success"], bool) for info in infos[1:])


@pytest.mark.parametrize("env_id", ALL_IDS)
def test_task_switching_by_reset_option_and_set_task(env_id, make_env):
    env = make_env(env_id)
    base = env.unwrapped
    dist = base.task_distribution
    first, other = dist.train_tasks[0], dist.test_tasks[-1]
    _, info = env.reset(seed=0, options={"task": other})
    assert base.task == other and (info["task_type"], info["task_index"]) == (other.type, other.index)
    _, info = env.reset(seed=0)
    assert base.task == other, "the task must stay until changed"
    base.set_task(first)
    _, _, _, _, info = env.step(env.action_space.sample())
    assert (info["task_type"], info["task_index"]) == (first.type, first.index)
    sampled = dist.sample(1, seed=5)[0]
    env.reset(options={"task": sampled})
    assert base.task == sampled


@pytest.mark.parametrize("env_id", ALL_IDS)
def test_bad_input_gets_clear_errors(env_id, make_env):
    with pytest.raises(ValueError, match=r"reward_mode 'fair' is not one of \('original', 'balanced'\)"):
        gym.make(env_id, reward_mode="fair")
    with pytest.raises(TypeError, match=r"unknown option\(s\) \['goal_radius_typo'\]; valid options: .*reward_mode"):
        gym.make(env_id, goal_radius_typo=1.0)
    with pytest.raises(ValueError, match=r"task types \['dir', 'push'\] must be"):
        gym.make(env_id, types=("dir", "push"))
    env = make_env(env_id)
    base = env.unwrapped
    with pytest.raises(gym.error.ResetNeeded, match="before calling env.reset"):
        env.step(env.action_space.sample())
    env.reset(seed=0)
    shape = env.action_space.shape
    wrong = shape[0] + 1
    with pytest.raises(ValueError, match=rf"action has shape \({wrong},\), expected {re.escape(str(shape))}"):
        env.step(np.zeros(wrong))
    for bad in (np.nan, np.inf, -np.inf):
        action = np.zeros(shape)
        action[0] = bad
        with pytest.raises(ValueError, match="NaN or infinity"):
            env.step(action)
    with pytest.raises(ValueError, match="numeric"):
        env.step("left")
    with pytest.raises(ValueError, match=r"unknown reset option\(s\) \['tsk'\]"):
        env.reset(options={"tsk": base.task})
    other = "mtbench/PointDir-v0" if not env_id.startswith("mtbench/Point") else "mtbench/WheelDir-v0"
    foreign = make_env(other).unwrapped.task_distribution.train_tasks[0]
    with pytest.raises(ValueError, match="comes from distribution"):
        env.reset(options={"task": foreign})
    wrong_type = mtbench.Task("push", {}, 0, "sampled", base.task_distribution.name)
    with pytest.raises(ValueError, match="'push' is not one of this distribution's types"):
        base.set_task(wrong_type)


@pytest.mark.parametrize("env_id", ALL_IDS)
def test_out_of_range_actions_are_clipped(env_id, make_env):
    task = make_env(env_id).unwrapped.task_distribution.train_tasks[0]
    big, clipped = make_env(env_id), make_env(env_id)
    big.reset(seed=0, options={"task": task})
    clipped.reset(seed=0, options={"task": task})
    action = np.full(big.action_space.shape, 5.0)
    action[-1] = -7.0
    a = big.step(action)
    b = clipped.step(np.clip(action, -1.0, 1.0))
    np.testing.assert_array_equal(a[0], b[0])
    assert a[1] == b[1]


# Where each family's observation shows its pose (field -> observation index); None: it does not, and the
# pose is compared with the physics state instead. The Ant shows x, y only in its goal observation.
OBSERVED_POSE = {"point": {"x": 0, "y": 1}, "wheel": {"x": 0, "y": 1}, "ant": {"x": 0, "y": 1},
                 "pusher": {"x": 0, "y": 1, "heading": 2, "block0_x": 3, "block0_y": 4, "block2_y": 8},
                 "metaworld": {"x": 0, "y": 1, "z": 2}, "cheetah": None, "dmc": None}
MARK_KEYS = {"goal", "goal_radius", "direction", "target_block", "reference_block"}


@pytest.mark.parametrize("env_id", ALL_IDS)
def test_body_pose_is_the_body_s_position_and_task_marks_what_the_task_points_at(env_id, make_env):
    info = mtbench.env_info(env_id)
    env = make_env(env_id)
    base = env.unwrapped
    dist = base.task_distribution
    for task in (dist.test_tasks[0], dist.test_tasks[-1]):
        obs, _ = env.reset(seed=3, options={"task": task})
        start = base.body_pose()
        for _ in range(30):
            obs, *_ = env.step(np.ones(env.action_space.shape))
        pose = base.body_pose()
        assert "x" in pose and all(isinstance(v, float) and math.isfinite(v) for v in pose.values())
        assert pose != start, "the body did not move"
        observed = OBSERVED_POSE[info.family]
        if info.family == "ant" and "goal" not in dist.types:
            observed = None
        if observed is not None:
            for name, index in observed.items():
                assert pose[name] == obs[index], (name, pose[name], obs[index])
        else:  # a planar runner: its root's x slide is the first joint that moves along x
            qpos = base.physics.data.qpos if info.family == "dmc" else base.data.qpos
            assert pose["x"] in qpos.tolist()
        marks = base.task_marks()
        assert set(marks) <= MARK_KEYS, marks
        if "goal" in marks:
            assert len(marks["goal"]) == (3 if "z" in pose else 2)
        if info.family in ("point", "wheel", "ant"):
            assert set(marks) == ({"goal", "goal_radius"} if task.type == "goal" else {"direction"})
            if task.type == "goal":
                assert marks["goal"] == list(task.params["goal"])
            elif task.type == "dir":
                assert marks["direction"] == task.params["direction"]
    if info.family == "wheel":  # the heading is the observed (cos, sin)
        assert math.isclose(math.cos(pose["heading"]), obs[2]) and math.isclose(math.sin(pose["heading"]), obs[3])


def test_unknown_ids_are_named():
    with pytest.raises(gym.error.NameNotFound, match="WheelDirGol"):
        gym.make("mtbench/WheelDirGol-v0")
    with pytest.raises(gym.error.VersionNotFound, match="v0"):
        gym.make("mtbench/WheelDirGoal-v9")
    with pytest.raises(ValueError, match=r"unknown mtbench id 'mtbench/Nope-v0'; registered ids: .*WheelDirGoal-v0"):
        mtbench.env_info("mtbench/Nope-v0")
    with pytest.raises(ValueError, match=r"family 'humanoid' is not one of \['ant', 'cheetah', 'dmc', 'metaworld', 'point', 'pusher', 'wheel'\]"):
        mtbench.list_envs("humanoid")


def test_make_without_prior_import_and_without_torch():
    code = ("import json, sys, gymnasium as gym\n"
            "env = gym.make('mtbench:mtbench/WheelDirGoal-v0')\n"
            "env.reset(seed=0); env.step(env.action_space.sample())\n"
            "assert 'torch' not in sys.modules, 'mtbench imported torch'\n"
            "print(json.dumps([t.to_dict() for t in env.unwrapped.task_distribution.train_tasks]))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    here = gym.make("mtbench/WheelDirGoal-v0").unwrapped.task_distribution.train_tasks
    assert [mtbench.Task.from_dict(d) for d in json.loads(out.stdout)] == list(here)
