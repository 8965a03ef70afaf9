"""dm-control bodies whose tasks differ only in what is rewarded: the discrete-type setting.

Each id is one dm-control suite body (Tassa et al. 2018, the ``dm-control`` package, 1.0.28)
with several of its tasks as task types, through dm-control's own physics, initial-state
randomisation and reward code; the type is switchable per episode on one physics instance. One
task per type (the tasks have no parameters), so the test tasks are the train tasks, as PEARL's
Ant-Forward-Backward.

Ids: ``mtbench/DMCWalker-v0`` (stand, walk, run), ``mtbench/DMCCheetah-v0`` (forward, backward),
``mtbench/DMCHopper-v0`` (stand, hop).

## Task types

| body | type | reward (dm-control's, in [0, 1] per step) |
| --- | --- | --- |
| walker | stand | ``walker.PlanarWalker(move_speed=0)``: upright torso at height ≥ 1.2 m |
| walker | walk | ``PlanarWalker(move_speed=1)``: standing × forward speed ≥ 1 m/s |
| walker | run | ``PlanarWalker(move_speed=8)``: standing × forward speed ≥ 8 m/s |
| cheetah | forward | ``cheetah.Cheetah``: tolerance(speed, ≥ 10 m/s, linear margin 10) |
| cheetah | backward | the same with the speed negated (mtbench's: dm-control has no backward task) |
| hopper | stand | ``hopper.Hopper(hopping=False)``: torso height in [0.6, 2] m × small control |
| hopper | hop | ``Hopper(hopping=True)``: torso height × forward speed ≥ 2 m/s |

The reward is ``info["reward_task"]``. ``reward_mode`` is accepted for the common API; both modes
give dm-control's rewards, which are already on one scale ([0, 1] per step) for every type.

## Task features

``task_distribution.task_features(task)`` (what ``mtbench.TaskFeaturesObservation`` appends, for
known-task and multi-task agents; meta-RL agents never see it) is the one-hot of the type over
``types``, then one block per type in ``types`` order, the task's own filled and the others zero.
The types have no parameters, so the one-hot is all there is. Lengths: ``mtbench/DMCWalker-v0`` 3,
``mtbench/DMCCheetah-v0`` 2, ``mtbench/DMCHopper-v0`` 2.

## Observation (24)

Walker: dm-control's observation dict flattened in its own order, as float32 (every DMC id's
observations are flat float32 arrays; rewards stay Python floats).

| index | quantity |
| --- | --- |
| 0-13 | ``orientations``: xx, xz of each of the 7 bodies' frames |
| 14 | ``height``: torso height (m) |
| 15-23 | ``velocity``: the 9 generalised velocities |

## Observation (17)

Cheetah.

| index | quantity |
| --- | --- |
| 0-7 | ``position``: qpos without the root's x |
| 8-16 | ``velocity``: the 9 generalised velocities |

## Observation (15)

Hopper.

| index | quantity |
| --- | --- |
| 0-5 | ``position``: qpos without the root's x |
| 6-12 | ``velocity``: the 7 generalised velocities |
| 13, 14 | ``touch``: toe and heel touch sensors (log(1 + force)) |

## Action

dm-control's actuators, each in [-1, 1] (walker 6, cheetah 6, hopper 4). Out-of-range finite
actions are clipped; NaN, infinity or the wrong shape raise ValueError.

## Episode

dm-control's control timesteps (walker 0.025 s, cheetah 0.01 s, hopper 0.02 s) and its 1000-step
episodes. Never terminates; TimeLimit truncates at 1000. The initial state is dm-control's
randomisation (joint angles drawn from the task's own RandomState, seeded from the env's
``np_random`` at every reset, so the same seed gives the same episode). No oracle exists.

## Version history

- v0: first release. Its observations were float64 in its first commits (from e258c12,
  2026-12-12); they became float32 in commit b07ff7d the same day, as the issue that specified
  the ids asks, before that issue closed.
"""

from __future__ import annotations

import collections

import mujoco
import numpy as np
from gymnasium import spaces

from mtbench.mujoco_env import released_renderer
from mtbench.task import Task, TaskDistribution, fixed_task
from mtbench.task_env import TaskEnv, family_options, int_option, type_names

MAX_EPISODE_STEPS = 1000
BODIES = {"walker": ("stand", "walk", "run"), "cheetah": ("forward", "backward"), "hopper": ("stand", "hop")}
OBS_DIMS = {"walker": 24, "cheetah": 17, "hopper": 15}
TYPES = tuple(sorted({t for types in BODIES.values() for t in types}))


def _suite():
    try:
        from dm_control.rl import control
        from dm_control.suite import cheetah, hopper, walker
    except ImportError:
        raise ImportError("the DMC ids need dm-control: pip install 'dm-control==1.0.28'") from None
    return control, cheetah, hopper, walker


