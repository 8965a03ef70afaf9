"""make_vec(id, num_envs=N) against the two-core physics limit of its own trajectory, in one run.

The limit is raw ``mj_step(model, data, nstep=frame_skip)`` over N MjData of one model, interleaved
in one thread (set ctrl, step, next sub-env), times 2 for the two cores: no Python beyond that loop,
no thread hand-off, no gather. It replays the vector env's own trajectory: the same actions, and
each sub-env reset to the state the vector env reset it to, at the same step (recorded from one
vector env run, as ``test_env_speed.py`` does for single envs), so both simulate the same physics
(an Ant that flips costs more than one that walks). ``raw_2thr`` is that loop actually run on two
threads, half the sub-envs each: where it is well below 2 × raw, the second core was not free and
the ratio against 2 × raw understates the vector env. ``vector 1 thread / raw`` is
``make_vec(..., num_threads=1)`` against the raw loop itself: the share of one core's time that
the vector env's Python costs, which load on the other core does not move. ``Ant-v5`` and ``HalfCheetah-v5`` rows are
mtbench's vector env against gymnasium's SyncVectorEnv of those envs, same actions.

Run: ``pytest benchmarks/test_vector_limit.py -s -p no:cacheprovider`` (about five minutes on
two cores); the table is printed at the end. Ratios only, measured in alternating rounds.
"""

from __future__ import annotations

import threading

import gymnasium as gym
import mujoco
import numpy as np
import pytest

import mtbench  # noqa: F401  (registers the ids)
from benchmarks.speed import interleaved_rates

STEPS = 250  # vector steps per round: past the 200-step episodes of Wheel, HalfCheetah and Ant
SIZES = (16, 64)
TARGETS = {  # vector / (2 x raw), at 16 and at 64 sub-envs (issue 21)
    "mtbench/WheelDirGoal-v0": (0.6, 0.8), "mtbench/HalfCheetahVel-v0": (0.6, 0.8),
    "mtbench/AntDirGoal-v0": (0.6, 0.7), "mtbench/PusherBlocks-v0": (0.6, None),
}
GYMNASIUM = {"Ant-v5": "mtbench/AntDir-v0", "HalfCheetah-v5": "mtbench/HalfCheetahForwardBackward-v0"}
ROWS: list[str] = []


@pytest.fixture(scope="module", autouse=True)
def table():
    yield
    print("\n\n" + "\n".join(["| env | N | vector env steps/s | raw 1 thread | raw 2 threads | vector / (2 x raw) | "
                              "raw 2 threads / raw | vector 1 thread / raw | target |",
                              "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"] + ROWS))


def _recorded(env_id: str, num_envs: int, actions: np.ndarray) -> dict:
    """The vector env's resets in one run: {step: [(sub-env, qpos, qvel)]}, step 0 being the first reset."""
    vec = gym.make_vec(env_id, num_envs=num_envs)
    vec.reset(seed=0)
    resets = {0: [(i, env.data.qpos.copy(), env.data.qvel.copy()) for i, env in enumerate(vec.envs)]}
    for t, row in enumerate(actions):
        infos = vec.step(row)[4]
        if "_final_obs" in infos and infos["_final_obs"].any():
            resets[t + 1] = [(i, vec.envs[i].data.qpos.copy(), vec.envs[i].data.qvel.copy())
                             for i in np.flatnonzero(infos["_final_obs"])]
    vec.close()
    return resets


def _raw(model: mujoco.MjModel, frame_skip: int, num_envs: int, actions: np.ndarray, resets: dict):
    """``run(n, lo, hi)``: n steps of the raw loop over sub-envs lo..hi-1, with the recorded resets."""
    datas = [mujoco.MjData(model) for _ in range(num_envs)]
    pairs = [(data, data.ctrl) for data in datas]

    def reset(t: int, lo: int, hi: int) -> None:
        for i, qpos, qvel in resets.get(t, ()):
            if lo <= i < hi:
                mujoco.mj_resetData(model, datas[i])
                datas[i].qpos[:], datas[i].qvel[:] = qpos, qvel
                mujoco.mj_forward(model, datas[i])

    def run(n: int, lo: int = 0, hi: int = num_envs) -> None:
        step = mujoco.mj_step
        reset(0, lo, hi)
        for t in range(n):
            for (data, ctrl), action in zip(pairs[lo:hi], actions[t % len(actions), lo:hi]):
                ctrl[:] = action
                step(model, data, frame_skip)
            reset(t + 1, lo, hi)
    return run


