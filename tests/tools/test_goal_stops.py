"""reports/tools/goal_stops.py on a smoke run of known-task SAC, and its refusal of inferring agents."""

import subprocess
import sys
from pathlib import Path

from mtbench.cli import main

_TOOL = Path(__file__).parents[2] / "reports" / "tools" / "goal_stops.py"
ENV = "mtbench/WheelGoal-v0"


def _train(algo, out):
    assert main(["train", algo, "--env", ENV, "--preset", "smoke", "--out", str(out)]) == 0


def test_goal_stops_tables_every_goal_test_task(tmp_path):
    _train("known-task-sac", tmp_path / "kt")
    result = subprocess.run([sys.executable, str(_TOOL), str(tmp_path / "kt")], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    rows = [line for line in result.stdout.splitlines() if line.startswith("| ") and "---" not in line][1:]
    assert len(rows) == 30  # WheelGoal's test tasks, every one a 'goal' task
    distance, closest, end, within = (float(x) for x in rows[-1].strip("| ").split(" | ")[:4])
    assert 0 <= closest <= end and 0.0 <= within <= 1.0 and distance <= 3.0
    assert "goal tolerance 0.2 m" in result.stdout


def test_goal_stops_refuses_an_agent_that_infers_the_task(tmp_path):
    _train("pearl", tmp_path / "pearl")
    result = subprocess.run([sys.executable, str(_TOOL), str(tmp_path / "pearl")], capture_output=True, text=True)
    assert result.returncode != 0 and "told-task agents" in result.stderr
