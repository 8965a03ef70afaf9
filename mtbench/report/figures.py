"""The report's figures, one function each: run groups in, a PNG written, its caption returned."""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from mtbench.report.runs import AGENT_NAMES, UPPER_BOUND, RunData  # noqa: E402
from mtbench.report.stats import mean_band  # noqa: E402

Groups = dict[str, dict[str, list[RunData]]]  # setting -> agent label -> runs (seeds)
STYLES = ("-", "--", ":", "-.")
PNG_METADATA = {"Software": None}  # no version strings: the same runs give the same bytes
UPPER_BOUND_NAME = AGENT_NAMES[UPPER_BOUND]


def _colors(groups: Groups) -> dict[str, str]:
    labels = sorted({label for by_label in groups.values() for label in by_label})
    cycle = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    return {label: cycle[i % len(cycle)] for i, label in enumerate(labels)}


def _grid(n: int, title: str):
    cols = min(n, 3)
    rows = math.ceil(n / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(5.2 * cols, 3.8 * rows), squeeze=False)
    for ax in axes.ravel()[n:]:
        ax.set_visible(False)
    fig.suptitle(title)
    return fig, axes.ravel()


def _legend(ax) -> None:
    """Inside the axes for a few lines; below them for more, where it would hide the curves."""
    if len(ax.get_legend_handles_labels()[1]) <= 3:
        ax.legend(fontsize=8)
    else:
        ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.3), frameon=False)


def _save(fig, path: Path) -> None:
    for ax in fig.axes:
        if ax.get_xlabel() == "environment steps":
            ax.ticklabel_format(axis="x", style="sci", scilimits=(0, 0))
    fig.tight_layout()
    fig.savefig(path, dpi=110, metadata=PNG_METADATA, bbox_inches="tight")
    plt.close(fig)


def type_refs(run: RunData) -> dict[str, tuple[float, float]]:
    """Per task type, the mean (oracle, random) return over the test tasks of references.json; where the
    run has none, the setting's (learned, random) returns from the learned-reference table, if any."""
    if not run.references:
        if run.learned:
            return {t: (float(r["learned"]), float(r["random"])) for t, r in sorted(run.learned["types"].items())}
        return {}
    out: dict[str, list] = {}
    for t in run.references.get("tasks", []):
        out.setdefault(t["task_type"], []).append((t["oracle"], t["random"]))
    return {k: (float(np.mean([o for o, _ in v])), float(np.mean([r for _, r in v]))) for k, v in out.items()}


def scale_of(runs: list[RunData]) -> str:
    """How the runs' scores are normalised: "oracle" (every run has references.json), "learned" (every
    run has its setting's learned reference, which only runs without an oracle get), or "" (raw returns)."""
    if runs and all(r.references for r in runs):
        return "oracle"
    if runs and all(r.learned for r in runs):
        return "learned"
    return ""


NORMALISED_AXIS = {"oracle": "oracle-normalised test return", "learned": "normalised test return (learned reference)",
                   "": "test return (per episode)"}
LEARNED_NOTE = (" Panels whose axis says 'learned reference' have no scripted oracle: they are normalised per "
                "task type with the known-task agent's final return from the learned-reference table in place of "
                "an oracle's, (R − random)/(learned − random).")


def _learned_overall(runs: list[RunData]):
    """(env steps, (runs, points)) mean normalised test return over test tasks, from the per-type columns
    normalised with each type's learned reference, weighted by the type's number of test tasks."""
    types = runs[0].types()
    weights = np.array([[sum(r["task_type"] == t for r in final_records(run)) for t in types] for run in runs], np.float64)
    parts = [eval_curve(runs, f"return_test_{t}", t) for t in types]
    x = parts[0][0]
    y = sum(w[:, None] * p[1] for w, p in zip(weights.T, parts)) / weights.sum(axis=1)[:, None]
    return x, y


def normalize(value, oracle: float, random: float):
    return (np.asarray(value) - random) / (oracle - random)


def eval_curve(runs: list[RunData], column: str, per_type_norm: str | None = None):
    """(env steps, (runs, points) values) at the iterations every run evaluated; normalised where asked."""
    common = None
    for run in runs:
        its = set(run.column("iteration")[np.isfinite(run.column(column))].astype(int).tolist())
        common = its if common is None else common & its
    its = sorted(common or [])
    steps, values = [], []
    for run in runs:
        index = {int(i): k for k, i in enumerate(run.column("iteration"))}
        rows = [index[i] for i in its]
        v = run.column(column)[rows]
        if per_type_norm is not None:
            refs = type_refs(run).get(per_type_norm)
            v = normalize(v, *refs) if refs else v
        steps.append(run.column("env_steps")[rows])
        values.append(v)
    return np.mean(np.array(steps), axis=0) if steps else np.zeros(0), np.array(values)


