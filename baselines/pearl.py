"""PEARL (Rakelly et al. 2019), faithful to the official code (github.com/katerakelly/oyster), fast on a CPU.

Reads top to bottom: the config and its presets, the agent (context encoder q(z|c) and the
latent-conditioned SAC networks), the losses as pure functions, the update, and the iteration
(collect, train, evaluate) that :mod:`baselines.runner` drives.

What is oyster's, unchanged: a context encoder (MLP 200-200-200) giving one Gaussian factor per
(s, a, r) transition, the posterior their product, z ~ q(z|c) with KL to N(0, I) weighted by
``kl_lambda`` (summed over the meta-batch's tasks), the encoder trained by the critic's Bellman
loss plus that KL; SAC with a tanh-Gaussian policy, twin Q and V with a soft target, 300-300-300
MLPs with rlkit's initialisation, Adam at 3e-4 (torch's fused kernel: the same update), reward
scale 5, policy mean and log-std regularisation 1e-3; the update order of
``PEARLSoftActorCritic._take_step`` (Q and encoder step first, then min-Q of the fresh actions
under the *updated* Q for the V target and the policy loss); per-task replay buffers for the RL
batch and encoder buffers cleared per task before each
collection, so the encoder's context is the task's most recent prior-z data; collection and the
meta-test protocol of ``rl_algorithm.py`` (see :mod:`baselines.sampler`); per-env config
overrides from ``configs/*.json``.

Deliberate deviations (speed and correctness; none changes the algorithm's mathematics):
- The meta-batch is batched: one encoder pass over all tasks' contexts, a vectorised product of
  Gaussians and KL (oyster loops over tasks), twin Q as one stacked pass (``Ensemble``), and the
  policy loss's pass through Q uses detached Q weights, so it computes input gradients only.
  The KL and Bellman gradients are summed in one backward (oyster: two backwards into the same
  ``.grad``, the same sum), and the V and policy losses, whose parameters are disjoint, share
  one backward.
- All collecting tasks step together in the batched vector env; the sampled tasks of an
  iteration are collected in parallel rather than one after another. Each sub-env still follows
  oyster's per-task protocol exactly.
- Randomness comes from the run seed: numpy Generators for task and batch sampling, torch
  Generators for z and policy noise; oyster used the global RNGs.
- Train-task evaluation uses the first ``len(test_tasks)`` train tasks (or ``num_eval_tasks`` of
  each split, where a preset sets it: Meta-World's 100 test tasks of 500 steps), the same every time
  (oyster drew a fresh random subset, with replacement, at every evaluation), and evaluates them
  with the same online protocol as test tasks. oyster's extra ``AverageTrainReturn`` (posterior
  from replay-buffer context) is not computed.
- ``precision="bf16"`` (not oyster's) autocasts network passes to bfloat16; losses, optimiser
  state and master weights stay float32.
- ``device`` (not oyster's): the networks, optimisers, update, posteriors and action selection run
  on the CPU or a CUDA device (:mod:`baselines.devices`); replay buffers stay in host memory and
  each gradient step's batch, context and targets reach the device in one copy.
- The recurrent encoder and sparse rewards of oyster are not implemented (``recurrent`` and
  ``sparse_rewards`` do not exist here).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, fields

import gymnasium as gym
import numpy as np
import torch

import mtbench
import mtbench.episodes
from baselines import devices, sampler
from baselines.buffers import MultiTaskReplayBuffer
from baselines.runner import AgentPlugin
from baselines.networks import (ContextEncoder, Ensemble, PooledContextEncoder, TanhGaussianPolicy,
                                kl_to_unit_gaussian)


# ----------------------------------------------------------------------------------------- config
@dataclass
class PEARLConfig:
    """Every PEARL setting, named as in oyster's ``configs/default.py``; the defaults are oyster's."""

    latent_size: int = 5
    """Dimension of the task latent z."""
    net_size: int = 300
    """Units per hidden layer of the policy, Q and V networks (3 hidden layers each)."""
    encoder_size: int = 200
    """Units per hidden layer of the context encoder (3 hidden layers; oyster hard-codes 200)."""
    meta_batch: int = 16
    """Tasks per gradient step (sampled with replacement from the train tasks)."""
    num_iterations: int = 500
    """Data collection / training iterations."""
    num_initial_steps: int = 2000
    """Transitions collected per train task with z from the prior before the first iteration."""
    num_tasks_sample: int = 5
    """Train tasks (drawn with replacement) whose data is collected each iteration."""
    num_steps_prior: int = 400
    """Transitions per sampled task with z from the prior (also fill the encoder buffer)."""
    num_steps_posterior: int = 0
    """Transitions per sampled task with z from the posterior that also fill the encoder buffer."""
    num_extra_rl_steps_posterior: int = 400
    """Transitions per sampled task with z from the posterior for the RL buffer only."""
    num_train_steps_per_itr: int = 2000
    """Gradient steps per iteration."""
    num_evals: int = 2
    """Independent adaptation runs per evaluated task."""
    num_steps_per_eval: int = 600
    """Transitions per adaptation run: num_steps_per_eval // max_path_length episodes."""
    num_exp_traj_eval: int = 1
    """Exploration episodes before the posterior is used at meta-test time."""
    num_eval_tasks: int = 0
    """Test tasks evaluated (the first ones of the split, balanced over types), and as many train tasks; 0: all (oyster)."""
    batch_size: int = 256
    """Transitions per task in the RL batch."""
    embedding_batch_size: int = 64
    """Transitions per task in the encoder's context."""
    embedding_mini_batch_size: int = 64
    """Context transitions backpropagated through at once (must equal embedding_batch_size: no recurrent encoder)."""
    max_path_length: int = 200
    """Episode length (the env truncates there)."""
    discount: float = 0.99
    """RL discount."""
    soft_target_tau: float = 0.005
    """Polyak rate of the target V network."""
    policy_lr: float = 3e-4
    qf_lr: float = 3e-4
    vf_lr: float = 3e-4
    context_lr: float = 3e-4
    reward_scale: float = 5.0
    """Reward multiplier in the Bellman target (sets the weight of the entropy)."""
    kl_lambda: float = 0.1
    """Weight of KL(q(z|c) || N(0, I)) in the encoder loss."""
    use_information_bottleneck: bool = True
    """Probabilistic z (product of Gaussians); False gives a deterministic mean embedding (oyster's: z the mean of
    the per-transition means, every transition weighted alike, no KL)."""
    use_next_obs_in_context: bool = False
    """Include s' in the encoder's transitions."""
    policy_mean_reg_weight: float = 1e-3
    policy_std_reg_weight: float = 1e-3
    replay_buffer_size: int = 1_000_000
    """Capacity of each task's replay buffer."""
    update_post_train: int = 1
    """Trajectories between posterior updates while collecting (oyster supports 1 here)."""
    eval_deterministic: bool = True
    """Evaluate with the policy's mean action."""
    eval_every: int = 1
    """Evaluate every this many iterations (and always after the last)."""
    checkpoint_every: int = 1
    """Checkpoint every this many iterations (and always after the last)."""
    keep_episodes_per_type: int = 2
    """Test tasks per type (the first of each) whose whole adaptation run (the first of ``num_evals``) the run keeps
    in ``episodes.jsonl``: poses, rewards, codes (``mtbench.episodes``); 0 keeps none. Not oyster's."""
    keep_episodes_every: int = 0
    """Keep those episodes at the last evaluation and, if > 0, at every this many evaluations too. Not oyster's."""
    reward_mode: str = "original"
    """The env's reward mode ('original' or 'balanced')."""
    num_train_tasks: int = 0
    """Not oyster's: 0 trains on the id's own train split (PEARL's protocol); N > 0 passes ``num_train_tasks=N`` to
    the env, a train split of N tasks whose first ones are the id's own (the test tasks do not change), to ask how
    much an agent's task inference is limited by the number of train tasks. A diagnostic, not the benchmark."""
    precision: str = "fp32"
    """'fp32' (numerically PEARL) or 'bf16' (autocast network passes to bfloat16, on the CPU or CUDA)."""
    device: str = "auto"
    """Where the networks, their update, posteriors and action selection run: 'auto' (CUDA when torch sees a
    CUDA device, else the CPU), 'cpu', 'cuda' or 'cuda:N'. Replay buffers stay in host memory. config.json
    records what was asked and what was used (``devices``)."""
    allow_tf32: bool = False
    """Let CUDA run fp32 matmuls in TF32 (a 10-bit mantissa: faster on Ampere and later GPUs, no longer exact
    fp32). False keeps fp32 exact on every device; True on a CPU device is an error."""
    num_threads: int = 2
    """torch threads for training (collection always uses one, so the physics threads get the cores)."""
    task_supervision_weight: float = 0.0
    """Not oyster's (0 is PEARL): weight of an auxiliary encoder loss, the squared error of a linear read-out of
    the posterior mean against the task's features (``TaskDistribution.task_features``), the belief supervision
    of Humplik et al. 2019. Privileged at meta-training only: meta-test inference is unsupervised as ever.
    The encoder's Adam steps along this plus the Bellman loss, so the weight sets only their ratio: on WheelGoal
    at ``fast`` the supervision's gradient is 0.3% of the critic's at weight 10 and about 20% at 3000
    (``reports/yardstick/probes/encoder_gradients.txt``)."""
    prior_actions: str = "policy"
    """Not oyster's ('policy' is PEARL): what acts in the episodes whose code comes from the prior, at collection
    (``num_initial_steps``, ``num_steps_prior``) and in the first ``num_exp_traj_eval`` meta-test episodes.
    'policy': the policy given z from the prior (PEARL's posterior sampling). 'uniform': uniform random actions,
    the simplest exploration policy decoupled from the task policy (DREAM, Liu et al. 2021, decouples them with a
    learned one); the encoder then learns from, and infers from, those episodes. Posterior episodes are the policy's."""
    prior_action_hold: int = 1
    """Not oyster's: with ``prior_actions='uniform'``, steps each uniform action is held before the next is drawn
    (temporally coherent noise, in the spirit of MAESN's structured exploration). One-step noise moves a
    wheeled robot only back and forth along its heading; held actions draw arcs (baselines/README.md)."""
    relabel_tasks: int = 0
    """Not oyster's (0 is PEARL): how many of each gradient step's ``meta_batch`` tasks are relabelled, each to a new
    task of its type drawn from the distribution (``TaskDistribution.sample``: never a test task), its RL batch and
    context being the drawn train task's transitions with their rewards recomputed for the new task
    (``TaskEnv.relabel_rewards``; Point and Wheel). Hindsight task relabelling as in HTR (Packer et al. 2021), which
    relabels PEARL's batches to goals the agent reached; here to goals of the task distribution, so the encoder
    and critic see as many tasks as gradient steps draw without any more collection. Diagnostic: it asks whether
    the train split's size limits task inference. Belief supervision, if on, targets the new task's features."""
    relabel_types: str = "same"
    """Not oyster's ('same' keeps ``relabel_tasks`` as above): the type a relabelled task gets. 'same': the drawn
    train task's own. 'any': one drawn uniformly over the train types, whatever the source task's, so the same
    transitions come with rewards of either type (Generalized Hindsight, Li et al. 2020, relabels to any task of the
    family). On a family of several types the source's type shows in its transitions themselves (posterior episodes
    act as the policy believes the task to be); under 'any' the rewards are the only evidence of the type, so an
    encoder learning the type has to read it from them. It needs ``relabel_tasks`` > 0 and several train types."""
    encoder_gradient: str = "critic"
    """Not oyster's ('critic' is PEARL): what trains the encoder besides the KL. 'critic': the Bellman loss, through
    z into the Q functions (PEARL; plus the belief supervision where ``task_supervision_weight`` > 0). 'supervision':
    the Q functions get z detached, so the encoder learns only the belief supervision (it needs
    ``task_supervision_weight`` > 0): a belief network trained apart from the policy and critics, which condition on
    its z, as in Humplik et al. 2019. On WheelGoal the critic's gradient is 5 to 300 times the supervision's and
    its encoder places the train goals from replay contexts (R² 0.9) and not from fresh episodes of the same
    tasks (0.3-0.5; baselines/README.md). With 'supervision' and the information bottleneck, only the KL acts on
    the posterior's variance and on the scale of mu (the supervision's linear read-out can grow as mu shrinks), so
    over a long run the codes the critic and policy train on lose their signal: on WheelDir at ``long`` the
    signal to noise of a train-size posterior sample falls from 4.7 at iteration 40 to 0.7-0.9 at the end, and the
    score from 0.94 to 0.86-0.89, of which the posterior mean at meta-test gets back 0.02-0.03
    (``reports/yardstick/probes/posterior_mean.py``). ``use_information_bottleneck=False`` has no KL to do it: on
    three seeds there the score holds 0.92-0.94 from iteration 160 to the end (0.93-0.94 at 359). It does not
    serve 'goal' tasks: on WheelGoal the product of Gaussians listens to a few transitions of each context, and the
    plain mean that replaces it loses the goal (0.15 against 0.35 at ``fast``; baselines/README.md);
    ``mean_without_bottleneck='precision'`` keeps the product's weighting without the KL."""
    encoder: str = "product"
    """Not oyster's ('product' is PEARL): the form of q(z|c). 'product': one Gaussian factor per transition, their
    product (PEARL's ``ContextEncoder``). 'pooled': a deep set, the mean of per-transition features then an MLP
    to one Gaussian (``PooledContextEncoder``), which can combine transitions rather than add up their evidence.
    Same widths either way. On WheelGoal's contexts, supervised, it did no better (baselines/README.md)."""
    mean_without_bottleneck: str = "plain"
    """Not oyster's ('plain' is PEARL): with ``use_information_bottleneck=False``, how the per-transition factors'
    means make the deterministic z. 'plain': their mean, every transition alike (oyster's). 'precision': the
    product of Gaussians' mean, each factor's mean weighted by its precision (Bayesian context aggregation, Volpp
    et al. 2021), still with no KL and no sampling, so nothing pulls the code towards the prior. It keeps what the
    product does on 'goal' tasks, where it listens to a few transitions of each context (a median 8.6 of 64 on
    WheelGoal; the goal's R² over replay contexts 0.97 from the product's mean, 0.24 from the plain mean), and drops
    what declines on 'dir' tasks at ``long`` (the KL shrinking the code). Needs the bottleneck off and
    ``encoder='product'`` (the pooled encoder has no factors to weight). With the belief encoder on WheelGoal at
    ``fast`` it gets back half of what the plain mean loses (0.25 against 0.15; the bottleneck 0.35): the weighting
    returns (goal R² 0.94-0.96 over replay contexts), the goals of new tasks less; at 2× ``fast`` it is level with
    the bottleneck (0.43 against 0.45), and at ``long`` just behind it (0.58 against 0.63, overlapping). On WheelDir
    at ``long`` (three seeds) it does not decline: 0.94-0.96 from iteration 120-160 to the end, level with the plain
    mean (0.949 against 0.946, overlapping; baselines/README.md)."""

    def __post_init__(self):
        check_config(self)


