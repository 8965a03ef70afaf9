"""Batched vector envs: one task per sub-env, physics on every core, observations and rewards as arrays.

``gym.make_vec(id, num_envs=N)`` returns a :class:`TaskVectorEnv` for every mtbench id (through
the spec's ``vector_entry_point``), not a SyncVectorEnv of Python objects:

- one task per sub-env: ``reset(seed=s, options={"tasks": [t_0, ..., t_{N-1}]})`` or
  :meth:`TaskVectorEnv.set_tasks`; ``infos["task_type"]`` and ``infos["task_index"]`` are arrays
  (object and int, with gymnasium's ``_key`` masks) in every reset and step info;
- ``reset(options={"reset_mask": m})`` resets only the sub-envs where ``m`` is True; the others go on
  from where they are, and reset returns their last observation (that of the last step or reset);
- gymnasium's SAME_STEP autoreset: a sub-env whose episode ends is reset within the same step,
  and its real last observation is in ``infos["final_obs"]`` (its info in ``infos["final_info"]``),
  which is what an off-policy replay buffer needs; ``infos["final_info"]["body_pose"]`` holds the
  sub-env's ``body_pose()`` at that last step, before the reset (an object array, masked by
  ``"_body_pose"``), and :meth:`TaskVectorEnv.body_poses` reads the sub-envs' poses now;
- sub-env i is seeded with ``seed + i``, as gymnasium's vector envs do, and every result is
  identical to N single envs stepped with the same seeds and actions (a test checks this).

How a MuJoCo step runs: the sub-envs' models are compiled from the same file with the same
options, so when they are bit for bit the same (checked once, at construction) every sub-env is
given the first one's model (the same physics, and one model in the cache instead of N). The
physics is the physics limit's own loop, ``ctrl[:] = action; mj_step(model, data, nstep=frame_skip)``
(then the family's ``post_step``, the Ant's ``mj_rnePostConstraint``), run on ``num_threads``
threads at once: the main thread and persistent worker threads draw the next sub-env from one
shared iterator, so a thread that finishes early (an Ant whose contacts are cheap) takes more
(MuJoCo releases the GIL inside ``mj_step``, so they run on every core). Nothing else runs per
sub-env: the divergence counters, qpos, qvel and the family's readouts (``batch_readouts``: the
HalfCheetah's torso position, the Ant's contact forces) are gathered for all sub-envs by one
``np.concatenate`` each, and the family's ``batch_transition`` computes observations, rewards,
terminations and reward terms for all N at once with numpy. A sub-env whose MuJoCo divergence
counters rose is diverged exactly as a single env's ``_simulate`` says; one whose qpos or qvel is
NaN or infinite after the step, which MuJoCo's checks would only see at the next step, counts as
diverged too (``infos["physics_diverged"]``, its state reset), so no NaN reaches a learner.

Per-sub-env stepping, through each sub-env's own ``_simulate`` and ``_transition``: Point (pure
numpy, microseconds a step) and dm-control and Meta-World, whose rewards are their packages' own
Python, always; and a batched family in any step where a sub-env's ``_simulate`` has been replaced
on the instance (how tests inject faults), with the physics still on the threads.

Why not ``mujoco.rollout``: one C call would step every sub-env on a thread pool, but it cannot be
exact here. Its state is ``mjSTATE_FULLPHYSICS``, which leaves out ``qacc_warmstart``; it takes an
initial warmstart but returns none, so the second env step of a rollout-stepped sub-env starts
its constraint solver from another point than ``mj_step`` would. Measured with mujoco 3.3.0
(2026-12-16): given the true warmstart, one env step of rollout is bit-identical to ``mj_step`` for
Wheel, HalfCheetah, Ant and Pusher; carried from step to step with the best warmstart its outputs
allow (the last substep's velocity difference over the timestep), Wheel states differ from the
first step on (by 1e-13 over 200 steps), HalfCheetah and Ant from the second (by 10 and 1.9 after
200 steps: contact chaos), and Pusher happened to match. It also stops a rollout at any MuJoCo
warning, where ``mj_step`` resets and goes on.

Threads: by default one per core this process may use (``os.sched_getaffinity``), with at
least two sub-envs each (so 1, no worker, for fewer than 4 sub-envs, where a hand-off costs more
than it saves); ``num_threads`` sets it. A learner that steps envs while torch trains
should keep torch and OpenMP at one thread during collection (``torch.set_num_threads(1)``,
``OMP_WAIT_POLICY=PASSIVE``), or spin-waiting OpenMP threads starve the stepping threads.
"""

