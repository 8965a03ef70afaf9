"""What Modular PEARL's critic loss says about every structure, against the structures annealing holds.

From a Modular PEARL run's last checkpoint (not committed: it runs on the machine that trained the
run), for every train task and every structure G (all ``num_edge_types ** num_edges`` of them, 16
for the Wheel presets' 2 nodes and 2 edge types), the annealing objective L_critic(c, z, G) of
Algorithm 1 (:func:`baselines.modular_pearl.critic_losses`), on ``--batches`` independent context
draws of the training's size (``embedding_batch_size``) with z drawn as a gradient step draws it.
Then, per run:

- whether the loss's preference among structures is a property of the task or of the batch: the
  correlation, across (structure, task), of each structure's loss minus the task's mean over
  structures between two batches (1: every batch ranks the structures alike; 0: noise), the spread
  between structures against the batch-to-batch spread of one structure, and how often one batch's
  best structure is the best on the batches' mean (chance: 1 / structures);
- how far annealing got: how many structures beat the task's persistent structure on the batches'
  mean (0: annealing holds the best), and the share of tasks whose structure is a local optimum
  under the single-edge moves annealing proposes;
- whether the best structures follow the task type: the mutual information of type and best
  structure, against the persistent structures' (both plug-in estimates, as the run's progress
  logs; log 2 = 0.69 nats for two types fully separated), and the count of tasks of each type that
  each structure is best for.

Reading it: a consistent preference whose best structures follow the type, with the persistent
structures behind them, says the critic would separate the types and the search does not get there;
best structures that do not follow the type say the critic itself does not ask for a structure per
type.

    python reports/tools/structure_landscape.py runs/mpearl-WheelDirGoal-balanced-long-bf16-s0
"""

from __future__ import annotations

import argparse
import itertools
import math
from pathlib import Path

import numpy as np
import torch

from baselines import runner
from baselines.modular_pearl import critic_losses, encoder_input, structure_type_mutual_information
from baselines.pearl import sample_z
from mtbench.cli import load_agent

MAX_STRUCTURES = 256  # scored exhaustively: more would need sampling, which this probe does not do


def all_structures(num_edge_types: int, num_edges: int) -> np.ndarray:
    """Every structure, (num_edge_types ** num_edges, num_edges), in the order of :func:`structure_index`."""
    count = num_edge_types ** num_edges
    if count > MAX_STRUCTURES:
        raise ValueError(f"{num_edge_types} edge types on {num_edges} edges make {count} structures; this probe scores "
                         f"every structure and stops at {MAX_STRUCTURES}")
    return np.array(list(itertools.product(range(num_edge_types), repeat=num_edges)), np.int64)


def structure_index(structures: np.ndarray, num_edge_types: int) -> np.ndarray:
    """Each row's position in :func:`all_structures` (its edge types read as base-``num_edge_types`` digits)."""
    weights = num_edge_types ** np.arange(structures.shape[1] - 1, -1, -1)
    return structures @ weights


def neighbours(num_edge_types: int, num_edges: int) -> list[list[int]]:
    """For each structure, the indices of those one edge's type away: what one annealing proposal can reach."""
    structures = all_structures(num_edge_types, num_edges)
    out = []
    for s in structures:
        near = []
        for edge, kind in itertools.product(range(num_edges), range(num_edge_types)):
            if kind != s[edge]:
                t = s.copy()
                t[edge] = kind
                near.append(int(structure_index(t[None], num_edge_types)[0]))
        out.append(near)
    return out


def summary(losses: np.ndarray, current: np.ndarray, types: list[str], num_edge_types: int, num_edges: int) -> dict:
    """The probe's numbers from ``losses`` (batches, structures, tasks) and the tasks' persistent structures'
    indices ``current`` (tasks,)."""
    b, s, t = losses.shape
    rel = losses - losses.mean(axis=1, keepdims=True)  # each structure against the task's mean over structures
    pairs = list(itertools.combinations(range(b), 2))
    consistency = float(np.mean([np.corrcoef(rel[i].ravel(), rel[j].ravel())[0, 1] for i, j in pairs]))
    mean = rel.mean(axis=0)  # (structures, tasks)
    best = mean.argmin(axis=0)
    tasks = np.arange(t)
    near = neighbours(num_edge_types, num_edges)
    local = [all(mean[current[k], k] <= mean[n, k] for n in near[current[k]]) for k in range(t)]
    structures = all_structures(num_edge_types, num_edges)
    return {
        "consistency": consistency,
        "spread_between_structures": float(rel.std(axis=1).mean()),
        "spread_between_batches": float(rel.std(axis=0).mean()),
        "batch_best_is_mean_best": float((rel.argmin(axis=1) == best[None]).mean()),
        "chance_best": 1.0 / s,
        "better_than_current": float((mean < mean[current, tasks][None]).sum(axis=0).mean()),
        "current_is_best": float((best == current).mean()),
        "current_is_local_optimum": float(np.mean(local)),
        "mi_best": structure_type_mutual_information(types, structures[best]),
        "mi_current": structure_type_mutual_information(types, structures[current]),
        "best_by_type": {kind: np.bincount(best[[k for k in range(t) if types[k] == kind]], minlength=s).tolist()
                         for kind in sorted(set(types))},
        "current_by_type": {kind: np.bincount(current[[k for k in range(t) if types[k] == kind]], minlength=s).tolist()
                            for kind in sorted(set(types))},
    }