PRECISIONS = ("fp32", "bf16")
PRIOR_ACTIONS = ("policy", "uniform")
ENCODERS = ("product", "pooled")
ENCODER_GRADIENTS = ("critic", "supervision")
MEANS_WITHOUT_BOTTLENECK = ("plain", "precision")
RELABEL_TYPES = ("same", "any")


LEARNING_RATES = ("policy_lr", "qf_lr", "vf_lr", "context_lr")


def check_config(cfg: PEARLConfig) -> None:
    for f in fields(cfg):  # this config's and a subclass's (Modular PEARL's graph_lr, ...)
        value = getattr(cfg, f.name)
        if f.type == "float" and (isinstance(value, bool) or not isinstance(value, (int, float))
                                  or not math.isfinite(value)):
            raise ValueError(f"{f.name} must be a finite number, got {value!r}")
    for name in LEARNING_RATES + ("reward_scale",):
        if getattr(cfg, name) <= 0:
            raise ValueError(f"{name} must be positive, got {getattr(cfg, name)!r}")
    for name in ("kl_lambda", "policy_mean_reg_weight", "policy_std_reg_weight"):
        if getattr(cfg, name) < 0:
            raise ValueError(f"{name} must be >= 0, got {getattr(cfg, name)!r}")
    positive = ["latent_size", "net_size", "encoder_size", "meta_batch", "num_iterations", "num_tasks_sample",
                "num_train_steps_per_itr", "num_evals", "num_steps_per_eval", "batch_size", "embedding_batch_size",
                "embedding_mini_batch_size", "max_path_length", "replay_buffer_size", "update_post_train",
                "eval_every", "checkpoint_every", "num_threads", "prior_action_hold"]
    for name in positive:
        value = getattr(cfg, name)
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ValueError(f"{name} must be a positive int, got {value!r}")
    for name in ["num_train_tasks", "relabel_tasks", "num_initial_steps", "num_steps_prior", "num_steps_posterior",
                 "num_extra_rl_steps_posterior", "num_exp_traj_eval", "num_eval_tasks", "keep_episodes_per_type",
                 "keep_episodes_every"]:
        value = getattr(cfg, name)
        if isinstance(value, bool) or not isinstance(value, int) or value < 0:
            raise ValueError(f"{name} must be a non-negative int, got {value!r}")
    if cfg.precision not in PRECISIONS:
        raise ValueError(f"precision {cfg.precision!r} is not one of {PRECISIONS}")
    if cfg.prior_actions not in PRIOR_ACTIONS:
        raise ValueError(f"prior_actions {cfg.prior_actions!r} is not one of {PRIOR_ACTIONS}")
    if cfg.encoder not in ENCODERS:
        raise ValueError(f"encoder {cfg.encoder!r} is not one of {ENCODERS}")
    devices.check_device(cfg.device)
    if cfg.reward_mode not in mtbench.REWARD_MODES:
        raise ValueError(f"reward_mode {cfg.reward_mode!r} is not one of {mtbench.REWARD_MODES}")
    if cfg.embedding_mini_batch_size != cfg.embedding_batch_size:
        raise ValueError("embedding_mini_batch_size must equal embedding_batch_size (no recurrent encoder), got "
                         f"{cfg.embedding_mini_batch_size} and {cfg.embedding_batch_size}")
    if cfg.update_post_train != 1:
        raise ValueError(f"update_post_train must be 1 (oyster's value), got {cfg.update_post_train}")
    if cfg.num_steps_per_eval < cfg.max_path_length:
        raise ValueError(f"num_steps_per_eval ({cfg.num_steps_per_eval}) must hold at least one episode of "
                         f"max_path_length ({cfg.max_path_length})")
    if not 0 <= cfg.relabel_tasks <= cfg.meta_batch:
        raise ValueError(f"relabel_tasks must be between 0 and meta_batch ({cfg.meta_batch}), got {cfg.relabel_tasks}")
    if cfg.relabel_types not in RELABEL_TYPES:
        raise ValueError(f"relabel_types {cfg.relabel_types!r} is not one of {RELABEL_TYPES}")
    if cfg.relabel_types != "same" and cfg.relabel_tasks == 0:
        raise ValueError(f"relabel_types={cfg.relabel_types!r} chooses the type of relabelled tasks, and "
                         f"relabel_tasks is 0 (none are relabelled); set relabel_tasks > 0 or leave relabel_types 'same'")
    if cfg.task_supervision_weight < 0:
        raise ValueError(f"task_supervision_weight must be >= 0, got {cfg.task_supervision_weight}")
    if cfg.encoder_gradient not in ENCODER_GRADIENTS:
        raise ValueError(f"encoder_gradient {cfg.encoder_gradient!r} is not one of {ENCODER_GRADIENTS}")
    if cfg.mean_without_bottleneck not in MEANS_WITHOUT_BOTTLENECK:
        raise ValueError(f"mean_without_bottleneck {cfg.mean_without_bottleneck!r} is not one of "
                         f"{MEANS_WITHOUT_BOTTLENECK}")
    if cfg.mean_without_bottleneck == "precision" and cfg.use_information_bottleneck:
        raise ValueError("mean_without_bottleneck='precision' sets z without the information bottleneck (with it z "
                         "is drawn from the product already), so it needs use_information_bottleneck=false")
    if cfg.mean_without_bottleneck == "precision" and cfg.encoder != "product":
        raise ValueError(f"mean_without_bottleneck='precision' weights the product encoder's per-transition factors; "
                         f"encoder {cfg.encoder!r} has none (it needs encoder='product')")
    if cfg.encoder_gradient == "supervision" and cfg.task_supervision_weight == 0:
        raise ValueError("encoder_gradient='supervision' trains the encoder on the belief supervision alone, so it "
                         "needs task_supervision_weight > 0, got 0")
    if not 0.0 < cfg.soft_target_tau <= 1.0 or not 0.0 <= cfg.discount <= 1.0:
        raise ValueError(f"soft_target_tau must be in (0, 1] and discount in [0, 1], got "
                         f"{cfg.soft_target_tau} and {cfg.discount}")


