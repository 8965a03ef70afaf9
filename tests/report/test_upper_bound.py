"""Known-task SAC in the report: its label, the flat adaptation note, and the yardstick table (the inference gap)."""

import json
import re

import numpy as np
import pytest

from mtbench.report import load_runs, make_report
from mtbench.report.build import group, headline, late_yardstick, score_matrix, yardstick
from mtbench.report.figures import late_iterations
from mtbench.report.stats import bootstrap_difference_ci
from tests.report.test_report import write_run

UB = "known-task SAC (upper bound)"
SETTING = "WheelDirGoal-v0 [balanced]"
FLAT = "meta-test episodes all know the task, so its adaptation curve is flat by construction"


@pytest.fixture
def with_bound(tmp_path):
    """Upper bound at 0.9 on both types; PEARL at 0.6 on 'dir' and 0.05 on 'goal'; Modular PEARL as the bound."""
    root = tmp_path / "runs"
    for seed in range(3):
        write_run(root, f"kt-s{seed}", algo="known-task-sac", seed=seed, level=0.9)
        write_run(root, f"pearl-s{seed}", seed=seed, level=0.6, goal_gap=0.55)
        write_run(root, f"mpearl-s{seed}", algo="modular-pearl", seed=seed, level=0.9, anneal=True)
    return root


def _table(text: str, first_header: str) -> list[list[str]]:
    lines = text.splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith(first_header))
    rows = []
    for line in lines[start + 2:]:
        if not line.startswith("|"):
            break
        rows.append([c.strip() for c in line.strip("|").split("|")])
    return rows


def test_known_task_runs_get_a_readable_label(with_bound):
    labels = sorted({r.label for r in load_runs([with_bound])})
    assert labels == [UB, "modular-pearl", "pearl"]


def test_yardstick_has_a_row_per_type_and_agent_after_the_headline(with_bound, tmp_path):
    text = make_report([with_bound], tmp_path / "out").read_text()
    tables = [line for line in text.splitlines() if line.startswith("| setting |")]
    assert tables[0].startswith("| setting | task type | normalised | gradient steps | upper bound IQM")
    assert tables[1].startswith("| setting | task type | normalised | upper bound IQM")
    rows = _table(text, tables[1])
    assert [(r[0], r[1], r[4]) for r in rows] == [(SETTING, t, a) for t in ("all", "dir", "goal")
                                                  for a in ("modular-pearl", "pearl")]
    assert all(r[2] == "oracle" and r[5] == "3 / 3" and r[6] == "2,000 / 2,000" for r in rows)
    # The gap cell is bootstrap_difference_ci of the same score matrices the final table uses.
    by_label = group(load_runs([with_bound]))[SETTING]
    x, _ = score_matrix(by_label[UB], "goal")
    y, _ = score_matrix(by_label["pearl"], "goal")
    d, lo, hi = bootstrap_difference_ci(x, y)
    goal_pearl = next(r for r in rows if r[1] == "goal" and r[4] == "pearl")
    assert goal_pearl[8] == f"{d:.3f} [{lo:.3f}, {hi:.3f}]" and lo <= d <= hi and d == pytest.approx(0.85, abs=0.02)


def test_gap_findings_follow_the_numbers(with_bound):
    _, text = yardstick(group(load_runs([with_bound])))
    goal = next(t for t in text if t.startswith(f"On {SETTING} 'goal'") and " pearl " in t)
    assert re.search(r"the upper bound reaches 0\.9\d and pearl 0\.0\d: a gap of 0\.8\d \[0\.8\d, 0\.8\d\]", goal)
    assert goal.endswith("pearl's shortfall is task inference, not control or budget.")
    same = next(t for t in text if t.startswith(f"On {SETTING}, all test tasks") and "modular-pearl" in t)
    assert same.endswith("no gap is detectable (the interval contains 0).")


def test_an_upper_bound_below_0_8_splits_the_shortfall_into_budget_and_inference(tmp_path):
    root = tmp_path / "runs"
    for seed in range(2):
        write_run(root, f"kt-s{seed}", algo="known-task-sac", seed=seed, level=0.5)
        write_run(root, f"pearl-s{seed}", seed=seed, level=0.1)
    table, text = yardstick(group(load_runs([root])))
    assert len(text) == 3 and all("the upper bound itself is below 0.8, so the budget is too small to solve" in t
                                  for t in text)
    # 1 - agent = (1 - bound) + gap, with the numbers of the row.
    for row, line in zip(table.rows, text):
        u, a, g = (float(cell.split()[0]) for cell in (row[3], row[7], row[8]))
        found = re.search(r"shortfall from the oracle \((-?[\d.]+)\), (-?[\d.]+) is budget and control .* and "
                          r"(-?[\d.]+) is the cost of inferring", line)
        assert found, line
        short, budget, gap = map(float, found.groups())
        assert short == pytest.approx(1 - a, abs=0.006) and budget == pytest.approx(1 - u, abs=0.006)
        assert gap == pytest.approx(g, abs=0.006) and short == pytest.approx(budget + gap, abs=0.011)


