"""Families that wrap a package's own envs, against that package's env stepped directly, in one run.

Meta-World: ``gym.make("mtbench/MetaWorldReachPush-v0")`` (TimeLimit included) on a reach and a
push task against the same Meta-World env class with the same task (``metaworld.ML1``), stepped
directly with the same actions, resetting every 500 steps. dm-control: ``mtbench/DMCWalker-v0``
against ``dm_control.suite.load("walker", "walk")`` started from the same state, resetting every
1000 steps; and the walker's physics limit (``physics.step`` for the control step's substeps, no
observation or reward) on the same trajectory. Target
for both wrappers: at least 0.95 of the package's own env. Run: ``make bench``.
"""

import gymnasium as gym
import numpy as np
import pytest

import mtbench  # noqa: F401  (registers the ids)
from benchmarks.speed import interleaved_rates

STEPS = 2000
TARGET = 0.95


def _looped(step, reset, horizon, actions):
    def run(n):
        reset()
        for i in range(n):
            if i and i % horizon == 0:
                reset()
            step(actions[i % len(actions)])
    return run


@pytest.mark.parametrize("task_type", ["reach-v3", "push-v3"])
def test_metaworld_vs_metaworlds_own_env(benchmark, task_type):
    metaworld = pytest.importorskip("metaworld")
    ours = gym.make("mtbench/MetaWorldReachPush-v0")
    task = next(t for t in ours.unwrapped.task_distribution.train_tasks if t.type == task_type)
    bench = metaworld.ML1(task_type, seed=0)
    theirs = bench.train_classes[task_type]()
    theirs.set_task(bench.train_tasks[0])
    actions = np.random.default_rng(0).uniform(-1, 1, (STEPS, 4))
    subject = _looped(ours.step, lambda: ours.reset(seed=0, options={"task": task}), 500, actions)
    reference = _looped(theirs.step, theirs.reset, 500, actions)
    ours_rate, theirs_rate = interleaved_rates(subject, reference, STEPS)
    ratio = ours_rate / theirs_rate
    benchmark.extra_info.update(mtbench_steps_per_s=round(ours_rate), metaworld_steps_per_s=round(theirs_rate),
                                ratio=round(ratio, 3), target=TARGET)
    benchmark.pedantic(subject, args=(STEPS,), rounds=3, iterations=1)
    print(f"\nMeta-World {task_type}: mtbench {ours_rate:.0f} steps/s, Meta-World's env {theirs_rate:.0f} steps/s, "
          f"ratio {ratio:.3f} (target {TARGET})")
    ours.close()
    theirs.close()


def test_dmc_walker_vs_dm_controls_own_env(benchmark):
    suite = pytest.importorskip("dm_control.suite")
    ours = gym.make("mtbench/DMCWalker-v0")
    task = next(t for t in ours.unwrapped.task_distribution.train_tasks if t.type == "walk")
    theirs = suite.load("walker", "walk", task_kwargs={"random": 0})
    actions = np.random.default_rng(0).uniform(-1, 1, (STEPS, 6))
    ours.reset(seed=0, options={"task": task})
    start = ours.unwrapped.physics.get_state().copy()

    def reset_theirs():  # the same start as ours, so both simulate the same trajectory (contacts cost)
        theirs.reset()
        with theirs.physics.reset_context():
            theirs.physics.set_state(start)

    subject = _looped(ours.step, lambda: ours.reset(seed=0, options={"task": task}), 1000, actions)
    reference = _looped(theirs.step, reset_theirs, 1000, actions)
    physics, substeps = ours.unwrapped.physics, ours.unwrapped._n_sub_steps

    def limit(n):
        ours.reset(seed=0, options={"task": task})
        for i in range(n):
            if i and i % 1000 == 0:
                ours.reset(seed=0, options={"task": task})
            physics.set_control(actions[i % STEPS])
            physics.step(substeps)

    ours_rate, theirs_rate = interleaved_rates(subject, reference, STEPS)
    _, limit_rate = interleaved_rates(subject, limit, STEPS, rounds=3)
    ratio = ours_rate / theirs_rate
    benchmark.extra_info.update(mtbench_steps_per_s=round(ours_rate), dm_control_steps_per_s=round(theirs_rate),
                                ratio=round(ratio, 3), target=TARGET, physics_ratio=round(ours_rate / limit_rate, 3))
    benchmark.pedantic(subject, args=(STEPS,), rounds=3, iterations=1)
    print(f"\nDMC walker: mtbench {ours_rate:.0f} steps/s, dm-control's env {theirs_rate:.0f} steps/s, "
          f"ratio {ratio:.3f} (target {TARGET}); physics limit {limit_rate:.0f} steps/s, "
          f"ratio {ours_rate / limit_rate:.3f}")
    ours.close()
