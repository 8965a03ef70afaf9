"""Soak: every registered id stepped for a long time, single and vector, under random and extreme actions.

Run: ``python benchmarks/soak.py [--steps-per-id N] [--ids ID ...]`` (the figures of
``benchmarks/README.md``, section "Soak"); ``tests/test_soak.py`` runs the same functions on a few
ids with few steps in the default suite.

Per id, a single env (``gym.make``) and a vector env of 16 sub-envs (``gym.make_vec``) are stepped
for ``steps`` env steps in all (half each; a vector step counts 16), with four kinds of action:
uniform random, huge (±1e6, clipped by the env), exactly at the bounds, and mixed (each entry one of
±1e6, a bound, the float just outside a bound, 0, -0.0 or random, passed as float32). Tasks change
all the time: the single env resets to the next task of a cycle through train, test and sampled
tasks after episodes of random length (every fourth runs to its natural end, TimeLimit included) and
switches task mid-episode with ``set_task`` now and then; the vector env resets with new tasks
(``options={"tasks": ..., "reset_mask": ...}``: all sub-envs, or every other one) after periods of
1 to ``max_episode_steps`` steps, so sub-envs also end episodes by SAME_STEP autoreset, and calls
``set_tasks`` mid-period. Measured per id:

- resident memory (``VmRSS`` of ``/proc/self/status``, after ``gc.collect()`` and glibc's
  ``malloc_trim(0)``: :func:`resources`) after a warm-up (a reset of each env to every
  task of the cycle, so that Meta-World's pool holds an env of every type, then the first quarter of
  the steps, the same workload) and at the end: its growth is what a leak per step would show;
- open file descriptors (``/proc/self/fd``), native threads (``Threads`` of ``/proc/self/status``)
  and Python threads (``threading.active_count()``) before the envs are made and after they are
  closed;
- observations (including ``final_obs``) and rewards that are not finite, counted (they must never
  reach the agent), and physics divergences (``info["physics_diverged"]``, which are allowed: the env
  resets itself and says so).

Then make-and-close loops in one process: a vector env 100 times, and a rendering env
(``render_mode="rgb_array"``, one frame rendered) 100 times per rendering path (the MuJoCo base,
dm-control, Meta-World), each also 100 times dropped without ``close()`` (left to garbage
collection). Their memory is read after 10 iterations and at the end; fds, threads and EGL contexts
before and after. What a process sets up once, at its first frame (Mesa's EGL display and its
llvmpipe threads: 5 or 6 native threads here), is done before the loops (:func:`first_frames`), and
printed. EGL contexts are counted as live ``mujoco.egl.GLContext`` objects (MuJoCo's
renderer and gymnasium's, which Meta-World uses, both make one per renderer; a freed one has
``_context`` None). There is no ``/dev/dri`` here (Mesa's software renderer), so no device fds to
count; Mesa's llvmpipe threads are in the native thread count.

Thresholds (what :func:`problems` holds a result to):

- fds and threads (native and Python) after equal to before, exactly: an env that is closed owns
  nothing, and one leaked thread or fd per env made is a leak however small;
- no non-finite observation or reward, ever;
- RSS growth after warm-up of at most ``RSS_GROWTH_MB`` (8 MB) per id and per loop. A leak of one
  observation-sized array per step (about 200 bytes with its header) over the 30,000 or more
  measured steps of an id in the full run is 6 MB or more, and one MjData or renderer per env made in
  the loops is 100 × (0.1 to 30) MB; while without any leak, RSS (memory in use, after
  ``malloc_trim``) moved by at most 0.1 MB over the full run's ids and 1 MB over its loops (the
  README), and Python's and numpy's caches may take a few MB more elsewhere. The short test runs too few
  steps to see a per-step leak of that size; it catches leaks per env, per episode and per task
  switch, which its episodes and switches are many of. Meta-World ids may also grow by
  ``METAWORLD_ENV_MB`` (40 MB: an env is about 30) for each Meta-World env the pool makes after the
  warm-up (counted): the pool is bounded (16 in use and 2 idle per type), but an id with 50 types
  can meet a type in more sub-envs at once than it did during the warm-up. And any id may grow by
  what MuJoCo's arenas reach after the warm-up (:func:`arena_mb`, counted): each MjData reserves
  its arena (13 MB for an empty model; Meta-World's are larger) at once, and the pages become
  resident only when a step first uses them, so a simulation that meets more contacts than before
  grows RSS without any leak, up to the reserved size.
"""