def losses_of_every_structure(algo, batches: int, rng: np.random.Generator) -> np.ndarray:
    """(batches, structures, train tasks) annealing losses, each batch a fresh context draw per task."""
    cfg = algo.cfg
    structures = torch.as_tensor(all_structures(cfg.num_edge_types, cfg.num_edges))
    n, s = len(algo.train_tasks), len(structures)
    out = np.zeros((batches, s, n))
    chunk = cfg.meta_batch
    for b in range(batches):
        for start in range(0, n, chunk):
            indices = list(range(start, min(n, start + chunk)))
            context = algo.to_device(algo.enc_replay.sample(indices, cfg.embedding_batch_size, rng))
            rows = encoder_input(context, cfg.use_next_obs_in_context)
            with torch.no_grad():
                mu, var = algo.agent.encode(rows)
            z = sample_z(mu, var, algo.torch_gen) if algo.agent.use_ib else mu
            candidates = structures[:, None, :].expand(s, len(indices), -1).contiguous()
            out[b][:, indices] = critic_losses(algo.agent, cfg, context, z, candidates).cpu().numpy()
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_dir", type=Path)
    parser.add_argument("--batches", type=int, default=6, help="independent context draws per task (at least 2)")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    if args.batches < 2:
        raise SystemExit(f"--batches must be at least 2 (the consistency compares batches), got {args.batches}")
    config = runner.read_config(args.run_dir)
    if config["algo"] != "modular-pearl":
        raise SystemExit(f"{args.run_dir} is a {config['algo']!r} run; this probe reads Modular PEARL's structures")
    algo, iteration = load_agent(config["algo"]).load(args.run_dir, device="cpu")
    torch.set_num_threads(1)
    algo.torch_gen.manual_seed(args.seed)
    try:
        cfg = algo.cfg
        losses = losses_of_every_structure(algo, args.batches, np.random.default_rng(args.seed))
        current = structure_index(algo.structures.cpu().numpy(), cfg.num_edge_types)
        types = [t.type for t in algo.train_tasks]
        r = summary(losses, current, types, cfg.num_edge_types, cfg.num_edges)
    finally:
        algo.close()
    kinds = sorted(set(types))
    print(f"{args.run_dir}: {config['env']} ({cfg.reward_mode}), iteration {iteration}, {len(types)} train tasks, "
          f"{losses.shape[1]} structures ({cfg.num_nodes} nodes, {cfg.num_edge_types} edge types), {args.batches} "
          f"context draws of {cfg.embedding_batch_size} transitions per task; mean loss {losses.mean():.3f}\n")
    print("| measure | value |\n| --- | --- |")
    print(f"| batch-to-batch correlation of the structures' relative losses | {r['consistency']:.3f} |")
    print(f"| spread between structures on one batch / of one structure between batches | "
          f"{r['spread_between_structures']:.3f} / {r['spread_between_batches']:.3f} |")
    print(f"| one batch's best structure is the best on the mean | {r['batch_best_is_mean_best']:.2f} "
          f"(chance {r['chance_best']:.2f}) |")
    print(f"| structures better than the persistent one (mean over tasks) | {r['better_than_current']:.2f} |")
    print(f"| tasks whose persistent structure is the best | {r['current_is_best']:.2f} |")
    print(f"| tasks whose persistent structure no single-edge change improves | {r['current_is_local_optimum']:.2f} |")
    if len(kinds) > 1:
        print(f"| I(type; best structure) / I(type; persistent structure), nats (log {len(kinds)} = "
              f"{math.log(len(kinds)):.2f}) | {r['mi_best']:.3f} / {r['mi_current']:.3f} |")
    print("\nTasks of each type per structure (index: the edge types as digits), best on the mean and persistent:\n")
    print("| structure | " + " | ".join(f"best: {k} | held: {k}" for k in kinds) + " |")
    print("| --- |" + " --- | --- |" * len(kinds))
    for i, g in enumerate(all_structures(cfg.num_edge_types, cfg.num_edges)):
        cells = [f"{r['best_by_type'][k][i]} | {r['current_by_type'][k][i]}" for k in kinds]
        if any(r["best_by_type"][k][i] or r["current_by_type"][k][i] for k in kinds):
            print(f"| {''.join(map(str, g))} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
