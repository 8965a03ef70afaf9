"""``mtbench sweep SPEC.toml -o DIR``: a grid of runs × seeds, each an ordinary run folder.

The spec (TOML, read with the standard library's ``tomllib``)::

    algos = ["pearl", "modular-pearl"]     # agents of the mtbench.agents entry points
    envs = ["mtbench/WheelDirGoal-v0"]
    presets = ["fast"]                     # default ["fast"]
    seeds = [0, 1, 2]
    threads = 1                            # torch threads per run (default 1)

    [set]                                  # FIELD = VALUE for every run (as --set)
    reward_mode = "balanced"

    [set.modular-pearl]                    # FIELD = VALUE for one algorithm's runs only
    latent = false

    [grid]                                 # FIELD = [VALUES]: one run per combination
    kl_lambda = [0.1, 1.0]

Every (algo, env, preset, grid point, seed) is one run folder ``DIR/<algo>-<env>-<preset>[-k=v...]-s<seed>``
made by ``mtbench train``, so ``mtbench report DIR`` works on a sweep directly. ``DIR/sweep.json``
indexes the runs with their status (pending, finished, failed with its error). Running the same
sweep again skips finished runs, resumes interrupted ones (``--resume``) and reports failed ones,
retrying them only with ``--retry-failed``; nothing finished is recomputed. A run counts as
finished when its ``mtbench train`` exited 0 and its folder holds every iteration: a folder that
only looks finished (its last row written, the sweep killed before that run's last checkpoint,
or an index lost) is resumed, which completes it or, if it was whole, returns at once.

One sweep process at a time per folder: a sweep holds ``DIR/sweep.lock`` (an flock the OS drops
when the process ends, however it ends) while it runs, and a second ``mtbench sweep`` on the same
folder refuses at once, naming the holder's pid, rather than run any run a second time or
rewrite the index under the first (for more parallel runs, raise ``--workers`` or use the Ray
engine). Each run folder also has its own lock (``train.lock``, :mod:`baselines.runner`), so a
``mtbench train --resume`` by hand on a run the sweep is training fails that run, not its files.

The local engine (the default) runs each run as a ``mtbench train`` subprocess in a pool sized to
the machine (cores ÷ threads per run), with ``OMP_NUM_THREADS`` and ``OMP_WAIT_POLICY=PASSIVE`` set
per run so that runs do not fight over cores (two-thread OpenMP updates collapse sixfold when
another process holds a core and the threads spin). The Ray engine (``--engine ray``, the
``ray`` extra) makes each run a Ray Tune trial with ``threads`` CPUs, locally or on a cluster
(``--address``), retrying a trial whose worker died; the retry resumes the run's folder
(:func:`run_ray`).
"""

from __future__ import annotations

import csv
import itertools
import json
import os
import re
import subprocess
import sys
import tomllib
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass
from pathlib import Path

from mtbench.locks import pid_lock
from mtbench.registry import env_info

SPEC_KEYS = {"algos", "envs", "presets", "seeds", "threads", "set", "grid"}
STATUSES = ("pending", "finished", "failed", "interrupted")


class SweepError(ValueError):
    """A sweep spec or sweep folder that cannot be used, with what is wrong."""


@dataclass
class RunSpec:
    """One run of a sweep."""

    name: str
    algo: str
    env: str
    preset: str
    seed: int
    overrides: dict[str, str]
    status: str = "pending"
    error: str | None = None

    def command(self, out: Path, resume: bool) -> list[str]:
        base = [sys.executable, "-m", "mtbench.cli", "train"]
        if resume:
            return base + ["--resume", str(out)]
        sets = [arg for k, v in sorted(self.overrides.items()) for arg in ("--set", f"{k}={v}")]
        return base + [self.algo, "--env", self.env, "--preset", self.preset, "--seed", str(self.seed),
                       "--out", str(out)] + sets


def _as_text(key: str, value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float, str)):
        return str(value)
    raise SweepError(f"[set]/[grid] {key}: values must be numbers, strings or booleans, got {value!r}")


def _list(spec: dict, key: str, kind, default=None) -> list:
    value = spec.get(key, default)
    if value is None:
        raise SweepError(f"the spec needs {key!r} (a list)")
    if not isinstance(value, list) or not value:
        raise SweepError(f"{key!r} must be a non-empty list, got {value!r}")
    for v in value:
        if not isinstance(v, kind) or isinstance(v, bool):
            raise SweepError(f"{key!r} holds {v!r}; expected {kind.__name__} values")
    twice = sorted({repr(v) for v in value if value.count(v) > 1})
    if twice:  # two runs of one folder name
        raise SweepError(f"{key!r} holds {', '.join(twice)} more than once: {value!r}")
    return value


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9._=-]+", "_", text)


