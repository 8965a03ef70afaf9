"""The training loop around an algorithm: run folder, progress.csv, eval.jsonl, checkpoints, resume.

A run folder holds (DESIGN.md "Runs"): ``config.json`` (algo, env, seed, preset, every config
field, the tasks it trains and evaluates on (``tasks``: :func:`task_record`), package versions,
the git commit, and the machine it ran on from each iteration: ``machines``, :func:`devices.machine`), ``progress.csv`` (one row per iteration),
``eval.jsonl`` (one line per evaluated task), ``references.json`` (the oracle and random returns
of the test tasks that the normalised score uses), ``episodes.jsonl`` (the kept meta-test episodes
of a few test tasks, and the oracle's on the same tasks: :mod:`mtbench.episodes`) and
``checkpoints/last.pt``.

Checkpoints are written after an iteration's rows, atomically (a temporary file, fsync, then
``os.replace``), and hold the algorithm's whole state: networks, optimisers, replay buffers, RNG
states and counters, as host tensors and plain values (``torch.load(weights_only=True,
map_location="cpu")`` reads them on any machine, and the algorithm copies them onto its device), so
a run checkpointed on a GPU resumes on a CPU and the other way round (``resume(..., device=...)``;
``config.json``'s ``devices`` lists each device a run ran on, from which iteration).
``resume`` loads the last checkpoint, drops any rows written after it (an iteration that was
interrupted between its rows and its checkpoint) and carries on, so a run killed at any point
ends with the same ``progress.csv``, ``eval.jsonl`` and ``episodes.jsonl`` as one that never
stopped (wall-time columns aside).

An algorithm is a class with ``name``, ``__init__(env_id, cfg, seed)``, ``iteration(it) ->
dict`` (collect and train; timings and ``loss_*``/other stats), ``evaluate(it, keep_episodes) ->
list[dict]`` (with ``keep_episodes``, the kept tasks' records carry their ``episodes.jsonl`` line
as ``"episodes"``), ``state_dict()``, ``load_state_dict()``, ``close()``, ``env_steps``,
``grad_steps``, ``dist`` (the task distribution), ``train_tasks``, and ``eval_train_tasks`` and
``eval_test_tasks`` (the tasks it evaluates); its config has ``keep_episodes_per_type`` and ``keep_episodes_every``.
"""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import importlib.metadata
import io
import json
import math
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch

import mtbench
from baselines import devices
from mtbench import episodes
from mtbench.locks import pid_lock
from mtbench.rollout import episode_return, random_policy, recorded_episode
from mtbench.task import describe_tasks

CHECKPOINT = "checkpoints/last.pt"
LOCK = "train.lock"  # held while a process trains the run (see locked)
FIXED_COLUMNS = ["iteration", "env_steps", "grad_steps", "time_total_s", "time_collect_s", "time_train_s",
                 "time_eval_s", "return_train", "return_test"]
PACKAGES = ["mtbench", "numpy", "gymnasium", "mujoco", "torch"]


class RunError(RuntimeError):
    """A run folder that cannot be used, with the reason."""