def _body_tasks(body: str):
    """(physics, {type: dm-control task}, control timestep) for ``body``."""
    control, cheetah, hopper, walker = _suite()
    if body == "walker":
        physics = walker.Physics.from_xml_string(*walker.get_model_and_assets())
        tasks = {"stand": walker.PlanarWalker(move_speed=0), "walk": walker.PlanarWalker(move_speed=walker._WALK_SPEED),
                 "run": walker.PlanarWalker(move_speed=walker._RUN_SPEED)}
        return physics, tasks, walker._CONTROL_TIMESTEP
    if body == "cheetah":
        physics = cheetah.Physics.from_xml_string(*cheetah.get_model_and_assets())

        class Backward(cheetah.Cheetah):
            """dm-control's Cheetah run reward on the negated speed."""

            def get_reward(self, physics):
                from dm_control.utils import rewards
                return rewards.tolerance(-physics.speed(), bounds=(cheetah._RUN_SPEED, float("inf")),
                                         margin=cheetah._RUN_SPEED, value_at_margin=0, sigmoid="linear")

        return physics, {"forward": cheetah.Cheetah(), "backward": Backward()}, physics.timestep()
    if body == "hopper":
        physics = hopper.Physics.from_xml_string(*hopper.get_model_and_assets())
        return physics, {"stand": hopper.Hopper(hopping=False), "hop": hopper.Hopper(hopping=True)}, hopper._CONTROL_TIMESTEP
    raise ValueError(f"body {body!r} is not one of {sorted(BODIES)}")


def task_distribution(body: str, types=None) -> TaskDistribution:
    """One task per type of ``body`` (test tasks = train tasks)."""
    if not isinstance(body, str) or body not in BODIES:
        raise ValueError(f"body {body!r} is not one of {sorted(BODIES)}")
    types = BODIES[body] if types is None else type_names(types)
    unknown = [t for t in types if t not in BODIES[body]]
    if unknown or not types:
        raise ValueError(f"DMC {body} task types {list(types)} must be a non-empty subset of {BODIES[body]}")
    return TaskDistribution(f"dmc-{body}-" + "-".join(types), [fixed_task(t) for t in types],
                            num_train_tasks=len(types), num_test_tasks=len(types), test_is_train=True)


@family_options
class DMCEnv(TaskEnv):
    """A dm-control body with several tasks (module docstring: the spec)."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 40}

    def __init__(self, body: str = "walker", types=None, *, reward_mode: str = "original",
                 render_mode: str | None = None, width: int = 240, height: int = 240):
        dist = task_distribution(body, types)
        self.body = body
        self.physics, self._tasks, control_timestep = _body_tasks(body)
        self._n_sub_steps = max(1, int(round(control_timestep / self.physics.timestep())))
        self.dt = self._n_sub_steps * self.physics.timestep()
        self.metadata = {**self.metadata, "render_fps": int(round(1.0 / self.dt))}
        n_act = self.physics.model.nu
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(OBS_DIMS[body],), dtype=np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(n_act,), dtype=np.float64)
        self._width, self._height, self._renderer = int_option("width", width), int_option("height", height), None
        self._dm_task = None
        self._rootx = int(self.physics.model.jnt_qposadr[self.physics.model.name2id("rootx", "joint")])
        super().__init__(dist, reward_mode, render_mode)

    def body_pose(self) -> dict[str, float]:
        """The root's x alone (its ``rootx`` slide): the bodies move forward and backward in a plane."""
        return {"x": float(self.physics.data.qpos[self._rootx])}

    def _apply_task(self, task: Task) -> None:
        self._dm_task = self._tasks[task.type]

    def _observe(self) -> np.ndarray:
        obs: collections.OrderedDict = self._dm_task.get_observation(self.physics)
        return np.concatenate([np.asarray(v, dtype=np.float32).ravel() for v in obs.values()])

    def _reset_state(self) -> np.ndarray:
        task = self._dm_task
        task._random = np.random.RandomState(int(self.np_random.integers(2**31)))
        with self.physics.reset_context():
            task.initialize_episode(self.physics)
        return self._observe()

    def _transition(self, action: np.ndarray):
        task, physics = self._dm_task, self.physics
        task.before_step(action, physics)
        physics.step(self._n_sub_steps)
        task.after_step(physics)
        reward = float(task.get_reward(physics))
        return self._observe(), reward, False, False, {"reward_task": reward}

    def render(self):
        if self.render_mode is None:
            raise RuntimeError("render() needs a render_mode; make the env with render_mode='rgb_array'")
        if self._renderer is None:
            self._renderer, self._release_renderer = released_renderer(self, self.physics.model.ptr, self._height,
                                                                       self._width)
        self._renderer.update_scene(self.physics.data.ptr, camera=0 if self.physics.model.ncam else -1)
        return self._renderer.render()

    def close(self):
        if self._renderer is not None:
            self._release_renderer()
            self._renderer = None
        super().close()