def test_one_seed_gives_no_interval_and_no_claim(tmp_path):
    root = tmp_path / "runs"
    write_run(root, "kt-s0", algo="known-task-sac", level=0.9)
    for seed in range(2):
        write_run(root, f"pearl-s{seed}", seed=seed, level=0.2)
    table, text = yardstick(group(load_runs([root])))
    assert all(row[8].endswith("(one seed: no interval)") for row in table.rows)
    assert all("the upper bound has one seed, so there is no interval and no claim about a gap" in t for t in text)
    write_run(tmp_path / "one", "kt-s0", algo="known-task-sac", level=0.9)
    write_run(tmp_path / "one", "pearl-s0", seed=0, level=0.2)
    table, text = yardstick(group(load_runs([tmp_path / "one"])))
    assert all("the upper bound and pearl have one seed each, so there is no interval" in t for t in text)


def test_different_budgets_are_not_read_as_inference(tmp_path):
    root = tmp_path / "runs"
    for seed in range(2):
        write_run(root, f"kt-s{seed}", algo="known-task-sac", seed=seed, level=0.9, iterations=6)
        write_run(root, f"pearl-s{seed}", seed=seed, level=0.2)
    table, text = yardstick(group(load_runs([root])))
    assert all("the budgets differ" in t and "shortfall" not in t for t in text)
    assert all(row[6] == "3,000 / 2,000" and row[8].endswith("(budgets differ)") for row in table.rows)
    late, late_text = late_yardstick(group(load_runs([root])))
    assert late_text == [] and all(row[7].endswith("(budgets differ)") and row[8].endswith("(budgets differ)")
                                   for row in late.rows)
    # Readings that differ across budgets are not contrasted either: no gap is read across budgets.
    for seed in range(3):
        write_run(tmp_path / "apart", f"kt-s{seed}", algo="known-task-sac", seed=seed, level=0.9, iterations=30)
        _set_final_returns(write_run(tmp_path / "apart", f"pearl-s{seed}", seed=seed, level=0.9, iterations=20),
                           0.0, [-2])
    late, late_text = late_yardstick(group(load_runs([tmp_path / "apart"])))
    assert all(float(r[7].split()[0]) > 0.3 and not r[7].split("[")[1].startswith("-") for r in late.rows)
    assert all(r[8].split("[")[1].startswith("-") for r in late.rows)  # final: the interval reaches below 0
    assert late_text == []


def _bounds_at_two_budgets(tmp_path):
    """Two seeds of the upper bound at 4 iterations (0.5) and at 6 (0.9), and of PEARL at 4 (0.2)."""
    root = tmp_path / "runs"
    for seed in range(2):
        write_run(root, f"kt-s{seed}", algo="known-task-sac", seed=seed, level=0.5, config={"num_iterations": 4})
        write_run(root, f"kt-long-s{seed}", algo="known-task-sac", seed=seed, level=0.9, iterations=6,
                  config={"num_iterations": 6})
        write_run(root, f"pearl-s{seed}", seed=seed, level=0.2, config={"num_iterations": 4})
    return root


def test_an_agent_is_measured_against_the_upper_bound_at_its_own_budget(tmp_path):
    """With bounds at two budgets, each agent's rows are against the bound at its budget only, and an agent at a
    budget no bound ran is paired with every bound, its gap marked."""
    root = _bounds_at_two_budgets(tmp_path)
    for seed in range(2):
        write_run(root, f"pearl-long-s{seed}", seed=seed, level=0.6, iterations=6, config={"num_iterations": 6})
    table, text = yardstick(group(load_runs([root])))
    pairs = sorted((row[3].split(":")[0], row[4], row[6]) for row in table.rows if row[1] == "all")
    assert pairs == [(f"{UB} num_iterations=4", "pearl num_iterations=4", "2,000 / 2,000"),
                     (f"{UB} num_iterations=6", "pearl num_iterations=6", "3,000 / 3,000")]
    assert len(table.rows) == 6  # two bounds, three task types, one agent each
    assert not any("budgets differ" in t for t in text) and not any("budgets differ" in r[8] for r in table.rows)
    for seed in range(2):
        write_run(root, f"pearl-mid-s{seed}", seed=seed, level=0.4, iterations=5, config={"num_iterations": 5})
    table, text = yardstick(group(load_runs([root])))
    mid = [row for row in table.rows if row[4] == "pearl num_iterations=5"]
    assert {row[6] for row in mid} == {"2,000 / 2,500", "3,000 / 2,500"}
    assert all(row[8].endswith("(budgets differ)") for row in mid)
    assert sum("the budgets differ" in t for t in text) == len(mid)


