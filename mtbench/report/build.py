"""Run folders to ``report.md``, a self-contained ``report.html`` and ``figures/*.png``.

The document is a list of blocks (heading, paragraph, table, figure) rendered twice, to Markdown
and to HTML, so both say the same. Everything is sorted and formatted with fixed precision, and
the bootstraps are seeded: the same runs give the same report.
"""

from __future__ import annotations

import base64
import dataclasses
import html
import itertools
import math
import re
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator, NamedTuple

import numpy as np

from mtbench.report import figures
from mtbench.report.runs import AGENT_NAMES, RAN_WITH, UPPER_BOUND, RunData, load_runs, run_commit
from mtbench.report.stats import (bootstrap_difference_ci, iqm, mean, probability_of_improvement,
                                  probability_of_improvement_of_each, stratified_bootstrap_ci)

UPPER_BOUND_NAME = AGENT_NAMES[UPPER_BOUND]
SOLVED = 0.8  # an upper bound below this (normalised) has not solved the tasks: no gap can be read as inference


@dataclass
class Block:
    kind: str  # "h1", "h2", "p", "table", "figure"
    text: str = ""
    header: tuple = ()
    rows: tuple = ()
    path: str = ""


def group(runs: list[RunData]) -> figures.Groups:
    out: figures.Groups = {}
    for run in runs:
        out.setdefault(run.setting, {}).setdefault(run.label, []).append(run)
    return out


# ---------------------------------------------------------------------------------------- scores
def score_matrix(runs: list[RunData], task_type: str | None, late: bool = False) -> tuple[np.ndarray, str]:
    """(seeds, test tasks) final returns at each run's last evaluation, and how they are normalised:
    "oracle" (per task with its oracle and random returns, where every run has references), "learned"
    (per task type with the learned reference, where every run has one and none an oracle) or ""
    (raw returns). ``task_type`` None takes every test task. ``late``: each task's mean over the
    evaluations in the last tenth of training (:func:`figures.late_records`) instead of the last one."""
    scale = figures.scale_of(runs)
    records = figures.late_records if late else figures.final_records
    rows = []
    for run in runs:
        recs = [r for r in records(run) if task_type is None or r["task_type"] == task_type]
        values = [r["final_return"] for r in recs]
        if scale == "oracle":
            refs = {t["task_index"]: t for t in run.references["tasks"]}
            values = [(v - refs[r["task_index"]]["random"]) / (refs[r["task_index"]]["oracle"] - refs[r["task_index"]]["random"])
                      for v, r in zip(values, recs)]
        elif scale == "learned":
            refs = {t: (ref["learned"], ref["random"]) for t, ref in run.learned["types"].items()}
            values = [(v - refs[r["task_type"]][1]) / (refs[r["task_type"]][0] - refs[r["task_type"]][1])
                      for v, r in zip(values, recs)]
        rows.append(values)
    if len({len(r) for r in rows}) != 1:
        raise ValueError(f"runs of one agent evaluated different test tasks: {[len(r) for r in rows]}")
    return np.array(rows, np.float64), scale


SCALE_COLUMN = {"oracle": "oracle", "learned": "learned reference", "": "no"}


def _ci(x: np.ndarray, stat) -> str:
    if len(x) < 2:  # one seed: resampling seeds has nothing to vary
        return f"{stat(x):.3f} (one seed)"
    lo, hi = stratified_bootstrap_ci(x, stat)
    return f"{stat(x):.3f} [{lo:.3f}, {hi:.3f}]"


def success_rate(runs: list[RunData], task_type: str | None) -> str:
    """Mean success of the final episode over seeds and test tasks at the last evaluation ('' where
    the tasks have no notion of success)."""
    flags = [r["success"] for run in runs for r in figures.final_records(run)
             if "success" in r and (task_type is None or r["task_type"] == task_type)]
    return f"{np.mean(flags):.0%}" if flags else ""


def final_table(groups: figures.Groups) -> Block:
    rows = []
    for setting, by_label in groups.items():
        for label, runs in by_label.items():
            for task_type in [None, *runs[0].types()] if len(runs[0].types()) > 1 else [None]:
                scores, normalised = score_matrix(runs, task_type)
                raw, _ = score_matrix([_raw(r) for r in runs], task_type)
                rows.append((setting, label, task_type or "all", str(len(runs)), _ci(scores, iqm), _ci(scores, mean),
                             f"{raw.mean():.2f}", SCALE_COLUMN[normalised], success_rate(runs, task_type)))
    return Block("table", header=("setting", "agent", "task type", "seeds", "IQM [95% CI]", "mean [95% CI]",
                                  "mean raw return", "normalised", "success"), rows=tuple(rows))


def _raw(run: RunData) -> RunData:
    return dataclasses.replace(run, references=None, learned=None)


def same_tasks(a: list[RunData], b: list[RunData]) -> bool:
    """Whether two agents' runs scored the same test tasks: only then are their scores compared."""
    return a[0].tasks.get("evaluated") == b[0].tasks.get("evaluated")


def _not_compared(setting: str, a: str, runs_a: list[RunData], b: str, runs_b: list[RunData]) -> str:
    return (f"{setting}: {a} and {b} are not compared: they scored different test tasks "
            f"({runs_a[0].tasks.get('evaluated')} and {runs_b[0].tasks.get('evaluated')}).")


def improvement_with_ci(x: np.ndarray, y: np.ndarray) -> tuple[float, float, float]:
    """P(X > Y) with a 95% stratified-bootstrap interval (seeds resampled within each task)."""
    rng, reps, cols = np.random.default_rng(0), 1000, np.arange(x.shape[1])
    if x.shape == y.shape:  # the draws alternate between x and y: with one shape, one call makes them all
        rows = rng.integers(0, len(x), (reps, 2, *x.shape))
        xs, ys = x[rows[:, 0], cols], y[rows[:, 1], cols]
    else:
        draws = [(rng.integers(0, len(x), x.shape), rng.integers(0, len(y), y.shape)) for _ in range(reps)]
        xs, ys = np.stack([x[a, cols] for a, _ in draws]), np.stack([y[b, cols] for _, b in draws])
    lo, hi = np.percentile(probability_of_improvement_of_each(xs, ys), [2.5, 97.5])
    return probability_of_improvement(x, y), float(lo), float(hi)


