"""The ``mtbench`` command: list, demo, train, eval, render, report, sweep.

``mtbench train``, ``eval`` and ``render`` find agents through the ``mtbench.agents`` entry-point
group (``baselines`` registers ``pearl``), so this package never imports an agent's code until
asked, and never imports torch itself. An agent entry point is an object with
``train(env_id, preset, seed, out, overrides)``, ``resume(run_dir)`` and ``evaluate(run_dir)``;
``resume`` may take ``num_iterations`` (extend the run) and a keyword ``device``, ``evaluate`` a
keyword ``device`` (they are passed only when asked for). ``mtbench render`` needs one more,
``render(run_dir, out, tasks, every=, size=[, device=])`` returning the index it wrote
(``baselines.render``); an agent without it is told so.
"""

from __future__ import annotations

import argparse
import importlib.metadata
import json
import sys
from pathlib import Path

from mtbench.registry import env_info, list_envs
from mtbench.task_env import REWARD_MODES


def _list(args: argparse.Namespace) -> int:
    rows = [("id", "types", "obs", "act", "steps", "reward modes", "description")]
    for info in list_envs(args.family):
        types = ",".join(info.types) if len(info.types) <= 6 else f"{len(info.types)} types: {','.join(info.types[:3])},..."
        rows.append((info.id, types, str(info.obs_dim), str(info.act_dim),
                     str(info.max_episode_steps), ",".join(info.reward_modes), info.description))
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]) - 1)]
    for row in rows:
        print("  ".join(cell.ljust(w) for cell, w in zip(row, widths)) + "  " + row[-1])
    return 0


def _demo(args: argparse.Namespace) -> int:
    from mtbench.rollout import format_rows, oracle_random_rows

    ids = [env_info(env_id).id for env_id in args.env] if args.env else [info.id for info in list_envs() if info.in_demo]
    if args.tasks < 1:
        raise ValueError(f"--tasks must be at least 1, got {args.tasks}")
    modes = args.reward_mode or list(REWARD_MODES)
    print("Registered task distributions:\n")
    _list(argparse.Namespace(family=None))
    print(f"\nScripted oracle versus uniform random actions, mean return of one episode on each of the "
          f"first {args.tasks} tasks of each type and split:\n")
    # Where both modes are the package's own reward (dm-control, Meta-World), one mode unless asked.
    jobs = [(env_id, mode) for env_id in ids for mode in modes
            if args.reward_mode or env_info(env_id).modes_differ or mode == REWARD_MODES[0]]
    try:  # a progress bar when tqdm is there (the baselines extra) and stderr is a terminal
        from tqdm import tqdm
        jobs = tqdm(jobs, desc="oracle and random episodes", unit="id", disable=None)
    except ImportError:
        pass
    rows = [row for env_id, mode in jobs for row in oracle_random_rows(env_id, mode, args.tasks, args.seed)]
    print(format_rows(rows))
    without = sorted({info.family for info in list_envs() if info.id in ids and not info.has_oracle})
    if without:
        print(f"\nNo closed-form oracle exists for legged locomotion ({', '.join(without)}): random returns only.")
    return 0


AGENT_GROUP = "mtbench.agents"


def load_agent(name: str):
    """The agent plugin registered as ``name`` in the ``mtbench.agents`` entry-point group."""
    found = {ep.name: ep for ep in importlib.metadata.entry_points(group=AGENT_GROUP)}
    if name not in found:
        hint = "" if found else " (install the baselines extra: pip install -e '.[baselines]')"
        raise ValueError(f"unknown agent {name!r}; registered agents: {sorted(found)}{hint}")
    return found[name].load()


def registered_agents() -> dict:
    """Every agent plugin of the ``mtbench.agents`` entry-point group, by name."""
    return {ep.name: ep.load() for ep in importlib.metadata.entry_points(group=AGENT_GROUP)}


def _sweep(args: argparse.Namespace) -> int:
    from mtbench.sweep import sweep

    runs = sweep(args.spec, args.out, engine=args.engine, workers=args.workers, retry_failed=args.retry_failed,
                 address=args.address)
    counts = {s: sum(r.status == s for r in runs) for s in ("finished", "failed")}
    print(f"{len(runs)} runs in {args.out}: {counts['finished']} finished, {counts['failed']} failed "
          f"(index: {Path(args.out) / 'sweep.json'})")
    for run in runs:
        if run.status == "failed":
            print(f"  failed: {run.name}: {run.error}", file=sys.stderr)
    if counts["failed"]:
        print("rerun with --retry-failed to try the failed runs again", file=sys.stderr)
        return 1
    return 0


