"""Single-env step rate against the physics limit of the same model and trajectory, in one run.

The physics limit is raw ``mj_step(model, data, nstep=frame_skip)`` calls per second on a fresh
MjData of the env's own model, fed the same actions and reset to the same states at the same
steps as the env (recorded from one env run), so both sides simulate the very same trajectory:
an Ant that flips over costs more physics per step than one that walks, and a fair limit must
see the same flips. The env is stepped as ``gym.make`` returns it (TimeLimit included), resetting
when an episode ends. Run: ``make bench``.
"""

import gymnasium as gym
import mujoco
import numpy as np
import pytest

import mtbench  # noqa: F401  (registers the ids)
from benchmarks.speed import interleaved_rates

STEPS = 4000
TARGETS = {"mtbench/WheelDirGoal-v0": 0.75, "mtbench/AntDirGoal-v0": 0.9, "mtbench/AntDir-v0": 0.9,
           "mtbench/HalfCheetahVel-v0": 0.85, "mtbench/PusherBlocks-v0": 0.85}


def env_and_physics(env_id):
    env = gym.make(env_id)
    base = env.unwrapped
    actions = np.random.default_rng(0).uniform(-1, 1, (STEPS, *env.action_space.shape))

    def step_env(n, record=None):
        env.reset(seed=0)
        if record is not None:
            record[0] = (base.data.qpos.copy(), base.data.qvel.copy())
        for i in range(n):
            _, _, terminated, truncated, _ = env.step(actions[i % STEPS])
            if terminated or truncated:
                env.reset()
                if record is not None:
                    record[i + 1] = (base.data.qpos.copy(), base.data.qvel.copy())

    resets: dict = {}
    step_env(STEPS, record=resets)
    model, data, frame_skip = base.model, mujoco.MjData(base.model), base.frame_skip

    def step_physics(n):
        ctrl = data.ctrl
        for i in range(n):
            if i in resets:
                mujoco.mj_resetData(model, data)
                data.qpos[:], data.qvel[:] = resets[i]
                mujoco.mj_forward(model, data)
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


def test_ant_vs_gymnasium_ant_v5(benchmark):
    """mtbench's Ant against gymnasium's Ant-v5 (same model, same actions), each as gym.make returns it."""
    ours = gym.make("mtbench/AntDir-v0")
    theirs = gym.make("Ant-v5")
    actions = np.random.default_rng(0).uniform(-1, 1, (STEPS, 8))

    def stepper(env):
        def run(n):
            env.reset(seed=0)
            for i in range(n):
                _, _, terminated, truncated, _ = env.step(actions[i % STEPS])
                if terminated or truncated:
                    env.reset()
        return run

    ours_rate, theirs_rate = interleaved_rates(stepper(ours), stepper(theirs), STEPS // 2)
    ratio = ours_rate / theirs_rate
    benchmark.extra_info.update(mtbench_steps_per_s=round(ours_rate), gymnasium_steps_per_s=round(theirs_rate),
                                ratio=round(ratio, 3), target=1.1)
    benchmark.pedantic(stepper(ours), args=(STEPS // 2,), rounds=3, iterations=1)
    print(f"\nAnt: mtbench {ours_rate:.0f} steps/s, gymnasium Ant-v5 {theirs_rate:.0f} steps/s, ratio {ratio:.3f} (target 1.1)")
