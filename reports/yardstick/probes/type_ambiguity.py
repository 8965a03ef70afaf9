"""Can an exploration context tell a balanced 'goal' task from a 'dir' task? Wheel-Dir-Goal, no agent.

The balanced 'goal' reward is progress towards the goal, (‖p₀ − g‖ − ‖p₁ − g‖)/dt outside the goal
(``mtbench.tasks.planar``), and a 'dir' task's is progress along its direction, (p₁ − p₀)·u(θ)/dt:
far from the goal the two agree for θ the goal's bearing. This measures how far they agree on the
contexts PEARL's encoder sees: for every 'goal' task of ``mtbench/WheelDirGoal-v0`` (balanced),
two exploration episodes as the belief runs collect them (uniform actions, each held 25 steps, 200
steps), then the 'dir' task that best explains the episode's rewards (θ on a 1° grid, least
squares on the rewards without the control cost, which both types share). Printed per episode
and summarised: the share of the goal rewards' variance that the best 'dir' task explains (R²),
how far its θ is from the goal's bearing, and how close the episode came to the goal. An R² near 1
means the context holds next to nothing that says 'goal' rather than 'dir'. Output:
``type_ambiguity.txt`` beside it.

    python reports/yardstick/probes/type_ambiguity.py
"""

import gymnasium as gym
import numpy as np

import mtbench  # noqa: F401  (registers the ids)

ENV_ID = "mtbench/WheelDirGoal-v0"
HOLD, EPISODES, STEPS = 25, 2, 200


def exploration(env, task, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """One episode of uniform actions held ``HOLD`` steps: the chassis positions (STEPS + 1, 2) and the
    rewards without the control cost."""
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed, options={"task": task})
    positions, rewards = [obs[:2].copy()], []
    low, high = env.action_space.low, env.action_space.high
    for t in range(STEPS):
        if t % HOLD == 0:
            action = rng.uniform(low, high).astype(np.float32)
        obs, reward, terminated, truncated, info = env.step(action)
        positions.append(obs[:2].copy())
        rewards.append(reward - info["reward_ctrl"])
        if terminated or truncated:
            break
    return np.array(positions, dtype=np.float64), np.array(rewards, dtype=np.float64)


def best_direction(positions: np.ndarray, rewards: np.ndarray, dt: float) -> tuple[float, float]:
    """The 'dir' task's θ whose rewards (p₁ − p₀)·u(θ)/dt best fit ``rewards`` (1° grid), and the R² it leaves."""
    velocity = np.diff(positions, axis=0) / dt
    thetas = np.deg2rad(np.arange(360.0))
    predicted = velocity @ np.stack([np.cos(thetas), np.sin(thetas)])  # (steps, 360)
    sse = ((predicted - rewards[:, None]) ** 2).sum(0)
    best = int(np.argmin(sse))
    return float(thetas[best]), float(1.0 - sse[best] / ((rewards - rewards.mean()) ** 2).sum())


def main() -> None:
    env = gym.make(ENV_ID, reward_mode="balanced", max_episode_steps=STEPS)
    base = env.unwrapped
    dist = base.task_distribution
    dt = base.dt
    tasks = [t for t in list(dist.train_tasks) + list(dist.test_tasks) if t.type == "goal"]
    print(f"{ENV_ID} (balanced): {len(tasks)} 'goal' tasks (train and test), {EPISODES} exploration episodes each "
          f"(uniform actions held {HOLD} steps, {STEPS} steps), each fitted by the best 'dir' task\n")
    rows = []
    for task in tasks:
        goal = np.asarray(task.params["goal"], dtype=np.float64)
        for e in range(EPISODES):
            positions, rewards = exploration(env, task, seed=1000 * task.index + e + (0 if task.split == "train" else 500))
            theta, r2 = best_direction(positions, rewards, dt)
            bearing = np.arctan2(goal[1] - positions[0, 1], goal[0] - positions[0, 0])
            off = abs((np.rad2deg(theta - bearing) + 180.0) % 360.0 - 180.0)
            closest = float(np.linalg.norm(positions - goal, axis=1).min())
            rows.append((np.linalg.norm(goal - positions[0]), closest, r2, off))
    env.close()
    rows = np.array(rows)
    print("| goal's distance from the start (m) | episodes | closest approach (m), median | R² of the goal rewards by the best 'dir' task: median [10th, 90th percentile] | best θ off the goal's bearing (°), median |")
    print("| --- | --- | --- | --- | --- |")
    for low, high in ((0.0, 1.0), (1.0, 2.0), (2.0, 3.01), (0.0, 3.01)):
        sel = rows[(rows[:, 0] >= low) & (rows[:, 0] < high)]
        if len(sel):
            name = "all" if (low, high) == (0.0, 3.01) else f"{low:.0f}-{min(high, 3.0):.0f}"
            print(f"| {name} | {len(sel)} | {np.median(sel[:, 1]):.2f} | {np.median(sel[:, 2]):.3f} "
                  f"[{np.percentile(sel[:, 2], 10):.3f}, {np.percentile(sel[:, 2], 90):.3f}] | {np.median(sel[:, 3]):.1f} |")


if __name__ == "__main__":
    main()
