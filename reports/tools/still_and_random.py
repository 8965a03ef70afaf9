"""Zero-action ("stand still") and uniform-random returns on an id's test tasks.

The references a family without a scripted oracle (the Ant) still has: on Ant-Forward-Backward
an Ant that holds still earns the survival bonus and nothing else, so a run near that return has
learned to survive, not to run. Used by ``reports/README.md`` (comparison 3).

    python reports/tools/still_and_random.py mtbench/AntForwardBackward-v0 --episodes 10
"""

from __future__ import annotations

import argparse

import gymnasium as gym
import numpy as np

import mtbench  # noqa: F401  (registers the ids)
from mtbench.rollout import episode_return, random_policy


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("env", help="an mtbench id")
    parser.add_argument("--episodes", type=int, default=10, help="episodes per task and policy")
    parser.add_argument("--max-episode-steps", type=int, default=200, help="PEARL's max_path_length")
    parser.add_argument("--reward-mode", default="original", choices=mtbench.REWARD_MODES)
    args = parser.parse_args()
    if args.episodes < 1:
        parser.error(f"--episodes must be at least 1, got {args.episodes}")
    env = gym.make(args.env, reward_mode=args.reward_mode, max_episode_steps=args.max_episode_steps)
    still = lambda obs: np.zeros(env.action_space.shape)  # noqa: E731
    print(f"{args.env} ({args.reward_mode} reward, {args.max_episode_steps}-step episodes, "
          f"{args.episodes} per task): mean ± sd [min, max]")
    print("| task | type | stand still | uniform random |\n| --- | --- | --- | --- |")
    for task in env.unwrapped.task_distribution.test_tasks:
        cells = []
        for policy in (lambda s: still, lambda s: random_policy(env, 1000 + s)):
            returns = [episode_return(env, policy(s), task, seed=s)[0] for s in range(args.episodes)]
            cells.append(f"{np.mean(returns):.1f} ± {np.std(returns):.1f} [{min(returns):.1f}, {max(returns):.1f}]")
        print(f"| {task.index} | {task.type} | {cells[0]} | {cells[1]} |")
    env.close()


if __name__ == "__main__":
    main()
