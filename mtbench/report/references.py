"""Learned references: known-task SAC's return standing in for an oracle where a body has none.

HalfCheetah, Ant and the dm-control bodies have no closed-form solution, so their run folders
have no ``references.json`` and the report shows raw returns. The *learned reference* of a
setting (env id and reward mode) is, per test task type, the return of the agent that is told
the task (``known-task-sac``, the benchmark's upper bound) at the end of its runs, the mean over
seeds, beside a uniform random policy's return on the same test tasks. The report then
normalises such a setting per type as (R − R_random) / (R_learned − R_random) and says "learned
reference" wherever it does, never "oracle"; a scripted oracle's ``references.json`` always takes
precedence.

The committed table is ``learned_references.json`` beside this module (package data); it is
built from known-task-sac run folders with::

    python -m mtbench.report.references RUN_DIR... -o mtbench/report/learned_references.json

which replaces the entries of the settings it finds and keeps the others. Its format::

    {"format": 1,
     "settings": {ENV_ID: {REWARD_MODE: {
         "types": {TYPE: {"learned": float, "random": float, "tasks": int, "learned_per_seed": [float, ...]}},
         "provenance": {"agent": "known-task-sac", "runs": [folder names], "commits": [...], "preset": str,
                        "seeds": [int, ...], "iteration": int, "max_path_length": int, "date": "YYYY-MM-DD",
                        "random_policy": str}}}}}

``learned``: per seed, the mean final test return over the type's evaluated test tasks at the
run's last evaluation, then the mean over seeds. ``random``: the mean over the same tasks of one
episode of ``mtbench.rollout.random_policy(env, 1000 + i)`` with episode seed ``i`` (i the task's
position among the evaluated test tasks), at the runs' ``max_path_length``: what
``baselines.runner.reference_returns`` computes for the oracle families.
"""

from __future__ import annotations

import argparse
import datetime
import json
import math
import sys
import warnings
from importlib import resources
from pathlib import Path

import numpy as np

from mtbench.report.runs import UPPER_BOUND, ReportError, RunData, SkippedRun, load_runs, run_commit

FORMAT = 1
RANDOM_POLICY = ("mtbench.rollout.random_policy(env, 1000 + i), one episode with seed i per evaluated test task "
                 "(i its position among them), at the runs' max_path_length")


def default_path() -> Path:
    """The committed table, ``mtbench/report/learned_references.json``."""
    return Path(str(resources.files("mtbench.report").joinpath("learned_references.json")))


# ----------------------------------------------------------------------------------------- reading
def _number(value, where: str, path: Path) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ReportError(f"learned-reference file {path}: {where} must be a finite number, got {value!r}")
    return float(value)


def validate(table, path: Path) -> dict:
    """``table`` checked against the format above; a ReportError naming ``path`` and the bad entry."""
    def fail(what: str):
        raise ReportError(f"learned-reference file {path}: {what}")

    if not isinstance(table, dict):
        fail(f"expected a JSON object, got {type(table).__name__}")
    if table.get("format") != FORMAT:
        fail(f"'format' must be {FORMAT}, got {table.get('format')!r}")
    settings = table.get("settings")
    if not isinstance(settings, dict):
        fail("'settings' must be an object of env id -> reward mode -> entry")
    for env, modes in settings.items():
        if not isinstance(modes, dict):
            fail(f"settings[{env!r}] must be an object of reward mode -> entry")
        for mode, entry in modes.items():
            where = f"settings[{env!r}][{mode!r}]"
            if not isinstance(entry, dict) or not isinstance(entry.get("types"), dict) or not entry["types"]:
                fail(f"{where} needs a non-empty 'types' object")
            if not isinstance(entry.get("provenance"), dict):
                fail(f"{where} needs a 'provenance' object")
            missing = [k for k in ("agent", "runs", "commits", "preset", "seeds", "date") if k not in entry["provenance"]]
            if missing:
                fail(f"{where}['provenance'] lacks {missing}")
            for task_type, ref in entry["types"].items():
                at = f"{where}['types'][{task_type!r}]"
                if not isinstance(ref, dict):
                    fail(f"{at} must be an object with 'learned' and 'random'")
                learned = _number(ref.get("learned"), f"{at}['learned']", path)
                random = _number(ref.get("random"), f"{at}['random']", path)
                if learned <= random:
                    fail(f"{at}: the learned return ({learned:.3f}) is not above random ({random:.3f}), "
                         f"so it cannot serve as a reference")
    return table