def load_spec(path: str | Path, agents: dict) -> list[RunSpec]:
    """The runs of the spec at ``path``; ``agents`` maps names to agent plugins (to check fields)."""
    try:
        spec = tomllib.loads(Path(path).read_text())
    except FileNotFoundError:
        raise SweepError(f"no sweep spec at {path}") from None
    except OSError as error:
        raise SweepError(f"the sweep spec {path} cannot be read ({error})") from None
    except UnicodeDecodeError as error:
        raise SweepError(f"{path} is not UTF-8 text, as TOML must be ({error})") from None
    except tomllib.TOMLDecodeError as error:
        raise SweepError(f"{path} is not valid TOML: {error}") from None
    unknown = sorted(set(spec) - SPEC_KEYS)
    if unknown:
        raise SweepError(f"unknown key(s) {unknown} in {path}; valid keys: {sorted(SPEC_KEYS)}")
    algos = _list(spec, "algos", str)
    for algo in algos:
        if algo not in agents:
            raise SweepError(f"unknown algorithm {algo!r} in 'algos'; registered agents: {sorted(agents)}")
    envs = _list(spec, "envs", str)
    for env_id in envs:
        try:
            env_info(env_id)
        except ValueError as error:
            raise SweepError(f"'envs': {error}") from None
    presets = _list(spec, "presets", str, ["fast"])
    seeds = _list(spec, "seeds", int)
    for seed in seeds:
        if not 0 <= seed < 2**32:
            raise SweepError(f"'seeds' holds {seed!r}; a seed is an int from 0 to 2**32 - 1")
    threads = spec.get("threads", 1)
    if isinstance(threads, bool) or not isinstance(threads, int) or threads < 1:
        raise SweepError(f"'threads' must be a positive int, got {threads!r}")
    fixed = spec.get("set", {})
    grid = spec.get("grid", {})
    for table, name in ((fixed, "set"), (grid, "grid")):
        if not isinstance(table, dict):
            raise SweepError(f"[{name}] must be a table of FIELD = VALUE, got {table!r}")
    for key, values in grid.items():
        if not isinstance(values, list) or not values:
            raise SweepError(f"[grid] {key} must be a non-empty list of values, got {values!r}")
        texts = [_as_text(key, v) for v in values]
        if len(set(texts)) < len(texts):  # [0.1, "0.1"]: one run folder for two grid points
            raise SweepError(f"[grid] {key} holds one value more than once: {values!r}")
        if key in fixed:
            raise SweepError(f"{key} is in both [set] and [grid]; give it in one of them")
    # [set.ALGO] tables hold fields for one algorithm only (Modular PEARL's latent, say).
    per_algo = {k: v for k, v in fixed.items() if isinstance(v, dict)}
    for name, table in per_algo.items():
        if name not in algos:
            raise SweepError(f"[set.{name}] names no algorithm of 'algos' {algos}")
    fixed_text = {k: _as_text(k, v) for k, v in fixed.items() if k not in per_algo}
    keys = sorted(grid)
    points = [dict(zip(keys, combo)) for combo in itertools.product(*(grid[k] for k in keys))] if keys else [{}]
    runs = []
    for algo, env_id, preset, point in itertools.product(algos, envs, presets, points):
        own = {k: _as_text(k, v) for k, v in per_algo.get(algo, {}).items()}
        overrides = {**fixed_text, **own, **{k: _as_text(k, v) for k, v in point.items()}, "num_threads": str(threads)}
        try:  # every field and value checked before anything runs
            agents[algo].make_config(env_id, preset, overrides)
        except ValueError as error:
            raise SweepError(f"{algo} on {env_id} ({preset}): {error}") from None
        label = "-".join([f"{k}={v}" for k, v in sorted(own.items())] + [f"{k}={_as_text(k, point[k])}" for k in keys])
        stem = _slug("-".join(filter(None, [algo, env_id.removeprefix("mtbench/").removesuffix("-v0"), preset, label])))
        for seed in seeds:
            runs.append(RunSpec(f"{stem}-s{seed}", algo, env_id, preset, int(seed), overrides))
    names = [run.name for run in runs]
    clashes = sorted({name for name in names if names.count(name) > 1})
    if clashes:  # values that differ only in characters a folder name cannot hold
        raise SweepError(f"runs {clashes} of {path} would share a folder; make their [set]/[grid] values differ "
                         f"in letters, digits or ._=-")
    return runs