# Per-family overrides, as oyster's configs/*.json (the Wheel family uses ant-goal's, as the paper did).
_ANT_DIR = dict(meta_batch=4, num_train_steps_per_itr=4000, num_extra_rl_steps_posterior=600, num_evals=4,
                num_exp_traj_eval=2, embedding_batch_size=256, embedding_mini_batch_size=256)
_ANT_GOAL = dict(meta_batch=10, num_train_steps_per_itr=4000, num_extra_rl_steps_posterior=600, num_evals=1,
                 num_exp_traj_eval=2, embedding_batch_size=256, embedding_mini_batch_size=256, kl_lambda=1.0)
_POINT = dict(num_initial_steps=200, num_steps_prior=200, num_extra_rl_steps_posterior=200,
              num_train_steps_per_itr=1000, num_steps_per_eval=60, max_path_length=20, reward_scale=100.0)
FAMILY_OVERRIDES: dict[str, dict] = {
    "mtbench/AntForwardBackward-v0": _ANT_DIR,
    "mtbench/AntDir-v0": _ANT_DIR,
    "mtbench/AntGoal-v0": _ANT_GOAL,
    "mtbench/AntDirGoal-v0": _ANT_GOAL,
    "mtbench/HalfCheetahVel-v0": dict(num_extra_rl_steps_posterior=600, num_evals=1, num_exp_traj_eval=2,
                                      embedding_batch_size=100, embedding_mini_batch_size=100),
    "mtbench/HalfCheetahForwardBackward-v0": dict(meta_batch=4, num_steps_prior=1000, num_extra_rl_steps_posterior=1000,
                                                  num_evals=4, num_exp_traj_eval=2, embedding_batch_size=256,
                                                  embedding_mini_batch_size=256),
    "mtbench/WheelDir-v0": _ANT_GOAL,
    "mtbench/WheelGoal-v0": _ANT_GOAL,
    "mtbench/WheelDirGoal-v0": _ANT_GOAL,
    "mtbench/PointDir-v0": _POINT,
    "mtbench/PointGoal-v0": _POINT,
    "mtbench/PointDirGoal-v0": _POINT,
}
# Families oyster never had: episodes of the env's own length, and oyster's 3 episodes per
# meta-test adaptation run (num_steps_per_eval = 3 × max_path_length).
_PUSHER = dict(max_path_length=100, num_steps_per_eval=300)
FAMILY_OVERRIDES.update({env_id: _PUSHER for env_id in
                         ("mtbench/PusherBlocks-v0", "mtbench/PusherToGoal-v0", "mtbench/PusherGoalTypes-v0")})
