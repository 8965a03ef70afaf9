"""A Modular PEARL iteration against a PEARL iteration, same preset, env and seed, in one run.

Both agents run the ``fast`` preset on ``mtbench/WheelDirGoal-v0`` (Modular PEARL with the paper's
2 nodes and 2 edge types, 16 structures), with fewer gradient steps per iteration so that a round
takes seconds; the ratio of whole iterations (collection, with Modular PEARL's annealing chains,
and gradient steps, with its annealing step and graph-encoder step) is what the issue's 1.3×
target is about. Run: ``make bench``.
"""

import torch

from baselines import modular_pearl, pearl
from benchmarks.speed import interleaved_rates

ENV = "mtbench/WheelDirGoal-v0"
SETTINGS = {"num_train_steps_per_itr": "100", "num_initial_steps": "200"}


def test_modular_iteration_vs_pearl_iteration(benchmark):
    torch.set_num_threads(1)
    ours = modular_pearl.ModularPEARL(ENV, modular_pearl.make_config(ENV, "fast", SETTINGS), seed=0)
    reference = pearl.PEARL(ENV, pearl.make_config(ENV, "fast", SETTINGS), seed=0)
    counters = {"ours": 0, "reference": 0}
    try:
        for algo in (ours, reference):  # the initial collection, and a first Δ history for the chains
            algo.iteration(0)

        def run(algo, key):
            def step(n):
                for _ in range(max(1, n)):
                    counters[key] += 1
                    algo.iteration(counters[key])
            return step

        ours_rate, reference_rate = interleaved_rates(run(ours, "ours"), run(reference, "reference"), steps=1, rounds=5)
    finally:
        ours.close()
        reference.close()
    ratio = reference_rate / ours_rate  # time per Modular iteration / time per PEARL iteration
    benchmark.extra_info.update(time_ratio=round(ratio, 3), target=1.3)
    benchmark.pedantic(lambda: None, rounds=1, iterations=1)
    print(f"\nModular PEARL iteration / PEARL iteration (time): {ratio:.2f} (target at most 1.3)")
