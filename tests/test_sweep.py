"""mtbench sweep: grids of ordinary run folders, idempotent, resumable, with clear spec errors."""

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from baselines import pearl, runner
from mtbench.cli import main, registered_agents
from mtbench.sweep import SweepError, load_spec, run_state, sweep

TIME_COLUMNS = {"time_total_s", "time_collect_s", "time_train_s", "time_eval_s"}
SPEC = """
algos = ["pearl"]
envs = ["mtbench/PointGoal-v0"]
presets = ["smoke"]
seeds = [0, 1]
threads = 1
[set]
num_iterations = {iterations}
[grid]
kl_lambda = [0.1, 1.0]
"""


def rows(run_dir):
    with open(run_dir / "progress.csv", newline="") as f:
        return [{k: v for k, v in r.items() if k not in TIME_COLUMNS} for r in csv.DictReader(f)]


@pytest.fixture
def spec(tmp_path):
    def write(iterations=2, text=SPEC):
        path = tmp_path / "spec.toml"
        path.write_text(text.format(iterations=iterations))
        return path
    return write


def test_a_sweep_gives_the_runs_train_would_give(spec, tmp_path, capsys):
    assert main(["sweep", str(spec()), "-o", str(tmp_path / "sw")]) == 0
    assert "4 runs" in capsys.readouterr().out
    index = json.loads((tmp_path / "sw" / "sweep.json").read_text())
    names = sorted(r["name"] for r in index["runs"])
    assert names == [f"pearl-PointGoal-smoke-kl_lambda={kl}-s{s}" for kl in ("0.1", "1.0") for s in (0, 1)]
    assert {r["status"] for r in index["runs"]} == {"finished"}
    for kl, seed in (("0.1", 0), ("1.0", 1)):
        direct = pearl.plugin.train("mtbench/PointGoal-v0", "smoke", seed, tmp_path / f"direct-{kl}-{seed}",
                                    {"num_iterations": "2", "kl_lambda": kl, "num_threads": "1"})
        assert rows(tmp_path / "sw" / f"pearl-PointGoal-smoke-kl_lambda={kl}-s{seed}") == rows(direct)
    assert main(["report", str(tmp_path / "sw"), "-o", str(tmp_path / "report")]) == 0


