"""Films of a run's meta-test episodes: what ``mtbench render`` replays and writes.

From the run's last checkpoint, on a few test tasks (default: those ``episodes.jsonl`` keeps,
:func:`mtbench.episodes.kept_tasks`, or the first of each test type where the run keeps none), one
adaptation run of the protocol evaluation uses (:func:`baselines.sampler.evaluate`):
``num_steps_per_eval // max_path_length`` episodes, the first ``num_exp_traj_eval`` with codes from
the prior, then codes from the posterior given the task's own earlier episodes
(:func:`baselines.sampler.adapted_codes`); a told-task agent (known-task SAC) keeps its task's code
throughout. It steps one env made with ``render_mode="rgb_array"`` instead of the vector env,
because the vector env's autoreset replaces an episode's last state before anyone could film it;
a test checks that its returns are the vector env's, bit for bit, given the same seeds. A frame is
taken at each reset, after every ``every``-th step and after each episode's last step.

Randomness: the reset seed and the agent's generator come from (run seed, checkpoint iteration,
task index), so a task's film is the same whichever other tasks are filmed. They are not the
evaluation's own draws: a film is another sample of the same protocol, and its returns are not
``episodes.jsonl``'s.

Written into the output folder (default ``RUN_DIR/render``, which ``mtbench report`` shows), per
task ``test<index>_<type>``: the video (``.mp4``, or ``.gif`` without ffmpeg: :mod:`mtbench.film`)
and ``_filmstrip.png`` (up to ``FILMSTRIP_FRAMES`` frames spread over the last episode, each with
its step). ``render.json`` indexes them: ``iteration`` (the checkpoint's), ``every``, ``fps``,
``size``, ``format`` ("mp4" or "gif") and ``tasks``, one entry per task with ``task_index``,
``task_type``, ``task`` (``Task.to_dict()``), ``title`` (the filmstrip's), ``video`` and
``filmstrip`` (file names in the folder), ``frames`` (the video's), ``episodes`` (per episode its
``code`` source, ``steps``, ``return`` and ``success``) and ``seconds`` (the task's replay and
writing). A new render replaces the files the previous index names, and nothing else.
"""

from __future__ import annotations

import json
import math
import re
import time
from collections.abc import Sequence
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch

from baselines import devices, pearl, sampler
from mtbench import episodes, film
from mtbench.task import Task

INDEX = "render.json"
FILMSTRIP_FRAMES = 6
MAX_FRAMES = 300  # per task when ``every`` is not given: a 600-step fast adaptation run films every 2nd step
RENDER_KEY = 12  # the spawn key of a film's seeds (the agents use 7 to 11)


def chosen_tasks(algo, indices: Sequence[int] | None) -> list[Task]:
    """The test tasks of ``indices`` (test task indices), or by default the kept tasks (see the module docstring)."""
    tests = algo.dist.test_tasks
    if indices is None:
        return episodes.kept_tasks(algo.eval_test_tasks, algo.dist.test_types, algo.cfg.keep_episodes_per_type or 1)
    bad = [i for i in indices if not 0 <= i < len(tests)]
    if bad:
        raise ValueError(f"--tasks {bad}: {algo.env_id} has test tasks 0 to {len(tests) - 1}")
    return [tests[i] for i in dict.fromkeys(indices)]