def run_state(run_dir: Path) -> str:
    """'finished' (every configured iteration logged, and a checkpoint), 'interrupted' (a run folder short of that)
    or 'pending'. A folder killed after its last row and before its last checkpoint reads 'finished' too (reading
    the checkpoint's iteration would take torch): :func:`sweep` asks its index as well."""
    config = run_dir / "config.json"
    if not config.exists():
        return "pending"
    try:
        wanted = int(json.loads(config.read_text())["config"]["num_iterations"])
        with open(run_dir / "progress.csv", newline="") as f:
            rows = [r for r in csv.DictReader(f) if r.get("iteration", "").isdigit()]
    except (OSError, ValueError, KeyError):
        return "interrupted"
    done = bool(rows) and int(rows[-1]["iteration"]) == wanted - 1 and (run_dir / "checkpoints" / "last.pt").exists()
    return "finished" if done else "interrupted"


def _write_index(out: Path, spec_path: Path, runs: list[RunSpec]) -> None:
    index = {"spec": str(spec_path), "runs": [asdict(r) for r in runs]}
    tmp = out / "sweep.json.tmp"
    tmp.write_text(json.dumps(index, indent=2, sort_keys=True) + "\n")
    os.replace(tmp, out / "sweep.json")


def _previous(out: Path) -> dict[str, dict]:
    path = out / "sweep.json"
    if not path.exists():
        return {}
    try:
        return {r["name"]: r for r in json.loads(path.read_text())["runs"]}
    except (ValueError, KeyError) as error:
        raise SweepError(f"{path} is corrupt ({error}); move it away to rebuild the index from the run folders") from None


def run_local(run: RunSpec, out: Path, threads: int) -> tuple[int, str]:
    """One run as a ``mtbench train`` subprocess, resuming its folder when it exists."""
    run_dir = out / run.name
    env = {**os.environ, "OMP_NUM_THREADS": str(threads), "MKL_NUM_THREADS": str(threads), "OMP_WAIT_POLICY": "PASSIVE"}
    resume = (run_dir / "config.json").exists()
    proc = subprocess.run(run.command(run_dir, resume), env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                          text=True)
    return proc.returncode, proc.stderr[-2000:]


def sweep(spec_path: str | Path, out: str | Path, *, engine: str = "local", workers: int | None = None,
          retry_failed: bool = False, address: str | None = None, agents: dict | None = None,
          progress: bool = True) -> list[RunSpec]:
    """Run (or complete) the sweep; returns its runs with their final status."""
    if engine not in ("local", "ray"):
        raise SweepError(f"engine {engine!r} is not one of ['local', 'ray']")
    if agents is None:
        from mtbench.cli import registered_agents
        agents = registered_agents()
    spec_path, out = Path(spec_path), Path(out)
    runs = load_spec(spec_path, agents)
    out.mkdir(parents=True, exist_ok=True)
    with _locked(out):
        return _sweep(runs, spec_path, out, engine=engine, workers=workers, retry_failed=retry_failed,
                      address=address, progress=progress)


LOCK = "sweep.lock"  # held while a sweep process runs the folder's runs (see _locked)


def _locked(out: Path):
    """Hold the sweep folder's lock for the body (:func:`mtbench.locks.pid_lock`); a SweepError if another sweep
    process holds it."""
    return pid_lock(out / LOCK, lambda holder: SweepError(
        f"{out} is in use by another mtbench sweep (pid {holder}); it runs every run of its spec: wait for it to "
        "end (running the sweep again then finishes whatever is left), or pass another -o"))