from __future__ import annotations

import argparse
import ctypes
import faulthandler
import gc
import json
import os
import subprocess
import sys
import tempfile
import threading
import time
import warnings

import gymnasium as gym
import numpy as np

import mtbench
from mtbench.registry import env_info

NUM_ENVS = 16
RSS_GROWTH_MB = 8.0
METAWORLD_ENV_MB = 40.0  # a Meta-World env is about 30 MB (mtbench/tasks/metaworld.py, Memory)
WARMUP_FRACTION = 0.25
ACTION_KINDS = ("random", "huge", "bounds", "mixed")
RENDER_IDS = ("mtbench/WheelGoal-v0", "mtbench/DMCWalker-v0", "mtbench/MetaWorldReachPush-v0")
VECTOR_LOOP_ID = "mtbench/WheelDirGoal-v0"
HUGE = 1e6


def live_gl_contexts() -> int:
    """Live EGL contexts made through ``mujoco.egl`` (0 before the first render)."""
    egl = sys.modules.get("mujoco.egl")
    if egl is None:
        return 0
    return sum(1 for o in gc.get_objects() if isinstance(o, egl.GLContext) and o._context)


def metaworld_envs() -> int:
    """Meta-World envs alive in the process (in use or idle in mtbench's pool)."""
    module = sys.modules.get("mtbench.tasks.metaworld")
    return 0 if module is None else len(module._POOL._made)


def _mj_datas(env) -> list:
    """The MjData of every MuJoCo simulation behind ``env`` (a single or vector env)."""
    envs = env.envs if hasattr(env, "envs") else [env.unwrapped]
    datas = []
    for e in envs:
        if hasattr(e, "physics"):  # dm-control
            datas.append(e.physics.data.ptr)
        elif hasattr(e, "data"):
            datas.append(e.data)
    module = sys.modules.get("mtbench.tasks.metaworld")
    if module is not None:
        datas += [mw.data for mw in list(module._POOL._made)]
    return datas


def arena_mb(*envs) -> float:
    """MuJoCo's arena and stack high-water marks (``maxuse_arena + maxuse_stack``), summed over the MjData behind
    ``envs`` and every Meta-World env alive, in MB: memory MuJoCo reserved at ``mj_makeData`` and touches, so that
    RSS counts it, only when a simulation first needs that much (more contacts, say)."""
    datas = {id(d): d for e in envs for d in _mj_datas(e)}.values()
    return sum(d.maxuse_arena + d.maxuse_stack for d in datas) / 2**20


def _malloc_trim() -> None:
    try:
        ctypes.CDLL("libc.so.6").malloc_trim(0)
    except (OSError, AttributeError):  # not glibc: RSS then includes what the allocator keeps
        pass


def resources() -> dict[str, float]:
    """This process now: RSS (MB), native and Python threads, open fds, live EGL contexts, Meta-World envs.
    Collects garbage first, so that what a dropped env held is counted only if something still holds it, and
    has glibc return its free memory (``malloc_trim(0)``), so that RSS is memory in use: without it, RSS after
    Meta-World envs are closed and made again moves by 50 to 250 MB with nothing leaked."""
    gc.collect()
    _malloc_trim()
    with open("/proc/self/status") as f:
        status = dict(line.split(":", 1) for line in f.read().splitlines() if ":" in line)
    return {"rss_mb": int(status["VmRSS"].split()[0]) / 1024, "threads": int(status["Threads"]),
            "py_threads": threading.active_count(), "fds": len(os.listdir("/proc/self/fd")),
            "gl_contexts": live_gl_contexts(), "metaworld_envs": metaworld_envs()}


