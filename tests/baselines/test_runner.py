"""Run folders: determinism, resume after SIGKILL, corrupt files, NaN handling, the CLI.

Every test that takes the ``algo`` fixture runs for each agent (PEARL, Modular PEARL and known-task SAC).
"""

import csv
import errno
import json
import os
import shlex
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch

import mtbench
from baselines import known_task_sac, modular_pearl, pearl, runner
from baselines.pearl import PEARL
from mtbench import episodes
from mtbench.cli import main
from tests.baselines.faulty_train import FileProxy

PLUGINS = {"pearl": pearl.plugin, "modular-pearl": modular_pearl.plugin, "known-task-sac": known_task_sac.plugin}

ENV = "mtbench/PointGoal-v0"
TIME_COLUMNS = {"time_total_s", "time_collect_s", "time_train_s", "time_eval_s"}


def rows(run_dir):
    with open(Path(run_dir) / "progress.csv", newline="") as f:
        return [{k: v for k, v in r.items() if k not in TIME_COLUMNS} for r in csv.DictReader(f)]


def evals(run_dir):
    return [json.loads(line) for line in (Path(run_dir) / "eval.jsonl").read_text().splitlines()]


def kept(run_dir):
    return [json.loads(line) for line in (Path(run_dir) / episodes.FILE).read_text().splitlines()]


@pytest.fixture(params=sorted(PLUGINS))
def algo(request):
    return request.param


def smoke(out, iterations=3, seed=0, algo="pearl", **extra):
    overrides = {"num_iterations": str(iterations), **{k: str(v) for k, v in extra.items()}}
    return PLUGINS[algo].train(ENV, "smoke", seed, out, overrides)


def test_run_folder_holds_what_design_md_says(tmp_path, algo):
    run = smoke(tmp_path / "run", iterations=2, algo=algo)
    config = json.loads((run / "config.json").read_text())
    assert {"algo", "env", "seed", "preset", "config", "versions", "git_commit"} <= set(config)
    assert config["algo"] == algo and config["env"] == ENV and config["config"]["num_iterations"] == 2
    assert config["versions"]["torch"] and config["versions"]["mujoco"] == "3.3.0"
    header = list(rows(run)[0].keys())
    for column in ["iteration", "env_steps", "grad_steps", "return_train", "return_test", "return_train_goal",
                   "return_test_goal", "normalized_test", "loss_qf"]:
        assert column in header
    assert ("loss_kl" in header) == (algo != "known-task-sac"), "only agents with an encoder have a KL"
    lines = evals(run)
    assert {"iteration", "split", "task_index", "task_type", "episode_returns", "final_return"} <= set(lines[0])
    assert len(lines[0]["episode_returns"]) == 2  # num_steps_per_eval 40 / max_path_length 20
    assert {line["split"] for line in lines} == {"train", "test"}
    assert all(0.0 <= line["success"] <= 1.0 for line in lines), "goal tasks record their success"
    state = torch.load(run / runner.CHECKPOINT, weights_only=True)
    assert state["iteration"] == 1 and state["algorithm"] == algo
    env = gym.make(ENV)
    n_train = len(env.unwrapped.task_distribution.train_tasks)
    env.close()
    tested = {line["task_index"] for line in lines if line["split"] == "test"}
    assert config["tasks"] == {"trained": f"train 0-{n_train - 1}", "evaluated_train": f"train 0-{len(tested) - 1}",
                               "evaluated_test": f"test 0-{len(tested) - 1}"}


class OneTaskPEARL(PEARL):
    """PEARL trained and evaluated on test task 1 alone (as reports/tools/one_task.py makes its diagnostics)."""

    def __init__(self, env_id, cfg, seed):
        super().__init__(env_id, cfg, seed)
        self.train_tasks = self.eval_train_tasks = self.eval_test_tasks = [self.test_tasks[1]]


