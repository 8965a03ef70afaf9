"""Meta-World: Sawyer-arm manipulation, one task type per Meta-World env, through the mtbench task API.

Meta-World (Yu et al. 2019; the ``metaworld`` package, 3.1.1, which pins mujoco 3.3.0) is the
benchmark on which PEARL is known to fail across discrete manipulation tasks
(``modular_meta_rl.txt``, section 2). This module wraps Meta-World's own envs, rewards, task
generation and scripted policies; nothing of them is copied. A task's type is the Meta-World env
name (``"reach-v3"``); its one parameter, ``rand_vec``, is the vector Meta-World's env reads at
reset to place the object(s) and the goal (object xyz and goal xyz, or object xyz alone). Meta-World
keeps a task as pickled bytes; an mtbench Task holds the numbers only, and the env builds Meta-World's
``Task`` from them when it switches.

Ids, each a fixed train/test split made by Meta-World's own seeded task generation (``task_seed``,
default 0, is Meta-World's ``seed`` argument; Meta-World's 50 goals per type and split fix the split
sizes, so there are no ``num_train_tasks``/``num_test_tasks`` options):

| id | train types | test types | why |
| --- | --- | --- | --- |
| ``mtbench/MetaWorldML10-v0`` | ML10's 10 train envs | ML10's 5 test envs | Meta-World's ML10: test types never seen in training |
| ``mtbench/MetaWorldML45-v0`` | ML45's 45 train envs | ML45's 5 test envs | Meta-World's ML45 |
| ``mtbench/MetaWorldReachPush-v0`` | reach, push | the same, new goals | the smallest discrete jump: one moves the hand to a point, the other moves a puck there; the approach is shared |
| ``mtbench/MetaWorldDoorDrawer-v0`` | door-open, door-close, drawer-open, drawer-close | the same, new goals | two objects × two directions: types that share a skill (reach the handle) and differ in the push's direction, as Wheel-Dir-Goal's types differ in what is rewarded |

ML10 and ML45 are ``metaworld.ML10(seed)`` and ``metaworld.ML45(seed)``: 50 goals per env in each
split. The subsets use ``metaworld.ML1(type, seed)`` per type, whose train goals come from ``seed``
and test goals from ``seed + 1`` (Meta-World's protocol for a split over goals within one type): 50
train and 50 test tasks per type. Within a split, types alternate round-robin (task i is of type
``types[i % n]``, goal ``i // n``), as in every mtbench family.

## Task types

Every type's reward is Meta-World's v3 reward for that env (in [0, 10] per step), unchanged; the
success flag is Meta-World's ``info["success"]`` (the env's own threshold, usually the object or
hand within 5 cm of the goal). ``reward_mode`` is accepted for the common API; both modes give
Meta-World's rewards, which are already on one scale for every type.

| type | Meta-World env | rand_vec | in |
| --- | --- | --- | --- |
| assembly-v3 | ``SawyerNutAssemblyEnvV3`` | 6 | ML45 train |
| basketball-v3 | ``SawyerBasketballEnvV3`` | 6 | ML10 train, ML45 train |
| bin-picking-v3 | ``SawyerBinPickingEnvV3`` | 6 | ML45 test |
| box-close-v3 | ``SawyerBoxCloseEnvV3`` | 6 | ML45 test |
| button-press-topdown-v3 | ``SawyerButtonPressTopdownEnvV3`` | 3 | ML10 train, ML45 train |
| button-press-topdown-wall-v3 | ``SawyerButtonPressTopdownWallEnvV3`` | 3 | ML45 train |
| button-press-v3 | ``SawyerButtonPressEnvV3`` | 3 | ML45 train |
| button-press-wall-v3 | ``SawyerButtonPressWallEnvV3`` | 3 | ML45 train |
| coffee-button-v3 | ``SawyerCoffeeButtonEnvV3`` | 3 | ML45 train |
| coffee-pull-v3 | ``SawyerCoffeePullEnvV3`` | 6 | ML45 train |
| coffee-push-v3 | ``SawyerCoffeePushEnvV3`` | 6 | ML45 train |
| dial-turn-v3 | ``SawyerDialTurnEnvV3`` | 3 | ML45 train |
| disassemble-v3 | ``SawyerNutDisassembleEnvV3`` | 6 | ML45 train |
| door-close-v3 | ``SawyerDoorCloseEnvV3`` | 3 | ML10 test, ML45 train, DoorDrawer |
| door-lock-v3 | ``SawyerDoorLockEnvV3`` | 3 | ML45 test |
| door-open-v3 | ``SawyerDoorEnvV3`` | 3 | ML10 train, ML45 train, DoorDrawer |
| door-unlock-v3 | ``SawyerDoorUnlockEnvV3`` | 3 | ML45 test |
| drawer-close-v3 | ``SawyerDrawerCloseEnvV3`` | 3 | ML10 train, ML45 train, DoorDrawer |
| drawer-open-v3 | ``SawyerDrawerOpenEnvV3`` | 3 | ML10 test, ML45 train, DoorDrawer |
| faucet-close-v3 | ``SawyerFaucetCloseEnvV3`` | 3 | ML45 train |
| faucet-open-v3 | ``SawyerFaucetOpenEnvV3`` | 3 | ML45 train |
| hammer-v3 | ``SawyerHammerEnvV3`` | 3 | ML45 train |
| hand-insert-v3 | ``SawyerHandInsertEnvV3`` | 6 | ML45 test |
| handle-press-side-v3 | ``SawyerHandlePressSideEnvV3`` | 3 | ML45 train |
| handle-press-v3 | ``SawyerHandlePressEnvV3`` | 3 | ML45 train |
| handle-pull-side-v3 | ``SawyerHandlePullSideEnvV3`` | 3 | ML45 train |
| handle-pull-v3 | ``SawyerHandlePullEnvV3`` | 3 | ML45 train |
| lever-pull-v3 | ``SawyerLeverPullEnvV3`` | 3 | ML10 test, ML45 train |
| peg-insert-side-v3 | ``SawyerPegInsertionSideEnvV3`` | 6 | ML10 train, ML45 train |
| peg-unplug-side-v3 | ``SawyerPegUnplugSideEnvV3`` | 3 | ML45 train |
| pick-out-of-hole-v3 | ``SawyerPickOutOfHoleEnvV3`` | 6 | ML45 train |
| pick-place-v3 | ``SawyerPickPlaceEnvV3`` | 6 | ML10 train, ML45 train |
| pick-place-wall-v3 | ``SawyerPickPlaceWallEnvV3`` | 6 | ML45 train |
| plate-slide-back-side-v3 | ``SawyerPlateSlideBackSideEnvV3`` | 6 | ML45 train |
| plate-slide-back-v3 | ``SawyerPlateSlideBackEnvV3`` | 6 | ML45 train |
| plate-slide-side-v3 | ``SawyerPlateSlideSideEnvV3`` | 6 | ML45 train |
| plate-slide-v3 | ``SawyerPlateSlideEnvV3`` | 6 | ML45 train |
| push-back-v3 | ``SawyerPushBackEnvV3`` | 6 | ML45 train |
| push-v3 | ``SawyerPushEnvV3`` | 6 | ML10 train, ML45 train, ReachPush |
| push-wall-v3 | ``SawyerPushWallEnvV3`` | 6 | ML45 train |
| reach-v3 | ``SawyerReachEnvV3`` | 6 | ML10 train, ML45 train, ReachPush |
| reach-wall-v3 | ``SawyerReachWallEnvV3`` | 6 | ML45 train |
| shelf-place-v3 | ``SawyerShelfPlaceEnvV3`` | 6 | ML10 test, ML45 train |
| soccer-v3 | ``SawyerSoccerEnvV3`` | 6 | ML45 train |
| stick-pull-v3 | ``SawyerStickPullEnvV3`` | 6 | ML45 train |
| stick-push-v3 | ``SawyerStickPushEnvV3`` | 6 | ML45 train |
| sweep-into-v3 | ``SawyerSweepIntoGoalEnvV3`` | 6 | ML10 test, ML45 train |
| sweep-v3 | ``SawyerSweepEnvV3`` | 3 | ML10 train, ML45 train |
| window-close-v3 | ``SawyerWindowCloseEnvV3`` | 3 | ML45 train |
| window-open-v3 | ``SawyerWindowOpenEnvV3`` | 3 | ML10 train, ML45 train |

``rand_vec`` is the number of entries of the task parameter: object and goal positions (6), or
the object's position alone, the goal following from it (3).

The reward is ``info["reward_task"]``; Meta-World's own info entries (``near_object``,
``grasp_success``, ``grasp_reward``, ``in_place_reward``, ``obj_to_target``, ``unscaled_reward``)
are passed through. Meta-World counts an episode a success if its flag is set at any step (its
own evaluation ends the episode there), and some of its scripted policies overshoot after
succeeding (door-open). So ``info["success"]`` is a bool that turns True at the first step
Meta-World reports success and stays True until the episode ends: the last step's flag is the
episode's success, as in every mtbench family. Meta-World's per-step flag is
``info["metaworld_success"]``.

## Task features

``task_distribution.task_features(task)`` (what ``mtbench.TaskFeaturesObservation`` appends, for
known-task and multi-task agents; meta-RL agents never see it) is the one-hot of the type over
``types``, then one block per type in ``types`` order, the task's own filled and the others zero.
Blocks: each type's ``rand_vec`` as it is (the positions in m, 3 or 6 values as the table says).
On ML10 and ML45 ``types`` lists the train types, then the test types, whose one-hot entries and
blocks are never set in training: a known-task agent meets them first at test time. Lengths:
``mtbench/MetaWorldML10-v0`` 81, ``mtbench/MetaWorldML45-v0`` 278, ``mtbench/MetaWorldReachPush-v0`` 14,
``mtbench/MetaWorldDoorDrawer-v0`` 16.

## Observation (39)

Meta-World's, unchanged (float64), with the goal hidden as in Meta-World's ML benchmarks
(``partially_observable=True``): the agent must infer the goal from rewards.

| index | quantity |
| --- | --- |
| 0-2 | hand (end-effector) position |
| 3 | gripper opening, normalised to [0, 1] |
| 4-17 | object positions and quaternions (up to two objects; zero padding) |
| 18-35 | the previous step's entries 0-17 (frame stacking) |
| 36-38 | goal position: always 0 (hidden) |

## Action (4)

Hand displacement x, y, z (scaled by Meta-World's ``action_scale``, 1 cm per unit) and gripper
effort, each in [-1, 1]. Out-of-range finite actions are clipped; NaN, infinity or the wrong
shape raise ValueError.

## Episode

Meta-World's 500 steps (``max_path_length``), frame_skip 5. Never terminates; TimeLimit
truncates at 500. Reset places the objects and goal from the task's ``rand_vec``; given the task,
the episode is deterministic (Meta-World's resets draw nothing once the task is set). Every
``reset(seed=s)`` also seeds the Meta-World env through its own ``seed()`` with a number drawn
from the env's ``np_random``, and nothing here touches the global RNG; a test checks that two
processes get identical tasks and trajectories. The task switch takes effect at the next reset or,
between resets (``set_task``), at the next step, which starts from the new task's initial scene:
Meta-World builds a task's scene at reset, so a task cannot change under a running scene.

## Oracle

Meta-World's scripted policy for the type (``metaworld.policies.ENV_POLICY_MAP``), fed the
observation with the hidden goal filled in from the env (the policies read the goal from
entries 36-38). ``tests/tasks/test_metaworld.py`` checks that it succeeds on the subsets' test
tasks; success at the last step, on the first 5 train and the first 5 test tasks of each type
(``mtbench demo --tasks 5``): reach 100%, push 100%, door-open 80% (it fails on one task of each
split), door-close 100%, drawer-open 100%, drawer-close 100%. On ML10's and ML45's test types it
succeeds on the first 2 test tasks of each (``tests/test_oracle.py``).

## Task cache

Meta-World builds every env and resets it 50 times to make a benchmark's goals (ML10: about 25 s
here, ML45 about 2 minutes). The goals, and each type's reset-space bounds (what
:meth:`TaskDistribution.sample` draws new goals from, as Meta-World does), are cached as JSON in
``$MTBENCH_CACHE`` (default ``~/.cache/mtbench``), one file per benchmark, seed and Meta-World
version. A corrupt cache file is reported with a warning naming it and rebuilt.

## Memory

A Meta-World env is about 30 MB. An mtbench env holds only its current type's, taken from a pool
shared by the process and handed back when the type changes, so a vector env over ML45 holds one
per sub-env in use plus at most 2 idle ones per type (``_Pool``), where one per sub-env and type
would be 24 GB for 16 sub-envs. Meta-World rebuilds an env's whole state from the task at reset,
so which instance serves a task changes nothing (a test checks this). A rendering env's Meta-World
env goes back to the pool when the type changes, but ``close()`` closes it, with its EGL context.

## Provenance and deliberate deviations

Everything is Meta-World's, called through its package: env classes, ``set_task``, rewards,
success, task generation and scripted policies. Deviations: tasks are round-robin over types
instead of Meta-World's env-by-env order; the subsets are ML1 splits of several types; ``sample``
draws fresh goals uniformly from the type's reset space with an explicit generator (Meta-World
draws them with ``np.random``).

Endless redraws: the resets of 21 types (push, reach, pick-place, coffee-push, ...) redraw the
rand_vec until the object and the goal are apart (0.1 to 0.25 m, or away from a fixed point), and
with a task set, the rand_vec is fixed, so a reset of a task Meta-World would have redrawn loops
forever. Meta-World's own goals never are such; a uniform draw from the reset space can be.
``sample`` therefore keeps only rand_vecs that Meta-World's own reset takes (probed on an idle env of
the pool: no condition is copied), redrawing a rejected one from a generator seeded by it, so every
other sampled task stays what it was. A task that would loop anyway (a hand-made one) makes reset
raise ValueError instead of hanging.

## Version history

- v0: first release (metaworld 3.1.1). On 2026-12-16 ``sample`` stopped returning the tasks whose reset
  looped forever (Endless redraws, above; found by ``benchmarks/soak.py``); every task it gave that
  could be reset is unchanged, so the version is not bumped.
"""