def test_an_upper_bound_with_no_agent_at_its_budget_keeps_its_row(tmp_path):
    table, _ = yardstick(group(load_runs([_bounds_at_two_budgets(tmp_path)])))
    alone = [row for row in table.rows if row[3].startswith(f"{UB} num_iterations=6")]
    assert len(alone) == 3 and all(row[4] == "(no other agent at this budget)" and row[6] == "3,000 / -"
                                   for row in alone)
    np.testing.assert_allclose(float(alone[0][3].split(": ")[1].split()[0]), 0.9, atol=0.02)


def test_no_yardstick_or_flat_note_without_known_task_runs(tmp_path):
    root = tmp_path / "runs"
    for seed in range(2):
        write_run(root, f"pearl-s{seed}", seed=seed)
    text = make_report([root], tmp_path / "out").read_text()
    assert yardstick(group(load_runs([root]))) == (None, [])
    assert "inference gap" not in text and "upper bound" not in text and FLAT not in text


def test_the_report_says_the_adaptation_curve_is_flat_and_draws_a_reference_line(with_bound, tmp_path):
    text = make_report([with_bound], tmp_path / "out").read_text()
    assert sum(FLAT in line for line in text.splitlines()) == 1  # once, in the yardstick section
    caption = next(line for line in text.splitlines() if line.startswith("*Return of each episode"))
    assert "dashed horizontal lines are its mean level per type, a reference, not an adaptation curve" in caption


def test_report_with_an_upper_bound_is_deterministic(with_bound, tmp_path):
    a = make_report([with_bound], tmp_path / "a")
    b = make_report([with_bound], tmp_path / "b")
    assert a.read_bytes() == b.read_bytes()
    assert (tmp_path / "a" / "report.html").read_bytes() == (tmp_path / "b" / "report.html").read_bytes()
    for png in sorted((tmp_path / "a" / "figures").glob("*.png")):
        assert png.read_bytes() == (tmp_path / "b" / "figures" / png.name).read_bytes()


def test_a_setting_with_only_the_upper_bound_gets_its_row(tmp_path):
    root = tmp_path / "runs"
    for seed in range(2):
        write_run(root, f"kt-s{seed}", algo="known-task-sac", seed=seed, level=0.9)
    table, text = yardstick(group(load_runs([root])))
    assert [row[4] for row in table.rows] == ["(no other agent)"] * 3 and text == []
    np.testing.assert_allclose(float(table.rows[0][3].split()[0]), 0.9, atol=0.02)


def _set_final_returns(run, to, iterations):
    """Set every test task's final return at the run's evaluated ``iterations`` (negative: from the end) to ``to``."""
    recs = [json.loads(line) for line in (run / "eval.jsonl").read_text().splitlines()]
    evaluated = sorted({r["iteration"] for r in recs})
    chosen = {evaluated[i] for i in iterations}
    for r in recs:
        if r["iteration"] in chosen and r["split"] == "test":
            r["final_return"] = to
    (run / "eval.jsonl").write_text("".join(json.dumps(r) + "\n" for r in recs))
    return run


def _evaluate_every_second_iteration(run):
    """Keep the records of the iterations the runner evaluates at ``eval_every`` 2: (it + 1) % 2 == 0."""
    recs = [json.loads(line) for line in (run / "eval.jsonl").read_text().splitlines()]
    (run / "eval.jsonl").write_text("".join(json.dumps(r) + "\n" for r in recs if (r["iteration"] + 1) % 2 == 0))
    return run


def test_the_late_window_is_the_last_tenth_of_the_iterations(tmp_path):
    short = load_runs([write_run(tmp_path / "a", "pearl-s0", iterations=4)])[0]
    every = load_runs([write_run(tmp_path / "b", "pearl-s0", iterations=30)])[0]
    second = load_runs([_evaluate_every_second_iteration(write_run(tmp_path / "c", "pearl-s0", iterations=360))])[0]
    assert late_iterations(short) == [3] and late_iterations(every) == [27, 28, 29]
    assert late_iterations(second) == list(range(325, 360, 2))  # 18 evaluations, not the last tenth of 180