def test_a_run_records_the_tasks_it_trained_and_evaluated_on_and_resume_checks_them(tmp_path):
    cfg = pearl.make_config(ENV, "smoke", {"num_iterations": "1"})
    run = runner.train(OneTaskPEARL, cfg, env_id=ENV, seed=0, preset="smoke", out=tmp_path / "one",
                       stat_names=list(pearl.STAT_NAMES), progress_bar=False)
    config = json.loads((run / "config.json").read_text())
    assert config["tasks"] == {"trained": "test 1", "evaluated_train": "test 1", "evaluated_test": "test 1"}
    assert config["config"] == json.loads((smoke(tmp_path / "normal", iterations=1) / "config.json").read_text())["config"]
    # A folder made before config.json recorded its tasks gets them when resumed ...
    del config["tasks"]
    (run / "config.json").write_text(json.dumps(config))
    runner.train(OneTaskPEARL, cfg, env_id=ENV, seed=0, preset="smoke", out=run, resume=True,
                 stat_names=list(pearl.STAT_NAMES), progress_bar=False)
    assert json.loads((run / "config.json").read_text())["tasks"]["trained"] == "test 1"
    # ... and a resume that would train other tasks than the run did is refused before it writes anything.
    before = (run / "progress.csv").read_text()
    with pytest.raises(runner.RunError, match=r"trained and evaluated on .*'test 1'.* would use .*'train 0-"):
        runner.train(PEARL, pearl.make_config(ENV, "smoke", {"num_iterations": "2"}), env_id=ENV, seed=0,
                     preset="smoke", out=run, resume=True, stat_names=list(pearl.STAT_NAMES), progress_bar=False)
    assert (run / "progress.csv").read_text() == before


def test_same_seed_same_progress(tmp_path, algo):
    a, b = smoke(tmp_path / "a", algo=algo), smoke(tmp_path / "b", algo=algo)
    assert rows(a) == rows(b)
    assert evals(a) == evals(b)
    assert rows(smoke(tmp_path / "c", seed=1, algo=algo)) != rows(a)


