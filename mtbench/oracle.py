"""Scripted oracles: controllers that know the current task and solve it.

``mtbench.oracle_policy(env)`` returns a callable ``policy(obs) -> action`` for any env of a family
with a closed-form solution. It reads the env's current task on every call, so it follows task
switches. Oracles prove each task is solvable and anchor the normalised score reports use,
``(R - R_random) / (R_oracle - R_random)``.
"""

from __future__ import annotations

from collections.abc import Callable

import gymnasium as gym
import numpy as np

from mtbench.registry import list_envs


def oracle_policy(env: gym.Env) -> Callable[[np.ndarray], np.ndarray]:
    """The scripted oracle of ``env``'s family; a ValueError for a family without one."""
    base = env.unwrapped
    make = getattr(base, "oracle", None)
    if make is None:
        with_oracle = sorted({info.family for info in list_envs() if info.has_oracle})
        raise ValueError(f"{type(base).__name__} has no scripted oracle; families with one: {with_oracle}")
    return make()
