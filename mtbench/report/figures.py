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
STEPS = "environment steps"
DPI = 110
REPORT_WIDTH_PX = 1100  # report.html's column: a figure wider than this is shown shrunk to it
# Paul Tol's high-contrast scheme and black first: apart in lightness, so the first four agents of a
# setting stay apart in grey and for colour-blind readers; then his muted colours, apart in hue only.
PALETTE = ("#004488", "#DDAA33", "#BB5566", "#000000", "#44AA99", "#882255", "#88CCEE", "#999933")


def agent_colors(groups: Groups) -> dict[str, str]:
    """One colour per agent label, the same in every figure of a report: in label order, each agent takes
    the least used palette colour that no agent sharing a setting with it has (so every agent has its own
    while the palette lasts, and agents drawn side by side differ beyond it)."""
    colors: dict[str, str] = {}
    for label in sorted({label for by_label in groups.values() for label in by_label}):
        beside = {colors.get(other) for by_label in groups.values() if label in by_label for other in by_label}
        free = [c for c in PALETTE if c not in beside] or list(PALETTE)
        colors[label] = min(free, key=list(colors.values()).count)
    return colors


def _grid(n: int, title: str):
    """Two panels a row at most, so that a row is about as wide as the report's column and its text is
    shown near the size it was drawn."""
    cols = min(n, 2)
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
        ax.legend(fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.25), frameon=False, ncols=2)


def _save(fig, path: Path) -> None:
    """Steps in SI prefixes (50k, 1.2M) and no offset on any axis: a '1e5' in the corner is easy to miss."""
    for ax in fig.axes:
        if ax.get_xlabel() == STEPS:
            ax.xaxis.set_major_formatter(matplotlib.ticker.EngFormatter(sep=""))
        for axis in (ax.xaxis, ax.yaxis):
            if isinstance(axis.get_major_formatter(), matplotlib.ticker.ScalarFormatter):
                axis.get_major_formatter().set_useOffset(False)
    fig.tight_layout()
    fig.savefig(path, dpi=DPI, metadata=PNG_METADATA, bbox_inches="tight")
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


def _label_axes(ax, setting: str, ylabel: str, xlabel: str = STEPS) -> None:
    ax.set_title(setting)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    _legend(ax)


def learning_curves(groups: Groups, path: Path) -> str:
    colors = agent_colors(groups)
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
    colors = agent_colors(groups)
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
    colors = agent_colors(groups)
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
    """The evaluation records of the run's last evaluated iteration, in ``task_index`` order (shared: read only)."""
    return run.records(run.evaluated_iterations[-1], split)


LATE = 0.1  # the late-training window: the last tenth of a run's iterations
COLLAPSED_MEAN, COLLAPSED_VAR = 0.1, 0.9  # a posterior whose mean |mu| and variance are this near the prior's 0 and 1
FROZEN = 0.1  # Modular PEARL's structures have nearly frozen where a smaller share of them changes per iteration


def late_start(last: int) -> int:
    """The first iteration of the last ``LATE`` of a run whose last iteration is ``last`` (at least ``last``)."""
    return last + 1 - max(1, math.ceil(LATE * (last + 1)))


def late_iterations(run: RunData) -> list[int]:
    """The evaluated iterations in the last ``LATE`` of the run's iterations (at least the last one): with
    ``eval_every`` 2, the last 18 evaluations of a 360-iteration run."""
    first = late_start(run.evaluated_iterations[-1])
    return [it for it in run.evaluated_iterations if it >= first]


def late_records(run: RunData, split: str = "test") -> list[dict]:
    """One record per test task of the last evaluation (``task_index``, ``task_type``, ``split``), whose
    ``final_return`` is the task's mean final return over the evaluations of :func:`late_iterations`. A
    ValueError where an evaluation in the window scored other tasks than the last."""
    window = late_iterations(run)
    tasks = {r["task_index"]: r["task_type"] for r in final_records(run, split)}
    returns: dict[int, list[float]] = {i: [] for i in tasks}
    for it in window:
        scored = {r["task_index"]: r["final_return"] for r in run.records(it, split)}
        if set(scored) != set(tasks):
            raise ValueError(f"{run.path.name}: iteration {it}, in the last {LATE:.0%} of training (iterations "
                             f"{window[0]} to {window[-1]}), scored {split} tasks {sorted(scored)}, the last "
                             f"evaluation {sorted(tasks)}")
        for i, value in scored.items():
            returns[i].append(value)
    return [{"task_index": i, "task_type": t, "split": split, "final_return": float(np.mean(returns[i]))}
            for i, t in sorted(tasks.items())]