def _pairwise(x: np.ndarray, y: np.ndarray) -> tuple[tuple[float, float, float], ...]:
    """(IQM, CI low, CI high) of each score matrix, and P(X > Y) with its interval."""
    return (iqm(x), *stratified_bootstrap_ci(x, iqm)), (iqm(y), *stratified_bootstrap_ci(y, iqm)), improvement_with_ci(x, y)


def improvement_table(groups: figures.Groups) -> Block | None:
    rows = []
    for setting, by_label in groups.items():
        for a, b in itertools.combinations(sorted(by_label), 2):
            if len(by_label[a]) < 2 or len(by_label[b]) < 2:  # as the findings: no comparison from one seed
                continue
            p, lo, hi = improvement_with_ci(score_matrix(by_label[a], None)[0], score_matrix(by_label[b], None)[0])
            rows.append((setting, a, b, f"{p:.3f} [{lo:.3f}, {hi:.3f}]"))
    if not rows:
        return None
    return Block("table", header=("setting", "agent X", "agent Y", "P(X > Y) [95% CI]"), rows=tuple(rows))


def cost_table(runs: list[RunData]) -> Block:
    rows = []
    for run in runs:
        train_s = np.nansum(run.column("time_train_s"))
        grad = run.column("grad_steps")[-1]
        rows.append((run.setting, run.label, str(run.seed), str(int(run.column("iteration")[-1]) + 1),
                     f"{run.column('time_total_s')[-1] / 3600:.2f}", f"{int(run.column('env_steps')[-1])}",
                     f"{int(grad)}", f"{grad / train_s:.1f}" if train_s > 0 else "n/a", run.preset))
    return Block("table", header=("setting", "agent", "seed", "iterations", "wall time (h)", "env steps",
                                  "gradient steps", "gradient steps/s (training)", "preset"), rows=tuple(rows))


# ------------------------------------------------------------------------------------- yardstick
def _is_reference_source(runs: list[RunData]) -> bool:
    """The runs' learned reference was built from runs of these folder names (the upper bound's own runs)."""
    return all(r.learned and r.path.name in r.learned["provenance"]["runs"] for r in runs)


def _pair_scores(ub: list[RunData], agent: list[RunData], task_type: str | None,
                 late: bool = False) -> tuple[np.ndarray, np.ndarray, str]:
    """The two agents' score matrices on one scale (raw returns for both where their normalisations differ)."""
    x, sx = score_matrix(ub, task_type, late)
    y, sy = score_matrix(agent, task_type, late)
    if sx != sy:
        x, _ = score_matrix([_raw(r) for r in ub], task_type, late)
        y, _ = score_matrix([_raw(r) for r in agent], task_type, late)
        sx = ""
    return x, y, sx


def inference_gap(x: np.ndarray, y: np.ndarray) -> tuple[float, float, float] | None:
    """Upper bound's IQM minus the agent's with its 95% interval; None where either has one seed."""
    if len(x) < 2 or len(y) < 2:
        return None
    return bootstrap_difference_ci(x, y, iqm)


def _gap_cell(gap: tuple[float, float, float] | None, x: np.ndarray, y: np.ndarray) -> str:
    return f"{iqm(x) - iqm(y):.3f} (one seed: no interval)" if gap is None else f"{gap[0]:.3f} [{gap[1]:.3f}, {gap[2]:.3f}]"


def _budget(runs: list[RunData]) -> tuple[int, ...]:
    """The gradient steps the runs ended at (one value where they all ran the same budget): what the yardstick
    pairs on. A preset's name is not the budget: ``fast`` resumed to 360 iterations is ``long``."""
    return tuple(sorted({int(r.column("grad_steps")[-1]) for r in runs}))


def _steps(budget: tuple[int, ...]) -> str:
    return "/".join(f"{g:,}" for g in budget)


def _pairs(by_label: dict[str, list[RunData]], bounds: list[str], others: list[str]) -> dict[str, list[str]]:
    """Each upper bound's agents: those at its budget; an agent with no upper bound at its budget is paired with
    every upper bound (its rows and findings say the budgets differ), so that every agent has a row."""
    pairs = {ub: [] for ub in bounds}
    for agent in others:
        same = [ub for ub in bounds if _budget(by_label[ub]) == _budget(by_label[agent])]
        for ub in same or bounds:
            pairs[ub].append(agent)
    return pairs


def _gap_finding(setting: str, task_type: str | None, agent: str, ub: list[RunData], runs: list[RunData],
                 x: np.ndarray, y: np.ndarray, scale: str, gap: tuple[float, float, float] | None) -> str:
    """What one row of the yardstick table says, in words, conditional on its numbers (``gap``: :func:`inference_gap`)."""
    where = f"On {setting}, all test tasks" if task_type is None else f"On {setting} '{task_type}'"
    on = {"oracle": "oracle-normalised", "learned": "learned reference", "": "raw returns"}[scale]
    u, a = iqm(x), iqm(y)
    if gap is None:
        few = [name for name, r in (("the upper bound", ub), (agent, runs)) if len(r) < 2]
        has = "has one seed" if len(few) == 1 else "have one seed each"
        return (f"{where} ({on}), the upper bound reaches {u:.2f} and {agent} {a:.2f}, a difference of {u - a:.2f}; "
                f"{' and '.join(few)} {has}, so there is no interval and no claim about a gap.")
    g, lo, hi = gap
    text = f"{where} ({on}), the upper bound reaches {u:.2f} and {agent} {a:.2f}: a gap of {g:.2f} [{lo:.2f}, {hi:.2f}]"
    none = lo <= 0 <= hi
    if not scale:
        if none:
            return text + (": no gap is detectable (the interval contains 0); without an oracle or a learned "
                           "reference there is no saying how much of the task either solves.")
        return text + (f": being told the task {'raises' if lo > 0 else 'lowers'} the return at this budget, but "
                       "without an oracle or a learned reference there is no saying whether the upper bound solves "
                       "the task, so the gap is not read as the cost of inference.")
    ub_grad, grad = _budget(ub), _budget(runs)
    if ub_grad != grad:
        return text + (f": but the budgets differ (the upper bound {'/'.join(map(str, ub_grad))} gradient steps, "
                       f"{agent} {'/'.join(map(str, grad))}; no upper bound ran at {agent}'s), so the gap mixes task "
                       "inference with budget.")
    what = "these tasks" if task_type is None else "this type"
    if none:
        below = f"; the upper bound itself is below {SOLVED}, so the budget is too small for {what}" if u < SOLVED else ""
        return text + f": no gap is detectable (the interval contains 0){below}."
    if hi < 0:
        return text + (f": {agent} scores above the upper bound, so being told the task did not help at this "
                       "budget and the gap says nothing about inference.")
    if u < SOLVED and scale == "oracle":
        # The agent's shortfall from the oracle splits into the upper bound's own and the gap.
        return text + (f": the upper bound itself is below {SOLVED}, so the budget is too small to solve {what}; "
                       f"of {agent}'s shortfall from the oracle ({1 - a:.2f}), {1 - u:.2f} is budget and control "
                       f"(the upper bound's own) and {g:.2f} is the cost of inferring the task at this budget.")
    if scale == "learned":
        return text + (f": {agent}'s shortfall against the upper bound is task inference, not control or budget "
                       "(with no oracle, whether the upper bound itself solves the task is not known).")
    return text + f": {agent}'s shortfall is task inference, not control or budget."


