"""Rollouts of a context-conditioned agent in mtbench's vector env: all tasks step together.

Both phases follow oyster's sampler (``rlkit/samplers/in_place.py``, ``util.rollout``) and its
callers in ``rl_algorithm.py``, with one task per sub-env instead of one task at a time:

- :func:`collect` (``collect_data``): each sub-env starts from the prior and collects whole
  trajectories until it has ``num_steps`` transitions. After every trajectory its task code is
  resampled: from the prior, or, with ``posterior=True`` (``update_post_train`` = 1), from the
  posterior given a context the caller draws from that task's encoder buffer.
- :func:`evaluate` (``collect_paths``): each sub-env starts from the prior and runs
  ``num_episodes`` trajectories, accumulating its own online context; once
  ``num_exp_traj_eval`` trajectories are in, the code is drawn from the posterior given that
  context after every trajectory.

The agent is anything with ``prior_codes(n)``, ``posterior_codes(contexts, previous)`` and
``act(obs, codes, deterministic)``; a code is one row of a float tensor (PEARL's z, or Modular
PEARL's z with its graph structure), a context a dict of transition arrays ("obs", "actions",
"rewards", "next_obs", "terminals", each (n, dim)). At meta-test time ``previous`` holds the
task's current code (Modular PEARL anneals its structure onward from it); while collecting it is
None (a fresh code from the posterior, as oyster's ``infer_posterior``). An agent that is told
the task (``told_task = True``: known-task SAC, the upper bound) instead gives every sub-env its
code once, ``task_codes(tasks)``, and keeps it: there is nothing to infer. An agent whose
``prior_actions`` is "uniform" (PEARL's config field of that name) acts uniformly at random, within
the action space, in every trajectory whose code came from the prior, each draw held for
``prior_action_hold`` steps (1 unless the agent says otherwise); the draws come from the rollout's
seed, so such rollouts are as reproducible as the others. Sub-envs that have finished their quota keep stepping (the vector env
steps all of them) and their data is dropped.

:func:`evaluate` can also keep whole episodes of some tasks (``keep``): each trajectory then
records the body's pose (``body_pose()``) at the reset and after every step, and where its code
came from (prior, posterior or told). Reading poses draws no random numbers, so the returns are
the same with and without keeping.
"""

from __future__ import annotations

from collections.abc import Callable, Collection, Sequence
from dataclasses import dataclass, field

import numpy as np

from mtbench import episodes
from mtbench.task import Task


@dataclass
class Trajectory:
    obs: list = field(default_factory=list)
    actions: list = field(default_factory=list)
    rewards: list = field(default_factory=list)
    next_obs: list = field(default_factory=list)
    terminals: list = field(default_factory=list)
    success: bool | None = None  # info["success"] at the last step, for task types that have it
    code: object = None  # the agent's code for this trajectory
    source: str = "prior"  # where the code came from: "prior", "posterior" or "told"
    poses: list | None = None  # body_pose() at the reset and after every step, for the tasks kept whole

    def add(self, o, a, r, o2, d) -> None:
        self.obs.append(o)
        self.actions.append(a)
        self.rewards.append(r)
        self.next_obs.append(o2)
        self.terminals.append(d)

    def __len__(self) -> int:
        return len(self.obs)

    def arrays(self) -> dict[str, np.ndarray]:
        return {"obs": np.array(self.obs, np.float32), "actions": np.array(self.actions, np.float32),
                "rewards": np.array(self.rewards, np.float32).reshape(-1, 1),
                "next_obs": np.array(self.next_obs, np.float32),
                "terminals": np.array(self.terminals, np.float32).reshape(-1, 1)}

    @property
    def ret(self) -> float:
        return float(np.sum(self.rewards, dtype=np.float64))