# Meta-World: garage's PEARL settings for it (latent 7, reward scale 10; its own 500-step episodes).
_METAWORLD = dict(max_path_length=500, num_steps_per_eval=1500, latent_size=7, reward_scale=10.0)
FAMILY_OVERRIDES.update({info.id: _METAWORLD for info in mtbench.list_envs("metaworld")})
FAMILY_OVERRIDES.update({info.id: dict(max_path_length=1000, num_steps_per_eval=3000) for info in mtbench.list_envs("dmc")})

# Presets, applied after the family overrides. 'fast' is chosen so that a Wheel or Point run ends
# within an hour on 2 CPU cores and still learns (evidence: baselines/README.md); 'smoke' runs in
# seconds and is for tests only.
PRESETS: dict[str, dict] = {
    "paper": {},
    "fast": dict(num_iterations=60, num_initial_steps=400, num_train_steps_per_itr=500, meta_batch=8,
                 batch_size=128, embedding_batch_size=64, embedding_mini_batch_size=64, net_size=128,
                 num_evals=1, eval_every=2, num_threads=1),
    # 'long': 'fast' for 6× the iterations (180k gradient steps), the most that fits in 90 minutes on
    # one core of the 2-core AMX machine in bf16 (57 and 84 minutes a Wheel and a HalfCheetah run,
    # two runs sharing the cores). The yardstick's budget: no shorter one lets known-task SAC reach
    # 0.8 on every Wheel type, and this one does not either (baselines/README.md, "The yardstick's budget").
    "long": dict(num_iterations=360, num_initial_steps=400, num_train_steps_per_itr=500, meta_batch=8,
                 batch_size=128, embedding_batch_size=64, embedding_mini_batch_size=64, net_size=128,
                 num_evals=1, eval_every=2, num_threads=1),
    # make demo's preset: the smallest that still draws learning curves, a few minutes per run.
    "demo": dict(num_iterations=20, num_initial_steps=200, num_train_steps_per_itr=300, meta_batch=8,
                 batch_size=64, embedding_batch_size=64, embedding_mini_batch_size=64, net_size=64,
                 encoder_size=64, num_evals=1, eval_every=2, num_threads=2),
    "smoke": dict(num_iterations=2, num_initial_steps=40, num_tasks_sample=2, num_steps_prior=20,
                  num_extra_rl_steps_posterior=20, num_train_steps_per_itr=3, meta_batch=2, batch_size=16,
                  embedding_batch_size=8, embedding_mini_batch_size=8, num_evals=1, net_size=32, encoder_size=32,
                  num_steps_per_eval=40, max_path_length=20),
}

# What a preset changes for one family beyond the preset itself. 'fast' on the Wheel family: reward
# scale 20 and kl_lambda 0.1 (PEARL's default) instead of ant-goal's 5 and 1.0. With ant-goal's
# values the posterior sat on the prior for most of a fast run (reports/runs/README.md: WheelDir
# normalised 0.04 at 8.5k steps with kl_lambda 1.0; 0.22 at 30k steps with kl_lambda 0.1); with
# reward scale 20 the Bellman loss outweighs the KL from the start and WheelDir reached 0.41 by
# 7k steps (baselines/README.md).
_FAST_WHEEL = dict(reward_scale=20.0, kl_lambda=0.1)
PRESET_FAMILY_OVERRIDES: dict[tuple[str, str], dict] = {
    (preset, env_id): _FAST_WHEEL for preset in ("fast", "long", "demo")
    for env_id in ("mtbench/WheelDir-v0", "mtbench/WheelGoal-v0", "mtbench/WheelDirGoal-v0")
}
# 'fast' on Meta-World evaluates 10 of its 100 (ML10: 250) test tasks, balanced over types, and as
# many train tasks: all of them would cost 300k env steps (about 8 minutes here) per evaluation.
PRESET_FAMILY_OVERRIDES.update({(preset, info.id): dict(num_eval_tasks=10) for preset in ("fast", "long")
                                for info in mtbench.list_envs("metaworld")})


def _parse(name: str, kind, text: str):
    if kind is bool:
        if text.lower() in ("true", "1", "yes"):
            return True
        if text.lower() in ("false", "0", "no"):
            return False
        raise ValueError(f"--set {name}={text}: expected true or false")
    try:
        if kind is int:
            try:
                value = int(text)
            except ValueError:  # "1e3", "2000.0"
                number = float(text)
                if not number.is_integer():
                    raise
                value = int(number)
            if abs(value) >= 2**63:  # what torch and numpy hold
                raise ValueError
            return value
        value = kind(text)
        if kind is float and not math.isfinite(value):
            raise ValueError
        return value
    except (ValueError, OverflowError):
        what = {int: "int (below 2**63 in size)", float: "float (finite)"}.get(kind, kind.__name__)
        raise ValueError(f"--set {name}={text}: expected {what}") from None


def make_config(env_id: str, preset: str = "paper", overrides: dict[str, str] | None = None, *,
                config_cls: type = PEARLConfig, extra_overrides: dict[str, dict] | None = None) -> PEARLConfig:
    """The config of ``env_id`` under ``preset``, then ``overrides`` (field name -> text, from --set).

    ``config_cls`` and ``extra_overrides`` (per id, applied after oyster's) serve agents built on
    PEARL's config, such as Modular PEARL.
    """
    mtbench.env_info(env_id)  # a clear error for an unknown id
    if preset not in PRESETS:
        raise ValueError(f"preset {preset!r} is not one of {sorted(PRESETS)}")
    values = {**FAMILY_OVERRIDES.get(env_id, {}), **(extra_overrides or {}).get(env_id, {}), **PRESETS[preset],
              **PRESET_FAMILY_OVERRIDES.get((preset, env_id), {})}
    if preset == "smoke" or env_id.startswith("mtbench/Point"):
        values["max_path_length"] = min(values.get("max_path_length", 200), mtbench.env_info(env_id).max_episode_steps)
    kinds = {f.name: f.type for f in fields(config_cls)}
    for name, text in (overrides or {}).items():
        if name not in kinds:
            raise ValueError(f"unknown config field {name!r}; valid fields: {sorted(kinds)}")
        kind = {"int": int, "float": float, "bool": bool, "str": str}[kinds[name]]
        values[name] = _parse(name, kind, text)
    return config_cls(**values)