from __future__ import annotations

import functools
import json
import os
import pickle
import threading
import warnings
import weakref
from pathlib import Path

import numpy as np
from gymnasium import spaces

from mtbench.mujoco_env import close_before_egl_exits
from mtbench.task import Task, TaskDistribution, TaskType
from mtbench.task_env import TaskEnv, family_options, int_option, type_names

MAX_EPISODE_STEPS = 500
OBS_DIM = 39
ACT_DIM = 4
SUBSETS = {
    "ReachPush": ("reach-v3", "push-v3"),
    "DoorDrawer": ("door-open-v3", "door-close-v3", "drawer-open-v3", "drawer-close-v3"),
}
FULL = ("ML10", "ML45")
BENCHMARKS = FULL + tuple(SUBSETS)
# ML10's types as Meta-World 3.1.1 lists them, so the registry needs no metaworld import.
ML10_TRAIN = ("reach-v3", "push-v3", "pick-place-v3", "door-open-v3", "drawer-close-v3", "button-press-topdown-v3",
              "peg-insert-side-v3", "window-open-v3", "sweep-v3", "basketball-v3")
ML10_TEST = ("drawer-open-v3", "door-close-v3", "shelf-place-v3", "sweep-into-v3", "lever-pull-v3")
ML45_TEST = ("bin-picking-v3", "box-close-v3", "hand-insert-v3", "door-lock-v3", "door-unlock-v3")
ML45_TRAIN = (
    "assembly-v3", "basketball-v3", "button-press-topdown-v3", "button-press-topdown-wall-v3", "button-press-v3",
    "button-press-wall-v3", "coffee-button-v3", "coffee-pull-v3", "coffee-push-v3", "dial-turn-v3",
    "disassemble-v3", "door-close-v3", "door-open-v3", "drawer-close-v3", "drawer-open-v3", "faucet-open-v3",
    "faucet-close-v3", "hammer-v3", "handle-press-side-v3", "handle-press-v3", "handle-pull-side-v3",
    "handle-pull-v3", "lever-pull-v3", "pick-place-wall-v3", "pick-out-of-hole-v3", "push-back-v3",
    "pick-place-v3", "plate-slide-v3", "plate-slide-side-v3", "plate-slide-back-v3", "plate-slide-back-side-v3",
    "peg-insert-side-v3", "peg-unplug-side-v3", "soccer-v3", "stick-push-v3", "stick-pull-v3", "push-wall-v3",
    "push-v3", "reach-wall-v3", "reach-v3", "shelf-place-v3", "sweep-into-v3", "sweep-v3", "window-open-v3",
    "window-close-v3")