class _Comparison(NamedTuple):
    """One row of the yardstick: an upper bound against one agent (None: the bound has no agent) on one task type."""
    setting: str
    ub_label: str
    named: str  # "<bound label>: " where the setting has several upper bounds, else ""
    ub: list[RunData]
    task_type: str | None  # None: all test tasks
    agent: str | None
    runs: list[RunData]  # the agent's runs ([] without an agent)
    others: bool  # the setting has agents other than upper bounds (at some budget)


def _comparisons(groups: figures.Groups) -> Iterator[_Comparison]:
    """Every (setting, upper bound, test task type, agent) the yardstick reads, in its order: the upper bound's
    agents are :func:`_pairs`'s, the task types all test tasks then each type (where there are several)."""
    for setting, by_label in groups.items():
        bounds = [label for label, runs in by_label.items() if runs[0].is_upper_bound]
        others = [label for label, runs in by_label.items() if not runs[0].is_upper_bound]
        for ub_label, agents in _pairs(by_label, bounds, others).items():
            ub = by_label[ub_label]
            named = f"{ub_label}: " if len(bounds) > 1 else ""
            types = ub[0].types()
            for task_type in [None, *types] if len(types) > 1 else [None]:
                for agent in agents or [None]:
                    yield _Comparison(setting, ub_label, named, ub, task_type, agent, by_label[agent] if agent else [],
                                      bool(others))


FinalGaps = dict[tuple[str, str, str | None, str], tuple[np.ndarray, np.ndarray, str, tuple[float, float, float] | None]]


def _final_pair(c: _Comparison, finals: FinalGaps) -> tuple[np.ndarray, np.ndarray, str, tuple[float, float, float] | None]:
    """A compared pair's final score matrices, their scale and the inference gap, computed once per report into
    ``finals`` (the yardstick and its late-training table both read them; the gap's bootstrap is the cost)."""
    key = (c.setting, c.ub_label, c.task_type, c.agent)
    if key not in finals:
        x, y, scale = _pair_scores(c.ub, c.runs, c.task_type)
        finals[key] = x, y, scale, inference_gap(x, y)
    return finals[key]


def yardstick(groups: figures.Groups, finals: FinalGaps | None = None) -> tuple[Block | None, list[str]]:
    """The upper bound against each other agent at the same budget (gradient steps; :func:`_pairs`), per setting
    with known-task runs and per test task type: both IQMs and the inference gap with intervals; and the findings
    in words. (None, []) without such runs. ``finals`` caches the compared pairs' final scores for
    :func:`late_yardstick`."""
    finals = {} if finals is None else finals
    rows, text = [], []
    for c in _comparisons(groups):
        setting, ub_label, named, ub, task_type, agent, runs, others = c
        if agent is None:
            x, scale = score_matrix(ub, task_type)
            rows.append((setting, task_type or "all", SCALE_COLUMN[scale], named + _ci(x, iqm),
                         "(no other agent at this budget)" if others else "(no other agent)",
                         f"{len(ub)} / -", f"{_steps(_budget(ub))} / -", "", ""))
            continue
        steps = f"{_steps(_budget(ub))} / {_steps(_budget(runs))}"
        if not same_tasks(ub, runs):
            if task_type is None:
                x, scale = score_matrix(ub, None)
                rows.append((setting, "all", SCALE_COLUMN[scale], named + _ci(x, iqm), agent,
                             f"{len(ub)} / {len(runs)}", steps, "", "not compared: other test tasks"))
                text.append(_not_compared(setting, ub_label, ub, agent, runs))
            continue
        x, y, scale, gap = _final_pair(c, finals)
        gap_cell = _gap_cell(gap, x, y)
        if _budget(ub) != _budget(runs):
            gap_cell += " (budgets differ)"
        rows.append((setting, task_type or "all", SCALE_COLUMN[scale], named + _ci(x, iqm), agent,
                     f"{len(ub)} / {len(runs)}", steps, _ci(y, iqm), gap_cell))
        text.append(_gap_finding(setting, task_type, agent, ub, runs, x, y, scale, gap))
    if not rows:
        return None, []
    header = ("setting", "task type", "normalised", "upper bound IQM [95% CI]", "agent", "seeds (bound / agent)",
              "gradient steps (bound / agent)", "agent IQM [95% CI]", "inference gap = bound − agent [95% CI]")
    return Block("table", header=header, rows=tuple(rows)), text


def _as_published(run: RunData) -> bool:
    """The run is its algorithm as published: every field mtbench added at the value PEARL ran with (``RAN_WITH``),
    PEARL's information bottleneck on (oyster's), and the usual tasks (no ``trained=``/``evaluated=``/diagnostic)."""
    published = {**RAN_WITH, "use_information_bottleneck": True}
    config = {k: run.config.get(k, RAN_WITH.get(k)) for k in published}
    if any(v is not None and repr(v) != repr(published[k]) for k, v in config.items()):
        return False
    return not any(t.startswith(("trained=", "evaluated=")) or t == "(diagnostic)" for t in run.variant.split())


def _named_fields(run: RunData) -> int:
    return sum(1 for t in run.variant.split() if "=" in t)


def _published_agent(labels: list[str], by_label: dict[str, list[RunData]]) -> str | None:
    """Of ``labels`` (agents of one algorithm), the one :func:`_as_published`, with the fewest named fields, then
    the most seeds (a bf16 seed beside three fp32 ones is the same algorithm); None where none is."""
    published = [label for label in labels if _as_published(by_label[label][0])]
    if not published:
        return None
    return min(published, key=lambda label: (_named_fields(by_label[label][0]), -len(by_label[label]), label))


