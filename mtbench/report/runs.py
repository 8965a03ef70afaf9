"""Run folders in (DESIGN.md "Runs"), validated; a truncated or corrupt folder is skipped with a warning."""

from __future__ import annotations

import csv
import io
import json
import math
import warnings
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np

from mtbench import episodes as episode_file
from mtbench.task import index_ranges

REQUIRED_CONFIG = ("algo", "env", "seed", "preset", "config")
REQUIRED_COLUMNS = ("iteration", "env_steps", "grad_steps", "time_total_s", "return_train", "return_test")
UPPER_BOUND = "known-task-sac"  # the agent told the task (baselines/known_task_sac.py): the yardstick
AGENT_NAMES = {UPPER_BOUND: "known-task SAC (upper bound)"}  # algorithms the report names otherwise than by id


class ReportError(ValueError):
    """No report can be made (no valid runs, bad arguments)."""


class SkippedRun(UserWarning):
    """A run folder the report leaves out, and why."""


RENDER_INDEX = "render/render.json"  # what ``mtbench render`` writes into a run folder (baselines/render.py)


@dataclass(frozen=True)
class Filmstrip:
    """One filmstrip PNG of ``mtbench render``, its title and the video beside it."""

    path: Path
    title: str
    video: str


@dataclass
class RunData:
    """One run folder: its config, its progress columns (float arrays, NaN where blank) and evaluations."""

    path: Path
    algo: str
    env: str
    seed: int
    preset: str
    config: dict
    progress: dict[str, np.ndarray]
    evals: list[dict]
    references: dict | None = None
    notes: list[str] = field(default_factory=list)
    variant: str = ""  # the config fields that tell this run's agent from others of its algorithm and setting
    usual: dict = field(default_factory=dict)  # the values of its group's varying fields that ``variant`` leaves out
    presets: str = ""  # the presets its name was chosen among: its own, or "fast/long" where a run of each has its config
    learned: dict | None = None  # the setting's learned-reference entry (references.py), where it has no oracle
    episodes: list[dict] = field(default_factory=list)  # episodes.jsonl's lines (mtbench.episodes); [] without it
    filmstrips: list[Filmstrip] = field(default_factory=list)  # mtbench render's, from render/render.json
    tasks: dict[str, str] = field(default_factory=dict)  # what tells its tasks apart (:func:`task_fields`)
    machines: list[dict] = field(default_factory=list)  # config.json's ``machines`` (baselines' runner); [] before it

    @property
    def is_upper_bound(self) -> bool:
        """Told the task at every step (known-task SAC): a reference level, not a meta-learner."""
        return self.algo == UPPER_BOUND

    @property
    def reward_mode(self) -> str:
        return str(self.config.get("reward_mode", "original"))

    @property
    def agent(self) -> str:
        """The algorithm as the report names it, before its variant fields."""
        return AGENT_NAMES.get(self.algo, self.algo) + (" (no z)" if self.config.get("latent") is False else "")

    @property
    def label(self) -> str:
        """The agent as the report names it: the algorithm and the variant fields that change what it is."""
        return f"{self.agent} {self.variant}" if self.variant else self.agent

    @property
    def setting(self) -> str:
        """The environment as the report groups it: id, and reward mode when not the original."""
        short = self.env.removeprefix("mtbench/")
        return short if self.reward_mode == "original" else f"{short} [{self.reward_mode}]"

    def column(self, name: str) -> np.ndarray:
        return self.progress.get(name, np.full(len(self.progress["iteration"]), np.nan))

    @cached_property
    def _evals_at(self) -> dict[tuple[str, int], list[dict]]:
        """``evals`` by (split, iteration), each list in ``task_index`` order (file order among equals): built
        once, since a report reads each run's last evaluations hundreds of times."""
        index: dict[tuple[str, int], list[dict]] = {}
        for r in self.evals:
            index.setdefault((r["split"], r["iteration"]), []).append(r)
        return {key: sorted(recs, key=lambda r: r["task_index"]) for key, recs in index.items()}

    @cached_property
    def evaluated_iterations(self) -> list[int]:
        """The iterations with an evaluation record (of either split), in order."""
        return sorted({iteration for _, iteration in self._evals_at})

    def records(self, iteration: int, split: str = "test") -> list[dict]:
        """The evaluation records of one iteration and split, in ``task_index`` order ([] where none); shared
        between calls, so read them, do not change them."""
        return self._evals_at.get((split, iteration), [])

    def types(self) -> list[str]:
        """The test task types of its progress columns that its last evaluation scored (a one-task run of a
        two-type id has a column of blanks for the other type)."""
        prefix = "return_test_"
        scored = {r["task_type"] for r in self.records(self.evaluated_iterations[-1])}
        return sorted(c[len(prefix):] for c in self.progress if c.startswith(prefix) and c[len(prefix):] in scored)


