"""The networks of PEARL and Modular PEARL: MLPs with rlkit's initialisation, a twin Q in one
pass, the tanh-Gaussian policy and the product-of-Gaussians context encoder; for Modular PEARL,
graph-structure-conditioned networks and the product-of-categoricals graph encoder.

Initialisation follows rlkit (oyster ``rlkit/torch/networks.py``, ``pytorch_util.fanin_init``):
hidden weights uniform in ±1/sqrt(size(0)) (rlkit's "fan-in" reads ``weight.size(0)``, which for
``nn.Linear`` is the number of outputs; kept as is), hidden biases 0.1, last layer weights and
biases uniform in ±3e-3.

The networks are built and initialised on the host from a CPU generator; the agents then move
them to their device (:mod:`baselines.devices`), so a seed gives the same initial weights on every
device. Whatever a forward pass makes (policy noise) is made on its input's device.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

LOG_STD_MIN, LOG_STD_MAX = -20.0, 2.0  # rlkit's TanhGaussianPolicy clamp
TANH_EPS = 1e-6  # rlkit's TanhNormal log-prob correction


def _rlkit_init(weight: torch.Tensor, bias: torch.Tensor, last: bool, generator: torch.Generator | None) -> None:
    with torch.no_grad():
        if last:
            weight.uniform_(-3e-3, 3e-3, generator=generator)
            bias.uniform_(-3e-3, 3e-3, generator=generator)
        else:
            bound = 1.0 / math.sqrt(weight.shape[-2])
            weight.uniform_(-bound, bound, generator=generator)
            bias.fill_(0.1)


class Ensemble(nn.Module):
    """``k`` MLPs of the same shape evaluated in one batched pass (k = 1 is a plain MLP).

    Weights are (k, in, out); an input of shape (k, n, in) or (n, in) (shared by all members)
    gives (k, n, out). Hidden layers use ReLU; the output is linear.
    """

    def __init__(self, k: int, input_size: int, hidden_sizes: tuple[int, ...], output_size: int,
                 generator: torch.Generator | None = None):
        super().__init__()
        sizes = (input_size, *hidden_sizes, output_size)
        self.k = k
        self.weights = nn.ParameterList()
        self.biases = nn.ParameterList()
        for i, (n_in, n_out) in enumerate(zip(sizes[:-1], sizes[1:])):
            w = torch.empty(k, n_in, n_out)
            b = torch.empty(k, 1, n_out)
            last = i == len(sizes) - 2
            for j in range(k):  # per member, as k separate rlkit MLPs would be initialised
                _rlkit_init(w[j].T, b[j, 0], last, generator)
            self.weights.append(nn.Parameter(w))
            self.biases.append(nn.Parameter(b))

    def forward(self, x: torch.Tensor, params: list[torch.Tensor] | None = None) -> torch.Tensor:
        """The members' outputs; ``params`` (weights then biases) overrides the module's own."""
        n = len(self.weights)
        weights = self.weights if params is None else params[:n]
        biases = self.biases if params is None else params[n:]
        h = x.expand(self.k, *x.shape) if x.dim() == 2 else x
        for i, (w, b) in enumerate(zip(weights, biases)):
            h = torch.baddbmm(b, h, w)
            if i < n - 1:
                h = F.relu(h, inplace=True)  # baddbmm's backward does not need its output
        return h

    def frozen_params(self) -> list[torch.Tensor]:
        """Detached parameters: a pass through them gives input gradients but no weight gradients."""
        return [p.detach() for p in self.weights] + [p.detach() for p in self.biases]


class TanhGaussianPolicy(nn.Module):
    """rlkit's TanhGaussianPolicy: an MLP trunk, a mean head and a log-std head (clamped to [-20, 2])."""

    def __init__(self, input_size: int, hidden_sizes: tuple[int, ...], action_size: int,
                 generator: torch.Generator | None = None):
        super().__init__()
        self.trunk = Ensemble(1, input_size, hidden_sizes[:-1], hidden_sizes[-1], generator)
        # The trunk's last layer is a hidden layer: re-initialise it as one (rlkit's fcs[-1]).
        _rlkit_init(self.trunk.weights[-1][0].T, self.trunk.biases[-1][0, 0], False, generator)
        self.heads = Ensemble(1, hidden_sizes[-1], (), 2 * action_size, generator)
        self.action_size = action_size

    def forward(self, x: torch.Tensor, deterministic: bool = False, generator: torch.Generator | None = None):
        """(action, mean, log_std, log_prob, pre_tanh) for inputs x of shape (n, input_size)."""
        h = F.relu(self.trunk(x), inplace=True)
        return tanh_gaussian(self.heads(h)[0], self.action_size, deterministic, generator)


