"""Device placement, checked without a GPU (and with one: ``benchmarks/gpu_check.py`` runs these on CUDA).

On a CPU-only machine a placement mistake fails nothing by itself: the CPU is the default device,
the host and the agent's device at once. A tensor made on the default device inside the update, a
batch left in host memory, a generator made for the CPU: each works here and breaks on a GPU. So
these tests make the agent's device differ from the default one, and a torch function mode
(:class:`DeviceRecorder`) looks at every tensor and generator the agent's code makes or uses:

- gradient steps and posteriors on ``meta``, torch's device of shapes without data (every op
  runs, none computes), with the CPU as the default device: host data that was never moved and a
  tensor made without naming its device are CPU tensors among meta ones;
- collection, training (Modular PEARL's annealing needs real numbers) and evaluation on the CPU
  under a *default* device of ``meta``: a tensor made without naming its device is a meta tensor.

In both, host data may enter torch only inside ``devices.HostToDevice`` (so a batch converted with
``torch.from_numpy`` and used as it is fails even where host and device are one), and every random
draw must come from a generator made by ``devices.generator`` for the agent's device.

Each test takes ``device``; the GPU check calls them with ``"cuda"``, where the same rules meet a
real device. No pytest here, so the GPU check needs none.
"""

from __future__ import annotations

import contextlib
import csv
import json
import os
import shutil
import sys
import weakref
from pathlib import Path
from unittest import mock

import numpy as np
import torch
from torch.overrides import TorchFunctionMode
from torch.utils._pytree import tree_leaves

from baselines import devices, known_task_sac, modular_pearl, pearl, runner
from mtbench.cli import main

ENV = "mtbench/PointDirGoal-v0"
AGENTS = {"pearl": (pearl.PEARL, pearl.make_config), "modular-pearl": (modular_pearl.ModularPEARL, modular_pearl.make_config),
          "known-task-sac": (known_task_sac.KnownTaskSAC, known_task_sac.make_config)}
PLUGINS = {"pearl": pearl.plugin, "modular-pearl": modular_pearl.plugin, "known-task-sac": known_task_sac.plugin}
_ROOT = str(Path(__file__).resolve().parents[2])
_TORCH_DIR = os.path.dirname(torch.__file__) + os.sep
_OPTIM_DIR = os.path.join(_TORCH_DIR, "optim") + os.sep
_CONVERSIONS = {"from_numpy", "as_tensor", "tensor", "asarray"}


# ------------------------------------------------------------------------------------- the recorder
class DeviceRecorder(TorchFunctionMode):
    """Every torch call's tensors and generators, checked against the placement rules; ``problems`` lists
    what broke them, each with the line of the agent's code that made the call.

    A tensor must be on ``device``, or on the host by an explicit copy (a ``.cpu()`` result, or made
    from such results only). Host data becomes a tensor only inside ``HostToDevice``. A generator must
    be one of ``generators`` (those ``devices.generator`` made) and on ``device``. Calls from inside
    torch's optimisers are theirs, not the agents' (non-fused Adam keeps its step count on the CPU).
    ``torch.from_numpy`` never reaches a function mode, so it is wrapped while recording.
    """

    def __init__(self, device: torch.device, generators: list):
        super().__init__()
        self.device, self.generators = torch.device(device), generators
        self.host: weakref.WeakValueDictionary = weakref.WeakValueDictionary()  # id -> host tensor
        self.problems: list[str] = []
        self.calls = 0

    def __torch_function__(self, func, types, args=(), kwargs=None):
        kwargs = kwargs or {}
        out = func(*args, **kwargs)
        self.calls += 1
        name = getattr(func, "__name__", str(func))
        inputs = [x for x in tree_leaves((args, kwargs)) if isinstance(x, torch.Tensor)]
        outputs = [x for x in tree_leaves(out) if isinstance(x, torch.Tensor)]
        gens = [x for x in tree_leaves((args, kwargs)) if isinstance(x, torch.Generator)]
        to_host = name == "cpu" or (name == "to" and all(t.device.type == "cpu" for t in outputs))
        if to_host or (inputs and all(id(t) in self.host for t in inputs)):
            for t in outputs:
                self.host[id(t)] = t
        found = []
        if name in _CONVERSIONS and args and not isinstance(args[0], torch.Tensor):
            found.append(f"torch.{name} made host data a tensor outside HostToDevice (it stays on the host)")
        for t in inputs + outputs:
            if t.device != self.device and id(t) not in self.host:
                found.append(f"{name} {'made' if any(t is o for o in outputs) else 'was given'} a tensor on "
                             f"{t.device}, the agent's device is {self.device}")
                break
        for g in gens:
            if not any(g is made for made in self.generators):
                found.append(f"{name} drew from a generator not made by devices.generator (on {g.device})")
            elif g.device != self.device:
                found.append(f"{name} drew from a generator on {g.device}, the agent's device is {self.device}")
        if found:
            origin = _origin(sys._getframe(1))
            if origin is not None:
                self.problems += [f"{origin}: {what}" for what in found]
        return out

    def __enter__(self):
        real = self._real_from_numpy = torch.from_numpy

        def from_numpy(array):
            origin = _origin(sys._getframe(1))
            if origin is not None:
                self.problems.append(f"{origin}: torch.from_numpy made host data a tensor outside HostToDevice "
                                     f"(it stays on the host)")
            return real(array)

        torch.from_numpy = from_numpy
        return super().__enter__()

    def __exit__(self, kind, error, traceback):
        torch.from_numpy = self._real_from_numpy
        super().__exit__(kind, error, traceback)
        if error is not None and self.problems:  # torch refused a misplaced tensor: say what was recorded first
            raise AssertionError(self._report() + f"\nthen: {kind.__name__}: {error}") from error

    def _report(self) -> str:
        unique = list(dict.fromkeys(self.problems))
        return f"{len(unique)} placement problem(s):\n" + "\n".join(unique[:20])

    def check(self) -> None:
        assert self.calls > 0, "nothing was recorded"
        assert not self.problems, self._report()