def _seeds(runs: list[RunData]) -> str:
    """The ", N seeds" that follows an interval; empty for one seed, whose score says "(one seed)" itself."""
    return f", {len(runs)} seeds" if len(runs) > 1 else ""


def _headline_bound(by_label: dict[str, list[RunData]]) -> str | None:
    """The setting's upper bound at its largest budget (ties: the most seeds); None without one."""
    bounds = [label for label, runs in by_label.items() if runs[0].is_upper_bound]
    if not bounds:
        return None
    return max(bounds, key=lambda label: (max(_budget(by_label[label])), len(by_label[label])))


def headline(groups: figures.Groups, finals: FinalGaps | None = None) -> tuple[Block | None, list[str]]:
    """The yardstick at each setting's largest budget, one row per setting and test task type: the upper bound,
    then for each algorithm its agent as published (:func:`_published_agent`) and its inference gap, and the best
    agent of any algorithm at that budget, chosen on the same final scores. Agents at other budgets are in
    :func:`yardstick`'s table; an algorithm that ran in the setting only at other budgets says so. ``finals``: as
    :func:`yardstick`'s (the same pairs' scores and gaps). (None, []) without upper-bound runs."""
    finals = {} if finals is None else finals
    algos = sorted({r.algo for by_label in groups.values() for rs in by_label.values() for r in rs
                    if not r.is_upper_bound}, key=lambda a: (a != "pearl", a))
    rows, notes = [], []
    for setting, by_label in groups.items():
        ub_label = _headline_bound(by_label)
        if ub_label is None:
            continue
        ub = by_label[ub_label]
        budget = _budget(ub)
        at = [label for label, runs in by_label.items()
              if not runs[0].is_upper_bound and _budget(runs) == budget and same_tasks(ub, runs)]
        types = ub[0].types()
        for task_type in [None, *types] if len(types) > 1 else [None]:
            x, scale = score_matrix(ub, task_type)
            pairs = {agent: _final_pair(_Comparison(setting, ub_label, "", ub, task_type, agent, by_label[agent], True),
                                        finals) for agent in at}

            def shown(agent: str) -> list[str]:
                """The agent's cell and its gap cell (the agent's interval is bootstrapped only for those shown)."""
                bx, y, pair_scale, gap = pairs[agent]
                raw = "" if pair_scale == scale else " (raw returns: the two are normalised differently)"
                return [f"{agent}: {_ci(y, iqm)}{_seeds(by_label[agent])}{raw}", _gap_cell(gap, bx, y) + raw]

            cells = []
            for algo in algos:
                published = _published_agent([a for a in at if by_label[a][0].algo == algo], by_label)
                if published is not None:
                    cells += shown(published)
                elif any(runs[0].algo == algo and _budget(runs) == budget and not same_tasks(ub, runs)
                         for runs in by_label.values()):
                    cells += [f"at {_steps(budget)} steps only on other test tasks: not compared", ""]
                elif any(runs[0].algo == algo for runs in by_label.values()):
                    cells += [f"not run at {_steps(budget)} steps as published", ""]
                else:
                    cells += ["", ""]
            seeded = [a for a in at if len(by_label[a]) > 1] or at  # a lucky single seed is no best
            best = max(seeded, key=lambda a: iqm(pairs[a][1]), default=None)
            cells += shown(best) if best else ["", ""]
            rows.append((setting, task_type or "all", SCALE_COLUMN[scale], _steps(budget),
                         f"{ub_label}: {_ci(x, iqm)}{_seeds(ub)}", *cells))
    if not rows:
        return None, []
    notes.append("An algorithm as published is its agent with every field mtbench added at the value PEARL (oyster) "
                 "ran with and PEARL's information bottleneck on; where several such agents ran (a precision, a "
                 "node count), the one whose name lists the fewest fields, then the most seeds. The best agent is "
                 "the highest final IQM of any algorithm and variant at the budget (of those with two or more seeds, "
                 "where any has), chosen on the same scores it shows, so its score is optimistic (a winner among "
                 "many variants); its gap is the smallest inference gap any agent reached here, not a held-out "
                 "estimate.")
    names = [AGENT_NAMES.get(algo, algo) for algo in algos]
    header = ("setting", "task type", "normalised", "gradient steps", "upper bound IQM [95% CI]",
              *(c for name in names for c in (f"{name} as published: IQM [95% CI]", f"{name}'s gap [95% CI]")),
              "best agent at this budget: IQM [95% CI]", "its gap [95% CI]")
    return Block("table", header=header, rows=tuple(rows)), notes


DETECTED = {"gap": "a gap", "none": "no detectable gap", "above": "the agent above the upper bound"}


def _detectable(gap: tuple[float, float, float] | None) -> str:
    """'gap', 'none' (the interval contains 0), 'above' (the agent above the bound) or '' (one seed)."""
    if gap is None:
        return ""
    return "none" if gap[1] <= 0 <= gap[2] else ("gap" if gap[1] > 0 else "above")


def late_yardstick(groups: figures.Groups, finals: FinalGaps | None = None) -> tuple[Block | None, list[str]]:
    """The yardstick's compared rows read on each (seed, test task)'s mean over the evaluations of the last tenth
    of training (:func:`figures.late_iterations`) beside the final-evaluation gap, and a sentence for each row
    whose two readings differ on whether a gap is detectable. A final evaluation is one draw of a noisy curve:
    a run whose inference flips now and then can land its last evaluation on a flip, or miss all of them. A pair
    with a run whose window cannot be read (an evaluation in it scored other tasks than the last) gets a
    sentence saying so instead of rows. ``finals``: as :func:`yardstick`'s (the final gaps it computed)."""
    finals = {} if finals is None else finals
    rows, text = [], []
    for c in _comparisons(groups):
        setting, _, named, ub, task_type, agent, runs, _ = c
        if agent is None or not same_tasks(ub, runs):
            continue
        try:
            x, y, scale = _pair_scores(ub, runs, task_type, late=True)
        except ValueError as error:  # the yardstick's final scores stand; only this row cannot be read
            if task_type is None:
                text.append(f"{setting}, {agent}: no late-training row: {error}.")
            continue
        fx, fy, _, final = _final_pair(c, finals)
        late = inference_gap(x, y)
        differ = " (budgets differ)" if _budget(ub) != _budget(runs) else ""
        late_cell, final_cell = _gap_cell(late, x, y) + differ, _gap_cell(final, fx, fy) + differ
        counts = [_steps(tuple(sorted({len(figures.late_iterations(r)) for r in rs}))) for rs in (ub, runs)]
        rows.append((setting, task_type or "all", SCALE_COLUMN[scale], agent, " / ".join(counts),
                     named + _ci(x, iqm), _ci(y, iqm), late_cell, final_cell))
        a, b = _detectable(final), _detectable(late)
        if a and b and a != b and not differ:  # across budgets no gap is read, either way
            where = f"On {setting}, all test tasks" if task_type is None else f"On {setting} '{task_type}'"
            text.append(f"{where}, {agent}: the final evaluation shows {DETECTED[a]} ({final_cell}), the "
                        f"mean over the last {figures.LATE:.0%} of training {DETECTED[b]} ({late_cell}). "
                        "The final score is one evaluation of a noisy curve; the learning curves show "
                        "which reading is typical.")
    if not rows:
        return None, text
    late = f"last {figures.LATE:.0%}"
    header = ("setting", "task type", "normalised", "agent", "evaluations averaged (bound / agent)",
              f"upper bound, {late} IQM [95% CI]", f"agent, {late} IQM [95% CI]",
              f"gap over the {late} [95% CI]", "final-evaluation gap [95% CI]")
    return Block("table", header=header, rows=tuple(rows)), text


