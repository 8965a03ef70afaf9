"""How far does uniform random exploration move the Wheel, with each draw held for k steps?

For 20 WheelGoal tasks, two 200-step episodes (the protocol's two exploration episodes) of uniform
random actions, each draw held for ``hold`` steps (PEARL's ``prior_actions='uniform'`` and
``prior_action_hold``); 64 of the 400 next positions drawn as a training context, and their
spread along and across their main axis (singular values / sqrt(n)) and mean distance from the
start, medians over tasks: the quantities ``reports/tools/task_inference.py`` prints for a run's
contexts. Output: ``exploration_noise.txt`` beside it.

    python reports/yardstick/probes/exploration_noise.py
"""

import gymnasium as gym
import numpy as np

import mtbench  # noqa: F401  (registers the ids)


def main() -> None:
    env = gym.make("mtbench/WheelGoal-v0")
    rng = np.random.default_rng(0)
    low, high = env.action_space.low, env.action_space.high
    for hold in (1, 10, 25, 50, 100, 200):
        along, across, dist = [], [], []
        for task in range(20):
            positions = []
            for episode in range(2):
                obs, _ = env.reset(seed=task * 10 + episode)
                for t in range(200):
                    if t % hold == 0:
                        action = low + (high - low) * rng.random(len(low))
                    obs, *_ = env.step(action)
                    positions.append(obs[:2].copy())
            p = np.array(positions)[rng.choice(400, 64, replace=False)]
            s = np.linalg.svd(p - p.mean(0), compute_uv=False) / np.sqrt(len(p))
            along.append(s[0])
            across.append(s[1])
            dist.append(np.linalg.norm(p, axis=1).mean())
        print(f"hold {hold:3d}: along {np.median(along):.3f} m, across {np.median(across):.3f} m, "
              f"mean distance from the start {np.median(dist):.3f} m", flush=True)
    env.close()


if __name__ == "__main__":
    main()
