"""Where a PEARL run's task inference fails: what its posterior knows and what the policy does with it.

From a run's last checkpoint (not committed: it runs on the machine that trained the run), for its
test tasks and as many train tasks, one deterministic episode per row below, each with a
different task code z, all oracle-normalised per task:

- ``prior``: z from the prior N(0, I) (the protocol's first, exploration episode, with the run's
  ``prior_actions``; its transitions are the online context of the rows after it);
- ``online sample``: z sampled from q(z | that episode's transitions), as the meta-test protocol
  does (``num_steps_per_eval`` 600 repeats this with the context growing);
- ``online mean``: the posterior mean instead of a sample;
- ``online, train-size``: q(z | ``embedding_batch_size`` transitions drawn from that episode),
  the context size the encoder is trained with;
- ``replay context`` (train tasks only): q(z | ``embedding_batch_size`` transitions drawn from the
  task's encoder buffer), the context the SAC is trained on (oyster's "AverageTrainReturn").

And for each kind of context, what the posterior knows: the mean posterior variance, and the R²
of the task's parameter features (``TaskDistribution.task_features`` without the type one-hot:
a goal's (x, y), a direction's (cos, sin)) predicted from the posterior mean by leave-one-out
ridge regression on (mu, mu²), over the tasks of a split.

For 'goal' tasks (a 2-D ``goal`` parameter), it then splits what the posterior knows into the
goal's distance from the start and its direction (linear leave-one-out R² of each from the
posterior mean, over up to 60 train tasks with replay contexts), and asks whether the same
contexts hold the goal at all: with the original reward (−‖p′ − g‖) the goal is the least-squares
solution of the context's own transitions, given their next positions (the first two observation
entries, as in the Point and Wheel families).

Where the run's z weighs Gaussian factors by their precision (PEARL's product, with the information
bottleneck, or its mean without it, ``mean_without_bottleneck='precision'``), how it weighs the transitions: each latent dimension's effective number of transitions (Σw)²/Σw²,
w = 1/var (the context's size if the factors are equally sure, 1 if one outweighs the rest), and
the goal's R² from the product's mean against the plain mean of the same factors' means (what the
run would read without the bottleneck's weighting).

Last, whether the contexts' goal is learnable at all by an encoder of the run's shape: a fresh
encoder of the run's form (product of Gaussians, or pooled) and a linear read-out, trained *supervised* (squared error to the goal)
on replay contexts of 80% of the 'goal' train tasks, scored on the other 20% against the constant
guess; a product encoder twice, its posterior mean formed with the bottleneck (the product) and
without it (the mean of the factors' means, ``use_information_bottleneck=false``). If least squares
finds the goal and this does not, the goal is in the contexts only as a signal a network does not
pick up from so few tasks (e.g. a reward gradient across a few cm).

For a family of several types (Wheel-Dir-Goal), each kind of context also gets the type read-out:
the leave-one-out accuracy of the task's type predicted from the posterior mean (ridge regression
from (mu, mu²) onto the type one-hot, then the largest entry; chance is the largest type's share),
and a second table splits the rows by type: each type's normalised return and the linear R² of its
own parameter block from the posterior mean over that type's tasks alone (15 of a split's 30 on Wheel-Dir-Goal, so a
rough read). A low type accuracy says the posterior does not tell the types apart; a high one with
a low within-type R² says it does and cannot place the task inside a type.

Reading it: if ``replay context`` scores high where ``online`` does not, training and meta-test
contexts differ (exploration data, context size); if R² is high but the return low, z knows the
task and the policy cannot use it; if R² is low everywhere, the encoder does not infer the task.

    python reports/tools/task_inference.py runs/pearl-WheelGoal-fast-bf16-s0
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch

from baselines import runner, sampler
from baselines.networks import MIN_VARIANCE
from baselines.pearl import context_encoder, encoder_input, sample_z
from mtbench.cli import load_agent


class _Fixed:
    """A sampler agent that runs every sub-env with a given code (the told-task path of the sampler)."""

    told_task = True

    def __init__(self, algo, codes: torch.Tensor):
        self.algo, self.codes = algo, codes

    def task_codes(self, tasks):
        pad = len(tasks) - len(self.codes)
        return torch.cat([self.codes, self.codes[:1].expand(pad, -1)]) if pad > 0 else self.codes.clone()

    def act(self, obs, codes, deterministic):
        return self.algo.act(obs, codes, deterministic)


class _Exploring(_Fixed):
    """The same, with the codes as prior draws, so a run's ``prior_actions`` (uniform exploration) acts as it
    does in the protocol's exploration episodes."""

    told_task = False

    def __init__(self, algo, codes: torch.Tensor):
        super().__init__(algo, codes)
        self.prior_actions, self.prior_action_hold = algo.cfg.prior_actions, algo.cfg.prior_action_hold

    def prior_codes(self, n):
        return self.task_codes([None] * n)


