"""Shared test helpers: hand-made tasks, task-feature blocks, rollouts, a strict check_env, docstring tables,
a fresh interpreter that must not import the agents."""

import re
import subprocess
import sys
import warnings

import numpy as np
from gymnasium.utils.env_checker import check_env

import mtbench


def task(env, task_type: str, **params) -> mtbench.Task:
    """A hand-made task of ``env``'s distribution (split 'sampled')."""
    return mtbench.Task(task_type, params, 0, "sampled", env.unwrapped.task_distribution.name)


def feature_blocks(dist, sizes: dict[str, int]) -> dict[str, slice]:
    """Each type's slice of ``dist.task_features``: after the type one-hot, one block per type in
    ``dist.types`` order, of the lengths ``sizes`` gives (type -> block length)."""
    blocks, start = {}, len(dist.types)
    for name in dist.types:
        blocks[name] = slice(start, start + sizes[name])
        start += sizes[name]
    return blocks


def rollout(env, seed, steps, action_seed=0, task=None):
    """Reset (to ``task`` if given) and take up to ``steps`` seeded uniform random actions.

    Returns the observations (reset's first), the rewards and the infos (each step's with its
    ``terminated`` flag added); stops early when the episode ends.
    """
    options = {"task": task} if task is not None else None
    obs, info = env.reset(seed=seed, options=options)
    rng = np.random.default_rng(action_seed)
    observations, rewards, infos = [obs], [], [info]
    for _ in range(steps):
        obs, reward, terminated, truncated, info = env.step(rng.uniform(-1, 1, env.action_space.shape))
        observations.append(obs)
        rewards.append(reward)
        infos.append(info)
        info["terminated"] = terminated
        if terminated or truncated:
            break
    return np.array(observations), np.array(rewards), infos


def check_env_strictly(env, *allowed: str) -> None:
    """gymnasium's check_env with every warning an error, except those whose message matches ``allowed``."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        # Unbounded observations are the norm for MuJoCo bodies (gymnasium's own envs warn too).
        for message in (".*Box observation space (minimum|maximum) value is", *allowed):
            warnings.filterwarnings("ignore", message=message)
        check_env(env, skip_render_check=True)


def _indices(cell: str) -> list[int] | None:
    """The indices a table cell lists: '3', '0, 1' or '29-112'; None for a non-index cell."""
    out = []
    for part in cell.split(","):
        part = part.strip()
        if re.fullmatch(r"\d+", part):
            out.append(int(part))
        elif re.fullmatch(r"\d+-\d+", part):
            lo, hi = map(int, part.split("-"))
            out += list(range(lo, hi + 1))
        else:
            return None
    return out


def observation_tables(doc: str) -> dict[int, int]:
    """For each '## Observation (N)' section of a docstring: N -> the number of indices its table lists."""
    sections = re.findall(r"^## Observation \((\d+)\)[^\n]*\n(.*?)(?=^## )", doc, flags=re.M | re.S)
    assert sections, "the docstring has no '## Observation (N)' section"
    tables = {}
    for declared, body in sections:
        indices = []
        for line in body.splitlines():
            if not line.strip().startswith("|"):
                continue
            cells = [c.strip() for c in line.strip().strip("|").split("|")]
            found = _indices(cells[0])
            if found is not None:
                indices += found
        assert indices == list(range(len(indices))), f"observation table indices are not 0..n-1: {indices}"
        tables[int(declared)] = len(indices)
    return tables


def run_importing_none_of(code: str, modules: tuple[str, ...] = ("torch",)) -> None:
    """Run ``code`` in a fresh interpreter and fail if it raised or imported any of ``modules`` (mtbench and
    its reports never import torch or the agents)."""
    check = (f"\nimport sys\nloaded = [m for m in {list(modules)!r} if m in sys.modules]\n"
             "assert not loaded, f'imported {loaded}'\n")
    subprocess.run([sys.executable, "-c", code + check], check=True)