SPLIT_TYPES = {"ML10": (ML10_TRAIN, ML10_TEST), "ML45": (ML45_TRAIN, ML45_TEST),
               **{name: (types, types) for name, types in SUBSETS.items()}}


def benchmark_types(benchmark: str) -> tuple[str, ...]:
    """Every type of ``benchmark``: its train types, then the test types not among them."""
    if not isinstance(benchmark, str) or benchmark not in SPLIT_TYPES:
        raise ValueError(f"Meta-World benchmark {benchmark!r} is not one of {list(BENCHMARKS)}")
    train, test = SPLIT_TYPES[benchmark]
    return train + tuple(t for t in test if t not in train)


def _metaworld():
    try:
        import metaworld
    except ImportError:
        raise ImportError("the Meta-World ids need metaworld: pip install 'metaworld==3.1.1'") from None
    return metaworld


def cache_dir() -> Path:
    """Where task caches live: ``$MTBENCH_CACHE``, else ``~/.cache/mtbench``."""
    return Path(os.environ.get("MTBENCH_CACHE") or Path.home() / ".cache" / "mtbench")


def _goals(tasks) -> dict[str, list[list[float]]]:
    goals: dict[str, list[list[float]]] = {}
    for task in tasks:
        goals.setdefault(task.env_name, []).append([float(v) for v in pickle.loads(task.data)["rand_vec"]])
    return goals


