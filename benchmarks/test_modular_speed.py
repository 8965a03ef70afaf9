"""A Modular PEARL iteration against a PEARL iteration, same preset, env and seed, in one run.

Both agents run a preset on ``mtbench/WheelDirGoal-v0`` (Modular PEARL with the paper's 2 nodes
and 2 edge types, 16 structures), one torch thread. An iteration is the collection (with Modular
PEARL's annealing chains before every rollout) and the preset's number of gradient steps (with
the annealing step and the graph encoder's step). A `paper` iteration is thousands of steps, so
each timed round runs whole iterations of ``STEPS`` gradient steps, reads the collection time
and the time per gradient step from the iteration's own timings, and the time of an iteration
of the preset is composed from the medians: collection + steps × time per step. Rounds of the
two agents alternate, so a burst of load from another process hits both. Evaluation is not
part of an iteration (it runs every ``eval_every`` iterations); ``benchmarks/README.md`` gives
its cost from real runs. Run: ``make bench``.
"""

import statistics

import pytest
import torch

from baselines import modular_pearl, pearl

ENV = "mtbench/WheelDirGoal-v0"
STEPS = {"fast": 100, "paper": 20, "long": 100}
# (preset, precision): fp32 at `fast` and `paper`; `long`, the yardstick's budget, in both precisions
# (its runs are bf16 where the CPU has bf16 instructions; elsewhere bf16 is emulated and slow).
CASES = [("fast", "fp32"), ("paper", "fp32"), ("long", "fp32"), ("long", "bf16")]
ROUNDS = 5


def collect_and_step_times(runs: list[dict], steps: int) -> tuple[float, float]:
    """Median collection time and median time per gradient step of iterations of ``steps`` steps."""
    return (statistics.median(r["time_collect_s"] for r in runs),
            statistics.median(r["time_train_s"] / steps for r in runs))


@pytest.mark.parametrize("preset,precision", CASES)
def test_modular_iteration_vs_pearl_iteration(benchmark, preset, precision):
    torch.set_num_threads(1)
    steps = STEPS[preset]
    settings = {"num_train_steps_per_itr": str(steps), "num_initial_steps": "200", "num_threads": "1",
                "precision": precision}
    steps_per_iteration = pearl.make_config(ENV, preset).num_train_steps_per_itr
    assert modular_pearl.make_config(ENV, preset).num_train_steps_per_itr == steps_per_iteration
    ours = modular_pearl.ModularPEARL(ENV, modular_pearl.make_config(ENV, preset, settings), seed=0)
    reference = pearl.PEARL(ENV, pearl.make_config(ENV, preset, settings), seed=0)
    runs = {"ours": [], "reference": []}
    try:
        for algo in (ours, reference):  # the initial collection, and a first Δ history for the chains
            algo.iteration(0)
        for it in range(1, ROUNDS + 1):
            for key, algo in (("ours", ours), ("reference", reference)):
                runs[key].append(algo.iteration(it))
    finally:
        ours.close()
        reference.close()
    parts = {key: collect_and_step_times(r, steps) for key, r in runs.items()}
    times = {key: collect + steps_per_iteration * per_step for key, (collect, per_step) in parts.items()}
    ratio = times["ours"] / times["reference"]
    step_ratio = parts["ours"][1] / parts["reference"][1]
    collect_ratio = parts["ours"][0] / parts["reference"][0]
    benchmark.extra_info.update(time_ratio=round(ratio, 3), step_ratio=round(step_ratio, 3),
                                collect_ratio=round(collect_ratio, 3), steps_per_iteration=steps_per_iteration,
                                target=1.3)
    benchmark.pedantic(lambda: None, rounds=1, iterations=1)
    print(f"\n{preset} {precision}: Modular PEARL iteration / PEARL iteration (time): {ratio:.2f} (target at most 1.3); "
          f"gradient step {step_ratio:.2f}, collection {collect_ratio:.2f}, {steps_per_iteration} steps per iteration")