def episodes(algo, tasks, codes: torch.Tensor, seed: int, exploring: bool = False) -> list[dict]:
    """One deterministic episode per task with the given codes (``exploring``: as the protocol's exploration
    episode, under the run's ``prior_actions``); the trajectories as arrays and returns."""
    out = []
    width = algo.wide_vec.num_envs
    for start in range(0, len(tasks), width):
        chunk = list(tasks[start:start + width])
        agent = (_Exploring if exploring else _Fixed)(algo, codes[start:start + width])
        trajs = sampler._run(algo.wide_vec, agent, chunk, seed + start, True, lambda i, t: len(t) >= 1, None)
        out += [{"arrays": t[0].arrays(), "return": t[0].ret} for t in trajs]
    return out


def posterior(algo, contexts: list[dict[str, np.ndarray]]) -> tuple[torch.Tensor, torch.Tensor]:
    rows = torch.as_tensor(np.stack([encoder_input(c, algo.cfg.use_next_obs_in_context) for c in contexts]))
    with torch.no_grad():
        return algo.agent.encode(rows)


def subsample(context: dict[str, np.ndarray], n: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
    idx = rng.choice(len(context["obs"]), size=min(n, len(context["obs"])), replace=False)
    return {k: v[idx] for k, v in context.items()}


def loo_ridge(x: np.ndarray, y: np.ndarray, ridge: float = 1e-2) -> np.ndarray:
    """Leave-one-out predictions of y from [1, x, x²] by ridge regression (features standardised)."""
    phi = np.concatenate([x, x ** 2], axis=1)
    phi = (phi - phi.mean(0)) / (phi.std(0) + 1e-8)
    phi = np.concatenate([np.ones((len(x), 1)), phi], axis=1)
    pred = np.zeros_like(y, dtype=np.float64)
    for i in range(len(x)):
        keep = np.arange(len(x)) != i
        a = phi[keep]
        w = np.linalg.solve(a.T @ a + ridge * np.eye(a.shape[1]), a.T @ y[keep])
        pred[i] = phi[i] @ w
    return pred


def loo_r2(x: np.ndarray, y: np.ndarray, ridge: float = 1e-2) -> float:
    """Leave-one-out R² of y from [1, x, x²] by ridge regression (features standardised)."""
    pred = loo_ridge(x, y, ridge)
    return float(1.0 - ((y - pred) ** 2).sum() / ((y - y.mean(0)) ** 2).sum())


def linear_r2(x: np.ndarray, y: np.ndarray) -> float:
    """Leave-one-out R² of y from [1, x] by least squares."""
    phi = np.concatenate([np.ones((len(x), 1)), x], axis=1)
    pred = np.zeros_like(y)
    for i in range(len(x)):
        keep = np.arange(len(x)) != i
        pred[i] = phi[i] @ np.linalg.lstsq(phi[keep], y[keep], rcond=None)[0]
    return float(1.0 - ((y - pred) ** 2).sum() / ((y - y.mean(0)) ** 2).sum())


def type_accuracy(x: np.ndarray, labels: np.ndarray, ridge: float = 1e-2) -> float:
    """Leave-one-out accuracy of integer ``labels`` predicted from x: :func:`loo_ridge` onto the labels'
    one-hot, the largest entry taken. The squares let it find a type held in the code's radius (one
    type on a ring round the other)."""
    onehot = np.eye(int(labels.max()) + 1)[labels]
    return float(np.mean(np.argmax(loo_ridge(x, onehot, ridge), axis=1) == labels))


def by_type(dist, tasks, returns: list[float], refs: list[dict], mu: torch.Tensor | None) -> list[tuple]:
    """Per type of ``tasks``: (type, number of tasks, normalised return, linear leave-one-out R² of the
    type's own parameter block from ``mu`` over its tasks alone, or None without a posterior or with
    too few tasks for the fit). The block is the parameter features that vary over the type's tasks
    (the other types' blocks are zero there)."""
    out = []
    for name in dist.types:
        rows = [i for i, t in enumerate(tasks) if t.type == name]
        if not rows:
            continue
        r2 = None
        features = np.stack([dist.task_features(tasks[i])[len(dist.types):] for i in rows])
        block = features[:, features.std(0) > 0]
        if mu is not None and block.shape[1] and len(rows) > mu.shape[1] + 2:
            r2 = linear_r2(mu.numpy()[rows], block)  # linear: a type holds half a split's tasks or fewer
        out.append((name, len(rows), normalise([returns[i] for i in rows], [refs[i] for i in rows]), r2))
    return out


def goal_from_context(next_xy: np.ndarray, rewards: np.ndarray, iterations: int = 50) -> np.ndarray:
    """The g minimising Σ (‖p′ − g‖ + r)² over a context (Gauss-Newton from the positions' mean)."""
    g = next_xy.mean(0) + 1e-3
    for _ in range(iterations):
        diff = g - next_xy
        dist = np.linalg.norm(diff, axis=1) + 1e-9
        residual = dist + rewards
        jac = diff / dist[:, None]
        g = g - np.linalg.lstsq(jac, residual, rcond=None)[0]
    return g


def goal_report(algo, cfg, rng: np.random.Generator, supervised_steps: int = 2000) -> None:
    tasks = [t for t in algo.train_tasks if "goal" in t.params][:60]
    if len(tasks) < 10:
        return
    replay = algo.enc_replay.sample([t.index for t in tasks], cfg.embedding_batch_size, rng)
    rows = torch.as_tensor(encoder_input(replay, cfg.use_next_obs_in_context))  # (tasks, n, width)
    with torch.no_grad():
        mu, _ = algo.agent.encode(rows)
    goals = np.array([t.params["goal"] for t in tasks])
    angle = np.arctan2(goals[:, 1], goals[:, 0])
    goal_r2 = linear_r2(mu.numpy(), goals)
    print(f"\n'goal' train tasks ({len(tasks)}), replay contexts of {cfg.embedding_batch_size} transitions:")
    print(f"- R² from the posterior mean: the goal's distance {linear_r2(mu.numpy(), np.linalg.norm(goals, axis=1)[:, None]):.2f}, "
          f"its direction (cos, sin) {linear_r2(mu.numpy(), np.c_[np.cos(angle), np.sin(angle)]):.2f}, "
          f"the goal (x, y) {goal_r2:.2f}")
    if cfg.encoder == "product" and (algo.agent.use_ib or algo.agent.weighted_mean):  # z weighs the factors
        with torch.no_grad():
            factor_mu, factor_var = algo.agent.encoder(rows)
        n_eff = effective_transitions(factor_var).numpy()
        print(f"- the product's weighting: a latent dimension's effective number of transitions (Σw)²/Σw², "
              f"w = 1/var, median {np.median(n_eff):.1f} of {rows.shape[1]} (10th-90th percentile "
              f"{np.percentile(n_eff, 10):.1f}-{np.percentile(n_eff, 90):.1f}); the goal (x, y)'s R² from the "
              f"product's mean {goal_r2:.2f}, from the plain mean of the same factors' means "
              f"{linear_r2(factor_mu.mean(1).numpy(), goals):.2f}")
    xy, r = replay["next_obs"][:, :, :2].astype(np.float64), replay["rewards"][:, :, 0].astype(np.float64)
    axes = np.array([np.linalg.svd(c - c.mean(0), compute_uv=False) / np.sqrt(len(c)) for c in xy])
    print(f"- the contexts' positions: spread (std) {xy.std(1).mean():.3f} m, mean distance from the start "
          f"{np.linalg.norm(xy, axis=-1).mean():.2f} m; along their main axis {np.median(axes[:, 0]):.3f} m "
          f"and across it {np.median(axes[:, 1]):.3f} m (medians)")
    if cfg.reward_mode == "original":
        errors = [np.linalg.norm(goal_from_context(xy[i], r[i]) - goals[i]) for i in range(len(tasks))]
        print(f"- the goal solved from each context's own transitions (least squares on r = −‖p′ − g‖): error median "
              f"{np.median(errors):.3f} m, 75th percentile {np.percentile(errors, 75):.3f} m")
    if supervised_steps == 0:
        return
    tasks = [t for t in algo.train_tasks if "goal" in t.params]
    # A product encoder's two posteriors: PEARL's (the factors multiplied) and the one without the bottleneck
    # (the mean of their means), trained on the same contexts; a pooled encoder's mean is the same either way.
    forms = ((True, "with the bottleneck's product of the factors"), (False, "without the bottleneck (the mean of "
             "the factors' means)")) if cfg.encoder == "product" else ((True, ""),)
    for bottleneck, form in forms:
        errors = np.array([supervised_goal_error(algo, cfg, tasks, rng, steps=supervised_steps, bottleneck=bottleneck)
                           for _ in range(3)])
        (held_out, train, constant), low, high = errors.mean(0), errors.min(0), errors.max(0)
        print(f"- a fresh encoder of this shape{', ' + form + ',' if form else ''} trained supervised to output the "
              f"goal ({supervised_steps} steps, {int(0.8 * len(tasks))} of {len(tasks)} 'goal' train tasks; the mean "
              f"[range] of 3 initialisations): squared error {train:.3f} [{low[1]:.3f}, {high[1]:.3f}] on them, "
              f"{held_out:.3f} [{low[0]:.3f}, {high[0]:.3f}] on the others (the constant guess: {constant:.3f})")


def effective_transitions(var: torch.Tensor) -> torch.Tensor:
    """How many of a context's transitions a product of Gaussian factors listens to, per latent dimension:
    (Σw)² / Σw² with w = 1/var over the context's factors (var of shape (tasks, n, d) -> (tasks, d)); n where
    every factor is as sure as the others, 1 where one outweighs the rest."""
    w = torch.reciprocal(var.clamp(min=MIN_VARIANCE))  # the floor product_of_gaussians puts under it
    return w.sum(dim=1) ** 2 / (w ** 2).sum(dim=1)


def supervised_goal_error(algo, cfg, tasks, rng: np.random.Generator, steps: int = 2000,
                          lr: float = 1e-3, bottleneck: bool = True) -> tuple[float, float, float]:
    """Held-out squared error of a fresh encoder (the run's shape) trained to output the goal from replay
    contexts, supervised; returns (held-out MSE, train MSE, the constant guess's held-out MSE). ``bottleneck``:
    the posterior mean as the information bottleneck forms it (a product encoder's factors multiplied, each
    weighted by its precision), or without it (the mean of the factors' means, all weighted alike)."""
    goals = torch.tensor(np.array([t.params["goal"] for t in tasks]), dtype=torch.float32)
    indices = [t.index for t in tasks]
    n_train = int(0.8 * len(tasks))

    def contexts(rows: np.ndarray) -> torch.Tensor:
        replay = algo.enc_replay.sample([indices[i] for i in rows], cfg.embedding_batch_size, rng)
        return torch.as_tensor(encoder_input(replay, cfg.use_next_obs_in_context))  # (rows, n, width)

    seed = int(rng.integers(2**31))
    width = algo.agent.encoder.net.weights[0].shape[1]
    encoder = context_encoder(width, (cfg.encoder_size,) * 3, cfg.latent_size, cfg,  # the run's form of q(z|c)
                              torch.Generator().manual_seed(seed))
    with torch.random.fork_rng():  # torch's Linear initialises from the global generator
        torch.manual_seed(seed)
        head = torch.nn.Linear(cfg.latent_size, goals.shape[1])
    opt = torch.optim.Adam(list(encoder.parameters()) + list(head.parameters()), lr=lr)
    for _ in range(steps):
        rows = rng.choice(n_train, min(16, n_train))
        loss = (head(encoder.posterior(contexts(rows), bottleneck)[0]) - goals[rows]).pow(2).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
    with torch.no_grad():
        def error(rows):
            return float((head(encoder.posterior(contexts(rows), bottleneck)[0]) - goals[rows]).pow(2).mean())
        held_out, train = np.arange(n_train, len(tasks)), np.arange(n_train)
        constant = float((goals[held_out] - goals[:n_train].mean(0)).pow(2).mean())
        return error(held_out), error(train), constant


def normalise(returns: list[float], refs: list[dict]) -> float:
    return float(np.mean([(r - t["random"]) / (t["oracle"] - t["random"]) for r, t in zip(returns, refs)]))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_dir", type=Path)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--supervised-steps", type=int, default=2000,
                        help="gradient steps of the supervised encoder check (0: skip it)")
    args = parser.parse_args()
    config = runner.read_config(args.run_dir)
    algo, iteration = load_agent(config["algo"]).load(args.run_dir, device="cpu")  # it feeds the agent host tensors
    cfg = algo.cfg
    torch.set_num_threads(1)
    rng = np.random.default_rng(args.seed)
    algo.torch_gen.manual_seed(args.seed)
    n_types = len(algo.dist.types)
    print(f"{args.run_dir}: {config['algo']} on {config['env']} ({cfg.reward_mode}), iteration {iteration}, "
          f"context size in training {cfg.embedding_batch_size}")
    several = n_types > 1
    print("| split | z from | normalised return | mean posterior variance | R² of the task parameters from mu |"
          + (" type read-out from mu (LOO accuracy) |" if several else ""))
    print("| --- | --- | --- | --- | --- |" + (" --- |" if several else ""))
    typed = []
    try:
        for split, tasks in (("test", algo.eval_test_tasks), ("train", algo.eval_train_tasks)):
            refs = runner.reference_returns(config["env"], cfg.reward_mode, tasks, cfg.max_path_length)["tasks"]
            params = np.stack([algo.dist.task_features(t)[n_types:] for t in tasks])
            rows = []
            explore = episodes(algo, tasks, algo.prior_codes(len(tasks)), args.seed, exploring=True)
            rows.append(("prior", [e["return"] for e in explore], None, None))
            online = [e["arrays"] for e in explore]
            mu, var = posterior(algo, online)
            rows.append(("online sample", [e["return"] for e in episodes(algo, tasks, sample_z(mu, var, algo.torch_gen),
                                                                         args.seed + 100)], mu, var))
            rows.append(("online mean", [e["return"] for e in episodes(algo, tasks, mu, args.seed + 100)], mu, var))
            mu_s, var_s = posterior(algo, [subsample(c, cfg.embedding_batch_size, rng) for c in online])
            rows.append(("online, train-size", [e["return"] for e in episodes(algo, tasks, sample_z(mu_s, var_s, algo.torch_gen),
                                                                              args.seed + 100)], mu_s, var_s))
            if split == "train":
                replay = algo.enc_replay.sample([t.index for t in tasks], cfg.embedding_batch_size, rng)
                mu_r, var_r = posterior(algo, [{k: v[i] for k, v in replay.items()} for i in range(len(tasks))])
                rows.append(("replay context", [e["return"] for e in episodes(algo, tasks, sample_z(mu_r, var_r, algo.torch_gen),
                                                                              args.seed + 100)], mu_r, var_r))
            labels = np.array([algo.dist.types.index(t.type) for t in tasks])
            for name, returns, m, v in rows:
                info = ("", "") if m is None else (f"{float(v.mean()):.4f}", f"{loo_r2(m.numpy(), params):.2f}")
                accuracy = "" if m is None or not several else f"{type_accuracy(m.numpy(), labels):.2f}"
                print(f"| {split} | {name} | {normalise(returns, refs):.3f} | {info[0]} | {info[1]} |"
                      + (f" {accuracy} |" if several else ""))
                typed += [(split, name, *row) for row in by_type(algo.dist, tasks, returns, refs, m)]
        if several:
            print("\nBy type (linear leave-one-out R² of the type's own parameter block from mu, over that type's "
                  "tasks alone: few tasks, so a rough read):\n")
            print("| split | z from | type | tasks | normalised return | R² of its parameters from mu |")
            print("| --- | --- | --- | --- | --- | --- |")
            for split, name, kind, n, score, r2 in typed:
                print(f"| {split} | {name} | {kind} | {n} | {score:.3f} | {'' if r2 is None else f'{r2:.2f}'} |")
        goal_report(algo, cfg, rng, args.supervised_steps)
    finally:
        algo.close()


if __name__ == "__main__":
    main()