def _build(benchmark: str, seed: int) -> dict:
    """Meta-World's own goals for ``benchmark`` and seed, with each type's reset-space bounds."""
    mw = _metaworld()
    if benchmark in FULL:
        bench = getattr(mw, benchmark)(seed=seed)
        train, test = _goals(bench.train_tasks), _goals(bench.test_tasks)
    else:
        train, test = {}, {}
        for env_name in SUBSETS[benchmark]:
            bench = mw.ML1(env_name, seed=seed)
            train.update(_goals(bench.train_tasks))
            test.update(_goals(bench.test_tasks))
    bounds = {}
    for env_name in benchmark_types(benchmark):
        env = mw.ALL_V3_ENVIRONMENTS[env_name]()
        space = env._random_reset_space
        bounds[env_name] = [[float(v) for v in space.low], [float(v) for v in space.high]]
        env.close()
    return {"metaworld": _version(), "benchmark": benchmark, "seed": seed, "train": train, "test": test,
            "reset_space": bounds}


def _version() -> str:
    from importlib.metadata import version
    return version("metaworld")


def load_goals(benchmark: str, seed: int) -> dict:
    """The cached goals of ``benchmark`` at ``seed`` (module docstring: Task cache), built if missing."""
    path = cache_dir() / f"metaworld-{_version()}-{benchmark}-seed{seed}.json"
    if path.exists():
        try:
            data = json.loads(path.read_text())
            if data["benchmark"] == benchmark and data["seed"] == seed and set(data["reset_space"]) == set(benchmark_types(benchmark)):
                return data
            raise ValueError("it holds another benchmark or seed")
        except (OSError, ValueError, KeyError, TypeError) as error:
            warnings.warn(f"the Meta-World task cache {path} is corrupt ({error}); rebuilding it", stacklevel=2)
    data = _build(benchmark, seed)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f"{path.name}.{os.getpid()}.tmp")
    tmp.write_text(json.dumps(data, sort_keys=True))
    os.replace(tmp, path)
    return data


