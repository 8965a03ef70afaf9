"""The short soak: ``benchmarks/soak.py``'s functions on a few ids, few steps and short make-and-close loops, held
to the script's thresholds (its docstring says why). The full soak is the script (``benchmarks/README.md``, Soak).

Each soak runs in a fresh Python process, as the script does, not in pytest's: RSS after ``malloc_trim(0)`` of a
process that has already run most of the suite can move by several MB with nothing leaked (CI once read 13.3 MB
on ``mtbench/MetaWorldReachPush-v0``; ten fresh runs of the same soak moved by 0.1 MB at most), and the test is of
the env's memory, not of the heap the rest of the suite left behind."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from benchmarks import soak

pytestmark = pytest.mark.soak

ROOT = Path(__file__).resolve().parents[1]
# imports the families first, as the script does: a thread that a family's package starts at import is not an id's
_CHILD = """import json, sys
from benchmarks import soak
soak._import_families()
{prelude}
name, args, kwargs = json.loads(sys.argv[1])
print(json.dumps(getattr(soak, name)(*args, **kwargs)))"""


def in_fresh_process(tmp_path, name: str, *args, prelude: str = "", **kwargs):
    """``soak.<name>(*args, **kwargs)`` in a new interpreter (cwd ``tmp_path``, for MuJoCo's log), after the
    statements ``prelude``; its JSON result."""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")]))}
    child = _CHILD.format(prelude=prelude)
    done = subprocess.run([sys.executable, "-c", child, json.dumps([name, args, kwargs])], cwd=tmp_path, env=env,
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, f"soak.{name} failed in its process:\n{done.stderr[-4000:]}"
    return json.loads(done.stdout.splitlines()[-1])


IDS = ["mtbench/PointDirGoal-v0", "mtbench/WheelDirGoal-v0", "mtbench/AntGoal-v0", "mtbench/PusherBlocks-v0",
       "mtbench/DMCHopper-v0", "mtbench/MetaWorldReachPush-v0"]


@pytest.mark.parametrize("env_id", IDS)
def test_an_id_soaked_stays_flat_and_finite(env_id, tmp_path):
    steps = 480 if env_id.startswith(("mtbench/DMC", "mtbench/MetaWorld")) else 3200
    result = in_fresh_process(tmp_path, "soak_id", env_id, steps, tasks_per_split=4)
    assert result["steps"] >= steps and result["episodes"] >= 10 and result["task_switches"] >= 20
    assert soak.problems(result) == []


def test_making_and_closing_stays_flat(tmp_path):
    # dm-control renders through the MuJoCo base's renderer code (released_renderer); the script covers it
    render_ids = ["mtbench/WheelGoal-v0", "mtbench/MetaWorldReachPush-v0"]
    results = in_fresh_process(tmp_path, "make_close_loops", times=4, render_ids=render_ids, warmup=2,
                               prelude=f"soak.first_frames({render_ids!r})")
    assert len(results) == 6 and all(r["times"] == 4 for r in results)
    assert [p for r in results for p in soak.problems(r)] == []


def test_the_fresh_process_finds_a_leak(tmp_path):
    """The child really measures: an env that keeps 16 KB a step fails the threshold (8 MB) it passes without."""
    leak = """import numpy as np
from mtbench.task_env import TaskEnv
kept, step = [], TaskEnv.step
def leaky_step(self, action):
    kept.append(np.ones(2048))
    return step(self, action)
TaskEnv.step = leaky_step"""
    result = in_fresh_process(tmp_path, "soak_id", "mtbench/PointDirGoal-v0", 3200, tasks_per_split=4, prelude=leak)
    assert [p for p in soak.problems(result) if "RSS grew" in p], result["end"]["rss_mb"] - result["warmed"]["rss_mb"]


def test_actions_are_of_their_kind():
    import numpy as np
    rng = np.random.default_rng(0)
    low, high = np.full((50, 3), -1.0), np.full((50, 3), 2.0)
    assert set(np.unique(soak.actions("huge", rng, low, high))) == {-1e6, 1e6}
    assert set(np.unique(soak.actions("bounds", rng, low, high))) == {-1.0, 2.0}
    mixed = soak.actions("mixed", rng, low, high)
    assert mixed.dtype == np.float32 and {-1e6, 1e6, -1.0, 2.0, 0.0} <= set(np.unique(mixed).tolist())
    random = soak.actions("random", rng, low, high)
    assert np.all((random >= -1.0) & (random <= 2.0))