def learned_notes(groups: figures.Groups) -> list[str]:
    """One paragraph per setting normalised with a learned reference: what the reference is and where it came from."""
    out = []
    for setting, by_label in groups.items():
        runs = [r for rs in by_label.values() for r in rs]
        entry = next((r.learned for r in runs if r.learned), None)
        if entry is None or figures.scale_of(runs) != "learned":
            continue
        prov = entry["provenance"]
        refs = "; ".join(f"'{t}' {r['learned']:.2f} against random {r['random']:.2f}"
                         for t, r in sorted(entry["types"].items()))
        seeds = ", ".join(map(str, prov["seeds"]))
        note = (f"{setting} has no scripted oracle: its scores are normalised per task type with the learned "
                f"reference of {Path(entry['path']).name}, (R − random)/(learned − random), where 'learned' is "
                f"{prov['agent']}'s mean final test return at preset {prov['preset']}, after {prov['iteration'] + 1} "
                f"iterations (seeds {seeds}; runs "
                f"{', '.join(prov['runs'])}; commit {', '.join(c[:10] for c in prov['commits'])}; built {prov['date']}) "
                f"and 'random' a seeded random policy's return on the same test tasks: {refs}. It is not an oracle: "
                f"1 is what the agent told the task reached, not a solution of the task.")
        ub = [r for r in runs if r.is_upper_bound]
        if ub and _is_reference_source(ub):
            note += (f" The {UPPER_BOUND_NAME} runs in this report were the reference's own (same folder names), so "
                     f"their score is about 1 by construction and each gap is 1 minus the agent's score.")
        out.append(note)
    return out


# ------------------------------------------------------------------------------------------ text
def findings(groups: figures.Groups) -> list[str]:
    """Plain statements of what the final scores show, including 'did not learn' and 'no difference'."""
    out = []
    for setting, by_label in groups.items():
        for label, runs in by_label.items():
            scores, normalised = score_matrix(runs, None)
            lo, hi = stratified_bootstrap_ci(scores, iqm)
            what = {"oracle": "oracle-normalised IQM", "learned": "IQM normalised with the learned reference",
                    "": "IQM return"}[normalised]
            verdict = ""
            if normalised and hi < 0.1:
                margin = "the oracle's" if normalised == "oracle" else "the learned reference's"
                verdict = f" It did not learn (below 0.1 of {margin} margin over random)."
            if normalised == "learned" and _is_reference_source(runs):
                verdict += (" The learned reference was built from runs of these names, so this score is about 1 "
                            "by construction.")
            interval = f"[{lo:.3f}, {hi:.3f}]" if len(runs) > 1 else "(one seed: no interval)"
            seeds = f"{len(runs)} seed{'s' if len(runs) > 1 else ''}"
            out.append(f"{setting}, {label} ({seeds}): final {what} {iqm(scores):.3f} {interval}.{verdict}")
            types = runs[0].types()
            if len(types) > 1 and normalised and len(runs) == 1:
                by_type = ", ".join(f"{t} {iqm(score_matrix(runs, t)[0]):.3f}" for t in types)
                out.append(f"{setting}, {label}: by type, {by_type} (one seed: no interval, no claim of a gap).")
            if len(types) > 1 and normalised and len(runs) > 1:
                cis = {t: (iqm(score_matrix(runs, t)[0]), *stratified_bootstrap_ci(score_matrix(runs, t)[0], iqm))
                       for t in types}
                best, worst = max(cis, key=lambda t: cis[t][0]), min(cis, key=lambda t: cis[t][0])
                overlap = cis[worst][2] >= cis[best][1]
                out.append(f"{setting}, {label}: by type, {best} {cis[best][0]:.3f} against {worst} "
                           f"{cis[worst][0]:.3f}; the intervals {'overlap (no clear gap)' if overlap else 'do not overlap: ' + best + ' is favoured'}.")
        labels = sorted(by_label)
        single = [label for label in labels if len(by_label[label]) < 2]
        if len(labels) > 1 and single:
            out.append(f"{setting}: no comparisons involving {', '.join(single)}: fewer than two seeds.")
        for a, b in itertools.combinations(labels, 2):
            if a in single or b in single:
                continue
            if not same_tasks(by_label[a], by_label[b]):
                out.append(_not_compared(setting, a, by_label[a], b, by_label[b]))
                continue
            x, _ = score_matrix(by_label[a], None)
            y, _ = score_matrix(by_label[b], None)
            (xa, xlo, xhi), (ya, ylo, yhi), (p, plo, phi) = _pairwise(x, y)
            poi = f"P({a} > {b}) = {p:.3f} [{plo:.3f}, {phi:.3f}]"
            poi += ", an interval that includes 0.5" if plo <= 0.5 <= phi else ""
            if xlo > yhi or ylo > xhi:
                winner = a if xa > ya else b
                out.append(f"{setting}: {winner} is ahead of {b if winner == a else a} (IQM intervals do not overlap); "
                           f"{poi}.")
            else:
                out.append(f"{setting}: no clear difference between {a} and {b} (IQM intervals overlap); {poi}.")
    return out + reward_mode_findings(groups) + collapse_findings(groups) + annealing_findings(groups)


