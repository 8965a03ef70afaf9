"""The task-switching gymnasium env every mtbench family builds on.

It owns what is common to all families and nothing else: the task distribution, the current task
(switched by ``reset(options={"task": task})`` or :meth:`TaskEnv.set_task`), the reward mode, the
action check, and the ``task_type`` / ``task_index`` keys of every info dict. A family supplies
three methods: ``_apply_task(task)`` (choose the reward function, move markers),
``_reset_state() -> obs`` and ``_transition(action) -> (obs, reward, terminated, truncated, info)``.
MuJoCo families get the last two half-written by :class:`mtbench.mujoco_env.MujocoEnv`.

A family whose reward is a function of the transition alone (the body's position is in the
observation) also supplies ``relabel_rewards(tasks, obs, actions, next_obs)``: the rewards those
transitions would have earned under other tasks, what hindsight task relabelling needs (Point and
Wheel do; the others' observations omit the position their rewards read, so they raise).

Two readouts serve recorded episodes (``mtbench.episodes``) and drawings of them: every family
supplies ``body_pose()``, and a family whose tasks point somewhere overrides ``task_marks()``.

Actions: the wrong shape, or any NaN or infinity, raises ValueError. A finite action outside the
action space is clipped to it, and the clipped action is what the reward's control cost sees.
"""

from __future__ import annotations

import functools
import inspect
from collections.abc import Mapping
from typing import Any

import gymnasium as gym
import numpy as np

from mtbench.task import Task, TaskDistribution

REWARD_MODES = ("original", "balanced")
_FLOAT64 = np.dtype(np.float64)
RESET_OPTIONS = ("task",)
RELABEL_FAMILIES = ("PointEnv", "WheelEnv")  # the families with TaskEnv.relabel_rewards
# The largest weight, tolerance, bonus or noise scale an option takes: far beyond any sensible value, and
# small enough that a reward built from it stays finite.
MAX_OPTION = 1e6


def family_options(cls):
    """Make an unknown keyword option of ``cls`` a TypeError that lists the valid options."""
    init = cls.__init__
    valid = [name for name in inspect.signature(init).parameters if name != "self"]

    @functools.wraps(init)
    def checked_init(self, *args, **kwargs):
        unknown = sorted(set(kwargs) - set(valid))
        if unknown:
            raise TypeError(f"{cls.__name__} got unknown option(s) {unknown}; valid options: {valid}")
        init(self, *args, **kwargs)

    cls.__init__ = checked_init
    return cls


def type_names(types: Any) -> tuple[str, ...]:
    """The ``types`` option of gym.make as a tuple of names; a ValueError for a lone string or anything not a
    sequence of strings (the family then checks the names against its own)."""
    if isinstance(types, (str, bytes)) or not isinstance(types, (list, tuple)) \
            or not all(isinstance(t, str) for t in types):
        raise ValueError(f"option types must be a list of task type names, got {types!r}")
    return tuple(types)


def float_option(name: str, value: Any, low: float = 0.0, high: float = MAX_OPTION) -> float:
    """A number option of gym.make (a weight, tolerance, bonus or noise scale) as a float in [low, high];
    a ValueError naming the option otherwise (NaN, infinity, a string, a value out of range)."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)) \
            or not low <= value <= high:
        raise ValueError(f"option {name} must be a number from {low:g} to {high:g}, got {value!r}")
    return float(value)


def int_option(name: str, value: Any, low: int = 1) -> int:
    """An int option of gym.make (a render width or height) of at least ``low``; a ValueError naming it otherwise."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
        raise ValueError(f"option {name} must be an int of at least {low}, got {value!r}")
    return int(value)


def sum_of_squares(values: list[float]) -> float:
    """Σ v², summed left to right in Python floats.

    Cheaper than numpy for an action's few entries; :func:`batch_sum_of_squares` gives the same
    bits for a batch, so single and vector envs agree exactly.
    """
    total = 0.0
    for v in values:
        total += v * v
    return total


def batch_sum_of_squares(x: np.ndarray) -> np.ndarray:
    """Row-wise Σ v² of a 2-D array, in the same left-to-right order as :func:`sum_of_squares`."""
    return np.cumsum(x * x, axis=1)[:, -1]


def check_reward_mode(reward_mode: str) -> str:
    if reward_mode not in REWARD_MODES:
        raise ValueError(f"reward_mode {reward_mode!r} is not one of {REWARD_MODES}")
    return reward_mode


