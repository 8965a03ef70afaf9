import subprocess
import sys

import mtbench
from mtbench.cli import main


def test_list_prints_every_id_with_its_types(capsys):
    assert main(["list"]) == 0
    out = capsys.readouterr().out
    for info in mtbench.list_envs():
        line = next(line for line in out.splitlines() if line.startswith(info.id + " "))
        types = ",".join(info.types) if len(info.types) <= 6 else f"{len(info.types)} types: {info.types[0]},"
        assert types in line and str(info.obs_dim) in line


def test_list_one_family(capsys):
    assert main(["list", "--family", "point"]) == 0
    out = capsys.readouterr().out
    assert "mtbench/PointDir-v0" in out and "Wheel" not in out


def test_demo_prints_oracle_and_random_returns_per_type(capsys):
    assert main(["demo", "--env", "mtbench/PointDirGoal-v0", "--reward-mode", "balanced", "--tasks", "1"]) == 0
    out = capsys.readouterr().out
    rows = [line for line in out.splitlines() if line.startswith("| mtbench/PointDirGoal-v0")]
    assert {tuple(c.strip() for c in r.split("|")[3:5]) for r in rows} == {
        ("train", "dir"), ("train", "goal"), ("test", "dir"), ("test", "goal")}
    assert "mtbench/WheelDirGoal-v0" in out  # the id list comes first


def test_bad_arguments_get_a_clear_error(capsys):
    assert main(["demo", "--env", "mtbench/Nope-v0"]) == 2
    err = capsys.readouterr().err
    assert "unknown mtbench id 'mtbench/Nope-v0'" in err and "mtbench/WheelDirGoal-v0" in err
    assert main(["list", "--family", "humanoid"]) == 2
    assert "family 'humanoid' is not one of" in capsys.readouterr().err


def test_the_console_script_is_installed():
    out = subprocess.run([sys.executable, "-m", "mtbench.cli", "list"], capture_output=True, text=True, check=True)
    assert "mtbench/WheelDirGoal-v0" in out.stdout
    script = subprocess.run(["mtbench", "list"], capture_output=True, text=True,
                            env={"PATH": sys.executable.rsplit("/", 1)[0]})
    assert script.returncode == 0 and "mtbench/PointGoal-v0" in script.stdout
