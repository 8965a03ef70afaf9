"""The ``mtbench`` command: ``mtbench list`` and ``mtbench demo`` (train, eval and report come later)."""

from __future__ import annotations

import argparse
import sys

from mtbench.registry import env_info, list_envs
from mtbench.task_env import REWARD_MODES


def _list(args: argparse.Namespace) -> int:
    rows = [("id", "types", "obs", "act", "steps", "reward modes", "description")]
    for info in list_envs(args.family):
        rows.append((info.id, ",".join(info.types), str(info.obs_dim), str(info.act_dim),
                     str(info.max_episode_steps), ",".join(info.reward_modes), info.description))
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]) - 1)]
    for row in rows:
        print("  ".join(cell.ljust(w) for cell, w in zip(row, widths)) + "  " + row[-1])
    return 0


def _demo(args: argparse.Namespace) -> int:
    from mtbench.rollout import format_rows, oracle_random_rows

    ids = [env_info(env_id).id for env_id in args.env] if args.env else [info.id for info in list_envs()]
    if args.tasks < 1:
        raise ValueError(f"--tasks must be at least 1, got {args.tasks}")
    modes = args.reward_mode or list(REWARD_MODES)
    print("Registered task distributions:\n")
    _list(argparse.Namespace(family=None))
    print(f"\nScripted oracle versus uniform random actions, mean return of one episode on each of the "
          f"first {args.tasks} tasks of each type and split:\n")
    rows = [row for env_id in ids for mode in modes for row in oracle_random_rows(env_id, mode, args.tasks, args.seed)]
    print(format_rows(rows))
    without = sorted({info.family for info in list_envs() if info.id in ids and not info.has_oracle})
    if without:
        print(f"\nNo closed-form oracle exists for legged locomotion ({', '.join(without)}): random returns only.")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="mtbench", description="Meta-RL task distributions with discrete task types.")
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("list", help="the registered ids with their task types")
    p.add_argument("--family", help="only this family's ids")
    p.set_defaults(run=_list)
    p = sub.add_parser("demo", help="list the ids and run each family's oracle and a random policy")
    p.add_argument("--env", action="append", help="an id to run (repeatable; default: all)")
    p.add_argument("--reward-mode", action="append", choices=REWARD_MODES, help="repeatable; default: both")
    p.add_argument("--tasks", type=int, default=3, help="tasks per type and split (default 3)")
    p.add_argument("--seed", type=int, default=0)
    p.set_defaults(run=_demo)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.run(args)
    except ValueError as error:
        print(f"mtbench: error: {error}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
