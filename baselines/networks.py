"""The networks PEARL and Modular PEARL share: MLPs with rlkit's initialisation, a twin Q in one
pass, the tanh-Gaussian policy and the product-of-Gaussians context encoder.

Initialisation follows rlkit (oyster ``rlkit/torch/networks.py``, ``pytorch_util.fanin_init``):
hidden weights uniform in ±1/sqrt(size(0)) (rlkit's "fan-in" reads ``weight.size(0)``, which for
``nn.Linear`` is the number of outputs; kept as is), hidden biases 0.1, last layer weights and
biases uniform in ±3e-3.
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
                h = F.relu(h)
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
        h = F.relu(self.trunk(x))
        out = self.heads(h)[0]
        mean, log_std = out[:, :self.action_size], out[:, self.action_size:]
        log_std = log_std.clamp(LOG_STD_MIN, LOG_STD_MAX)
        if deterministic:
            pre_tanh = mean
        else:
            noise = torch.randn(mean.shape, generator=generator, dtype=mean.dtype)
            pre_tanh = mean + log_std.exp() * noise
        action = torch.tanh(pre_tanh)
        log_prob = None
        if not deterministic:
            normal_log_prob = -0.5 * noise.pow(2) - log_std - 0.5 * math.log(2 * math.pi)
            log_prob = (normal_log_prob - torch.log(1 - action.pow(2) + TANH_EPS)).sum(dim=1, keepdim=True)
        return action, mean, log_std, log_prob, pre_tanh


def product_of_gaussians(mu: torch.Tensor, var: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """The posterior of independent Gaussian factors: mu, var of shape (tasks, n, d) -> (tasks, d)."""
    var = var.clamp(min=1e-7)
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
