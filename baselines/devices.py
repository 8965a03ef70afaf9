"""Where an agent's tensors live: the ``device`` config field, the one host-to-device copy, generators, precision.

Every agent has a ``device`` field: ``"auto"`` (CUDA when torch sees a CUDA device, else the CPU),
``"cpu"``, ``"cuda"`` or ``"cuda:N"``. The networks, their optimiser state, the update, the
posteriors, Modular PEARL's annealing and action selection run there. The replay buffers stay in
host memory as numpy arrays (at the paper's sizes a meta-batch is 16 × 256 transitions, about
1 MB: the copy costs far less than the update, and host buffers keep resume and the CPU path as
they were).

The rule the agents keep, which ``tests/baselines/test_devices.py`` checks on a CPU-only machine:
an agent never places data itself. Host data enters torch only through :class:`HostToDevice`
(one copy per call); a tensor an agent makes names its device (``device=x.device`` or the
agent's); random draws come from a :func:`generator` made for the agent's device. Leaving data on
the host is then visible as a tensor on the wrong device, which a GPU would refuse.

On the CPU nothing is copied and nothing is computed differently from before devices existed:
``HostToDevice`` hands back the arrays' own memory, generators are the CPU generators they were,
and ``precision="bf16"`` autocasts as it did.
"""

from __future__ import annotations

import contextlib
import os
import re

import numpy as np
import torch

DEVICE_FORMS = "'auto', 'cpu', 'cuda' or 'cuda:N' (N a CUDA device index, e.g. 'cuda:0')"


def check_device(text: str) -> None:
    """A clear error for a device that is none of the valid forms; needs no GPU (a config made for a
    GPU machine is valid on any machine, so a sweep can be checked on a head node)."""
    if not isinstance(text, str) or not re.fullmatch(r"auto|cpu|cuda(:\d+)?", text):
        raise ValueError(f"device {text!r} is not one of {DEVICE_FORMS}")


def resolve(text: str) -> torch.device:
    """The torch device a ``device`` field asks for on this machine ('auto' and 'cuda' get an index)."""
    check_device(text)
    if text == "cpu" or (text == "auto" and not torch.cuda.is_available()):
        return torch.device("cpu")
    if not torch.cuda.is_available():
        build = "a CPU-only build" if torch.version.cuda is None else f"built for CUDA {torch.version.cuda}"
        raise ValueError(f"device {text!r} asks for CUDA, but torch {torch.__version__} ({build}) sees no CUDA "
                         f"device; use device='cpu' or 'auto', or install a CUDA build of torch (README, 'On a GPU')")
    index = int(text.partition(":")[2]) if ":" in text else torch.cuda.current_device()
    count = torch.cuda.device_count()
    if index >= count:
        raise ValueError(f"device {text!r}: torch sees {count} CUDA device(s), valid are "
                         f"{[f'cuda:{i}' for i in range(count)]}")
    return torch.device("cuda", index)


def resolve_config(cfg) -> torch.device:
    """The device of an agent's config on this machine, its ``allow_tf32`` checked against it: TF32 on a
    CPU is an error rather than a silent no-op."""
    device = resolve(cfg.device)
    if cfg.allow_tf32 and device.type != "cuda":
        raise ValueError(f"allow_tf32=True applies to CUDA matmuls only; this run's device is {device}")
    return device


def machine(device: torch.device | None = None) -> dict:
    """What the run's numbers and speed depend on beyond its config: the CPU's model name, its core
    count (as this process sees them), whether it has native bfloat16 matmul (AMX or AVX-512 BF16;
    without it torch emulates bf16, about 14 times slower than fp32 on the 2-core AVX2 machines), and
    the GPU's name where ``device`` is a CUDA device. ``config.json``'s ``machines`` records it."""
    model, flags = "", ""
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                key, _, value = line.partition(":")
                if key.strip() == "model name" and not model:
                    model = value.strip()
                elif key.strip() == "flags" and not flags:
                    flags = value
    except OSError:  # not Linux: the platform's own name, bf16 support unknown
        import platform
        model = platform.processor() or platform.machine()
    out = {"cpu": model or "unknown", "cores": len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity")
           else os.cpu_count(), "fast_bf16": bool({"amx_bf16", "avx512_bf16"} & set(flags.split())) if flags else None}
    if device is not None and device.type == "cuda":
        out["gpu"] = torch.cuda.get_device_name(device)
    return out


def set_fp32_matmul(device: torch.device, allow_tf32: bool) -> None:
    """fp32 matmuls exact on CUDA (IEEE fp32), or TF32 where ``allow_tf32`` asks for it.

    Process-wide (torch has no per-module switch); set explicitly, so TF32 turned on elsewhere in
    the process does not leak into an fp32 run. On the CPU there is nothing to set.

    Through the legacy setter on every torch: on torch >= 2.9 it sets both the legacy flag and the
    new ``fp32_precision`` ("tf32" or "ieee") of CUDA matmuls, while setting ``fp32_precision``
    alone would leave the two disagreeing, and reading ``allow_tf32`` or
    ``torch.get_float32_matmul_precision()`` then raises ("mix of the legacy and new APIs").
    """
    if device.type != "cuda":
        return
    torch.backends.cuda.matmul.allow_tf32 = bool(allow_tf32)