def context_of(traj_arrays: Sequence[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    """All transitions of some trajectories, one array per field."""
    return {name: np.concatenate([t[name] for t in traj_arrays], axis=0) for name in traj_arrays[0]}


def _run(vec, agent, tasks: Sequence[Task], seed: int, deterministic: bool, trajectories_done: Callable,
         next_codes: Callable, keep: Collection[int] = ()) -> list[list[Trajectory]]:
    """Step all sub-envs until ``trajectories_done(i, trajs)`` holds for each; returns the trajectories.

    The sub-envs whose trajectory ended at the same step and that go on get their next codes from
    one call, ``next_codes(indices, their finished trajectories, their current codes)``, which
    returns the codes and where each came from ("prior" or "posterior"), so the agent infers them
    in one batched pass. The trajectories of the tasks in ``keep`` record the body's poses.
    """
    n = len(tasks)
    if n > vec.num_envs:
        raise ValueError(f"{n} tasks for a vector env of {vec.num_envs} sub-envs")
    padded = list(tasks) + [tasks[0]] * (vec.num_envs - n)  # idle sub-envs run a copy of the first task
    obs, _ = vec.reset(seed=seed, options={"tasks": padded})
    told = getattr(agent, "told_task", False)
    codes = agent.task_codes(padded) if told else agent.prior_codes(vec.num_envs)
    keep = sorted(set(keep))
    uniform_prior = not told and getattr(agent, "prior_actions", "policy") == "uniform"
    explore_rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(1,)))
    low, high = vec.single_action_space.low, vec.single_action_space.high
    hold = getattr(agent, "prior_action_hold", 1)
    held = np.zeros((n, len(low)))
    finished = [[] for _ in range(n)]
    current = [Trajectory(code=codes[i].clone(), source="told" if told else "prior") for i in range(n)]
    for i, pose in zip(keep, vec.body_poses(keep)):
        current[i].poses = [pose]
    active = [True] * n
    while any(active):
        actions = agent.act(obs, codes, deterministic)
        if uniform_prior:
            exploring = [i for i in range(n) if active[i] and current[i].source == "prior"]
            redraw = [i for i in exploring if len(current[i]) % hold == 0]
            if redraw:
                held[redraw] = low + (high - low) * explore_rng.random((len(redraw), len(low)))
            if exploring:
                actions[exploring] = held[exploring]
        next_obs, rewards, terminated, truncated, infos = vec.step(actions)
        going_on = []
        for i in range(n):
            if not active[i]:
                continue
            done = terminated[i] or truncated[i]
            o2 = infos["final_obs"][i] if done else next_obs[i]
            current[i].add(obs[i], actions[i], rewards[i], o2, float(terminated[i]))
            if current[i].poses is not None:  # the pose before an autoreset is in final_info
                current[i].poses.append(infos["final_info"]["body_pose"][i] if done else vec.body_poses([i])[0])
            if done:
                if infos.get("_success") is not None and infos["_success"][i]:
                    current[i].success = bool(infos["success"][i])
                finished[i].append(current[i])
                if trajectories_done(i, finished[i]):
                    active[i] = False
                else:
                    going_on.append(i)
        if going_on:
            sources = ["told"] * len(going_on)
            if not told:
                new_codes, sources = next_codes(going_on, [finished[i] for i in going_on], codes[going_on].clone())
                codes[going_on] = new_codes
            for i, source in zip(going_on, sources):
                current[i] = Trajectory(code=codes[i].clone(), source=source)
                if finished[i][-1].poses is not None:  # the sub-env has been reset: this is the new episode's start
                    current[i].poses = vec.body_poses([i])
        obs = next_obs
    return finished


def collect(vec, agent, tasks: Sequence[Task], num_steps: int, seed: int, *, posterior: bool = False,
            context_for: Callable[[int], np.ndarray] | None = None) -> list[list[dict[str, np.ndarray]]]:
    """Whole trajectories per task until each has ``num_steps`` transitions (see module docstring).

    ``context_for(i)`` gives the context of task i's posterior (needed when ``posterior``).
    """
    if posterior and context_for is None:
        raise ValueError("posterior collection needs context_for")

    def done(i, trajs):
        return sum(len(t) for t in trajs) >= num_steps

    def next_codes(indices, trajs, codes):
        if posterior:
            return agent.posterior_codes([context_for(i) for i in indices]), ["posterior"] * len(indices)
        return agent.prior_codes(len(indices)), ["prior"] * len(indices)

    finished = _run(vec, agent, tasks, seed, False, done, next_codes)
    return [[t.arrays() for t in trajs] for trajs in finished]


def evaluate(vec, agent, tasks: Sequence[Task], num_episodes: int, num_exp_traj_eval: int, seed: int, *,
             deterministic: bool = True, keep: Collection[int] = ()
             ) -> list[tuple[list[float], bool | None, object, dict | None]]:
    """Per task: the returns of ``num_episodes`` adaptation episodes, the last one's success, the code
    it ran with, and for the tasks whose indices are in ``keep`` the whole run (else None):
    ``{"pose_fields", "marks", "episodes"}`` in ``episodes.jsonl``'s form (:mod:`mtbench.episodes`)."""
    def done(i, trajs):
        return len(trajs) >= num_episodes

    def next_codes(indices, trajs, codes):
        return adapted_codes(agent, trajs, codes, num_exp_traj_eval)

    finished = _run(vec, agent, tasks, seed, deterministic, done, next_codes, keep)
    marks = {i: vec.envs[i].task_marks() for i in keep}  # what sub-env i's task points at, as it ran
    return [([t.ret for t in trajs], trajs[-1].success, trajs[-1].code,
             _kept(trajs, marks[i]) if i in marks else None) for i, trajs in enumerate(finished)]


def adapted_codes(agent, histories: Sequence[Sequence[Trajectory]], codes, num_exp_traj_eval: int):
    """The meta-test protocol's next code for each task, given its episodes so far (``histories``) and its
    current code (a row of ``codes``): from the posterior given all of them once ``num_exp_traj_eval`` are
    in (tasks that are there are inferred in one call), else a fresh prior draw; and where each came from."""
    out = codes.clone()
    post = [j for j, t in enumerate(histories) if len(t) >= num_exp_traj_eval]
    prior = [j for j, t in enumerate(histories) if len(t) < num_exp_traj_eval]
    if post:
        contexts = [context_of([t.arrays() for t in histories[j]]) for j in post]
        out[post] = agent.posterior_codes(contexts, previous=codes[post])
    if prior:
        out[prior] = agent.prior_codes(len(prior))
    return out, ["posterior" if j in post else "prior" for j in range(len(histories))]


def _kept(trajs: list[Trajectory], marks: dict) -> dict:
    """A kept task's adaptation run: the pose field names, what the task points at, its episodes."""
    return {"pose_fields": list(trajs[0].poses[0]), "marks": marks,
            "episodes": [episodes.episode(t.poses, t.rewards, t.source, t.success) for t in trajs]}
