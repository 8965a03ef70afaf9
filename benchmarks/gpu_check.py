"""The baselines on a CUDA device: placement, kill and resume across devices, speed, a paper iteration.

Run from a source checkout, with whatever torch (2.6 or newer) the machine has; mtbench itself is
not installed, only ``mujoco==3.3.0`` and ``gymnasium`` may have to be (``pip install
mujoco==3.3.0 'gymnasium>=1.4,<1.5'``)::

    python benchmarks/gpu_check.py

It prints one table (and a line per check on stderr as it goes):

1. ``tests/baselines/test_devices.py``'s placement tests with ``device="cuda"``: every tensor and
   generator of a gradient step, of the codes, and of a whole smoke iteration and evaluation, on
   the GPU; host data entering it only through the one copy.
2. Per agent, a ``smoke`` run on CUDA killed (SIGKILL, a subprocess) after two iterations and
   resumed on CUDA, which must give the uninterrupted run's ``progress.csv`` and ``eval.jsonl``;
   the same killed run resumed on the CPU, which must keep the rows before the kill and go on;
   and a CPU run resumed on CUDA. These runs use torch's deterministic algorithms (with
   ``CUBLAS_WORKSPACE_CONFIG=:4096:8``), without which CUDA's atomic adds (the backward of an
   indexing op) make two runs of one seed differ in the last bits. A subprocess that ends by
   itself, or writes no two rows in 90 s, is a FAIL with its log's last lines.
3. Gradient steps per second of each agent at the ``paper`` preset's sizes on
   ``mtbench/WheelDirGoal-v0``, host sampling and the copy included: CPU fp32 (with the preset's
   two threads and with every core this process may use), CUDA fp32 and CUDA bf16, in this one
   process.
4. One ``paper`` PEARL iteration on ``mtbench/WheelDirGoal-v0`` on CUDA, split into collection,
   training, evaluation and the checkpoint (one timed, scaled by size), and what 500 iterations take.

Nothing renders: ``MUJOCO_GL`` is ``disable`` unless set, so ``import mujoco`` needs no GL library.

Without a CUDA device it says so and exits 0. It exits 1 if a check failed. About 5 minutes on an
H100 machine (the budget is 8).
"""

from __future__ import annotations

import csv
import inspect
import json
import math
import os
import shutil
import signal
import statistics
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
os.environ.setdefault("CUBLAS_WORKSPACE_CONFIG", ":4096:8")  # before CUDA starts: deterministic cuBLAS in section 2
# Nothing here renders: with MuJoCo's GL off, ``import mujoco`` loads no PyOpenGL or libEGL, which bare CUDA
# containers often lack (mtbench's own default of egl applies only where MUJOCO_GL is unset).
os.environ.setdefault("MUJOCO_GL", "disable")

import torch  # noqa: E402

ENV = "mtbench/WheelDirGoal-v0"
DEVICE = "cuda"  # what every check runs on (and what the speed table compares with the CPU)
PRESET = "paper"  # the sizes of sections 3 and 4
SPEED_SECONDS, SPEED_STEPS = {"cpu": 2.0, "cuda": 1.0}, {"cpu": 3, "cuda": 30}  # at least this long and this many
PAPER_INITIAL_STEPS, PAPER_TRAIN_STEPS = 200, 200  # measured in section 4, then scaled to the preset's
AGENTS = ("pearl", "modular-pearl", "known-task-sac")
MODULES = {"pearl": "pearl", "modular-pearl": "modular_pearl", "known-task-sac": "known_task_sac"}
rows: list[tuple[str, str, str, str]] = []  # (section, check, result, detail)


def report(section: str, check: str, result: str, detail: str = "") -> None:
    rows.append((section, check, result, detail))
    print(f"[{section}] {check}: {result} {detail}", file=sys.stderr, flush=True)


def _first_line(error: BaseException) -> str:
    """``Type: first line of the message`` (an empty message included), at most 200 characters of it."""
    return f"{type(error).__name__}: {(str(error).splitlines() or [''])[0][:200]}"


def table() -> str:
    header = ("section", "check", "result", "detail")
    lines = ["| " + " | ".join(header) + " |", "| " + " | ".join("---" for _ in header) + " |"]
    return "\n".join(lines + ["| " + " | ".join(cell.replace("|", "/") for cell in row) + " |" for row in rows])


