"""Which part of PEARL's context row keeps a supervised encoder from learning WheelGoal's goal?

PEARL's encoder reads rows (s, a, r) of 10 + 2 + 1 numbers. On synthetic rows (x, y, −‖p − g‖)
the same encoder learns the goal from a cloud of positions as tight as 0.14 m (held-out squared
error 0.12 of 2.27, ``synthetic_contexts.py``), but from the real contexts of a run with held
uniform exploration (``prior_actions=uniform``, ``prior_action_hold=25``), which locate the goal
to 5 cm by least squares, it reaches only 1.56 of 2.19 (``task_inference.py``). This probe
collects such contexts from the environment itself: for each of WheelGoal's 150 train tasks, four
200-step episodes of uniform actions, each draw held 25 steps, what a run's prior-z collection
stores in the encoder's buffer. It then trains the encoder of a `fast` run's shape (product of
Gaussians, three 200-wide layers, latent 5) and a linear read-out, supervised, to output the goal
from 64 transitions of a task (2000 Adam steps at 1e-3 on 16 tasks each; 120 train goals, scored
on the other 30 against the constant guess), with the row made of:

- ``s, a, r``: PEARL's row, as the run's encoder reads it;
- ``s, a, r standardised``: the same, each column shifted and scaled by its mean and standard
  deviation over the whole buffer (what a running input normaliser does);
- ``x', y', r``: the position after the step (which the distance reward is of) and the reward;
- ``x', y', r + ctrl``: the same with the control cost added back (the bare distance, as the
  synthetic rows);
- ``s, a, r, s' standardised``: the row with ``use_next_obs_in_context``, standardised;

then PEARL's row with 4× the steps (8000: is it the training that is short?), and with 880 more
train goals drawn from the distribution beside the 120 (contexts collected anew for all 1030 tasks;
is it the number of train tasks?); and then, on PEARL's own row, the pooled encoder (``encoder='pooled'``,
:class:`baselines.networks.PooledContextEncoder`: the mean of per-transition features, then an
MLP to one Gaussian) of the same widths in place of the product of Gaussians.

Three initialisations each. Output: ``context_inputs.txt`` beside it.

    python reports/yardstick/probes/context_inputs.py
"""

import gymnasium as gym
import numpy as np
import torch

import mtbench
from baselines.networks import ContextEncoder, PooledContextEncoder

EPISODES, LENGTH, HOLD, CONTEXT = 4, 200, 25, 64


def collect(seed: int, extra_goals: int = 0) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Goals (tasks, 2) and per-task transitions (tasks, EPISODES * LENGTH, ...) of held uniform actions, for
    WheelGoal's 150 train tasks, then ``extra_goals`` more drawn from its distribution."""
    single = gym.make("mtbench/WheelGoal-v0")
    dist = single.unwrapped.task_distribution
    tasks = list(dist.train_tasks) + (list(dist.sample(extra_goals, seed=seed)) if extra_goals else [])
    single.close()
    env = gym.make_vec("mtbench/WheelGoal-v0", num_envs=len(tasks))
    low, high = env.single_action_space.low, env.single_action_space.high
    rng = np.random.default_rng(seed)
    rows: dict[str, list] = {"obs": [], "actions": [], "rewards": [], "next_obs": [], "ctrl": []}
    for episode in range(EPISODES):
        obs, _ = env.reset(seed=seed * 100 + episode, options={"tasks": list(tasks)})
        for t in range(LENGTH):
            if t % HOLD == 0:
                actions = low + (high - low) * rng.random((len(tasks), len(low)))
            next_obs, rewards, _, _, info = env.step(actions)
            for key, value in (("obs", obs), ("actions", actions), ("rewards", rewards[:, None]),
                               ("next_obs", next_obs), ("ctrl", info["reward_ctrl"][:, None])):
                rows[key].append(np.asarray(value, dtype=np.float32).copy())
            obs = next_obs
    env.close()
    goals = np.array([t.params["goal"] for t in tasks], dtype=np.float32)
    return goals, {k: np.stack(v, axis=1) for k, v in rows.items()}