def _origin(frame) -> str | None:
    """The agent code's line that made the torch call ``frame`` is in (its first frame outside torch and
    this file); None inside HostToDevice or torch's optimisers."""
    origin = None
    while frame is not None:
        code = frame.f_code
        if code is devices.HostToDevice.__call__.__code__ or code.co_filename.startswith(_OPTIM_DIR):
            return None
        if origin is None and not code.co_filename.startswith(_TORCH_DIR) and code.co_filename != __file__:
            origin = f"{os.path.relpath(code.co_filename, _ROOT)}:{frame.f_lineno} ({code.co_name})"
        frame = frame.f_back
    return origin


@contextlib.contextmanager
def placed_on(device: str):
    """Agents made inside run on ``device`` ('meta' included, which no config may ask for); yields the
    list of generators ``devices.generator`` makes meanwhile. On meta there are no generators (torch
    has none there), so draws take None, and Adam is torch's non-fused one (the fused kernel has no
    meta version)."""
    made: list = []
    real_generator, real_adam = devices.generator, pearl.adam
    target = torch.device(device)

    def generator(on, seed):
        if on.type == "meta":
            return None
        made.append(real_generator(on, seed))
        return made[-1]

    def adam(params, lr):
        params = list(params)
        if params and params[0].device.type == "meta":
            return torch.optim.Adam(params, lr=lr)
        return real_adam(params, lr)

    with contextlib.ExitStack() as stack:
        stack.enter_context(mock.patch.object(devices, "generator", generator))
        stack.enter_context(mock.patch.object(pearl, "adam", adam))
        stack.enter_context(mock.patch.object(modular_pearl, "adam", adam))
        if target.type == "meta":
            stack.enter_context(mock.patch.object(devices, "resolve", lambda text: target))
        yield made


def make(name: str, device: str, **overrides):
    cls, make_config = AGENTS[name]
    config_device = "cpu" if device == "meta" else device
    cfg = make_config(ENV, "smoke", {"device": config_device, **{k: str(v) for k, v in overrides.items()}})
    return cls(ENV, cfg, 0)


def fill_buffers(algo, n: int = 32) -> None:
    """Random host transitions in every train task's replay and encoder buffers (shapes are all meta needs)."""
    rng = np.random.default_rng(0)
    for buffers in (algo.replay, algo.enc_replay):
        for b in buffers.buffers:
            b.add(rng.normal(size=(n, algo.obs_dim)), rng.uniform(-1, 1, (n, algo.act_dim)), rng.normal(size=(n, 1)),
                  rng.normal(size=(n, algo.obs_dim)), np.zeros((n, 1)))