def preflight() -> None:
    """Exit 0 without a CUDA device, 1 without what the checks need (saying what is missing)."""
    if not torch.cuda.is_available():
        build = "a CPU-only build" if torch.version.cuda is None else f"built for CUDA {torch.version.cuda}"
        print(f"gpu_check: no CUDA device (torch {torch.__version__}, {build}); nothing to check here.")
        sys.exit(0)
    if sys.version_info < (3, 11):
        print(f"gpu_check: Python {sys.version.split()[0]}; mtbench needs 3.11 or newer.")
        sys.exit(1)
    version = tuple(int(p) for p in torch.__version__.split("+")[0].split(".")[:2])
    if version < (2, 6):
        print(f"gpu_check: torch {torch.__version__} is older than 2.6, which the baselines need.")
        sys.exit(1)
    try:
        import gymnasium  # noqa: F401
        import mujoco
    except Exception as error:  # missing, or failing at import (a GL backend MUJOCO_GL names that is not there)
        print(f"gpu_check: importing gymnasium and mujoco failed: {type(error).__name__}: {error} "
              f"(pip install mujoco==3.3.0 'gymnasium>=1.4,<1.5'; MUJOCO_GL={os.environ.get('MUJOCO_GL')})")
        sys.exit(1)
    if mujoco.__version__ != "3.3.0":
        print(f"gpu_check: warning: mujoco {mujoco.__version__}, mtbench's envs are built for 3.3.0", file=sys.stderr)
    name = torch.cuda.get_device_name()
    print(f"gpu_check: {name}, torch {torch.__version__} (CUDA {torch.version.cuda}), mujoco {mujoco.__version__}, "
          f"{_cores()} CPU cores for this process", file=sys.stderr)


