"""Property-based tests of tasks from outside: Task.from_dict / JSON round trips, reset(options=...) and
gym.make's keyword arguments, for every registered id."""

import functools
import inspect
import json
import math

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import mtbench
from mtbench.task import SPLITS, Task
from tests.conftest import ALL_IDS
from tests.fuzz import HUGE_INTS, ODD_FLOATS, assert_clear_error, few, garbage, scalars

TASK_KEYS = ("type", "params", "index", "split", "source")


@functools.lru_cache(maxsize=None)
def env_of(env_id: str):
    """One env per id for the whole session (reset options and tasks do not outlive an example)."""
    return gym.make(env_id)


def dist_of(env_id: str) -> mtbench.TaskDistribution:
    return env_of(env_id).unwrapped.task_distribution


@st.composite
def tasks(draw, env_id=None):
    """A task of some id's distribution: a train or test task, or a fresh draw."""
    env_id = env_id or draw(st.sampled_from(ALL_IDS))
    dist = dist_of(env_id)
    kind = draw(st.sampled_from(["train", "test", "sampled"]))
    if kind == "sampled":
        return dist.sample(1, seed=draw(st.integers(0, 2**32)))[0]
    split = dist.tasks(kind)
    return split[draw(st.integers(0, len(split) - 1))]


@given(tasks())
def test_every_family_s_tasks_round_trip_through_json(task):
    dist = dist_of(next(i for i in ALL_IDS if dist_of(i).name == task.source))
    text = json.dumps(task.to_dict(), allow_nan=False)  # strict JSON: no NaN can be in a task
    back = Task.from_json(text)
    assert back == task and hash(back) == hash(task) and back.to_json() == task.to_json()
    assert dist.check(back) is back
    np.testing.assert_array_equal(dist.task_features(back), dist.task_features(task))


@st.composite
def bent_task_dicts(draw):
    """A real task's dict with some fields replaced by garbage, some dropped, or some added."""
    data = draw(tasks()).to_dict()
    for key in draw(st.lists(st.sampled_from(TASK_KEYS), max_size=3, unique=True)):
        data[key] = draw(garbage())
    if draw(st.booleans()) and data["params"] and isinstance(data["params"], dict):
        name = draw(st.sampled_from(sorted(data["params"])))
        data["params"][name] = draw(st.one_of(scalars(), st.lists(scalars(), max_size=3), garbage()))
    if draw(st.integers(0, 9)) == 0:
        data.pop(draw(st.sampled_from(TASK_KEYS)))
    if draw(st.integers(0, 9)) == 0:
        data[draw(st.text(max_size=5))] = draw(scalars())
    return data


def _is_clean(task: Task) -> bool:
    params_ok = all(type(v) is float and math.isfinite(v) if not isinstance(v, tuple)
                    else all(type(x) is float and math.isfinite(x) for x in v) for v in task.params.values())
    return (isinstance(task.type, str) and isinstance(task.source, str) and task.split in SPLITS
            and type(task.index) is int and task.index >= 0 and params_ok)


@given(bent_task_dicts())
def test_task_from_a_bent_dict_is_a_clean_task_or_a_clear_error(data):
    try:
        task = Task.from_dict(data)
    except Exception as error:
        assert_clear_error(error)
        return
    assert _is_clean(task)
    hash(task)
    assert Task.from_json(task.to_json()) == task
    for env_id in ALL_IDS:  # no distribution takes it but through a clear error
        dist = dist_of(env_id)
        try:
            dist.check(task)
        except Exception as error:
            assert_clear_error(error)


@given(st.one_of(garbage(), st.text(max_size=40), st.binary(max_size=20).map(lambda b: b.decode("latin-1"))))
def test_task_from_json_of_any_text_is_a_task_or_a_clear_error(text):
    if not isinstance(text, str):
        text = json.dumps(text)
    try:
        task = Task.from_json(text)
    except Exception as error:
        assert_clear_error(error)
        return
    assert _is_clean(task)


# ------------------------------------------------------------------------------------------ reset
@st.composite
def reset_options(draw, env_id):
    """Options of reset: a task (of this id, another id, or a bent one), its dict, garbage, unknown keys."""
    options = {}
    if draw(st.booleans()):
        options["task"] = draw(st.one_of(tasks(env_id), tasks(), garbage(),
                                          tasks(env_id).map(lambda t: t.to_dict()),
                                          bent_task_dicts().map(_task_or_dict)))
    for key in draw(st.lists(st.sampled_from(["task_index", "tasks", "seed", "Task", ""]) | st.text(max_size=5),
                             max_size=2)):
        options[key] = draw(scalars())
    return draw(st.one_of(st.just(options), st.just(options), garbage(max_leaves=3)))


def _task_or_dict(data):
    try:
        return Task.from_dict(data)
    except ValueError:
        return data