# -------------------------------------------------------------------------------------- files
def _atomic_write_bytes(path: Path, write: Callable[[object], None]) -> None:
    """Write ``path`` whole or not at all: a temporary file, fsync, then ``os.replace``. A write that fails (a full
    disk) removes the temporary file and leaves ``path`` as it was (:func:`_write_error`); a process killed in the
    middle leaves ``path.tmp``, which nothing reads and the next write replaces."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    with _ctrl_c_deferred():
        try:
            with open(tmp, "wb") as f:
                write(f)
                f.flush()
                os.fsync(f.fileno())
        except BaseException as error:
            tmp.unlink(missing_ok=True)
            raise _write_error(path, error) or error
        os.replace(tmp, path)


def _write_json(path: Path, value, sort_keys: bool = True) -> None:
    text = json.dumps(value, indent=2, sort_keys=sort_keys) + "\n"
    _atomic_write_bytes(path, lambda f: f.write(text.encode()))


def _append_whole(path: Path, text: str) -> None:
    """Append ``text`` (whole lines) to ``path`` and sync it; if the write fails (a full disk), cut the file back to
    its old end, so that no half line is left for a resume or the report to trip over, and raise a RunError."""
    data = memoryview(text.encode())
    with _ctrl_c_deferred(), open(path, "ab", buffering=0) as f:  # unbuffered: every byte is written here or not
        end = f.seek(0, os.SEEK_END)
        try:
            while data:
                data = data[f.write(data):]
            os.fsync(f.fileno())
        except OSError as error:
            f.truncate(end)  # frees what the partial write took; if even this fails, resume drops a cut last line
            raise _write_error(path, error) from error


def _write_error(path: Path, error: BaseException) -> RunError | None:
    """A RunError naming ``path`` and the OS's reason, for an OSError while writing it (torch.save's writer raises
    a RuntimeError whose context is the OSError); None for any other error."""
    cause = error
    while cause is not None and not isinstance(cause, OSError):
        cause = cause.__cause__ or cause.__context__
    if cause is None:
        return None
    reason = os.strerror(cause.errno).lower() if cause.errno else str(cause)
    run_dir = path.parent.parent if path.parent.name == "checkpoints" else path.parent
    return RunError(f"cannot write {path}: {reason}; the run folder keeps its last checkpoint and the rows before it, "
                    f"and once the cause is fixed (room on the disk) the run goes on with: mtbench train --resume {run_dir}")


@contextlib.contextmanager
def _ctrl_c_deferred():
    """Hold a Ctrl-C (SIGINT) that arrives in the body until it ends, then raise it as KeyboardInterrupt: a
    KeyboardInterrupt inside torch.save comes out of its C++ writer as a RuntimeError, not as an interrupt.
    Outside the main thread, where Python cannot set signal handlers, and where Ctrl-C is ignored (a job a
    non-interactive shell started in the background), the body runs as it is."""
    if threading.current_thread() is not threading.main_thread() or signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
        yield
        return
    caught = []
    previous = signal.signal(signal.SIGINT, lambda signum, frame: caught.append(signum))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
    if caught:
        raise KeyboardInterrupt


def _to_saveable(obj):
    """numpy arrays to tensors and device tensors to host ones, recursively, so weights_only loading
    accepts the checkpoint and a machine without the run's device can read it."""
    if isinstance(obj, np.ndarray):
        return torch.from_numpy(np.ascontiguousarray(obj))
    if isinstance(obj, torch.Tensor):
        return obj.cpu()  # the checkpoint's device-to-host copy (none on the CPU)
    if isinstance(obj, dict):
        return {k: _to_saveable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return type(obj)(_to_saveable(v) for v in obj)
    return obj


def save_checkpoint(run_dir: Path, state: dict) -> None:
    _atomic_write_bytes(run_dir / CHECKPOINT, lambda f: torch.save(_to_saveable(state), f))


def load_checkpoint(run_dir: Path) -> dict | None:
    path = run_dir / CHECKPOINT
    if not path.exists():
        return None
    try:
        state = torch.load(path, weights_only=True, map_location="cpu")
    except Exception as error:  # a truncated or foreign file: say so, do not guess
        raise RunError(f"checkpoint {path} is corrupt or unreadable ({type(error).__name__}: {error}); "
                       f"delete it to restart the run from scratch") from error
    if not isinstance(state, dict) or "iteration" not in state or "algorithm" not in state:
        raise RunError(f"checkpoint {path} is not an mtbench checkpoint (keys: {sorted(state)[:8]})")
    return state


def _git_commit() -> str | None:
    try:
        here = Path(__file__).resolve().parent
        out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=here, capture_output=True, text=True, timeout=5)
        return out.stdout.strip() or None
    except (OSError, subprocess.SubprocessError):
        return None