MIN_VARIANCE = 1e-7
"""The floor under a Gaussian factor's variance (oyster's ``_product_of_gaussians`` clamps at it)."""


def product_of_gaussians(mu: torch.Tensor, var: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """The posterior of independent Gaussian factors: mu, var of shape (tasks, n, d) -> (tasks, d)."""
    var = var.clamp(min=MIN_VARIANCE)
    post_var = 1.0 / torch.reciprocal(var).sum(dim=1)
    post_mu = post_var * (mu / var).sum(dim=1)
    return post_mu, post_var


def kl_to_unit_gaussian(mu: torch.Tensor, var: torch.Tensor) -> torch.Tensor:
    """Σ over tasks and latent dims of KL(N(mu, var) || N(0, 1)), as oyster's compute_kl_div."""
    return 0.5 * (var + mu.pow(2) - 1.0 - var.log()).sum()


class ContextEncoder(nn.Module):
    """q(z|c): an MLP over single transitions giving one Gaussian factor each (mu, softplus var)."""

    def __init__(self, input_size: int, hidden_sizes: tuple[int, ...], latent_size: int,
                 generator: torch.Generator | None = None):
        super().__init__()
        self.net = Ensemble(1, input_size, hidden_sizes, 2 * latent_size, generator)
        self.latent_size = latent_size

    def forward(self, context: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Per-transition factors (mu, var), each (tasks, n, latent), for context (tasks, n, input_size)."""
        tasks, n, _ = context.shape
        params = self.net(context.reshape(tasks * n, -1))[0].reshape(tasks, n, -1)
        return params[..., :self.latent_size], F.softplus(params[..., self.latent_size:])

    def posterior(self, context: torch.Tensor, information_bottleneck: bool,
                  weighted: bool = False) -> tuple[torch.Tensor, torch.Tensor]:
        """(mu, var) of q(z|c), each (tasks, latent): the product of the factors; without the
        bottleneck the mean of their means (oyster averages the encoder outputs) and var 0, or with
        ``weighted`` the product's mean (each factor's mean weighted by its precision) and var 0."""
        mu, var = self(context)
        if information_bottleneck:
            return product_of_gaussians(mu, var)
        pooled = product_of_gaussians(mu, var)[0] if weighted else mu.mean(dim=1)
        return pooled, torch.zeros_like(mu[:, 0])


class PooledContextEncoder(nn.Module):
    """q(z|c) as a deep set (Zaheer et al. 2017): an MLP over single transitions, the mean of its
    features over the context, and an MLP from that mean to (mu, softplus var) of one Gaussian.

    Not oyster's (``encoder='pooled'``; PEARL's own is :class:`ContextEncoder`). Where the product of
    per-transition Gaussian factors can only add up independent, axis-aligned evidence, the pooled
    features can hold a context's sufficient statistics (for a goal seen through distances, the sums
    of outer products a least-squares fit reads), and the second MLP can combine them. The same
    sizes as PEARL's encoder: ``hidden_sizes[:-1]`` then ``hidden_sizes[-1]`` features per transition,
    one hidden layer of ``hidden_sizes[-1]`` after the mean."""

    def __init__(self, input_size: int, hidden_sizes: tuple[int, ...], latent_size: int,
                 generator: torch.Generator | None = None):
        super().__init__()
        width = hidden_sizes[-1]
        self.net = Ensemble(1, input_size, hidden_sizes[:-1], width, generator)
        # The per-transition net's last layer feeds a ReLU: initialise it as a hidden layer.
        _rlkit_init(self.net.weights[-1][0].T, self.net.biases[-1][0, 0], False, generator)
        self.head = Ensemble(1, width, (width,), 2 * latent_size, generator)
        self.latent_size = latent_size

    def posterior(self, context: torch.Tensor, information_bottleneck: bool,
                  weighted: bool = False) -> tuple[torch.Tensor, torch.Tensor]:
        """(mu, var) of q(z|c), each (tasks, latent), for context (tasks, n, input_size); without the
        bottleneck var is 0. One Gaussian, no factors: ``weighted`` has nothing to weigh."""
        if weighted:
            raise ValueError("the pooled encoder gives one Gaussian per context, not one factor per transition, "
                             "so it has no precisions to weight by (weighted=True)")
        tasks, n, _ = context.shape
        features = F.relu(self.net(context.reshape(tasks * n, -1))[0]).reshape(tasks, n, -1).mean(dim=1)
        params = self.head(features)[0]
        mu = params[:, :self.latent_size]
        if information_bottleneck:
            return mu, F.softplus(params[:, self.latent_size:]).clamp(min=MIN_VARIANCE)
        return mu, torch.zeros_like(mu)


# ----------------------------------------------------------------------- Modular PEARL's networks
class GraphEnsemble(nn.Module):
    """``k`` graph-structure-conditioned networks in one pass (Modular PEARL's policy and value nets).

    An input layer maps x to ``node_size`` features, copied onto each of ``num_nodes`` nodes; then
    ``num_layers`` graph convolutions over the complete graph with self-loops, in which edge
    i -> j of type e carries the message W_e h_i + b_e (each edge type has its own weights, per
    layer and member) and node j takes the ReLU of the mean of its incoming messages; then mean
    pooling over nodes and a linear output layer. A structure gives the type of each of the N²
    edges, flattened row-major (edge i -> j at index i·N + j).

    Inputs are (T, B, in) with one structure per group of B rows, ``structures`` (T, N²) long;
    the output is (k, T, B, out). A layer is one batched matmul per group with a block matrix
    whose (i, j) block is W_{e_ij} / N, so its cost is that of an MLP layer of width N·node_size;
    the first, whose nodes all hold the input layer's features, multiplies those once by the
    per-node means of the incoming edges' weights (1/N of that cost).

    Symmetry: as every node starts from the same features and pooling is a mean, relabelling
    the nodes (edge i -> j becomes π(i) -> π(j)) leaves the output unchanged; structures that
    differ otherwise generally give different outputs. Edge-type weights get gradient only from
    the edges that use that type.
    """

    def __init__(self, k: int, input_size: int, node_size: int, num_nodes: int, num_edge_types: int,
                 num_layers: int, output_size: int, generator: torch.Generator | None = None):
        super().__init__()
        if num_layers < 1:
            raise ValueError(f"a graph network needs at least one graph convolution, got num_layers={num_layers}")
        self.k, self.nodes, self.types, self.node_size = k, num_nodes, num_edge_types, node_size
        self.input = Ensemble(k, input_size, (), node_size, generator)
        _rlkit_init(self.input.weights[0][0].T, self.input.biases[0][0, 0], False, generator)  # a hidden layer
        for j in range(1, k):
            _rlkit_init(self.input.weights[0][j].T, self.input.biases[0][j, 0], False, generator)
        w = torch.empty(num_layers, k, num_edge_types, node_size, node_size)
        b = torch.empty(num_layers, k, num_edge_types, node_size)
        for index in torch.cartesian_prod(torch.arange(num_layers), torch.arange(k), torch.arange(num_edge_types)):
            layer, j, e = index.tolist()
            _rlkit_init(w[layer, j, e].T, b[layer, j, e], False, generator)
        self.edge_weights, self.edge_biases = nn.Parameter(w), nn.Parameter(b)
        self.output = Ensemble(k, node_size, (), output_size, generator)

    def params(self) -> list[torch.Tensor]:
        return [self.input.weights[0], self.input.biases[0], self.edge_weights, self.edge_biases,
                self.output.weights[0], self.output.biases[0]]

    def frozen_params(self) -> list[torch.Tensor]:
        """Detached parameters: a pass through them gives input gradients but no weight gradients."""
        return [p.detach() for p in self.params()]

    def forward(self, x: torch.Tensor, structures: torch.Tensor, params: list[torch.Tensor] | None = None) -> torch.Tensor:
        in_w, in_b, edge_w, edge_b, out_w, out_b = self.params() if params is None else params
        t, b, _ = x.shape
        k, n, h_size = self.k, self.nodes, self.node_size
        h = F.relu(torch.baddbmm(in_b, x.reshape(1, t * b, -1).expand(k, -1, -1), in_w), inplace=True)  # (k, T·B, H)
        h = h.reshape(k * t, b, h_size)  # every node holds these same features before the first layer
        types = structures.reshape(-1)  # edge (t, i, j) at t·N² + i·N + j
        for layer, (w, bias) in enumerate(zip(edge_w, edge_b)):
            # index_select rather than w[:, types]: the same values, and its backward (index_add_) is
            # cheaper than advanced indexing's (index_put_ with accumulate).
            w_edges = w.index_select(1, types).reshape(k, t, n, n, h_size, h_size)  # [.., i, j] = W_{e_tij}
            node_bias = bias.index_select(1, types).reshape(k, t, n, n, h_size).mean(dim=2).reshape(k * t, 1, n * h_size)
            if layer == 0:
                # All nodes are equal, so node j's input is (mean_i W_{e_ij}) h: an H × N·H
                # matrix instead of the N·H × N·H block matrix, 1/N of the multiply-adds.
                m = w_edges.mean(dim=2).transpose(2, 3).reshape(k * t, h_size, n * h_size)
                h = F.relu(torch.baddbmm(node_bias, h, m), inplace=True)
            else:
                # block (i, j) of group t is W_{e_tij}; the 1/N of the mean is the matmul's alpha
                blocks = w_edges.transpose(3, 4).reshape(k * t, n * h_size, n * h_size)
                h = F.relu(torch.baddbmm(node_bias, h, blocks, alpha=1.0 / n), inplace=True)
        pooled = h.reshape(k, t * b, n, h_size).mean(dim=2)
        return torch.baddbmm(out_b, pooled, out_w).reshape(k, t, b, -1)


def tanh_gaussian(out: torch.Tensor, action_size: int, deterministic: bool, generator: torch.Generator | None):
    """rlkit's tanh-Gaussian head on a (n, 2·action_size) output: (action, mean, log_std, log_prob, pre_tanh)."""
    mean, log_std = out[:, :action_size], out[:, action_size:]
    log_std = log_std.clamp(LOG_STD_MIN, LOG_STD_MAX)
    if deterministic:
        pre_tanh = mean
    else:
        noise = torch.randn(mean.shape, generator=generator, dtype=mean.dtype, device=mean.device)
        pre_tanh = mean + log_std.exp() * noise
    action = torch.tanh(pre_tanh)
    log_prob = None
    if not deterministic:
        normal_log_prob = -0.5 * noise.pow(2) - log_std - 0.5 * math.log(2 * math.pi)
        log_prob = (normal_log_prob - torch.log(1 - action.pow(2) + TANH_EPS)).sum(dim=1, keepdim=True)
    return action, mean, log_std, log_prob, pre_tanh


def product_of_categoricals(logits: torch.Tensor) -> torch.Tensor:
    """Log-probabilities of the normalised product of per-transition categoricals.

    ``logits`` (tasks, n, edges, types) -> (tasks, edges, types): log p(e) = log Π_t p_t(e) − log Z.
    With n = 0 transitions it is the uniform categorical.
    """
    return torch.log_softmax(torch.log_softmax(logits, dim=-1).sum(dim=1), dim=-1)


class GraphEncoder(nn.Module):
    """p(G|c): PEARL's context-encoder MLP, emitting a categorical over edge types per edge per transition."""

    def __init__(self, input_size: int, hidden_sizes: tuple[int, ...], num_edges: int, num_edge_types: int,
                 generator: torch.Generator | None = None):
        super().__init__()
        self.net = Ensemble(1, input_size, hidden_sizes, num_edges * num_edge_types, generator)
        self.edges, self.types = num_edges, num_edge_types

    def forward(self, context: torch.Tensor) -> torch.Tensor:
        """Posterior log-probabilities (tasks, edges, types) for context (tasks, n, input_size)."""
        tasks, n, _ = context.shape
        logits = self.net(context.reshape(tasks * n, -1))[0].reshape(tasks, n, self.edges, self.types)
        return product_of_categoricals(logits)