def _round_robin(types: tuple[str, ...], goals: dict[str, list]) -> list[tuple[str, dict]]:
    per_type = min(len(goals[t]) for t in types)
    return [(t, {"rand_vec": goals[t][k]}) for k in range(per_type) for t in types]


class _EndlessRedraw(Exception):
    """Meta-World's reset asked for a new rand_vec while the task fixes it: it would ask forever."""


def _refuse_endless_redraws(env) -> None:
    """Make ``env``'s reset raise :class:`_EndlessRedraw` where it would loop (module docstring: Endless redraws).

    Every ``reset_model`` draws the rand_vec once and draws again only to replace one it rejects; with a
    task set, each draw returns the same vector, so a second draw in one ``reset_model`` never ends.
    The wrappers hold the env by weak reference, so that they make no reference cycle.
    """
    cls, ref = type(env), weakref.ref(env)

    def reset_model():
        me = ref()
        me._mtbench_draws = 0
        return cls.reset_model(me)

    def draw():
        me = ref()
        me._mtbench_draws += 1
        if me._mtbench_draws > 1 and me._freeze_rand_vec:
            raise _EndlessRedraw
        return cls._get_state_rand_vec(me)

    env.reset_model, env._get_state_rand_vec = reset_model, draw


def _mw_task(env_name: str, rand_vec, env_cls):
    data = {"rand_vec": np.array(rand_vec), "env_cls": env_cls, "partially_observable": True}
    return _metaworld().Task(env_name=env_name, data=pickle.dumps(data))


