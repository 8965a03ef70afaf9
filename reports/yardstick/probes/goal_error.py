"""What is a posterior's error on a goal worth? The oracle told a wrong goal, on WheelGoal's test tasks.

PEARL's posterior places a WheelGoal goal with some error (``task_inference.py`` gives its R² from
the posterior mean). This asks what score that error allows at best: the scripted oracle drives to
g + e, where e is a 2-D Gaussian error of root-mean-square ``rms`` metres (5 draws per task), and the
episode is scored under the true goal g, oracle-normalised per task as the reports do
((R - R_random) / (R_oracle - R_random), the references' own episode seeds). An R² of the goal (x, y)
corresponds to an error of rms = sqrt((1 - R²) · V), V the goals' total variance (printed). A
posterior error that costs the oracle little is not what keeps an agent's score down; one that
costs it most of its score is. Output: ``goal_error.txt`` beside it.

    python reports/yardstick/probes/goal_error.py
"""

import dataclasses

import gymnasium as gym
import numpy as np

import mtbench  # noqa: F401  (registers the ids)
from baselines import runner
from mtbench.report.stats import iqm
from mtbench.rollout import episode_return
from mtbench.tasks.wheel import WheelOracle

ENV_ID = "mtbench/WheelGoal-v0"
DRAWS = 5


class _Told:
    """What WheelOracle reads of its env: the task (here with a wrong goal) and the goal tolerance."""

    def __init__(self, env, task):
        self.task, self.goal_tolerance = task, env.goal_tolerance


def normalised_with_error(env, tasks, refs, rms: float, draws: int, rng: np.random.Generator) -> list[float]:
    """Per task, the oracle's oracle-normalised return when told the goal with a Gaussian error of ``rms`` metres,
    averaged over ``draws`` draws (one draw at ``rms`` 0); ``refs`` are ``runner.reference_returns``'s tasks."""
    base = env.unwrapped
    per_task = []
    for i, (task, ref) in enumerate(zip(tasks, refs)):
        scores = []
        for _ in range(draws if rms > 0 else 1):
            wrong = np.asarray(task.params["goal"]) + rng.normal(0.0, rms / np.sqrt(2), 2)
            told = dataclasses.replace(task, params={**task.params, "goal": tuple(float(v) for v in wrong)})
            ret = episode_return(env, WheelOracle(_Told(base, told)), task, seed=i)[0]
            scores.append((ret - ref["random"]) / (ref["oracle"] - ref["random"]))
        per_task.append(float(np.mean(scores)))
    return per_task


def main() -> None:
    env = gym.make(ENV_ID, max_episode_steps=200)
    tasks = env.unwrapped.task_distribution.test_tasks
    refs = runner.reference_returns(ENV_ID, "original", tasks, 200)["tasks"]
    goals = np.array([t.params["goal"] for t in tasks], dtype=np.float64)
    total_var = float(((goals - goals.mean(0)) ** 2).sum(1).mean())
    print(f"{ENV_ID}, {len(tasks)} test tasks, the oracle driving to the true goal plus a Gaussian error, "
          f"{DRAWS} draws per task; the goals' total variance V = {total_var:.2f} m²")
    print("| error rms (m) | as an R² of the goal (x, y) | normalised return: mean | IQM over tasks |")
    print("| --- | --- | --- | --- |")
    rng = np.random.default_rng(0)
    for rms in (0.0, 0.1, 0.25, 0.5, 0.75, 1.0, 1.25, 1.5):
        scores = normalised_with_error(env, tasks, refs, rms, DRAWS, rng)
        print(f"| {rms:.2f} | {1 - rms ** 2 / total_var:.2f} | {np.mean(scores):.3f} | {iqm(scores):.3f} |", flush=True)
    env.close()


if __name__ == "__main__":
    main()
