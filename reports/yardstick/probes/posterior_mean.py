"""PEARL's meta-test protocol with z the posterior's mean instead of a sample, and with more episodes.

From a PEARL run's last checkpoint (not committed: it runs on the machine that trained the run), the
run's own evaluation (``PEARL.evaluate``: the test tasks and as many train tasks, ``num_exp_traj_eval``
exploration episodes, then every episode with z from q(z | all of the task's episodes so far)), twice:
with z sampled from the posterior, as PEARL and oyster do (with the run's episode count this gives
exactly the run's own ``eval.jsonl`` records at that iteration), and with z the posterior mean. Per
split, type and episode: the oracle-normalised return of each, and the mean posterior variance that
episode's z came from. ``--episodes`` runs the protocol longer than the run's
``num_steps_per_eval``, so later episodes' contexts hold posterior episodes too. Last, the z the critic
and policy train on (``training_codes``): its mean |mu| and variance from train-size replay contexts,
how far apart the tasks' codes are against a sample's noise, and the belief read-out's norm.

It answers two questions the committed runs raised:

- The belief variant on WheelDir at ``long`` peaks near 0.94 and declines to 0.86 while its
  posterior variance (``latent_z_var`` in progress.csv) climbs from 0.12 to 0.56: with the critic's
  gradient stopped at z (``encoder_gradient='supervision'``) only the KL term acts on the variance,
  and it pulls it to the prior's 1. If the decline is the sample's noise, the mean gets it back.
  Found: about half of it (0.02-0.03 of 0.05-0.08 at the end, on three seeds), while the codes
  the policy trains on fall from a signal to noise of 4.7 to 0.7-0.9 (``posterior-mean-*.txt``).
- On Wheel-Dir-Goal the protocol's one posterior episode is inferred from exploration alone, where
  a balanced 'goal' task looks like a 'dir' task (``type_ambiguity.py``). Episodes whose context
  holds a posterior episode, which drives towards the inferred bearing and so near a goal, show
  whether more adaptation would tell the type; for several types the probe adds the type read-out
  (``task_inference.type_accuracy``) by the episodes a context held. Found: no better returns in
  episodes 4-6, and a type read-out that grows on train tasks only.

    python reports/yardstick/probes/posterior_mean.py runs/RUN [--episodes 6] [--repeats 4]
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib.util
from collections import defaultdict
from pathlib import Path

import numpy as np
import torch

from baselines import runner
from baselines.pearl import encoder_input, sample_z, same_length_groups, stacked
from mtbench.cli import load_agent

_spec = importlib.util.spec_from_file_location("task_inference", Path(__file__).parents[2] / "tools" / "task_inference.py")
task_inference = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(task_inference)

MODES = ("sample", "mean")


def posterior_codes(algo, mode: str, calls: list[dict]):
    """``algo.posterior_codes`` with z the posterior's sample (``mode`` 'sample': the same draws) or its mean
    ('mean': the sample is drawn and dropped, so both modes draw the same random numbers). Each call is
    appended to ``calls``: the episodes each context held, and the posterior's mean and variance (numpy
    arrays, one row per context, in the call's order)."""
    if mode not in MODES:
        raise ValueError(f"mode {mode!r} is not one of {MODES}")
    cfg = algo.cfg

    @torch.no_grad()
    def codes(contexts, previous=None):
        out: list = [None] * len(contexts)
        mus, variances = [None] * len(contexts), [None] * len(contexts)
        for group in same_length_groups(contexts):
            rows = encoder_input(algo.to_device(stacked(contexts, group)), cfg.use_next_obs_in_context)
            mu, var = algo.agent.encode(rows)
            z = mu
            if cfg.use_information_bottleneck:
                z = sample_z(mu, var, algo.torch_gen)
                if mode == "mean":
                    z = mu
            for i, row, m, v in zip(group, z, mu.float().cpu().numpy(), var.float().cpu().numpy()):
                out[i], mus[i], variances[i] = row, m, v
        calls.append({"held": [len(c["obs"]) // cfg.max_path_length for c in contexts],
                      "mu": np.stack(mus), "var": np.stack(variances)})
        return torch.stack(out)

    return codes


def protocol(algo, iteration: int, episodes: int, mode: str, repeats: int | None = None
             ) -> tuple[list[dict], list[dict]]:
    """``algo.evaluate(iteration)`` with ``episodes`` episodes per task, ``repeats`` runs of the protocol per
    task (default the run's ``num_evals``; the records average them) and z the posterior's sample or mean
    (``mode``); its records, and its posterior calls in order (:func:`posterior_codes`).

    Both modes share their exploration episodes. The run's own records come back only at the run's
    episodes and repeats: more of either moves later tasks' draws."""
    calls: list[dict] = []
    own = algo.cfg
    algo.cfg = dataclasses.replace(own, num_steps_per_eval=episodes * own.max_path_length,
                                   num_evals=repeats or own.num_evals)
    algo.posterior_codes = posterior_codes(algo, mode, calls)
    try:
        return algo.evaluate(iteration), calls
    finally:
        algo.cfg = own
        del algo.posterior_codes


def variances(calls: list[dict]) -> dict[int, float]:
    """The mean posterior variance (over contexts and z's entries) by the episodes its context held."""
    out = defaultdict(list)
    for call in calls:
        for held, var in zip(call["held"], call["var"]):
            out[held].append(float(var.mean()))
    return {held: float(np.mean(v)) for held, v in sorted(out.items())}


def posterior_means(algo, calls: list[dict], episodes: int, repeats: int) -> dict[tuple[str, int], np.ndarray] | None:
    """Per (split, episodes in the context): the posterior mean of every evaluated task of the split, in the
    split's order, from the protocol's first run of each task; None where the calls do not follow the
    evaluation's order (every chunk of ``wide_vec.num_envs`` tasks inferred together after each of its
    posterior episodes' predecessors, as on families whose episodes all last ``max_path_length``)."""
    width, first = algo.wide_vec.num_envs, algo.cfg.num_exp_traj_eval
    calls = iter(calls)
    out: dict[tuple[str, int], list] = defaultdict(list)
    for split, tasks in (("train", algo.eval_train_tasks), ("test", algo.eval_test_tasks)):
        for repeat in range(repeats):
            for start in range(0, len(tasks), width):
                n = len(tasks[start:start + width])
                for held in range(first, episodes):
                    call = next(calls, None)
                    if call is None or call["held"] != [held] * n:
                        return None
                    if repeat == 0:
                        out[(split, held)].append(call["mu"])
    if next(calls, None) is not None:
        return None
    return {k: np.concatenate(v) for k, v in out.items()}


def training_codes(algo, rng: np.random.Generator) -> dict[str, float]:
    """The z the critic and policy train on: the posterior from ``embedding_batch_size`` transitions of each
    evaluated train task's encoder buffer. Its mean |mu| and variance, and the signal to noise of a sample:
    the spread of mu across the tasks (its standard deviation per entry, averaged) over a sample's own
    standard deviation (the root of the mean variance); without the information bottleneck z is mu and the
    variance 0, so the signal to noise is left out. With the belief supervision, also the norm of its
    linear read-out (``task_head``): the read-out can grow as mu shrinks and keep the supervision's loss,
    so the KL alone decides their scale."""
    tasks = [t.index for t in algo.eval_train_tasks]
    replay = algo.enc_replay.sample(tasks, algo.cfg.embedding_batch_size, rng)
    rows = encoder_input(algo.to_device(replay), algo.cfg.use_next_obs_in_context)
    with torch.no_grad():
        mu, var = (x.float() for x in algo.agent.encode(rows))
    spread = float(mu.std(dim=0).mean())
    out = {"mean |mu|": float(mu.abs().mean()), "spread of mu": spread, "mean variance": float(var.mean())}
    if algo.cfg.use_information_bottleneck:  # without it z is mu: no noise to compare the spread with
        out["signal to noise"] = spread / float(var.mean().sqrt())
    if algo.agent.task_head is not None:
        out["read-out weight norm"] = float(algo.agent.task_head.weight.detach().norm())
    return out


def normalised(records: list[dict], refs: dict[tuple[str, int], dict]) -> dict[tuple[str, str], np.ndarray]:
    """Per (split, type, and "all"): each episode's mean return over the tasks, oracle-normalised as the run's
    ``normalized_test`` is, (R - R_random) / (R_oracle - R_random) with the tasks' mean references."""
    groups = defaultdict(list)
    for r in records:
        for kind in (r["task_type"], "all"):
            groups[(r["split"], kind)].append(r)
    out = {}
    for key, rows in groups.items():
        returns = np.mean([r["episode_returns"] for r in rows], axis=0)
        mean_refs = {k: np.mean([refs[(r["split"], r["task_index"])][k] for r in rows]) for k in ("oracle", "random")}
        out[key] = runner.normalized(returns, mean_refs)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_dir", type=Path)
    parser.add_argument("--episodes", type=int, default=None,
                        help="episodes per task (default: the run's num_steps_per_eval / max_path_length)")
    parser.add_argument("--repeats", type=int, default=None,
                        help="runs of the protocol per task, averaged (default: the run's num_evals)")
    args = parser.parse_args()
    config = runner.read_config(args.run_dir)
    if config["algo"] != "pearl":
        raise SystemExit(f"{args.run_dir} is a {config['algo']!r} run; this probe reads PEARL's posterior (algo 'pearl')")
    algo, iteration = load_agent("pearl").load(args.run_dir, device="cpu")
    cfg = algo.cfg
    episodes = args.episodes or cfg.num_steps_per_eval // cfg.max_path_length
    repeats = args.repeats or cfg.num_evals
    if episodes <= cfg.num_exp_traj_eval:
        raise SystemExit(f"--episodes {episodes} leaves no posterior episode: the run explores for "
                         f"num_exp_traj_eval={cfg.num_exp_traj_eval}")
    try:
        refs = {}
        for split, tasks in (("train", algo.eval_train_tasks), ("test", algo.eval_test_tasks)):
            for t in runner.reference_returns(config["env"], cfg.reward_mode, tasks, cfg.max_path_length)["tasks"]:
                refs[(split, t["task_index"])] = t
        results = {mode: protocol(algo, iteration, episodes, mode, repeats) for mode in MODES}
        trained_on = training_codes(algo, np.random.default_rng(0))
        several = len(algo.dist.types) > 1
        if several:
            labels = {split: np.array([algo.dist.types.index(t.type) for t in tasks])
                      for split, tasks in (("train", algo.eval_train_tasks), ("test", algo.eval_test_tasks))}
            means = {mode: posterior_means(algo, calls, episodes, repeats)
                     for mode, (_, calls) in results.items()}
    finally:
        algo.close()
    if not cfg.use_information_bottleneck:
        print("Without the information bottleneck z is the posterior mean in both modes, so their rows agree.\n")
    print(f"{args.run_dir}: PEARL on {config['env']} ({cfg.reward_mode}), iteration {iteration}, {episodes} episodes "
          f"per task, {repeats} run(s) of the protocol each, the first {cfg.num_exp_traj_eval} exploring (z from the prior); the run's own protocol has "
          f"{cfg.num_steps_per_eval // cfg.max_path_length}. Per episode, the tasks' mean return, oracle-normalised as the run's normalized_test.\n")
    scores = {mode: normalised(records, refs) for mode, (records, _) in results.items()}
    head = " | ".join(f"ep {k + 1}" for k in range(episodes))
    print(f"| split | type | z | {head} |")
    print("| --- | --- | --- | " + " | ".join("---" for _ in range(episodes)) + " |")
    for key in sorted(scores["sample"]):
        if not several and key[1] != "all":
            continue
        for mode in MODES:
            print(f"| {key[0]} | {key[1]} | {mode} | " + " | ".join(f"{x:.3f}" for x in scores[mode][key]) + " |")
    print("\nMean posterior variance of z by the episodes its context held (both splits; the same contexts in "
          "both modes until the first posterior episode):\n")
    print("| episodes in context | " + " | ".join(MODES) + " |")
    print("| --- | " + " | ".join("---" for _ in MODES) + " |")
    spread = {mode: variances(calls) for mode, (_, calls) in results.items()}
    for held in spread["sample"]:
        print(f"| {held} | " + " | ".join(f"{spread[m].get(held, float('nan')):.4f}" for m in MODES) + " |")
    if several:
        print("\nType read-out from the posterior mean by the episodes its context held (leave-one-out accuracy, "
              "task_inference.type_accuracy; the protocol's first run of each task; chance is the largest type's share):\n")
        if None in means.values():
            print("(not read: the protocol's posterior calls did not follow its chunks of tasks, e.g. episodes that end early)")
        else:
            print("| split | episodes in context | " + " | ".join(MODES) + " |")
            print("| --- | --- | " + " | ".join("---" for _ in MODES) + " |")
            for split, held in sorted(means["sample"]):
                print(f"| {split} | {held} | " + " | ".join(
                    f"{task_inference.type_accuracy(means[m][(split, held)], labels[split]):.2f}" for m in MODES) + " |")
    print(f"\nThe z it trains on (posterior from {cfg.embedding_batch_size} transitions of each train task's encoder "
          "buffer): " + ", ".join(f"{k} {v:.4f}" for k, v in trained_on.items()))


if __name__ == "__main__":
    main()