def adaptation(groups: Groups, path: Path) -> str:
    colors = agent_colors(groups)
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
                                ha="right", va="bottom", fontsize=8, color=colors[label])
                    first_level = False
                    continue
                m, lo, hi = mean_band(np.array(curves))
                k = np.arange(1, len(m) + 1)
                ax.plot(k, m, style, marker="o", color=colors[label], label=f"{label}: {task_type}")
                ax.fill_between(k, lo, hi, color=colors[label], alpha=0.12, linewidth=0)
        ax.margins(y=0.12)  # room above the top reference level for its label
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
    fig, grid = plt.subplots(2, 2, figsize=(10.4, 7.0))
    axes = grid.ravel()
    fig.suptitle("Modular PEARL's annealing")
    colors = agent_colors(groups)
    keys = sorted({(s, lab) for s, lab, _ in runs})
    # An agent keeps its colour; one that ran in several settings gets a line style per setting
    # (dotted is the target's and chance's).
    style = {(s, lab): ("-", "--", "-.")[[k for k in keys if k[1] == lab].index((s, lab)) % 3] for s, lab in keys}
    seen = set()
    for setting, label, run in runs:
        it = run.column("iteration")
        name = f"{label}, {setting}" if (setting, label) not in seen else None
        seen.add((setting, label))
        c, ls = colors[label], style[(setting, label)]
        axes[0].plot(it, run.column("anneal_temperature"), ls, color=c, label=name, alpha=0.8)
        axes[1].plot(it, run.column("anneal_accept_worse"), ls, color=c, alpha=0.8)
        axes[1].plot(it, run.column("anneal_target_rate"), ":", color=c, alpha=0.8)
        axes[2].plot(it, run.column("anneal_structure_type_mi"), ls, color=c, alpha=0.8)
        if "anneal_structure_type_mi_chance" in run.progress:
            axes[2].plot(it, run.column("anneal_structure_type_mi_chance"), ":", color=c, alpha=0.8)
        axes[3].plot(it, run.column("anneal_structures_changed"), ls, color=c, alpha=0.8)
    axes[3].axhline(FROZEN, color="grey", lw=0.8, ls=":")
    axes[3].set_ylim(0, 1.02)
    axes[0].set_yscale("log")
    axes[0].set_ylabel("training temperature τ (loss units)")
    axes[1].set_yscale("log")
    axes[1].set_ylabel("acceptance rate of worse proposals")
    axes[2].set_ylabel("I(task type; structure) (nats)")
    axes[3].set_ylabel("share of train tasks")
    chance = any("anneal_structure_type_mi_chance" in run.progress for _, _, run in runs)
    titles = ("Temperature", "Accepted worse proposals (dotted: target)",
              "Structure separates types" + (" (dotted: chance)" if chance else ""),
              f"Structures changed (dotted: {FROZEN:.0%}, frozen below)")
    for ax, title in zip(axes, titles):
        ax.set_xlabel("iteration")
        ax.set_title(title, fontsize=10)
    # One legend below the four panels, which draw the same runs.
    fig.legend(*axes[0].get_legend_handles_labels(), loc="upper center", bbox_to_anchor=(0.5, 0), fontsize=8,
               ncols=min(len(keys), 2), frameon=False)
    _save(fig, path)
    return ("Modular PEARL's training temperature, the rate at which worse proposals were accepted "
            "against its target (dotted), and the mutual information between a train task's type and "
            "its persistent structure (log 2 = 0.69 nats means two types fully separated), dotted: the "
            "same estimate with the types shuffled across tasks, what it reads when structures carry "
            "nothing about types (runs made before this was logged have no dotted line), and the share "
            "of train tasks whose structure the iteration's annealing steps changed: below the dotted "
            f"{FROZEN:.0%} the structures have nearly frozen, and the findings name such seeds. One line per seed.")


# ------------------------------------------------------------------------------------------ paths
TASK_CMAPS = ("Blues", "Oranges", "Greens", "Purples", "Reds", "Greys")


def is_planar(line: dict) -> bool:
    """The body moves in a plane: its pose has x and y and no z (Meta-World's hand moves in 3-D)."""
    fields = line["pose_fields"]
    return "x" in fields and "y" in fields and "z" not in fields


