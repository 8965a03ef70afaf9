"""PEARL trained and evaluated on ONE task of an id: z-conditioned SAC with the task fixed.

A ceiling for the meta-learner at a given budget: what the same networks, preset and gradient
steps reach when there is nothing to infer. The run's train tasks and evaluated tasks are the
id's test task ``TASK`` alone; everything else (config, collection, the meta-test protocol, the
run folder) is PEARL's. Its ``config.json`` says so under ``"diagnostic"``, and its ``tasks``
(written by the runner) records the one task it trained and evaluated on, so ``mtbench report``
names it apart from PEARL's seeds ("pearl (diagnostic) evaluated=test 1") and compares it with
no agent that scored other tasks. Its folders still live apart, in ``reports/diagnostics/``.

    python reports/tools/one_task.py mtbench/WheelGoal-v0 1 runs/one-task-WheelGoal-t1
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import gymnasium as gym

from baselines import pearl, runner
from baselines.buffers import MultiTaskReplayBuffer


def one_task_pearl(task_index: int, run_dir: Path) -> type:
    class OneTaskPEARL(pearl.PEARL):
        def __init__(self, env_id, cfg, seed):
            super().__init__(env_id, cfg, seed)
            # runner.train wrote config.json before building the algorithm: mark it at once.
            config_path = run_dir / "config.json"
            config = json.loads(config_path.read_text())
            config["diagnostic"] = f"train and evaluation tasks = test task {task_index} alone (reports/tools/one_task.py)"
            config_path.write_text(json.dumps(config, indent=2, sort_keys=True) + "\n")
            task = self.test_tasks[task_index]
            self.train_tasks = self.eval_train_tasks = self.eval_test_tasks = [task]
            self.replay = MultiTaskReplayBuffer(1, self.obs_dim, self.act_dim, cfg.replay_buffer_size)
            self.enc_replay = MultiTaskReplayBuffer(1, self.obs_dim, self.act_dim, cfg.replay_buffer_size)

    return OneTaskPEARL


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("env", help="an mtbench id")
    parser.add_argument("task", type=int, help="the index of the test task to train and evaluate on")
    parser.add_argument("out", type=Path, help="the run folder to create")
    parser.add_argument("--preset", default="fast")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE")
    args = parser.parse_args()
    bad = [item for item in args.set if "=" not in item]
    if bad:
        parser.error(f"--set takes FIELD=VALUE, got {bad}")
    overrides = dict(item.split("=", 1) for item in args.set)
    cfg = pearl.make_config(args.env, args.preset, overrides)
    env = gym.make(args.env)
    num_test = len(env.unwrapped.task_distribution.test_tasks)
    env.close()
    if not 0 <= args.task < num_test:
        parser.error(f"task {args.task} is not a test task of {args.env}: 0 to {num_test - 1}")
    runner.train(one_task_pearl(args.task, args.out), cfg, env_id=args.env, seed=args.seed, preset=args.preset,
                 out=args.out, stat_names=list(pearl.STAT_NAMES), progress_bar=False)


if __name__ == "__main__":
    main()