class TaskEnv(gym.Env):
    """A gymnasium env over a :class:`TaskDistribution`; the current task persists until changed."""

    def __init__(self, task_distribution: TaskDistribution, reward_mode: str, render_mode: str | None = None):
        self.task_distribution = task_distribution
        self.reward_mode = check_reward_mode(reward_mode)
        render_modes = self.metadata.get("render_modes", [])
        if render_mode is not None and render_mode not in render_modes:
            raise ValueError(f"render_mode {render_mode!r} is not one of {render_modes + [None]}")
        self.render_mode = render_mode
        if len(self.action_space.shape) != 1:
            raise ValueError(f"mtbench action spaces are flat boxes, got shape {self.action_space.shape}")
        self._action_shape = self.action_space.shape
        # The fast path of _check_action tests the tightest bounds over all dimensions; a box
        # with per-dimension bounds still clips each dimension to its own on the slow path.
        self._low, self._high = float(self.action_space.low.max()), float(self.action_space.high.min())
        self._task: Task | None = None
        self._has_reset = False
        self.set_task(task_distribution.train_tasks[0] if task_distribution.train_tasks
                      else task_distribution.sample(1, seed=0)[0])

    @property
    def task(self) -> Task:
        """The current task."""
        return self._task

    def set_task(self, task: Task) -> None:
        """Switch to ``task`` at once (the next step is rewarded by it); the state is not reset."""
        self.task_distribution.check(task)
        self._task = task
        self._task_info = {"task_type": task.type, "task_index": task.index}
        self._apply_task(task)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        if options is not None and not isinstance(options, Mapping):
            raise ValueError(f"reset options must be a dict of option name to value, got {options!r}; "
                             f"valid options: {list(RESET_OPTIONS)}")
        if options:
            unknown = sorted((k for k in options if k not in RESET_OPTIONS), key=repr)
            if unknown:
                raise ValueError(f"unknown reset option(s) {unknown}; valid options: {list(RESET_OPTIONS)}")
            if "task" in options:
                self.set_task(options["task"])
        obs = self._reset_state()
        self._has_reset = True
        return obs, dict(self._task_info)

    def step(self, action):
        if not self._has_reset:
            raise gym.error.ResetNeeded("Cannot call env.step() before calling env.reset()")
        obs, reward, terminated, truncated, info = self._transition(self._check_action(action))
        info.update(self._task_info)
        return obs, reward, terminated, truncated, info

    def _check_action(self, action) -> np.ndarray:
        """``action`` as a float64 array inside the action space; ValueError if malformed.

        The common case (a float64 array in range) costs a few hundred nanoseconds: one ``tolist``
        and three builtins over Python floats. ``sum`` propagates NaN and infinity, and an infinite
        entry also fails the range test, so only an action that needs clipping or is malformed
        reaches numpy's slower checks.
        """
        if type(action) is np.ndarray and action.dtype is _FLOAT64:
            a = action
        else:
            try:
                a = np.asarray(action, dtype=np.float64)
            except (TypeError, ValueError) as error:
                raise ValueError(f"action must be numeric with shape {self._action_shape}, got {action!r}") from error
        if a.shape != self._action_shape:
            raise ValueError(f"action has shape {a.shape}, expected {self._action_shape} "
                             f"(the env's action_space is {self.action_space})")
        values = a.tolist()
        total = sum(values)
        if total == total and min(values) >= self._low and max(values) <= self._high:
            return a
        if not np.all(np.isfinite(a)):
            raise ValueError(f"action contains NaN or infinity: {action!r}")
        return np.clip(a, self.action_space.low, self.action_space.high)

    # What a family supplies (see the module docstring).
    def _apply_task(self, task: Task) -> None:
        raise NotImplementedError

    def _reset_state(self) -> np.ndarray:
        raise NotImplementedError

    def _transition(self, action: np.ndarray):
        raise NotImplementedError

    def relabel_rewards(self, tasks, obs, actions, next_obs) -> np.ndarray:
        """The reward each transition would have earned under each of ``tasks``, in this env's reward mode.

        ``obs``, ``actions`` and ``next_obs`` have shape (len(tasks), n, dim): row i holds n transitions
        to score under ``tasks[i]`` (transitions collected under any task, since the dynamics do not
        depend on it). Returns float64 rewards of shape (len(tasks), n), equal to what ``step`` paid up
        to the precision of the stored observations. Only for families whose reward the transition
        determines; the others raise NotImplementedError.
        """
        raise NotImplementedError(
            f"{type(self).__name__} cannot relabel rewards: its reward reads state that its observation omits; "
            f"the families that can are {list(RELABEL_FAMILIES)}")

    def _relabel_inputs(self, tasks, obs, actions, next_obs) -> tuple[tuple[Task, ...], np.ndarray, np.ndarray, np.ndarray]:
        """``relabel_rewards``' arguments checked (tasks of this distribution, matching shapes) as float64 arrays."""
        tasks = tuple(tasks)
        for task in tasks:
            self.task_distribution.check(task)
        obs, actions, next_obs = (np.asarray(a, np.float64) for a in (obs, actions, next_obs))
        want = {"obs": self.observation_space.shape[0], "actions": self.action_space.shape[0],
                "next_obs": self.observation_space.shape[0]}
        n = obs.shape[1] if obs.ndim == 3 else None
        for name, array in zip(want, (obs, actions, next_obs)):
            if array.ndim != 3 or array.shape[:2] != (len(tasks), n) or array.shape[2] != want[name]:
                raise ValueError(f"{name} must have shape (len(tasks)={len(tasks)}, n, {want[name]}) with the same n "
                                 f"as obs, got {array.shape}")
        return tasks, obs, actions, next_obs

    def body_pose(self) -> dict[str, float]:
        """Where the body is now, by name: ``"x"``, ``"y"`` (m, the world frame) where it moves in a plane,
        ``"heading"`` (rad) where it faces a way in it, ``"z"`` where it moves in 3-D, and family-specific
        entries (the Pusher's ``"block{i}_x"``); a planar runner has ``"x"`` alone. Reads state only."""
        raise NotImplementedError

    def task_marks(self) -> dict:
        """The current task's reference points in :meth:`body_pose`'s frame, for drawing: ``"goal"``
        (coordinates), ``"goal_radius"`` (success is within it of the goal), ``"direction"`` (rad in the
        x-y plane), and family-specific entries; empty where a task points nowhere (a target speed)."""
        return {}
