"""Known-task SAC: PEARL's SAC told the task, the upper bound that mtbench's meta-RL agents are measured against.

Good meta-RL benchmarks separate what an agent's task inference costs from what its control and
its budget cost, with an agent that is *told* the task (VariBAD's "Oracle", Meta-World's
multi-task SAC). This is PEARL (:mod:`baselines.pearl`) with the task code z replaced by the
task's features (``TaskDistribution.task_features``: a one-hot of the type, then the parameters
in a network-friendly form), at training and at meta-test. Everything else is PEARL's, unchanged:
config, presets and family overrides, the SAC networks and losses (``pearl.update``), per-task
replay and the amounts collected per iteration, the batched vector-env sampler, the meta-test
protocol, run folders, checkpoints and resume.

What differs from PEARL, and nothing else:

- **No encoder, no KL.** The networks are conditioned on the task's features instead of z; the
  "posterior" of a told task is a point mass on its features, so ``pearl.update`` runs with z =
  the features, no KL term and no encoder optimiser. No encoder buffer is filled and no
  context is sampled.
- **Every rollout knows its task**, from its first step: collection with "prior" and
  "posterior" z alike (the same transition counts as PEARL's phases) and every meta-test
  episode. The meta-test adaptation curve is therefore flat by construction; the report says
  so instead of drawing it as adaptation.
- PEARL's encoder fields (``latent_size``, ``encoder_size``, ``context_lr``, ``kl_lambda``,
  ``embedding_batch_size``, ``embedding_mini_batch_size``, ``use_information_bottleneck``,
  ``use_next_obs_in_context``, ``num_exp_traj_eval``, ``task_supervision_weight``, and ``prior_actions``
  and ``prior_action_hold``, since no code comes from a prior, ``relabel_tasks`` and ``relabel_types``, which relabel contexts, ``encoder_gradient`` and ``mean_without_bottleneck``) stay in the config, because the config is
  PEARL's, and do nothing here; ``--set`` refuses them, so no run can look as if it had varied
  one.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from baselines import pearl
from baselines.pearl import PEARL, PEARLAgent, PEARLConfig, Optimizers
from baselines.runner import AgentPlugin


@dataclass
class KnownTaskSACConfig(PEARLConfig):
    """PEARL's config (the same fields, presets and defaults); the encoder's fields are unused."""


ENCODER_FIELDS = ("latent_size", "encoder_size", "context_lr", "kl_lambda", "embedding_batch_size",
                  "embedding_mini_batch_size", "use_information_bottleneck", "use_next_obs_in_context",
                  "num_exp_traj_eval", "task_supervision_weight", "prior_actions",
                  "prior_action_hold", "encoder", "relabel_tasks", "relabel_types", "encoder_gradient",
                  "mean_without_bottleneck")


def make_config(env_id: str, preset: str = "paper", overrides: dict[str, str] | None = None) -> KnownTaskSACConfig:
    """PEARL's config of ``env_id`` under ``preset``; overrides of the encoder's fields are refused."""
    refused = sorted(set(overrides or {}) & set(ENCODER_FIELDS))
    if refused:
        raise ValueError(f"known-task-sac has no context encoder, so {refused} do nothing; "
                         f"the encoder's fields are {list(ENCODER_FIELDS)}")
    return pearl.make_config(env_id, preset, overrides, config_cls=KnownTaskSACConfig)


class KnownTaskAgent(PEARLAgent):
    """PEARL's policy, twin Q, V and target V, conditioned on the task's features; no encoder."""

    def __init__(self, obs_dim: int, act_dim: int, num_features: int, cfg: KnownTaskSACConfig,
                 generator: torch.Generator):
        super().__init__(obs_dim, act_dim, cfg, generator, code_size=num_features)

    def encode(self, features: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The posterior of a told task: its features (tasks, F) as the mean, zero variance."""
        return features, torch.zeros_like(features)


class KnownTaskSAC(PEARL):
    """Known-task SAC on one mtbench id (see the module docstring for what differs from PEARL)."""

    name = "known-task-sac"
    told_task = True  # the sampler gives each sub-env task_codes(tasks) and never resamples them

    def __init__(self, env_id: str, cfg: KnownTaskSACConfig, seed: int):
        super().__init__(env_id, cfg, seed)
        self.train_features = np.stack([self.dist.task_features(t) for t in self.train_tasks])  # host, as the buffers

    def make_agent(self, generator: torch.Generator) -> tuple[KnownTaskAgent, Optimizers]:
        agent = KnownTaskAgent(self.obs_dim, self.act_dim, self.dist.num_task_features, self.cfg, generator)
        agent.to(self.device)
        return agent, Optimizers.create(agent, self.cfg)

    def task_codes(self, tasks) -> torch.Tensor:
        """The tasks' features on the device: the codes a rollout keeps from its first step to its last."""
        return self.to_device({"features": np.stack([self.dist.task_features(t) for t in tasks])})["features"]

    def _collect(self, vec, indices: list[int], num_steps: int, posterior: bool, add_to_enc: bool) -> None:
        super()._collect(vec, indices, num_steps, posterior, add_to_enc=False)  # no encoder, no encoder buffer

    def sample_context(self, indices: list[int]) -> np.ndarray:
        """Not transitions: the meta-batch's task features, which ``KnownTaskAgent.encode`` passes through."""
        return self.train_features[indices]

    def train_step(self, indices, inputs):
        stats = pearl.update(self.agent, self.opt, self.cfg, inputs["batch"], inputs["context"], self.torch_gen)
        for key in ("loss_kl", "latent_z_mean_abs", "latent_z_var"):
            stats.pop(key)
        return stats


STAT_NAMES = ("loss_qf", "loss_vf", "loss_policy")
plugin = AgentPlugin("known-task-sac", KnownTaskSAC, make_config, KnownTaskSACConfig, STAT_NAMES)