def _check_step(env, obs, info):
    assert env.observation_space.contains(obs) or np.all(np.isfinite(obs)), obs
    assert info["task_type"] == env.unwrapped.task.type and info["task_index"] == env.unwrapped.task.index
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    assert np.all(np.isfinite(obs)) and math.isfinite(reward), (obs, reward)


@given(st.data())
def test_reset_with_any_options_resets_or_refuses_clearly(data):
    env_id = data.draw(st.sampled_from(ALL_IDS))
    env = env_of(env_id)
    before = env.unwrapped.task
    options = data.draw(reset_options(env_id))
    seed = data.draw(st.one_of(st.none(), st.integers(0, 2**32)))
    try:
        obs, info = env.reset(seed=seed, options=options)
    except Exception as error:
        assert_clear_error(error, (ValueError, TypeError))
        assert env.unwrapped.task == before  # a refused option leaves the env's task as it was
        return
    if isinstance(options, dict) and isinstance(options.get("task"), Task):
        assert env.unwrapped.task == options["task"]
    _check_step(env, obs, info)


# ------------------------------------------------------------------------------------------- make
def _options_of(env_id: str) -> dict:
    """The env class's keyword options with their defaults (the registry's kwargs filled in)."""
    info = mtbench.env_info(env_id)
    module, name = info.entry_point.split(":")
    cls = getattr(__import__(module, fromlist=[name]), name)
    params = inspect.signature(cls.__init__).parameters
    return {k: p.default for k, p in params.items() if k != "self"}


# Building Meta-World's goals for another seed takes seconds and writes the user's task cache, and a
# render size is only used when rendering: the options a fuzzed gym.make may vary, per id.
_SLOW_OPTIONS = {"task_seed"}


def _value_for(name: str, default):
    near = {"reward_mode": st.sampled_from(list(mtbench.REWARD_MODES) + ["Balanced", "", "none"]),
            "types": st.one_of(st.lists(st.sampled_from(["dir", "goal", "forward", "backward", "vel", "to-goal",
                                                         "stand", "walk", "x"]), max_size=3), st.text(max_size=4)),
            "render_mode": st.sampled_from([None, "rgb_array", "depth_array", "human", ""]),
            "num_train_tasks": st.one_of(st.integers(-2, 12), HUGE_INTS),
            "num_test_tasks": st.one_of(st.integers(-2, 12), HUGE_INTS),
            "task_seed": st.one_of(st.integers(-2, 2**64), ODD_FLOATS),
            "n_blocks": st.integers(-1, 7)}
    if name == "render_mode":  # gym.make itself calls render_mode.endswith() before the env sees it
        return near[name]
    return st.one_of(near.get(name, st.nothing()), st.just(default), scalars())


@st.composite
def make_kwargs(draw, env_id):
    options = _options_of(env_id)
    chosen = draw(st.lists(st.sampled_from(sorted(options)), max_size=3, unique=True))
    kwargs = {k: draw(_value_for(k, options[k])) for k in chosen
              if not (k in _SLOW_OPTIONS and env_id.startswith("mtbench/MetaWorld"))}
    if draw(st.booleans()):
        kwargs["max_episode_steps"] = draw(st.one_of(st.integers(-2, 50), scalars()))
    if draw(st.integers(0, 4)) == 0:
        kwargs[draw(st.sampled_from(["reward", "rewardmode", "seed", "max_steps"]) | st.text(min_size=1, max_size=5))] = draw(scalars())
    return kwargs


@given(st.data())
@few(0.5)
def test_gym_make_with_any_keyword_arguments_makes_a_working_env_or_refuses_clearly(data):
    env_id = data.draw(st.sampled_from(ALL_IDS))
    kwargs = data.draw(make_kwargs(env_id))
    if env_id.startswith("mtbench/MetaWorld") and "task_seed" in kwargs:
        kwargs.pop("task_seed")
    try:
        env = gym.make(env_id, **kwargs)
    except Exception as error:
        assert_clear_error(error, (ValueError, TypeError))
        return
    try:
        obs, info = env.reset(seed=0)
        _check_step(env, obs, info)
    except gym.error.DependencyNotInstalled as error:
        # render_mode="human": gymnasium wraps an rgb_array env in HumanRendering, whose first frame needs pygame
        # (not a dependency of mtbench), and it says so
        assert kwargs.get("render_mode") == "human" and "pygame" in str(error), error
    finally:
        env.close()


@pytest.mark.parametrize("seed", [-1, 1.5, "0", None, 2**64, math.nan])
def test_meta_world_refuses_a_bad_task_seed_before_building_goals(seed, tmp_path, monkeypatch):
    monkeypatch.setenv("MTBENCH_CACHE", str(tmp_path))
    with pytest.raises(Exception) as caught:
        gym.make("mtbench/MetaWorldReachPush-v0", task_seed=seed)
    assert_clear_error(caught.value, (ValueError, TypeError))
    assert not list(tmp_path.iterdir())  # nothing built or cached for it