def _sweep(runs: list[RunSpec], spec_path: Path, out: Path, *, engine: str, workers: int | None, retry_failed: bool,
           address: str | None, progress: bool) -> list[RunSpec]:
    previous = _previous(out)
    threads = int(runs[0].overrides["num_threads"])
    todo = []
    for run in runs:
        state = run_state(out / run.name)
        before = previous.get(run.name, {})
        if state == "finished" and before.get("status") == "finished":  # its train exited 0 (see the docstring)
            run.status = "finished"
        elif before.get("status") == "failed" and not retry_failed and state != "finished":
            run.status, run.error = "failed", before.get("error")
        else:  # a folder that only looks finished is unconfirmed until its resume exits 0
            run.status = "interrupted" if state == "finished" else state
            todo.append(run)
    _write_index(out, spec_path, runs)
    if workers is None:
        workers = max(1, (os.cpu_count() or 1) // threads)
    if workers < 1:
        raise SweepError(f"--workers must be at least 1, got {workers}")
    if engine == "ray":
        outcomes = run_ray(todo, out, threads, workers, address)
        for run in todo:
            _settle(run, out, *outcomes[run.name])
        _write_index(out, spec_path, runs)
        return runs
    bar = _bar(len(runs), sum(r.status == "finished" for r in runs), progress)

    def work(run: RunSpec) -> RunSpec:
        _settle(run, out, *run_local(run, out, threads))
        return run

    with ThreadPoolExecutor(max_workers=workers) as pool:
        for _ in pool.map(work, todo):
            _write_index(out, spec_path, runs)
            if bar is not None:
                bar.update(1)
    if bar is not None:
        bar.close()
    return runs


def _settle(run: RunSpec, out: Path, code: int, stderr: str) -> None:
    """The run's status from its folder and its process's exit: finished, or failed with the error."""
    if code == 0 and run_state(out / run.name) == "finished":
        run.status, run.error = "finished", None
    else:
        run.status = "failed"
        lines = [line for line in stderr.strip().splitlines() if line.strip()]
        run.error = lines[-1] if lines else f"exit code {code}"


# --------------------------------------------------------------------------------------- Ray engine
MAX_FAILURES = 2  # retries of a Ray trial whose worker died or whose run failed


def _ray_trial(config: dict) -> dict:
    """A Ray Tune trial: one run, resumed from its folder's last checkpoint when a retry finds one."""
    run = RunSpec(**config["run"])
    code, stderr = run_local(run, Path(config["out"]), int(config["threads"]))
    if code != 0:  # let Tune retry it (the retry resumes the folder)
        raise RuntimeError(f"{run.name}: mtbench train exited with {code}: {stderr.strip().splitlines()[-1:]}")
    return {"returncode": code}


def run_ray(runs: list[RunSpec], out: Path, threads: int, workers: int, address: str | None) -> dict[str, tuple[int, str]]:
    """Every run as a Ray Tune trial with ``threads`` CPUs; (exit code, error) per run name.

    Without ``address`` Ray starts locally with ``workers × threads`` CPUs; with it, the sweep joins
    that cluster (``ray start --head`` on one machine, ``ray start --address=HEAD:6379`` on the
    others). ``out`` must then be on storage every node sees under the same path: the runs write
    their folders there, as with the local engine. A trial whose worker dies is retried up to
    ``MAX_FAILURES`` times, and a retry resumes the run from its last checkpoint.
    """
    try:
        import ray
        from ray import tune
    except ImportError:
        raise SweepError("the Ray engine needs the ray extra: pip install -e '.[ray]'") from None
    if not runs:
        return {}
    out = out.resolve()
    started = False
    if not ray.is_initialized():
        if address:
            ray.init(address=address, log_to_driver=False)
        else:
            ray.init(num_cpus=workers * threads, include_dashboard=False, log_to_driver=False)
        started = True
    try:
        trainable = tune.with_resources(_ray_trial, {"cpu": threads})
        space = {"run": tune.grid_search([asdict(r) for r in runs]), "out": str(out), "threads": threads}
        tuner = tune.Tuner(trainable, param_space=space,
                           tune_config=tune.TuneConfig(max_concurrent_trials=workers, reuse_actors=True),
                           run_config=tune.RunConfig(name="ray", storage_path=str(out / ".ray"), verbose=0,
                                                     failure_config=tune.FailureConfig(max_failures=MAX_FAILURES)))
        results = tuner.fit()
        outcomes = {}
        for result in results:
            name = result.config["run"]["name"]
            outcomes[name] = (0, "") if result.error is None else (1, str(result.error).strip().splitlines()[-1])
        return outcomes
    finally:
        if started:
            ray.shutdown()


def _bar(total: int, initial: int, enabled: bool):
    try:
        from tqdm import tqdm
    except ImportError:
        return None
    return tqdm(total=total, initial=initial, desc="sweep runs", disable=None if enabled else True)