def _overrides(pairs: list[str] | None) -> dict[str, str]:
    out = {}
    for pair in pairs or []:
        name, sep, value = pair.partition("=")
        if not sep or not name:
            raise ValueError(f"--set takes FIELD=VALUE, got {pair!r}")
        out[name.strip()] = value.strip()
    return out


def _run_algo(run_dir: str) -> str:
    path = Path(run_dir) / "config.json"
    if not path.exists():
        raise ValueError(f"{run_dir} is not a run folder: it has no config.json")
    try:
        config = json.loads(path.read_text())
        algo = config["algo"]
    except (json.JSONDecodeError, KeyError, TypeError) as error:  # TypeError: JSON, but not an object
        raise ValueError(f"{path} is corrupt or lacks 'algo': {type(error).__name__}: {error}") from None
    if not isinstance(algo, str):
        raise ValueError(f"{path} is corrupt: 'algo' must be an agent's name, got {algo!r:.80}")
    return algo


def _train(args: argparse.Namespace) -> int:
    try:
        return _train_or_resume(args)
    except KeyboardInterrupt:  # Ctrl-C: every file is whole (atomic checkpoint, rows resume trims), so say how to go on
        run_dir = args.resume or args.out
        print(f"\nmtbench: interrupted; {run_dir} keeps its last checkpoint, and the run goes on from there with: "
              f"mtbench train --resume {run_dir}", file=sys.stderr)
        return 130


def _train_or_resume(args: argparse.Namespace) -> int:
    if args.resume:
        if args.algo or args.env or args.out:
            raise ValueError("--resume DIR takes no ALGO, --env or --out: the run's config.json has them")
        overrides = _overrides(args.set)
        if set(overrides) - {"num_iterations", "device"}:
            raise ValueError(f"--resume takes only --set num_iterations=N (to extend the run) and --set device=D "
                             f"(to go on on another device), got {sorted(overrides)}")
        extend = [_int("num_iterations", overrides["num_iterations"])] if "num_iterations" in overrides else []
        kwargs = {"device": overrides["device"]} if "device" in overrides else {}
        load_agent(_run_algo(args.resume)).resume(args.resume, *extend, **kwargs)
        print(f"run written to {args.resume}")  # as a fresh run says, so a log tells a finished resume from a stopped one
        return 0
    missing = [flag for flag, value in (("ALGO", args.algo), ("--env", args.env), ("--out", args.out)) if not value]
    if missing:
        raise ValueError(f"mtbench train needs {', '.join(missing)} (or --resume DIR)")
    env_info(args.env)
    out = load_agent(args.algo).train(args.env, args.preset, args.seed, args.out, _overrides(args.set))
    print(f"run written to {out}")
    return 0