def _cores() -> int:
    """The CPUs this process may run on (the container's, not the host's that os.cpu_count() gives)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


# ----------------------------------------------------------------------------------- 1. placement
def placement_tests() -> None:
    from tests.baselines import test_devices

    for test in test_devices.GPU_CHECKS:
        kwargs = {"device": DEVICE} if "device" in inspect.signature(test).parameters else {}
        start = time.perf_counter()
        try:
            test(**kwargs)
            report("placement", test.__name__.removeprefix("test_"), "PASS", f"{time.perf_counter() - start:.1f} s")
        except Exception as error:  # a failed check is a row of the table, not the end of the script
            first = str(error).strip().splitlines()[:3]
            report("placement", test.__name__.removeprefix("test_"), "FAIL", f"{type(error).__name__}: {' / '.join(first)}")


# ------------------------------------------------------------------------------ 2. kill and resume
def _plugin(agent: str):
    import importlib
    return importlib.import_module(f"baselines.{MODULES[agent]}").plugin


def _rows(run: Path) -> list[dict]:
    with open(run / "progress.csv", newline="") as f:
        return [{k: v for k, v in r.items() if not k.startswith("time_")} for r in csv.DictReader(f)]


def _evals(run: Path) -> list[str]:
    return (run / "eval.jsonl").read_text().splitlines()


def _difference(a: list[dict], b: list[dict]) -> str:
    """Where two progress tables first differ, and by how much at most (numeric columns)."""
    if len(a) != len(b):
        return f"{len(a)} rows against {len(b)}"
    worst, where = 0.0, None
    for i, (ra, rb) in enumerate(zip(a, b)):
        for key in ra:
            if ra[key] != rb.get(key):
                try:
                    gap = abs(float(ra[key]) - float(rb[key]))
                except ValueError:
                    gap = math.inf
                where = where or f"row {i} {key}"
                worst = max(worst, gap)
    return "identical" if where is None else f"first differs at {where}, max |difference| {worst:.3g}"


KILL_DEADLINE_S = 90  # a smoke run writes its first rows in seconds; a hung one must not eat the 8-minute budget


def _log_tail(log: Path, lines: int = 5) -> str:
    try:
        tail = log.read_text(errors="replace").strip().splitlines()[-lines:]
    except OSError as error:
        return f"(log unreadable: {error})"
    return " / ".join(line.strip()[:200] for line in tail) or "(log empty)"


def _killed_run(agent: str, out: Path, iterations: int, kill_after: int) -> tuple[bool, str]:
    """A CUDA smoke run in a subprocess, SIGKILLed once ``kill_after`` progress rows are written.

    (True, "killed") then; (False, why, with the log's last lines) if it ended by itself or had not
    written the rows within KILL_DEADLINE_S (it is killed then), which leaves nothing to resume."""
    code = ("import sys, torch\n"
            f"sys.path.insert(0, {str(ROOT)!r})\n"
            "torch.use_deterministic_algorithms(True, warn_only=True)\n"
            f"from baselines import {MODULES[agent]} as m\n"
            f"m.plugin.train({ENV!r}, 'smoke', 0, {str(out)!r}, {{'num_iterations': '{iterations}', 'device': {DEVICE!r}}})\n")
    log_path = out.parent / f"{out.name}.log"
    progress = out / "progress.csv"
    with open(log_path, "w") as log:
        proc = subprocess.Popen([sys.executable, "-c", code], stdout=log, stderr=subprocess.STDOUT, cwd=out.parent)
        deadline, written = time.time() + KILL_DEADLINE_S, False
        while time.time() < deadline and proc.poll() is None:
            if progress.exists() and len(progress.read_text().splitlines()) > kill_after:
                written = True
                break
            time.sleep(0.02)
        ended = proc.poll() is not None
        if not ended:
            os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
    if ended:
        return False, f"the subprocess ended by itself (code {proc.returncode}) before the kill; log: " \
                      f"{_log_tail(log_path)}"
    if not written:
        return False, f"no {kill_after} progress rows in {KILL_DEADLINE_S} s, killed; log: {_log_tail(log_path)}"
    return True, "killed"


def resume_checks(work: Path) -> None:
    iterations = 4
    torch.use_deterministic_algorithms(True, warn_only=True)
    try:
        for agent in AGENTS:
            plugin, overrides = _plugin(agent), {"num_iterations": str(iterations), "device": DEVICE}
            try:
                with warnings.catch_warnings(record=True) as caught:
                    warnings.simplefilter("always")
                    reference = plugin.train(ENV, "smoke", 0, work / f"{agent}-reference", overrides)
                    killed = work / f"{agent}-killed"
                    was_killed, how = _killed_run(agent, killed, iterations, kill_after=2)
                    if not was_killed:  # nothing to resume: the three checks of this agent are one FAIL
                        report("resume", f"{agent}: cuda, killed, resumed on cuda", "FAIL", how)
                        continue
                    on_cpu = work / f"{agent}-on-cpu"
                    shutil.copytree(killed, on_cpu)
                    plugin.resume(killed)
                nondeterministic = sorted({str(w.message).split(".")[0][:80] for w in caught
                                           if "deterministic" in str(w.message)})
                same = _difference(_rows(killed), _rows(reference))
                ok = same == "identical" and _evals(killed) == _evals(reference)
                detail = f"{how}, resumed on cuda: {same}" + (f"; nondeterministic ops: {nondeterministic}"
                                                              if nondeterministic else "")
                report("resume", f"{agent}: cuda, killed, resumed on cuda", "PASS" if ok else "FAIL", detail)

                kept = len(_rows(on_cpu))  # rows up to the kill's checkpoint, all run on CUDA
                plugin.resume(on_cpu, device="cpu")
                got, ref = _rows(on_cpu), _rows(reference)
                config = json.loads((on_cpu / "config.json").read_text())
                structure = [(r["iteration"], r["env_steps"], r["grad_steps"]) for r in got]
                finite = all(math.isfinite(float(v)) for r in got for k, v in r.items() if k.startswith("loss_") and v)
                ok = (got[:kept - 1] == ref[:kept - 1] and structure == [(r["iteration"], r["env_steps"], r["grad_steps"])
                                                                        for r in ref] and finite
                      and [d["used"] for d in config["devices"]] == [config["devices"][0]["used"], "cpu"])
                report("resume", f"{agent}: that run resumed on cpu", "PASS" if ok else "FAIL",
                       f"devices {[(d['from_iteration'], d['used']) for d in config['devices']]}, "
                       f"{len(got)} rows, losses finite: {finite}")

                from_cpu = plugin.train(ENV, "smoke", 0, work / f"{agent}-from-cpu",
                                        {"num_iterations": "2", "device": "cpu"})
                plugin.resume(from_cpu, num_iterations=iterations, device=DEVICE)
                got = _rows(from_cpu)
                config = json.loads((from_cpu / "config.json").read_text())
                ok = len(got) == iterations and config["devices"][-1]["used"].startswith(DEVICE)
                report("resume", f"{agent}: cpu run resumed on cuda", "PASS" if ok else "FAIL",
                       f"devices {[(d['from_iteration'], d['used']) for d in config['devices']]}, {len(got)} rows")
            except Exception as error:
                report("resume", agent, "FAIL", _first_line(error))
    finally:
        torch.use_deterministic_algorithms(False)


# --------------------------------------------------------------------------------------- 3. speed
def _steps_per_second(algo, device: torch.device, min_seconds: float, min_steps: int) -> float:
    sync = (lambda: torch.cuda.synchronize(device)) if device.type == "cuda" else (lambda: None)
    for _ in range(3):  # warm-up: kernels, caches, the pinned buffers
        algo.gradient_step()
    sync()
    steps, start = 0, time.perf_counter()
    while steps < min_steps or time.perf_counter() - start < min_seconds:
        algo.gradient_step()
        steps += 1
    sync()
    return steps / (time.perf_counter() - start)


def speed() -> None:
    from baselines import known_task_sac, modular_pearl, pearl
    from tests.baselines.test_devices import fill_buffers

    made = {"pearl": (pearl.PEARL, pearl.make_config), "modular-pearl": (modular_pearl.ModularPEARL, modular_pearl.make_config),
            "known-task-sac": (known_task_sac.KnownTaskSAC, known_task_sac.make_config)}
    cores = _cores()
    settings = [("cpu fp32, 2 threads", "cpu", "fp32", 2)]  # the preset's num_threads
    settings += [(f"cpu fp32, {cores} threads", "cpu", "fp32", cores)] if cores > 2 else []
    settings += [("cuda fp32", DEVICE, "fp32", 2), ("cuda bf16", DEVICE, "bf16", 2)]
    for agent in AGENTS:
        cls, make_config = made[agent]
        rates = {}
        for label, device, precision, threads in settings:
            cfg = make_config(ENV, PRESET, {"device": device, "precision": precision})
            algo = cls(ENV, cfg, 0)
            try:
                fill_buffers(algo, n=cfg.batch_size)
                torch.set_num_threads(threads)
                kind = "cpu" if label.startswith("cpu") else "cuda"
                rates[label] = _steps_per_second(algo, algo.device, SPEED_SECONDS[kind], SPEED_STEPS[kind])
            finally:
                algo.close()
        best_cpu = max(v for k, v in rates.items() if k.startswith("cpu"))
        detail = ", ".join(f"{k} {v:.1f}" for k, v in rates.items())
        report("speed", f"{agent}: paper gradient steps/s", "",
               f"{detail}; cuda fp32 / best cpu {rates['cuda fp32'] / best_cpu:.1f}x, "
               f"bf16 / fp32 on cuda {rates['cuda bf16'] / rates['cuda fp32']:.2f}")
    torch.set_num_threads(2)


# ------------------------------------------------------------------------------- 4. paper iteration
def _buffer_bytes(algo) -> int:
    """The bytes of the replay buffers' stored transitions, as a checkpoint holds them."""
    return sum(array[:b.size].nbytes for replay in (algo.replay, algo.enc_replay) for b in replay.buffers
               for array in b.data.values())


def paper_iteration() -> None:
    """A paper PEARL iteration on CUDA, timed in parts: the initial collection (measured at
    PAPER_INITIAL_STEPS per task and scaled to the preset's 2000), the collection of one iteration
    (the preset's amounts), gradient steps (PAPER_TRAIN_STEPS, scaled to the preset's 4000), one
    evaluation (the preset's protocol) and one checkpoint.

    The checkpoint (``runner.save_checkpoint`` of ``state_dict()``, as the runner writes it after
    every iteration: the device-to-host copy, the whole replay buffers, fsync) grows with the
    buffers, so one is timed and the run's are scaled by size: the networks' and optimisers' bytes
    as measured, the buffers' as the paper preset fills them (its initial collection, then what one
    iteration's collection adds, measured), at the measured bytes per second."""
    from baselines import pearl, runner

    cfg = pearl.make_config(ENV, PRESET, {"device": DEVICE, "num_initial_steps": str(PAPER_INITIAL_STEPS)})
    paper = pearl.make_config(ENV, PRESET)
    algo = pearl.PEARL(ENV, cfg, 0)
    try:
        torch.set_num_threads(1)  # as PEARL.iteration collects
        start = time.perf_counter()
        algo.initial_collection()
        initial = (time.perf_counter() - start) * paper.num_initial_steps / cfg.num_initial_steps
        initial_bytes = _buffer_bytes(algo)
        collects = []
        for _ in range(2):
            start = time.perf_counter()
            algo.collect_iteration()
            collects.append(time.perf_counter() - start)
        collect = statistics.median(collects)
        added_bytes = (_buffer_bytes(algo) - initial_bytes) / len(collects)
        torch.set_num_threads(cfg.num_threads)
        algo.train_steps(PAPER_TRAIN_STEPS // 10)  # warm-up
        start = time.perf_counter()
        algo.train_steps(PAPER_TRAIN_STEPS)  # ends with the losses' copy to the host: the device has finished
        per_step = (time.perf_counter() - start) / PAPER_TRAIN_STEPS
        train = per_step * paper.num_train_steps_per_itr
        start = time.perf_counter()
        algo.evaluate(0)
        evaluate = time.perf_counter() - start
        saved = Path.cwd() / "paper-checkpoint"  # the work folder: this machine's temporary directory
        start = time.perf_counter()
        runner.save_checkpoint(saved, {"algorithm": algo.name, "iteration": 0, "time_total_s": 0.0,
                                       "state": algo.state_dict()})
        save = time.perf_counter() - start
        file_bytes = (saved / runner.CHECKPOINT).stat().st_size
        fixed_bytes = max(file_bytes - _buffer_bytes(algo), 0)  # networks, optimisers, RNG states, pickling
        shutil.rmtree(saved)
    finally:
        algo.close()
    per_byte = save / file_bytes
    paper_initial_bytes = initial_bytes * paper.num_initial_steps / cfg.num_initial_steps
    sizes = [fixed_bytes + paper_initial_bytes + added_bytes * (it + 1) for it in range(paper.num_iterations)
             if (it + 1) % paper.checkpoint_every == 0 or it == paper.num_iterations - 1]
    checkpoints = per_byte * sum(sizes)
    iteration = collect + train + evaluate / paper.eval_every + checkpoints / paper.num_iterations
    run = initial + paper.num_iterations * iteration
    report("paper iteration", f"PEARL on {ENV}, {DEVICE} fp32", "",
           f"collection {collect:.1f} s, training {train:.1f} s ({paper.num_train_steps_per_itr} steps, "
           f"{1 / per_step:.0f}/s), evaluation {evaluate:.1f} s (every {paper.eval_every}), checkpoint "
           f"{save:.2f} s for {file_bytes / 1e6:.0f} MB measured, scaled by size to {sizes[0] / 1e6:.0f}-"
           f"{sizes[-1] / 1e6:.0f} MB: {checkpoints / paper.num_iterations:.1f} s an iteration on average; "
           f"{iteration:.1f} s an iteration; initial collection {initial:.0f} s (scaled from "
           f"{cfg.num_initial_steps} steps a task); {paper.num_iterations} iterations about {run / 3600:.1f} h")


def main() -> int:
    preflight()
    start = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="mtbench-gpu-check-") as work:
        os.chdir(work)  # MuJoCo writes MUJOCO_LOG.TXT into the working directory
        for name, part in (("placement", placement_tests), ("resume", lambda: resume_checks(Path(work))),
                           ("speed", speed), ("paper iteration", paper_iteration)):
            try:
                part()
            except Exception as error:
                report(name, "(section)", "FAIL", _first_line(error))
        os.chdir(ROOT)
    print(table())
    failed = sum(r[2] == "FAIL" for r in rows)
    print(f"\n{torch.cuda.get_device_name()}, torch {torch.__version__}: {failed} check(s) failed, "
          f"{time.perf_counter() - start:.0f} s")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