def contexts(algo, n: int = 7, count: int = 3) -> list[dict[str, np.ndarray]]:
    rng = np.random.default_rng(1)
    return [{"obs": rng.normal(size=(n, algo.obs_dim)).astype(np.float32),
             "actions": rng.uniform(-1, 1, (n, algo.act_dim)).astype(np.float32),
             "rewards": rng.normal(size=(n, 1)).astype(np.float32),
             "next_obs": rng.normal(size=(n, algo.obs_dim)).astype(np.float32),
             "terminals": np.zeros((n, 1), np.float32)} for _ in range(count)]


def _optimizers(algo) -> list:
    return list(algo.opt._named().values()) + ([algo.graph_opt] if hasattr(algo, "graph_opt") else [])


# -------------------------------------------------------------------------------------------- tests
SHAPES = "meta"  # the device of the shape-only tests on a machine without a GPU
RUNS = "cpu"


def test_gradient_steps_keep_every_tensor_on_the_agents_device(device: str = SHAPES):
    """PEARL (with and without belief supervision) and known-task SAC: a whole gradient step, from the
    host buffers through the one copy to the optimiser steps, on the device."""
    for name, overrides in [("pearl", {}), ("pearl", {"task_supervision_weight": 1.0}), ("known-task-sac", {})]:
        with placed_on(device) as made:
            algo = make(name, device, **overrides)
            try:
                fill_buffers(algo)
                with DeviceRecorder(algo.device, made) as recorder:
                    stats = algo.gradient_step()
                recorder.check()
                assert all(v.device == algo.device for v in stats.values()), name
                for opt in _optimizers(algo):
                    for p, state in opt.state.items():
                        assert p.device == algo.device, name
                        assert all(v.device == algo.device for k, v in state.items() if k != "step"), name
            finally:
                algo.close()


def test_codes_and_modular_networks_are_made_on_the_agents_device(device: str = SHAPES):
    """Prior and posterior codes of every agent (Modular PEARL before any annealing scale exists),
    known-task SAC's told codes, and Modular PEARL's graph networks through PEARL's update."""
    for name in AGENTS:
        with placed_on(device) as made:
            algo = make(name, device)
            try:
                fill_buffers(algo)
                with DeviceRecorder(algo.device, made) as recorder:
                    codes = [algo.prior_codes(3)]
                    if name == "known-task-sac":  # told the task: it infers nothing
                        codes.append(algo.task_codes(algo.test_tasks[:3]))
                    else:
                        codes.append(algo.posterior_codes(contexts(algo)))
                    if name == "modular-pearl":
                        indices = [0, 2]
                        inputs = algo.to_device(algo.step_inputs(indices))
                        rows = pearl.encoder_input(inputs["context"], algo.cfg.use_next_obs_in_context)
                        pearl.update(algo.agent, algo.opt, algo.cfg, inputs["batch"], rows, algo.torch_gen,
                                     structures=algo.structures[inputs["index"]])
                recorder.check()
                assert all(c.device == algo.device and c.shape[0] == 3 for c in codes), name
            finally:
                algo.close()


def test_collection_training_and_evaluation_keep_to_the_agents_device(device: str = RUNS):
    """A whole first iteration (initial collection, prior and posterior collection, gradient steps with
    Modular PEARL's annealing) and an evaluation, under a default device that is not the agent's."""
    for name in AGENTS:
        with placed_on(device) as made:
            algo = make(name, device)
            try:
                with torch.device("meta"), DeviceRecorder(algo.device, made) as recorder:
                    algo.iteration(0)
                    algo.evaluate(0)
                recorder.check()
            finally:
                algo.close()