def _late_mean(run: RunData, column: str) -> float:
    """A progress column's mean over the last ``figures.LATE`` of the run's iterations (NaN where not logged)."""
    it, values = run.column("iteration"), run.column(column)
    late = values[it >= figures.late_start(int(it[-1]))]
    return float(np.mean(late)) if np.isfinite(late).any() else float("nan")


def collapse_findings(groups: figures.Groups) -> list[str]:
    """Per agent and setting with the information bottleneck, the seeds whose posterior over z is the prior
    over the last ``figures.LATE`` of training (mean |mu| under ``figures.COLLAPSED_MEAN``, variance over
    ``figures.COLLAPSED_VAR``, against the prior's 0 and 1): there z carries nothing about the task, whatever
    the context, and the agent acts as one policy for every task of the setting."""
    out = []
    for setting, by_label in groups.items():
        for label, runs in by_label.items():
            runs = sorted((r for r in runs if r.config.get("use_information_bottleneck", True)
                           and r.config.get("latent", True) is not False
                           and "latent_z_var" in r.progress and "latent_z_mean_abs" in r.progress),
                          key=lambda r: r.seed)
            stats = [(r, _late_mean(r, "latent_z_mean_abs"), _late_mean(r, "latent_z_var")) for r in runs]
            collapsed = [(r, m, v) for r, m, v in stats if m < figures.COLLAPSED_MEAN and v > figures.COLLAPSED_VAR]
            if not collapsed:
                continue
            scores, normalised = score_matrix(runs, None)
            final = dict(zip((r.path for r in runs), scores.mean(axis=1)))
            what = {"oracle": "oracle-normalised", "learned": "normalised with the learned reference",
                    "": "return"}[normalised]
            names = ", ".join(str(r.seed) for r, _, _ in collapsed)
            text = (f"{setting}, {label}: z collapsed to the prior on seed{'s' if len(collapsed) > 1 else ''} {names} of "
                    f"{len(runs)}: over the last {figures.LATE:.0%} of training the posterior's mean |mu| is "
                    f"{' / '.join(f'{m:.3f}' for _, m, _ in collapsed)} and its variance "
                    f"{' / '.join(f'{v:.3f}' for _, _, v in collapsed)} (the prior's: 0 and 1), so z tells the policy "
                    f"nothing about the task. Final score ({what}, mean over test tasks): "
                    f"{' / '.join(f'{final[r.path]:.3f}' for r, _, _ in collapsed)}")
            others = [final[r.path] for r in runs if r.path not in {c.path for c, _, _ in collapsed}]
            text += f", against {' / '.join(f'{x:.3f}' for x in others)} for the other seeds." if others else "."
            out.append(text)
    return out


def annealing_findings(groups: figures.Groups) -> list[str]:
    """Per Modular PEARL setting, what its structures did over the last ``figures.LATE`` of training, seed by
    seed: the share of train tasks whose structure changed per iteration, the share of the proposals that
    changed a structure and did not raise the loss (accepted whatever the temperature), and the type-structure
    mutual information against its shuffled-type level; seeds whose structures nearly froze are named."""
    out = []
    for setting, by_label in groups.items():
        for label, runs in by_label.items():
            runs = [r for r in runs if "anneal_structures_changed" in r.progress]
            if not runs:
                continue
            runs = sorted(runs, key=lambda r: r.seed)
            changed = [_late_mean(r, "anneal_structures_changed") for r in runs]
            mi = [_late_mean(r, "anneal_structure_type_mi") for r in runs]
            chance = [_late_mean(r, "anneal_structure_type_mi_chance") for r in runs]
            seeds = " / ".join(str(r.seed) for r in runs)
            types = runs[0].types()
            text = (f"{setting}, {label}: over the last {figures.LATE:.0%} of training, seed{'s' if len(runs) > 1 else ''} "
                    f"{seeds}: structures changed on {' / '.join(f'{c:.0%}' for c in changed)} of train tasks per "
                    "iteration")
            improving = [_late_mean(r, "anneal_improving") for r in runs]
            if all(np.isfinite(improving)):
                text += (f"; {' / '.join(f'{x:.0%}' for x in improving)} of the proposals that changed a structure "
                         "did not raise the critic loss on their step's batch")
            if len(types) > 1:  # with one type the mutual information is 0 whatever the structures do
                text += f"; I(type; structure) {' / '.join(f'{m:.3f}' for m in mi)} nats"
                if any(np.isfinite(chance)):
                    text += f", {' / '.join('n/a' if np.isnan(c) else f'{c:.3f}' for c in chance)} with the types shuffled"
                text += f" (log {len(types)} = {math.log(len(types)):.2f} nats: the types fully separated)"
            text += "."
            level = [(str(r.seed), c) for r, m, c in zip(runs, mi, chance) if len(types) > 1 and m <= c + 1e-9]
            trivial = [seed for seed, c in level if c >= math.log(len(types)) - 1e-6]
            chance_level = [seed for seed, c in level if seed not in trivial]
            if trivial:  # one train task per type: every distinct assignment separates them, shuffled or not
                text += (f" On seed{'s' if len(trivial) > 1 else ''} {', '.join(trivial)} the structures separate the "
                         "types fully, but so do shuffled types: with so few train tasks any distinct structures do.")
            if chance_level:
                text += (f" On seed{'s' if len(chance_level) > 1 else ''} {', '.join(chance_level)} it is no higher than "
                         "with the types shuffled: the structures say nothing about the type beyond chance.")
            frozen = [str(r.seed) for r, c in zip(runs, changed) if c < figures.FROZEN]
            if frozen:
                text += (f" The structures of seed{'s' if len(frozen) > 1 else ''} {', '.join(frozen)} nearly froze "
                         f"(under {figures.FROZEN:.0%} changed per iteration): the annealing no longer moved them.")
            out.append(text)
    return out


def naming_notes(runs: list[RunData]) -> list[str]:
    """What the agents' names leave out: per setting, algorithm and preset, the usual value of each
    field that varies among its runs (``RunData.usual``), so a name without a field is not read as
    PEARL's default where the usual value is another."""
    usual: dict[tuple[str, str, str], dict] = {}
    for run in runs:
        if run.usual:
            usual.setdefault((run.setting, run.agent, run.presets or run.preset), {}).update(run.usual)
    if not usual:
        return []
    parts = [f"{setting}, {name} at preset {preset}: " + ", ".join(f"{k}={v}" for k, v in sorted(values.items()))
             for (setting, name, preset), values in sorted(usual.items())]
    return ["An agent's name lists the config fields where it differs from the other runs of its algorithm, "
            "setting and preset; a field at its usual value is left out of the name. The usual value is the "
            "one PEARL (oyster) ran with for a field added by mtbench later, otherwise the one most of those "
            "runs share. Left out where they have it: " + "; ".join(parts) + "."]


