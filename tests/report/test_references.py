"""Learned references: built from known-task-sac run folders, read and checked, and used where a body has no oracle."""

import json

import gymnasium as gym
import numpy as np
import pytest

from mtbench.cli import main
from mtbench.report import ReportError, load_runs, make_report
from mtbench.report.build import findings, group, score_matrix, yardstick
from mtbench.report.references import (attach, build_learned_references, default_path, load_learned_references,
                                       main as references_main, write_learned_references)
from mtbench.rollout import episode_return, random_policy
from tests.helpers import run_importing_none_of
from tests.report.test_report import write_run

ENV = "mtbench/HalfCheetahForwardBackward-v0"  # no scripted oracle; test tasks 0 'forward', 1 'backward'
SETTING = "HalfCheetahForwardBackward-v0 [balanced]"
FB = ("forward", "backward")


def cheetah_run(root, name, algo="known-task-sac", seed=0, level=0.8, gap=0.0):
    return write_run(root, name, algo=algo, seed=seed, level=level, goal_gap=gap, env=ENV, types=FB, tasks=2,
                     references=False)


@pytest.fixture
def cheetah(tmp_path):
    root = tmp_path / "runs"
    for seed in range(2):
        cheetah_run(root / "kt", f"kt-s{seed}", seed=seed, level=0.8)
        cheetah_run(root / "pearl", f"pearl-s{seed}", algo="pearl", seed=seed, level=0.5, gap=0.3)
    return root


@pytest.fixture
def table(cheetah, tmp_path):
    path = tmp_path / "learned.json"
    write_learned_references(path, build_learned_references([cheetah / "kt"], date="2000-01-01"))
    return path


def test_the_builder_takes_the_known_task_returns_and_seeded_random_episodes(cheetah):
    settings = build_learned_references([cheetah])  # the pearl runs under the folder are ignored
    entry = settings[ENV]["balanced"]
    runs = load_runs([cheetah / "kt"])
    env = gym.make(ENV, reward_mode="balanced", max_episode_steps=20)
    tasks = env.unwrapped.task_distribution.test_tasks
    for i, task_type in enumerate(FB):  # reference_returns' protocol: policy seed 1000 + i, episode seed i
        finals = [r["final_return"] for run in runs for r in run.evals if r["iteration"] == 3 and r["task_index"] == i]
        assert entry["types"][task_type]["learned"] == pytest.approx(np.mean(finals))
        assert entry["types"][task_type]["random"] == episode_return(env, random_policy(env, 1000 + i), tasks[i], seed=i)[0]
        assert entry["types"][task_type]["tasks"] == 1
    env.close()
    prov = entry["provenance"]
    assert prov["runs"] == ["kt-s0", "kt-s1"] and prov["seeds"] == [0, 1] and prov["preset"] == "fast"
    assert prov["commits"] == ["abc"] and prov["agent"] == "known-task-sac" and prov["max_path_length"] == 20
    assert prov["iteration"] == 3 and len(prov["date"]) == 10


def test_the_builder_refuses_runs_no_better_than_random(tmp_path):
    cheetah_run(tmp_path / "runs", "kt-s0", level=-5.0)
    with pytest.raises(ReportError, match="not above a random policy's"):
        build_learned_references([tmp_path / "runs"])


def test_the_builder_leaves_out_families_with_an_oracle(tmp_path):
    write_run(tmp_path / "runs", "kt-wdg", algo="known-task-sac")
    cheetah_run(tmp_path / "runs", "kt-s0")
    with pytest.warns(UserWarning, match="kt-wdg.*scripted oracle"):
        settings = build_learned_references([tmp_path / "runs"])
    assert list(settings) == [ENV]


def test_writing_merges_into_the_table_and_the_module_runs(cheetah, table, tmp_path, capsys):
    data = json.loads(table.read_text())
    other = {"types": {"vel": {"learned": 10.0, "random": 0.0}},
             "provenance": data["settings"][ENV]["balanced"]["provenance"]}
    data["settings"]["mtbench/HalfCheetahVel-v0"] = {"original": other}
    table.write_text(json.dumps(data))
    assert references_main([str(cheetah / "kt"), "-o", str(table), "--date", "2000-01-02"]) == 0
    assert "written to" in capsys.readouterr().out
    merged = load_learned_references(table)
    assert merged["settings"]["mtbench/HalfCheetahVel-v0"]["original"] == other
    assert merged["settings"][ENV]["balanced"]["provenance"]["date"] == "2000-01-02"
    before = table.read_bytes()
    assert references_main([str(cheetah / "kt"), "-o", str(table), "--date", "2000-01-02"]) == 0
    assert table.read_bytes() == before  # the same runs give the same file


def test_the_committed_table_is_valid():
    assert default_path().name == "learned_references.json" and default_path().exists()
    assert isinstance(load_learned_references()["settings"], dict)