def test_host_to_device_is_one_copy_of_every_array_and_none_on_the_cpu(device: str = SHAPES):
    tree = {"batch": {"obs": np.arange(30, dtype=np.float32).reshape(2, 3, 5), "rewards": np.ones((2, 3, 1), np.float32)},
            "index": np.array([4, 0, 4], np.int64), "first": np.array([True, True, False]),
            "empty": np.zeros((2, 0), np.float32), "scalar": np.array(2.5, np.float32)}
    fields, size = devices.layout(tree)
    assert all(offset % 64 == 0 for *_, offset in fields) and size >= sum(np.asarray(a).nbytes for a in tree["batch"].values())
    buffer = np.zeros(size, np.uint8)
    devices.pack(tree, buffer)
    back = devices.unpack(torch.from_numpy(buffer), fields)
    for key in ("index", "first", "empty", "scalar"):
        assert np.array_equal(back[key].numpy(), tree[key]) and back[key].dtype == torch.from_numpy(tree[key]).dtype
        assert back[key].shape == tree[key].shape
    for key, array in tree["batch"].items():
        assert np.array_equal(back["batch"][key].numpy(), array)

    class CountCopies(TorchFunctionMode):
        copies = 0

        def __torch_function__(self, func, types, args=(), kwargs=None):
            if getattr(func, "__name__", "") in ("to", "copy_", "cuda"):
                CountCopies.copies += 1
            return func(*args, **(kwargs or {}))

    to_device = devices.HostToDevice(torch.device(device))
    for _ in range(3):  # the pinned buffers alternate on CUDA
        with CountCopies():
            moved = to_device(tree)
    assert CountCopies.copies == 3, f"{CountCopies.copies} copies for 3 calls"
    assert moved["batch"]["obs"].device.type == torch.device(device).type and moved["batch"]["obs"].shape == (2, 3, 5)
    assert moved["index"].dtype == torch.int64 and moved["first"].dtype == torch.bool
    assert moved["scalar"].shape == () and moved["empty"].shape == (2, 0)  # shapes as they were, 0-d included
    if device != "meta":
        assert np.array_equal(moved["batch"]["obs"].cpu().numpy(), tree["batch"]["obs"])
        assert np.array_equal(moved["first"].cpu().numpy(), tree["first"])
    on_cpu = devices.HostToDevice(torch.device("cpu"))(tree)
    assert np.shares_memory(on_cpu["batch"]["obs"].numpy(), tree["batch"]["obs"]), "the CPU path copies nothing"
    assert on_cpu["scalar"].shape == () and np.shares_memory(on_cpu["scalar"].numpy(), tree["scalar"])
    assert on_cpu["empty"].shape == (2, 0)


def test_device_field_forms_and_clear_errors():
    for text in ("auto", "cpu", "cuda", "cuda:1"):
        assert pearl.make_config(ENV, "smoke", {"device": text}).device == text  # valid on any machine
    for bad in ("gpu", "cuda:", "cuda:x", "CPU", "mps"):
        try:
            pearl.make_config(ENV, "smoke", {"device": bad})
        except ValueError as error:
            assert f"device {bad!r} is not one of 'auto', 'cpu', 'cuda' or 'cuda:N'" in str(error)
        else:
            raise AssertionError(f"device {bad!r} was accepted")
    assert devices.resolve("cpu") == torch.device("cpu")
    if not torch.cuda.is_available():
        assert devices.resolve("auto") == torch.device("cpu")
        for text in ("cuda", "cuda:0"):
            try:
                devices.resolve(text)
            except ValueError as error:
                assert "sees no CUDA device" in str(error) and "device='cpu'" in str(error)
            else:
                raise AssertionError(f"{text} resolved without CUDA")
        try:
            make("pearl", "cpu", allow_tf32="true")
        except ValueError as error:
            assert "allow_tf32=True applies to CUDA matmuls only" in str(error)
        else:
            raise AssertionError("allow_tf32 was accepted on the CPU")
    else:
        count = torch.cuda.device_count()
        assert devices.resolve("auto") == devices.resolve("cuda") == torch.device("cuda", torch.cuda.current_device())
        try:
            devices.resolve(f"cuda:{count}")
        except ValueError as error:
            assert f"torch sees {count} CUDA device(s)" in str(error)
        else:
            raise AssertionError("a CUDA index past the last device was accepted")
        make("pearl", "cuda", allow_tf32="true").close()  # TF32 is a CUDA matmul setting: accepted there
        devices.set_fp32_matmul(torch.device("cuda"), False)


def test_tf32_is_set_through_one_api_and_reads_back():
    """set_fp32_matmul leaves torch's legacy and new TF32 flags agreeing (torch >= 2.9 raises on reading a
    mix of them), whichever way they were set before; the flags need no GPU to be set or read."""
    cuda, matmul = torch.device("cuda"), torch.backends.cuda.matmul
    new_api = hasattr(matmul, "fp32_precision")
    try:
        for allow in (True, False):
            if new_api:
                matmul.fp32_precision = "ieee" if allow else "tf32"  # set the other way, with the new API
            devices.set_fp32_matmul(cuda, allow)
            assert matmul.allow_tf32 is allow
            assert torch.get_float32_matmul_precision() in ("highest", "high", "medium")  # raises on a mix
            if new_api:
                assert matmul.fp32_precision == ("tf32" if allow else "ieee")
    finally:
        devices.set_fp32_matmul(cuda, False)
    devices.set_fp32_matmul(torch.device("cpu"), True)  # nothing to set on the CPU
    assert matmul.allow_tf32 is False