def _text(path: Path) -> str:
    """A run file's text; a ValueError naming the file where it is not UTF-8 (a corrupt or foreign file)."""
    try:
        return path.read_text(encoding="utf-8")
    except UnicodeDecodeError as error:
        raise ValueError(f"{path.name} is not UTF-8 text ({error})") from None


def _float(text: str) -> float:
    if text is None or text == "":
        return math.nan
    return float(text)


# Columns that hold a count in every row, and columns that are blank (not evaluated) or finite: a NaN or an
# infinity there is corruption, not data. Other columns (losses, annealing) may hold NaN, as a diverged loss does.
COUNT_COLUMNS = ("iteration", "env_steps", "grad_steps")
_FINITE_PREFIXES = ("return_", "time_", "normalized_")


def _read_progress(path: Path, notes: list[str]) -> dict[str, np.ndarray]:
    with io.StringIO(_text(path), newline="") as f:
        reader = csv.DictReader(f)
        header = reader.fieldnames or []
        missing = [c for c in REQUIRED_COLUMNS if c not in header]
        if missing:
            raise ValueError(f"progress.csv lacks the columns {missing}")
        rows = list(reader)
    parsed = []
    for n, row in enumerate(rows):
        try:
            if None in row or any(row[c] is None for c in header):
                raise ValueError("wrong number of fields")
            parsed.append({c: _float(row[c]) for c in header})
        except ValueError as error:
            if n == len(rows) - 1:  # a last line cut short by a kill: the rows before it stand
                notes.append(f"progress.csv: dropped its last line, cut short ({error})")
                break
            raise ValueError(f"progress.csv row {n + 2} is corrupt: {error}") from None
    if not parsed:
        raise ValueError("progress.csv has no rows")
    for n, row in enumerate(parsed):
        for c, value in row.items():
            if c in COUNT_COLUMNS or c == "time_total_s":
                if not (math.isfinite(value) and 0 <= value < 2**53 and (c == "time_total_s" or value.is_integer())):
                    what = "a non-negative number" if c == "time_total_s" else "a whole number from 0 to 2**53"
                    raise ValueError(f"progress.csv row {n + 2}: {c} must be {what}, got {rows[n][c]!r}")
            elif c.startswith(_FINITE_PREFIXES) and rows[n][c] != "" and not math.isfinite(value):
                raise ValueError(f"progress.csv row {n + 2}: {c} must be blank (not evaluated) or finite, "
                                 f"got {rows[n][c]!r}")
        if n and row["iteration"] <= parsed[n - 1]["iteration"]:
            raise ValueError(f"progress.csv row {n + 2}: iteration {rows[n]['iteration']} after "
                             f"{rows[n - 1]['iteration']}; the iterations must increase (rows reordered or repeated?)")
    return {c: np.array([r[c] for r in parsed], np.float64) for c in header}


EVAL_KEYS = ("iteration", "split", "task_index", "task_type", "episode_returns", "final_return")


def _count(value) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and value >= 0


