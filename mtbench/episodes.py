"""The kept meta-test episodes of a run folder, ``episodes.jsonl``: its schema, its lines, reading it back.

A run keeps, at its last evaluation (and every ``keep_episodes_every``-th), the whole meta-test
adaptation run of a few test tasks (:func:`kept_tasks`: the first ``per_type`` of each test type),
so that a report can draw where the body went and ``mtbench render`` can replay it. Agents write
it (``baselines.runner``); the report reads it with :func:`read` and nothing else: no torch, no
agent code. One JSON object per line:

| key | value |
| --- | --- |
| ``policy`` | ``"agent"`` (the run's agent) or ``"oracle"`` (the family's scripted oracle, one episode per task, written once) |
| ``iteration`` | the evaluated iteration; null for the oracle |
| ``split``, ``task_index``, ``task_type`` | as in ``eval.jsonl`` (the split is ``"test"``) |
| ``task`` | the whole task, ``Task.to_dict()`` (its params: goal, direction, layout, ...) |
| ``evaluation_run`` | which of the ``num_evals`` adaptation runs this is (0, the first); null for the oracle |
| ``marks`` | ``env.task_marks()``: what the task points at (``goal``, ``goal_radius``, ``direction``, ...) |
| ``pose_fields`` | the names of a pose row's entries, ``env.body_pose()``'s keys (``["x", "y", "heading"]``) |
| ``episodes`` | the adaptation run's episodes in order, each as below |

Each episode: ``code`` (what the agent acted on: ``"prior"``, ``"posterior"`` or ``"told"``, the
task's features for known-task SAC and the oracle), ``pose`` (one row per pose field at the reset
and after every step: T + 1 rows for T steps), ``rewards`` (T), ``return`` (their sum, unrounded)
and ``success`` (the last step's ``info["success"]``, null where the type has none). Episode
boundaries are the list's: an episode is one entry, whatever the autoreset did. Poses and rewards
are rounded to ``DECIMALS`` places (millimetres), which keeps a ``fast`` run's file near 100 kB.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from pathlib import Path

from mtbench.task import Task

FILE = "episodes.jsonl"
DECIMALS = 3
POLICIES = ("agent", "oracle")
CODES = ("prior", "posterior", "told")
LINE_KEYS = ("policy", "iteration", "split", "task_index", "task_type", "task", "evaluation_run", "marks",
             "pose_fields", "episodes")
EPISODE_KEYS = ("code", "pose", "rewards", "return", "success")


def kept_tasks(tasks: Sequence[Task], types: Sequence[str], per_type: int) -> list[Task]:
    """The first ``per_type`` tasks of each of ``types`` among ``tasks``, in the tasks' order."""
    if isinstance(per_type, bool) or not isinstance(per_type, int) or per_type < 0:
        raise ValueError(f"per_type must be a non-negative int, got {per_type!r}")
    counts = dict.fromkeys(types, 0)
    out = []
    for task in tasks:
        if task.type in counts and counts[task.type] < per_type:
            counts[task.type] += 1
            out.append(task)
    return out


def _round(value: float) -> float:
    return round(float(value), DECIMALS) + 0.0  # + 0.0: no "-0.0" in the file


def episode(poses: Sequence[Mapping[str, float]], rewards: Sequence[float], code: str, success: bool | None) -> dict:
    """One episode as the file holds it, from its ``body_pose()`` dicts (the reset's, then one per step)."""
    if code not in CODES:
        raise ValueError(f"code {code!r} is not one of {CODES}")
    if len(poses) != len(rewards) + 1:
        raise ValueError(f"an episode of {len(rewards)} steps has {len(rewards) + 1} poses, got {len(poses)}")
    fields = list(poses[0])
    return {"code": code, "pose": [[_round(p[f]) for f in fields] for p in poses],
            "rewards": [_round(r) for r in rewards], "return": float(sum(float(r) for r in rewards)),
            "success": None if success is None else bool(success)}


def line(task: Task, pose_fields: Sequence[str], marks: Mapping, episodes: list[dict], *, policy: str,
         iteration: int | None, evaluation_run: int | None) -> dict:
    """One line of the file: a task's kept adaptation run (or oracle episode)."""
    if policy not in POLICIES:
        raise ValueError(f"policy {policy!r} is not one of {POLICIES}")
    return {"policy": policy, "iteration": iteration, "split": task.split, "task_index": task.index,
            "task_type": task.type, "task": task.to_dict(), "evaluation_run": evaluation_run,
            "marks": dict(marks), "pose_fields": list(pose_fields), "episodes": episodes}


def dumps(record: dict) -> str:
    """A line's text, keys sorted, without its newline."""
    return json.dumps(record, sort_keys=True, separators=(",", ":"))


def _check(record) -> None:
    if not isinstance(record, dict):
        raise ValueError(f"a line is a JSON object, got {type(record).__name__}")
    missing = [k for k in LINE_KEYS if k not in record]
    if missing:
        raise ValueError(f"no {missing}")
    if record["policy"] not in POLICIES:
        raise ValueError(f"policy {record['policy']!r} is not one of {POLICIES}")
    width = len(record["pose_fields"])
    for n, ep in enumerate(record["episodes"]):
        missing = [k for k in EPISODE_KEYS if k not in ep]
        if missing:
            raise ValueError(f"episode {n} has no {missing}")
        if ep["code"] not in CODES:
            raise ValueError(f"episode {n}'s code {ep['code']!r} is not one of {CODES}")
        if len(ep["pose"]) != len(ep["rewards"]) + 1 or any(len(row) != width for row in ep["pose"]):
            raise ValueError(f"episode {n} has {len(ep['pose'])} pose rows for {len(ep['rewards'])} steps "
                             f"and {width} pose fields")


def read(path: str | Path) -> tuple[list[dict], list[str]]:
    """The file's lines, checked against the schema, and notes; a last line cut short by a kill is dropped
    (with a note), any other malformed line is a ValueError naming it."""
    path = Path(path)
    lines = path.read_text().splitlines()
    out, notes = [], []
    for n, text in enumerate(lines):
        try:
            record = json.loads(text)
            _check(record)
        except (ValueError, TypeError) as error:
            if n == len(lines) - 1:
                notes.append(f"{path.name}: dropped its last line, cut short ({error})")
                break
            raise ValueError(f"{path.name} line {n + 1} is corrupt: {error}") from None
        out.append(record)
    return out, notes
