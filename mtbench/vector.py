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

How a MuJoCo step runs: each sub-env owns its model and MjData. The physics of the N sub-envs is
split into ``num_threads`` contiguous chunks; the main thread steps one chunk while a persistent
worker thread steps the other (MuJoCo releases the GIL inside ``mj_step``, so the two run on both
cores). The family's own ``_simulate`` is what each thread calls, so the Ant's contact forces
and the divergence check are exactly those of a single env; a sub-env whose qpos or qvel is NaN
or infinite after the step, which MuJoCo's checks would only see at the next step, counts as
diverged too (``infos["physics_diverged"]``, its state reset), so no NaN reaches a learner. qpos and qvel are then gathered into
(N, nq) and (N, nv) arrays and the family's ``batch_transition`` computes observations, rewards,
terminations and reward terms for all N at once with numpy. Families without a batched transition
are stepped one sub-env at a time: Point (microseconds a step), and dm-control and Meta-World,
whose rewards are their packages' own Python.

Threads: the default is one thread per core, at most 2, and 1 (no worker) for fewer than 4
sub-envs, where a hand-off costs more than it saves. A learner that steps envs while torch trains
should keep torch and OpenMP at one thread during collection (``torch.set_num_threads(1)``,
``OMP_WAIT_POLICY=PASSIVE``), or spin-waiting OpenMP threads starve the stepping threads.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import gymnasium as gym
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


def default_num_threads(num_envs: int) -> int:
    return 1 if num_envs < 4 else max(1, min(2, os.cpu_count() or 1))


class TaskVectorEnv(VectorEnv):
    """``num_envs`` sub-envs of one mtbench family, stepped as a batch (module docstring).

    Args:
        env_class: the family's env class, or its ``"module:Class"`` entry point.
        num_envs: the number of sub-envs.
        max_episode_steps: episodes are truncated after this many steps (the id's, from make_vec).
        num_threads: physics threads (default: :func:`default_num_threads`).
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
        if self._batched:
            self._qpos0 = np.empty((self.num_envs, first.model.nq))
            self._qpos = np.empty((self.num_envs, first.model.nq))
            self._qvel = np.empty((self.num_envs, first.model.nv))
            self._diverged = np.zeros(self.num_envs, dtype=bool)
        threads = default_num_threads(self.num_envs) if num_threads is None else int(num_threads)
        if threads < 1:
            raise ValueError(f"num_threads must be at least 1, got {num_threads!r}")
        bounds = np.linspace(0, self.num_envs, min(threads, self.num_envs) + 1).astype(int)
        self._chunks = [range(a, b) for a, b in zip(bounds[:-1], bounds[1:])]
        self._pool = ThreadPoolExecutor(len(self._chunks) - 1) if len(self._chunks) > 1 else None
        self._refresh_tasks()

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
        if not np.isfinite(a).all():
            bad = sorted(set(np.argwhere(~np.isfinite(a))[:, 0].tolist()))
            raise ValueError(f"actions of sub-envs {bad} contain NaN or infinity")
        low, high = self.single_action_space.low, self.single_action_space.high
        if np.any(a < low) or np.any(a > high):
            a = np.clip(a, low, high)
        return a

    def _simulate_chunk(self, indices: range, actions: np.ndarray) -> None:
        envs, diverged = self.envs, self._diverged
        for i in indices:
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
        for i, env in enumerate(envs):
            qpos0[i] = env._qpos
        if self._pool is None:
            self._simulate_chunk(self._chunks[0], actions)
        else:
            pending = [self._pool.submit(self._simulate_chunk, chunk, actions) for chunk in self._chunks[1:]]
            self._simulate_chunk(self._chunks[0], actions)
            for future in pending:
                future.result()
        for i, env in enumerate(envs):
            qpos[i] = env._qpos
            qvel[i] = env._qvel
        # A state that turns NaN or infinite in a step's last integration shows in MuJoCo's own checks only at the
        # next mj_step: it is the same divergence, so reset that sub-env's state as MuJoCo would and say so.
        unseen = ~(np.isfinite(qpos).all(axis=1) & np.isfinite(qvel).all(axis=1) | self._diverged)
        for i in np.flatnonzero(unseen):
            envs[i]._reset_physics()
            envs[i].set_state(envs[i].init_qpos, envs[i].init_qvel)
            qpos[i], qvel[i] = envs[i]._qpos, envs[i]._qvel
            self._diverged[i] = True
        obs, rewards, terminated, infos = type(envs[0]).batch_transition(
            envs, self._batch_tasks, qpos0, qpos, qvel, actions)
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
        if self._pool is not None:
            self._pool.shutdown(wait=True)
            self._pool = None
        for env in self.envs:
            env.close()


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
