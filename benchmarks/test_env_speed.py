"""Single-env step rate against the physics limit of the same model, measured in one run.

The physics limit is raw ``mj_step(model, data, nstep=frame_skip)`` calls per second on a fresh
MjData of the env's own model, driven by the same actions: what an env step would cost if it did
nothing but simulate. The env is stepped as ``gym.make`` returns it (TimeLimit and gymnasium's
default wrappers included), resetting when an episode ends. Run: ``make bench``.
"""

import gymnasium as gym
import mujoco
import numpy as np
import pytest

import mtbench  # noqa: F401  (registers the ids)
from benchmarks.speed import interleaved_rates

STEPS = 4000
TARGETS = {"mtbench/WheelDirGoal-v0": 0.75}


def env_and_physics(env_id):
    env = gym.make(env_id)
    base = env.unwrapped
    actions = np.random.default_rng(0).uniform(-1, 1, (STEPS, *env.action_space.shape))
    model, data, frame_skip = base.model, mujoco.MjData(base.model), base.frame_skip

    def step_env(n):
        env.reset(seed=0)
        for i in range(n):
            _, _, terminated, truncated, _ = env.step(actions[i % STEPS])
            if terminated or truncated:
                env.reset()

    def step_physics(n):
        mujoco.mj_resetData(model, data)
        ctrl = data.ctrl
        for i in range(n):
            ctrl[:] = actions[i % STEPS]
            mujoco.mj_step(model, data, nstep=frame_skip)

    return env, step_env, step_physics


@pytest.mark.parametrize("env_id", sorted(TARGETS))
def test_single_env_step_rate_vs_physics_limit(benchmark, env_id):
    env, step_env, step_physics = env_and_physics(env_id)
    env_rate, physics_rate = interleaved_rates(step_env, step_physics, STEPS)
    ratio = env_rate / physics_rate
    benchmark.extra_info.update(env_steps_per_s=round(env_rate), physics_limit_steps_per_s=round(physics_rate),
                                ratio=round(ratio, 3), target=TARGETS[env_id])
    benchmark.pedantic(step_env, args=(STEPS,), rounds=3, iterations=1)
    env.close()
    print(f"\n{env_id}: env {env_rate:.0f} steps/s, physics limit {physics_rate:.0f} steps/s, "
          f"ratio {ratio:.3f} (target {TARGETS[env_id]})")
