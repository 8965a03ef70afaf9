"""Can a product-of-Gaussians encoder of PEARL's shape learn a goal from distance rewards, supervised?

Synthetic contexts of 64 (x, y, −‖p − g‖) rows for goals uniform on WheelGoal's disk (radius 3 m),
120 train goals, 2000 Adam steps at 1e-3 on 16 tasks each, scored on 512 fresh goals against
the constant guess (0, 0). The positions are what varies: a cloud as tight as PEARL's WheelGoal
contexts (0.14 m), wider clouds, and points along straight paths from the start as long as the
robot's (0.25 m), one path or two. Output: ``synthetic_contexts.txt`` beside it.

    python reports/yardstick/probes/synthetic_contexts.py
"""

import math

import torch

from baselines.networks import ContextEncoder


def goals_of(n: int, gen: torch.Generator) -> torch.Tensor:
    radius, angle = 3 * torch.rand(n, 1, generator=gen).sqrt(), 2 * math.pi * torch.rand(n, 1, generator=gen)
    return torch.cat([radius * angle.cos(), radius * angle.sin()], -1)


def positions(kind: str, n_tasks: int, n: int, gen: torch.Generator) -> torch.Tensor:
    if kind.startswith("cloud"):
        return torch.randn(n_tasks, n, 2, generator=gen) * float(kind.split()[1])
    paths = int(kind.split()[0])
    heading = 2 * math.pi * torch.rand(n_tasks, paths, generator=gen)
    which = torch.arange(n) % paths
    length = 0.25 * torch.rand(n_tasks, n, generator=gen) * 2  # mean distance 0.25 m from the start
    h = heading[:, which]
    return torch.stack([length * h.cos(), length * h.sin()], -1)


def main() -> None:
    torch.set_num_threads(1)
    torch.manual_seed(0)  # the read-out's initialisation (torch's Linear draws from the global generator)
    gen = torch.Generator().manual_seed(1)
    for kind in ("cloud 0.14", "cloud 1.5", "1 path", "2 paths"):
        pool = goals_of(120, gen)
        encoder = ContextEncoder(3, (200,) * 3, 5, torch.Generator().manual_seed(0))
        head = torch.nn.Linear(5, 2)
        opt = torch.optim.Adam(list(encoder.parameters()) + list(head.parameters()), lr=1e-3)

        def loss_of(goals):
            p = positions(kind, len(goals), 64, gen)
            context = torch.cat([p, -(p - goals[:, None]).norm(dim=-1, keepdim=True)], -1)
            return (head(encoder.posterior(context, True)[0]) - goals).pow(2).mean()

        for _ in range(2000):
            loss = loss_of(pool[torch.randint(120, (16,), generator=gen)])
            opt.zero_grad()
            loss.backward()
            opt.step()
        with torch.no_grad():
            goals = goals_of(512, gen)
            print(f"positions: {kind:10s}  held-out squared error {float(loss_of(goals)):.3f} "
                  f"(constant guess {float(goals.pow(2).mean()):.3f})", flush=True)


if __name__ == "__main__":
    main()
