"""Where a told-task agent's 'goal' episodes end: does it reach the goal's tolerance, and stay?

For known-task SAC (the upper bound; any agent with ``told_task``), from a run's last checkpoint:
one deterministic episode per 'goal' test task, and per task the goal's distance from the start,
the closest the body came, where it ended, the fraction of steps within the family's
``goal_tolerance`` and the return. The body's position is the first two observation entries (the
Point and Wheel families).

    python reports/tools/goal_stops.py runs/kt-WheelDirGoal-balanced-fast-s0
"""

from __future__ import annotations

import argparse
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch

from baselines import runner, sampler
from mtbench.cli import load_agent


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_dir", type=Path)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    config = runner.read_config(args.run_dir)
    algo, iteration = load_agent(config["algo"]).load(args.run_dir, device="cpu")
    if not getattr(algo, "told_task", False):
        raise SystemExit(f"{args.run_dir} is a {config['algo']} run; this probe replays told-task agents "
                         "(known-task-sac) only")
    torch.set_num_threads(1)
    env = gym.make(config["env"])
    tolerance = env.unwrapped.goal_tolerance
    env.close()
    tasks = [t for t in algo.eval_test_tasks if t.type == "goal"]
    rows = []
    try:
        width = algo.wide_vec.num_envs
        for start in range(0, len(tasks), width):
            chunk = tasks[start:start + width]
            trajs = sampler._run(algo.wide_vec, algo, chunk, args.seed + start, True, lambda i, t: len(t) >= 1, None)
            for task, (traj,) in zip(chunk, trajs):
                goal = np.asarray(task.params["goal"])
                distance = np.linalg.norm(traj.arrays()["next_obs"][:, :2] - goal, axis=1)
                rows.append((np.linalg.norm(goal), distance.min(), distance[-1], (distance <= tolerance).mean(), traj.ret))
    finally:
        algo.close()
    rows = np.array(sorted(rows))
    print(f"{args.run_dir}: {config['algo']} on {config['env']} ({algo.cfg.reward_mode}), iteration {iteration}, "
          f"goal tolerance {tolerance} m")
    print("| goal's distance (m) | closest (m) | at the end (m) | steps within tolerance | return |")
    print("| --- | --- | --- | --- | --- |")
    for row in rows:
        print("| " + " | ".join(f"{v:.2f}" for v in row) + " |")
    print(f"\nmedian closest {np.median(rows[:, 1]):.2f} m, median at the end {np.median(rows[:, 2]):.2f} m; "
          f"tasks whose goal was reached: {int((rows[:, 1] <= tolerance).sum())} of {len(rows)}")


if __name__ == "__main__":
    main()