def test_resume_after_sigkill_gives_the_uninterrupted_progress(tmp_path, algo, capsys):
    reference = smoke(tmp_path / "reference", iterations=6, algo=algo, keep_episodes_every=1)
    out = tmp_path / "killed"
    command = [sys.executable, "-m", "mtbench.cli", "train", algo, "--env", ENV, "--preset", "smoke",
               "--seed", "0", "--out", str(out), "--set", "num_iterations=6", "--set", "keep_episodes_every=1"]
    for wait_rows in (2, 4):  # kill twice, at different points
        proc = subprocess.Popen(command if not (out / "config.json").exists() else
                                [sys.executable, "-m", "mtbench.cli", "train", "--resume", str(out)],
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        while proc.poll() is None:  # bounded by the run itself, which ends on its own
            progress = out / "progress.csv"
            if progress.exists() and len(progress.read_text().splitlines()) > wait_rows:
                break
            time.sleep(0.02)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
    capsys.readouterr()
    assert main(["train", "--resume", str(out)]) == 0
    assert capsys.readouterr().out.strip().endswith(f"run written to {out}")  # a finished resume says so
    assert rows(out) == rows(reference)
    assert evals(out) == evals(reference)
    assert kept(out) == kept(reference), "kept episodes duplicated or lost by a resume"
    assert [line["iteration"] for line in kept(out) if line["policy"] == "agent"] == sorted(list(range(6)) * 2)


def test_resume_without_a_checkpoint_starts_over(tmp_path):
    out = tmp_path / "run"
    smoke(out, iterations=2)
    plugin = pearl.plugin
    (out / runner.CHECKPOINT).unlink()
    with open(out / "progress.csv", "a") as f:
        f.write("junk,row\n")
    plugin.resume(out)
    assert [r["iteration"] for r in rows(out)] == ["0", "1"]


def test_corrupt_files_are_reported(tmp_path, algo):
    out = tmp_path / "run"
    smoke(out, iterations=2, algo=algo)
    (out / runner.CHECKPOINT).write_bytes(b"not a checkpoint")
    with pytest.raises(runner.RunError, match="corrupt or unreadable"):
        PLUGINS[algo].resume(out)
    (out / "config.json").write_text("{")
    assert main(["train", "--resume", str(out)]) == 2
    for wrong, says in (("[1, 2]", "a JSON object is expected, got list"), (
            '{"algo": "pearl", "env": "mtbench/PointGoal-v0", "seed": 0, "preset": "smoke", "config": [1]}',
            "'config' must be an object")):
        (out / "config.json").write_text(wrong)
        with pytest.raises(runner.RunError, match=says):
            runner.read_config(out)
        assert main(["eval", str(out)]) == 2 and main(["train", "--resume", str(out)]) == 2
    with pytest.raises(runner.RunError, match="already holds a run"):
        smoke(out, algo=algo)


def test_nan_loss_stops_the_run_and_keeps_the_last_good_checkpoint(tmp_path, monkeypatch, algo):
    original = PEARL.iteration

    def poisoned(self, it):
        if it == 2:
            for buffer in self.replay.buffers:
                buffer.data["rewards"][:] = np.nan
        return original(self, it)

    monkeypatch.setattr(PEARL, "iteration", poisoned)
    with pytest.raises(FloatingPointError, match="non-finite"):
        smoke(tmp_path / "run", iterations=4, algo=algo)
    state = runner.load_checkpoint(tmp_path / "run")
    assert state["iteration"] == 1
    assert all(torch.isfinite(v).all() for v in state["state"]["agent"].values())


def test_cli_train_and_eval(tmp_path, capsys, algo):
    out = tmp_path / "cli"
    assert main(["train", algo, "--env", ENV, "--preset", "smoke", "--out", str(out),
                 "--set", "num_iterations=1"]) == 0
    assert main(["eval", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "| test | goal |" in printed and (out / "eval_final.jsonl").exists()
    assert main(["train", algo, "--env", ENV, "--out", str(tmp_path / "x"), "--set", "meta_bach=2"]) == 2
    assert "unknown config field 'meta_bach'" in capsys.readouterr().err
    assert main(["train", "sac", "--env", ENV, "--out", str(tmp_path / "y")]) == 2
    assert "unknown agent 'sac'; registered agents: ['known-task-sac', 'modular-pearl', 'pearl']" in capsys.readouterr().err
    assert main(["train", algo, "--env", ENV]) == 2
    assert "needs --out" in capsys.readouterr().err


def test_evaluating_more_often_does_not_change_training(tmp_path):
    every = smoke(tmp_path / "every", iterations=3, eval_every=1)
    last = smoke(tmp_path / "last", iterations=3, eval_every=3)
    keep = [k for k in rows(every)[0] if not k.startswith(("return_", "normalized"))]
    assert [{k: r[k] for k in keep} for r in rows(every)] == [{k: r[k] for k in keep} for r in rows(last)]
    assert evals(every)[-len(evals(last)):] == evals(last)


def test_tensorboard_gets_every_numeric_column_when_installed(tmp_path, monkeypatch):
    logged = []

    class Writer:
        def add_scalar(self, key, value, step):
            logged.append((key, step))

        def flush(self):
            pass

        def close(self):
            logged.append(("closed", -1))

    monkeypatch.setattr(runner, "_tensorboard", lambda run_dir: Writer())
    smoke(tmp_path / "tb", iterations=2)
    assert ("loss_qf", 1) in logged and ("return_test", 1) in logged and logged[-1] == ("closed", -1)


def test_extending_a_finished_run_gives_the_longer_run(tmp_path, capsys, algo):
    # Modular PEARL's annealing schedule is fixed when a run is made: the longer run gets the same.
    same_schedule = {"accept_rate_decay": 3e-4 / 0.3} if algo == "modular-pearl" else {}  # 2 iterations' factor
    longer = smoke(tmp_path / "longer", iterations=3, algo=algo, **same_schedule)
    extended = smoke(tmp_path / "extended", iterations=2, algo=algo)
    assert main(["train", "--resume", str(extended), "--set", "num_iterations=3"]) == 0
    assert rows(extended) == rows(longer)
    assert evals(extended)[-len(evals(longer)):] == evals(longer)
    assert kept(extended) == kept(longer), "the old last iteration's episodes, which the longer run never kept"
    config = json.loads((extended / "config.json").read_text())
    assert config["config"]["num_iterations"] == 3 and config["extended"] == [{"from": 2, "to": 3}]
    assert main(["train", "--resume", str(extended), "--set", "num_iterations=1"]) == 2
    assert "extended, not shortened" in capsys.readouterr().err
    assert main(["train", "--resume", str(extended), "--set", "meta_batch=2"]) == 2
    assert "only --set num_iterations" in capsys.readouterr().err


MIXED = "mtbench/PointDirGoal-v0"  # two types: the kept subset must balance them


def test_kept_episodes_follow_the_documented_schema(tmp_path, algo):
    run = PLUGINS[algo].train(MIXED, "smoke", 0, tmp_path / "run", {"num_iterations": "3", "eval_every": "1"})
    lines, notes = episodes.read(run / episodes.FILE)
    assert not notes and all(set(line) == set(episodes.LINE_KEYS) for line in lines)
    agent = [line for line in lines if line["policy"] == "agent"]
    oracle = [line for line in lines if line["policy"] == "oracle"]
    # The first two test tasks of each type, at the last evaluation only; the oracle's on the same tasks, once.
    test_types = [t.type for t in gym.make(MIXED).unwrapped.task_distribution.test_tasks]
    first = sorted([i for i, t in enumerate(test_types) if t == "dir"][:2] + [i for i, t in enumerate(test_types) if t == "goal"][:2])
    assert [line["task_index"] for line in agent] == first == [line["task_index"] for line in oracle]
    assert {line["iteration"] for line in agent} == {2} and {line["evaluation_run"] for line in agent} == {0}
    assert [line["task_type"] for line in agent] == [test_types[i] for i in first]
    refs = {t["task_index"]: t for t in json.loads((run / "references.json").read_text())["tasks"]}
    curves = {r["task_index"]: r["episode_returns"] for r in evals(run) if r["iteration"] == 2 and r["split"] == "test"}
    for line in agent + oracle:
        task = mtbench.Task.from_dict(line["task"])
        assert (task.index, task.type, task.split) == (line["task_index"], line["task_type"], "test")
        assert line["pose_fields"] == ["x", "y"]
        codes = [ep["code"] for ep in line["episodes"]]
        if line["policy"] == "oracle":
            assert codes == ["told"]
            assert line["episodes"][0]["return"] == pytest.approx(refs[task.index]["oracle"], abs=1e-9)
        else:  # smoke: 2 episodes of 20 steps, the first on the prior (num_exp_traj_eval 1)
            assert codes == (["told"] * 2 if algo == "known-task-sac" else ["prior", "posterior"])
            assert [ep["return"] for ep in line["episodes"]] == pytest.approx(curves[task.index])  # num_evals 1
        for ep in line["episodes"]:
            pose = np.array(ep["pose"])
            assert pose.shape == (21, 2) and (pose[0] == 0).all(), "every episode starts at the origin"
            assert (np.hypot(*np.diff(pose, axis=0).T) <= 0.1 + 2e-3).all(), "a step moves the point 0.1 at most"
            if task.type == "goal":  # the original reward is minus the distance after the step
                goal = np.array(task.params["goal"])
                assert line["marks"] == {"goal": list(goal), "goal_radius": 0.1}
                np.testing.assert_allclose(ep["rewards"], -np.hypot(*(pose[1:] - goal).T), atol=2e-3)
                end = np.hypot(*(pose[-1] - goal))
                if abs(end - 0.1) > 2e-3:  # rounding cannot tell which side of the tolerance it ended
                    assert ep["success"] == (end <= 0.1)
            else:
                assert line["marks"] == {"direction": task.params["direction"]} and ep["success"] is None


def test_keeping_episodes_changes_no_return_and_zero_keeps_none(tmp_path, algo):
    keeping = smoke(tmp_path / "keeping", iterations=2, algo=algo, keep_episodes_every=1)
    none = smoke(tmp_path / "none", iterations=2, algo=algo, keep_episodes_per_type=0)
    assert rows(keeping) == rows(none) and evals(keeping) == evals(none)
    assert (keeping / episodes.FILE).exists() and not (none / episodes.FILE).exists()


@pytest.mark.parametrize("env_id", ["mtbench/WheelDirGoal-v0", "mtbench/PusherBlocks-v0"])
def test_a_fast_run_s_episodes_file_stays_under_a_megabyte(env_id):
    """What a fast run keeps (its last evaluation's lines and the oracle's), measured on an untrained agent:
    the file's size depends on the episodes' lengths and counts, not on what was learned."""
    cfg = pearl.make_config(env_id, "fast", {})
    algo = PEARL(env_id, cfg, 0)
    try:
        lines = [r["episodes"] for r in algo.evaluate(cfg.num_iterations - 1, keep_episodes=True) if "episodes" in r]
        tasks = episodes.kept_tasks(algo.eval_test_tasks, algo.dist.test_types, cfg.keep_episodes_per_type)
        lines += runner.oracle_episodes(env_id, cfg.reward_mode, algo.eval_test_tasks, tasks, cfg.max_path_length)
    finally:
        algo.close()
    assert len(lines) == 2 * 2 * len(algo.dist.test_types)
    assert sum(len(episodes.dumps(line)) + 1 for line in lines) < 1_000_000


def test_keeps_episodes_at_the_last_and_every_kth_evaluation():
    cfg = pearl.make_config(MIXED, "smoke", {"num_iterations": "10", "eval_every": "2", "keep_episodes_every": "2"})
    assert [it for it in range(10) if runner.keeps_episodes(cfg, it)] == [3, 7, 9]
    cfg = pearl.make_config(MIXED, "smoke", {"num_iterations": "10", "eval_every": "3"})
    assert [it for it in range(10) if runner.keeps_episodes(cfg, it)] == [9]
    cfg = pearl.make_config(MIXED, "smoke", {"keep_episodes_per_type": "0"})
    assert not any(runner.keeps_episodes(cfg, it) for it in range(cfg.num_iterations))
    with pytest.raises(ValueError, match="keep_episodes_every must be a non-negative int, got -1"):
        pearl.make_config(MIXED, "smoke", {"keep_episodes_every": "-1"})


def test_per_type_columns_follow_each_splits_own_types():
    pytest.importorskip("metaworld")
    import gymnasium as gym
    dist = gym.make("mtbench/MetaWorldML10-v0").unwrapped.task_distribution
    cols = runner._columns(runner._split_types(dist), True, [])
    assert [c for c in cols if c.startswith("return_train_")] == [f"return_train_{t}" for t in dist.train_types]
    assert [c for c in cols if c.startswith("return_test_")] == [f"return_test_{t}" for t in dist.test_types]
    records = [{"split": "train", "task_type": "reach-v3", "final_return": 2.0},
               {"split": "test", "task_type": "lever-pull-v3", "final_return": 4.0}]
    row = runner._summary(records, runner._split_types(dist), {"oracle": 8.0, "random": 0.0})
    assert row["return_train_reach-v3"] == 2.0 and row["return_test_lever-pull-v3"] == 4.0
    assert "return_train_lever-pull-v3" not in row and row["normalized_test"] == 0.5


def test_num_eval_tasks_evaluates_the_first_tasks_of_each_split():
    cfg = pearl.make_config("mtbench/PointDirGoal-v0", "smoke", {"num_eval_tasks": "4"})
    algo = PEARL("mtbench/PointDirGoal-v0", cfg, 0)
    try:
        assert algo.eval_test_tasks == algo.test_tasks[:4] and algo.eval_train_tasks == algo.train_tasks[:4]
        records = algo.evaluate(0)
        assert sorted((r["split"], r["task_index"]) for r in records) == [(s, i) for s in ("test", "train") for i in range(4)]
    finally:
        algo.close()
    with pytest.raises(ValueError, match="num_eval_tasks must be a non-negative int, got -1"):
        pearl.make_config("mtbench/PointDirGoal-v0", "smoke", {"num_eval_tasks": "-1"})


def test_config_json_records_each_machine_a_run_ran_on(tmp_path, monkeypatch):
    """The machine (CPU model, cores, native bf16, GPU) is part of what a run's numbers and speed depend
    on: recorded at the start, and again from the iteration a resume on another machine goes on from."""
    run = smoke(tmp_path / "run", iterations=2)
    path = run / "config.json"
    here = runner.devices.machine()
    assert json.loads(path.read_text())["machines"] == [{"from_iteration": 0, **here}]
    assert here["cpu"] and here["cores"] >= 1 and "gpu" not in here
    pearl.plugin.resume(run, num_iterations=3)  # the same machine: nothing added
    assert json.loads(path.read_text())["machines"] == [{"from_iteration": 0, **here}]
    other = {"cpu": "Intel(R) Xeon(R) Platinum 8481C", "cores": 2, "fast_bf16": True}
    monkeypatch.setattr(runner.devices, "machine", lambda device=None: other)
    pearl.plugin.resume(run, num_iterations=5)
    assert json.loads(path.read_text())["machines"] == [{"from_iteration": 0, **here}, {"from_iteration": 3, **other}]
    config = json.loads(path.read_text())  # a folder from before machines were recorded stays without them
    del config["machines"]
    path.write_text(json.dumps(config))
    pearl.plugin.resume(run, num_iterations=6)
    assert "machines" not in json.loads(path.read_text())
    assert [r["iteration"] for r in rows(run)] == ["0", "1", "2", "3", "4", "5"]


def test_a_run_folder_without_the_device_field_resumes_on_the_cpu(tmp_path, monkeypatch):
    """A run made before ``device`` existed (config.json without it, nor ``devices``) ran on the CPU: it
    resumes, loads and evaluates with device "cpu", not the field's default "auto" (which on a GPU
    machine would move it to CUDA with a reseeded generator), and config.json says so once rewritten."""
    run = smoke(tmp_path / "run", iterations=2)
    path = run / "config.json"
    config = json.loads(path.read_text())
    del config["config"]["device"], config["devices"]
    path.write_text(json.dumps(config, indent=2, sort_keys=True) + "\n")
    asked = []
    resolve_config = runner.devices.resolve_config

    def spy(cfg):
        asked.append(cfg.device)
        return resolve_config(cfg)

    monkeypatch.setattr(runner.devices, "resolve_config", spy)
    assert pearl.plugin.config_of(run)[1].device == "cpu"
    pearl.plugin.resume(run, num_iterations=3)
    assert asked and set(asked) == {"cpu"}, asked
    after = json.loads(path.read_text())
    assert after["config"]["device"] == "cpu" and "devices" not in after  # still the CPU it always ran on
    assert [r["iteration"] for r in rows(run)] == ["0", "1", "2"]
    asked.clear()
    algo, iteration = pearl.plugin.load(run)
    algo.close()
    pearl.plugin.evaluate(run)
    assert iteration == 2 and set(asked) == {"cpu"}, asked


def test_a_run_folder_in_use_is_refused_and_nothing_is_written(tmp_path, capsys):
    out = tmp_path / "run"
    smoke(out, iterations=1)
    before = {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()}
    with runner.locked(out):  # as a process that is training it would hold it
        assert main(["train", "--resume", str(out)]) == 2
        assert f"{out} is in use by another mtbench train (pid {os.getpid()})" in capsys.readouterr().err
        fresh = tmp_path / "fresh"
        fresh.mkdir()
        with runner.locked(fresh):
            assert main(["train", "pearl", "--env", ENV, "--preset", "smoke", "--out", str(fresh)]) == 2
        assert not (fresh / "config.json").exists()
    assert {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()} == before
    assert main(["train", "--resume", str(out), "--set", "num_iterations=2"]) == 0  # free again


def test_the_lock_goes_with_a_killed_process(tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    holder = subprocess.Popen([sys.executable, "-c", "import sys, time; from pathlib import Path; "
                               "from baselines import runner\nwith runner.locked(Path(sys.argv[1])):\n"
                               "    print('held', flush=True); time.sleep(60)", str(out)], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        with pytest.raises(runner.RunError, match="in use by another mtbench train"):
            with runner.locked(out):
                pass
    finally:
        holder.kill()
        holder.wait()
    with runner.locked(out):  # SIGKILL released it
        pass


def test_ctrl_c_says_how_to_resume_and_the_resumed_run_is_whole(tmp_path):
    reference = smoke(tmp_path / "reference", iterations=6)
    out = tmp_path / "interrupted"
    proc = subprocess.Popen([sys.executable, "-m", "mtbench.cli", "train", "pearl", "--env", ENV, "--preset", "smoke",
                             "--seed", "0", "--out", str(out), "--set", "num_iterations=6"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            # a suite started in the background inherits Ctrl-C ignored; the child must not
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    while proc.poll() is None:  # bounded by the run itself, which ends on its own
        progress = out / "progress.csv"
        if progress.exists() and len(progress.read_text().splitlines()) > 2:
            break
        time.sleep(0.02)
    proc.send_signal(signal.SIGINT)
    _, stderr = proc.communicate(timeout=120)
    if proc.returncode == 0:
        pytest.skip("the run ended before the interrupt reached it")
    assert proc.returncode == 130, stderr
    assert "Traceback" not in stderr
    assert f"mtbench train --resume {out}" in stderr
    assert main(["train", "--resume", str(out)]) == 0
    assert rows(out) == rows(reference)
    assert evals(out) == evals(reference)


def test_ctrl_c_while_a_file_is_written_waits_for_the_whole_file(tmp_path):
    path = tmp_path / "checkpoints" / "last.pt"
    # A test run started in the background by a non-interactive shell inherits Ctrl-C ignored: restore it here.
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)

    def write(f):
        f.write(b"first half, ")
        os.kill(os.getpid(), signal.SIGINT)  # as Ctrl-C would, in the middle of torch.save
        f.write(b"second half")

    try:
        with pytest.raises(KeyboardInterrupt):
            runner._atomic_write_bytes(path, write)
        assert path.read_bytes() == b"first half, second half"
        assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    finally:
        signal.signal(signal.SIGINT, previous)


# ----------------------------------------------------------------------------------------- faults
FAULTY = [sys.executable, str(Path(__file__).with_name("faulty_train.py"))]  # mtbench train with a fault hook
# Every fault comes in iteration 1 of 2 (keeping episodes at both), and is compared with this run's files.
TRAIN = ["train", "pearl", "--env", ENV, "--preset", "smoke", "--seed", "0", "--set", "num_iterations=2",
         "--set", "keep_episodes_every=1"]


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    return smoke(tmp_path_factory.mktemp("uninterrupted") / "run", iterations=2, keep_episodes_every=1)


def same_run(run_dir, reference):
    assert rows(run_dir) == rows(reference)
    assert evals(run_dir) == evals(reference)
    assert kept(run_dir) == kept(reference)


def wait_for(path, proc):
    """Poll until ``path`` exists, failing if ``proc`` ends first (a smoke run, held or not, always ends)."""
    while not path.exists():
        assert proc.poll() is None, f"the run ended (exit {proc.returncode}) before its fault came"
        time.sleep(0.02)


def files_of(run_dir):
    return {str(p.relative_to(run_dir)): p.read_bytes() for p in sorted(Path(run_dir).rglob("*")) if p.is_file()}


def whole_lines(run_dir):
    """Every line of the appended files ends with a newline and parses (no half line left)."""
    for name in ("progress.csv", "eval.jsonl", episodes.FILE):
        text = (Path(run_dir) / name).read_text()
        assert text.endswith("\n"), f"{name} ends in half a line"
        if name != "progress.csv":
            [json.loads(line) for line in text.splitlines()]
    header, *body = (Path(run_dir) / "progress.csv").read_text().splitlines()
    assert all(line.count(",") == header.count(",") for line in body)


def test_sigkill_while_the_checkpoint_is_written_keeps_the_previous_one_and_resume_completes(tmp_path, uninterrupted):
    out, flag = tmp_path / "killed", tmp_path / "stopped"
    # Stopped with 100 kB of iteration 1's checkpoint (some 600 kB) on disk, then killed.
    proc = subprocess.Popen(FAULTY + ["--stop", "last.pt.tmp:2:100000", "--flag", str(flag), "--", *TRAIN,
                                      "--out", str(out)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        wait_for(flag, proc)
    finally:
        proc.kill()
        proc.wait()
    half = out / "checkpoints" / "last.pt.tmp"
    assert half.stat().st_size >= 100000
    assert runner.load_checkpoint(out)["iteration"] == 0, "the previous checkpoint, whole"
    assert main(["train", "--resume", str(out)]) == 0
    same_run(out, uninterrupted)
    assert not half.exists(), "the half file was replaced by a whole checkpoint"


def test_a_second_train_on_a_folder_being_trained_refuses_and_changes_nothing(tmp_path, uninterrupted):
    """A real second process (``mtbench train --resume DIR``, and ``mtbench train ... --out DIR``) while the first
    trains DIR, held just before its second checkpoint: both refuse, name the first's pid, write nothing."""
    out, flag, go = tmp_path / "run", tmp_path / "held", tmp_path / "go"
    first = subprocess.Popen(FAULTY + ["--stop", "last.pt.tmp:2:0", "--flag", str(flag), "--go", str(go), "--",
                                       *TRAIN, "--out", str(out)],
                             stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        wait_for(flag, first)
        before = files_of(out)
        for args in (["train", "--resume", str(out)], [*TRAIN, "--out", str(out)]):
            second = subprocess.run([sys.executable, "-m", "mtbench.cli", *args], capture_output=True, text=True,
                                    timeout=300)
            assert second.returncode == 2, second.stderr
            assert f"{out} is in use by another mtbench train (pid {first.pid})" in second.stderr
        assert files_of(out) == before
        go.touch()
        _, stderr = first.communicate(timeout=300)
    finally:
        first.kill()
        first.wait()
    assert first.returncode == 0, stderr
    same_run(out, uninterrupted)


def _can_mount_tmpfs(where):
    if not shutil.which("unshare"):
        return False
    probe = subprocess.run(["unshare", "-rm", "sh", "-c", 'mount -t tmpfs -o size=1m tmpfs "$0"', str(where)],
                           capture_output=True)
    return probe.returncode == 0


@pytest.mark.parametrize("target, written", [("last.pt.tmp", "checkpoints/last.pt"), ("eval.jsonl", "eval.jsonl")])
def test_a_full_disk_stops_the_run_clearly_and_resume_goes_on_once_there_is_room(tmp_path, target, written,
                                                                                   uninterrupted):
    """A real full disk: the run folder on a 16 MB tmpfs mounted in a user and mount namespace (``unshare -rm``;
    skipped where that is not allowed: the next test injects the error instead). Just before the runner opens
    ``target`` in iteration 1 (of 2), a filler file takes every free byte; the run stops with an error naming
    the file and the disk's reason, the folder keeps iteration 0's checkpoint and no half line or temporary
    file, and once the filler is gone ``--resume`` gives the uninterrupted run. (Each iteration's eval lines
    and checkpoint are more than a page, so their write cannot fit in the room a file's last page has left.)"""
    disk = tmp_path / "disk"
    disk.mkdir()
    if not _can_mount_tmpfs(disk):
        pytest.skip("this machine does not allow mounting a tmpfs in a user namespace")
    out = tmp_path / "out"
    out.mkdir()
    run = disk / "run"
    faulty = shlex.join(FAULTY + ["--fill", f"{target}:2", "--filler", str(disk / "filler"), "--then-resume", str(out),
                                  "--", *TRAIN, "--out", str(run)])
    script = f"mount -t tmpfs -o size=16m tmpfs {shlex.quote(str(disk))} && {faulty} 2> {shlex.quote(str(out / 'stderr'))}"
    subprocess.run(["unshare", "-rm", "sh", "-c", script], check=True, timeout=600)
    stderr = (out / "stderr").read_text()
    assert (out / "rc").read_text().strip() == "2", stderr
    assert f"cannot write {run / written}: no space left on device" in stderr
    assert f"mtbench train --resume {run}" in stderr and "Traceback" not in stderr
    after = out / "after"
    assert runner.load_checkpoint(after)["iteration"] == 0
    assert not (after / "checkpoints" / "last.pt.tmp").exists()
    whole_lines(after)
    assert (out / "resume-rc").read_text().strip() == "0", stderr
    same_run(out / "final", uninterrupted)


@pytest.mark.parametrize("name", ["progress.csv", "eval.jsonl", episodes.FILE])
def test_an_append_that_meets_a_full_disk_leaves_no_half_line(tmp_path, monkeypatch, name, uninterrupted):
    """An injected full disk (runner's open wrapped): iteration 1's write of ``name`` stores half its bytes and
    then fails with ENOSPC, as a write to a full disk does. The error names the file, no half line is left,
    and the run resumes to the uninterrupted one once writes work again."""
    opened = []

    class HalfThenFull(FileProxy):
        def __init__(self, f):
            super().__init__(f)
            self._failed = False

        def write(self, data):
            if self._failed:
                raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
            self._failed = True
            return self._f.write(data[:len(data) // 2])

    def full_disk_open(file, *args, **kwargs):
        f = open(file, *args, **kwargs)
        opened.append(Path(file).name)
        return HalfThenFull(f) if opened.count(name) == 2 and Path(file).name == name else f

    monkeypatch.setattr(runner, "open", full_disk_open, raising=False)
    out = tmp_path / "run"
    with pytest.raises(runner.RunError, match=f"cannot write {out / name}: no space left on device"):
        smoke(out, iterations=2, keep_episodes_every=1)
    monkeypatch.undo()
    whole_lines(out)
    assert runner.load_checkpoint(out)["iteration"] == 0
    assert main(["train", "--resume", str(out)]) == 0
    same_run(out, uninterrupted)