def kept_lines(run: RunData) -> tuple[list[dict], list[dict]]:
    """The run's planar kept episodes: the agent's lines at its last kept iteration, and the oracle's."""
    planar = [line for line in run.episodes if is_planar(line)]
    agent = [line for line in planar if line["policy"] == "agent"]
    last = max((line["iteration"] for line in agent), default=None)
    return ([line for line in agent if line["iteration"] == last],
            [line for line in planar if line["policy"] == "oracle"])


def _tracks(line: dict, ep: dict) -> tuple[np.ndarray, np.ndarray | None]:
    """(T + 1, 2) positions of the body (the Pusher's hand), and of the target block where there is one."""
    pose = np.array(ep["pose"], np.float64).reshape(-1, len(line["pose_fields"]))
    col = {name: k for k, name in enumerate(line["pose_fields"])}
    body = pose[:, [col["x"], col["y"]]]
    target = line["marks"].get("target_block")
    if target is None:
        return body, None
    return body, pose[:, [col[f"block{target}_x"], col[f"block{target}_y"]]]


def end_distance(line: dict, ep: dict) -> float | None:
    """How far from the task's goal an episode ended: the body's, or the target block's where it is pushed;
    None for a task without a goal point."""
    goal = line["marks"].get("goal")
    if goal is None:
        return None
    body, block = _tracks(line, ep)
    end = (body if block is None else block)[-1]
    return float(np.hypot(*(end - np.asarray(goal, np.float64))))


def _draw_paths(ax, lines: list[dict], reach: float) -> list[np.ndarray]:
    """One task per colour map, its episodes light to dark; returns every point drawn (for the limits)."""
    points = []
    for k, line in enumerate(lines):
        cmap = plt.get_cmap(TASK_CMAPS[k % len(TASK_CMAPS)])
        eps = line["episodes"]
        for e, ep in enumerate(eps):
            shade = cmap(0.35 + 0.6 * e / (len(eps) - 1) if len(eps) > 1 else 0.8)
            body, block = _tracks(line, ep)
            label = f"{e + 1}: {ep['code']}" if k == 0 else None
            if block is None:
                ax.plot(body[:, 0], body[:, 1], color=shade, linewidth=1.3, label=label)
                ax.plot(*body[-1], "o", color=shade, markersize=3.5)
            else:  # the Pusher: the hand thin, the block it must move thick
                ax.plot(body[:, 0], body[:, 1], color=shade, linewidth=0.7, alpha=0.7)
                ax.plot(block[:, 0], block[:, 1], color=shade, linewidth=2.2, label=label)
                ax.plot(*block[-1], "o", color=shade, markersize=4)
                points.append(block)
            points.append(body)
        start = _tracks(line, eps[0])[0][0]
        ax.plot(*start, "s", color="black", markersize=4)
        marks, dark = line["marks"], cmap(0.95)
        if "goal" in marks:
            goal = np.asarray(marks["goal"], np.float64)
            ax.plot(*goal, "*", color=dark, markersize=11, markeredgecolor="black", markeredgewidth=0.5)
            if "goal_radius" in marks:
                ax.add_patch(plt.Circle(goal, marks["goal_radius"], fill=False, linestyle="--", color=dark))
            points.append(goal[None, :])
        if "direction" in marks:
            tip = start + reach * np.array([math.cos(marks["direction"]), math.sin(marks["direction"])])
            ax.add_patch(matplotlib.patches.FancyArrowPatch(start, tip, arrowstyle="->", mutation_scale=12,
                                                            color=dark, linewidth=1.5))
            points.append(tip[None, :])
        if "reference_block" in marks:
            col = {name: c for c, name in enumerate(line["pose_fields"])}
            j = marks["reference_block"]
            ref = np.array(eps[-1]["pose"])[:, [col[f"block{j}_x"], col[f"block{j}_y"]]]
            ax.plot(ref[:, 0], ref[:, 1], ":", color=dark, linewidth=1.2)
            ax.plot(*ref[-1], "D", color=dark, markersize=5, fillstyle="none")
            points.append(ref)
    return points