def _uses_normalized(runs: list[RunData]) -> bool:
    return all("normalized_test" in r.progress for r in runs)


def _plot_band(ax, x, curves, color: str, label: str, style: str = "-", alpha: float = 0.12) -> None:
    """The mean across runs of (runs, points) ``curves`` with its 95% band; nothing when empty."""
    if len(x) == 0:
        return
    m, lo, hi = mean_band(curves)
    ax.plot(x, m, style, color=color, label=label)
    ax.fill_between(x, lo, hi, color=color, alpha=alpha, linewidth=0)


def _label_axes(ax, setting: str, ylabel: str, xlabel: str = "environment steps") -> None:
    ax.set_title(setting)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    _legend(ax)


def learning_curves(groups: Groups, path: Path) -> str:
    colors = _colors(groups)
    fig, axes = _grid(len(groups), "Meta-test return during meta-training")
    for ax, (setting, by_label) in zip(axes, groups.items()):
        all_runs = [r for runs in by_label.values() for r in runs]
        norm = _uses_normalized(all_runs)
        learned = not norm and scale_of(all_runs) == "learned"
        for label, runs in by_label.items():
            x, y = _learned_overall(runs) if learned else eval_curve(runs, "normalized_test" if norm else "return_test")
            seeds = f"{len(runs)} seed{'s' if len(runs) > 1 else ''}"
            _plot_band(ax, x, y, colors[label], f"{label} ({seeds})", alpha=0.2)
        _label_axes(ax, setting, NORMALISED_AXIS["oracle" if norm else "learned" if learned else ""])
    _save(fig, path)
    return ("Mean final-episode return on the meta-test tasks at each evaluation, oracle-normalised "
            "where the family has an oracle ((R − random)/(oracle − random)); lines are the mean "
            "across seeds, bands a 95% bootstrap interval of that mean."
            + (LEARNED_NOTE if _any_learned(groups) else ""))


def _any_learned(groups: Groups) -> bool:
    return any(scale_of([r for runs in by_label.values() for r in runs]) == "learned" for by_label in groups.values())


def per_type_curves(groups: Groups, path: Path) -> str:
    colors = _colors(groups)
    fig, axes = _grid(len(groups), "Meta-test return by task type")
    for ax, (setting, by_label) in zip(axes, groups.items()):
        for label, runs in by_label.items():
            for style, task_type in zip(STYLES, runs[0].types()):
                has_refs = bool(type_refs(runs[0]))
                x, y = eval_curve(runs, f"return_test_{task_type}", task_type if has_refs else None)
                _plot_band(ax, x, y, colors[label], f"{label}: {task_type}", style)
        all_runs = [r for runs in by_label.values() for r in runs]
        has_refs = all(type_refs(r) for r in all_runs)
        _label_axes(ax, setting, NORMALISED_AXIS[scale_of(all_runs) if has_refs else ""])
    _save(fig, path)
    return ("The same curves split by task type (line style), normalised per type with that type's "
            "oracle and random returns. A gap between types of one agent is the paper's observation "
            "that PEARL favours some types over others." + (LEARNED_NOTE if _any_learned(groups) else ""))


def train_vs_test(groups: Groups, path: Path) -> str:
    colors = _colors(groups)
    fig, axes = _grid(len(groups), "Meta-train versus meta-test tasks")
    for ax, (setting, by_label) in zip(axes, groups.items()):
        for label, runs in by_label.items():
            for style, split in (("-", "test"), ("--", "train")):
                x, y = eval_curve(runs, f"return_{split}")
                _plot_band(ax, x, y, colors[label], f"{label}: {split}", style)
        _label_axes(ax, setting, "return (per episode)")
    _save(fig, path)
    return ("Final-episode return on train tasks (dashed) and test tasks (solid), the same online "
            "protocol on both; a gap is a generalisation gap.")


def final_records(run: RunData, split: str = "test") -> list[dict]:
    """The evaluation records of the run's last evaluated iteration."""
    last = max(r["iteration"] for r in run.evals)
    return sorted((r for r in run.evals if r["iteration"] == last and r["split"] == split), key=lambda r: r["task_index"])