def load_learned_references(path: str | Path | None = None) -> dict:
    """The table at ``path`` (default: the committed one), validated; ReportError naming the file if malformed."""
    path = Path(path) if path is not None else default_path()
    try:
        text = path.read_text()
    except OSError as error:
        raise ReportError(f"learned-reference file {path} cannot be read ({error})") from None
    try:
        table = json.loads(text)
    except json.JSONDecodeError as error:
        raise ReportError(f"learned-reference file {path} is not JSON ({error})") from None
    table = validate(table, path)
    table["path"] = str(path)
    return table


def lookup(table: dict, env: str, reward_mode: str) -> dict | None:
    """The entry of one setting, with the table's path beside it; None where the table has none."""
    entry = table["settings"].get(env, {}).get(reward_mode)
    return None if entry is None else {**entry, "path": table["path"]}


def attach(runs: list[RunData], table: dict) -> None:
    """Give every run without an oracle's references the learned reference of its setting, if the table has one."""
    for run in runs:
        if run.references:
            continue
        entry = lookup(table, run.env, run.reward_mode)
        if entry is None:
            continue
        missing = sorted(set(run.types()) - set(entry["types"]))
        if missing:
            raise ReportError(f"learned-reference file {table['path']}: the entry of {run.env} "
                              f"({run.reward_mode}) has no task types {missing}, which run {run.path} has; "
                              f"rebuild it (python -m mtbench.report.references)")
        run.learned = entry


# ---------------------------------------------------------------------------------------- building
def _final_test(run: RunData) -> list[dict]:
    return run.records(run.evaluated_iterations[-1])


def random_returns(env_id: str, reward_mode: str, task_indices: list[int], max_path_length: int) -> dict[int, float]:
    """One seeded random-policy episode per test task (``reference_returns``'s protocol), by task index."""
    import gymnasium as gym

    import mtbench  # noqa: F401  (registers the ids)
    from mtbench.rollout import episode_return, random_policy

    env = gym.make(env_id, reward_mode=reward_mode, max_episode_steps=max_path_length)
    try:
        tasks = {t.index: t for t in env.unwrapped.task_distribution.test_tasks}
        unknown = sorted(set(task_indices) - set(tasks))
        if unknown:
            raise ReportError(f"{env_id} has no test tasks {unknown}")
        return {index: float(episode_return(env, random_policy(env, 1000 + i), tasks[index], seed=i)[0])
                for i, index in enumerate(sorted(task_indices))}
    finally:
        env.close()


def build_entry(runs: list[RunData], date: str | None = None) -> dict:
    """The learned-reference entry of one setting from its known-task-sac runs (seeds of one agent)."""
    first = runs[0]
    where = f"{first.env} ({first.reward_mode})"
    if len({r.label for r in runs}) > 1:
        raise ReportError(f"{where}: the known-task-sac runs differ in config ({sorted({r.label for r in runs})}); "
                          f"pass the seeds of one agent")
    # One label means one config (runs.py), so runs of two presets here share it: ``fast`` resumed to ``long``.
    presets = "/".join(sorted({r.preset for r in runs}))
    seeds = [r.seed for r in runs]
    if len(set(seeds)) != len(seeds):
        raise ReportError(f"{where}: seeds repeat ({seeds}); pass each seed's run once")
    lengths = sorted({int(r.config["max_path_length"]) for r in runs})
    if len(lengths) > 1:
        raise ReportError(f"{where}: the runs have different max_path_length {lengths}")
    finals = [_final_test(r) for r in runs]
    indices = [[rec["task_index"] for rec in f] for f in finals]
    if any(ix != indices[0] for ix in indices):
        raise ReportError(f"{where}: the runs evaluated different test tasks")
    iterations = sorted({run.evaluated_iterations[-1] for run in runs})
    if len(iterations) > 1:
        raise ReportError(f"{where}: the runs ended at different iterations {iterations}")
    random = random_returns(first.env, first.reward_mode, indices[0], lengths[0])
    type_of = {rec["task_index"]: rec["task_type"] for rec in finals[0]}
    types = {}
    for task_type in sorted(set(type_of.values())):
        per_seed = [float(np.mean([rec["final_return"] for rec in f if rec["task_type"] == task_type])) for f in finals]
        rand = float(np.mean([random[i] for i, t in type_of.items() if t == task_type]))
        learned = float(np.mean(per_seed))
        if learned <= rand:
            raise ReportError(f"{where}: known-task-sac's return on '{task_type}' tasks ({learned:.3f}) is not "
                              f"above a random policy's ({rand:.3f}); these runs cannot serve as a reference")
        types[task_type] = {"learned": learned, "random": rand, "tasks": sum(t == task_type for t in type_of.values()),
                            "learned_per_seed": per_seed}
    commits = sorted({run_commit(r) for r in runs})
    provenance = {"agent": UPPER_BOUND, "runs": sorted(r.path.name for r in runs), "commits": commits,
                  "preset": presets, "seeds": sorted(seeds), "iteration": iterations[0],
                  "max_path_length": lengths[0], "date": date or datetime.date.today().isoformat(),
                  "random_policy": RANDOM_POLICY}
    return {"types": types, "provenance": provenance}