def _reset_accepts(env_name: str, rand_vec: np.ndarray) -> bool:
    """Whether Meta-World's reset of ``env_name`` takes ``rand_vec`` as it is, tried on an idle env of the pool."""
    key = (env_name, None, 480, 480)  # a MetaWorldEnv's own key when it does not render
    cls = _metaworld().ALL_V3_ENVIRONMENTS[env_name]
    env = _POOL.take(key, lambda: cls(render_mode=None, width=480, height=480))
    try:
        env.set_task(_mw_task(env_name, rand_vec, type(env)))
        env.reset_model()
        return True
    except _EndlessRedraw:
        return False
    finally:
        _POOL.give(key, env)


def _sampler(env_name: str, low, high):
    low, high = np.asarray(low), np.asarray(high)

    def sample(rng: np.random.Generator) -> dict:
        rand_vec, redraws = rng.uniform(low, high), None
        while not _reset_accepts(env_name, rand_vec):
            # Redraws come from their own generator, so that ``rng`` gives every later task as before.
            redraws = redraws or np.random.default_rng(rand_vec.view(np.uint32))
            rand_vec = redraws.uniform(low, high)
        return {"rand_vec": rand_vec}
    return sample


def task_distribution(benchmark: str, types=None, seed: int = 0) -> TaskDistribution:
    """The fixed splits of ``benchmark`` (optionally only some of its types), from Meta-World's goals.

    Made once per process for each set of arguments (ML45's 5000 tasks take 0.15 s; a vector env makes
    one env per sub-env); the distribution and its tasks are immutable values.
    """
    benchmark_types(benchmark)  # an unknown benchmark, a bad seed: refused before any goals are built or cached
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or not 0 <= seed < 2**32:
        raise ValueError(f"task_seed must be an int from 0 to 2**32 - 1 (Meta-World's seed), got {seed!r}")
    return _task_distribution(benchmark, None if types is None else type_names(types), int(seed))