def _stepper(env, actions: np.ndarray):
    """``run(n)``: reset ``env`` with seed 0, then n steps of ``actions`` (cycled)."""
    def run(n: int) -> None:
        env.reset(seed=0)
        for t in range(n):
            env.step(actions[t % len(actions)])
    return run


@pytest.mark.parametrize("num_envs", SIZES)
@pytest.mark.parametrize("env_id", sorted(TARGETS))
def test_vector_env_vs_two_core_physics_limit(benchmark, env_id, num_envs):
    vec = gym.make_vec(env_id, num_envs=num_envs)
    one = gym.make_vec(env_id, num_envs=num_envs, num_threads=1)
    actions = np.random.default_rng(0).uniform(-1, 1, (STEPS, *vec.action_space.shape))
    resets = _recorded(env_id, num_envs, actions)
    raw = _raw(vec.envs[0].model, vec.envs[0].frame_skip, num_envs, actions, resets)

    step_vec = _stepper(vec, actions)

    def raw_two_threads(n):
        half = num_envs // 2
        other = threading.Thread(target=raw, args=(n, half, num_envs))
        other.start()
        raw(n, 0, half)
        other.join()

    vec_rate, raw_rate = interleaved_rates(step_vec, raw, STEPS, rounds=5)
    two_rate, raw_again = interleaved_rates(raw_two_threads, raw, STEPS, rounds=3)
    one_rate, raw_one = interleaved_rates(_stepper(one, actions), raw, STEPS, rounds=3)
    ratio = vec_rate / (2 * raw_rate)
    target = TARGETS[env_id][SIZES.index(num_envs)]
    benchmark.extra_info.update(vector_steps_per_s=round(vec_rate * num_envs), raw_steps_per_s=round(raw_rate * num_envs),
                                raw_two_threads_steps_per_s=round(two_rate * num_envs), ratio=round(ratio, 3),
                                two_thread_scaling=round(two_rate / raw_again, 3), one_thread_ratio=round(one_rate / raw_one, 3),
                                target=target,
                                num_threads=len(vec._chunks))
    benchmark.pedantic(step_vec, args=(STEPS // 5,), rounds=1, iterations=1)
    vec.close()
    one.close()
    ROWS.append(f"| `{env_id}` | {num_envs} | {vec_rate * num_envs:.0f} | {raw_rate * num_envs:.0f} | "
                f"{two_rate * num_envs:.0f} | {ratio:.3f} | {two_rate / raw_again:.2f} | {one_rate / raw_one:.3f} | {target} |")
    print(f"\n{env_id} x{num_envs}: vector {vec_rate * num_envs:.0f} env steps/s, raw {raw_rate * num_envs:.0f} "
          f"(1 thread), vector / (2 x raw) {ratio:.3f} (target {target}); raw on 2 threads is "
          f"{two_rate / raw_again:.2f} x raw; vector on 1 thread / raw {one_rate / raw_one:.3f}")


@pytest.mark.parametrize("num_envs", SIZES)
@pytest.mark.parametrize("gym_id", sorted(GYMNASIUM))
def test_vector_env_vs_gymnasium_sync_vector_env(benchmark, gym_id, num_envs):
    ours = gym.make_vec(GYMNASIUM[gym_id], num_envs=num_envs)
    theirs = gym.vector.SyncVectorEnv([lambda: gym.make(gym_id) for _ in range(num_envs)],
                                      autoreset_mode=gym.vector.AutoresetMode.SAME_STEP)
    actions = np.random.default_rng(0).uniform(-1, 1, (STEPS, *ours.action_space.shape))

    ours_rate, theirs_rate = interleaved_rates(_stepper(ours, actions), _stepper(theirs, actions), STEPS // 2, rounds=5)
    ratio = ours_rate / theirs_rate
    benchmark.extra_info.update(mtbench_steps_per_s=round(ours_rate * num_envs),
                                gymnasium_steps_per_s=round(theirs_rate * num_envs), ratio=round(ratio, 3))
    benchmark.pedantic(_stepper(ours, actions), args=(STEPS // 5,), rounds=1, iterations=1)
    ours.close()
    theirs.close()
    ROWS.append(f"| `{GYMNASIUM[gym_id]}` / SyncVectorEnv `{gym_id}` | {num_envs} | {ours_rate * num_envs:.0f} | "
                f"gymnasium {theirs_rate * num_envs:.0f} | | mtbench / gymnasium {ratio:.3f} | | | |")
    print(f"\n{GYMNASIUM[gym_id]} x{num_envs}: mtbench {ours_rate * num_envs:.0f} env steps/s, gymnasium SyncVectorEnv "
          f"{gym_id} {theirs_rate * num_envs:.0f}, ratio {ratio:.3f}")