def test_a_generator_saved_on_another_device_type_is_reseeded():
    gen = devices.generator(torch.device("cpu"), 1)
    state = gen.get_state()
    devices.restore_generator(gen, state, "cpu", reseed=5)
    assert torch.equal(gen.get_state(), state)
    devices.restore_generator(gen, torch.zeros(16, dtype=torch.uint8), "cuda", reseed=5)
    assert torch.equal(torch.rand(4, generator=gen), torch.rand(4, generator=torch.Generator().manual_seed(5)))


def _smoke(out: Path, name: str, iterations: int, device: str = "auto") -> Path:
    return PLUGINS[name].train(ENV, "smoke", 0, out, {"num_iterations": str(iterations), "device": device})


def _progress(run: Path) -> list[dict]:
    with open(run / "progress.csv", newline="") as f:
        return [{k: v for k, v in r.items() if not k.startswith("time_")} for r in csv.DictReader(f)]


def test_config_json_records_the_device_asked_for_and_the_one_used(tmp_path):
    run = _smoke(tmp_path / "run", "pearl", 1)
    config = json.loads((run / "config.json").read_text())
    used = str(devices.resolve("auto"))
    assert config["config"]["device"] == "auto" and config["devices"] == [{"from_iteration": 0, "asked": "auto", "used": used}]
    # Resuming on the device it ran on records nothing new.
    assert main(["train", "--resume", str(run), "--set", "num_iterations=2", "--set", "device=auto"]) == 0
    assert json.loads((run / "config.json").read_text())["devices"] == config["devices"]
    assert main(["train", "--resume", str(run), "--set", "device=gpu"]) == 2
    assert main(["eval", str(run), "--set", "device=cpu"]) == 0
    assert main(["eval", str(run), "--set", "meta_batch=2"]) == 2


def test_a_checkpoint_from_a_gpu_resumes_on_the_cpu(tmp_path):
    """A run whose last device was CUDA (its generator state a CUDA one) resumes with --set device=cpu:
    the config asks for the CPU from then on, ``devices`` says from which iteration, the generator is
    reseeded from (seed, gradient steps), and two such resumes agree."""
    for name in AGENTS:
        made_on_gpu = _smoke(tmp_path / f"{name}-gpu", name, 2, device="cpu")
        path = made_on_gpu / runner.CHECKPOINT
        state = torch.load(path, weights_only=True)
        state["state"]["torch_gen_device"], state["state"]["torch_gen"] = "cuda", torch.zeros(16, dtype=torch.uint8)
        torch.save(state, path)
        config = json.loads((made_on_gpu / "config.json").read_text())
        config["config"]["device"] = "cuda"
        config["devices"] = [{"from_iteration": 0, "asked": "cuda", "used": "cuda:0"}]
        (made_on_gpu / "config.json").write_text(json.dumps(config))
        twin = tmp_path / f"{name}-twin"
        shutil.copytree(made_on_gpu, twin)
        for run in (made_on_gpu, twin):
            assert main(["train", "--resume", str(run), "--set", "num_iterations=3", "--set", "device=cpu"]) == 0
        config = json.loads((made_on_gpu / "config.json").read_text())
        assert config["config"]["device"] == "cpu"
        assert config["devices"][-1] == {"from_iteration": 2, "asked": "cpu", "used": "cpu"}
        assert len(_progress(made_on_gpu)) == 3 and _progress(made_on_gpu) == _progress(twin), name


# What benchmarks/gpu_check.py runs on CUDA (the rest need the installed command or simulate a GPU).
GPU_CHECKS = (test_gradient_steps_keep_every_tensor_on_the_agents_device,
              test_codes_and_modular_networks_are_made_on_the_agents_device,
              test_collection_training_and_evaluation_keep_to_the_agents_device,
              test_host_to_device_is_one_copy_of_every_array_and_none_on_the_cpu,
              test_device_field_forms_and_clear_errors,
              test_tf32_is_set_through_one_api_and_reads_back)