from __future__ import annotations

import itertools
import operator
import os
import threading
import weakref
from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from mtbench.mujoco_env import MujocoEnv
from mtbench.task import Task
from mtbench.task_env import TaskEnv

RESET_OPTIONS = ("tasks", "reset_mask")


def _resolve(entry_point: str) -> type[TaskEnv]:
    module, name = entry_point.split(":")
    return getattr(__import__(module, fromlist=[name]), name)


def available_cores() -> int:
    """The cores this process may run on (its CPU affinity, where the platform has one)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # macOS and Windows have no sched_getaffinity
        return os.cpu_count() or 1


def default_num_threads(num_envs: int) -> int:
    """One physics thread per available core, with at least two sub-envs each (so 1 for fewer than 4)."""
    return max(1, min(available_cores(), num_envs // 2))


class TaskVectorEnv(VectorEnv):
    """``num_envs`` sub-envs of one mtbench family, stepped as a batch (module docstring).

    Args:
        env_class: the family's env class, or its ``"module:Class"`` entry point.
        num_envs: the number of sub-envs.
        max_episode_steps: episodes are truncated after this many steps (the id's, from make_vec).
        num_threads: physics threads (default: :func:`default_num_threads`, one per core this process may use).
        **env_kwargs: the family options, as for ``gym.make`` (each sub-env gets the same).
    """

    metadata = {"autoreset_mode": AutoresetMode.SAME_STEP}

    def __init__(self, env_class: type[TaskEnv] | str, num_envs: int, *, max_episode_steps: int | None = None,
                 num_threads: int | None = None, **env_kwargs):
        if isinstance(env_class, str):
            env_class = _resolve(env_class)
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ValueError(f"num_envs must be a positive int, got {num_envs!r}")
        if max_episode_steps is not None and max_episode_steps < 1:
            raise ValueError(f"max_episode_steps must be positive or None, got {max_episode_steps!r}")
        self.envs: list[TaskEnv] = [env_class(**env_kwargs) for _ in range(num_envs)]
        first = self.envs[0]
        self.num_envs = int(num_envs)
        self.single_observation_space = first.observation_space
        self.single_action_space = first.action_space
        self.observation_space = batch_space(first.observation_space, self.num_envs)
        self.action_space = batch_space(first.action_space, self.num_envs)
        self.metadata = {**first.metadata, **self.metadata}
        self.render_mode = first.render_mode
        self.max_episode_steps = max_episode_steps
        self._batched = isinstance(first, MujocoEnv)
        self._elapsed = np.zeros(self.num_envs, dtype=np.int64)
        self._has_reset = False
        low, high = getattr(first.action_space, "low", None), getattr(first.action_space, "high", None)
        uniform = low is not None and low.size and (low == low.flat[0]).all() and (high == high.flat[0]).all()
        self._uniform_bounds = (float(low.flat[0]), float(high.flat[0])) if uniform else None
        threads = default_num_threads(self.num_envs) if num_threads is None else int(num_threads)
        if threads < 1:
            raise ValueError(f"num_threads must be at least 1, got {num_threads!r}")
        bounds = np.linspace(0, self.num_envs, min(threads, self.num_envs) + 1).astype(int)
        self._chunks = [range(a, b) for a, b in zip(bounds[:-1], bounds[1:])]
        self._workers = [_Worker() for _ in self._chunks[1:]] if self._batched else []
        # The workers hold no reference to the env between steps, so a vector env dropped without close()
        # is collected, and this stops its threads then (or at interpreter exit).
        self._stop_workers = weakref.finalize(self, _stop_all, self._workers)
        if self._batched:
            self._init_physics()
        self._refresh_tasks()

    def _init_physics(self) -> None:
        """The arrays and views the batched step reads and writes, made once (module docstring)."""
        envs, n = self.envs, self.num_envs
        model = envs[0].model
        if _same_models([env.model for env in envs]):
            for env in envs:  # one model for all: cache-friendlier, and the same bits as each one's own copy
                env.model = model
        self._frame_skip = envs[0].frame_skip
        self._post_step = envs[0].post_step
        self._physics_items = [(env.model, env.data, env._ctrl) for env in envs]
        # What batch_transition reads, gathered by one np.concatenate per step (no Python per sub-env): qpos,
        # qvel and the family's readouts, row i from sub-env i.
        readouts = [type(env).batch_readouts(env) for env in envs]
        self._qpos_views = [env._qpos for env in envs]
        self._state_views = [view.reshape(-1) for env, extra in zip(envs, readouts)
                             for view in (env._qpos, env._qvel, *extra)]
        self._views_per_env = len(self._state_views) // n
        nq, nv = model.nq, model.nv
        width = sum(view.size for view in self._state_views) // n
        self._qpos0 = np.empty((n, nq))
        self._state = np.empty((n, width))
        self._qpos, self._qvel, self._readouts = self._state[:, :nq], self._state[:, nq:nq + nv], self._state[:, nq + nv:]
        # The divergence warnings' counters (BADQPOS, BADQVEL, BADQACC), as contiguous int32 runs (the counters
        # interleaved with their lastinfo fields), which np.concatenate copies faster than strided views.
        self._count_views = [_contiguous_counts(env._divergence_counts) for env in envs]
        self._counts = np.empty((n, self._count_views[0].size), dtype=np.int32)
        self._diverged = np.zeros(n, dtype=bool)
        self._env_dicts = [vars(env) for env in envs]
        # The base's _simulate is what the physics loop runs inline; a family (or a test) that replaces it
        # has every sub-env stepped through its own _simulate, one at a time.
        self._inline = type(envs[0])._simulate is MujocoEnv._simulate

    # Tasks.
    @property
    def task_distribution(self):
        """The family's task distribution (every sub-env has the same one)."""
        return self.envs[0].task_distribution

    @property
    def tasks(self) -> tuple[Task, ...]:
        """The current task of each sub-env."""
        return tuple(env.task for env in self.envs)

    def set_tasks(self, tasks: Sequence[Task]) -> None:
        """Give sub-env i the task ``tasks[i]`` at once; the state is not reset."""
        tasks = list(tasks)
        if len(tasks) != self.num_envs:
            raise ValueError(f"set_tasks needs one task per sub-env: {self.num_envs}, got {len(tasks)}")
        for env, task in zip(self.envs, tasks):
            env.set_task(task)
        self._refresh_tasks()

    @property
    def task_features(self) -> np.ndarray:
        """Every sub-env's current task features (``TaskDistribution.task_features``), (num_envs, F) float32."""
        return self._task_features.copy()

    def _refresh_tasks(self) -> None:
        dist = self.task_distribution
        self._task_features = np.stack([dist.task_features(env.task) for env in self.envs])
        self._task_type = np.array([env.task.type for env in self.envs], dtype=object)
        self._task_index = np.array([env.task.index for env in self.envs], dtype=np.int64)
        self._all = np.ones(self.num_envs, dtype=bool)
        self._batch_tasks = type(self.envs[0]).batch_tasks(self.envs) if self._batched else None

    def _task_infos(self) -> dict[str, Any]:
        return {"task_type": self._task_type.copy(), "_task_type": self._all.copy(),
                "task_index": self._task_index.copy(), "_task_index": self._all.copy()}

    # Reset.
    def reset(self, *, seed: int | Sequence[int | None] | None = None, options: dict[str, Any] | None = None):
        options = dict(options or {})
        unknown = sorted(set(options) - set(RESET_OPTIONS))
        if unknown:
            raise ValueError(f"unknown reset option(s) {unknown}; valid options: {list(RESET_OPTIONS)}")
        if seed is None or isinstance(seed, (int, np.integer)):
            seeds = [None if seed is None else int(seed) + i for i in range(self.num_envs)]
        else:
            seeds = list(seed)
            if len(seeds) != self.num_envs:
                raise ValueError(f"reset needs one seed per sub-env: {self.num_envs}, got {len(seeds)}")
        mask = options.get("reset_mask")
        mask = self._all if mask is None else np.asarray(mask, dtype=bool)
        if mask.shape != (self.num_envs,):
            raise ValueError(f"reset_mask must have shape ({self.num_envs},), got {mask.shape}")
        if not self._has_reset and not mask.all():
            raise gym.error.ResetNeeded("the first reset of a vector env must reset every sub-env")
        if "tasks" in options:
            self.set_tasks(options["tasks"])
        observations = []
        for i, env in enumerate(self.envs):
            if mask[i]:
                obs, _ = env.reset(seed=seeds[i])
                self._elapsed[i] = 0
            else:
                obs = self._last_obs[i]  # not every family can compute its observation apart from a step
            observations.append(obs)
        self._has_reset = True
        obs = np.stack(observations)
        self._last_obs = obs.copy()
        return obs, self._task_infos()

    # Step.
    def _check_actions(self, actions) -> np.ndarray:
        try:
            a = np.asarray(actions, dtype=np.float64)
        except (TypeError, ValueError) as error:
            raise ValueError(f"actions must be numeric with shape {self.action_space.shape}, got {actions!r}") from error
        if a.shape != self.action_space.shape:
            raise ValueError(f"actions have shape {a.shape}, expected {self.action_space.shape}")
        # Fast path, two reductions: NaN propagates through min and max, and fails both comparisons.
        if self._uniform_bounds is not None and a.min() >= self._uniform_bounds[0] and a.max() <= self._uniform_bounds[1]:
            return a
        if not np.isfinite(a).all():
            bad = sorted(set(np.argwhere(~np.isfinite(a))[:, 0].tolist()))
            raise ValueError(f"actions of sub-envs {bad} contain NaN or infinity")
        low, high = self.single_action_space.low, self.single_action_space.high
        if np.any(a < low) or np.any(a > high):
            a = np.clip(a, low, high)
        return a

    def _physics(self, items) -> None:
        """Step sub-envs drawn from ``items`` (an iterator of ((model, data, ctrl), action) that every physics
        thread draws from, so that a thread that is done early takes the next sub-env): what
        ``MujocoEnv._simulate`` does, less the divergence check (for all sub-envs at once after the step).
        The loop body is the physics limit's own: set ctrl, mj_step."""
        step, post, nstep = mujoco.mj_step, self._post_step, self._frame_skip
        if post is None:
            for (model, data, ctrl), action in items:
                ctrl[:] = action
                step(model, data, nstep)
        else:
            for (model, data, ctrl), action in items:
                ctrl[:] = action
                step(model, data, nstep)
                post(model, data)

    def _simulate_chunk(self, k: int, actions: np.ndarray) -> None:
        """Step chunk ``k`` through each sub-env's own ``_simulate`` (the fallback of the inline loop)."""
        envs, diverged = self.envs, self._diverged
        for i in self._chunks[k]:
            diverged[i] = envs[i]._simulate(actions[i])

    def step(self, actions):
        if not self._has_reset:
            raise gym.error.ResetNeeded("Cannot call step() before calling reset()")
        actions = self._check_actions(actions)
        if self._batched:
            obs, rewards, terminated, truncated, infos = self._step_batched(actions)
        else:
            obs, rewards, terminated, truncated, infos = self._step_each(actions)
        self._elapsed += 1
        if self.max_episode_steps is not None:
            truncated |= self._elapsed >= self.max_episode_steps
        infos.update(self._task_infos())
        done = terminated | truncated
        if done.any():
            final_obs = np.full(self.num_envs, None, dtype=object)
            final_info = {key: value.copy() for key, value in infos.items()}
            for key in [k for k in final_info if not k.startswith("_")]:
                final_info["_" + key] = final_info["_" + key] & done
            final_info["body_pose"] = np.full(self.num_envs, None, dtype=object)
            final_info["_body_pose"] = done.copy()
            for i in np.flatnonzero(done):
                final_info["body_pose"][i] = self.envs[i].body_pose()
                final_obs[i] = obs[i].copy()
                obs[i], _ = self.envs[i].reset()
                self._elapsed[i] = 0
            infos.update(final_obs=final_obs, _final_obs=done.copy(), final_info=final_info,
                         _final_info=done.copy())
        self._last_obs = obs.copy()  # a copy: the caller may write into the array it gets
        return obs, rewards, terminated, truncated, infos

    def _step_batched(self, actions: np.ndarray):
        envs, qpos0, qpos, qvel = self.envs, self._qpos0, self._qpos, self._qvel
        np.concatenate(self._qpos_views, out=qpos0.reshape(-1))
        inline = self._inline and not any(map(operator.contains, self._env_dicts, _SIMULATE))
        if inline:
            job, jobs = self._physics, [(zip(self._physics_items, actions),)] * len(self._chunks)
        else:
            job, jobs = self._simulate_chunk, [(k, actions) for k in range(len(self._chunks))]
        for worker, args in zip(self._workers, jobs[1:]):
            worker.start(job, *args)
        try:
            job(*jobs[0])
        finally:
            for worker in self._workers:
                worker.wait()
        if inline:
            counts = self._counts
            np.concatenate(self._count_views, out=counts.reshape(-1))
            self._diverged[:] = False
            if counts.any():  # MuJoCo reset these states itself: zero the counters so the next divergence shows
                self._diverged[:] = counts[:, _COUNTERS].any(axis=1)
                for i in np.flatnonzero(self._diverged):
                    envs[i]._divergence_counts[:] = 0
        np.concatenate(self._state_views, out=self._state.reshape(-1))
        # A state that turns NaN or infinite in a step's last integration shows in MuJoCo's own checks only at the
        # next mj_step: it is the same divergence, so reset that sub-env's state as MuJoCo would and say so.
        finite = np.isfinite(self._state)
        unseen = [] if finite.all() else np.flatnonzero(~(finite.all(axis=1) | self._diverged))
        for i in unseen:
            envs[i]._reset_physics()
            envs[i].set_state(envs[i].init_qpos, envs[i].init_qvel)
            self._state[i] = np.concatenate(self._state_views[i * self._views_per_env:(i + 1) * self._views_per_env])
            self._diverged[i] = True
        obs, rewards, terminated, infos = type(envs[0]).batch_transition(
            envs, self._batch_tasks, qpos0, qpos, qvel, actions, self._readouts)
        truncated = np.zeros(self.num_envs, dtype=bool)
        if self._diverged.any():
            for key in [k for k in infos if k.startswith("_")]:
                infos[key] = infos[key] & ~self._diverged
            for i in np.flatnonzero(self._diverged):
                obs[i] = envs[i]._observe()
            rewards[self._diverged] = 0.0
            terminated[self._diverged] = False
            truncated |= self._diverged
            infos.update(physics_diverged=self._diverged.copy(), _physics_diverged=self._diverged.copy())
        return obs, rewards, terminated, truncated, infos

    def _step_each(self, actions: np.ndarray):
        results = [env._transition(a) for env, a in zip(self.envs, actions)]
        obs = np.stack([r[0] for r in results])
        rewards = np.array([r[1] for r in results], dtype=np.float64)
        terminated = np.array([r[2] for r in results], dtype=bool)
        truncated = np.array([r[3] for r in results], dtype=bool)
        infos: dict[str, Any] = {}
        for i, (*_, info) in enumerate(results):
            infos = self._add_info(infos, info, i)
        return obs, rewards, terminated, truncated, infos

    def body_poses(self, indices: Sequence[int] | None = None) -> list[dict[str, float]]:
        """The sub-envs' ``body_pose()`` now (of ``indices``, default every sub-env)."""
        return [self.envs[i].body_pose() for i in (range(self.num_envs) if indices is None else indices)]

    def render(self):
        """The frames of every sub-env (a tuple), in the sub-envs' render_mode."""
        return tuple(env.render() for env in self.envs)

    def close_extras(self, **kwargs):
        self._stop_workers()
        self._workers = []
        for env in self.envs:
            env.close()


_SIMULATE = itertools.repeat("_simulate")
_COUNTERS = slice(0, None, 2)  # the counters in a _contiguous_counts run: every other int32


def _contiguous_counts(counts: np.ndarray) -> np.ndarray:
    """The int32 run from the first of ``counts`` (a strided view of MjData's warning counters, one every
    mjWarningStat, i.e. every 8 bytes) to its last, which holds each counter at an even index."""
    assert counts.dtype == np.int32 and counts.strides == (8,)
    return np.lib.stride_tricks.as_strided(counts, shape=(2 * counts.size - 1,), strides=(4,))


def _same_models(models: Sequence[mujoco.MjModel]) -> bool:
    """Whether the models are bit for bit the same (their saved binary forms are equal)."""
    def saved(model):
        buffer = np.empty(mujoco.mj_sizeModel(model), dtype=np.uint8)
        mujoco.mj_saveModel(model, None, buffer)
        return buffer
    first = saved(models[0])
    return all(model is models[0] or np.array_equal(saved(model), first) for model in models[1:])


class _Worker:
    """A persistent thread that runs one job at a time, handed over by a pair of locks (lighter than a
    ThreadPoolExecutor future per step). An exception in the job is raised again by :meth:`wait`."""

    def __init__(self):
        self._go, self._done = threading.Lock(), threading.Lock()
        self._go.acquire()
        self._done.acquire()
        self._job = None
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, name="mtbench-physics", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while True:
            self._go.acquire()
            if self._job is None:
                return
            function, args = self._job
            self._job = _IDLE
            try:
                function(*args)
            except BaseException as error:  # noqa: BLE001 - handed to the caller's thread
                self._error = error
            function = args = None  # nothing of the job (its env) is kept while the thread waits
            self._done.release()

    def start(self, function, *args) -> None:
        self._job = (function, args)
        self._go.release()

    def wait(self) -> None:
        self._done.acquire()
        if self._error is not None:
            error, self._error = self._error, None
            raise error

    def stop(self) -> None:
        self._job = None
        self._go.release()
        self._thread.join()


_IDLE = (None, None)  # a worker's job between steps (None is the order to stop)


def _stop_all(workers: list[_Worker]) -> None:
    for worker in workers:
        worker.stop()


def _family(entry_point: str):
    def make(num_envs: int = 1, **kwargs) -> TaskVectorEnv:
        return TaskVectorEnv(entry_point, num_envs, **kwargs)
    make.__doc__ = f"The vector env of {entry_point} (``gym.make_vec``'s vector entry point)."
    return make


point = _family("mtbench.tasks.point:PointEnv")
wheel = _family("mtbench.tasks.wheel:WheelEnv")
ant = _family("mtbench.tasks.ant:AntEnv")
cheetah = _family("mtbench.tasks.cheetah:HalfCheetahEnv")
pusher = _family("mtbench.tasks.pusher:PusherEnv")
dmc = _family("mtbench.tasks.dmc:DMCEnv")
metaworld = _family("mtbench.tasks.metaworld:MetaWorldEnv")
