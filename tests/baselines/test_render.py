"""mtbench render: a smoke run's meta-test episodes replayed from its checkpoint, filmed and written."""

import json
import re

import gymnasium as gym
import pytest
import torch
from matplotlib.image import imread

from baselines import devices, known_task_sac, pearl, render, sampler
from mtbench.cli import main

ENV = "mtbench/WheelDirGoal-v0"


@pytest.fixture(scope="module")
def wheel_run(tmp_path_factory):
    """A smoke PEARL run whose two meta-test episodes are one from the prior and one from the posterior,
    keeping the first test task of each type."""
    out = tmp_path_factory.mktemp("render") / "pearl"
    assert main(["train", "pearl", "--env", ENV, "--preset", "smoke", "--out", str(out),
                 "--set", "num_exp_traj_eval=1", "--set", "keep_episodes_per_type=1"]) == 0
    return out


def video_props(path):
    imageio_ffmpeg = pytest.importorskip("imageio_ffmpeg")
    reader = imageio_ffmpeg.read_frames(str(path))
    meta = next(reader)
    return meta["size"], meta["fps"], sum(1 for _ in reader)


def test_render_writes_a_video_and_a_filmstrip_per_kept_task(wheel_run, capsys):
    assert main(["render", str(wheel_run), "--size", "64"]) == 0
    assert "videos as MP4" in capsys.readouterr().out
    index = json.loads((wheel_run / "render" / render.INDEX).read_text())
    kept = [json.loads(line) for line in (wheel_run / "episodes.jsonl").read_text().splitlines()]
    assert [t["task_index"] for t in index["tasks"]] == [x["task_index"] for x in kept if x["policy"] == "agent"]
    assert index["every"] == 1 and index["fps"] == 20 and index["format"] == "mp4"
    for task in index["tasks"]:
        assert [e["code"] for e in task["episodes"]] == ["prior", "posterior"]
        assert task["frames"] == 2 * 21  # each episode's reset and its 20 steps
        assert video_props(wheel_run / "render" / task["video"]) == ((64, 64), 20, 42)
        strip = imread(wheel_run / "render" / task["filmstrip"])
        assert strip.shape[1] > 3 * strip.shape[0]  # six frames side by side
        assert f"test task {task['task_index']} ({task['task_type']}" in task["title"]


def test_a_new_render_replaces_the_last_and_bad_arguments_are_clear_errors(wheel_run, capsys):
    assert main(["render", str(wheel_run), "--tasks", "3", "--size", "32", "--every", "6"]) == 0
    folder = wheel_run / "render"
    assert sorted(p.name for p in folder.iterdir()) == ["render.json", "test3_goal.mp4", "test3_goal_filmstrip.png"]
    # Per episode: the reset, steps 6, 12 and 18, and the last step, 20.
    # The video plays at the simulation's speed (20 steps a second, one frame every 6th): not wall-clock time.
    assert video_props(folder / "test3_goal.mp4") == ((32, 32), pytest.approx(20 / 6, abs=0.01), 10)
    capsys.readouterr()
    for argv, message in [(["--tasks", "2", "30"], rf"--tasks \[30\]: {ENV} has test tasks 0 to 29"),
                          (["--size", "63"], "--size must be an even number of pixels, at least 16, got 63"),
                          (["--every", "0"], "--every must be a positive int, got 0"),
                          (["--set", "meta_batch=2"], r"render takes only --set device=D")]:
        assert main(["render", str(wheel_run), *argv]) == 2
        err = capsys.readouterr().err
        assert re.search(message, err), err
    assert (folder / "test3_goal.mp4").exists(), "a refused render leaves the last one as it was"


def test_a_replay_is_the_evaluation_s_protocol_bit_for_bit(wheel_run):
    algo, _ = pearl.plugin.load(wheel_run)
    cfg = algo.cfg
    task = algo.dist.test_tasks[1]
    env = gym.make(ENV, reward_mode=cfg.reward_mode, render_mode="rgb_array", width=16, height=16,
                   max_episode_steps=cfg.max_path_length)
    vec = gym.make_vec(ENV, num_envs=1, reward_mode=cfg.reward_mode, max_episode_steps=cfg.max_path_length)
    try:
        algo.torch_gen = devices.generator(algo.device, 5)
        trajs, films = render.replay(algo, env, task, seed=3, every=7)
        algo.torch_gen = devices.generator(algo.device, 5)
        [(returns, success, code, _)] = sampler.evaluate(vec, algo, [task], 2, cfg.num_exp_traj_eval, seed=3,
                                                         deterministic=cfg.eval_deterministic)
    finally:
        env.close()
        vec.close()
        algo.close()
    assert [t.ret for t in trajs] == returns and trajs[-1].success == success
    assert torch.equal(trajs[-1].code, code)
    assert [[step for step, _ in shots] for shots in films] == [[0, 7, 14, 20]] * 2
    assert films[0][0][1].shape == (16, 16, 3)


def test_a_known_task_run_is_told_its_task_and_the_point_family_is_drawn(tmp_path):
    run = known_task_sac.plugin.train("mtbench/PointGoal-v0", "smoke", 0, tmp_path / "kt", {"num_iterations": "1"})
    index = known_task_sac.plugin.render(run, tmp_path / "films", [0], size=32)
    [task] = index["tasks"]
    assert [e["code"] for e in task["episodes"]] == ["told", "told"]
    assert video_props(tmp_path / "films" / task["video"]) == ((32, 32), 10, 42)
    assert not (run / "render").exists(), "-o puts the films elsewhere"
