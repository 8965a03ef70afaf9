"""Per-task replay buffers (oyster's MultiTaskReplayBuffer), grown on demand and checkpointable.

Each task has a ring buffer of (obs, action, reward, next_obs, terminal) in float32, as oyster
stores them. Capacity is ``replay_buffer_size`` per task, but memory grows with the data (150
tasks at 1e6 each would need tens of GB up front). Sampling is uniform with replacement, as
oyster's ``random_batch``, from a numpy Generator the caller owns, and one call samples every
task of a meta-batch into one (tasks, batch, ...) array.
"""

from __future__ import annotations

import numpy as np

FIELDS = ("obs", "actions", "rewards", "next_obs", "terminals")


class TaskBuffer:
    """One task's ring buffer."""

    def __init__(self, obs_dim: int, act_dim: int, capacity: int):
        self.obs_dim, self.act_dim, self.capacity = obs_dim, act_dim, int(capacity)
        self.size = 0
        self.top = 0
        self.data = {name: np.zeros((0, dim), np.float32) for name, dim in self._dims().items()}

    def _dims(self) -> dict[str, int]:
        return {"obs": self.obs_dim, "actions": self.act_dim, "rewards": 1, "next_obs": self.obs_dim, "terminals": 1}

    def _reserve(self, n: int) -> None:
        have = len(self.data["obs"])
        need = min(self.capacity, self.size + n) if self.size < self.capacity else have
        if need <= have:
            return
        grown = min(self.capacity, max(need, 2 * have, 1024))
        for name, array in self.data.items():
            bigger = np.zeros((grown, array.shape[1]), np.float32)
            bigger[:have] = array
            self.data[name] = bigger

    def add(self, obs, actions, rewards, next_obs, terminals) -> None:
        n = len(obs)
        self._reserve(n)
        for start in range(0, n, self.capacity):  # more than capacity at once: keep the newest
            chunk = slice(start, min(n, start + self.capacity))
            m = chunk.stop - chunk.start
            idx = (self.top + np.arange(m)) % self.capacity
            for name, values in zip(FIELDS, (obs, actions, rewards, next_obs, terminals)):
                self.data[name][idx] = np.asarray(values[chunk], np.float32).reshape(m, -1)
            self.top = (self.top + m) % self.capacity
            self.size = min(self.capacity, self.size + m)

    def clear(self) -> None:
        self.size = 0
        self.top = 0

    def state_dict(self) -> dict:
        return {"size": self.size, "top": self.top, **{name: a[:self.size].copy() for name, a in self.data.items()}}

    def load_state_dict(self, state: dict) -> None:
        self.size, self.top = int(state["size"]), int(state["top"])
        # numpy arrays, or the tensors a checkpoint stores them as
        self.data = {name: np.array(getattr(state[name], "numpy", lambda: state[name])(), np.float32) for name in FIELDS}


class MultiTaskReplayBuffer:
    """One :class:`TaskBuffer` per task index."""

    def __init__(self, num_tasks: int, obs_dim: int, act_dim: int, capacity: int):
        self.buffers = [TaskBuffer(obs_dim, act_dim, capacity) for _ in range(num_tasks)]

    def __getitem__(self, task: int) -> TaskBuffer:
        return self.buffers[task]

    def sample(self, tasks, batch_size: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
        """``batch_size`` transitions of each task in ``tasks``: arrays of shape (len(tasks), batch, dim)."""
        out = {}
        indices = []
        for task in tasks:
            size = self.buffers[task].size
            if size == 0:
                raise ValueError(f"the replay buffer of task {task} is empty")
            indices.append(rng.integers(0, size, batch_size))
        for name in FIELDS:
            out[name] = np.stack([self.buffers[t].data[name][i] for t, i in zip(tasks, indices)])
        return out

    def state_dict(self) -> list[dict]:
        return [b.state_dict() for b in self.buffers]

    def load_state_dict(self, state: list[dict]) -> None:
        if len(state) != len(self.buffers):
            raise ValueError(f"checkpoint has {len(state)} task buffers, this run has {len(self.buffers)}")
        for buffer, s in zip(self.buffers, state):
            buffer.load_state_dict(s)
