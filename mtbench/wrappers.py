"""Wrappers over mtbench envs.

:class:`TaskFeaturesObservation` tells the policy the task: it appends the current task's
features (``TaskDistribution.task_features``) to every observation, which turns a task
distribution into a multi-task benchmark (Meta-World's MT10 style, with task parameters rather
than a one-hot of the environment) and is what a known-task upper bound sees. A meta-RL agent
must never be given it.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium import spaces


class TaskFeaturesObservation(gym.ObservationWrapper, gym.utils.RecordConstructorArgs):
    """Observation ``concat(obs, dist.task_features(current task))``, with the space widened to match.

    The feature entries of the space are bounded by [0, 1] for the type one-hot and unbounded for
    the parameter blocks. The features follow the current task, also after ``set_task`` between
    resets (from the next step on). The observation keeps the env's dtype (float64; float32 for the
    DMC ids). It records its (no) arguments, as gymnasium's own wrappers do, so that
    ``gym.make(env.spec)`` remakes it.
    """

    def __init__(self, env: gym.Env):
        gym.utils.RecordConstructorArgs.__init__(self)
        super().__init__(env)
        base = env.observation_space
        if not isinstance(base, spaces.Box) or len(base.shape) != 1:
            raise ValueError(f"TaskFeaturesObservation needs a flat Box observation space, got {base}")
        self._dist = env.unwrapped.task_distribution
        n_types, n = len(self._dist.types), self._dist.num_task_features
        low = np.concatenate([base.low, np.zeros(n_types), np.full(n - n_types, -np.inf)]).astype(base.dtype)
        high = np.concatenate([base.high, np.ones(n_types), np.full(n - n_types, np.inf)]).astype(base.dtype)
        self.observation_space = spaces.Box(low, high, dtype=base.dtype)

    def observation(self, observation: np.ndarray) -> np.ndarray:
        features = self._dist.task_features(self.env.unwrapped.task)
        return np.concatenate([observation, features.astype(observation.dtype)])