# ------------------------------------------------------------------------------------------ agent
class PEARLAgent(torch.nn.Module):
    """q(z|c), the z-conditioned policy, twin Q, V and target V.

    The update talks to the networks through :meth:`encode`, :meth:`pi`, :meth:`q`, :meth:`v` and
    :meth:`target_v`, whose inputs are flat rows (tasks·batch, dim) and a ``structures`` argument
    that PEARL ignores (Modular PEARL's agent conditions on it; see :mod:`baselines.modular_pearl`).
    """

    def __init__(self, obs_dim: int, act_dim: int, cfg: PEARLConfig, generator: torch.Generator,
                 code_size: int | None = None):
        """``code_size``: the width of a code that is given rather than inferred (known-task SAC's
        task features); then there is no encoder. None: PEARL's z of ``latent_size``, inferred."""
        super().__init__()
        hidden = (cfg.net_size,) * 3
        self.encoder = None if code_size is not None else context_encoder(
            encoder_input_size(obs_dim, act_dim, cfg), (cfg.encoder_size,) * 3, cfg.latent_size, cfg, generator)
        code = cfg.latent_size if code_size is None else code_size
        self.policy = TanhGaussianPolicy(obs_dim + code, hidden, act_dim, generator)
        self.qf = Ensemble(2, obs_dim + act_dim + code, hidden, 1, generator)
        self.vf = Ensemble(1, obs_dim + code, hidden, 1, generator)
        self.target_vf = Ensemble(1, obs_dim + code, hidden, 1, generator)
        self.target_vf.load_state_dict(self.vf.state_dict())
        self.latent_size = code
        self.use_ib = cfg.use_information_bottleneck and self.encoder is not None
        self.weighted_mean = cfg.mean_without_bottleneck == "precision"
        self.task_head: torch.nn.Linear | None = None  # the belief read-out, made by add_task_head

    def add_task_head(self, num_features: int, generator: torch.Generator) -> None:
        """A linear read-out of the posterior mean to the task's features (``task_supervision_weight``),
        initialised as torch's Linear but from ``generator`` (not zero: with both the read-out and the
        posterior mean near zero, neither would get a gradient)."""
        self.task_head = torch.nn.Linear(self.latent_size, num_features)
        bound = 1.0 / math.sqrt(self.latent_size)
        with torch.no_grad():
            self.task_head.weight.uniform_(-bound, bound, generator=generator)
            self.task_head.bias.zero_()

    def encode(self, context: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Posterior (mu, var) of q(z|c), each (tasks, latent), for context (tasks, n, size): the
        product of the per-transition Gaussians, or without the information bottleneck the mean of
        their means (``mean_without_bottleneck``: plain or precision-weighted) and var 0."""
        return self.encoder.posterior(context, self.use_ib, weighted=self.weighted_mean)

    def pi(self, obs, z, structures=None, deterministic=False, generator=None):
        return self.policy(torch.cat([obs, z], dim=1), deterministic=deterministic, generator=generator)

    def q(self, obs, actions, z, structures=None, frozen=False):
        return self.qf(torch.cat([obs, actions, z], dim=1), params=self.qf.frozen_params() if frozen else None)

    def v(self, obs, z, structures=None):
        return self.vf(torch.cat([obs, z], dim=1))[0]

    def target_v(self, obs, z, structures=None):
        return self.target_vf(torch.cat([obs, z], dim=1))[0]


def env_options(cfg: PEARLConfig) -> dict:
    """The family options the agent's envs are made with (``gym.make(env_id, **env_options(cfg))``)."""
    return {"reward_mode": cfg.reward_mode, **({"num_train_tasks": cfg.num_train_tasks} if cfg.num_train_tasks else {})}


def context_encoder(input_size: int, hidden_sizes: tuple[int, ...], latent_size: int, cfg,
                    generator: torch.Generator) -> ContextEncoder | PooledContextEncoder:
    """q(z|c) of the form ``cfg.encoder`` names."""
    cls = PooledContextEncoder if cfg.encoder == "pooled" else ContextEncoder
    return cls(input_size, hidden_sizes, latent_size, generator)


def encoder_input_size(obs_dim: int, act_dim: int, cfg) -> int:
    return obs_dim + act_dim + 1 + (obs_dim if cfg.use_next_obs_in_context else 0)


def encoder_input(transitions: dict, use_next_obs: bool):
    """The encoder's (s, a, r[, s']) rows of some transitions (arrays or tensors), concatenated on the last axis."""
    parts = [transitions["obs"], transitions["actions"], transitions["rewards"]]
    parts += [transitions["next_obs"]] if use_next_obs else []
    if isinstance(parts[0], torch.Tensor):
        return torch.cat(parts, dim=-1)
    return np.concatenate(parts, axis=-1)


def same_length_groups(contexts: list[dict[str, np.ndarray]]) -> list[list[int]]:
    """Indices of the contexts grouped by their number of transitions, in order of first appearance."""
    groups: dict[int, list[int]] = {}
    for i, context in enumerate(contexts):
        groups.setdefault(len(context["obs"]), []).append(i)
    return list(groups.values())


def stacked(contexts: list[dict[str, np.ndarray]], group: list[int]) -> dict[str, np.ndarray]:
    """The contexts ``group`` (of equal length), each field stacked: (len(group), n, dim)."""
    return {k: np.stack([contexts[i][k] for i in group]) for k in contexts[group[0]]}


def _seed_of(seed: int, *key: int) -> int:
    """A torch seed drawn from the run seed for one purpose (``key``), as numpy's SeedSequence spawns it."""
    return int(np.random.SeedSequence(seed, spawn_key=key).generate_state(1)[0])


def sample_z(mu: torch.Tensor, var: torch.Tensor, generator: torch.Generator) -> torch.Tensor:
    """z = mu + sqrt(var)·eps (reparameterised, as ``Normal.rsample``)."""
    return mu + var.sqrt() * torch.randn(mu.shape, generator=generator, dtype=mu.dtype, device=mu.device)


# ----------------------------------------------------------------------------------------- losses
def bellman_loss(q_pred: torch.Tensor, rewards: torch.Tensor, terminals: torch.Tensor, target_v: torch.Tensor,
                 reward_scale: float, discount: float) -> torch.Tensor:
    """Σ over both Q heads of mean((Q - (r·scale + (1 - d)·γ·V'(s', z)))²): oyster's qf_loss."""
    q_target = rewards * reward_scale + (1.0 - terminals) * discount * target_v
    return ((q_pred - q_target) ** 2).mean(dim=(1, 2)).sum()


def value_loss(v_pred: torch.Tensor, min_q_new: torch.Tensor, log_pi: torch.Tensor) -> torch.Tensor:
    """mean((V(s, z) - (min Q(s, ã, z) - log π(ã|s, z)))²), the target detached."""
    return ((v_pred - (min_q_new - log_pi).detach()) ** 2).mean()


def policy_loss(log_pi: torch.Tensor, min_q_new: torch.Tensor, mean: torch.Tensor, log_std: torch.Tensor,
                mean_reg: float, std_reg: float) -> torch.Tensor:
    """mean(log π - min Q) plus the mean and log-std regularisers."""
    return (log_pi - min_q_new).mean() + mean_reg * mean.pow(2).mean() + std_reg * log_std.pow(2).mean()


def supervision_loss(predicted: torch.Tensor, features: torch.Tensor) -> torch.Tensor:
    """Σ over features, mean over tasks, of the squared error of the belief read-out."""
    return ((predicted - features) ** 2).sum(dim=-1).mean()


# ----------------------------------------------------------------------------------------- update
def adam(params, lr: float) -> torch.optim.Adam:
    """Adam as oyster's, with torch's fused kernel (one pass over each parameter, not a dozen ops)."""
    return torch.optim.Adam(params, lr=lr, fused=True)


@dataclass
class Optimizers:
    policy: torch.optim.Adam
    qf: torch.optim.Adam
    vf: torch.optim.Adam
    context: torch.optim.Adam | None  # None when there is no z encoder (Modular PEARL's minimal variant)

    @classmethod
    def create(cls, agent: PEARLAgent, cfg: PEARLConfig) -> Optimizers:
        """Adam per network; the context optimiser also trains the belief read-out where there is one."""
        context = None
        if agent.encoder is not None:
            head = getattr(agent, "task_head", None)
            context = adam(list(agent.encoder.parameters()) + ([] if head is None else list(head.parameters())),
                           cfg.context_lr)
        return cls(adam(agent.policy.parameters(), cfg.policy_lr), adam(agent.qf.parameters(), cfg.qf_lr),
                   adam(agent.vf.parameters(), cfg.vf_lr), context)

    def _named(self) -> dict:
        return {name: getattr(self, name) for name in ("policy", "qf", "vf", "context") if getattr(self, name) is not None}

    def state_dict(self) -> dict:
        return {name: o.state_dict() for name, o in self._named().items()}

    def load_state_dict(self, state: dict) -> None:
        for name, o in self._named().items():
            o.load_state_dict(state[name])


def update(agent: PEARLAgent, opt: Optimizers, cfg: PEARLConfig, batch: dict[str, torch.Tensor],
           context: torch.Tensor, generator: torch.Generator, structures: torch.Tensor | None = None,
           task_features: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
    """One PEARL gradient step (oyster's ``_take_step``) on a meta-batch: batch fields (T, B, dim).

    ``structures`` is passed through to the networks: Modular PEARL's graph structures (T, edges),
    or a function of the sampled z (T, latent) giving them, called before any loss (Modular
    PEARL anneals each task's structure with the step's z); PEARL has none. ``task_features`` (T, F),
    given only with ``task_supervision_weight`` > 0, are the targets of the encoder's belief supervision.
    """
    tasks, b, _ = batch["obs"].shape
    flat = {k: v.reshape(tasks * b, -1) for k, v in batch.items()}
    device = batch["obs"].device
    with devices.autocast(cfg.precision, device):
        mu, var = agent.encode(context)
    mu, var = mu.float(), var.float()
    z = sample_z(mu, var, generator) if agent.use_ib else mu
    if callable(structures):
        structures = structures(z.detach())
    z_rows = z.repeat_interleave(b, dim=0)
    z_fixed = z_rows.detach()
    if cfg.encoder_gradient == "supervision":  # the Bellman loss stops at z: the encoder is a belief network
        z_rows = z_fixed
    with devices.autocast(cfg.precision, device):
        new_actions, mean, log_std, log_pi, _ = agent.pi(flat["obs"], z_fixed, structures, generator=generator)
        q_pred = agent.q(flat["obs"], flat["actions"], z_rows, structures)
        v_pred = agent.v(flat["obs"], z_fixed, structures)
        with torch.no_grad():
            target_v = agent.target_v(flat["next_obs"], z_rows, structures)

    # Q and encoder: Bellman loss (+ KL for the encoder), then step.
    kl = kl_to_unit_gaussian(mu, var) if agent.use_ib else mu.new_zeros(())
    qf_loss = bellman_loss(q_pred.float(), flat["rewards"], flat["terminals"], target_v.float(),
                           cfg.reward_scale, cfg.discount)
    opt.qf.zero_grad(set_to_none=True)
    if opt.context is not None:
        opt.context.zero_grad(set_to_none=True)
    encoder_loss = cfg.kl_lambda * kl + qf_loss
    if task_features is not None:
        encoder_loss = encoder_loss + cfg.task_supervision_weight * supervision_loss(agent.task_head(mu), task_features)
    encoder_loss.backward()
    opt.qf.step()
    if opt.context is not None:
        opt.context.step()

    # V and policy, against min Q of the fresh actions under the updated Q (input gradients only).
    with devices.autocast(cfg.precision, device):
        q_new = agent.q(flat["obs"], new_actions, z_fixed, structures, frozen=True)
    min_q_new = q_new.float().min(dim=0).values
    log_pi, mean, log_std = log_pi.float(), mean.float(), log_std.float()
    vf_loss = value_loss(v_pred.float(), min_q_new, log_pi)
    pi_loss = policy_loss(log_pi, min_q_new, mean, log_std, cfg.policy_mean_reg_weight, cfg.policy_std_reg_weight)
    opt.vf.zero_grad(set_to_none=True)
    opt.policy.zero_grad(set_to_none=True)
    (vf_loss + pi_loss).backward()
    opt.vf.step()
    opt.policy.step()
    with torch.no_grad():
        for target, source in zip(agent.target_vf.parameters(), agent.vf.parameters()):
            target.lerp_(source, cfg.soft_target_tau)
    return {"loss_qf": qf_loss.detach(), "loss_vf": vf_loss.detach(), "loss_policy": pi_loss.detach(),
            "loss_kl": kl.detach(), "latent_z_mean_abs": mu.detach().abs().mean(),
            "latent_z_var": var.detach().mean()}


# -------------------------------------------------------------------------------------- algorithm
class PEARL:
    """PEARL on one mtbench id: the object :mod:`baselines.runner` drives, one iteration at a time."""

    name = "pearl"

    def __init__(self, env_id: str, cfg: PEARLConfig, seed: int):
        self.env_id, self.cfg, self.seed = env_id, cfg, seed
        self.device = devices.resolve_config(cfg)  # first: a machine without the device fails before any work
        devices.set_fp32_matmul(self.device, cfg.allow_tf32)
        self.to_device = devices.HostToDevice(self.device)
        env_kwargs = env_options(cfg)
        probe = gym.make(env_id, **env_kwargs)
        self.dist = probe.unwrapped.task_distribution
        self.obs_dim = probe.observation_space.shape[0]
        self.act_dim = probe.action_space.shape[0]
        self.relabel_env = probe.unwrapped if cfg.relabel_tasks else None  # kept for its rewards, never stepped
        if self.relabel_env is None:
            probe.close()
        else:
            try:
                self.relabel_env.relabel_rewards(self.dist.train_tasks[:1], np.zeros((1, 1, self.obs_dim)),
                                                 np.zeros((1, 1, self.act_dim)), np.zeros((1, 1, self.obs_dim)))
            except NotImplementedError as error:
                raise ValueError(f"relabel_tasks={cfg.relabel_tasks} needs an id whose rewards can be relabelled; "
                                 f"{env_id} cannot: {error}") from None
            if cfg.relabel_types == "any" and len(self.dist.train_types) < 2:
                raise ValueError(f"relabel_types='any' relabels tasks across types, and {env_id} trains on one type "
                                 f"{self.dist.train_types}; use relabel_types='same'")
        self.train_tasks, self.test_tasks = self.dist.train_tasks, self.dist.test_tasks
        evaluated = cfg.num_eval_tasks or len(self.test_tasks)
        self.eval_test_tasks = self.test_tasks[:evaluated]
        self.eval_train_tasks = self.train_tasks[:len(self.eval_test_tasks)]
        make_vec = dict(max_episode_steps=cfg.max_path_length, **env_kwargs)
        self.collect_vec = gym.make_vec(env_id, num_envs=cfg.num_tasks_sample, **make_vec)
        self.wide_vec = gym.make_vec(env_id, num_envs=max(cfg.num_tasks_sample, 16), **make_vec)

        self.rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(7,)))
        self.torch_gen = devices.generator(self.device, _seed_of(seed, 8))
        # Initialised on the host from a CPU generator, then moved: a seed gives the same initial
        # weights on every device.
        self.agent, self.opt = self.make_agent(torch.Generator().manual_seed(seed))
        n = len(self.train_tasks)
        self.replay = MultiTaskReplayBuffer(n, self.obs_dim, self.act_dim, cfg.replay_buffer_size)
        self.enc_replay = MultiTaskReplayBuffer(n, self.obs_dim, self.act_dim, cfg.replay_buffer_size)
        self.env_steps = 0
        self.grad_steps = 0

    def make_agent(self, generator: torch.Generator) -> tuple[PEARLAgent, Optimizers]:
        """The networks, initialised from ``generator`` (CPU) and moved to the device, and their optimisers there."""
        agent = PEARLAgent(self.obs_dim, self.act_dim, self.cfg, generator)
        if self.cfg.task_supervision_weight > 0:
            agent.add_task_head(self.dist.num_task_features, generator)
        agent.to(self.device)
        return agent, Optimizers.create(agent, self.cfg)

    # The sampler's agent interface: a code is z, a tensor on the device.
    @property
    def prior_actions(self) -> str:
        """What acts in prior-z trajectories ('policy' or 'uniform'; ``PEARLConfig.prior_actions``)."""
        return self.cfg.prior_actions

    @property
    def prior_action_hold(self) -> int:
        """Steps each uniform prior-trajectory action is held (``PEARLConfig.prior_action_hold``)."""
        return self.cfg.prior_action_hold

    def prior_codes(self, n: int) -> torch.Tensor:
        shape = (n, self.cfg.latent_size)
        mu, var = torch.zeros(shape, device=self.device), torch.ones(shape, device=self.device)
        return sample_z(mu, var, self.torch_gen) if self.cfg.use_information_bottleneck else mu

    @torch.no_grad()
    def posterior_codes(self, contexts: list[dict[str, np.ndarray]], previous: torch.Tensor | None = None) -> torch.Tensor:
        """z ~ q(z|c) for each context (a dict of transition arrays); ``previous`` codes are not needed.

        Contexts of equal length are encoded in one pass.
        """
        out: list = [None] * len(contexts)
        for group in same_length_groups(contexts):
            rows = encoder_input(self.to_device(stacked(contexts, group)), self.cfg.use_next_obs_in_context)
            mu, var = self.agent.encode(rows)
            z = sample_z(mu, var, self.torch_gen) if self.cfg.use_information_bottleneck else mu
            for i, row in zip(group, z):
                out[i] = row
        return torch.stack(out)

    @torch.no_grad()
    def act(self, obs: np.ndarray, codes: torch.Tensor, deterministic: bool, structures=None) -> np.ndarray:
        """Actions of every sub-env, for observations on the host and codes on the device."""
        obs = self.to_device({"obs": np.asarray(obs, np.float32)})["obs"]
        action = self.agent.pi(obs, codes, structures, deterministic=deterministic, generator=self.torch_gen)[0]
        return action.cpu().numpy().astype(np.float64)  # the env steps on the host

    # Collection.
    def _vec_seed(self) -> int:
        return int(self.rng.integers(2**31))

    def _context_for(self, task_index: int) -> dict[str, np.ndarray]:
        batch = self.enc_replay.sample([task_index], self.cfg.embedding_batch_size, self.rng)
        return {name: values[0] for name, values in batch.items()}

    def _collect(self, vec, indices: list[int], num_steps: int, posterior: bool, add_to_enc: bool) -> None:
        if num_steps <= 0:
            return
        tasks = [self.train_tasks[i] for i in indices]
        per_task = sampler.collect(vec, self, tasks, num_steps, self._vec_seed(), posterior=posterior,
                                   context_for=lambda i: self._context_for(indices[i]))
        for index, trajs in zip(indices, per_task):
            for t in trajs:
                self.replay[index].add(t["obs"], t["actions"], t["rewards"], t["next_obs"], t["terminals"])
                if add_to_enc:
                    self.enc_replay[index].add(t["obs"], t["actions"], t["rewards"], t["next_obs"], t["terminals"])
                self.env_steps += len(t["obs"])

    def initial_collection(self) -> None:
        """num_initial_steps per train task with z from the prior, into both buffers (oyster's iteration 0)."""
        width = self.wide_vec.num_envs
        indices = list(range(len(self.train_tasks)))
        for start in range(0, len(indices), width):
            self._collect(self.wide_vec, indices[start:start + width], self.cfg.num_initial_steps, False, True)

    def collect_iteration(self) -> None:
        cfg = self.cfg
        indices = [int(i) for i in self.rng.integers(0, len(self.train_tasks), cfg.num_tasks_sample)]
        # A task drawn twice is collected twice, one after the other, as oyster's loop would.
        rounds: list[list[int]] = []
        for index in indices:
            for r in rounds:
                if index not in r:
                    r.append(index)
                    break
            else:
                rounds.append([index])
        for batch in rounds:
            for index in batch:
                self.enc_replay[index].clear()
            self._collect(self.collect_vec, batch, cfg.num_steps_prior, False, True)
            self._collect(self.collect_vec, batch, cfg.num_steps_posterior, True, True)
            self._collect(self.collect_vec, batch, cfg.num_extra_rl_steps_posterior, True, False)

    # Training.
    def train_steps(self, n: int) -> dict[str, float]:
        sums: dict[str, torch.Tensor] = {}
        for _ in range(n):
            for key, value in self.gradient_step().items():
                sums[key] = sums.get(key, 0.0) + value
            self.grad_steps += 1
        # The losses stay on the device through the iteration, then come to the host in one copy.
        totals = torch.stack(list(sums.values())).tolist() if sums else []
        means = {key: total / n for key, total in zip(sums, totals)}
        bad = [key for key, value in means.items() if not math.isfinite(value)]
        if bad:
            raise FloatingPointError(f"non-finite {bad} at gradient step {self.grad_steps}: {means}")
        return means

    def gradient_step(self) -> dict[str, torch.Tensor]:
        """Draw a meta-batch of train tasks, gather what its step reads on the host, move it in one copy, step."""
        indices = [int(i) for i in self.rng.integers(0, len(self.train_tasks), self.cfg.meta_batch)]
        return self.train_step(indices, self.to_device(self.step_inputs(indices)))

    def step_inputs(self, indices: list[int]) -> dict:
        """What a gradient step on the tasks ``indices`` reads, as host arrays: the RL batch and the
        encoder's context (drawn from ``self.rng`` in that order), and the belief supervision's targets."""
        inputs = {"batch": self.replay.sample(indices, self.cfg.batch_size, self.rng),
                  "context": self.sample_context(indices)}
        tasks = [self.train_tasks[i] for i in indices]
        if self.cfg.relabel_tasks:
            tasks = self.relabel(tasks, inputs)
        if self.cfg.task_supervision_weight > 0:
            inputs["task_features"] = np.stack([self.dist.task_features(t) for t in tasks])
        return inputs

    def relabel(self, tasks: list, inputs: dict) -> list:
        """Relabel the last ``relabel_tasks`` entries of a meta-batch in place (``PEARLConfig.relabel_tasks``):
        each to a new task of its type (``relabel_types='same'``) or of a type drawn uniformly ('any'), drawn after
        the batch and context from ``self.rng``; returns the step's tasks."""
        k = self.cfg.relabel_tasks
        types = self.dist.train_types
        drawn = self.dist.sample(k * len(types), seed=self.rng)  # round-robin over the types: k of each
        if self.cfg.relabel_types == "same":
            slots = [types.index(t.type) for t in tasks[-k:]]
        else:
            slots = self.rng.integers(0, len(types), k).tolist()
        new = [drawn[j * len(types) + slot] for j, slot in enumerate(slots)]
        for part in (inputs["batch"], inputs["context"]):
            rewards = self.relabel_env.relabel_rewards(new, part["obs"][-k:], part["actions"][-k:], part["next_obs"][-k:])
            part["rewards"][-k:] = rewards[..., None]
        return tasks[:-k] + new

    def sample_context(self, indices: list[int]) -> dict[str, np.ndarray]:
        """The encoder's context for a meta-batch: embedding_batch_size transitions per task."""
        return self.enc_replay.sample(indices, self.cfg.embedding_batch_size, self.rng)

    def train_step(self, indices: list[int], inputs: dict) -> dict[str, torch.Tensor]:
        """One gradient step on the meta-batch of train tasks ``indices``, given :meth:`step_inputs` on the device."""
        rows = encoder_input(inputs["context"], self.cfg.use_next_obs_in_context)
        return update(self.agent, self.opt, self.cfg, inputs["batch"], rows, self.torch_gen,
                      task_features=inputs.get("task_features"))

    def iteration(self, it: int) -> dict[str, float]:
        """Collect (the initial pool first, at iteration 0) and train; returns timings and mean losses."""
        t0 = time.perf_counter()
        torch.set_num_threads(1)
        if it == 0:
            self.initial_collection()
        self.collect_iteration()
        t1 = time.perf_counter()
        torch.set_num_threads(self.cfg.num_threads)
        losses = self.train_steps(self.cfg.num_train_steps_per_itr)
        t2 = time.perf_counter()
        return {"time_collect_s": t1 - t0, "time_train_s": t2 - t1, **losses}

    # Evaluation.
    def evaluate(self, iteration: int, keep_episodes: bool = False) -> list[dict]:
        """The meta-test protocol on every test task and as many train tasks: one record per task.

        Its randomness comes from (seed, iteration) alone, so evaluating more or less often
        never changes what training does. With ``keep_episodes`` the records of the kept test tasks
        (``episodes.kept_tasks``) also hold ``"episodes"``: their ``episodes.jsonl`` line, which the
        runner moves there; keeping draws no random numbers, so the returns are the same.
        """
        cfg = self.cfg
        torch.set_num_threads(1)
        train_rng, train_gen = self.rng, self.torch_gen
        seq = np.random.SeedSequence(self.seed, spawn_key=(9, iteration))
        self.rng = np.random.default_rng(seq)
        self.torch_gen = devices.generator(self.device, int(seq.generate_state(1)[0]))
        try:
            return self._evaluate(cfg, iteration if keep_episodes else None)
        finally:
            self.rng, self.torch_gen = train_rng, train_gen
            torch.set_num_threads(cfg.num_threads)

    def _evaluate(self, cfg: PEARLConfig, keep_at: int | None) -> list[dict]:
        """The records; ``keep_at`` (the iteration) asks for the kept test tasks' first runs, whole."""
        episodes = cfg.num_steps_per_eval // cfg.max_path_length
        kept = set(mtbench.episodes.kept_tasks(self.eval_test_tasks, self.dist.test_types, cfg.keep_episodes_per_type)
                   if keep_at is not None else [])
        records = []
        for split, tasks in (("train", self.eval_train_tasks), ("test", self.eval_test_tasks)):
            runs: list[list[list[float]]] = [[] for _ in tasks]
            successes: list[list[bool]] = [[] for _ in tasks]
            codes: list[list[torch.Tensor]] = [[] for _ in tasks]
            whole: dict[int, dict] = {}
            width = self.wide_vec.num_envs
            for repeat in range(cfg.num_evals):
                for start in range(0, len(tasks), width):
                    chunk = list(tasks[start:start + width])
                    keep = [j for j, task in enumerate(chunk) if split == "test" and repeat == 0 and task in kept]
                    returns = sampler.evaluate(self.wide_vec, self, chunk, episodes, cfg.num_exp_traj_eval,
                                               self._vec_seed(), deterministic=cfg.eval_deterministic, keep=keep)
                    for j, (r, success, code, run) in enumerate(returns):
                        runs[start + j].append(r)
                        codes[start + j].append(code)
                        if success is not None:
                            successes[start + j].append(success)
                        if run is not None:
                            whole[start + j] = run
            for n, (task, task_runs, task_successes, task_codes) in enumerate(zip(tasks, runs, successes, codes)):
                curve = np.mean(np.array(task_runs), axis=0)
                record = {"split": split, "task_index": task.index, "task_type": task.type,
                          "episode_returns": [float(x) for x in curve], "final_return": float(curve[-1]),
                          **self.code_record(task_codes)}
                if task_successes:  # the fraction of runs whose last episode ended in success
                    record["success"] = float(np.mean(task_successes))
                if n in whole:
                    record["episodes"] = mtbench.episodes.line(
                        task, whole[n]["pose_fields"], whole[n]["marks"], whole[n]["episodes"], policy="agent",
                        iteration=keep_at, evaluation_run=0)
                records.append(record)
        return records

    def code_record(self, codes: list[torch.Tensor]) -> dict:
        """What eval.jsonl keeps of a task's final codes (one per run): nothing for PEARL."""
        return {}

    # Checkpoints.
    def state_dict(self) -> dict:
        """The whole state; the runner saves its tensors on the host, so any device can load it."""
        return {"agent": self.agent.state_dict(), "optimizers": self.opt.state_dict(),
                "replay": self.replay.state_dict(), "enc_replay": self.enc_replay.state_dict(),
                "rng": self.rng.bit_generator.state, "torch_gen": self.torch_gen.get_state(),
                "torch_gen_device": self.torch_gen.device.type,
                "env_steps": self.env_steps, "grad_steps": self.grad_steps}

    def load_state_dict(self, state: dict) -> None:
        """Restore a checkpoint made on any device: host tensors are copied onto this run's device by
        ``load_state_dict`` (optimiser state included); a generator saved on another kind of device
        is reseeded from (seed, gradient steps) instead (:func:`devices.restore_generator`)."""
        self.agent.load_state_dict(state["agent"])
        self.opt.load_state_dict(state["optimizers"])
        self.replay.load_state_dict(state["replay"])
        self.enc_replay.load_state_dict(state["enc_replay"])
        self.rng.bit_generator.state = state["rng"]
        self.env_steps, self.grad_steps = int(state["env_steps"]), int(state["grad_steps"])
        # Checkpoints from before devices existed were all made on the CPU.
        devices.restore_generator(self.torch_gen, state["torch_gen"], state.get("torch_gen_device", "cpu"),
                                  reseed=_seed_of(self.seed, 11, self.grad_steps))

    def close(self) -> None:
        self.collect_vec.close()
        self.wide_vec.close()
        if self.relabel_env is not None:
            self.relabel_env.close()


STAT_NAMES = ("loss_qf", "loss_vf", "loss_policy", "loss_kl", "latent_z_mean_abs", "latent_z_var")
plugin = AgentPlugin("pearl", PEARL, make_config, PEARLConfig, STAT_NAMES)