def adaptation(groups: Groups, path: Path) -> str:
    colors = _colors(groups)
    fig, axes = _grid(len(groups), "Adaptation at meta-test: return per context episode")
    told = False
    for ax, (setting, by_label) in zip(axes, groups.items()):
        for label, runs in by_label.items():
            first_level = True
            for style, task_type in zip(STYLES, runs[0].types()):
                curves = []
                for run in runs:
                    recs = [r for r in final_records(run) if r["task_type"] == task_type]
                    if recs:
                        curves.append(np.mean([r["episode_returns"] for r in recs], axis=0))
                if not curves or len({len(c) for c in curves}) != 1:
                    continue
                if runs[0].is_upper_bound:  # told the task in every episode: a level to reach, not adaptation
                    told = True
                    level, k = float(np.mean(curves)), len(curves[0])
                    ax.plot([1, k], [level, level], linestyle=(0, (6, 3)), color=colors[label], linewidth=1.2,
                            label=f"{label}: reference level" if first_level else None)
                    ax.annotate(f"upper bound: {task_type}", (k, level), xytext=(-2, 3), textcoords="offset points",
                                ha="right", va="bottom", fontsize=7, color=colors[label])
                    first_level = False
                    continue
                m, lo, hi = mean_band(np.array(curves))
                k = np.arange(1, len(m) + 1)
                ax.plot(k, m, style, marker="o", color=colors[label], label=f"{label}: {task_type}")
                ax.fill_between(k, lo, hi, color=colors[label], alpha=0.12, linewidth=0)
        ax.set_title(setting)
        ax.set_xlabel("episode of the adaptation run")
        ax.set_ylabel("test return (per episode)")
        ax.xaxis.set_major_locator(matplotlib.ticker.MaxNLocator(integer=True))
        _legend(ax)
    _save(fig, path)
    return ("Return of each episode of the meta-test adaptation run at the last evaluation, mean over "
            "test tasks of a type; the first episodes explore with the prior, the later ones use the "
            "posterior from the context gathered so far."
            + (f" {UPPER_BOUND_NAME} is told the task in every episode, so its return does not depend on the "
               "episode: its dashed horizontal lines are its mean level per type, a reference, not an "
               "adaptation curve." if told else ""))


def modular_diagnostics(groups: Groups, path: Path) -> str | None:
    runs = [(setting, label, r) for setting, by_label in groups.items() for label, rs in by_label.items() for r in rs
            if "anneal_temperature" in r.progress]
    if not runs:
        return None
    fig, axes = plt.subplots(1, 3, figsize=(15.6, 3.8))
    fig.suptitle("Modular PEARL's annealing")
    cycle = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    keys = sorted({(s, lab) for s, lab, _ in runs})
    color = {k: cycle[i % len(cycle)] for i, k in enumerate(keys)}
    seen = set()
    for setting, label, run in runs:
        it = run.column("iteration")
        name = f"{label}, {setting}" if (setting, label) not in seen else None
        seen.add((setting, label))
        c = color[(setting, label)]
        axes[0].plot(it, run.column("anneal_temperature"), color=c, label=name, alpha=0.8)
        axes[1].plot(it, run.column("anneal_accept_worse"), color=c, label=name, alpha=0.8)
        axes[1].plot(it, run.column("anneal_target_rate"), ":", color=c, alpha=0.8)
        axes[2].plot(it, run.column("anneal_structure_type_mi"), color=c, label=name, alpha=0.8)
        if "anneal_structure_type_mi_chance" in run.progress:
            axes[2].plot(it, run.column("anneal_structure_type_mi_chance"), ":", color=c, alpha=0.8)
    axes[0].set_yscale("log")
    axes[0].set_ylabel("training temperature τ (loss units)")
    axes[1].set_yscale("log")
    axes[1].set_ylabel("acceptance rate of worse proposals")
    axes[2].set_ylabel("I(task type; structure) (nats)")
    chance = any("anneal_structure_type_mi_chance" in run.progress for _, _, run in runs)
    titles = ("Temperature", "Accepted worse proposals (dotted: target)",
              "Structure separates types" + (" (dotted: chance)" if chance else ""))
    for ax, title in zip(axes, titles):
        ax.set_xlabel("iteration")
        ax.set_title(title)
        _legend(ax)
    _save(fig, path)
    return ("Modular PEARL's training temperature, the rate at which worse proposals were accepted "
            "against its target (dotted), and the mutual information between a train task's type and "
            "its persistent structure (log 2 = 0.69 nats means two types fully separated), dotted: the "
            "same estimate with the types shuffled across tasks, what it reads when structures carry "
            "nothing about types (runs made before this was logged have no dotted line). One line "
            "per seed.")
