"""A run's meta-test episodes replayed from its last checkpoint, with each reward term summed.

What a raw return does not say: whether an agent moved, and where its reward went. For each test
task it runs the adaptation protocol (``num_steps_per_eval // max_path_length`` deterministic
episodes, the prior code for the first ``num_exp_traj_eval``, then the posterior of the context so
far) and prints, per episode, the sum of every ``info["reward_*"]`` term and the torso's x
displacement. Needs the run's checkpoint, which is not committed (``reports/runs/`` holds small
files only), so it runs on the machine that trained the run:

    python reports/tools/episode_terms.py runs/pearl-AntForwardBackward-fast-s0
"""

from __future__ import annotations

import argparse
import collections
from pathlib import Path

import gymnasium as gym
import numpy as np

from baselines import runner
from baselines.sampler import context_of
from mtbench.cli import load_agent


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_dir", type=Path)
    args = parser.parse_args()
    config = runner.read_config(args.run_dir)
    algo, iteration = load_agent(config["algo"]).load(args.run_dir)
    cfg = algo.cfg
    env = gym.make(config["env"], reward_mode=cfg.reward_mode, max_episode_steps=cfg.max_path_length)
    print(f"{args.run_dir}: iteration {iteration}, {config['env']}")
    try:
        for task in algo.test_tasks:
            trajectories, code = [], None
            for episode in range(cfg.num_steps_per_eval // cfg.max_path_length):
                if len(trajectories) < cfg.num_exp_traj_eval:
                    code = algo.prior_codes(1)
                else:
                    code = algo.posterior_codes([context_of(trajectories)], previous=code)
                obs, _ = env.reset(seed=episode, options={"task": task})
                x0 = float(env.unwrapped.data.qpos[0])
                terms, arrays, done = collections.Counter(), collections.defaultdict(list), False
                while not done:
                    action = algo.act(obs[None], code, True)[0]
                    next_obs, reward, terminated, truncated, info = env.step(action)
                    terms["return"] += float(reward)
                    for key, value in info.items():
                        if key.startswith("reward_"):
                            terms[key] += float(value)
                    for key, value in (("obs", obs), ("actions", action), ("rewards", [reward]),
                                       ("next_obs", next_obs), ("terminals", [float(terminated)])):
                        arrays[key].append(np.asarray(value, dtype=np.float32))
                    obs, done = next_obs, terminated or truncated
                trajectories.append({key: np.stack(value) for key, value in arrays.items()})
                dx = float(env.unwrapped.data.qpos[0]) - x0
                sums = ", ".join(f"{key} {value:.1f}" for key, value in sorted(terms.items()))
                print(f"task {task.index} ({task.type}) episode {episode}: {len(arrays['obs'])} steps, dx {dx:+.2f}; {sums}")
    finally:
        env.close()
        algo.close()


if __name__ == "__main__":
    main()
