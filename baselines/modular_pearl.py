"""Modular PEARL (``modular_meta_rl.txt``, section 3, Algorithms 1-3): PEARL plus a discrete task code.

A task is encoded by PEARL's continuous z *and* a graph structure G: an edge type for every edge
of a complete graph with self-loops on ``num_nodes`` nodes (N² edges, ``num_edge_types`` types,
so types^(N²) structures: 2 for the paper's Ant setting of 1 node and 2 types, 16 for its
Wheel-Dir-Goal setting of 2 nodes and 2 types). Everything else is PEARL's (:mod:`baselines.pearl`):
config, buffers, sampler, collection, the SAC update (``pearl.update``, given the structures),
evaluation protocol, checkpoints and run folders. What this module adds, piece by piece:

- **Graph-conditioned networks** (``networks.GraphEnsemble``) for the policy, twin Q, V and target
  V: input layer, ``num_graph_layers`` graph convolutions with per-edge-type weights, mean pooling
  over nodes, output layer; with 2 graph layers this is the depth of PEARL's 4-layer MLPs. Nodes
  have ``node_size`` units (default ``net_size // num_nodes``, so a layer costs what a PEARL layer
  costs). Every network takes one structure per task of a batch, so a meta-batch's tasks (or a
  vector env's sub-envs) with different structures run in one pass.
- **Task graph encoder** p(G|c) (``networks.GraphEncoder``): PEARL's context-encoder MLP emitting a
  categorical over edge types per edge per transition; the posterior is their normalised product.
- **Sim-Anneal** (Algorithm 3, :func:`anneal_step`): redraw one uniformly chosen edge's type from
  p(G|c); accept if the critic loss on the context does not get worse, else with probability
  exp((L_current − L_proposed)/τ). The critic loss is PEARL's Bellman loss of the twin Q against
  the target V, both under the structure, on the context's transitions with the task's z. The
  current and proposed structures of all tasks are evaluated in one batched pass (skipping the
  tasks whose redrawn type is the edge's own, which change nothing whatever is accepted).
- **Meta-training** (Algorithm 1): a persistent structure per train task (uniform at the start)
  and a persistent training temperature. In every gradient step each meta-batch task first takes
  one annealing step on its persistent structure at τ_train, with the z sampled for that step;
  then PEARL's losses run on (z, G); then the graph encoder takes a step on
  cross-entropy(p(G|c), G) + ``graph_kl_weight`` · KL(p(G|c) || uniform), summed over tasks. Each
  rollout that uses the posterior draws G ~ p(G|c) and anneals it with a full chain before the
  rollout; prior rollouts (PEARL's z from the prior) use a structure drawn uniformly, the
  posterior of an empty context.
- **Meta-testing** (Algorithm 2): each test task starts from a uniformly drawn structure (p(G|c)
  of the empty context) and, once the exploration episodes are in, anneals it onward with a full
  chain before every episode; no gradient updates.
- **Minimal variant** (``latent=False``): no z, no z encoder, no KL; the structure alone
  represents the task (the paper's Figure 2 experiment).

**Temperatures from acceptance rates.** As the paper, temperatures are configured by the rate at
which *worse* proposals are accepted: ``accept_rate_start`` (0.3) and ``accept_rate_end`` (0.0003,
the paper's Wheel-Dir-Goal values). A rate r maps to the τ that solves mean(exp(−Δ/τ)) = r over
the loss increases Δ > 0 of the most recent ``anneal_history`` worse proposals seen in training
(solved by bisection on log τ): the temperature at which a worse proposal of the kind currently
seen is accepted with probability r on average. Because the map follows the losses, a rate means
the same thing early in training, when Bellman losses are small, and late, when they are large.
The training temperature's target rate decays geometrically from the start to the end rate, by
``accept_rate_decay`` per iteration (the paper's τ_train ← τ_train · τ_decay, in rate terms; by
default the factor that reaches the end rate at the last iteration), re-mapped to τ every
iteration. The chains before rollouts run ``anneal_chain_steps`` steps with rates decaying
geometrically from start to end. Before training has seen a worse proposal (the first collection
and the first gradient step) there is no scale yet: chains are skipped and that step is greedy.

Deliberate choices where the paper is silent, each a config field: the node count and edge types
per family (``MODULAR_OVERRIDES``: 2 nodes for the Wheel family as the paper, else 1); every node
starts from the same input-layer features (which makes node relabelling a symmetry, see
``GraphEnsemble``); ``graph_kl_weight`` 1.0, with which the encoder's optimum against a fixed
target structure puts about 0.78 on that structure's type per edge with 2 types, keeping
proposals random; ``graph_lr`` 3e-4 as every PEARL learning rate; a task drawn twice into one
meta-batch anneals once (its first occurrence) and both use the result. Proposals are not
Metropolis-Hastings corrected for the non-uniform proposal distribution (Algorithm 3 is not).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch

from baselines import devices, pearl
from baselines.networks import GraphEncoder, GraphEnsemble, tanh_gaussian
from baselines.pearl import PEARL, PEARLConfig, adam, context_encoder, encoder_input, encoder_input_size
from baselines.runner import AgentPlugin


@dataclass
class ModularPEARLConfig(PEARLConfig):
    """PEARL's config plus the graph structure, the graph encoder and the annealing schedule."""

    latent: bool = True
    """Keep PEARL's continuous z; False is the minimal variant (the structure alone encodes the task)."""
    num_nodes: int = 1
    """Nodes of the complete task graph (with self-loops): num_nodes² edges."""
    num_edge_types: int = 2
    """Edge types: each edge type has its own graph-convolution weights."""
    node_size: int = 0
    """Units per node; 0 means net_size // num_nodes (the cost of a PEARL layer)."""
    num_graph_layers: int = 2
    """Graph convolutions between the input and output layers (2 matches PEARL's depth)."""
    graph_lr: float = 3e-4
    """Learning rate of the graph encoder p(G|c)."""
    graph_kl_weight: float = 1.0
    """γ: weight of KL(p(G|c) || uniform) in the graph encoder's loss."""
    accept_rate_start: float = 0.3
    """Acceptance rate of worse proposals at the start of training and of every annealing chain."""
    accept_rate_end: float = 3e-4
    """Acceptance rate of worse proposals at the end of training and of every annealing chain."""
    accept_rate_decay: float = 0.0
    """Per-iteration factor of the training rate (floored at accept_rate_end); 0 is resolved when the
    config is made to reach accept_rate_end at the last iteration (and then kept when a run is extended)."""
    anneal_chain_steps: int = 16
    """Annealing steps of the chain run before each posterior rollout (train and test)."""
    anneal_history: int = 1024
    """Recent worse-proposal loss increases that map acceptance rates to temperatures."""

    def __post_init__(self):
        if self.encoder_gradient != "critic":
            raise ValueError(f"encoder_gradient is PEARL's (with its belief supervision, which Modular PEARL does not "
                             f"implement); Modular PEARL's encoder learns from the critic, got {self.encoder_gradient!r}")
        super().__post_init__()
        if self.relabel_tasks != 0:
            raise ValueError(f"relabel_tasks is PEARL's; Modular PEARL's structures belong to train tasks, so a "
                             f"relabelled task has none to anneal, got {self.relabel_tasks}")
        if self.task_supervision_weight != 0:
            raise ValueError(f"task_supervision_weight is PEARL's belief supervision; Modular PEARL does not "
                             f"implement it, got {self.task_supervision_weight}")
        for name in ("num_nodes", "num_edge_types", "num_graph_layers", "anneal_chain_steps", "anneal_history"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} must be a positive int, got {value!r}")
        if self.num_edge_types < 2:
            raise ValueError(f"num_edge_types must be at least 2 (one type cannot encode anything), got {self.num_edge_types}")
        if isinstance(self.node_size, bool) or not isinstance(self.node_size, int) or self.node_size < 0:
            raise ValueError(f"node_size must be a non-negative int (0: net_size // num_nodes), got {self.node_size!r}")
        if not 0.0 < self.accept_rate_end <= self.accept_rate_start < 1.0:
            raise ValueError(f"need 0 < accept_rate_end <= accept_rate_start < 1, got {self.accept_rate_end} "
                             f"and {self.accept_rate_start}")
        if self.accept_rate_decay == 0.0:
            steps = max(1, self.num_iterations - 1)
            self.accept_rate_decay = (self.accept_rate_end / self.accept_rate_start) ** (1.0 / steps)
        if not 0.0 < self.accept_rate_decay <= 1.0:
            raise ValueError(f"accept_rate_decay must be in (0, 1] (or 0: automatic), got {self.accept_rate_decay}")
        if self.graph_kl_weight < 0:
            raise ValueError(f"graph_kl_weight must be >= 0, got {self.graph_kl_weight}")

    @property
    def num_edges(self) -> int:
        return self.num_nodes ** 2