def test_late_scores_are_each_tasks_mean_over_the_window(tmp_path):
    run = write_run(tmp_path / "runs", "pearl-s0", level=0.6, iterations=30)
    recs = [json.loads(line) for line in (run / "eval.jsonl").read_text().splitlines()]
    by_task = {}
    for r in recs:
        if r["iteration"] >= 27 and r["split"] == "test":
            by_task.setdefault(r["task_index"], []).append(r["final_return"] / 100)  # oracle 100, random 0
    late, scale = score_matrix(load_runs([run]), None, late=True)
    assert scale == "oracle" and all(len(v) == 3 for v in by_task.values())
    np.testing.assert_allclose(late[0], [np.mean(v) for _, v in sorted(by_task.items())])
    final, _ = score_matrix(load_runs([run]), None)
    assert not np.allclose(late, final)


def test_a_window_that_scored_other_tasks_costs_only_its_late_rows(tmp_path):
    root = tmp_path / "runs"
    for seed in range(2):
        write_run(root, f"kt-s{seed}", algo="known-task-sac", seed=seed, level=0.9, iterations=30)
        write_run(root, f"pearl-s{seed}", seed=seed, iterations=30)
    lines = (root / "pearl-s1" / "eval.jsonl").read_text().splitlines()
    dropped = next(i for i, line in enumerate(lines) if json.loads(line)["iteration"] == 28)
    (root / "pearl-s1" / "eval.jsonl").write_text("".join(line + "\n" for i, line in enumerate(lines) if i != dropped))
    runs = load_runs([root])
    with pytest.raises(ValueError, match=r"pearl-s1: iteration 28, in the last 10% of training \(iterations 27 to "
                                         r"29\), scored test tasks \[1, 2"):
        score_matrix([r for r in runs if r.label == "pearl"], None, late=True)
    table, text = late_yardstick(group(runs))
    assert table is None and len(text) == 1 and text[0].startswith(f"{SETTING}, pearl: no late-training row: pearl-s1")
    report = make_report([root], tmp_path / "out").read_text()
    assert text[0] in report and "| pearl | 3 / 3 |" not in report  # the late table's rows: evaluations 3 / 3
    assert yardstick(group(runs))[0] is not None  # the final-evaluation yardstick stands


def test_a_final_evaluation_on_a_flip_is_told_apart_from_the_late_window(tmp_path):
    """The late table shows the yardstick's final gap beside the late one, and says so where only one of them
    is detectable: an agent whose last evaluation alone matches the bound, or alone falls on a flip."""
    root = tmp_path / "runs"
    for seed in range(3):
        write_run(root, f"kt-s{seed}", algo="known-task-sac", seed=seed, level=0.9, iterations=30)
        _set_final_returns(write_run(root, f"pearl-s{seed}", seed=seed, level=0.9, iterations=30), 0.0, [-1])
    groups = group(load_runs([root]))
    table, text = late_yardstick(groups)
    final_table, _ = yardstick(groups)
    assert [(r[0], r[1], r[3], r[4]) for r in table.rows] == [(SETTING, t, "pearl", "3 / 3")
                                                              for t in ("all", "dir", "goal")]
    for late_row, final_row in zip(table.rows, final_table.rows):
        assert late_row[8] == final_row[8]  # the final gap column is the yardstick's
        final_gap, late_gap = float(late_row[8].split()[0]), float(late_row[7].split()[0])
        assert final_gap == pytest.approx(0.9, abs=0.05) and late_gap == pytest.approx(0.3, abs=0.05)
    assert text == []  # a third of the flip is still a detectable gap: both readings agree
    other = tmp_path / "lucky"
    for seed in range(3):  # nothing in the window but the last evaluation, which matches the bound
        write_run(other, f"kt-s{seed}", algo="known-task-sac", seed=seed, level=0.9, iterations=30)
        _set_final_returns(write_run(other, f"pearl-s{seed}", seed=seed, level=0.9, iterations=30), 0.0, [-3, -2])
    _, text = late_yardstick(group(load_runs([other])))
    assert len(text) == 3 and all("the final evaluation shows no detectable gap" in t and
                                  re.search(r"the mean over the last 10% of training a gap \(0\.5\d\d \[0\.5\d\d, 0\.5\d\d\]\)", t) for t in text)
    report = make_report([other], tmp_path / "out").read_text()
    assert "## The inference gap over the last 10% of training" in report and text[0] in report


