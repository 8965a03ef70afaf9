"""make_vec(..., num_envs=16) against 16 single mtbench envs stepped in a Python loop, in one run.

Both sides use the same actions and count env steps (sub-env steps) per second. Run: ``make bench``.
"""

import gymnasium as gym
import numpy as np
import pytest

import mtbench  # noqa: F401  (registers the ids)
from benchmarks.speed import interleaved_rates

NUM_ENVS = 16
STEPS = 300  # vector steps per round: 4800 env steps
TARGETS = {"mtbench/AntDirGoal-v0": 1.5, "mtbench/HalfCheetahVel-v0": None, "mtbench/WheelDirGoal-v0": None}


@pytest.mark.parametrize("env_id", sorted(TARGETS))
def test_vector_env_vs_loop_of_single_envs(benchmark, env_id):
    vec = gym.make_vec(env_id, num_envs=NUM_ENVS)
    singles = [gym.make(env_id) for _ in range(NUM_ENVS)]
    actions = np.random.default_rng(0).uniform(-1, 1, (STEPS, *vec.action_space.shape))

    def step_vec(n):
        vec.reset(seed=0)
        for t in range(n):
            vec.step(actions[t % STEPS])

    def step_loop(n):
        for i, env in enumerate(singles):
            env.reset(seed=i)
        for t in range(n):
            row = actions[t % STEPS]
            for i, env in enumerate(singles):
                _, _, terminated, truncated, _ = env.step(row[i])
                if terminated or truncated:
                    env.reset()

    vec_rate, loop_rate = interleaved_rates(step_vec, step_loop, STEPS, rounds=5)
    ratio = vec_rate / loop_rate
    benchmark.extra_info.update(vector_steps_per_s=round(vec_rate * NUM_ENVS), loop_steps_per_s=round(loop_rate * NUM_ENVS),
                                ratio=round(ratio, 3), target=TARGETS[env_id])
    benchmark.pedantic(step_vec, args=(STEPS,), rounds=2, iterations=1)
    vec.close()
    for env in singles:
        env.close()
    print(f"\n{env_id} x{NUM_ENVS}: vector {vec_rate * NUM_ENVS:.0f} env steps/s, loop {loop_rate * NUM_ENVS:.0f}, "
          f"ratio {ratio:.3f} (target {TARGETS[env_id]})")