def miss_notes(lines: list[dict]) -> list[tuple[int, str, bool]]:
    """Per task with a goal (k-th of ``lines``): how far its last episode ended from the goal, and whether
    that is outside the success tolerance (a goal task driven past its goal, or never reaching it)."""
    out = []
    for k, line in enumerate(lines):
        d = end_distance(line, line["episodes"][-1])
        if d is None:
            continue
        radius = line["marks"].get("goal_radius")
        text = f"task {line['task_index']}: ends {d:.2f} from goal" + (f" (tolerance {radius:g})" if radius else "")
        out.append((k, text, radius is not None and d > radius))
    return out


def _miss_note(ax, lines: list[dict]) -> None:
    """:func:`miss_notes` in the panel's corner, red where outside the tolerance."""
    for n, (k, text, missed) in enumerate(miss_notes(lines)):
        ax.text(0.02, 0.97 - 0.07 * n, text, transform=ax.transAxes, fontsize=7.5, va="top",
                color="red" if missed else plt.get_cmap(TASK_CMAPS[k % len(TASK_CMAPS)])(0.95))


def paths(setting: str, by_label: dict[str, list[RunData]], path: Path) -> str | None:
    """The kept adaptation runs of a setting whose body moves in a plane, one panel per agent × test type,
    the oracle's on the same tasks beside them; None where no run kept planar episodes."""
    rows = []  # (row title, lines)
    for label, runs in by_label.items():
        run = next((r for r in sorted(runs, key=lambda r: r.seed) if kept_lines(r)[0]), None)
        if run is not None:
            agent, _ = kept_lines(run)
            rows.append((f"{label}\nseed {run.seed}, iteration {agent[0]['iteration']}", agent))
    if not rows:
        return None
    oracle = next((kept_lines(r)[1] for runs in by_label.values() for r in runs if kept_lines(r)[1]), [])
    if oracle:
        rows.append(("scripted oracle", oracle))
    types = list(dict.fromkeys(line["task_type"] for _, lines in rows for line in lines))
    fig, axes = plt.subplots(len(rows), len(types), figsize=(3.4 * len(types), 3.3 * len(rows)), squeeze=False)
    fig.suptitle(f"{setting}: paths of the kept meta-test adaptation runs")
    for c, task_type in enumerate(types):
        column = [[line for line in lines if line["task_type"] == task_type] for _, lines in rows]
        spans = [np.ptp(_tracks(line, ep)[0], axis=0).max() for lines in column for line in lines
                 for ep in line["episodes"]]
        reach = max(max(spans, default=0.0), 0.5)
        points = []
        for r, ((title, _), lines) in enumerate(zip(rows, column)):
            ax = axes[r, c]
            if not lines:
                ax.set_visible(False)
                continue
            points += _draw_paths(ax, lines, reach)
            _miss_note(ax, lines)
            ax.set_title(f"{task_type}", fontsize=10)
            if c == 0:
                ax.set_ylabel(f"{title}\ny", fontsize=9)
            ax.set_xlabel("x", fontsize=9)
            ax.tick_params(labelsize=8)
            ax.legend(fontsize=7.5, loc="lower right", title="episode: code", title_fontsize=7.5)
        # One square view per column, so an agent's paths and the oracle's compare at a glance.
        allpts = np.concatenate(points)
        lo, hi = allpts.min(axis=0), allpts.max(axis=0)
        centre, half = (lo + hi) / 2, 0.55 * max((hi - lo).max(), 0.2)
        for r in range(len(rows)):
            axes[r, c].set_xlim(centre[0] - half, centre[0] + half)
            axes[r, c].set_ylim(centre[1] - half, centre[1] + half)
            axes[r, c].set_aspect("equal", adjustable="box")
    _save(fig, path)
    pushed = any("target_block" in line["marks"] for _, lines in rows for line in lines)
    return (f"{setting}: where the body went in the meta-test adaptation runs that the runs kept (episodes.jsonl), "
            "at each agent's last kept evaluation (the first seed that kept them), one panel per agent and test "
            "type holding that type's kept test tasks, one colour each. A run's episodes go from light to dark in "
            "order (the legend gives each one's code: prior, posterior, or told the task); the black square is the "
            "start, a dot each episode's end; stars are goals with their success tolerance dashed, arrows the "
            "directions to drive in. "
            + ("The thin line is the hand, the thick one the block to move; a dotted line ending in a diamond is "
               "the reference block. " if pushed else "")
            + ("The last row is the scripted oracle on the same tasks. " if oracle else "")
            + "The note in a panel gives how far each goal task's last episode ended from its goal, red where "
              "outside the tolerance: a path through the goal that goes on is a goal task driven as a direction.")