# The paper's settings: 2 nodes and 2 edge types on Wheel-Dir-Goal (16 structures); 1 node and 2
# edge types (2 structures) on Ant-Forward-Backward and anything else.
MODULAR_OVERRIDES: dict[str, dict] = {
    "mtbench/WheelDir-v0": dict(num_nodes=2),
    "mtbench/WheelGoal-v0": dict(num_nodes=2),
    "mtbench/WheelDirGoal-v0": dict(num_nodes=2),
}


def make_config(env_id: str, preset: str = "paper", overrides: dict[str, str] | None = None) -> ModularPEARLConfig:
    """As :func:`baselines.pearl.make_config`, with Modular PEARL's fields and per-family defaults."""
    return pearl.make_config(env_id, preset, overrides, config_cls=ModularPEARLConfig, extra_overrides=MODULAR_OVERRIDES)


# ------------------------------------------------------------------------------------------ agent
class ModularPEARLAgent(torch.nn.Module):
    """q(z|c) (absent in the minimal variant), p(G|c), and the (z, G)-conditioned policy, twin Q, V, target V.

    The same methods as :class:`baselines.pearl.PEARLAgent`; ``structures`` is (T, edges) long, one
    structure per task, and the flat rows are T groups of equal size.
    """

    def __init__(self, obs_dim: int, act_dim: int, cfg: ModularPEARLConfig, generator: torch.Generator):
        super().__init__()
        latent = cfg.latent_size if cfg.latent else 0
        context_size = encoder_input_size(obs_dim, act_dim, cfg)
        encoder_hidden = (cfg.encoder_size,) * 3
        self.encoder = context_encoder(context_size, encoder_hidden, latent, cfg, generator) if cfg.latent else None
        self.graph_encoder = GraphEncoder(context_size, encoder_hidden, cfg.num_edges, cfg.num_edge_types, generator)
        graph = dict(node_size=cfg.node_size or max(1, cfg.net_size // cfg.num_nodes), num_nodes=cfg.num_nodes,
                     num_edge_types=cfg.num_edge_types, num_layers=cfg.num_graph_layers, generator=generator)
        self.policy = GraphEnsemble(1, obs_dim + latent, output_size=2 * act_dim, **graph)
        self.qf = GraphEnsemble(2, obs_dim + act_dim + latent, output_size=1, **graph)
        self.vf = GraphEnsemble(1, obs_dim + latent, output_size=1, **graph)
        self.target_vf = GraphEnsemble(1, obs_dim + latent, output_size=1, **graph)
        self.target_vf.load_state_dict(self.vf.state_dict())
        self.latent_size, self.act_dim = latent, act_dim
        self.use_ib = cfg.use_information_bottleneck and cfg.latent
        self.weighted_mean = cfg.mean_without_bottleneck == "precision"

    def encode(self, context: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(mu, var) of q(z|c) as PEARL's; (T, 0) tensors in the minimal variant."""
        if self.encoder is None:
            empty = context.new_zeros(context.shape[0], 0)
            return empty, empty
        return self.encoder.posterior(context, self.use_ib, weighted=self.weighted_mean)

    @staticmethod
    def _groups(x: torch.Tensor, structures: torch.Tensor) -> torch.Tensor:
        return x.reshape(structures.shape[0], -1, x.shape[-1])

    def pi(self, obs, z, structures, deterministic=False, generator=None):
        x = self._groups(torch.cat([obs, z], dim=1), structures)
        out = self.policy(x, structures)[0].reshape(len(obs), -1)
        return tanh_gaussian(out, self.act_dim, deterministic, generator)

    def q(self, obs, actions, z, structures, frozen=False):
        x = self._groups(torch.cat([obs, actions, z], dim=1), structures)
        return self.qf(x, structures, params=self.qf.frozen_params() if frozen else None).reshape(2, len(obs), 1)

    def v(self, obs, z, structures):
        return self.vf(self._groups(torch.cat([obs, z], dim=1), structures), structures).reshape(len(obs), 1)

    def target_v(self, obs, z, structures):
        return self.target_vf(self._groups(torch.cat([obs, z], dim=1), structures), structures).reshape(len(obs), 1)


# ------------------------------------------------------------------------------------- annealing
def critic_losses(agent: ModularPEARLAgent, cfg: ModularPEARLConfig, context: dict[str, torch.Tensor],
                  z: torch.Tensor, structures: torch.Tensor, rows: torch.Tensor | None = None) -> torch.Tensor:
    """L_critic(c, z, G) for S candidate structures of each of T tasks in one pass: (S, T).

    ``context`` fields (T, n, dim), ``z`` (T, latent), ``structures`` (S, T, edges); with ``rows``,
    only those tasks' context and z (structures then (S, len(rows), edges)). The loss is PEARL's
    Bellman loss (summed over the twin Q heads, mean over the context's transitions).
    """
    if rows is not None:
        context, z = {k: v[rows] for k, v in context.items()}, z[rows]
    s, t, _ = structures.shape
    n = context["obs"].shape[1]
    flat = {k: v.reshape(1, t * n, -1).expand(s, -1, -1).reshape(s * t * n, -1) for k, v in context.items()}
    z_rows = z.repeat_interleave(n, dim=0).repeat(s, 1)
    g = structures.reshape(s * t, -1)
    with torch.no_grad(), devices.autocast(cfg.precision, structures.device):
        q = agent.q(flat["obs"], flat["actions"], z_rows, g).float()
        v_next = agent.target_v(flat["next_obs"], z_rows, g).float()
    target = flat["rewards"] * cfg.reward_scale + (1.0 - flat["terminals"]) * cfg.discount * v_next
    return ((q - target) ** 2).reshape(2, s, t, n).mean(dim=3).sum(dim=0)


@dataclass
class AnnealStats:
    proposals: int = 0  # proposals that changed the structure
    improving: int = 0  # ... of which did not make the loss worse (always accepted)
    worse: int = 0
    worse_accepted: int = 0

    def add(self, other: AnnealStats) -> None:
        for name in ("proposals", "improving", "worse", "worse_accepted"):
            setattr(self, name, getattr(self, name) + getattr(other, name))


def anneal_step(loss: Callable[[torch.Tensor, torch.Tensor], torch.Tensor], current: torch.Tensor, log_p: torch.Tensor,
                tau: float, generator: torch.Generator) -> tuple[torch.Tensor, torch.Tensor, AnnealStats]:
    """One Sim-Anneal step (Algorithm 3) for each of T tasks at once.

    ``loss(structures, rows)`` maps structures (2, R, edges) of the tasks ``rows`` (R indices into
    the T) to losses (2, R) in one pass (:func:`critic_losses`); ``current`` (T, edges) long;
    ``log_p`` (T, edges, types) the proposal distribution p(G|c); ``tau`` >= 0 (0: accept only
    proposals that do not make the loss worse). A proposal that redraws an edge's own type leaves
    the structure as it is whatever the acceptance, so only the tasks whose proposal changes it are
    evaluated. Returns the new structures, the loss increases of the worse proposals (on the host), and counts.
    """
    t, edges = current.shape
    device = current.device
    rows = torch.arange(t, device=device)
    edge = torch.randint(edges, (t,), generator=generator, device=device)
    new_type = torch.multinomial(log_p[rows, edge].detach().float().exp(), 1, generator=generator)[:, 0]
    proposed = current.clone()
    proposed[rows, edge] = new_type
    u = torch.rand(t, generator=generator, device=device)
    changed = new_type != current[rows, edge]
    delta = torch.zeros(t, device=device)
    moved = changed.nonzero()[:, 0]
    if len(moved):
        losses = loss(torch.stack([current[moved], proposed[moved]]), moved)
        delta[moved] = losses[1] - losses[0]  # L_proposed - L_current
    worse = delta > 0
    accept_worse = u < torch.exp(-delta / tau) if tau > 0 else torch.zeros(t, dtype=torch.bool, device=device)
    accept = ~worse | accept_worse
    # The counts and the loss increases (which set the temperatures) go to the host in one copy.
    host = torch.stack([delta, changed.float(), worse.float(), accept_worse.float()]).cpu()
    changed_h, worse_h = host[1] > 0, (host[1] > 0) & (host[2] > 0)
    stats = AnnealStats(proposals=int(changed_h.sum()), improving=int((changed_h & ~worse_h).sum()),
                        worse=int(worse_h.sum()), worse_accepted=int((worse_h & (host[3] > 0)).sum()))
    return torch.where(accept[:, None], proposed, current), host[0][worse_h], stats


def temperature_for_rate(rate: float, increases: np.ndarray) -> float | None:
    """The τ with mean(exp(−Δ/τ)) = rate over loss increases Δ > 0 (None without any Δ yet)."""
    if len(increases) == 0:
        return None
    d = np.asarray(increases, np.float64)
    lo, hi = math.log(d.min() * 1e-6 + 1e-30), math.log(d.max() * 1e6 + 1e-30)
    for _ in range(60):  # mean(exp(-Δ/τ)) increases with τ
        mid = 0.5 * (lo + hi)
        if np.mean(np.exp(-d / math.exp(mid))) < rate:
            lo = mid
        else:
            hi = mid
    return math.exp(0.5 * (lo + hi))


def geometric(start: float, end: float, steps: int) -> list[float]:
    """``steps`` values from start to end, evenly spaced in log."""
    if steps == 1:
        return [start]
    return [start * (end / start) ** (i / (steps - 1)) for i in range(steps)]


def structure_type_mutual_information(types: list[str], structures: np.ndarray) -> float:
    """I(type; structure) in nats over tasks, from the empirical joint distribution."""
    keys = [tuple(s) for s in np.asarray(structures).tolist()]
    n = len(keys)
    joint: dict[tuple, int] = {}
    for t, k in zip(types, keys):
        joint[(t, k)] = joint.get((t, k), 0) + 1
    p_type = {t: types.count(t) / n for t in set(types)}
    p_struct = {k: keys.count(k) / n for k in set(keys)}
    return float(sum(c / n * math.log((c / n) / (p_type[t] * p_struct[k])) for (t, k), c in joint.items()))


def chance_mutual_information(types: list[str], structures: np.ndarray, permutations: int = 32, seed: int = 0) -> float:
    """The mean of :func:`structure_type_mutual_information` over random reassignments of the types
    to the tasks: what the plug-in estimate reads when structures say nothing about types.

    With 150 tasks and up to 16 structures that is about 0.05 nats, not 0, so an estimate has to
    be read against it.
    """
    rng = np.random.default_rng(seed)
    return float(np.mean([structure_type_mutual_information(list(rng.permutation(types)), structures)
                          for _ in range(permutations)]))


# -------------------------------------------------------------------------------------- algorithm
class ModularPEARL(PEARL):
    """PEARL's algorithm with graph-structured task codes; a code row is [z, structure as floats]."""

    name = "modular-pearl"

    def __init__(self, env_id: str, cfg: ModularPEARLConfig, seed: int):
        super().__init__(env_id, cfg, seed)
        # Drawn on the host, as the initial weights are, so a seed starts every device from the same structures.
        struct_gen = torch.Generator().manual_seed(pearl._seed_of(seed, 10))
        self.structures = torch.randint(cfg.num_edge_types, (len(self.train_tasks), cfg.num_edges),
                                        generator=struct_gen).to(self.device)
        self.increases = np.zeros(0)  # the recent worse-proposal loss increases (newest last)
        self.tau_train: float | None = None
        self.target_rate = cfg.accept_rate_start
        self._stats = AnnealStats()
        self._chain_taus: list[float] | None = None

    def make_agent(self, generator: torch.Generator):
        agent = ModularPEARLAgent(self.obs_dim, self.act_dim, self.cfg, generator).to(self.device)
        self.graph_opt = adam(agent.graph_encoder.parameters(), self.cfg.graph_lr)
        return agent, pearl.Optimizers.create(agent, self.cfg)

    # Codes: [z (latent_size, or nothing), structure (edges, as floats)].
    def _split(self, codes: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        latent = self.agent.latent_size
        return codes[:, :latent], codes[:, latent:].round().long()

    def _join(self, z: torch.Tensor, structures: torch.Tensor) -> torch.Tensor:
        return torch.cat([z, structures.float()], dim=1)

    def prior_codes(self, n: int) -> torch.Tensor:
        z = super().prior_codes(n)[:, :self.agent.latent_size]
        return self._join(z, torch.randint(self.cfg.num_edge_types, (n, self.cfg.num_edges), generator=self.torch_gen,
                                           device=self.device))

    @torch.no_grad()
    def posterior_codes(self, contexts: list[dict[str, np.ndarray]], previous: torch.Tensor | None = None) -> torch.Tensor:
        """z ~ q(z|c) and G annealed with a full chain from ``previous``'s structure, or from G ~ p(G|c).

        Contexts of equal length are encoded and annealed together, in one batched pass per step.
        """
        out: list = [None] * len(contexts)
        for group in pearl.same_length_groups(contexts):
            ctx = self.to_device(pearl.stacked(contexts, group))
            rows = encoder_input(ctx, self.cfg.use_next_obs_in_context)
            mu, var = self.agent.encode(rows)
            z = pearl.sample_z(mu, var, self.torch_gen) if self.agent.use_ib else mu
            log_p = self.agent.graph_encoder(rows)
            if previous is None:
                g = torch.multinomial(log_p.exp().reshape(-1, self.cfg.num_edge_types), 1,
                                      generator=self.torch_gen).reshape(len(group), -1)
            else:
                g = self._split(previous[group])[1]
            for tau in self.chain_temperatures():
                g, _, _ = anneal_step(lambda s, rows, ctx=ctx, z=z: critic_losses(self.agent, self.cfg, ctx, z, s, rows),
                                      g, log_p, tau, self.torch_gen)
            for i, code in zip(group, self._join(z, g)):
                out[i] = code
        return torch.stack(out)

    def act(self, obs: np.ndarray, codes: torch.Tensor, deterministic: bool) -> np.ndarray:
        z, g = self._split(codes)
        return super().act(obs, z, deterministic, structures=g)

    def chain_temperatures(self) -> list[float]:
        """The chain's temperatures (rates accept_rate_start -> accept_rate_end); none before any Δ is seen."""
        if self._chain_taus is None:
            if len(self.increases) == 0:
                return []
            rates = geometric(self.cfg.accept_rate_start, self.cfg.accept_rate_end, self.cfg.anneal_chain_steps)
            self._chain_taus = [temperature_for_rate(r, self.increases) for r in rates]
        return self._chain_taus

    # Training.
    def iteration(self, it: int) -> dict[str, float]:
        cfg = self.cfg
        self.target_rate = max(cfg.accept_rate_end, cfg.accept_rate_start * cfg.accept_rate_decay ** it)
        self.tau_train = temperature_for_rate(self.target_rate, self.increases)
        self._chain_taus = None
        self._stats = AnnealStats()
        before = self.structures.clone()
        out = super().iteration(it)
        self._chain_taus = None  # evaluation anneals with the temperatures training ended on
        structures = self.structures.cpu().numpy()  # for the diagnostics, once an iteration
        s = self._stats
        types = [t.type for t in self.train_tasks]
        out.update({
            "anneal_target_rate": self.target_rate,
            "anneal_temperature": math.nan if self.tau_train is None else self.tau_train,
            "anneal_accept_worse": s.worse_accepted / s.worse if s.worse else math.nan,
            "anneal_improving": s.improving / s.proposals if s.proposals else math.nan,
            "anneal_structures_changed": float((self.structures != before).any(dim=1).float().mean()),
            "anneal_structure_type_mi": structure_type_mutual_information(types, structures),
            "anneal_structure_type_mi_chance": chance_mutual_information(types, structures, seed=it),
        })
        return out

    def step_inputs(self, indices):
        """PEARL's, plus the meta-batch's task indices and which entries are a task's first (which anneal)."""
        return {**super().step_inputs(indices), "index": np.array(indices, np.int64),
                "first": np.array([indices.index(i) == j for j, i in enumerate(indices)])}

    def train_step(self, indices, inputs):
        cfg = self.cfg
        batch, context, index, first = inputs["batch"], inputs["context"], inputs["index"], inputs["first"]
        rows = encoder_input(context, cfg.use_next_obs_in_context)
        log_p = self.agent.graph_encoder(rows)

        def anneal(z: torch.Tensor) -> torch.Tensor:
            """Algorithm 1's annealing step on the tasks' persistent structures, with the step's z."""
            if self.tau_train is None and len(self.increases):
                self.tau_train = temperature_for_rate(self.target_rate, self.increases)
            tau = 0.0 if self.tau_train is None else self.tau_train
            sel = first.nonzero()[:, 0]
            sub = {k: v[sel] for k, v in context.items()}
            new, increases, stats = anneal_step(lambda s, rows: critic_losses(self.agent, cfg, sub, z[sel], s, rows),
                                                self.structures[index[sel]], log_p[sel], tau, self.torch_gen)
            self.structures[index[sel]] = new
            self._stats.add(stats)
            if len(increases):
                self.increases = np.concatenate([self.increases, increases.numpy()])[-cfg.anneal_history:]
            return self.structures[index]

        stats = pearl.update(self.agent, self.opt, cfg, batch, rows, self.torch_gen, structures=anneal)
        if not cfg.latent:
            for key in ("loss_kl", "latent_z_mean_abs", "latent_z_var"):
                stats.pop(key)
        # The graph encoder: cross-entropy toward the persistent structures + γ·KL to uniform.
        target = self.structures[index]
        cross_entropy = -log_p.gather(2, target[..., None]).sum(dim=(1, 2))
        p = log_p.exp()
        kl_uniform = (p * log_p).sum(dim=(1, 2)) + cfg.num_edges * math.log(cfg.num_edge_types)
        graph_loss = (cross_entropy + cfg.graph_kl_weight * kl_uniform).sum()
        self.graph_opt.zero_grad(set_to_none=True)
        graph_loss.backward()
        self.graph_opt.step()
        entropy = -(p * log_p).sum(dim=2).mean()
        return {**stats, "loss_graph": graph_loss.detach(), "anneal_proposal_entropy": entropy.detach()}

    # Evaluation and checkpoints.
    def code_record(self, codes: list[torch.Tensor]) -> dict:
        """Each run's final structure (edge types, edge i -> j at index i·num_nodes + j)."""
        return {"structure": [self._split(c[None])[1][0].tolist() for c in codes]}

    def state_dict(self) -> dict:
        return {**super().state_dict(), "graph_optimizer": self.graph_opt.state_dict(),
                "structures": self.structures.clone(), "increases": self.increases.copy()}

    def load_state_dict(self, state: dict) -> None:
        super().load_state_dict(state)
        self.graph_opt.load_state_dict(state["graph_optimizer"])
        self.structures = torch.as_tensor(state["structures"]).long().to(self.device, copy=True)
        self.increases = np.asarray(getattr(state["increases"], "numpy", lambda: state["increases"])(), np.float64)


STAT_NAMES = ("loss_qf", "loss_vf", "loss_policy", "loss_kl", "latent_z_mean_abs", "latent_z_var", "loss_graph",
              "anneal_proposal_entropy", "anneal_target_rate", "anneal_temperature", "anneal_accept_worse", "anneal_improving",
              "anneal_structures_changed", "anneal_structure_type_mi", "anneal_structure_type_mi_chance")
plugin = AgentPlugin("modular-pearl", ModularPEARL, make_config, ModularPEARLConfig, STAT_NAMES)