def actions(kind: str, rng: np.random.Generator, low: np.ndarray, high: np.ndarray) -> np.ndarray:
    """One action (or a batch, with batched ``low`` and ``high``) of ``kind`` (see the module docstring)."""
    shape = low.shape
    if kind == "random":
        return rng.uniform(low, high)
    if kind == "huge":
        return np.where(rng.random(shape) < 0.5, -HUGE, HUGE)
    if kind == "bounds":
        return np.where(rng.random(shape) < 0.5, low, high)
    choices = np.stack([np.full(shape, -HUGE), np.full(shape, HUGE), low, high, np.nextafter(low, -np.inf),
                        np.nextafter(high, np.inf), np.zeros(shape), np.full(shape, -0.0), rng.uniform(low, high)])
    pick = rng.integers(len(choices), size=shape)
    return np.take_along_axis(choices, pick[None], axis=0)[0].astype(np.float32)


def task_cycle(dist, seed: int, per_split: int = 64) -> list:
    """Train, test and sampled tasks (``per_split`` of each, at most) interleaved, so that consecutive tasks differ
    in type where they can and every type appears in the first few dozen (ML45 has 50)."""
    groups = [list(dist.train_tasks[:per_split]), list(dist.test_tasks[:per_split]),
              list(dist.sample(min(per_split, 16), seed=seed))]
    cycle = []
    for i in range(max(len(g) for g in groups)):
        cycle += [g[i] for g in groups if i < len(g)]
    return cycle


def _finite(x) -> bool:
    return bool(np.all(np.isfinite(x)))


class _Counts:
    """What a soak found: steps, non-finite values, divergences."""

    def __init__(self):
        self.steps = self.nonfinite = self.diverged = self.episodes = self.task_switches = 0


def soak_single(env, steps: int, counts: _Counts, rng: np.random.Generator, tasks: list, state: dict) -> None:
    """Step ``env`` for ``steps`` env steps (module docstring); ``state`` carries the episode across calls."""
    low, high = env.action_space.low, env.action_space.high
    max_steps = env.spec.max_episode_steps
    for _ in range(steps):
        if state.get("left", 0) <= 0:
            n = state["episode"] = state.get("episode", -1) + 1
            task = tasks[n % len(tasks)]
            env.reset(seed=int(rng.integers(2**31)), options={"task": task})
            state["kind"] = ACTION_KINDS[n % len(ACTION_KINDS)]
            state["left"] = max_steps if n % 4 == 3 else int(rng.integers(1, min(max_steps, 100) + 1))
            state["switch_at"] = state["left"] // 2 if n % 4 == 1 else -1
            counts.episodes += 1
            counts.task_switches += 1
        if state["left"] == state["switch_at"]:
            env.unwrapped.set_task(tasks[(state["episode"] + 7) % len(tasks)])
            counts.task_switches += 1
        obs, reward, terminated, truncated, info = env.step(actions(state["kind"], rng, low, high))
        counts.steps += 1
        counts.nonfinite += not (_finite(obs) and _finite(reward))
        counts.diverged += bool(info.get("physics_diverged", False))
        state["left"] -= 1
        if terminated or truncated:
            state["left"] = 0