def _int(name: str, text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise ValueError(f"--set {name}={text}: expected int") from None


def _eval(args: argparse.Namespace) -> int:
    overrides = _overrides(args.set)
    if set(overrides) - {"device"}:
        raise ValueError(f"eval takes only --set device=D (to evaluate on another device), got {sorted(overrides)}")
    records = load_agent(_run_algo(args.run_dir)).evaluate(args.run_dir, **overrides)
    rows = {}
    for r in records:
        rows.setdefault((r["split"], r["task_type"]), []).append(r["final_return"])
    print("| split | type | tasks | mean final return |\n| --- | --- | --- | --- |")
    for (split, task_type), finals in sorted(rows.items()):
        print(f"| {split} | {task_type} | {len(finals)} | {sum(finals) / len(finals):.2f} |")
    print(f"(per-task records: {Path(args.run_dir) / 'eval_final.jsonl'})")
    return 0


def _render(args: argparse.Namespace) -> int:
    overrides = _overrides(args.set)
    if set(overrides) - {"device"}:
        raise ValueError(f"render takes only --set device=D (to replay on another device), got {sorted(overrides)}")
    algo = _run_algo(args.run_dir)
    plugin = load_agent(algo)
    if not hasattr(plugin, "render"):
        raise ValueError(f"agent {algo!r} cannot render: its plugin has no render(run_dir, out, tasks, ...) method")
    index = plugin.render(args.run_dir, args.out, args.tasks, every=args.every, size=args.size, **overrides)
    out = Path(args.out) if args.out else Path(args.run_dir) / "render"
    fmt = index["format"]
    print(f"checkpoint of iteration {index['iteration']}: every {index['every']} step(s) filmed, "
          f"{index['size']}×{index['size']} px, {index['fps']:g} fps, videos as "
          + ("MP4" if fmt == "mp4" else "GIF (no ffmpeg: pip install -e '.[render]' for MP4)"))
    print("| test task | type | episode returns | frames | seconds | video | filmstrip |\n"
          "| --- | --- | --- | --- | --- | --- | --- |")
    for t in index["tasks"]:
        returns = ", ".join(f"{e['return']:.1f}" for e in t["episodes"])
        print(f"| {t['task_index']} | {t['task_type']} | {returns} | {t['frames']} | {t['seconds']:.1f} | "
              f"{t['video']} | {t['filmstrip']} |")
    print(f"(in {out}, indexed by {out / 'render.json'})")
    return 0


def _report(args: argparse.Namespace) -> int:
    import warnings

    from mtbench.report import SkippedRun, make_report

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", SkippedRun)
        path = make_report(args.run_dirs, args.out, title=args.title, learned_references=args.learned_references)
    for w in caught:
        print(f"mtbench report: warning: {w.message}", file=sys.stderr)
    print(f"report written to {path} (and {path.with_suffix('.html')}, figures in {path.parent / 'figures'})")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="mtbench", description="Meta-RL task distributions with discrete task types.")
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("list", help="the registered ids with their task types")
    p.add_argument("--family", help="only this family's ids")
    p.set_defaults(run=_list)
    p = sub.add_parser("demo", help="list the ids and run each family's oracle and a random policy")
    p.add_argument("--env", action="append", help="an id to run (repeatable; default: all but Meta-World ML10 and ML45)")
    p.add_argument("--reward-mode", action="append", choices=REWARD_MODES, help="repeatable; default: both")
    p.add_argument("--tasks", type=int, default=3, help="tasks per type and split (default 3)")
    p.add_argument("--seed", type=int, default=0)
    p.set_defaults(run=_demo)
    p = sub.add_parser("train", help="train an agent into a run folder, or resume one")
    p.add_argument("algo", nargs="?", help="the agent (e.g. pearl)")
    p.add_argument("--env", help="an mtbench id")
    p.add_argument("--preset", default="paper", help="paper, fast or smoke (default paper)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", help="the run folder to create")
    p.add_argument("--set", action="append", metavar="FIELD=VALUE", help="override a config field (repeatable)")
    p.add_argument("--resume", metavar="DIR", help="continue the run in DIR from its last checkpoint "
                   "(with --set num_iterations=N: extend it to N iterations; --set device=D: on device D)")
    p.set_defaults(run=_train)
    p = sub.add_parser("eval", help="evaluate a run's last checkpoint with the meta-test protocol")
    p.add_argument("run_dir", metavar="DIR", help="a run folder")
    p.add_argument("--set", action="append", metavar="device=D", help="evaluate on device D (cpu, cuda, cuda:N)")
    p.set_defaults(run=_eval)
    p = sub.add_parser("render", help="videos and filmstrips of a run's meta-test episodes, from its last checkpoint")
    p.add_argument("run_dir", metavar="DIR", help="a run folder")
    p.add_argument("-o", "--out", help="the folder to write (default DIR/render, which mtbench report shows)")
    p.add_argument("--tasks", type=int, nargs="+", metavar="INDEX",
                   help="test task indices (default: the test tasks episodes.jsonl keeps)")
    p.add_argument("--every", type=int, help="film every k-th step (default: the smallest k giving at most 300 "
                   "frames per task)")
    p.add_argument("--size", type=int, default=240, help="frame width and height in pixels, even (default 240)")
    p.add_argument("--set", action="append", metavar="device=D", help="replay on device D (cpu, cuda, cuda:N)")
    p.set_defaults(run=_render)
    p = sub.add_parser("report", help="figures and tables from run folders")
    p.add_argument("run_dirs", nargs="+", metavar="DIR", help="run folders, or folders holding them")
    p.add_argument("-o", "--out", required=True, help="the report folder to write")
    p.add_argument("--title", default="mtbench report")
    p.add_argument("--learned-references", metavar="FILE",
                   help="the learned-reference table for settings without an oracle (default: the committed "
                        "mtbench/report/learned_references.json; built by python -m mtbench.report.references)")
    p.set_defaults(run=_report)
    p = sub.add_parser("sweep", help="a grid of runs × seeds from a TOML spec (mtbench/sweep.py)")
    p.add_argument("spec", metavar="SPEC.toml")
    p.add_argument("-o", "--out", required=True, help="the sweep folder (one run folder per run, and sweep.json)")
    p.add_argument("--engine", default="local", help="local (default) or ray")
    p.add_argument("--workers", type=int, help="parallel runs (default: cores / threads per run)")
    p.add_argument("--address", help="a Ray cluster to join (--engine ray)")
    p.add_argument("--retry-failed", action="store_true", help="run the failed runs again")
    p.set_defaults(run=_sweep)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.run(args)
    except (ValueError, FloatingPointError) as error:
        print(f"mtbench: error: {error}", file=sys.stderr)
        return 2
    except RuntimeError as error:  # a run folder that cannot be used (baselines.runner.RunError)
        print(f"mtbench: error: {error}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