def test_killed_sweep_completes_without_redoing_finished_runs(spec, tmp_path):
    path, out = spec(iterations=3), tmp_path / "sw"
    proc = subprocess.Popen([sys.executable, "-m", "mtbench.cli", "sweep", str(path), "-o", str(out), "--workers", "1"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    first = out / "pearl-PointGoal-smoke-kl_lambda=0.1-s0" / "checkpoints" / "last.pt"
    second = out / "pearl-PointGoal-smoke-kl_lambda=0.1-s1" / "progress.csv"
    while not second.exists():  # bounded by the sweep itself, which ends on its own
        assert proc.poll() is None, "the sweep ended before its second run wrote progress"
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)  # the sweep and its running train
    proc.wait()
    assert first.exists()
    finished_at = (first.parent.parent / "progress.csv").stat().st_mtime_ns
    runs = sweep(path, out, progress=False)
    assert [r.status for r in runs] == ["finished"] * 4
    assert (first.parent.parent / "progress.csv").stat().st_mtime_ns == finished_at, "a finished run was redone"
    assert [int(r["iteration"]) for r in rows(second.parent)] == [0, 1, 2]


def test_failed_runs_are_reported_and_retried_only_when_asked(spec, tmp_path, capsys):
    path, out = spec(), tmp_path / "sw"
    broken = out / "pearl-PointGoal-smoke-kl_lambda=1.0-s1"
    broken.mkdir(parents=True)
    (broken / "config.json").write_text("{")  # resuming it fails
    assert main(["sweep", str(path), "-o", str(out)]) == 1
    err = capsys.readouterr().err
    assert "failed: pearl-PointGoal-smoke-kl_lambda=1.0-s1" in err and "--retry-failed" in err
    (broken / "config.json").unlink()  # fixed by hand
    runs = sweep(path, out, progress=False)
    assert [r.status for r in runs].count("failed") == 1, "not retried without --retry-failed"
    runs = sweep(path, out, retry_failed=True, progress=False)
    assert [r.status for r in runs] == ["finished"] * 4


def test_per_algorithm_fields_reach_only_that_algorithms_runs(tmp_path):
    path = tmp_path / "spec.toml"
    path.write_text('algos = ["pearl", "modular-pearl"]\nenvs = ["mtbench/PointGoal-v0"]\nseeds = [0]\n'
                    '[set]\nkl_lambda = 0.5\n[set.modular-pearl]\nlatent = false\n')
    from baselines import modular_pearl
    runs = load_spec(path, {"pearl": pearl.plugin, "modular-pearl": modular_pearl.plugin})
    assert [(r.name, r.overrides) for r in runs] == [
        ("pearl-PointGoal-fast-s0", {"kl_lambda": "0.5", "num_threads": "1"}),
        ("modular-pearl-PointGoal-fast-latent=false-s0", {"kl_lambda": "0.5", "latent": "false", "num_threads": "1"})]
    path.write_text('algos = ["pearl"]\nenvs = ["mtbench/PointGoal-v0"]\nseeds = [0]\n[set.modular-pearl]\nlatent = false\n')
    with pytest.raises(SweepError, match=r"\[set.modular-pearl\] names no algorithm of 'algos' \['pearl'\]"):
        load_spec(path, {"pearl": pearl.plugin, "modular-pearl": modular_pearl.plugin})


@pytest.mark.parametrize("text, message", [
    ('algos = ["pearl"]\nenvs = ["mtbench/PointGoal-v0"]\nseeds = [0]\nseed = 1\n', r"unknown key\(s\) \['seed'\]"),
    ('algos = ["sac"]\nenvs = ["mtbench/PointGoal-v0"]\nseeds = [0]\n', r"unknown algorithm 'sac'.*registered agents"),
    ('algos = ["pearl"]\nenvs = ["mtbench/Nope-v0"]\nseeds = [0]\n', r"unknown mtbench id 'mtbench/Nope-v0'"),
    ('algos = ["pearl"]\nenvs = ["mtbench/PointGoal-v0"]\nseeds = [0]\n[grid]\nkl_lamda = [0.1]\n',
     r"unknown config field 'kl_lamda'"),
    ('algos = ["pearl"]\nenvs = ["mtbench/PointGoal-v0"]\nseeds = [0]\n[set]\nmeta_batch = "four"\n',
     r"--set meta_batch=four: expected int"),
    ('algos = ["pearl"]\nenvs = ["mtbench/PointGoal-v0"]\nseeds = ["zero"]\n', r"'seeds' holds 'zero'; expected int"),
    ('algos = ["pearl"]\nenvs = ["mtbench/PointGoal-v0"]\n', r"the spec needs 'seeds'"),
    ('algos = ["pearl"\n', r"is not valid TOML"),
])
def test_bad_specs_get_clear_errors(tmp_path, text, message, capsys):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(SweepError, match=message):
        load_spec(path, {"pearl": pearl.plugin})
    assert main(["sweep", str(path), "-o", str(tmp_path / "out")]) == 2
    assert "mtbench: error:" in capsys.readouterr().err


def test_the_ray_engine_gives_the_same_run_folders(spec, tmp_path):
    pytest.importorskip("ray")
    out = tmp_path / "sw"
    runs = sweep(spec(), out, engine="ray", workers=2, progress=False)
    assert [r.status for r in runs] == ["finished"] * 4
    for run in runs:
        direct = pearl.plugin.train("mtbench/PointGoal-v0", "smoke", run.seed, tmp_path / f"direct-{run.name}",
                                    dict(run.overrides))
        assert rows(out / run.name) == rows(direct)
    again = sweep(spec(), out, engine="ray", workers=2, progress=False)  # nothing left to do
    assert [r.status for r in again] == ["finished"] * 4


ONE_SEED = """
algos = ["pearl"]
envs = ["mtbench/PointGoal-v0"]
presets = ["smoke"]
seeds = {seeds}
threads = 1
[set]
num_iterations = {{iterations}}
"""


def test_a_run_killed_between_its_last_row_and_its_last_checkpoint_is_resumed_not_counted(spec, tmp_path,
                                                                                          monkeypatch):
    """The window a sweep killed late in a run leaves: every row written, the last checkpoint not. The folder
    looks finished, so the sweep does not take its word for it: it resumes the run, which redoes that last
    iteration once, and only then counts it finished."""
    path, out = spec(iterations=2, text=ONE_SEED.format(seeds="[0]")), tmp_path / "sw"
    (run,) = load_spec(path, {"pearl": pearl.plugin})

    class Killed(Exception):
        pass

    def killed_at_the_last(run_dir, state):
        if state["iteration"] == 1:
            raise Killed  # where a SIGKILL of the sweep would have stopped it
        save_checkpoint(run_dir, state)

    save_checkpoint = runner.save_checkpoint
    monkeypatch.setattr(runner, "save_checkpoint", killed_at_the_last)
    with pytest.raises(Killed):
        pearl.plugin.train(run.env, run.preset, run.seed, out / run.name, run.overrides)
    monkeypatch.undo()
    assert run_state(out / run.name) == "finished", "it looks finished"
    assert runner.load_checkpoint(out / run.name)["iteration"] == 0
    (done,) = sweep(path, out, progress=False)
    assert done.status == "finished"
    assert runner.load_checkpoint(out / run.name)["iteration"] == 1
    assert [int(r["iteration"]) for r in rows(out / run.name)] == [0, 1]
    assert json.loads((out / "sweep.json").read_text())["runs"][0]["status"] == "finished"


def test_a_second_sweep_on_a_folder_in_use_refuses_and_every_run_is_trained_once(spec, tmp_path):
    path, out = spec(iterations=2, text=ONE_SEED.format(seeds="[0, 1]")), tmp_path / "sw"
    first = subprocess.Popen([sys.executable, "-m", "mtbench.cli", "sweep", str(path), "-o", str(out), "--workers", "1"],
                             stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    while not (out / "pearl-PointGoal-smoke-s0" / "progress.csv").exists():  # the sweep ends on its own
        assert first.poll() is None, "the first sweep ended before its first run"
        time.sleep(0.02)
    second = subprocess.run([sys.executable, "-m", "mtbench.cli", "sweep", str(path), "-o", str(out)],
                            capture_output=True, text=True, timeout=300)
    if second.returncode != 2 and first.poll() is not None:
        pytest.skip("the first sweep ended before the second one started")
    assert second.returncode == 2, second.stderr
    assert f"{out} is in use by another mtbench sweep (pid {first.pid})" in second.stderr
    _, stderr = first.communicate(timeout=300)
    assert first.returncode == 0, stderr
    index = json.loads((out / "sweep.json").read_text())
    assert [r["status"] for r in index["runs"]] == ["finished", "finished"]
    for name in ("pearl-PointGoal-smoke-s0", "pearl-PointGoal-smoke-s1"):
        assert [int(r["iteration"]) for r in rows(out / name)] == [0, 1]
    assert sweep(path, out, progress=False)[0].status == "finished", "the lock went with the first sweep"


SPECS = sorted((Path(__file__).parents[1] / "sweeps").glob("*.toml"))


@pytest.mark.parametrize("path", SPECS, ids=[p.stem for p in SPECS])
def test_every_committed_spec_loads_with_the_registered_agents(path):
    """A renamed config field or id fails here, not hours into a sweep on a GPU."""
    assert load_spec(path, registered_agents())


def test_the_yardstick_specs_are_the_comparison_at_the_long_budget():
    """Issue 17's comparison: the bound, PEARL and Modular PEARL (no z on HalfCheetah), 3 seeds, at `long`."""
    agents = registered_agents()
    runs = [r for p in SPECS if p.stem.startswith("yardstick-long-") and not p.stem.startswith("yardstick-long-pearl-belief")
            for r in load_spec(p, agents)]
    cells = {(r.algo, r.env, r.overrides.get("reward_mode"), r.overrides.get("latent")) for r in runs}
    wheel = [("mtbench/WheelDir-v0", None), ("mtbench/WheelGoal-v0", None), ("mtbench/WheelDirGoal-v0", "balanced")]
    cheetah = "mtbench/HalfCheetahForwardBackward-v0"
    assert cells == ({(a, env, mode, None) for a in ("known-task-sac", "pearl", "modular-pearl") for env, mode in wheel}
                     | {("known-task-sac", cheetah, None, None), ("pearl", cheetah, None, None),
                        ("modular-pearl", cheetah, None, "false")})
    assert len(runs) == 3 * len(cells) and {r.seed for r in runs} == {0, 1, 2}
    for r in runs:
        cfg = agents[r.algo].make_config(r.env, r.preset, r.overrides)
        assert (r.preset, cfg.num_iterations, cfg.num_train_steps_per_itr) == ("long", 360, 500), r.name
