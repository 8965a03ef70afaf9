"""Task values and task distributions: what a meta-RL agent adapts to.

A :class:`Task` is plain data (frozen, hashable, JSON round-trip). A :class:`TaskDistribution`
holds a fixed, ordered tuple of discrete task types, a train split and a disjoint test split drawn
from one seed, and draws fresh tasks on request. Nothing here touches the global RNG: every draw
comes from a ``numpy.random.Generator`` built from explicit seeds, so the same arguments give the
same tasks in every process.

Types are assigned round-robin within each split (task ``i`` has type ``types[i % len(types)]``),
so every prefix of a split is as balanced as it can be: the first ``k`` train tasks of a two-type
distribution hold ``ceil(k/2)`` and ``floor(k/2)`` tasks of each type.

``train_types`` and ``test_types`` are the types of each split. They equal ``types`` for mtbench's
own families; Meta-World's ML10 and ML45 (:meth:`TaskDistribution.from_splits`) test on types
never seen in training, and ``types`` is then every type, the train types first.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

SPLITS = ("train", "test", "sampled")

# Seed-sequence spawn keys, one per split, so the splits never share random draws.
_SPLIT_KEYS = {"train": 0, "test": 1, "sampled": 2}


def _freeze_value(name: str, value: Any) -> float | tuple[float, ...]:
    """A task parameter as plain Python floats: a scalar or a flat tuple."""
    if isinstance(value, (str, bytes, Mapping)):  # numpy would read "1.5" as a number, and fail on a dict
        raise ValueError(f"task parameter {name!r} must be a number or a flat vector of numbers, got {value!r}")
    try:
        array = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError, OverflowError):
        raise ValueError(f"task parameter {name!r} must be a number or a flat vector of numbers, "
                         f"got {value!r}") from None
    if array.ndim > 1:
        raise ValueError(f"task parameter {name!r} must be a scalar or a flat vector, got shape {array.shape}")
    if not np.all(np.isfinite(array)):
        raise ValueError(f"task parameter {name!r} must be finite, got {value!r}")
    if array.ndim == 0:
        return float(array)
    return tuple(float(v) for v in array)


class Params(Mapping):
    """A read-only, hashable mapping of task parameters (floats or tuples of floats)."""

    __slots__ = ("_items", "_hash")

    def __init__(self, values: Mapping[str, Any] | None = None):
        if values is not None and not isinstance(values, Mapping):
            raise ValueError(f"task parameters must be a mapping of name to value, got {values!r}")
        values = dict(values or {})
        self._items = {str(k): _freeze_value(str(k), v) for k, v in sorted(values.items())}
        self._hash = hash(tuple(self._items.items()))

    def __getitem__(self, key: str):
        return self._items[key]

    def __iter__(self) -> Iterator[str]:
        return iter(self._items)

    def __len__(self) -> int:
        return len(self._items)

    def __hash__(self) -> int:
        return self._hash

    def __eq__(self, other: object) -> bool:
        if isinstance(other, Params):
            return self._items == other._items
        return isinstance(other, Mapping) and self._items == dict(other)

    def __repr__(self) -> str:
        return repr(self._items)


@dataclass(frozen=True)
class Task:
    """One task: its discrete type, its continuous parameters, and where it comes from.

    ``source`` is the name of the distribution that made it (``"wheel-dir-goal"``); an env refuses
    a task from another distribution. ``index`` is the task's position in its split.
    """

    type: str
    params: Params = field(default_factory=Params)
    index: int = 0
    split: str = "sampled"
    source: str = ""

    def __post_init__(self):
        if not isinstance(self.params, Params):
            object.__setattr__(self, "params", Params(self.params))
        for name in ("type", "source"):
            if not isinstance(getattr(self, name), str):
                raise ValueError(f"task {name} must be a string, got {getattr(self, name)!r}")
        if self.split not in SPLITS:
            raise ValueError(f"task split {self.split!r} is not one of {SPLITS}")
        if isinstance(self.index, bool) or not isinstance(self.index, (int, np.integer)) or self.index < 0:
            raise ValueError(f"task index must be a non-negative int, got {self.index!r}")
        object.__setattr__(self, "index", int(self.index))

    def to_dict(self) -> dict[str, Any]:
        params = {k: list(v) if isinstance(v, tuple) else v for k, v in self.params.items()}
        return {"type": self.type, "params": params, "index": self.index, "split": self.split, "source": self.source}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Task:
        expected = {"type", "params", "index", "split", "source"}
        if not isinstance(data, Mapping) or set(data) != expected:
            keys = sorted(data) if isinstance(data, Mapping) else type(data).__name__
            raise ValueError(f"a task dict has exactly the keys {sorted(expected)}, got {keys}")
        return cls(type=data["type"], params=Params(data["params"]), index=data["index"],
                   split=data["split"], source=data["source"])

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), sort_keys=True)

    @classmethod
    def from_json(cls, text: str) -> Task:
        try:
            data = json.loads(text)
        except (TypeError, ValueError) as error:
            raise ValueError(f"a task's JSON must be a JSON object, got {text!r:.80} ({error})") from None
        return cls.from_dict(data)


@dataclass(frozen=True)
class TaskType:
    """A discrete task type: its name, its parameter names, how to draw them and how a network sees them.

    ``sample(rng)`` returns a mapping with exactly ``param_names`` as keys. ``features(params)``
    returns the parameters as ``num_features`` floats of order 1 for a network (an angle as its
    cosine and sine); without it the features are the parameters as they are, flattened in
    ``param_names`` order.
    """

    name: str
    param_names: tuple[str, ...]
    sample: Callable[[np.random.Generator], Mapping[str, Any]]
    param_shapes: tuple[tuple[int, ...], ...] = ()
    features: Callable[[Params], Sequence[float]] | None = None
    num_features: int | None = None

    def __post_init__(self):
        if not self.param_shapes:
            object.__setattr__(self, "param_shapes", tuple(() for _ in self.param_names))
        if self.features is None:
            if self.num_features is not None:
                raise ValueError(f"task type {self.name!r}: num_features is given only with a features function")
            object.__setattr__(self, "num_features", sum(math.prod(shape) for shape in self.param_shapes))
        elif isinstance(self.num_features, bool) or not isinstance(self.num_features, int) or self.num_features < 0:
            raise ValueError(f"task type {self.name!r}: a features function needs num_features, a non-negative "
                             f"int, got {self.num_features!r}")

    def param_features(self, params: Params) -> np.ndarray:
        """This type's block of a task's feature vector (``num_features`` float32 values)."""
        if self.features is None:
            values = [v for name in self.param_names for v in np.atleast_1d(params[name])]
        else:
            values = list(self.features(params))
        if len(values) != self.num_features:
            raise ValueError(f"task type {self.name!r} gave {len(values)} features, not its num_features "
                             f"{self.num_features}")
        return np.asarray(values, dtype=np.float32)


def index_ranges(indices: Iterable[int]) -> str:
    """Sorted distinct indices as runs: ``[0, 1, 2, 5, 7, 8]`` -> ``"0-2, 5, 7-8"``; ``""`` for none."""
    runs: list[list[int]] = []
    for i in sorted(set(int(i) for i in indices)):
        if runs and i == runs[-1][1] + 1:
            runs[-1][1] = i
        else:
            runs.append([i, i])
    return ", ".join(str(a) if a == b else f"{a}-{b}" for a, b in runs)


def describe_tasks(tasks: Iterable[Task]) -> str:
    """Which tasks of a distribution these are, per split, as a run folder records them:
    ``"train 0-149"``, ``"test 1"``, ``"train 0-4; test 0-29"``; ``""`` for none. Order and repeats do not count."""
    by_split: dict[str, list[int]] = {}
    for task in tasks:
        by_split.setdefault(task.split, []).append(task.index)
    return "; ".join(f"{split} {index_ranges(by_split[split])}" for split in SPLITS if split in by_split)


def _generator(seed: int | np.random.Generator, *key: int) -> np.random.Generator:
    if isinstance(seed, np.random.Generator):
        return seed
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be a non-negative int or a numpy Generator, got {seed!r}")
    return np.random.default_rng(np.random.SeedSequence(int(seed), spawn_key=key))


MAX_TASKS = 1_000_000  # per split or draw: more takes minutes to make, far beyond any meta-RL benchmark


def _check_count(name: str, n: Any, high: int | None = None) -> int:
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 0:
        raise ValueError(f"{name} must be a non-negative int, got {n!r}")
    if high is not None and n > high:
        raise ValueError(f"{name} must be at most {high}, got {n!r}")
    return int(n)


class TaskDistribution:
    """Discrete task types with a fixed train split, a disjoint test split, and fresh draws.

    Args:
        name: the distribution's name, stored in every task's ``source``.
        types: the task types, in the fixed order ``types`` reports.
        num_train_tasks, num_test_tasks: split sizes; types alternate round-robin within each.
        seed: the distribution seed; the same arguments always give the same tasks.
        test_is_train: the test split repeats the train tasks (PEARL's Ant-Forward-Backward
            and HalfCheetah-Forward-Backward evaluate on their two training tasks). Otherwise the
            test split is disjoint from the train split in its parameters.
    """

    def __init__(self, name: str, types: Sequence[TaskType], *, num_train_tasks: int,
                 num_test_tasks: int, seed: int = 0, test_is_train: bool = False):
        self._set_types(name, types, seed)
        self.train_types: tuple[str, ...] = self.types
        self.test_types: tuple[str, ...] = self.types
        num_train_tasks = _check_count("num_train_tasks", num_train_tasks, MAX_TASKS)
        num_test_tasks = _check_count("num_test_tasks", num_test_tasks, MAX_TASKS)
        self.test_is_train = bool(test_is_train)

        self.train_tasks: tuple[Task, ...] = self._draw(num_train_tasks, _generator(self.seed, _SPLIT_KEYS["train"]), "train")
        if self.test_is_train:
            if num_test_tasks != num_train_tasks:
                raise ValueError(f"test_is_train needs num_test_tasks == num_train_tasks, "
                                 f"got {num_test_tasks} and {num_train_tasks}")
            self.test_tasks = tuple(Task(t.type, t.params, t.index, "test", name) for t in self.train_tasks)
        else:
            seen = {(t.type, t.params) for t in self.train_tasks}
            self.test_tasks = self._draw(num_test_tasks, _generator(self.seed, _SPLIT_KEYS["test"]), "test", avoid=seen)
        self._members = frozenset(self.train_tasks + self.test_tasks)

    def _set_types(self, name: str, types: Sequence[TaskType], seed: int) -> None:
        if not types:
            raise ValueError("a task distribution needs at least one task type")
        names = [t.name for t in types]
        if len(set(names)) != len(names):
            raise ValueError(f"task type names must be unique, got {names}")
        self.name = name
        self._types = {t.name: t for t in types}
        self.types: tuple[str, ...] = tuple(names)
        self.seed = _check_count("seed", seed)

    @classmethod
    def from_splits(cls, name: str, types: Sequence[TaskType], train: Sequence[tuple[str, Mapping[str, Any]]],
                    test: Sequence[tuple[str, Mapping[str, Any]]], *, seed: int = 0) -> TaskDistribution:
        """A distribution whose splits are given as ``(type, params)`` pairs rather than drawn.

        For benchmarks that make their own tasks (Meta-World's goals come from Meta-World's own
        seeding). ``types`` holds every type of either split; ``train_types`` and ``test_types`` are
        the types each split uses, in ``types`` order. :meth:`sample` draws from the train types.
        """
        self = cls.__new__(cls)
        self._set_types(name, types, seed)
        names = self.types
        self.test_is_train = False
        splits = {}
        for split, pairs in (("train", train), ("test", test)):
            unknown = sorted({t for t, _ in pairs} - set(names))
            if unknown:
                raise ValueError(f"{split} tasks of types {unknown} are not among the types {list(names)}")
            splits[split] = tuple(Task(t, Params(p), i, split, name) for i, (t, p) in enumerate(pairs))
        self.train_tasks, self.test_tasks = splits["train"], splits["test"]
        used = {split: {t.type for t in tasks} for split, tasks in splits.items()}
        self.train_types = tuple(n for n in names if n in used["train"])
        self.test_types = tuple(n for n in names if n in used["test"])
        self._members = frozenset(self.train_tasks + self.test_tasks)
        for task in self._members:
            self.check(task)
        return self

    def _draw(self, n: int, rng: np.random.Generator, split: str, avoid: frozenset | set = frozenset()) -> tuple[Task, ...]:
        tasks = []
        types = self.train_types
        for i in range(n):
            task_type = self._types[types[i % len(types)]]
            for _ in range(100):
                params = Params(task_type.sample(rng))
                if (task_type.name, params) not in avoid:
                    break
            else:  # a type whose parameters are fixed cannot give a disjoint split
                raise ValueError(f"task type {task_type.name!r} of {self.name!r} has too few distinct tasks for "
                                 f"a disjoint {split} split; use test_is_train=True")
            tasks.append(Task(task_type.name, params, i, split, self.name))
        return tuple(tasks)

    def sample(self, n: int, *, seed: int | np.random.Generator) -> tuple[Task, ...]:
        """``n`` new tasks (split ``"sampled"``) of the train types, round-robin, reproducible from ``seed``."""
        n = _check_count("the number of tasks to sample", n, MAX_TASKS)
        if isinstance(seed, np.random.Generator):
            rng = seed
        else:
            _check_count("seed", seed)
            rng = np.random.default_rng(np.random.SeedSequence([self.seed, int(seed)], spawn_key=(_SPLIT_KEYS["sampled"],)))
        return self._draw(n, rng, "sampled")

    def tasks(self, split: str) -> tuple[Task, ...]:
        """The tasks of ``split``: ``"train"`` or ``"test"``."""
        if split == "train":
            return self.train_tasks
        if split == "test":
            return self.test_tasks
        raise ValueError(f"split {split!r} is not one of ('train', 'test')")

    def check(self, task: Task) -> Task:
        """``task`` if it belongs to this distribution, else a ValueError that says why."""
        if not isinstance(task, Task):
            raise TypeError(f"expected an mtbench.Task, got {type(task).__name__}: {task!r}")
        if task.source != self.name:
            raise ValueError(f"task {task!r} comes from distribution {task.source!r}, not {self.name!r}")
        if task.type not in self._types:
            raise ValueError(f"task type {task.type!r} is not one of this distribution's types {self.types}")
        spec = self._types[task.type]
        if tuple(sorted(task.params)) != tuple(sorted(spec.param_names)):
            raise ValueError(f"a {task.type!r} task has parameters {list(spec.param_names)}, got {list(task.params)}")
        for name, shape in zip(spec.param_names, spec.param_shapes):
            got = np.shape(task.params[name])
            if got != shape:
                raise ValueError(f"task parameter {name!r} must have shape {shape}, got {got}")
        if task.split in ("train", "test") and task not in self._members:
            raise ValueError(f"task {task.split}[{task.index}] is not in this distribution's {task.split} tasks "
                             f"(made with another seed or split size?): {task!r}")
        return task

    @property
    def num_task_features(self) -> int:
        """Length of :meth:`task_features`: one entry per type, then every type's parameter block."""
        return len(self.types) + sum(t.num_features for t in self._types.values())

    def task_features(self, task: Task) -> np.ndarray:
        """``task`` as a fixed-length float32 vector: what a known-task agent is told.

        A one-hot of the task's type over :attr:`types`, then one block per type in that order,
        holding the task's parameter features (:meth:`TaskType.param_features`) in its own type's
        block and zeros in the others. Equal tasks give equal vectors; a new array every call.
        """
        cache = self.__dict__.setdefault("_feature_cache", {})
        # Keyed by the whole task, the value check() judges, so that a task from elsewhere with a
        # member's type and params is refused rather than served from the cache.
        if not isinstance(task, Task) or task not in cache:
            self.check(task)
            out = np.zeros(self.num_task_features, dtype=np.float32)
            out[self.types.index(task.type)] = 1.0
            start = len(self.types)
            for name in self.types:
                kind = self._types[name]
                if name == task.type:
                    out[start:start + kind.num_features] = kind.param_features(task.params)
                start += kind.num_features
            if task.split == "sampled":  # unbounded in number (PEARL's relabelling draws one a step): not kept
                return out
            cache[task] = out
        return cache[task].copy()

    def __repr__(self) -> str:
        types = (f"types={self.types}" if self.train_types == self.test_types
                 else f"train_types={self.train_types}, test_types={self.test_types}")
        return (f"TaskDistribution({self.name!r}, {types}, train={len(self.train_tasks)}, "
                f"test={len(self.test_tasks)}, seed={self.seed})")


