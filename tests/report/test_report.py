"""The report generator on a small fixture of hand-written run folders."""

import csv
import json
import re
import warnings

import numpy as np
import pytest

from mtbench.cli import main
from mtbench.report import ReportError, SkippedRun, figures, load_runs, make_report
from mtbench.report.build import findings, group, score_matrix

TYPES = ("dir", "goal")
TEST_TASKS = 4  # task i has type TYPES[i % 2]


def write_run(root, name, algo="pearl", seed=0, level=0.5, goal_gap=0.0, config=None, iterations=4, anneal=False,
              env="mtbench/WheelDirGoal-v0", types=TYPES, tasks=TEST_TASKS, references=True, preset="fast",
              steps_per_iteration=1000, top=None, extra_columns=None):
    """A run folder whose test returns climb to ``level`` of the oracle ('goal' tasks ``goal_gap`` lower).

    Test task i has type ``types[i % len(types)]``; the second type is the one ``goal_gap`` lowers.
    ``references=False`` writes no references.json, as for a family without an oracle. ``top`` adds
    keys to config.json beside "config" (``tasks``, ``diagnostic``). ``extra_columns`` adds progress
    columns (annealing, latent statistics), each a list of one value per iteration.
    """
    run = root / name
    run.mkdir(parents=True)
    cfg = {"reward_mode": "balanced", "kl_lambda": 0.1, "max_path_length": 20, **(config or {})}
    (run / "config.json").write_text(json.dumps({"algo": algo, "env": env, "seed": seed,
                                                 "preset": preset, "config": cfg, "git_commit": "abc", **(top or {})}))
    type_of = {i: types[i % len(types)] for i in range(tasks)}
    if references:
        refs = {"tasks": [{"task_index": i, "task_type": type_of[i], "oracle": 100.0, "random": 0.0}
                          for i in range(tasks)], "oracle": 100.0, "random": 0.0}
        (run / "references.json").write_text(json.dumps(refs))
    rng = np.random.default_rng(seed)
    columns = ["iteration", "env_steps", "grad_steps", "time_total_s", "time_collect_s", "time_train_s",
               "time_eval_s", "return_train", "return_test", *(f"return_train_{t}" for t in types),
               *(f"return_test_{t}" for t in types), *(["normalized_test"] if references else []), "loss_qf"]
    if anneal:
        columns += ["anneal_temperature", "anneal_accept_worse", "anneal_target_rate", "anneal_structure_type_mi"]
    columns += [c for c in extra_columns or {} if c not in columns]
    lines = []
    with open(run / "progress.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=columns)
        writer.writeheader()
        for it in range(iterations):
            frac = (it + 1) / iterations
            finals = {i: 100 * (level * frac - (goal_gap if type_of[i] == types[-1] and len(types) > 1 else 0.0))
                      + rng.normal() for i in range(tasks)}
            for i, r in finals.items():
                lines.append({"iteration": it, "split": "test", "task_index": i, "task_type": type_of[i],
                              "episode_returns": [r / 2, r], "final_return": r,
                              **({"structure": [[i % 2, 0, 0, 1]]} if anneal else {})})
            test = float(np.mean(list(finals.values())))
            scored = {t: [r for i, r in finals.items() if type_of[i] == t] for t in types}
            by_type = {t: float(np.mean(v)) if v else "" for t, v in scored.items()}  # blank: no task of that type
            row = {"iteration": it, "env_steps": steps_per_iteration * (it + 1), "grad_steps": 500 * (it + 1),
                   "time_total_s": 30.0 * (it + 1), "time_collect_s": 1.0, "time_train_s": 25.0, "time_eval_s": 4.0,
                   "return_train": test + 5, "return_test": test, "loss_qf": 1.0,
                   **{f"return_train_{t}": "" if by_type[t] == "" else by_type[t] + 5 for t in types}, **{f"return_test_{t}": by_type[t] for t in types},
                   **({"normalized_test": test / 100} if references else {})}
            if anneal:
                row.update(anneal_temperature=0.1 / (it + 1), anneal_accept_worse=0.3 / (it + 1),
                           anneal_target_rate=0.3 / (it + 1), anneal_structure_type_mi=0.1 * it)
            row.update({c: values[it] for c, values in (extra_columns or {}).items()})
            writer.writerow(row)
    (run / "eval.jsonl").write_text("".join(json.dumps(line) + "\n" for line in lines))
    return run


@pytest.fixture
def runs(tmp_path):
    root = tmp_path / "runs"
    for seed in range(3):
        write_run(root, f"pearl-s{seed}", seed=seed, level=0.6, goal_gap=0.4)
        write_run(root, f"mpearl-s{seed}", algo="modular-pearl", seed=seed, level=0.2, anneal=True)
    return root


def test_report_has_its_tables_figures_and_is_deterministic(runs, tmp_path):
    a = make_report([runs], tmp_path / "a")
    b = make_report([runs], tmp_path / "b")
    text = a.read_text()
    assert text == b.read_text()
    for name in ("learning_curves", "per_type", "train_vs_test", "adaptation", "modular_diagnostics"):
        png = (tmp_path / "a" / "figures" / f"{name}.png").read_bytes()
        assert png[:8] == b"\x89PNG\r\n\x1a\n" and png == (tmp_path / "b" / "figures" / f"{name}.png").read_bytes()
        assert f"figures/{name}.png" in text
    html = (tmp_path / "a" / "report.html").read_text()
    assert html.count("data:image/png;base64,") == 5 and "<table>" in html
    assert "| WheelDirGoal-v0 [balanced] | pearl | goal | 3 |" in text
    assert "P(X > Y)" in text and "gradient steps/s" in text


def test_a_report_made_again_into_its_folder_keeps_only_its_own_figures(runs, tmp_path):
    out = tmp_path / "report"
    (out / "figures").mkdir(parents=True)
    (out / "figures" / "filmstrip_r7_test0_dir_filmstrip.png").write_bytes(b"from an earlier report")
    (out / "figures" / "notes.txt").write_text("not a figure")
    text = make_report([runs], out).read_text()
    pngs = sorted(p.name for p in (out / "figures").glob("*.png"))
    assert pngs and all(f"figures/{name}" in text for name in pngs)
    assert (out / "figures" / "notes.txt").exists()


def test_scores_are_normalised_per_task_and_findings_state_the_gaps(runs):
    groups = group(load_runs([runs]))
    pearl = groups["WheelDirGoal-v0 [balanced]"]["pearl"]
    scores, normalised = score_matrix(pearl, None)
    assert normalised and scores.shape == (3, TEST_TASKS)
    np.testing.assert_allclose(scores[:, 0::2].mean(), 0.6, atol=0.02)  # dir at 0.6
    np.testing.assert_allclose(scores[:, 1::2].mean(), 0.2, atol=0.02)  # goal 0.4 lower
    text = " ".join(findings(groups))
    assert "pearl: by type, dir" in text and "dir is favoured" in text
    assert "[balanced]: pearl is ahead of modular-pearl" in text
    # ... with the probability of improvement beside it, whose interval is far from 0.5 here.
    poi = re.search(r"P\(modular-pearl > pearl\) = ([0-9.]+) \[([0-9.]+), ([0-9.]+)\]", text)
    assert poi and float(poi.group(3)) < 0.5 and "includes 0.5" not in text


def test_findings_say_per_seed_what_the_structures_did_late_in_training_and_name_frozen_ones(tmp_path):
    root = tmp_path / "runs"
    log2 = float(np.log(2))
    late = {  # seed: (structures changed, proposals not worse, type MI, its shuffled-type level), per iteration;
        # the last iteration is the window
        0: ([0.1, 0.2, 0.4, 0.5], [0.4] * 4, [0.0, 0.1, 0.2, 0.3], [0.05] * 4),  # moving, above chance
        1: ([0.9, 0.9, 0.9, 0.05], [0.5, 0.5, 0.5, 0.02], [0.3, 0.3, 0.3, 0.01], [0.05] * 4),  # froze, at chance
        2: ([0.5] * 4, [0.25] * 4, [log2] * 4, [log2] * 4),  # one task per type: separated, and so are shuffled types
    }
    for seed, (changed, improving, mi, chance) in late.items():
        write_run(root, f"mpearl-s{seed}", algo="modular-pearl", seed=seed, anneal=True,
                  extra_columns={"anneal_structures_changed": changed, "anneal_improving": improving,
                                  "anneal_structure_type_mi": mi, "anneal_structure_type_mi_chance": chance})
    write_run(root, "pearl-s0", seed=0)  # no annealing: no such finding
    text = [t for t in findings(group(load_runs([root]))) if "structures changed" in t]
    assert len(text) == 1 and text[0].startswith("WheelDirGoal-v0 [balanced], modular-pearl: over the last 10%")
    assert "seeds 0 / 1 / 2: structures changed on 50% / 5% / 50% of train tasks" in text[0]
    assert "40% / 2% / 25% of the proposals that changed a structure did not raise the critic loss" in text[0]
    assert "I(type; structure) 0.300 / 0.010 / 0.693 nats, 0.050 / 0.050 / 0.693 with the types shuffled" in text[0]
    assert "On seed 2 the structures separate the types fully, but so do shuffled types" in text[0]
    assert "On seed 1 it is no higher than with the types shuffled" in text[0]
    assert "The structures of seed 1 nearly froze (under 10% changed per iteration)" in text[0]


def test_findings_name_the_seeds_whose_posterior_collapsed_to_the_prior(tmp_path):
    root = tmp_path / "runs"
    latent = {0: ([0.5, 0.01, 0.005, 0.004], [0.5, 0.99, 0.999, 0.998]),  # collapsed (the last iteration counts)
              1: ([0.0, 0.5, 1.5, 1.8], [1.0, 0.5, 0.01, 0.008]),  # began at the prior and left it
              2: ([0.02] * 4, [0.95] * 4)}  # collapsed throughout
    for seed, (mean_abs, var) in latent.items():
        write_run(root, f"pearl-s{seed}", seed=seed, level=0.2 if seed != 1 else 0.8,
                  extra_columns={"latent_z_mean_abs": mean_abs, "latent_z_var": var})
        # Without the bottleneck the variance is 0 and the mean whatever it is: never read as collapse.
        write_run(root, f"noib-s{seed}", seed=seed, config={"use_information_bottleneck": False},
                  extra_columns={"latent_z_mean_abs": [0.0] * 4, "latent_z_var": [1.0] * 4})
    text = [t for t in findings(group(load_runs([root]))) if "collapsed to the prior" in t]
    assert len(text) == 1 and text[0].startswith("WheelDirGoal-v0 [balanced], pearl: z collapsed to the prior on "
                                                 "seeds 0, 2 of 3")
    assert "mean |mu| is 0.004 / 0.020 and its variance 0.998 / 0.950" in text[0]
    final = re.search(r"mean over test tasks\): ([0-9.]+) / ([0-9.]+), against ([0-9.]+) for the other seeds", text[0])
    assert final and float(final.group(3)) > 0.7 > 0.3 > max(float(final.group(1)), float(final.group(2)))


def test_annealing_findings_leave_out_what_a_run_did_not_log(tmp_path):
    root = tmp_path / "runs"
    write_run(root, "mpearl-s0", algo="modular-pearl", anneal=True)  # made before structures_changed was logged
    assert not [t for t in findings(group(load_runs([root]))) if "structures changed" in t]
    write_run(root, "one-s0", algo="modular-pearl", anneal=True, env="mtbench/WheelDir-v0", types=("dir",),
              extra_columns={"anneal_structures_changed": [0.0] * 4})
    text = [t for t in findings(group(load_runs([root]))) if "structures changed" in t]
    assert len(text) == 1 and "I(type" not in text[0]  # one type: the mutual information is 0 whatever happens
    assert "proposals" not in text[0]  # not logged
    assert "seed 0: structures changed on 0% of train tasks" in text[0] and "seed 0 nearly froze" in text[0]


def test_runs_of_different_configs_are_different_agents(tmp_path):
    root = tmp_path / "runs"
    write_run(root, "a", config={"kl_lambda": 0.1})
    write_run(root, "b", config={"kl_lambda": 1.0})
    write_run(root, "c", seed=1, config={"kl_lambda": 1.0})
    labels = sorted({r.label for r in load_runs([root])})
    assert labels == ["pearl", "pearl kl_lambda=0.1"]  # 1.0, which most runs share, is left out of the name


def test_a_name_leaves_out_only_usual_values_and_the_report_says_which(tmp_path):
    root = tmp_path / "runs"
    write_run(root, "base-s0", config={"kl_lambda": 1.0, "net_size": 128})
    write_run(root, "base-s1", seed=1, config={"kl_lambda": 1.0, "net_size": 128})
    write_run(root, "kl", config={"kl_lambda": 0.1, "net_size": 128})
    write_run(root, "wide", config={"kl_lambda": 1.0, "net_size": 256, "prior_actions": "uniform"})
    write_run(root, "both", config={"kl_lambda": 0.1, "net_size": 256})
    labels = {r.path.name: r.label for r in load_runs([root])}
    assert labels == {"base-s0": "pearl", "base-s1": "pearl", "kl": "pearl kl_lambda=0.1",
                      "wide": "pearl net_size=256 prior_actions=uniform", "both": "pearl kl_lambda=0.1 net_size=256"}
    text = make_report([root], tmp_path / "out").read_text()
    assert ("Left out where they have it: WheelDirGoal-v0 [balanced], pearl at preset fast: "
            "kl_lambda=1.0, net_size=128, prior_actions=policy.") in text


def test_a_field_with_no_usual_value_is_named_on_every_run(tmp_path):
    root = tmp_path / "runs"
    write_run(root, "a", config={"kl_lambda": 0.1})
    write_run(root, "b", seed=1, config={"kl_lambda": 1.0})
    assert sorted(r.label for r in load_runs([root])) == ["pearl kl_lambda=0.1", "pearl kl_lambda=1.0"]
    assert "Left out where they have it" not in make_report([root], tmp_path / "out").read_text()


def test_runs_of_different_presets_are_named_by_the_preset_then_by_what_differs_within_it(tmp_path):
    root = tmp_path / "runs"
    demo = {"num_iterations": 20, "net_size": 64, "batch_size": 64}
    write_run(root, "demo", preset="demo", config=demo)
    write_run(root, "fast-a", config={"num_iterations": 60, "net_size": 128, "precision": "bf16"})
    write_run(root, "fast-b", seed=1, config={"num_iterations": 60, "net_size": 128, "precision": "fp32"})
    labels = {r.path.name: r.label for r in load_runs([root])}
    assert labels == {"demo": "pearl [demo]", "fast-a": "pearl [fast] precision=bf16",
                      "fast-b": "pearl [fast] precision=fp32"}


def test_runs_of_two_presets_with_one_config_are_seeds_of_one_agent(tmp_path):
    """``fast`` resumed to ``long``'s iterations is ``long``: a preset names a config, it is not the agent."""
    root = tmp_path / "runs"
    write_run(root, "fast", config={"num_iterations": 60, "net_size": 128})
    write_run(root, "fast-resumed", seed=1, config={"num_iterations": 360, "net_size": 128})
    write_run(root, "long", seed=2, preset="long", config={"num_iterations": 360, "net_size": 128})
    write_run(root, "demo", preset="demo", config={"num_iterations": 20, "net_size": 64})
    labels = {r.path.name: r.label for r in load_runs([root])}
    assert labels == {"fast": "pearl [fast/long] num_iterations=60", "fast-resumed": "pearl [fast/long]",
                      "long": "pearl [fast/long]", "demo": "pearl [demo]"}
    text = make_report([root], tmp_path / "out").read_text()
    assert "| pearl [fast/long] | all | 2 |" in text


def test_a_run_resumed_before_a_field_existed_joins_a_later_long_run_as_a_seed(tmp_path):
    """The committed HalfCheetah bound: seed 0 is ``fast`` resumed to 360 iterations before ``allow_tf32``
    existed, seed 1 ``--preset long`` after; one agent, two seeds."""
    root = tmp_path / "runs"
    write_run(root, "resumed", config={"num_iterations": 360})
    write_run(root, "long", seed=1, preset="long", config={"num_iterations": 360, "allow_tf32": False},
              top={"tasks": {"trained": "train 0-1"}})  # recorded from then on; the resumed run does not say
    write_run(root, "other", seed=2, preset="long", config={"num_iterations": 360, "allow_tf32": False},
              top={"tasks": {"trained": "test 0"}})  # trained elsewhere: another agent
    labels = {r.path.name: r.label for r in load_runs([root])}
    assert labels["resumed"] == labels["long"] and labels["other"] != labels["long"], labels


def test_a_field_added_after_some_runs_does_not_split_their_agent(tmp_path):
    root = tmp_path / "runs"
    write_run(root, "old", seed=0)
    write_run(root, "new", seed=1, config={"num_eval_tasks": 0})
    write_run(root, "other", seed=2, config={"num_eval_tasks": 0, "kl_lambda": 1.0})
    labels = sorted(r.label for r in load_runs([root]))
    assert labels == ["pearl", "pearl", "pearl kl_lambda=1.0"]


def test_runs_on_other_tasks_are_other_agents_never_pooled_nor_compared(tmp_path):
    root = tmp_path / "runs"
    trained = {"trained": "train 0-149", "evaluated_train": "train 0-3", "evaluated_test": "test 0-3"}
    for seed in range(2):
        write_run(root, f"old-s{seed}", seed=seed, level=0.6)  # made before config.json recorded its tasks
        write_run(root, f"new-s{seed + 2}", seed=seed + 2, level=0.6, top={"tasks": trained})
        write_run(root, f"kt-s{seed}", algo="known-task-sac", seed=seed, level=0.9)
    # A one-task diagnostic of the same config: made before "tasks" (its eval.jsonl says what it scored),
    # and one made after that scores every test task but trained on one.
    write_run(root, "one-old", tasks=1, level=0.9, top={"diagnostic": "test task 0 alone"})
    write_run(root, "one-new", seed=5, level=0.9, top={"tasks": {**trained, "trained": "test 0"}})
    labels = {r.path.name: r.label for r in load_runs([root])}
    assert labels == {"old-s0": "pearl", "old-s1": "pearl", "new-s2": "pearl", "new-s3": "pearl",
                      "kt-s0": "known-task SAC (upper bound)", "kt-s1": "known-task SAC (upper bound)",
                      "one-old": "pearl (diagnostic) evaluated=test 0", "one-new": "pearl trained=test 0"}
    text = make_report([root], tmp_path / "report").read_text()  # every valid folder gives a report
    assert "| WheelDirGoal-v0 [balanced] | pearl | all | 4 |" in text
    assert ("known-task SAC (upper bound) and pearl (diagnostic) evaluated=test 0 are not compared: "
            "they scored different test tasks (test 0-3 and test 0)") in text
    assert "| pearl trained=test 0 | 2 / 1 |" in text  # scored the same test tasks: compared with the bound


def test_runs_on_different_devices_are_seeds_of_one_agent(tmp_path):
    root = tmp_path / "runs"
    write_run(root, "gpu", seed=0, config={"device": "cuda"})
    write_run(root, "cpu", seed=1, config={"device": "cpu"})
    write_run(root, "old", seed=2)  # made before the field existed
    assert sorted(r.label for r in load_runs([root])) == ["pearl"] * 3


def test_a_seed_run_twice_is_counted_and_the_report_says_its_runs_are_not_independent(tmp_path):
    root = tmp_path / "runs"
    machine = {"from_iteration": 0, "cpu": "AMD EPYC", "cores": 2, "fast_bf16": False}
    write_run(root, "amd-s0", seed=0, top={"machines": [machine]})
    write_run(root, "amx-s0", seed=0, top={"machines": [{**machine, "cpu": "Intel Xeon", "fast_bf16": True}]})
    write_run(root, "old-s1", seed=1)  # made before machines were recorded
    write_run(root, "bad-s2", seed=2, top={"machines": "AMD"})
    with pytest.warns(SkippedRun, match="'machines' is not a list of machine records"):
        runs = load_runs([root])
    assert {r.path.name: r.label for r in runs} == dict.fromkeys(["amd-s0", "amx-s0", "old-s1", "bad-s2"], "pearl")
    bad = next(r for r in runs if r.path.name == "bad-s2")
    assert bad.machines == [] and any("'machines' is not a list of machine records" in n for n in bad.notes)
    with pytest.warns(SkippedRun):
        text = make_report([root], tmp_path / "out").read_text()
    assert ("WheelDirGoal-v0 [balanced], pearl: 4 runs of 3 distinct seeds (seed 0: amd-s0 (commit abc, AMD EPYC), "
            "amx-s0 (commit abc, Intel Xeon)). Each run counts as a seed in its intervals") in text
    assert "narrower than 3 seeds would give" in text
    distinct = tmp_path / "distinct"
    for seed in range(2):
        write_run(distinct, f"s{seed}", seed=seed)
    assert "distinct seeds" not in make_report([distinct], tmp_path / "out2").read_text()


def test_truncated_and_corrupt_runs_are_skipped_with_a_warning_naming_them(runs, tmp_path):
    (runs / "pearl-s1" / "config.json").write_text("{")
    (runs / "pearl-s2" / "progress.csv").unlink()
    with open(runs / "mpearl-s0" / "progress.csv", "a") as f:
        f.write("4,5000,2")  # a last line cut short by a kill: dropped, the run kept
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        loaded = load_runs([runs])
    messages = [str(w.message) for w in caught if issubclass(w.category, SkippedRun)]
    assert any("pearl-s1" in m and "config.json is not JSON" in m for m in messages)
    assert any("pearl-s2" in m and "progress.csv is missing" in m for m in messages)
    assert any("mpearl-s0" in m and "cut short" in m for m in messages)
    assert len(loaded) == 4


def test_no_valid_runs_is_a_clear_error(tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    with pytest.raises(ReportError, match="no valid run folders"):
        make_report([tmp_path / "empty"], tmp_path / "out")
    assert main(["report", str(tmp_path / "nope"), "-o", str(tmp_path / "out")]) == 2
    assert "is not a directory" in capsys.readouterr().err


def test_cli_report(runs, tmp_path, capsys):
    assert main(["report", str(runs), "-o", str(tmp_path / "rep")]) == 0
    assert "report written to" in capsys.readouterr().out and (tmp_path / "rep" / "report.html").exists()


def test_an_agent_with_one_seed_gets_no_probability_of_improvement(tmp_path):
    root = tmp_path / "runs"
    for seed in range(3):
        write_run(root, f"pearl-s{seed}", seed=seed)
    write_run(root, "mpearl-s0", algo="modular-pearl", anneal=True)
    text = make_report([root], tmp_path / "out").read_text()
    assert "no comparisons involving modular-pearl: fewer than two seeds" in text
    assert "P(X > Y)" not in text


def test_final_table_gives_the_success_rate_where_tasks_have_one(tmp_path):
    root = tmp_path / "runs"
    for seed in range(2):
        run = write_run(root, f"pearl-s{seed}", seed=seed)
        lines = [json.loads(line) for line in (run / "eval.jsonl").read_text().splitlines()]
        for line in lines:
            if line["task_type"] == "goal":
                line["success"] = 1.0 if line["task_index"] == 1 else 0.0  # goal tasks 1 and 3: one of two
        (run / "eval.jsonl").write_text("".join(json.dumps(line) + "\n" for line in lines))
    text = make_report([root], tmp_path / "out").read_text()
    assert "| success |" in text
    goal_row = next(line for line in text.splitlines() if line.startswith("| WheelDirGoal-v0 [balanced] | pearl | goal |"))
    dir_row = next(line for line in text.splitlines() if line.startswith("| WheelDirGoal-v0 [balanced] | pearl | dir |"))
    assert goal_row.endswith("| 50% |") and dir_row.endswith("|  |")


def test_reward_modes_of_one_agent_are_compared_on_normalised_scores(tmp_path):
    root = tmp_path / "runs"
    for seed in range(3):
        write_run(root, f"balanced-s{seed}", seed=seed, level=0.6, goal_gap=0.4)
        write_run(root, f"original-s{seed}", seed=seed, level=0.1, config={"reward_mode": "original"})
    write_run(root, "other-agent", algo="modular-pearl", level=0.3, config={"reward_mode": "original"})
    text = [f for f in findings(group(load_runs([root]))) if "against original reward" in f]
    assert len(text) == 1  # one agent with seeds in both modes; a single-seed agent is not compared
    line = text[0]
    assert line.startswith("WheelDirGoal-v0, pearl, balanced against original reward")
    overall = re.search(r"all tasks: balanced ([0-9.]+) .* against original ([0-9.-]+) .*\(intervals apart\), "
                        r"P\(balanced > original\) = ([0-9.]+)", line.split(";")[0])
    assert overall and float(overall.group(1)) > 0.35 > float(overall.group(2)) and float(overall.group(3)) > 0.9
    assert re.search(r"; dir: balanced 0\.(59|60)\d", line) and re.search(r"; goal: balanced 0\.(19|20)\d", line)


# Runs made before a field existed (no such key in config.json) against runs that set it: the old ones are
# compared as the value they ran with (RAN_WITH), so they group with runs that set that value and apart from others.
LATER_FIELDS = {
    "prior_actions": ({"explore": {"prior_actions": "uniform", "prior_action_hold": 25},
                       "default": {"prior_actions": "policy", "prior_action_hold": 1}},
                      {"old": "pearl", "default": "pearl", "explore": "pearl prior_action_hold=25 prior_actions=uniform"}),
    "encoder": ({"pooled": {"encoder": "pooled", "num_train_tasks": 0},
                 "more": {"encoder": "product", "num_train_tasks": 1000}},
                {"old": "pearl", "pooled": "pearl encoder=pooled", "more": "pearl num_train_tasks=1000"}),
    "relabel_tasks": ({"relabelled": {"relabel_tasks": 4}, "default": {"relabel_tasks": 0}},
                      {"old": "pearl", "default": "pearl", "relabelled": "pearl relabel_tasks=4"}),
    "encoder_gradient": ({"belief": {"encoder_gradient": "supervision"}, "default": {"encoder_gradient": "critic"}},
                         {"old": "pearl", "default": "pearl", "belief": "pearl encoder_gradient=supervision"}),
    "mean_without_bottleneck": ({"weighted": {"mean_without_bottleneck": "precision"},
                                 "default": {"mean_without_bottleneck": "plain"}},
                                {"old": "pearl", "default": "pearl", "weighted": "pearl mean_without_bottleneck=precision"}),
    "relabel_types": ({"across": {"relabel_types": "any"}, "default": {"relabel_types": "same"}},
                      {"old": "pearl", "default": "pearl", "across": "pearl relabel_types=any"}),
    "allow_tf32": ({"tf32": {"allow_tf32": True}, "default": {"allow_tf32": False}},
                   {"old": "pearl", "default": "pearl", "tf32": "pearl allow_tf32=True"}),
}


@pytest.mark.parametrize("field", sorted(LATER_FIELDS))
def test_a_field_added_later_and_set_tells_its_runs_from_older_runs_that_lack_it(tmp_path, field):
    newer, expected = LATER_FIELDS[field]
    root = tmp_path / "runs"
    write_run(root, "old", seed=0)
    for seed, (name, config) in enumerate(newer.items(), start=1):
        write_run(root, name, seed=seed, config=config)
    assert {r.path.name: r.label for r in load_runs([root])} == expected


def test_a_runs_records_are_its_evaluations_by_iteration_in_task_order_whatever_the_file_order(tmp_path):
    run = write_run(tmp_path / "runs", "pearl-s0", iterations=5)
    lines = (run / "eval.jsonl").read_text().splitlines()
    np.random.default_rng(0).shuffle(lines)
    (run / "eval.jsonl").write_text("".join(line + "\n" for line in lines))
    data = load_runs([run])[0]
    recs = [json.loads(line) for line in lines]
    assert data.evaluated_iterations == [0, 1, 2, 3, 4]
    for it in data.evaluated_iterations:
        for split in ("train", "test"):
            want = sorted((r for r in recs if r["iteration"] == it and r["split"] == split), key=lambda r: r["task_index"])
            assert data.records(it, split) == want
    assert figures.final_records(data) == data.records(4) and len(data.records(4)) == TEST_TASKS
    assert data.records(5) == [] and data.records(4, "no such split") == []