@functools.lru_cache(maxsize=None)
def _task_distribution(benchmark: str, types: tuple[str, ...] | None, seed: int) -> TaskDistribution:
    every = benchmark_types(benchmark)
    chosen = tuple(types) if types is not None else every
    train_types, test_types = SPLIT_TYPES[benchmark]
    train_types = tuple(t for t in train_types if t in chosen)
    test_types = tuple(t for t in test_types if t in chosen)
    unknown = [t for t in chosen if t not in every]
    if unknown or not train_types or not test_types:
        raise ValueError(f"Meta-World {benchmark} task types {list(chosen)} must be a subset of {list(every)} "
                         f"with at least one train type {list(SPLIT_TYPES[benchmark][0])} and one test type "
                         f"{list(SPLIT_TYPES[benchmark][1])}")
    data = load_goals(benchmark, seed)
    kinds = [TaskType(t, ("rand_vec",), _sampler(t, *data["reset_space"][t]), ((len(data["reset_space"][t][0]),),))
             for t in every if t in chosen]
    return TaskDistribution.from_splits(f"metaworld-{benchmark}", kinds, _round_robin(train_types, data["train"]),
                                        _round_robin(test_types, data["test"]), seed=seed)


class _Pool:
    """Idle Meta-World envs of the process, by type and render settings, shared by every MetaWorldEnv.

    A Meta-World env is about 30 MB (its MuJoCo model and data) and takes about 0.3 s to make. A
    MetaWorldEnv holds one at a time, that of its current type, and hands it back here when it
    switches type or closes, so a vector env of 16 sub-envs over ML45's 50 types holds 16 in use
    and at most ``IDLE_PER_TYPE`` idle ones per type, not 16 × 50. Reuse is safe: Meta-World
    resets an env's whole state (MuJoCo data, hand, objects, goal) from its task at every reset,
    which is how its own benchmarks use one env per class.

    Every env it made and that is still alive is closed at interpreter exit, before MuJoCo's EGL
    teardown (``MetaWorldEnv.render`` queues :meth:`close_all` for it): a rendering Meta-World env left
    to its own ``__del__`` would free its EGL context after MuJoCo's EGL module is gone and print a
    traceback.
    """

    IDLE_PER_TYPE = 2

    def __init__(self):
        self._idle: dict[tuple, list] = {}
        self._lock = threading.Lock()
        self._made: weakref.WeakSet = weakref.WeakSet()

    def take(self, key: tuple, make):
        with self._lock:
            idle = self._idle.get(key)
            if idle:
                return idle.pop()
        env = make()
        _refuse_endless_redraws(env)
        self._made.add(env)
        return env

    def close_all(self) -> None:
        for env in list(self._made):
            env.close()

    def give(self, key: tuple, env) -> None:
        with self._lock:
            idle = self._idle.setdefault(key, [])
            if len(idle) < self.IDLE_PER_TYPE:
                idle.append(env)
                return
        env.close()


_POOL = _Pool()