def generator(device: torch.device, seed: int) -> torch.Generator:
    """A torch Generator on ``device`` seeded with ``seed``: a draw for a device tensor must come from one there."""
    return torch.Generator(device=device).manual_seed(seed)


def restore_generator(gen: torch.Generator, state: torch.Tensor, saved_on: str, reseed: int) -> None:
    """Load a checkpoint's generator state, or reseed with ``reseed`` if it was saved on another device type.

    A CPU generator's state (a Mersenne Twister) means nothing to a CUDA one (a Philox seed and
    offset) and the other way round, and the two draw different numbers from the same seed
    anyway: a run resumed on another kind of device goes on with a fresh stream, reproducibly.
    """
    if saved_on == gen.device.type:
        gen.set_state(state)
    else:
        gen.manual_seed(reseed)


def autocast(precision: str, device: torch.device):
    """The network passes' precision: bf16 autocast on the CPU or CUDA alike; fp32 as it is."""
    if precision == "bf16":
        return torch.autocast(device.type, dtype=torch.bfloat16)
    return contextlib.nullcontext()


# ---------------------------------------------------------------------------------- host to device
_ALIGN = 64  # bytes: every field starts at a multiple of this in the packed buffer, so any dtype can view it


def _leaves(tree, prefix=()):
    """(path, array) for every array of a nested dict, in insertion order."""
    for key, value in tree.items():
        if isinstance(value, dict):
            yield from _leaves(value, prefix + (key,))
        else:
            yield prefix + (key,), np.asarray(value)


def _nest(pairs) -> dict:
    out: dict = {}
    for path, value in pairs:
        node = out
        for key in path[:-1]:
            node = node.setdefault(key, {})
        node[path[-1]] = value
    return out


def layout(tree: dict) -> tuple[list[tuple[tuple, np.dtype, tuple, int]], int]:
    """Where each array of ``tree`` goes in one packed byte buffer: (path, dtype, shape, offset) and the size."""
    fields, offset = [], 0
    for path, array in _leaves(tree):
        fields.append((path, array.dtype, array.shape, offset))
        offset += -(-array.nbytes // _ALIGN) * _ALIGN
    return fields, offset


def pack(tree: dict, buffer: np.ndarray) -> None:
    """Copy the arrays of ``tree`` into ``buffer`` (uint8, at least ``layout(tree)[1]`` bytes) at their offsets."""
    for (path, dtype, shape, offset), (_, array) in zip(layout(tree)[0], _leaves(tree)):
        np.copyto(buffer[offset:offset + array.nbytes].view(dtype).reshape(shape), array)


def unpack(buffer: torch.Tensor, fields) -> dict:
    """Views of a packed uint8 tensor (on any device) as the arrays' tensors, nested as they were."""
    out = []
    for path, dtype, shape, offset in fields:
        nbytes = int(np.prod(shape, dtype=np.int64)) * dtype.itemsize
        torch_dtype = torch.from_numpy(np.empty(0, dtype)).dtype
        out.append((path, buffer[offset:offset + nbytes].view(torch_dtype).view(shape)))
    return _nest(out)


class HostToDevice:
    """Host arrays (a nested dict of them) to the device in one copy per call.

    On the CPU there is no copy: the tensors are the arrays' own memory (``torch.from_numpy``),
    exactly what the agents used before they had a device. Elsewhere the arrays are packed into
    one page-locked (pinned) host buffer, copied with one non-blocking copy and split into views
    on the device: one transfer instead of one per tensor, and the host can go on (sampling the
    next batch) while it runs. Two pinned buffers alternate; before one is refilled, the copy that
    last read it is waited for, so the host runs at most one call ahead of the device.
    """

    def __init__(self, device: torch.device):
        self.device = device
        self._pin = device.type == "cuda"
        self._buffers: list[torch.Tensor | None] = [None, None]
        self._done: list = [None, None]  # the CUDA event recorded after each buffer's last copy
        self._next = 0

    def __call__(self, tree: dict) -> dict:
        if self.device.type == "cpu":
            # reshape: ascontiguousarray makes a 0-d array 1-d, the CUDA path keeps its shape (a view, no copy)
            return _nest((path, torch.from_numpy(np.ascontiguousarray(array).reshape(array.shape)))
                         for path, array in _leaves(tree))
        fields, size = layout(tree)
        slot, self._next = self._next, 1 - self._next
        if self._done[slot] is not None:
            self._done[slot].synchronize()  # the copy that last read this buffer has finished
        staging = self._buffers[slot]
        if staging is None or staging.numel() < size:
            staging = self._buffers[slot] = torch.empty(max(size, 1), dtype=torch.uint8, device="cpu",
                                                        pin_memory=self._pin)
        pack(tree, staging.numpy())
        on_device = staging[:size].to(self.device, non_blocking=self._pin)  # the one host-to-device copy
        if self._pin:  # on the device's stream, which the copy went on, even where another device is current
            self._done[slot] = torch.cuda.Event()
            self._done[slot].record(torch.cuda.current_stream(self.device))
        return unpack(on_device, fields)