def soak_vector(vec, steps: int, counts: _Counts, rng: np.random.Generator, tasks: list, state: dict) -> None:
    """Step ``vec`` for at least ``steps`` env steps (``steps / num_envs`` vector steps; module docstring)."""
    n_envs = vec.num_envs
    low, high = vec.single_action_space.low, vec.single_action_space.high
    max_steps = vec.max_episode_steps
    periods = (10, max_steps // 2 + 1, 1, max_steps)
    for _ in range(-(-steps // n_envs)):
        if state.get("left", 0) <= 0:
            k = state["period"] = state.get("period", -1) + 1
            window = [tasks[(k * n_envs + i) % len(tasks)] for i in range(n_envs)]
            mask = np.ones(n_envs, dtype=bool) if k % 3 == 0 else np.arange(n_envs) % 2 == k % 3 - 1
            obs, _ = vec.reset(seed=int(rng.integers(2**31)), options={"tasks": window, "reset_mask": mask})
            counts.nonfinite += not _finite(obs)
            state["left"] = periods[k % len(periods)]
            state["switch_at"] = state["left"] // 2 if k % 4 == 1 else -1
            state["kinds"] = [ACTION_KINDS[(i + k) % len(ACTION_KINDS)] for i in range(n_envs)]
            counts.episodes += int(mask.sum())
            counts.task_switches += n_envs
        if state["left"] == state["switch_at"]:
            vec.set_tasks([tasks[(state["period"] * n_envs + 3 * i + 1) % len(tasks)] for i in range(n_envs)])
            counts.task_switches += n_envs
        batch = np.stack([actions(kind, rng, low, high).astype(np.float64) for kind in state["kinds"]])
        obs, rewards, terminated, truncated, infos = vec.step(batch)
        counts.steps += n_envs
        counts.nonfinite += int(np.sum(~np.isfinite(obs).all(axis=1) | ~np.isfinite(rewards)))
        if "final_obs" in infos:
            counts.nonfinite += sum(not _finite(o) for o in infos["final_obs"][infos["_final_obs"]])
            counts.episodes += int(infos["_final_obs"].sum())
        if "physics_diverged" in infos:
            counts.diverged += int(np.sum(infos["physics_diverged"] & infos["_physics_diverged"]))
        state["left"] -= 1


def soak_id(env_id: str, steps: int, seed: int = 0, tasks_per_split: int = 64) -> dict:
    """Soak ``env_id`` for about ``steps`` env steps, half single and half vector, and measure (module docstring)."""
    rng = np.random.default_rng(seed)
    before = resources()
    start = time.perf_counter()
    env = gym.make(env_id)
    vec = gym.make_vec(env_id, num_envs=NUM_ENVS)
    tasks = task_cycle(env.unwrapped.task_distribution, seed, tasks_per_split)
    single, vector = _Counts(), _Counts()
    single_state, vector_state = {}, {}
    half = steps // 2
    warm = int(half * WARMUP_FRACTION)
    for task in tasks:
        env.reset(seed=0, options={"task": task})
    for k in range(0, len(tasks), NUM_ENVS):
        vec.reset(seed=0, options={"tasks": [tasks[(k + i) % len(tasks)] for i in range(NUM_ENVS)]})
    soak_single(env, warm, single, rng, tasks, single_state)
    soak_vector(vec, warm, vector, rng, tasks, vector_state)
    warmed = {**resources(), "arena_mb": arena_mb(env, vec)}
    chunk = max(1000, NUM_ENVS)  # interleave the two, so that neither's memory is measured alone
    while single.steps < half or vector.steps < half:
        soak_single(env, min(chunk, half - single.steps), single, rng, tasks, single_state)
        soak_vector(vec, min(chunk, max(0, half - vector.steps)), vector, rng, tasks, vector_state)
    end = {**resources(), "arena_mb": arena_mb(env, vec)}
    env.close()
    vec.close()
    del env, vec
    after = resources()
    return {"id": env_id, "steps": single.steps + vector.steps, "single_steps": single.steps,
            "vector_steps": vector.steps, "episodes": single.episodes + vector.episodes,
            "task_switches": single.task_switches + vector.task_switches,
            "nonfinite": single.nonfinite + vector.nonfinite, "diverged": single.diverged + vector.diverged,
            "seconds": time.perf_counter() - start, "before": before, "warmed": warmed, "end": end, "after": after}


def make_close_loop(name: str, make, use, times: int = 100, close: bool = True, warmup: int = 10) -> dict:
    """``times`` times: ``env = make()``, ``use(env)``, then ``env.close()`` (or, with ``close=False``, drop it).
    Resources before the first, after ``warmup`` iterations and after the last."""
    before = resources()
    start = time.perf_counter()
    warmed = None
    for i in range(times):
        env = make()
        use(env)
        if close:
            env.close()
        del env
        if i + 1 == min(warmup, times):
            warmed = resources()
    after = resources()
    return {"loop": name, "times": times, "closed": close, "seconds": time.perf_counter() - start,
            "before": before, "warmed": warmed, "after": after}


def _use_vector(vec) -> None:
    vec.reset(seed=0)
    for _ in range(10):
        vec.step(vec.action_space.sample())


def _use_render(env) -> None:
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape[-1] == 3 and frame.any(), "an empty frame"


def first_frames(render_ids=RENDER_IDS) -> tuple[dict, dict]:
    """Render one frame with each rendering path and close: what the process sets up once (module docstring).
    Resources before and after."""
    before = resources()
    for env_id in render_ids:
        env = gym.make(env_id, render_mode="rgb_array", width=64, height=64)
        _use_render(env)
        env.close()
    return before, resources()


def make_close_loops(times: int = 100, render_ids=RENDER_IDS, vector_id: str = VECTOR_LOOP_ID,
                     warmup: int = 10) -> list[dict]:
    """The make-and-close loops of the module docstring: a vector env, and each rendering path, closed and dropped."""
    results = []
    for close in (True, False):
        results.append(make_close_loop(f"make_vec({vector_id}, num_envs={NUM_ENVS})",
                                       lambda: gym.make_vec(vector_id, num_envs=NUM_ENVS), _use_vector, times, close,
                                       warmup))
        for env_id in render_ids:
            results.append(make_close_loop(f"gym.make({env_id}, render_mode='rgb_array')",
                                           lambda env_id=env_id: gym.make(env_id, render_mode="rgb_array", width=64,
                                                                          height=64), _use_render, times, close, warmup))
    return results


def problems(result: dict, rss_growth_mb: float = RSS_GROWTH_MB) -> list[str]:
    """What is wrong with a soak or loop result, against the thresholds of the module docstring (empty: flat)."""
    found = []
    name = result.get("id") or result["loop"] + ("" if result["closed"] else " (dropped)")
    for key in ("fds", "threads", "py_threads", "gl_contexts"):
        if result["after"][key] != result["before"][key]:
            found.append(f"{name}: {key} {result['before'][key]} before, {result['after'][key]} after")
    late = result.get("end", result["after"])
    growth = late["rss_mb"] - result["warmed"]["rss_mb"]
    new_envs = max(0, late["metaworld_envs"] - result["warmed"]["metaworld_envs"])
    arena = max(0.0, late.get("arena_mb", 0.0) - result["warmed"].get("arena_mb", 0.0))
    if growth > rss_growth_mb + METAWORLD_ENV_MB * new_envs + arena:
        found.append(f"{name}: RSS grew {growth:.1f} MB after warm-up (threshold {rss_growth_mb} MB"
                     + (f" + {METAWORLD_ENV_MB} MB for each of {new_envs} new Meta-World envs" if new_envs else "")
                     + (f" + {arena:.1f} MB of MuJoCo arena first touched" if arena else "") + ")")
    if result.get("nonfinite"):
        found.append(f"{name}: {result['nonfinite']} non-finite observations or rewards")
    return found


def _flat(before, after, key) -> str:
    return f"{before[key]} → {after[key]}"


def markdown(soaks: list[dict], loops: list[dict]) -> str:
    """The README's tables."""
    lines = ["| id | steps | RSS after warm-up → end (MB) | growth (MB) | arena growth (MB) | fds | threads (native) "
             "| threads (Python) | non-finite | diverged | Meta-World envs | s |",
             "| --- | ---: | --- | ---: | ---: | --- | --- | --- | ---: | ---: | --- | ---: |"]
    for r in soaks:
        lines.append(f"| `{r['id']}` | {r['steps']:,} | {r['warmed']['rss_mb']:.1f} → {r['end']['rss_mb']:.1f} "
                     f"| {r['end']['rss_mb'] - r['warmed']['rss_mb']:+.1f} "
                     f"| {r['end']['arena_mb'] - r['warmed']['arena_mb']:+.1f} | {_flat(r['before'], r['after'], 'fds')} "
                     f"| {_flat(r['before'], r['after'], 'threads')} | {_flat(r['before'], r['after'], 'py_threads')} "
                     f"| {r['nonfinite']} | {r['diverged']} | {_flat(r['warmed'], r['end'], 'metaworld_envs')} "
                     f"| {r['seconds']:.0f} |")
    lines += ["", "| loop | times | RSS before → after 10 → after all (MB) | growth after 10 (MB) | fds | threads "
              "(native) | threads (Python) | EGL contexts | s |",
              "| --- | ---: | --- | ---: | --- | --- | --- | --- | ---: |"]
    for r in loops:
        b, w, a = r["before"], r["warmed"], r["after"]
        lines.append(f"| `{r['loop']}`{'' if r['closed'] else ', dropped without close()'} | {r['times']} "
                     f"| {b['rss_mb']:.1f} → {w['rss_mb']:.1f} → {a['rss_mb']:.1f} | {a['rss_mb'] - w['rss_mb']:+.1f} "
                     f"| {_flat(b, a, 'fds')} | {_flat(b, a, 'threads')} | {_flat(b, a, 'py_threads')} "
                     f"| {_flat(b, a, 'gl_contexts')} | {r['seconds']:.0f} |")
    return "\n".join(lines)


def steps_for(env_id: str, steps_per_id: int) -> int:
    """The cheap ids get ``steps_per_id``; Meta-World and dm-control ids (1-2 ms a step) a tenth."""
    return steps_per_id // 10 if env_info(env_id).family in ("metaworld", "dmc") else steps_per_id


def _import_families() -> None:
    """Import every family's packages first, so that threads they start at import are not counted as an id's."""
    for info in mtbench.list_envs():
        module, _ = info.entry_point.split(":")
        __import__(module)
    from mtbench.tasks import dmc, metaworld
    dmc._suite()
    metaworld._metaworld()


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps-per-id", type=int, default=60_000,
                        help="env steps per cheap id; Meta-World and dm-control ids get a tenth (default 60000)")
    parser.add_argument("--ids", nargs="+", default=[info.id for info in mtbench.list_envs()])
    parser.add_argument("--loop-times", type=int, default=100, help="iterations of each make-and-close loop")
    parser.add_argument("--json", help="also write every result to this file")
    parser.add_argument("--hang-timeout", type=float, default=3 * 3600,
                        help="dump every thread's stack and exit if the whole soak takes longer (s)")
    args = parser.parse_args(argv)
    faulthandler.dump_traceback_later(args.hang_timeout, exit=True)
    json_path = os.path.abspath(args.json) if args.json else None
    os.chdir(tempfile.mkdtemp(prefix="mtbench-soak-"))  # MuJoCo's MUJOCO_LOG.TXT goes here, not into the repo
    warnings.simplefilter("default")
    _import_families()
    commit = subprocess.run(["git", "-C", os.path.dirname(os.path.abspath(__file__)), "rev-parse", "--short", "HEAD"],
                            capture_output=True, text=True).stdout.strip()
    started = time.time()
    soaks = []
    for env_id in args.ids:
        result = soak_id(env_id, steps_for(env_id, args.steps_per_id))
        soaks.append(result)
        print(f"{env_id}: {result['steps']} steps in {result['seconds']:.0f} s, RSS {result['warmed']['rss_mb']:.1f} → "
              f"{result['end']['rss_mb']:.1f} MB, fds {_flat(result['before'], result['after'], 'fds')}, threads "
              f"{_flat(result['before'], result['after'], 'threads')}, non-finite {result['nonfinite']}, "
              f"diverged {result['diverged']}", flush=True)
    first = first_frames()
    print(f"first frames (once per process): {first[0]} → {first[1]}", flush=True)
    loops = make_close_loops(args.loop_times)
    total = sum(r["steps"] for r in soaks)
    found = [p for r in soaks + loops for p in problems(r)]
    log = os.path.join(os.getcwd(), "MUJOCO_LOG.TXT")
    mujoco_log = open(log).read().count("\n") if os.path.exists(log) else 0
    print()
    print(markdown(soaks, loops))
    print(f"\ntotal env steps {total:,} in {time.time() - started:.0f} s; commit {commit}; "
          f"MUJOCO_LOG.TXT lines {mujoco_log}; max RSS growth after warm-up "
          f"{max(r['end']['rss_mb'] - r['warmed']['rss_mb'] for r in soaks):+.1f} MB")
    print("\n".join(found) if found else f"flat: every id and loop within the thresholds (RSS growth ≤ {RSS_GROWTH_MB} MB, "
                                         "fds, threads and EGL contexts unchanged, nothing non-finite)")
    if json_path:
        with open(json_path, "w") as f:
            json.dump({"soaks": soaks, "first_frames": first, "loops": loops, "total_steps": total, "commit": commit},
                      f, indent=1)
    faulthandler.cancel_dump_traceback_later()
    return 1 if found else 0


if __name__ == "__main__":
    sys.exit(main())