def default_every(cfg) -> int:
    """Film every k-th step, k the smallest that keeps an adaptation run within ``MAX_FRAMES`` frames."""
    steps = (cfg.num_steps_per_eval // cfg.max_path_length) * cfg.max_path_length
    return max(1, math.ceil(steps / MAX_FRAMES))


Shots = list[tuple[int, np.ndarray]]  # (step, frame) pairs of one episode


def replay(algo, env, task: Task, seed: int, every: int) -> tuple[list[sampler.Trajectory], list[Shots]]:
    """One adaptation run of the meta-test protocol on ``task`` in ``env`` (made with a render mode), filmed:
    its episodes' trajectories and, per episode, (step, frame) pairs."""
    cfg = algo.cfg
    num_episodes = cfg.num_steps_per_eval // cfg.max_path_length
    told = getattr(algo, "told_task", False)
    codes = algo.task_codes([task]) if told else algo.prior_codes(1)
    source = "told" if told else "prior"
    trajs, films = [], []
    obs, _ = env.reset(seed=seed, options={"task": task})
    for episode in range(num_episodes):
        if episode:
            obs, _ = env.reset()
        traj, shots = sampler.Trajectory(code=codes[0].clone(), source=source), [(0, env.render())]
        done = False
        while not done:
            action = algo.act(obs[None], codes, cfg.eval_deterministic)[0]
            next_obs, reward, terminated, truncated, info = env.step(action)
            traj.add(obs, action, reward, next_obs, float(terminated))
            done = terminated or truncated
            if done and "success" in info:
                traj.success = bool(info["success"])
            if len(traj) % every == 0 or done:
                shots.append((len(traj), env.render()))
            obs = next_obs
        trajs.append(traj)
        films.append(shots)
        if not told and episode + 1 < num_episodes:
            codes, (source,) = sampler.adapted_codes(algo, [trajs], codes, cfg.num_exp_traj_eval)
    return trajs, films


def _seeds(run_seed: int, iteration: int, task: Task) -> tuple[int, int]:
    """(reset seed, agent generator seed) of a task's film."""
    state = np.random.SeedSequence(run_seed, spawn_key=(RENDER_KEY, iteration, task.index)).generate_state(2)
    return int(state[0]), int(state[1])


def describe(task: Task, marks: dict) -> str:
    """What the task asks, for a title: what it points at (``task_marks()``), else its parameters."""
    shown = {k: v for k, v in marks.items() if k != "goal_radius"} or dict(task.params)

    def fmt(value) -> str:
        if isinstance(value, (list, tuple)):
            return "(" + ", ".join(fmt(v) for v in value) + ")"
        return f"{value:.2f}" if isinstance(value, float) else str(value)
    return ", ".join(f"{k.replace('_', ' ')} {fmt(v)}{' rad' if k == 'direction' else ''}" for k, v in shown.items())


def _clear(out: Path) -> None:
    """Remove the files a previous render's index names (and the index), nothing else."""
    index = out / INDEX
    if not index.exists():
        return
    try:
        previous = json.loads(index.read_text())["tasks"]
    except (ValueError, KeyError, TypeError):
        previous = []  # a corrupt index: it is replaced, and the files it may have named stay
    for entry in previous:
        for key in ("video", "filmstrip"):
            name = entry.get(key) if isinstance(entry, dict) else None
            if isinstance(name, str) and Path(name).name == name:  # a bare file name inside ``out``
                (out / name).unlink(missing_ok=True)
    index.unlink()


def fps_of(env, every: int) -> float:
    """The video's frame rate: real time, the env's ``render_fps`` over the steps between frames."""
    return env.unwrapped.metadata["render_fps"] / every


def film_task(algo, env, task: Task, iteration: int, every: int, out: Path) -> dict:
    """Replay ``task`` (seeded from the run seed, ``iteration`` and the task), write its video and filmstrip
    into ``out``, and return its entry of the index."""
    t0 = time.perf_counter()
    reset_seed, gen_seed = _seeds(algo.seed, iteration, task)
    algo.torch_gen = devices.generator(algo.device, gen_seed)
    trajs, films = replay(algo, env, task, reset_seed, every)
    name = f"test{task.index}_" + re.sub(r"[^A-Za-z0-9]+", "-", task.type)
    video = film.write_video([frame for shots in films for _, frame in shots], out / name, fps_of(env, every))
    last, final = films[-1], trajs[-1]
    picks = sorted(set(np.linspace(0, len(last) - 1, min(FILMSTRIP_FRAMES, len(last))).round().astype(int)))
    outcome = "" if final.success is None else (", success" if final.success else ", no success")
    title = (f"{algo.env_id.removeprefix('mtbench/')} test task {task.index} ({task.type}: "
             f"{describe(task, env.unwrapped.task_marks())}), {algo.name} at iteration {iteration}: "
             f"episode {len(trajs)} of {len(trajs)} ({final.source} code), return {final.ret:.1f}{outcome}")
    strip = film.filmstrip([last[i][1] for i in picks], [f"step {last[i][0]}" for i in picks],
                           out / f"{name}_filmstrip.png", title)
    return {"task_index": task.index, "task_type": task.type, "task": task.to_dict(), "title": title,
            "video": video.name, "filmstrip": strip.name, "frames": sum(len(shots) for shots in films),
            "episodes": [{"code": t.source, "steps": len(t), "return": t.ret, "success": t.success} for t in trajs],
            "seconds": round(time.perf_counter() - t0, 2)}


def render_run(plugin, run_dir: str | Path, out: str | Path | None = None, tasks: Sequence[int] | None = None, *,
               every: int | None = None, size: int = 240, device: str | None = None) -> dict:
    """Film the run's last checkpoint on ``tasks`` (test task indices) into ``out`` (default RUN_DIR/render);
    returns the index written to ``out/render.json``."""
    if isinstance(size, bool) or not isinstance(size, int) or size < 16 or size % 2:
        raise ValueError(f"--size must be an even number of pixels, at least 16, got {size!r}")
    if every is not None and (isinstance(every, bool) or not isinstance(every, int) or every < 1):
        raise ValueError(f"--every must be a positive int, got {every!r}")
    run_dir = Path(run_dir)
    algo, iteration = plugin.load(run_dir, device=device)
    try:
        cfg = algo.cfg
        chosen = chosen_tasks(algo, tasks)
        every = every or default_every(cfg)
        env = gym.make(algo.env_id, **pearl.env_options(cfg), render_mode="rgb_array",
                       max_episode_steps=cfg.max_path_length, width=size, height=size)
        index = {"iteration": iteration, "every": every, "fps": fps_of(env, every), "size": size,
                 "format": film.video_format()}
        out = run_dir / "render" if out is None else Path(out)
        out.mkdir(parents=True, exist_ok=True)
        _clear(out)
        threads = torch.get_num_threads()
        torch.set_num_threads(1)  # acting one env: a thread is fastest, and leaves the machine's other cores alone
        try:
            index["tasks"] = [film_task(algo, env, task, iteration, every, out) for task in chosen]
        finally:
            torch.set_num_threads(threads)
            env.close()
    finally:
        algo.close()
    (out / INDEX).write_text(json.dumps(index, indent=2, sort_keys=True) + "\n")
    return index