def test_a_setting_without_an_oracle_is_normalised_with_the_learned_reference(cheetah, table, tmp_path):
    runs = load_runs([cheetah])
    attach(runs, load_learned_references(table))
    by_label = group(runs)[SETTING]
    refs = json.loads(table.read_text())["settings"][ENV]["balanced"]["types"]
    scores, scale = score_matrix(by_label["pearl"], None)
    assert scale == "learned"
    for seed, run in enumerate(by_label["pearl"]):
        for i, task_type in enumerate(FB):
            final = next(r["final_return"] for r in run.evals if r["iteration"] == 3 and r["task_index"] == i)
            ref = refs[task_type]
            assert scores[seed, i] == pytest.approx((final - ref["random"]) / (ref["learned"] - ref["random"]))
    ub, _ = score_matrix(by_label["known-task SAC (upper bound)"], None)
    assert ub.mean() == pytest.approx(1.0)  # the reference's own runs: 1 by construction
    text = findings(group(runs))
    pearl = next(t for t in text if t.startswith(f"{SETTING}, pearl (2 seeds)"))
    assert "normalised with the learned reference" in pearl and "oracle" not in pearl
    own = next(t for t in text if t.startswith(f"{SETTING}, known-task SAC"))
    assert "about 1 by construction" in own
    table_block, gap_text = yardstick(group(runs))
    assert {row[2] for row in table_block.rows} == {"learned reference"}
    assert all("(learned reference)" in t and "oracle-normalised" not in t for t in gap_text)
    assert all("whether the upper bound itself solves the task is not known" in t for t in gap_text)


def test_the_report_labels_the_learned_reference_everywhere_it_uses_it(cheetah, table, tmp_path):
    text = make_report([cheetah], tmp_path / "out", learned_references=table).read_text()
    lines = text.splitlines()
    final_rows = [line for line in lines if any(line.startswith(f"| {SETTING} | pearl | {t} |") for t in ("all", *FB))]
    assert len(final_rows) == 3  # all, forward, backward
    assert final_rows and all("| learned reference |" in line for line in final_rows)
    note = next(line for line in lines if line.startswith(f"{SETTING} has no scripted oracle"))
    assert "learned reference of learned.json" in note and "seeds 0, 1" in note and "built 2000-01-01" in note
    assert "It is not an oracle" in note and "about 1 by construction" in note
    for caption in ("*Mean final-episode return", "*The same curves split by task type"):
        assert "learned reference" in next(line for line in lines if line.startswith(caption))
    assert not any("oracle-normalised" in line for line in lines if SETTING in line)
    # Without the table the same runs are raw returns, and nothing claims a learned reference.
    empty = tmp_path / "empty.json"
    empty.write_text(json.dumps({"format": 1, "settings": {}}))
    raw = make_report([cheetah], tmp_path / "raw", learned_references=empty).read_text()
    assert "| learned reference |" not in raw and "normalised with the learned reference" not in raw
    assert "has no scripted oracle" not in raw and "(raw returns)" in raw and f"| {SETTING} | pearl | all | 2 |" in raw


def test_the_scripted_oracle_takes_precedence(table, tmp_path):
    data = json.loads(table.read_text())
    data["settings"]["mtbench/WheelDirGoal-v0"] = {"balanced": data["settings"][ENV]["balanced"]}
    table.write_text(json.dumps(data))
    root = tmp_path / "wdg"
    for seed in range(2):
        write_run(root, f"pearl-s{seed}", seed=seed)
    runs = load_runs([root])
    attach(runs, load_learned_references(table))
    assert all(r.learned is None for r in runs)
    assert score_matrix(runs, None)[1] == "oracle"


@pytest.mark.parametrize("content, message", [
    ("{", "is not JSON"),
    (json.dumps({"format": 2, "settings": {}}), "'format' must be 1"),
    (json.dumps({"format": 1, "settings": {ENV: {"balanced": {"types": {"forward": {"random": 0.0}},
                                                              "provenance": {}}}}}), "lacks"),
    (json.dumps({"format": 1, "settings": {ENV: {"balanced": {
        "types": {"forward": {"learned": "high", "random": 0.0}},
        "provenance": {k: [] for k in ("agent", "runs", "commits", "preset", "seeds", "date")}}}}}),
     r"\['forward'\]\['learned'\] must be a finite number"),
    (json.dumps({"format": 1, "settings": {ENV: {"balanced": {
        "types": {"forward": {"learned": -1.0, "random": 0.0}},
        "provenance": {k: [] for k in ("agent", "runs", "commits", "preset", "seeds", "date")}}}}}),
     "is not above random"),
])
def test_a_malformed_table_is_a_clear_error_naming_the_file(cheetah, tmp_path, capsys, content, message):
    bad = tmp_path / "bad-references.json"
    bad.write_text(content)
    with pytest.raises(ReportError, match=message) as error:
        load_learned_references(bad)
    assert str(bad) in str(error.value)
    assert main(["report", str(cheetah), "-o", str(tmp_path / "out"), "--learned-references", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "learned-reference file" in err and str(bad) in err


def test_a_table_missing_a_type_of_the_runs_is_an_error(cheetah, table):
    data = json.loads(table.read_text())
    del data["settings"][ENV]["balanced"]["types"]["backward"]
    table.write_text(json.dumps(data))
    with pytest.raises(ReportError, match=r"learned-reference file .*learned.json.*no task types \['backward'\]"):
        make_report([cheetah], table.parent / "out", learned_references=table)


def test_building_and_reading_references_imports_no_torch(cheetah, tmp_path):
    run_importing_none_of("from mtbench.report.references import build_learned_references, write_learned_references\n"
                          f"write_learned_references({str(tmp_path / 't.json')!r}, "
                          f"build_learned_references([{str(cheetah / 'kt')!r}]))\n")
