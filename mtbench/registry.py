"""The id table: every registered mtbench id with its metadata, registered with gymnasium once.

Entry points are strings, so ``import mtbench`` imports no MuJoCo, dm-control or Meta-World until
an env is made (the Meta-World type lists come from ``mtbench.tasks.metaworld``, which imports
neither at module level). The metadata here (types, sizes, episode length) is what ``mtbench list`` prints
without building an env; a test checks it against the built env, so it cannot drift.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym

from mtbench.task_env import REWARD_MODES
from mtbench.tasks import metaworld as _metaworld

NAMESPACE = "mtbench"


@dataclass(frozen=True)
class EnvInfo:
    """One registered id and what ``mtbench list`` says about it."""

    id: str
    family: str
    entry_point: str
    types: tuple[str, ...]
    obs_dim: int
    act_dim: int
    max_episode_steps: int
    description: str
    kwargs: dict[str, Any] = field(default_factory=dict)
    reward_modes: tuple[str, ...] = REWARD_MODES
    has_oracle: bool = True
    vector_entry_point: str | None = None
    in_demo: bool = True  # in ``mtbench demo``'s default table (not the full Meta-World benchmarks: minutes each)
    modes_differ: bool = True  # False where both reward modes are the package's own reward (dm-control, Meta-World)


def _family(family: str, entry_point: str, ids: dict[str, tuple[str, ...]], obs_dim: int | dict[str, int],
            act_dim: int, steps: int, body: str, doing: dict[str, str], has_oracle: bool = True) -> list[EnvInfo]:
    vector_entry_point = f"mtbench.vector:{family}"
    return [EnvInfo(id=f"{NAMESPACE}/{name}-v0", family=family, entry_point=entry_point, types=types,
                    obs_dim=obs_dim[name] if isinstance(obs_dim, dict) else obs_dim, act_dim=act_dim,
                    max_episode_steps=steps, description=f"{body}: {' or '.join(doing[t] for t in types)}",
                    kwargs={"types": types}, has_oracle=has_oracle, vector_entry_point=vector_entry_point)
            for name, types in ids.items()]


_ENVS: tuple[EnvInfo, ...] = tuple(
    _family("point", "mtbench.tasks.point:PointEnv",
            {"PointDir": ("dir",), "PointGoal": ("goal",), "PointDirGoal": ("dir", "goal")},
            obs_dim=2, act_dim=2, steps=20, body="2-D point (numpy)",
            doing={"dir": "move along a direction", "goal": "move to a goal and stay"})
    + _family("wheel", "mtbench.tasks.wheel:WheelEnv",
              {"WheelDir": ("dir",), "WheelGoal": ("goal",), "WheelDirGoal": ("dir", "goal")},
              obs_dim=10, act_dim=2, steps=200, body="two-wheeled robot (MuJoCo)",
              doing={"dir": "drive along a direction", "goal": "drive to a goal and stop"})
    + _family("ant", "mtbench.tasks.ant:AntEnv",
              {"AntForwardBackward": ("forward", "backward"), "AntDir": ("dir",), "AntGoal": ("goal",),
               "AntDirGoal": ("dir", "goal")},
              obs_dim={"AntForwardBackward": 27, "AntDir": 27, "AntGoal": 113, "AntDirGoal": 113}, act_dim=8,
              steps=200, body="MuJoCo Ant (PEARL)", has_oracle=False,
              doing={"forward": "run forward", "backward": "run backward", "dir": "run along a direction",
                     "goal": "walk to a goal"})
    + _family("cheetah", "mtbench.tasks.cheetah:HalfCheetahEnv",
              {"HalfCheetahVel": ("vel",), "HalfCheetahForwardBackward": ("forward", "backward")},
              obs_dim=20, act_dim=6, steps=200, body="MuJoCo HalfCheetah (PEARL)", has_oracle=False,
              doing={"vel": "run at a target velocity", "forward": "run forward", "backward": "run backward"})
    + _family("pusher", "mtbench.tasks.pusher:PusherEnv",
              {"PusherBlocks": ("to-goal", "from-goal", "to-block", "from-block"), "PusherToGoal": ("to-goal",),
               "PusherGoalTypes": ("to-goal", "from-goal")},
              obs_dim=18, act_dim=3, steps=100, body="planar pusher, 3 blocks (MuJoCo, MAESN)",
              doing={"to-goal": "push the block to a goal", "from-goal": "push the block away from a goal",
                     "to-block": "push the block to another block", "from-block": "push the block away from another"})
)
_ENVS += tuple(
    EnvInfo(id=f"{NAMESPACE}/DMC{body.capitalize()}-v0", family="dmc", entry_point="mtbench.tasks.dmc:DMCEnv",
            types=types, obs_dim=obs, act_dim=act, max_episode_steps=1000,
            description=f"dm-control {body}: {', '.join(types)}", kwargs={"body": body, "types": types},
            has_oracle=False, vector_entry_point="mtbench.vector:dmc", modes_differ=False)
    for body, types, obs, act in (("walker", ("stand", "walk", "run"), 24, 6), ("cheetah", ("forward", "backward"), 17, 6),
                                  ("hopper", ("stand", "hop"), 15, 4)))
_METAWORLD_ABOUT = {"ML10": "Meta-World ML10 (10 train, 5 new test types)", "ML45": "Meta-World ML45 (45 train, 5 new test types)",
                    "ReachPush": "Meta-World: reach or push", "DoorDrawer": "Meta-World: open or close a door or a drawer"}
_ENVS += tuple(
    EnvInfo(id=f"{NAMESPACE}/MetaWorld{name}-v0", family="metaworld", entry_point="mtbench.tasks.metaworld:MetaWorldEnv",
            types=_metaworld.benchmark_types(name), obs_dim=_metaworld.OBS_DIM, act_dim=_metaworld.ACT_DIM,
            max_episode_steps=_metaworld.MAX_EPISODE_STEPS, description=_METAWORLD_ABOUT[name],
            kwargs={"benchmark": name}, vector_entry_point="mtbench.vector:metaworld", in_demo=name not in _metaworld.FULL,
            modes_differ=False)
    for name in _metaworld.BENCHMARKS)
_BY_ID = {info.id: info for info in _ENVS}


def list_envs(family: str | None = None) -> tuple[EnvInfo, ...]:
    """Every registered id's metadata, in table order (optionally one family's)."""
    if family is None:
        return _ENVS
    families = sorted({info.family for info in _ENVS})
    if family not in families:
        raise ValueError(f"family {family!r} is not one of {families}")
    return tuple(info for info in _ENVS if info.family == family)


def env_info(env_id: str) -> EnvInfo:
    """The metadata of ``env_id``; a ValueError naming the registered ids if it is unknown."""
    try:
        return _BY_ID[env_id]
    except KeyError:
        raise ValueError(f"unknown mtbench id {env_id!r}; registered ids: {sorted(_BY_ID)}") from None


def register_all() -> None:
    """Register every id with gymnasium (a no-op when already registered)."""
    for info in _ENVS:
        if info.id in gym.registry:
            continue
        # Two of gym.make's default wrappers cost a tenth of a small env's step and add nothing
        # here: the passive env checker re-checks on every step what the test suite's check_env
        # proves for every id (gym.make(..., disable_env_checker=False) brings it back), and
        # TaskEnv itself refuses a step before the first reset, as OrderEnforcing would.
        gym.register(id=info.id, entry_point=info.entry_point, max_episode_steps=info.max_episode_steps,
                     kwargs=dict(info.kwargs), disable_env_checker=True, order_enforce=False,
                     vector_entry_point=info.vector_entry_point)
