"""The paths figure: drawn from a run folder's episodes.jsonl (hand-written here, as its schema says), left out without it."""

import json
import math
import warnings

import pytest

from mtbench.report import SkippedRun, load_runs, make_report
from mtbench.report.figures import end_distance, kept_lines, miss_notes
from tests.helpers import run_importing_none_of
from tests.report.test_report import write_run

GOAL = (1.0, 0.0)
DIRECTION = 0.5


def straight(to: tuple[float, float], steps: int = 20, fields: int = 3) -> list[list[float]]:
    """Pose rows of a body driving from the origin to ``to`` at constant speed, facing its way."""
    heading = math.atan2(to[1], to[0])
    rows = [[round(to[0] * t / steps, 3), round(to[1] * t / steps, 3), round(heading, 3)] for t in range(steps + 1)]
    return [row[:fields] for row in rows]


def episode(code, pose, success=None):
    return {"code": code, "pose": pose, "rewards": [0.5] * (len(pose) - 1), "return": 0.5 * (len(pose) - 1),
            "success": success}


def line(policy, iteration, task_index, task_type, episodes, fields=("x", "y", "heading")):
    params = {"goal": list(GOAL)} if task_type == "goal" else {"direction": DIRECTION}
    marks = {"goal": list(GOAL), "goal_radius": 0.2} if task_type == "goal" else {"direction": DIRECTION}
    return {"policy": policy, "iteration": iteration, "split": "test", "task_index": task_index, "task_type": task_type,
            "task": {"type": task_type, "params": params, "index": task_index, "split": "test",
                     "source": "wheel-dir-goal"},
            "evaluation_run": None if policy == "oracle" else 0, "marks": marks, "pose_fields": list(fields),
            "episodes": episodes}


def write_episodes(run, iterations=(3,)):
    """The oracle's episodes, then the agent's at ``iterations``: its goal task drives through the goal
    at (1, 0) and on to (3, 0), never stopping."""
    far = (3 * math.cos(DIRECTION), 3 * math.sin(DIRECTION))
    lines = [line("oracle", None, 0, "dir", [episode("told", straight(far))]),
             line("oracle", None, 1, "goal", [episode("told", straight(GOAL), True)])]
    for it in iterations:
        lines += [line("agent", it, 0, "dir", [episode("prior", straight((0.0, -0.5))), episode("posterior", straight(far))]),
                  line("agent", it, 1, "goal", [episode("prior", straight((0.0, 1.0)), False),
                                                episode("posterior", straight((3.0, 0.0)), False)])]
    (run / "episodes.jsonl").write_text("".join(json.dumps(x) + "\n" for x in lines))


@pytest.fixture
def with_paths(tmp_path):
    root = tmp_path / "runs"
    for seed in range(2):
        write_episodes(write_run(root, f"pearl-s{seed}", seed=seed), iterations=(1, 3))
        write_run(root, f"mpearl-s{seed}", algo="modular-pearl", seed=seed, anneal=True)  # made before the file existed
    return root


def test_the_paths_figure_is_drawn_embedded_and_deterministic(with_paths, tmp_path):
    a = make_report([with_paths], tmp_path / "a")
    b = make_report([with_paths], tmp_path / "b")
    name = "figures/paths_WheelDirGoal_v0_balanced.png"
    png = (tmp_path / "a" / name).read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and png == (tmp_path / "b" / name).read_bytes()
    text = a.read_text()
    assert text == b.read_text() and f"]({name})" in text
    assert "The last row is the scripted oracle on the same tasks" in text
    html = (tmp_path / "a" / "report.html").read_text()
    assert html.count("data:image/png;base64,") == 6  # the five figures every report has, and the paths


def test_a_goal_task_driven_past_its_goal_is_flagged_and_the_oracle_s_is_not(with_paths):
    run = next(r for r in load_runs([with_paths]) if r.algo == "pearl")
    agent, oracle = kept_lines(run)
    assert {x["iteration"] for x in agent} == {3}, "the last kept evaluation's lines"
    assert [x["policy"] for x in oracle] == ["oracle", "oracle"]
    goal_line = next(x for x in agent if x["task_type"] == "goal")
    assert end_distance(goal_line, goal_line["episodes"][-1]) == pytest.approx(2.0)
    assert end_distance(next(x for x in agent if x["task_type"] == "dir"), agent[0]["episodes"][-1]) is None
    assert miss_notes(agent) == [(1, "task 1: ends 2.00 from goal (tolerance 0.2)", True)]
    assert miss_notes(oracle) == [(1, "task 1: ends 0.00 from goal (tolerance 0.2)", False)]


def test_runs_without_the_file_or_with_a_corrupt_one_report_without_the_panel(with_paths, tmp_path):
    for seed in range(2):
        (with_paths / f"pearl-s{seed}" / "episodes.jsonl").write_text('{"policy": "agent"}\n{"policy"\n')
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        text = make_report([with_paths], tmp_path / "out").read_text()
    messages = [str(w.message) for w in caught if issubclass(w.category, SkippedRun)]
    assert any("pearl-s0" in m and "episodes.jsonl line 1 is corrupt" in m and "paths are left out" in m
               for m in messages), messages
    assert "paths_" not in text and "| WheelDirGoal-v0 [balanced] | pearl | all | 2 |" in text
    assert not list((tmp_path / "out" / "figures").glob("paths_*"))


def test_a_last_line_cut_short_is_dropped_and_the_rest_drawn(with_paths, tmp_path):
    path = with_paths / "pearl-s0" / "episodes.jsonl"
    path.write_text(path.read_text() + '{"policy": "agent", "iter')
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        text = make_report([with_paths], tmp_path / "out").read_text()
    assert any("cut short" in str(w.message) for w in caught)
    assert "paths_WheelDirGoal_v0_balanced.png" in text


def test_bodies_without_a_plane_get_no_panel(tmp_path):
    root = tmp_path / "runs"
    for name, fields in (("hand", ("x", "y", "z")), ("runner", ("x",))):
        run = write_run(root, name, env="mtbench/WheelDirGoal-v0", config={"variant": name})
        lines = [line("agent", 3, 0, "dir", [episode("prior", straight((1.0, 1.0), fields=len(fields)))], fields)]
        (run / "episodes.jsonl").write_text("".join(json.dumps(x) + "\n" for x in lines))
    assert "paths_" not in make_report([root], tmp_path / "out").read_text()


def test_the_report_reads_the_file_without_torch_or_the_agents(with_paths, tmp_path):
    run_importing_none_of("from mtbench.report import make_report\n"
                          f"make_report([{str(with_paths)!r}], {str(tmp_path / 'out')!r})\n", ("torch", "baselines"))
    assert list((tmp_path / "out" / "figures").glob("paths_*.png"))


def test_runs_that_kept_different_episodes_are_seeds_of_one_agent(tmp_path):
    root = tmp_path / "runs"
    write_run(root, "every", seed=0, config={"keep_episodes_every": 1, "keep_episodes_per_type": 2})
    write_run(root, "none", seed=1, config={"keep_episodes_every": 0, "keep_episodes_per_type": 0})
    assert [r.label for r in load_runs([root])] == ["pearl", "pearl"]