def test_the_headline_is_the_first_table_a_row_per_type_with_each_algorithm_as_published(with_bound, tmp_path):
    """One row per setting and task type: the bound, PEARL and Modular PEARL, each with the yardstick's own gap."""
    text = make_report([with_bound], tmp_path / "out").read_text()
    first_table = next(line for line in text.splitlines() if line.startswith("| "))
    header = [c.strip() for c in first_table.strip("|").split("|")]
    assert header[4:] == ["upper bound IQM [95% CI]", "pearl as published: IQM [95% CI]", "pearl's gap [95% CI]",
                          "modular-pearl as published: IQM [95% CI]", "modular-pearl's gap [95% CI]",
                          "best agent at this budget: IQM [95% CI]", "its gap [95% CI]"]
    rows = _table(text, first_table)
    assert [(r[0], r[1], r[3]) for r in rows] == [(SETTING, t, "2,000") for t in ("all", "dir", "goal")]
    yard, _ = yardstick(group(load_runs([with_bound])))
    gaps = {(r[1], r[4]): r[8] for r in yard.rows}
    for row in rows:
        assert row[4].startswith(UB + ": ") and row[4].endswith(", 3 seeds")
        assert row[5].startswith("pearl: ") and row[6] == gaps[(row[1], "pearl")]
        assert row[7].startswith("modular-pearl: ") and row[8] == gaps[(row[1], "modular-pearl")]
    goal = rows[2]  # PEARL 0.55 below the bound on 'goal', Modular PEARL level with it: the best agent
    assert goal[9].startswith("modular-pearl: ") and goal[10] == gaps[("goal", "modular-pearl")]


def test_the_headline_takes_the_largest_budget_and_the_published_agent_not_a_variant(tmp_path):
    root = _bounds_at_two_budgets(tmp_path)
    for seed in range(2):
        write_run(root, f"pearl-long-s{seed}", seed=seed, level=0.3, iterations=6,
                  config={"num_iterations": 6, "precision": "fp32"})
        write_run(root, f"pearl-held-s{seed}", seed=seed, level=0.7, iterations=6,
                  config={"num_iterations": 6, "precision": "fp32", "prior_action_hold": 25})
    write_run(root, "pearl-bf16-s0", seed=0, level=0.1, iterations=6, config={"num_iterations": 6, "precision": "bf16"})
    write_run(root, "mpearl-s0", algo="modular-pearl", seed=0, level=0.2, config={"num_iterations": 4})
    write_run(root, "pearl-lucky-s0", seed=0, level=0.95, iterations=6,  # one seed: not the best agent
              config={"num_iterations": 6, "precision": "fp32", "prior_action_hold": 5})
    table, notes = headline(group(load_runs([root])))
    assert len(table.rows) == 3 and {r[3] for r in table.rows} == {"3,000"}
    assert all(r[4].startswith(f"{UB} num_iterations=6: ") for r in table.rows)
    for row in table.rows:
        assert row[5].split(":")[0] == "pearl"  # two seeds in fp32, not the bf16 seed nor the held variant
        assert row[5].endswith(", 2 seeds") and float(row[5].split(": ")[1].split()[0]) == pytest.approx(0.3, abs=0.03)
        assert row[7] == "not run at 3,000 steps as published" and row[8] == ""  # Modular PEARL ran at 2,000 only
        assert row[9].startswith("pearl prior_action_hold=25: ")
    assert "chosen on the same scores it shows" in notes[0]
    for seed in range(2):  # PEARL at the largest budget only as a variant: no agent as published
        (root / f"pearl-long-s{seed}" / "config.json").unlink()
    (root / "pearl-bf16-s0" / "config.json").unlink()
    table, _ = headline(group(load_runs([root])))
    assert all(r[5] == "not run at 3,000 steps as published" and r[9].startswith("pearl") for r in table.rows)
    for seed in range(2):  # Modular PEARL at the budget, but scored on other test tasks than the bound's
        write_run(root, f"mpearl-other-s{seed}", algo="modular-pearl", seed=seed, iterations=6,
                  config={"num_iterations": 6}, tasks=6)
    table, _ = headline(group(load_runs([root])))
    assert all(r[7] == "at 3,000 steps only on other test tasks: not compared" for r in table.rows)


def test_no_headline_without_known_task_runs(tmp_path):
    root = tmp_path / "runs"
    for seed in range(2):
        write_run(root, f"pearl-s{seed}", seed=seed)
    assert headline(group(load_runs([root]))) == (None, [])