def angle_task(name: str, key: str = "direction") -> TaskType:
    """A type whose parameter is an angle drawn uniformly from [0, 2π); its features are (cos, sin)."""
    return TaskType(name, (key,), lambda rng: {key: float(rng.uniform(0.0, 2.0 * math.pi))},
                    features=lambda params: (math.cos(params[key]), math.sin(params[key])), num_features=2)


def disk_goal_task(name: str, radius: float, key: str = "goal") -> TaskType:
    """A type whose parameter is a point drawn uniformly on the disk of ``radius`` (r = R·√u)."""
    def sample(rng: np.random.Generator) -> dict[str, tuple[float, float]]:
        angle = rng.uniform(0.0, 2.0 * math.pi)
        r = radius * math.sqrt(rng.uniform())
        return {key: (r * math.cos(angle), r * math.sin(angle))}
    return TaskType(name, (key,), sample, ((2,),))


def square_goal_task(name: str, half_width: float, key: str = "goal") -> TaskType:
    """A type whose parameter is a point drawn uniformly on the square [-w, w]²."""
    return TaskType(name, (key,), lambda rng: {key: tuple(rng.uniform(-half_width, half_width, size=2))}, ((2,),))


def fixed_task(name: str) -> TaskType:
    """A type with no parameters (e.g. 'forward'): one task per type."""
    return TaskType(name, (), lambda rng: {})