def build_learned_references(paths: list[str | Path], date: str | None = None) -> dict:
    """{env id: {reward mode: entry}} from the known-task-sac run folders under ``paths``.

    Runs of other agents are ignored; known-task-sac runs of a family with a scripted oracle (they
    have references.json) are skipped with a warning, since their reports use the oracle.
    """
    runs = [r for r in load_runs(paths) if r.algo == UPPER_BOUND]
    if not runs:
        raise ReportError(f"no {UPPER_BOUND} run folders under {[str(p) for p in paths]}")
    by_setting: dict[tuple[str, str], list[RunData]] = {}
    for run in runs:
        if run.references:
            warnings.warn(f"run folder {run.path}: {run.env} has a scripted oracle (references.json), "
                          f"so it needs no learned reference; left out", SkippedRun, stacklevel=2)
            continue
        by_setting.setdefault((run.env, run.reward_mode), []).append(run)
    if not by_setting:
        raise ReportError("every known-task-sac run found has a scripted oracle: no learned reference to build")
    out: dict = {}
    for (env, mode), group in sorted(by_setting.items()):
        out.setdefault(env, {})[mode] = build_entry(group, date)
    return out


def write_learned_references(path: str | Path, settings: dict) -> dict:
    """Merge ``settings`` into the table at ``path`` (created if absent; its other entries kept) and write it."""
    path = Path(path)
    table = {"format": FORMAT, "settings": {}}
    if path.exists():
        table = load_learned_references(path)
        table.pop("path")
    for env, modes in settings.items():
        table["settings"].setdefault(env, {}).update(modes)
    validate(table, path)
    path.write_text(json.dumps(table, indent=2, sort_keys=True) + "\n")
    return table


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m mtbench.report.references",
        description="Build the learned references (known-task SAC's final test return and a random policy's, per "
                    "task type) of the settings without a scripted oracle, from known-task-sac run folders.")
    parser.add_argument("run_dirs", nargs="+", metavar="DIR", help="run folders, or folders holding them")
    parser.add_argument("-o", "--out", required=True,
                        help="the table to write or update (the committed one: mtbench/report/learned_references.json)")
    parser.add_argument("--date", help="the provenance date (default: today)")
    args = parser.parse_args(argv)
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", SkippedRun)
            settings = build_learned_references(args.run_dirs, args.date)
        for w in caught:
            print(f"warning: {w.message}", file=sys.stderr)
        write_learned_references(args.out, settings)
    except ReportError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    for env, modes in settings.items():
        for mode, entry in modes.items():
            refs = ", ".join(f"{t} {r['learned']:.2f} (random {r['random']:.2f})" for t, r in entry["types"].items())
            print(f"{env} ({mode}), {len(entry['provenance']['seeds'])} seeds at preset "
                  f"{entry['provenance']['preset']}: {refs}")
    print(f"written to {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