def _versions() -> dict[str, str | None]:
    out = {"python": sys.version.split()[0]}
    for name in PACKAGES:
        try:
            out[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            out[name] = None
    return out


# ------------------------------------------------------------------------------------ references
def reference_returns(env_id: str, reward_mode: str, tasks, max_path_length: int) -> dict | None:
    """Mean oracle and random returns over ``tasks`` (None for a family without an oracle)."""
    info = mtbench.env_info(env_id)
    if not info.has_oracle:
        return None
    env = gym.make(env_id, reward_mode=reward_mode, max_episode_steps=max_path_length)
    try:
        oracle = mtbench.oracle_policy(env)
        per_task = []
        for i, task in enumerate(tasks):
            r_oracle = episode_return(env, oracle, task, seed=i)[0]
            r_random = episode_return(env, random_policy(env, 1000 + i), task, seed=i)[0]
            per_task.append({"task_index": task.index, "task_type": task.type, "oracle": r_oracle, "random": r_random})
    finally:
        env.close()
    return {"tasks": per_task, "oracle": float(np.mean([t["oracle"] for t in per_task])),
            "random": float(np.mean([t["random"] for t in per_task]))}


def oracle_episodes(env_id: str, reward_mode: str, tasks, kept, max_path_length: int) -> list[dict]:
    """The oracle's episode on each task of ``kept`` as ``episodes.jsonl`` lines (none for a family without an
    oracle); the episode seed is the task's position in ``tasks``, as in :func:`reference_returns`, so each
    return is the one references.json holds."""
    if not kept or not mtbench.env_info(env_id).has_oracle:
        return []
    env = gym.make(env_id, reward_mode=reward_mode, max_episode_steps=max_path_length)
    try:
        oracle = mtbench.oracle_policy(env)
        lines = []
        for task in kept:
            ep = recorded_episode(env, oracle, task, seed=list(tasks).index(task))
            lines.append(episodes.line(task, list(env.unwrapped.body_pose()), env.unwrapped.task_marks(), [ep],
                                       policy="oracle", iteration=None, evaluation_run=None))
    finally:
        env.close()
    return lines


def keeps_episodes(cfg, iteration: int) -> bool:
    """Whether the evaluation after ``iteration`` keeps episodes: the last one, and every
    ``keep_episodes_every``-th (every ``eval_every · keep_episodes_every`` iterations)."""
    if cfg.keep_episodes_per_type == 0:
        return False
    every = cfg.keep_episodes_every * cfg.eval_every
    return iteration == cfg.num_iterations - 1 or (every > 0 and (iteration + 1) % every == 0)


def normalized(mean_return: float, refs: dict) -> float:
    """(R - R_random) / (R_oracle - R_random)."""
    return (mean_return - refs["random"]) / (refs["oracle"] - refs["random"])


# ------------------------------------------------------------------------------------------ run
class Run:
    """One run folder being written."""

    def __init__(self, run_dir: Path, columns: list[str]):
        self.dir = run_dir
        self.columns = columns

    def truncate_to(self, iteration: int, keeps_episodes: Callable[[int], bool]) -> None:
        """Drop progress rows, eval lines and kept episodes of iterations after ``iteration`` (-1: all, the
        oracle's episodes too), and kept episodes of iterations that ``keeps_episodes`` no longer keeps
        (the old last iteration of an extended run, which a run asked for the longer length never kept).

        A last line cut short by a kill is dropped; a malformed line before the last is
        corruption, reported rather than skipped.
        """
        progress, evals = self.dir / "progress.csv", self.dir / "eval.jsonl"
        keep_rows = []
        if iteration >= 0 and progress.exists():
            with open(progress, newline="") as f:
                reader = csv.DictReader(f)
                if reader.fieldnames != self.columns:
                    raise RunError(f"{progress} has columns {reader.fieldnames}, expected {self.columns}")
                all_rows = list(reader)
            for n, row in enumerate(all_rows):
                try:
                    it = int(row["iteration"])
                except (TypeError, ValueError):
                    if n == len(all_rows) - 1:
                        break
                    raise RunError(f"{progress} row {n + 2} is malformed: {row}") from None
                if it <= iteration:
                    keep_rows.append(row)
        keep_lines = _json_lines(evals, lambda r: r["iteration"] <= iteration) if iteration >= 0 else []
        kept = self.dir / episodes.FILE
        kept_lines = _json_lines(kept, lambda r: r["policy"] == "oracle" or (
            r["iteration"] <= iteration and keeps_episodes(r["iteration"]))) if iteration >= 0 else []
        self._write_progress(keep_rows)
        _write_lines(evals, keep_lines)
        if kept.exists():
            _write_lines(kept, kept_lines)

    def has_oracle_episodes(self) -> bool:
        path = self.dir / episodes.FILE
        return path.exists() and any(json.loads(line)["policy"] == "oracle" for line in path.read_text().splitlines())

    def add_oracle_episodes(self, lines: list[dict]) -> None:
        """Put the oracle's episodes first in episodes.jsonl (called after :meth:`truncate_to`: the file is whole)."""
        path = self.dir / episodes.FILE
        rest = path.read_text().splitlines() if path.exists() else []
        _write_lines(path, [episodes.dumps(line) for line in lines] + rest)

    def _write_progress(self, rows: list[dict]) -> None:
        def write(f):
            text = io.StringIO()
            writer = csv.DictWriter(text, fieldnames=self.columns)
            writer.writeheader()
            writer.writerows(rows)
            f.write(text.getvalue().encode())
        _atomic_write_bytes(self.dir / "progress.csv", write)

    def append(self, row: dict, records: list[dict], kept: list[dict]) -> None:
        """One iteration's kept episodes, eval lines and progress row, each file written in one call and synced
        before the next (:func:`_append_whole`: a failed write leaves no half line)."""
        if kept:
            _append_whole(self.dir / episodes.FILE, "".join(episodes.dumps(line) + "\n" for line in kept))
        _append_whole(self.dir / "eval.jsonl", "".join(json.dumps(record, sort_keys=True) + "\n" for record in records))
        text = io.StringIO()
        csv.DictWriter(text, fieldnames=self.columns).writerow({c: row.get(c, "") for c in self.columns})
        _append_whole(self.dir / "progress.csv", text.getvalue())


def _json_lines(path: Path, keep: Callable[[dict], bool]) -> list[str]:
    """The lines of a JSON-lines file whose record ``keep`` accepts; a last line cut short by a kill is
    dropped, a malformed line before it is a RunError."""
    if not path.exists():
        return []
    lines = path.read_text().splitlines()
    out = []
    for n, line in enumerate(lines):
        try:
            record = json.loads(line)
        except json.JSONDecodeError:
            if n == len(lines) - 1:
                break
            raise RunError(f"{path} line {n + 1} is not JSON: {line[:80]!r}") from None
        if keep(record):
            out.append(line)
    return out


def _write_lines(path: Path, lines: list[str]) -> None:
    _atomic_write_bytes(path, lambda f: f.write("".join(line + "\n" for line in lines).encode()))


def _split_types(dist) -> dict[str, tuple[str, ...]]:
    """The types each split uses (they differ on Meta-World's ML10 and ML45, whose test types are new)."""
    return {"train": dist.train_types, "test": dist.test_types}


def _columns(types: dict[str, tuple[str, ...]], has_refs: bool, stat_names: list[str]) -> list[str]:
    cols = list(FIXED_COLUMNS)
    cols += [f"return_train_{t}" for t in types["train"]] + [f"return_test_{t}" for t in types["test"]]
    if has_refs:
        cols.append("normalized_test")
    return cols + stat_names


def _summary(records: list[dict], types: dict[str, tuple[str, ...]], refs: dict | None) -> dict[str, float]:
    row: dict[str, float] = {}
    for split in ("train", "test"):
        finals = [r["final_return"] for r in records if r["split"] == split]
        row[f"return_{split}"] = float(np.mean(finals)) if finals else math.nan
        for t in types[split]:
            typed = [r["final_return"] for r in records if r["split"] == split and r["task_type"] == t]
            row[f"return_{split}_{t}"] = float(np.mean(typed)) if typed else math.nan
    if refs is not None:
        row["normalized_test"] = normalized(row["return_test"], refs)
    return row


def _device_used(cfg) -> str | None:
    """The device a config's ``device`` field gives on this machine (a clear error if it has none such);
    None for a config without the field."""
    return None if getattr(cfg, "device", None) is None else str(devices.resolve_config(cfg))


def _record_device(run_dir: Path, cfg, start: int, used: str | None) -> None:
    """Append to config.json's ``devices`` when a resumed run goes on on another device than it last ran on.

    A run folder made before devices existed ran on the CPU; it is left as it is while it stays there.
    """
    if used is None:
        return
    path = run_dir / "config.json"
    config = json.loads(path.read_text())
    history = config.get("devices", [{"from_iteration": 0, "asked": "cpu", "used": "cpu"}])
    if history[-1]["used"] == used:
        return
    config["devices"] = history + [{"from_iteration": start, "asked": cfg.device, "used": used}]
    _write_json(path, config)


def _machine(used: str | None) -> dict:
    return devices.machine(torch.device(used) if used else None)


def _record_machine(run_dir: Path, start: int, used: str | None) -> None:
    """Append to config.json's ``machines`` when a resumed run goes on on another machine than it last ran on
    (another CPU model, core count or GPU). A run folder made before machines were recorded gets none."""
    path = run_dir / "config.json"
    config = json.loads(path.read_text())
    if "machines" not in config:
        return
    now = _machine(used)
    last = {k: v for k, v in config["machines"][-1].items() if k != "from_iteration"}
    if last == now:
        return
    config["machines"] = config["machines"] + [{"from_iteration": start, **now}]
    _write_json(path, config)


def task_record(algo) -> dict[str, str]:
    """What config.json's ``tasks`` says: the tasks the run trains on and those each evaluation runs
    (``mtbench.task.describe_tasks``), so a run on other tasks than its config implies is told apart."""
    return {"trained": describe_tasks(algo.train_tasks), "evaluated_train": describe_tasks(algo.eval_train_tasks),
            "evaluated_test": describe_tasks(algo.eval_test_tasks)}


def _record_tasks(run_dir: Path, algo) -> None:
    """Write ``tasks`` into config.json (a run made before it existed gets it when resumed); a resumed run whose
    algorithm would now train or evaluate other tasks than it did is refused."""
    path = run_dir / "config.json"
    config = json.loads(path.read_text())
    now = task_record(algo)
    if config.get("tasks", now) != now:
        raise RunError(f"{run_dir} trained and evaluated on {config['tasks']}, but this version would use {now}; "
                       "resume it with the version that made it")
    if "tasks" not in config:
        config["tasks"] = now
        _write_json(path, config)


def train(algorithm_cls, cfg, *, env_id: str, seed: int, preset: str, out: str | Path, resume: bool = False,
          stat_names: list[str], progress_bar: bool = True) -> Path:
    """Train ``algorithm_cls`` into run folder ``out`` (new), or continue it (``resume``)."""
    run_dir = Path(out)
    used = _device_used(cfg)  # before anything is written: no CUDA device is an error, not a half-made folder
    if not resume:
        run_dir.mkdir(parents=True, exist_ok=True)
    with locked(run_dir):
        return _train(algorithm_cls, cfg, env_id=env_id, seed=seed, preset=preset, run_dir=run_dir, resume=resume,
                      stat_names=stat_names, progress_bar=progress_bar, used=used)


def locked(run_dir: Path):
    """Hold the run folder's lock (``train.lock``, :func:`mtbench.locks.pid_lock`) for the body; a RunError if
    another process holds it, before anything is read or written."""
    return pid_lock(run_dir / LOCK, lambda holder: RunError(
        f"{run_dir} is in use by another mtbench train (pid {holder}); wait for it to end, or pass another --out"))


def _train(algorithm_cls, cfg, *, env_id: str, seed: int, preset: str, run_dir: Path, resume: bool,
           stat_names: list[str], progress_bar: bool, used) -> Path:
    if not resume:
        if (run_dir / "config.json").exists():
            raise RunError(f"{run_dir} already holds a run; use --resume {run_dir} or another --out")
        config = {"algo": algorithm_cls.name, "env": env_id, "seed": seed, "preset": preset,
                  "config": dataclasses.asdict(cfg), "versions": _versions(), "git_commit": _git_commit()}
        if used is not None:
            config["devices"] = [{"from_iteration": 0, "asked": cfg.device, "used": used}]
        config["machines"] = [{"from_iteration": 0, **_machine(used)}]
        _write_json(run_dir / "config.json", config)
    torch.manual_seed(seed)
    algo = algorithm_cls(env_id, cfg, seed)
    try:
        _record_tasks(run_dir, algo)
        refs_path = run_dir / "references.json"
        if refs_path.exists():
            refs = json.loads(refs_path.read_text())
        else:
            refs = reference_returns(env_id, cfg.reward_mode, algo.eval_test_tasks, cfg.max_path_length)
            if refs is not None:
                _write_json(refs_path, refs, sort_keys=False)
        run = Run(run_dir, _columns(_split_types(algo.dist), refs is not None, stat_names))
        start, elapsed = 0, 0.0
        state = load_checkpoint(run_dir) if resume else None
        if state is not None:
            if state["algorithm"] != algorithm_cls.name:
                raise RunError(f"checkpoint of {state['algorithm']!r}, not {algorithm_cls.name!r}")
            algo.load_state_dict(state["state"])
            start, elapsed = int(state["iteration"]) + 1, float(state["time_total_s"])
        if resume:
            _record_device(run_dir, cfg, start, used)
            _record_machine(run_dir, start, used)
        run.truncate_to(start - 1, lambda it: keeps_episodes(cfg, it))
        if cfg.keep_episodes_per_type > 0 and not run.has_oracle_episodes():
            kept = episodes.kept_tasks(algo.eval_test_tasks, algo.dist.test_types, cfg.keep_episodes_per_type)
            lines = oracle_episodes(env_id, cfg.reward_mode, algo.eval_test_tasks, kept, cfg.max_path_length)
            if lines:
                run.add_oracle_episodes(lines)
        _loop(algo, cfg, run, start, elapsed, refs, progress_bar)
    finally:
        algo.close()
    return run_dir


def _tensorboard(run_dir: Path):
    """A SummaryWriter into ``run_dir/tensorboard`` when the tensorboard package is installed, else None."""
    try:
        from torch.utils.tensorboard import SummaryWriter
    except ImportError:
        return None
    return SummaryWriter(str(run_dir / "tensorboard"))


def _loop(algo, cfg, run: Run, start: int, elapsed: float, refs: dict | None, progress_bar: bool) -> None:
    try:
        from tqdm import tqdm
    except ImportError:  # pragma: no cover
        tqdm = None
    writer = _tensorboard(run.dir)
    iterations = range(start, cfg.num_iterations)
    bar = tqdm(iterations, initial=start, total=cfg.num_iterations, desc=algo.name, disable=None if progress_bar else True) \
        if tqdm is not None else iterations
    for it in bar:
        t0 = time.perf_counter()
        stats = algo.iteration(it)
        last = it == cfg.num_iterations - 1
        records, t_eval = [], 0.0
        if (it + 1) % cfg.eval_every == 0 or last:
            t1 = time.perf_counter()
            records = [{"iteration": it, **r} for r in algo.evaluate(it, keep_episodes=keeps_episodes(cfg, it))]
            t_eval = time.perf_counter() - t1
        kept = [r.pop("episodes") for r in records if "episodes" in r]
        elapsed += time.perf_counter() - t0
        row = {"iteration": it, "env_steps": algo.env_steps, "grad_steps": algo.grad_steps,
               "time_total_s": round(elapsed, 3), "time_eval_s": round(t_eval, 3), **stats}
        if records:
            row.update(_summary(records, _split_types(algo.dist), refs))
        for key in ("time_collect_s", "time_train_s"):
            row[key] = round(row[key], 3)
        run.append(row, records, kept)
        if writer is not None:
            for key, value in row.items():
                if key != "iteration" and isinstance(value, (int, float)) and math.isfinite(value):
                    writer.add_scalar(key, value, it)
            writer.flush()
        if (it + 1) % cfg.checkpoint_every == 0 or last:
            save_checkpoint(run.dir, {"algorithm": algo.name, "iteration": it, "time_total_s": elapsed,
                                      "state": algo.state_dict()})
        if records and tqdm is not None and hasattr(bar, "set_postfix"):
            bar.set_postfix(test=f"{row['return_test']:.1f}", train=f"{row['return_train']:.1f}")
    if writer is not None:
        writer.close()


def read_config(run_dir: str | Path) -> dict:
    path = Path(run_dir) / "config.json"
    if not path.exists():
        raise RunError(f"{run_dir} is not a run folder: no config.json")
    try:
        config = json.loads(path.read_text())
    except json.JSONDecodeError as error:
        raise RunError(f"{path} is corrupt: {error}") from error
    if not isinstance(config, dict):
        raise RunError(f"{path} is corrupt: a JSON object is expected, got {type(config).__name__}")
    missing = [k for k in ("algo", "env", "seed", "preset", "config") if k not in config]
    if missing:
        raise RunError(f"{path} lacks {missing}")
    if not isinstance(config["config"], dict):
        raise RunError(f"{path} is corrupt: 'config' must be an object of field values, got {config['config']!r:.80}")
    return config


def evaluate_run(algorithm_cls, cfg, run_dir: str | Path) -> list[dict]:
    """Load a run's last checkpoint and evaluate it once; the records are also written to eval_final.jsonl."""
    run_dir = Path(run_dir)
    config = read_config(run_dir)
    state = load_checkpoint(run_dir)
    if state is None:
        raise RunError(f"{run_dir} has no checkpoint to evaluate yet")
    algo = algorithm_cls(config["env"], cfg, config["seed"])
    try:
        algo.load_state_dict(state["state"])
        records = [{"iteration": int(state["iteration"]), **r} for r in algo.evaluate(int(state["iteration"]))]
    finally:
        algo.close()
    with open(run_dir / "eval_final.jsonl", "w") as f:
        for record in records:
            f.write(json.dumps(record, sort_keys=True) + "\n")
    return records


@dataclasses.dataclass(frozen=True)
class AgentPlugin:
    """What ``mtbench train``/``eval``/``render`` find through the ``mtbench.agents`` entry-point group."""

    name: str
    algorithm: type
    make_config: Callable
    config_class: type
    stat_names: tuple[str, ...]

    def train(self, env_id: str, preset: str, seed: int, out: str | Path, overrides: dict[str, str]) -> Path:
        cfg = self.make_config(env_id, preset, overrides)
        return train(self.algorithm, cfg, env_id=env_id, seed=seed, preset=preset, out=out,
                     stat_names=list(self.stat_names))

    def config_of(self, run_dir, device: str | None = None) -> tuple[dict, object]:
        """A run folder's config.json and its config object, checked against this agent; ``device``
        replaces the config's for this use only (evaluating a GPU run on a CPU).

        A config.json without ``device`` (a run made before the field existed) ran on the CPU and
        reads as ``"cpu"``, not the field's default ``"auto"``: on a GPU machine ``auto`` would move
        it to CUDA, with its generator reseeded, without anyone asking."""
        config = read_config(run_dir)
        if config["algo"] != self.name:
            raise RunError(f"{run_dir} is a {config['algo']!r} run, not {self.name!r}")
        known = {f.name for f in dataclasses.fields(self.config_class)}
        if "device" in known:
            config["config"].setdefault("device", "cpu")
        unknown = sorted(set(config["config"]) - known)
        if unknown:
            raise RunError(f"{run_dir}/config.json has fields this version does not know: {unknown}")
        values = {**config["config"], **({} if device is None else {"device": device})}
        return config, self.config_class(**values)

    def resume(self, run_dir: str | Path, num_iterations: int | None = None, device: str | None = None) -> Path:
        """Continue a run from its last checkpoint, optionally extended to ``num_iterations``, optionally
        on another ``device`` (which the config then asks for; ``devices`` in config.json records the change).

        Extending changes nothing else: with evaluation and training randomness independent, a
        run extended from 60 to 120 iterations is the run that was asked for 120 from the start.
        """
        config, cfg = self.config_of(run_dir)
        changed = False
        if num_iterations is not None and num_iterations != cfg.num_iterations:
            if num_iterations < cfg.num_iterations:
                raise RunError(f"a run can be extended, not shortened: it has num_iterations "
                               f"{cfg.num_iterations}, asked for {num_iterations}")
            config.setdefault("extended", []).append({"from": cfg.num_iterations, "to": num_iterations})
            config["config"]["num_iterations"] = num_iterations
            changed = True
        if device is not None and device != config["config"].get("device"):
            config["config"]["device"] = device
            changed = True
        if changed:
            cfg = self.config_class(**config["config"])  # checks the new values before anything is written
            _device_used(cfg)
            path = Path(run_dir) / "config.json"
            _write_json(path, config)
        return train(self.algorithm, cfg, env_id=config["env"], seed=config["seed"], preset=config["preset"],
                     out=run_dir, resume=True, stat_names=list(self.stat_names))

    def load(self, run_dir: str | Path, device: str | None = None):
        """The run's algorithm restored from its last checkpoint (on ``device``, default the config's),
        and that checkpoint's iteration."""
        config, cfg = self.config_of(run_dir, device)
        state = load_checkpoint(Path(run_dir))
        if state is None:
            raise RunError(f"{run_dir} has no checkpoint (its small files alone cannot be replayed)")
        algo = self.algorithm(config["env"], cfg, config["seed"])
        algo.load_state_dict(state["state"])
        return algo, int(state["iteration"])

    def evaluate(self, run_dir: str | Path, device: str | None = None) -> list[dict]:
        _, cfg = self.config_of(run_dir, device)
        return evaluate_run(self.algorithm, cfg, run_dir)

    def render(self, run_dir: str | Path, out: str | Path | None = None, tasks: list[int] | None = None, *,
               every: int | None = None, size: int = 240, device: str | None = None) -> dict:
        """Videos and filmstrips of the last checkpoint's meta-test episodes (:mod:`baselines.render`); the index."""
        from baselines import render  # matplotlib and ffmpeg only for a render, not for every training process

        return render.render_run(self, run_dir, out, tasks, every=every, size=size, device=device)