def repeated_seed_notes(groups: figures.Groups) -> list[str]:
    """One paragraph per agent that holds a seed more than once (the same config run again on another
    machine or commit): the report counts every run as a seed, and says so, since two runs of one seed
    start from the same weights and draws and are not independent samples of the agent."""
    out = []
    for setting, by_label in groups.items():
        for label, runs in sorted(by_label.items()):
            by_seed: dict[int, list[RunData]] = {}
            for run in runs:
                by_seed.setdefault(run.seed, []).append(run)
            repeated = {seed: rs for seed, rs in sorted(by_seed.items()) if len(rs) > 1}
            if not repeated:
                continue
            parts = "; ".join(f"seed {seed}: " + ", ".join(f"{r.path.name} ({_provenance(r)})" for r in rs)
                              for seed, rs in repeated.items())
            out.append(f"{setting}, {label}: {len(runs)} runs of {len(by_seed)} distinct seeds ({parts}). Each run "
                       f"counts as a seed in its intervals, but runs of one seed start from the same weights and "
                       f"random draws and part only where the machine or the code changed the numbers, so they are "
                       f"not independent: its intervals are narrower than {len(by_seed)} seeds would give.")
    return out


def _provenance(run: RunData) -> str:
    """Where a run ran, as far as its config.json says: the commit and, once recorded, the machine's CPU."""
    commit = run_commit(run)
    text = f"commit {commit[:7]}" if commit != "unknown" else "commit unknown"
    if run.machines:
        text += ", " + " then ".join(str(m.get("gpu") or m.get("cpu", "machine unknown")) for m in run.machines)
    return text


def reward_mode_findings(groups: figures.Groups) -> list[str]:
    """One agent on one env under two reward modes: oracle-normalised scores compared, overall and by type.

    Each mode's scores are normalised with that mode's own oracle and random returns per task, so
    they share a scale: 0 is random and 1 the oracle under either reward.
    """
    by_env: dict[tuple[str, str], dict[str, list[RunData]]] = {}
    for by_label in groups.values():
        for label, runs in by_label.items():
            if len(runs) >= 2 and all(r.references for r in runs):
                by_env.setdefault((runs[0].env.removeprefix("mtbench/"), label), {})[runs[0].reward_mode] = runs
    out = []
    for (env, label), by_mode in sorted(by_env.items()):
        for a, b in itertools.combinations(sorted(by_mode), 2):
            if not same_tasks(by_mode[a], by_mode[b]):
                out.append(_not_compared(f"{env}, {label}", f"the {a}", by_mode[a], f"the {b} reward", by_mode[b]))
                continue
            parts = []
            for task_type in (None, *by_mode[a][0].types()):
                x, _ = score_matrix(by_mode[a], task_type)
                y, _ = score_matrix(by_mode[b], task_type)
                (xa, xlo, xhi), (ya, ylo, yhi), (p, plo, phi) = _pairwise(x, y)
                gap = "intervals overlap" if xlo <= yhi and ylo <= xhi else "intervals apart"
                parts.append(f"{task_type or 'all tasks'}: {a} {xa:.3f} [{xlo:.3f}, {xhi:.3f}] against {b} {ya:.3f} "
                             f"[{ylo:.3f}, {yhi:.3f}] ({gap}), P({a} > {b}) = {p:.3f} [{plo:.3f}, {phi:.3f}]")
            out.append(f"{env}, {label}, {a} against {b} reward (each normalised with its own oracle and random "
                       f"returns): " + "; ".join(parts) + ".")
    return out


def filmstrips(runs: list[RunData], out: Path) -> list[Block]:
    """A section of the filmstrips ``mtbench render`` left in run folders (copied into ``out/figures``), if any."""
    shown = [(k, run, strip) for k, run in enumerate(runs) for strip in run.filmstrips]
    if not shown:
        return []
    blocks = [Block("h2", "Filmstrips"),
              Block("p", "Frames across the last meta-test episode of some test tasks, from `mtbench render`: "
                         "one replay of the meta-test protocol from each run's last checkpoint, with its own seeds "
                         "(not the evaluation's episodes, so its returns are another sample). The videos of the "
                         "whole adaptation runs are in each run folder's render/.")]
    used: set[str] = set()
    for k, run, strip in shown:
        # Named by the run's folder, not its place in the list, so a report regenerated with one run
        # more keeps every other figure's file name (and a committed report's diff stays small).
        stem = re.sub(r"[^A-Za-z0-9._-]", "_", run.path.name)
        name = f"figures/filmstrip_{stem}_{strip.path.name}"
        if name in used:  # two folders of one name under different roots
            name = f"figures/filmstrip_{stem}_r{k}_{strip.path.name}"
        used.add(name)
        shutil.copyfile(strip.path, out / name)
        blocks.append(Block("figure", f"{run.label}, seed {run.seed} ({run.path.name}): {strip.title}. "
                                      f"Video: {run.path.name}/render/{strip.video}.", path=name))
    return blocks


# ---------------------------------------------------------------------------------------- render
def to_markdown(blocks: list[Block]) -> str:
    lines = []
    for b in blocks:
        if b.kind in ("h1", "h2"):
            lines += [("# " if b.kind == "h1" else "## ") + b.text, ""]
        elif b.kind == "p":
            lines += [b.text, ""]
        elif b.kind == "table":
            lines.append("| " + " | ".join(b.header) + " |")
            lines.append("| " + " | ".join("---" for _ in b.header) + " |")
            lines += ["| " + " | ".join(row) + " |" for row in b.rows]
            lines.append("")
        elif b.kind == "figure":
            lines += [f"![{b.text}]({b.path})", "", f"*{b.text}*", ""]
    return "\n".join(lines)