def row_variants(data: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    def standardised(x):
        flat = x.reshape(-1, x.shape[-1])
        return (x - flat.mean(0)) / (flat.std(0) + 1e-6)

    sar = np.concatenate([data["obs"], data["actions"], data["rewards"]], -1)
    sars = np.concatenate([sar, data["next_obs"]], -1)
    xy = data["next_obs"][..., :2]
    return {"s, a, r": sar,
            "s, a, r standardised": standardised(sar),
            "x', y', r": np.concatenate([xy, data["rewards"]], -1),
            "x', y', r + ctrl": np.concatenate([xy, data["rewards"] - data["ctrl"]], -1),
            "s, a, r, s' standardised": standardised(sars)}


def held_out_error(rows: np.ndarray, goals: np.ndarray, seed: int, encoder_class=ContextEncoder,
                   steps: int = 2000, extra_train: int = 0) -> tuple[float, float, float]:
    """(held-out MSE, train MSE, constant guess's held-out MSE) of a fresh encoder trained supervised on
    tasks 0-119 and the ``extra_train`` tasks from 150 on, held out on tasks 120-149 (its train MSE on
    fresh contexts of tasks 0-119)."""
    rng = np.random.default_rng(seed)
    rows_t, goals_t = torch.as_tensor(rows), torch.as_tensor(goals)
    n_train = 120
    train_tasks = np.concatenate([np.arange(n_train), 150 + np.arange(extra_train)])
    encoder = encoder_class(rows.shape[-1], (200,) * 3, 5, torch.Generator().manual_seed(seed))
    with torch.random.fork_rng():  # torch's Linear initialises from the global generator
        torch.manual_seed(seed)
        head = torch.nn.Linear(5, 2)
    opt = torch.optim.Adam(list(encoder.parameters()) + list(head.parameters()), lr=1e-3)

    def loss_of(tasks: np.ndarray) -> torch.Tensor:
        picks = torch.as_tensor(rng.integers(rows.shape[1], size=(len(tasks), CONTEXT)))
        context = rows_t[torch.as_tensor(tasks)[:, None], picks]
        return (head(encoder.posterior(context, True)[0]) - goals_t[tasks]).pow(2).mean()

    for _ in range(steps):
        loss = loss_of(rng.choice(train_tasks, 16))
        opt.zero_grad()
        loss.backward()
        opt.step()
    with torch.no_grad():
        held_out = np.arange(n_train, 150)
        constant = float(((goals[held_out] - goals[:n_train].mean(0)) ** 2).mean())
        return float(loss_of(held_out)), float(loss_of(np.arange(n_train))), constant


def main() -> None:
    torch.set_num_threads(1)
    goals, data = collect(seed=0)
    spread = np.linalg.norm(data["next_obs"][..., :2], axis=-1)
    print(f"{len(goals)} tasks, {data['obs'].shape[1]} transitions each; mean distance from the start "
          f"{np.median(spread.mean(1)):.3f} m (median over tasks); column std of s, a, r: "
          + " ".join(f"{s:.2f}" for s in np.concatenate([data['obs'], data['actions'], data['rewards']], -1)
                     .reshape(-1, 13).std(0)), flush=True)
    variants = row_variants(data)
    more_goals, more_data = collect(seed=0, extra_goals=880)
    # (encoder, row, its rows, goals, Adam steps, extra train goals)
    runs = [("product of Gaussians", name, rows, goals, 2000, 0) for name, rows in variants.items()]
    runs += [("product of Gaussians", "s, a, r", variants["s, a, r"], goals, 8000, 0),
             ("product of Gaussians", "s, a, r, 1000 train goals", row_variants(more_data)["s, a, r"], more_goals, 2000, 880),
             ("pooled", "s, a, r", variants["s, a, r"], goals, 2000, 0)]
    for encoder_name, name, rows, g, steps, extra in runs:
        encoder_class = PooledContextEncoder if encoder_name == "pooled" else ContextEncoder
        errors = [held_out_error(rows, g, seed, encoder_class, steps, extra) for seed in range(3)]
        held, train = np.array([e[0] for e in errors]), np.array([e[1] for e in errors])
        print(f"{encoder_name:20s} {name:26s} {steps:5d} steps: held-out squared error {held.mean():.3f} "
              f"({held.min():.3f}-{held.max():.3f}), train {train.mean():.3f}; constant guess {errors[0][2]:.3f}",
              flush=True)


if __name__ == "__main__":
    main()
