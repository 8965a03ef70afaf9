"""How much of PEARL's encoder update is the belief supervision, against the critic and the KL?

With held exploration (``prior_actions=uniform``, ``prior_action_hold=25``) a fresh encoder trained
*supervised* on a run's own contexts learns the goal well enough to carry over to new goals
(``task_inference.py``'s last line), yet inside PEARL, with ``task_supervision_weight`` 10 adding
the same supervision to the encoder's loss, the posterior holds little of the goal's direction
(R² 0.25-0.37). This probe asks whether the supervision reaches the encoder at all: from a run's
last checkpoint it draws meta-batches as training does (``PEARL.step_inputs``) and, for each term
of the encoder's loss in ``pearl.update`` (the Bellman loss, ``kl_lambda`` × KL, and
``task_supervision_weight`` × the supervision loss), its value and the norm of its gradient on the
encoder's weights, and the cosine between the supervision's gradient and the Bellman loss's. Adam
steps along the sum, scaled per weight by the sum's running magnitude, so a term whose gradient is
a small fraction of the sum's moves the encoder little.

    python reports/yardstick/probes/encoder_gradients.py runs/pearl-WheelGoal-fast-hold25-sup10-s0

The run's checkpoint is not committed (it lives on the machine that trained the run); the output
for the runs named in ``../../../baselines/README.md`` is committed beside this file as
``encoder_gradients.txt``.
"""
from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch

from baselines import runner
from baselines.pearl import bellman_loss, encoder_input, kl_to_unit_gaussian, sample_z, supervision_loss
from mtbench.cli import load_agent


def terms(algo, inputs: dict) -> dict[str, torch.Tensor]:
    """The encoder's loss terms of one gradient step, as ``pearl.update`` forms them (fp32, no autocast)."""
    cfg, agent = algo.cfg, algo.agent
    batch = {k: torch.as_tensor(v) for k, v in inputs["batch"].items()}
    tasks, b, _ = batch["obs"].shape
    flat = {k: v.reshape(tasks * b, -1) for k, v in batch.items()}
    rows = encoder_input({k: torch.as_tensor(v) for k, v in inputs["context"].items()}, cfg.use_next_obs_in_context)
    mu, var = agent.encode(rows)
    z = sample_z(mu, var, algo.torch_gen)
    z_rows = z.repeat_interleave(b, dim=0)
    if cfg.encoder_gradient == "supervision":  # as the update: the Bellman loss stops at z
        z_rows = z_rows.detach()
    q_pred = agent.q(flat["obs"], flat["actions"], z_rows)
    with torch.no_grad():
        target_v = agent.target_v(flat["next_obs"], z_rows)
    out = {"bellman": bellman_loss(q_pred, flat["rewards"], flat["terminals"], target_v, cfg.reward_scale, cfg.discount),
           "kl_lambda × KL": cfg.kl_lambda * kl_to_unit_gaussian(mu, var)}
    if cfg.task_supervision_weight > 0:
        features = torch.as_tensor(inputs["task_features"], dtype=torch.float32)
        out["weight × supervision"] = cfg.task_supervision_weight * supervision_loss(agent.task_head(mu), features)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_dir", type=Path)
    parser.add_argument("--batches", type=int, default=20, help="meta-batches to average over")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    config = runner.read_config(args.run_dir)
    algo, iteration = load_agent(config["algo"]).load(args.run_dir, device="cpu")
    torch.set_num_threads(1)
    algo.rng = np.random.default_rng(args.seed)
    algo.torch_gen.manual_seed(args.seed)
    params = [p for p in algo.agent.encoder.parameters()]
    values: dict[str, list[float]] = {}
    norms: dict[str, list[float]] = {}
    cosines, shares = [], []
    for _ in range(args.batches):
        indices = [int(i) for i in algo.rng.integers(0, len(algo.train_tasks), algo.cfg.meta_batch)]
        losses = terms(algo, algo.step_inputs(indices))
        grads = {}
        for name, loss in losses.items():
            g = torch.autograd.grad(loss, params, retain_graph=True, allow_unused=True)
            grads[name] = torch.cat([(x if x is not None else torch.zeros_like(p)).flatten() for x, p in zip(g, params)])
            values.setdefault(name, []).append(loss.item())
            norms.setdefault(name, []).append(float(grads[name].norm()))
        total = sum(grads.values())
        if "weight × supervision" in grads:
            sup, bell = grads["weight × supervision"], grads["bellman"]
            cosines.append(float(torch.dot(sup, bell) / (sup.norm() * bell.norm() + 1e-12)))
            shares.append(float(torch.dot(sup, total) / (total.norm() ** 2 + 1e-12)))
    print(f"{args.run_dir.name}: iteration {iteration}, task_supervision_weight {algo.cfg.task_supervision_weight}, "
          f"kl_lambda {algo.cfg.kl_lambda}, reward_scale {algo.cfg.reward_scale}; {args.batches} meta-batches of "
          f"{algo.cfg.meta_batch} train tasks")
    print("| encoder loss term | value (mean) | gradient norm on the encoder (mean) |")
    print("| --- | --- | --- |")
    for name in values:
        print(f"| {name} | {np.mean(values[name]):.3f} | {np.mean(norms[name]):.3f} |")
    if cosines:
        print(f"- cosine between the supervision's gradient and the Bellman loss's: {np.mean(cosines):.3f} "
              f"(range {min(cosines):.3f} to {max(cosines):.3f})")
        print(f"- the supervision's share of the summed gradient (its projection on the sum over the sum's norm²): "
              f"{np.mean(shares):.3f}")


if __name__ == "__main__":
    main()