def to_html(blocks: list[Block], out: Path) -> str:
    parts = ["<!DOCTYPE html>", "<html><head><meta charset='utf-8'><title>mtbench report</title>",
             f"<style>body{{font-family:sans-serif;max-width:{figures.REPORT_WIDTH_PX}px;margin:2em auto;"
             "line-height:1.4}table{border-collapse:collapse;font-size:0.9em}td,th{border:1px solid #ccc;padding:3px 6px}"
             "figure{margin:1em 0}img{max-width:100%}figcaption{font-style:italic;margin-bottom:1.5em}</style>"
             "</head><body>"]
    for b in blocks:
        if b.kind in ("h1", "h2"):
            parts.append(f"<{b.kind}>{html.escape(b.text)}</{b.kind}>")
        elif b.kind == "p":
            parts.append(f"<p>{html.escape(b.text)}</p>")
        elif b.kind == "table":
            parts.append("<table><tr>" + "".join(f"<th>{html.escape(h)}</th>" for h in b.header) + "</tr>")
            parts += ["<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in row) + "</tr>" for row in b.rows]
            parts.append("</table>")
        elif b.kind == "figure":
            data = base64.b64encode((out / b.path).read_bytes()).decode()
            parts.append(f"<figure><img alt='{html.escape(b.text)}' src='data:image/png;base64,{data}'>"
                         f"<figcaption>{html.escape(b.text)}</figcaption></figure>")
    parts.append("</body></html>")
    return "\n".join(parts) + "\n"


def _section(heading: str, intro: list[str], table: Block | None, notes: list[str]) -> list[Block]:
    """A heading, its paragraphs, its table (where there is one) and the sentences that read the table."""
    return [Block("h2", heading), *(Block("p", text) for text in intro), *([table] if table else []),
            *(Block("p", text) for text in notes)]


def make_report(paths: list[str | Path], out: str | Path, title: str = "mtbench report",
                learned_references: str | Path | None = None) -> Path:
    """Read the run folders under ``paths`` and write the report into ``out``; returns report.md's path.

    Settings without a scripted oracle are normalised with the learned-reference table at
    ``learned_references`` (default: the committed ``mtbench/report/learned_references.json``)
    where it has an entry for them; it is read only when some run has no oracle references.
    """
    from mtbench.report.references import attach, load_learned_references  # not at import: python -m references

    runs = load_runs(paths)
    if any(not r.references for r in runs):
        attach(runs, load_learned_references(learned_references))
    out = Path(out)
    (out / "figures").mkdir(parents=True, exist_ok=True)
    groups = group(runs)
    blocks = [Block("h1", title),
              Block("p", f"{len(runs)} runs in {len(groups)} settings. Final scores are taken at each run's "
                         "last evaluation, on the meta-test tasks, after the meta-test adaptation protocol; "
                         "IQM and mean across seeds × test tasks with 95% stratified-bootstrap intervals "
                         "(rliable's method). A setting is an environment id with its reward mode.")]
    blocks += [Block("p", text) for text in learned_notes(groups)]
    blocks += [Block("p", text) for text in naming_notes(runs)]
    blocks += [Block("p", text) for text in repeated_seed_notes(groups)]
    finals: FinalGaps = {}
    top, top_text = headline(groups, finals)
    if top is not None:
        blocks += _section("At each setting's largest budget", [
            f"Per setting and test task type: {UPPER_BOUND_NAME} at the setting's largest budget (gradient steps), "
            "each algorithm as published at the same budget and its inference gap, as in the next section's table, "
            "which has every agent at every budget."], top, top_text)
    table, gap_text = yardstick(groups, finals)
    if table is not None:
        blocks += _section("Against the upper bound: the inference gap", [
            f"{UPPER_BOUND_NAME} is PEARL's SAC told each task's features instead of inferring them (PEARL's config, "
            "collection and meta-test protocol otherwise): what an agent reaches when task inference is free. The "
            "inference gap is its final IQM minus the agent's, on the same per-(seed, test task) scores as the tables "
            "below, with a 95% interval from independent stratified bootstraps of the two agents' seeds (2000 "
            "resamples, seed 0).",
            f"{UPPER_BOUND_NAME}'s meta-test episodes all know the task, so its adaptation curve is flat by "
            "construction: the adaptation figure draws it as a dashed horizontal reference line, not as adaptation."],
            table, gap_text)
        late, late_text = late_yardstick(groups, finals)
        if late is not None or late_text:
            blocks += _section(f"The inference gap over the last {figures.LATE:.0%} of training", [
                f"The same pairs, each (seed, test task) scored by its mean over the evaluations in the last "
                f"{figures.LATE:.0%} of the run's iterations instead of the last evaluation alone (18 evaluations of a "
                "360-iteration run that evaluates every second iteration). The final gap is the yardstick's; this one "
                "says whether it is typical of the end of training or one evaluation's luck."], late, late_text)
    blocks.append(Block("h2", "Findings"))
    blocks += [Block("p", text) for text in findings(groups)]
    blocks += [Block("h2", "Final performance"), final_table(groups)]
    improvement = improvement_table(groups)
    if improvement is not None:
        blocks += [Block("h2", "Probability of improvement"), improvement]
    for name, fn in (("learning_curves", figures.learning_curves), ("per_type", figures.per_type_curves),
                     ("train_vs_test", figures.train_vs_test), ("adaptation", figures.adaptation),
                     ("modular_diagnostics", figures.modular_diagnostics)):
        caption = fn(groups, out / "figures" / f"{name}.png")
        if caption is not None:
            blocks.append(Block("figure", caption, path=f"figures/{name}.png"))
    for setting, by_label in groups.items():  # runs without episodes.jsonl, or not planar, have none
        name = "paths_" + re.sub(r"[^A-Za-z0-9]+", "_", setting).strip("_")
        caption = figures.paths(setting, by_label, out / "figures" / f"{name}.png")
        if caption is not None:
            blocks.append(Block("figure", caption, path=f"figures/{name}.png"))
    blocks += filmstrips(runs, out)
    blocks += [Block("h2", "Cost"), cost_table(runs)]
    blocks += [Block("h2", "Runs"),
               Block("table", header=("folder", "setting", "agent", "seed", "git commit"),
                     rows=tuple((r.path.name, r.setting, r.label, str(r.seed),
                                 run_commit(r)[:10]) for r in runs))]
    (out / "report.md").write_text(to_markdown(blocks))
    (out / "report.html").write_text(to_html(blocks, out))
    # A report made again into the same folder from other runs leaves no figure of the earlier one behind.
    shown = {b.path for b in blocks if b.kind == "figure"}
    for stale in (out / "figures").glob("*.png"):
        if f"figures/{stale.name}" not in shown:
            stale.unlink()
    return out / "report.md"

