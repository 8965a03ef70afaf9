"""Episode rollouts of a policy on given tasks (returns, or whole recorded episodes), and the
oracle-versus-random table of ``mtbench demo``."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import gymnasium as gym
import numpy as np

from mtbench import episodes
from mtbench.oracle import oracle_policy
from mtbench.task import Task

Policy = Callable[[np.ndarray], np.ndarray]


def episode_return(env: gym.Env, policy: Policy, task: Task, seed: int) -> tuple[float, bool | None]:
    """One episode of ``policy`` on ``task``: its return, and its final ``info["success"]`` if any."""
    obs, info = env.reset(seed=seed, options={"task": task})
    total, done = 0.0, False
    while not done:
        obs, reward, terminated, truncated, info = env.step(policy(obs))
        total += float(reward)
        done = terminated or truncated
    return total, info.get("success")


def recorded_episode(env: gym.Env, policy: Policy, task: Task, seed: int, code: str = "told") -> dict:
    """One episode of ``policy`` on ``task`` as ``episodes.jsonl`` holds it (:func:`mtbench.episodes.episode`):
    the same episode as :func:`episode_return` gives, with the body's pose at the reset and after every step."""
    base = env.unwrapped
    obs, info = env.reset(seed=seed, options={"task": task})
    poses, rewards, done = [base.body_pose()], [], False
    while not done:
        obs, reward, terminated, truncated, info = env.step(policy(obs))
        poses.append(base.body_pose())
        rewards.append(reward)
        done = terminated or truncated
    return episodes.episode(poses, rewards, code, info.get("success"))


def random_policy(env: gym.Env, seed: int) -> Policy:
    """Uniform actions from ``env``'s action space, reproducible from ``seed``."""
    space = env.action_space
    rng = np.random.default_rng(seed)
    return lambda obs: rng.uniform(space.low, space.high)


@dataclass(frozen=True)
class Row:
    env_id: str
    reward_mode: str
    split: str
    task_type: str
    num_tasks: int
    oracle: float | None
    random: float
    oracle_success: float | None


def oracle_random_rows(env_id: str, reward_mode: str, tasks_per_type: int = 3, seed: int = 0) -> list[Row]:
    """Mean oracle and random returns per (split, task type) on the first tasks of each split."""
    env = gym.make(env_id, reward_mode=reward_mode)
    try:
        dist = env.unwrapped.task_distribution
        try:
            oracle = oracle_policy(env)
        except ValueError:
            oracle = None
        rows = []
        for split in ("train", "test"):
            for task_type in dist.train_types if split == "train" else dist.test_types:
                tasks: Sequence[Task] = [t for t in dist.tasks(split) if t.type == task_type][:tasks_per_type]
                rand = [episode_return(env, random_policy(env, seed + i), t, seed + i)[0] for i, t in enumerate(tasks)]
                orc, succ = None, None
                if oracle is not None:
                    results = [episode_return(env, oracle, t, seed + i) for i, t in enumerate(tasks)]
                    orc = float(np.mean([r for r, _ in results]))
                    flags = [s for _, s in results if s is not None]
                    succ = float(np.mean(flags)) if flags else None
                rows.append(Row(env_id, reward_mode, split, task_type, len(tasks), orc, float(np.mean(rand)), succ))
        return rows
    finally:
        env.close()


def format_rows(rows: Sequence[Row]) -> str:
    """A markdown table of :func:`oracle_random_rows` results."""
    lines = ["| id | reward mode | split | type | tasks | oracle return | random return | oracle success |",
             "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    for r in rows:
        oracle = "no oracle" if r.oracle is None else f"{r.oracle:.1f}"
        success = "" if r.oracle_success is None else f"{r.oracle_success:.0%}"
        lines.append(f"| {r.env_id} | {r.reward_mode} | {r.split} | {r.task_type} | {r.num_tasks} | "
                     f"{oracle} | {r.random:.1f} | {success} |")
    return "\n".join(lines)