def _finite(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _check_eval(record) -> None:
    """One eval.jsonl record against DESIGN.md's schema; a ValueError naming the bad field."""
    if not isinstance(record, dict):
        raise ValueError(f"expected a JSON object, got {record!r:.80}")
    for key in EVAL_KEYS:
        if key not in record:
            raise ValueError(f"no {key!r}")
    for key in ("iteration", "task_index"):
        if not _count(record[key]):
            raise ValueError(f"{key} must be a non-negative int, got {record[key]!r}")
    if record["split"] not in ("train", "test"):
        raise ValueError(f"split must be 'train' or 'test', got {record['split']!r}")
    if not isinstance(record["task_type"], str):
        raise ValueError(f"task_type must be a string, got {record['task_type']!r}")
    returns = record["episode_returns"]
    if not isinstance(returns, list) or not returns or not all(_finite(r) for r in returns):
        raise ValueError(f"episode_returns must be a non-empty list of finite numbers, got {returns!r:.80}")
    if not _finite(record["final_return"]):
        raise ValueError(f"final_return must be a finite number, got {record['final_return']!r}")
    success = record.get("success", 0.0)  # the fraction of the task's evaluation runs that succeeded
    if not (isinstance(success, bool) or _finite(success) and 0 <= success <= 1):
        raise ValueError(f"success must be a number from 0 to 1, got {success!r}")


def _read_evals(path: Path, notes: list[str]) -> list[dict]:
    if not path.exists():
        raise ValueError("eval.jsonl is missing")
    lines = _text(path).splitlines()
    out, seen = [], set()
    for n, line in enumerate(lines):
        try:
            record = json.loads(line)
        except ValueError as error:
            if n == len(lines) - 1:  # a last line cut short by a kill (a whole line is always valid JSON)
                notes.append(f"eval.jsonl: dropped its last line, cut short ({error})")
                break
            raise ValueError(f"eval.jsonl line {n + 1} is corrupt: {error}") from None
        try:
            _check_eval(record)
        except ValueError as error:
            raise ValueError(f"eval.jsonl line {n + 1} is corrupt: {error}") from None
        key = (record["iteration"], record["split"], record["task_index"])
        if key in seen:  # counted twice in every mean
            raise ValueError(f"eval.jsonl line {n + 1} repeats iteration {key[0]}'s {key[1]} task {key[2]}")
        seen.add(key)
        out.append(record)
    out = _complete_evaluations(out, notes)
    if out:
        last = max(r["iteration"] for r in out)
        if not any(r["iteration"] == last and r["split"] == "test" for r in out):
            raise ValueError(f"eval.jsonl: the last evaluated iteration, {last}, has no test tasks")
    return out


def _complete_evaluations(records: list[dict], notes: list[str]) -> list[dict]:
    """The records less a last evaluation that scored fewer tasks than the one before it (a run killed while
    writing it, or a file cut short): the report's final scores would otherwise cover only some test tasks."""
    iterations = sorted({r["iteration"] for r in records})
    if len(iterations) < 2:
        return records
    tasks_of = {it: {(r["split"], r["task_index"]) for r in records if r["iteration"] == it} for it in iterations[-2:]}
    before, last = tasks_of[iterations[-2]], tasks_of[iterations[-1]]
    if last < before:
        notes.append(f"eval.jsonl: its last evaluation (iteration {iterations[-1]}) scored {len(last)} of the "
                     f"{len(before)} tasks of the one before; left out, the report ends at iteration {iterations[-2]}")
        return [r for r in records if r["iteration"] != iterations[-1]]
    return records


def _read_config(path: Path) -> dict:
    try:
        config = json.loads(_text(path))
    except json.JSONDecodeError as error:
        raise ValueError(f"config.json is not JSON ({error})") from None
    if not isinstance(config, dict):
        raise ValueError(f"config.json must hold a JSON object, got {type(config).__name__}")
    missing = [k for k in REQUIRED_CONFIG if k not in config]
    if missing:
        raise ValueError(f"config.json lacks {missing}")
    for key in ("algo", "env", "preset"):
        if not isinstance(config[key], str) or not config[key]:
            raise ValueError(f"config.json: {key} must be a non-empty string, got {config[key]!r}")
    if not _count(config["seed"]):
        raise ValueError(f"config.json: seed must be a non-negative int, got {config['seed']!r}")
    if not isinstance(config["config"], dict):
        raise ValueError(f"config.json: config must be an object of field values, got {config['config']!r:.80}")
    return config


def _last_test_tasks(evals: list[dict]) -> list[int]:
    """The test task indices of the last evaluation, in eval.jsonl's order (for the checks made while a folder
    loads, before :attr:`RunData.records` exists)."""
    last = max(r["iteration"] for r in evals)
    return [r["task_index"] for r in evals if r["iteration"] == last and r["split"] == "test"]


def _read_references(path: Path, evals: list[dict]) -> dict | None:
    """references.json, if the run has one: the oracle's and a random policy's return on every test task
    that the run's last evaluation scored."""
    if not path.exists():
        return None
    try:
        references = json.loads(_text(path))
    except json.JSONDecodeError as error:
        raise ValueError(f"references.json is not JSON ({error})") from None
    tasks = references.get("tasks") if isinstance(references, dict) else None
    if not isinstance(tasks, list):
        raise ValueError("references.json must be an object with a 'tasks' list")
    for n, ref in enumerate(tasks):
        if not isinstance(ref, dict) or not _count(ref.get("task_index")) or not isinstance(ref.get("task_type"), str) \
                or not _finite(ref.get("oracle")) or not _finite(ref.get("random")):
            raise ValueError(f"references.json task {n} must have a task_index, a task_type and finite 'oracle' "
                             f"and 'random' returns, got {ref!r:.120}")
        if ref["oracle"] <= ref["random"]:  # (R - random) / (oracle - random) would be no scale
            raise ValueError(f"references.json task {n}: the oracle's return {ref['oracle']} is not above "
                             f"random's {ref['random']}")
    indices = [ref["task_index"] for ref in tasks]
    if len(set(indices)) < len(indices):
        raise ValueError(f"references.json lists a test task more than once: task indices {indices}")
    scored = set(_last_test_tasks(evals))
    if scored - set(indices):
        raise ValueError(f"references.json has no returns for test tasks {sorted(scored - set(indices))}, "
                         f"which the last evaluation scored")
    return references


def load_run(path: str | Path) -> RunData:
    """One run folder; ValueError saying what is wrong with it."""
    path = Path(path)
    config_path = path / "config.json"
    if not config_path.exists():
        raise ValueError("no config.json")
    config = _read_config(config_path)
    if not (path / "progress.csv").exists():
        raise ValueError("progress.csv is missing")
    notes: list[str] = []
    progress = _read_progress(path / "progress.csv", notes)
    evals = _read_evals(path / "eval.jsonl", notes)
    if not evals:
        raise ValueError("eval.jsonl has no evaluations")
    references = _read_references(path / "references.json", evals)
    return RunData(path, config["algo"], config["env"], config["seed"], config["preset"],
                   dict(config["config"]), progress, evals, references, notes, episodes=_read_episodes(path, notes),
                   filmstrips=_read_filmstrips(path, notes), tasks=task_fields(config, evals),
                   machines=_machines(config, notes))


def _machines(config: dict, notes: list[str]) -> list[dict]:
    """config.json's ``machines``, where it is the list of dicts the runner writes; a note where it is not."""
    machines = config.get("machines", [])
    if not isinstance(machines, list) or not all(isinstance(m, dict) for m in machines):
        notes.append(f"config.json: 'machines' is not a list of machine records ({machines!r:.80}); left out")
        return []
    return machines


def task_fields(config: dict, evals: list[dict]) -> dict[str, str]:
    """What tells a run's tasks apart from another's of the same config: the test tasks its last
    evaluation scored (from eval.jsonl, so folders made before config.json recorded ``tasks`` have it
    too), the tasks it trained on (config.json's ``tasks``, where recorded), and a diagnostic's note."""
    out = {"evaluated": f"test {index_ranges(_last_test_tasks(evals))}"}
    recorded = config.get("tasks")
    if isinstance(recorded, dict) and isinstance(recorded.get("trained"), str):
        out["trained"] = recorded["trained"]
    if "diagnostic" in config:
        out["diagnostic"] = str(config["diagnostic"])
    return out


def _read_episodes(path: Path, notes: list[str]) -> list[dict]:
    """The kept episodes, if the run has them; a corrupt file costs only its paths figure, not the run's scores."""
    kept = path / episode_file.FILE
    if not kept.exists():
        return []
    try:
        lines, read_notes = episode_file.read(kept)
    except (ValueError, OSError) as error:
        notes.append(f"{error}; its paths are left out of the report")
        return []
    notes.extend(read_notes)
    return lines


def _read_filmstrips(path: Path, notes: list[str]) -> list[Filmstrip]:
    """The filmstrips ``render/render.json`` lists, if the run was rendered; a corrupt index or a missing
    file costs only those filmstrips, with a note."""
    index = path / RENDER_INDEX
    if not index.exists():
        return []
    try:
        entries = json.loads(index.read_text())["tasks"]
        found = [Filmstrip(index.parent / e["filmstrip"], str(e["title"]), str(e["video"])) for e in entries]
    except (ValueError, KeyError, TypeError) as error:
        notes.append(f"{RENDER_INDEX} is corrupt ({type(error).__name__}: {error}); its filmstrips are left out")
        return []
    missing = [f.path.name for f in found if not f.path.is_file()]
    if missing:
        notes.append(f"{RENDER_INDEX} names missing files {missing}; they are left out")
    return [f for f in found if f.path.is_file()]


def run_commit(run: RunData) -> str:
    """The git commit that config.json records ("unknown" where it has none)."""
    try:
        commit = json.loads((run.path / "config.json").read_text()).get("git_commit")
    except (OSError, ValueError):
        return "unknown"
    return commit if isinstance(commit, str) and commit else "unknown"


def find_run_dirs(paths: list[str | Path]) -> list[Path]:
    """Each path is a run folder (it has config.json) or a folder searched for run folders."""
    found: set[Path] = set()
    for p in map(Path, paths):
        if not p.is_dir():
            raise ReportError(f"{p} is not a directory")
        if (p / "config.json").exists():
            found.add(p)
        else:
            found.update(c.parent for c in p.rglob("config.json"))
    return sorted(found)


def load_runs(paths: list[str | Path]) -> list[RunData]:
    """Every valid run under ``paths``, sorted by (setting, label, seed); the others skipped with a warning."""
    runs = []
    for run_dir in find_run_dirs(paths):
        try:
            run = load_run(run_dir)
        except (ValueError, OSError) as error:
            warnings.warn(f"skipping run folder {run_dir}: {error}", SkippedRun, stacklevel=2)
            continue
        for note in run.notes:
            warnings.warn(f"run folder {run_dir}: {note}", SkippedRun, stacklevel=2)
        runs.append(run)
    if not runs:
        raise ReportError(f"no valid run folders under {[str(p) for p in paths]}")
    _name_variants(runs)
    return sorted(runs, key=lambda r: (r.setting, r.label, r.seed, str(r.path)))


# Config fields that do not change what is learned (the device changes the rounding, as the thread count does;
# kept episodes are recorded, not learned from).
NOT_VARIANT = {"num_threads", "checkpoint_every", "eval_every", "latent", "device", "keep_episodes_per_type",
               "keep_episodes_every"}


# Config fields added after runs had been made, and the value those runs ran with (what the agents did before
# the field existed): a run that lacks one is compared as if it had that value, so a run that sets it to
# anything else is another agent even when every run that has the field agrees on it.
RAN_WITH = {"prior_actions": "policy", "prior_action_hold": 1, "task_supervision_weight": 0.0, "encoder": "product",
            "num_train_tasks": 0, "relabel_tasks": 0, "encoder_gradient": "critic", "mean_without_bottleneck": "plain",
            "relabel_types": "same", "allow_tf32": False}  # TF32 is CUDA's; no run before the field had it on


def _name_variants(runs: list[RunData]) -> None:
    """Runs of one algorithm and setting whose configs differ are different agents: name them by the
    fields that differ (seeds of one agent share every field).

    A field that some runs lack (added to the agent's config after they were made) tells agents
    apart only if the runs that have it disagree on its value: a run made before ``num_eval_tasks``
    existed is a seed of the same agent as one made after it with the default. Where the value the
    older runs ran with is known (``RAN_WITH``), they are compared as having it. The same holds for
    the tasks (``RunData.tasks``): runs that scored other test tasks, or trained on other tasks, or
    one a diagnostic and one not, are different agents: those off the usual tasks are named
    ``evaluated=test 1``, ``trained=test 1``, ``(diagnostic)``.

    A name leaves out a field at its usual value (``RunData.usual``, which the report states): the
    value PEARL ran with for a field added later (``RAN_WITH``: oyster's, the faithful default),
    otherwise the value most of the group's runs share; a field with no such value (a tie) is named
    on every run. Two configs that differ still get different names: each differing field is named
    on at least one of them.
    """
    by_key: dict[tuple, list[RunData]] = {}
    for run in runs:
        by_key.setdefault((run.setting, run.algo, run.config.get("latent")), []).append(run)
    for group in by_key.values():
        # Runs of different presets are named by the preset, then by what differs among runs of one
        # preset (a demo run beside fast reference runs is "[demo]", not a dozen fields). A preset is a name
        # for a config, not part of the agent: presets whose runs share a config (``fast`` resumed to 360
        # iterations beside ``long``) are named as one, so that those runs are seeds of one agent.
        partitions = _preset_partitions(group)
        for preset in sorted(partitions):
            same = [r for r in group if r.preset in partitions[preset]]
            fields = sorted({k for r in same for k in r.config} - NOT_VARIANT)
            configs = {id(r): {**{k: v for k, v in RAN_WITH.items() if k in fields}, **r.config} for r in same}
            varying = [k for k in fields if len({repr(configs[id(r)][k]) for r in same if k in configs[id(r)]}) > 1]
            # Runs on other tasks (a one-task diagnostic beside real seeds) are other agents too.
            task_keys = sorted({k for r in same for k in r.tasks})
            varying_tasks = [k for k in task_keys if len({r.tasks[k] for r in same if k in r.tasks}) > 1
                             or (k == "diagnostic" and any(k not in r.tasks for r in same))]
            usual = {k: _usual_value(k, [configs[id(r)].get(k) for r in same]) for k in varying}
            usual = {k: v for k, v in usual.items() if v is not _NO_USUAL  # and some run has it
                     and any(repr(configs[id(r)].get(k)) == repr(v) for r in same)}
            for run in same:
                named = [f"[{preset}]"] if len(partitions) > 1 else []
                run.presets = preset
                named += [f"{k}={configs[id(run)].get(k)}" for k in varying
                          if k not in usual or repr(configs[id(run)].get(k)) != repr(usual[k])]
                run.usual = usual
                for k in varying_tasks:
                    if k == "diagnostic" and k in run.tasks:
                        named.append("(diagnostic)")
                    elif k != "diagnostic" and k in run.tasks and run.tasks[k] != _usual(same, k):
                        named.append(f"{k}={run.tasks[k]}")
                run.variant = " ".join(named)


def _identity(run: RunData, fields: set[str], task_keys: set[str]) -> str:
    """What makes ``run`` the agent it is over ``fields``: its config there (RAN_WITH's value where it lacks a
    field added later) and its tasks over ``task_keys`` (those both compared runs record: an older run that
    does not say what it trained on is not thereby another agent, as in :func:`_name_variants`)."""
    config = {k: run.config.get(k, RAN_WITH.get(k)) for k in sorted(fields - NOT_VARIANT)}
    return repr((config, sorted((k, v) for k, v in run.tasks.items() if k in task_keys)))


def _preset_partitions(group: list[RunData]) -> dict[str, set[str]]:
    """The group's presets, joined where a run of one and a run of another have the same config and tasks:
    {"fast/long": {"fast", "long"}, "demo": {"demo"}}."""
    parent = {r.preset: r.preset for r in group}

    def root(p):
        while parent[p] != p:
            p = parent[p]
        return p

    for i, a in enumerate(group):
        for b in group[i + 1:]:
            fields = set(a.config) | set(b.config)
            task_keys = (set(a.tasks) & set(b.tasks)) | ({"diagnostic"} & (set(a.tasks) | set(b.tasks)))
            if root(a.preset) != root(b.preset) and _identity(a, fields, task_keys) == _identity(b, fields, task_keys):
                parent[root(b.preset)] = root(a.preset)
    joined: dict[str, set[str]] = {}
    for preset in parent:
        joined.setdefault(root(preset), set()).add(preset)
    return {"/".join(sorted(presets)): presets for presets in joined.values()}


_NO_USUAL = object()


def _usual_value(key: str, values: list):
    """The value a name leaves ``key`` out at: RAN_WITH's, else the one most values share; _NO_USUAL on a tie."""
    if key in RAN_WITH:
        return RAN_WITH[key]
    counts: dict[str, list] = {}
    for value in values:
        counts.setdefault(repr(value), []).append(value)
    ranked = sorted(counts.values(), key=len, reverse=True)
    return ranked[0][0] if len(ranked) == 1 or len(ranked[0]) > len(ranked[1]) else _NO_USUAL


def _usual(runs: list[RunData], key: str) -> str:
    """The value of ``RunData.tasks[key]`` most of ``runs`` have (ties: the longer, then the first in order)."""
    values = [r.tasks[key] for r in runs if key in r.tasks]
    return max(sorted(set(values)), key=lambda v: (values.count(v), len(v)))
