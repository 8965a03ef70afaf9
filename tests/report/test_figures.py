"""The report's figures at the size report.html shows them: steps without offset notation, text large
enough to read, one colour per agent in every figure, and the first colours apart in grey."""

import re
import struct

import matplotlib.colors
import matplotlib.text
import numpy as np
import pytest

from mtbench.report import figures, load_runs, make_report
from tests.report.test_paths import write_episodes
from tests.report.test_report import write_run

EVERY_FIGURE = {"learning_curves.png", "per_type.png", "train_vs_test.png", "adaptation.png",
                "modular_diagnostics.png", "paths_WheelDirGoal_v0_balanced.png"}
SMALLEST_TEXT_PX = 11  # on screen: about the smallest text read without leaning in


def write_runs_with_every_figure(root):
    """Run folders whose report has every figure: PEARL (keeping its episodes), Modular PEARL and the upper
    bound on Wheel-Dir-Goal, and PEARL alone on Wheel-Dir; 90k steps an iteration, as the fast preset's runs."""
    for seed in range(2):
        steps = {"seed": seed, "steps_per_iteration": 90_000}
        write_episodes(write_run(root, f"pearl-s{seed}", **steps))
        write_run(root, f"mpearl-s{seed}", algo="modular-pearl", level=0.2, anneal=True, **steps)
        write_run(root, f"kt-s{seed}", algo="known-task-sac", level=0.9, **steps)
        write_run(root, f"dir-s{seed}", env="mtbench/WheelDir-v0", types=("dir",), **steps)
    return root


@pytest.fixture
def drawn(tmp_path, monkeypatch):
    """The report of :func:`write_runs_with_every_figure`: its figures by file name, kept after they are
    saved, and its run folders' root."""
    kept = {}
    save = figures._save

    def keep(fig, path):
        save(fig, path)
        kept[path.name] = fig

    monkeypatch.setattr(figures, "_save", keep)
    root = write_runs_with_every_figure(tmp_path / "runs")
    make_report([root], tmp_path / "out")
    assert set(kept) == EVERY_FIGURE
    return kept, root


def _shown_axes(fig):
    return [ax for ax in fig.axes if ax.get_visible()]


def test_steps_read_in_si_prefixes_and_no_axis_has_an_offset(drawn):
    figs, _ = drawn
    step_axes = 0
    for name, fig in figs.items():
        for ax in _shown_axes(fig):
            for axis in (ax.xaxis, ax.yaxis):
                assert axis.get_offset_text().get_text() == "", (name, ax.get_title())
            if ax.get_xlabel() == figures.STEPS:
                step_axes += 1
                ticks = [t.get_text() for t in ax.get_xticklabels() if t.get_text()]
                assert "100k" in ticks and all(re.fullmatch(r"[0-9.]+[kM]?", t) for t in ticks), (name, ticks)
    assert step_axes == 6  # two settings in each of the three figures over steps


def test_text_is_legible_at_the_width_the_report_shows_the_figure(drawn, tmp_path):
    figs, _ = drawn
    for name, fig in figs.items():
        width = struct.unpack(">I", (tmp_path / "out" / "figures" / name).read_bytes()[16:20])[0]  # the PNG's IHDR
        px_per_point = figures.DPI / 72 * min(1.0, figures.REPORT_WIDTH_PX / width)
        texts = [t for t in fig.findobj(matplotlib.text.Text) if t.get_visible() and t.get_text().strip()
                 and (t.axes is None or t.axes.get_visible())]
        smallest = min(texts, key=lambda t: t.get_fontsize())
        assert smallest.get_fontsize() * px_per_point >= SMALLEST_TEXT_PX, (name, width, smallest.get_text())


def test_an_agent_has_one_colour_in_every_figure_and_agents_differ(drawn):
    figs, root = drawn
    runs = load_runs([root])
    agents = {r.label for r in runs}
    seen: dict[str, set] = {}
    figures_with = {a: set() for a in agents}
    for name, fig in figs.items():
        for ax in fig.axes:
            for line in ax.get_lines():
                agent = max((a for a in agents if line.get_label().startswith(a)), key=len, default=None)
                if agent is not None:
                    seen.setdefault(agent, set()).add(matplotlib.colors.to_hex(line.get_color()))
                    figures_with[agent].add(name)
    assert {a: len(c) for a, c in seen.items()} == {a: 1 for a in agents}
    assert len({c for (c,) in seen.values()}) == len(agents)
    assert len(figures_with["modular-pearl"]) == 5  # the four over steps and episodes, and its annealing
    expected = figures.agent_colors({"s": {a: [] for a in agents}})
    assert {a: c for a, (c,) in seen.items()} == {a: expected[a].lower() for a in agents}


def test_agents_drawn_side_by_side_differ_past_the_palette():
    few = figures.agent_colors({"a": {"pearl": []}, "b": {"modular-pearl": []}})
    assert few["pearl"] != few["modular-pearl"], "each agent its own colour while the palette lasts"
    many = {f"setting {k}": {f"agent {k + j:02d}": [] for j in range(4)} for k in range(12)}  # 15 agents
    colors = figures.agent_colors(many)
    assert len(set(colors.values())) == len(figures.PALETTE)
    for by_label in many.values():
        assert len({colors[a] for a in by_label}) == len(by_label)


def test_the_first_four_colours_stay_apart_in_grey():
    rgb = np.array([matplotlib.colors.to_rgb(c) for c in figures.PALETTE[:4]])
    linear = np.where(rgb <= 0.04045, rgb / 12.92, ((rgb + 0.055) / 1.055) ** 2.4)
    y = linear @ [0.2126, 0.7152, 0.0722]  # relative luminance, then CIE lightness L* (0 black, 100 white)
    lightness = np.where(y > 0.008856, 116 * np.cbrt(y) - 16, 903.3 * y)
    gaps = np.abs(lightness[:, None] - lightness[None, :])[np.triu_indices(4, 1)]
    assert gaps.min() >= 20, lightness