@family_options
class MetaWorldEnv(TaskEnv):
    """Meta-World envs behind one task-switching env (module docstring: the spec).

    Args:
        benchmark: ``"ML10"``, ``"ML45"``, ``"ReachPush"`` or ``"DoorDrawer"``.
        types: a subset of the benchmark's types (default all).
        task_seed: the seed of Meta-World's task generation (Meta-World's own ``seed`` argument).
        reward_mode: accepted for the common API; both modes give Meta-World's reward.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 80}

    def __init__(self, benchmark: str = "ReachPush", types=None, *, task_seed: int = 0, reward_mode: str = "original",
                 render_mode: str | None = None, width: int = 480, height: int = 480):
        self._mw_module = _metaworld()
        dist = task_distribution(benchmark, types, task_seed)
        self.benchmark = benchmark
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(OBS_DIM,), dtype=np.float64)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(ACT_DIM,), dtype=np.float64)
        self._render_kwargs = {"render_mode": render_mode, "width": int_option("width", width),
                               "height": int_option("height", height)}
        self._mw, self._mw_key = None, None  # the current type's Meta-World env, from the pool
        self._scene_stale = self._succeeded = False
        super().__init__(dist, reward_mode, render_mode)

    @property
    def metaworld_env(self):
        """The Meta-World env of the current task's type."""
        return self._mw

    def _apply_task(self, task: Task) -> None:
        key = (task.type, *self._render_kwargs.values())
        if key != self._mw_key:
            if self._mw is not None:
                _POOL.give(self._mw_key, self._mw)
            cls = self._mw_module.ALL_V3_ENVIRONMENTS[task.type]
            self._mw, self._mw_key = _POOL.take(key, lambda: cls(**self._render_kwargs)), key
        self._mw.set_task(_mw_task(task.type, task.params["rand_vec"], type(self._mw)))
        self._scene_stale = self._has_reset

    def _reset_mw(self):
        try:
            return self._mw.reset()
        except _EndlessRedraw:
            raise ValueError(f"Meta-World's {self.task.type} reset rejects this task's rand_vec "
                             f"{list(self.task.params['rand_vec'])} (object and goal too close) and, as the task "
                             f"fixes it, would redraw it forever; use a task from sample() or the splits") from None

    def _reset_state(self) -> np.ndarray:
        self._mw.seed(int(self.np_random.integers(2**31)))
        obs, _ = self._reset_mw()
        self._scene_stale = False
        self._succeeded = False
        return obs

    def _transition(self, action: np.ndarray):
        if self._scene_stale:  # set_task between resets: the new task starts from its own scene
            self._reset_mw()
            self._scene_stale = self._succeeded = False
        obs, reward, _, truncated, info = self._mw.step(action)
        reward = float(reward)
        info["reward_task"] = reward
        info["metaworld_success"] = now = bool(info["success"])
        self._succeeded = info["success"] = self._succeeded or now
        return obs, reward, False, truncated, info

    def goal(self) -> np.ndarray:
        """The current task's goal position (what the observation hides)."""
        return np.array(self._mw._get_pos_goal(), dtype=np.float64)

    def body_pose(self) -> dict[str, float]:
        """The hand (end effector) position, observation entries 0-2: it moves in 3-D."""
        x, y, z = self._mw.get_endeff_pos().tolist()
        return {"x": x, "y": y, "z": z}

    def task_marks(self) -> dict:
        return {"goal": self.goal().tolist()}

    def oracle(self):
        """Meta-World's scripted policy for the current task (see :func:`mtbench.oracle_policy`)."""
        return MetaWorldOracle(self)

    def render(self):
        if self.render_mode is None:
            raise RuntimeError("render() needs a render_mode; make the env with render_mode='rgb_array'")
        # gymnasium's renderer makes its EGL context current only when it holds several viewers: after any
        # other env rendered, it would draw into that env's context (a black frame).
        self._mw.mujoco_renderer._get_viewer(self.render_mode).make_context_current()
        frame = self._mw.render()
        close_before_egl_exits(_POOL.close_all)  # gymnasium makes the EGL context at the first render
        return frame

    def close(self):
        if self._mw is not None:
            if self.render_mode is None:
                _POOL.give(self._mw_key, self._mw)
            else:  # what close() releases includes the EGL context, which an idle env would keep
                self._mw.close()
            self._mw, self._mw_key = None, None
        super().close()


class MetaWorldOracle:
    """``policy(obs) -> action``: Meta-World's scripted policy for the env's current type, goal filled in."""

    def __init__(self, env: MetaWorldEnv):
        from metaworld.policies import ENV_POLICY_MAP
        self._env, self._map, self._policies = env, ENV_POLICY_MAP, {}
        # Meta-World's policies warn at every gain above 1 that the env clips the action (it does).
        warnings.filterwarnings("ignore", message=r"Constant\(s\) may be too high", category=UserWarning)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        task_type = self._env.task.type
        if task_type not in self._policies:
            self._policies[task_type] = self._map[task_type]()
        full = np.array(obs, dtype=np.float64)
        full[-3:] = self._env.goal()
        return np.clip(np.asarray(self._policies[task_type].get_action(full), dtype=np.float64), -1.0, 1.0)
