"""Pusher: a planar hand pushes one of several blocks toward or away from a goal or another block.

The multi-block Pusher of MAESN (Gupta et al. 2018, ``maesn/rllab/envs/mujoco/pusher.py``) with the
discrete task types of the Modular PEARL paper (``modular_meta_rl.txt``, section 4). The arm and
table are ``mtbench/assets/pusher.xml``: a hand on slide-x, slide-y and hinge joints carrying a
flat paddle (0.03 m × 0.14 m), driven by motors against joint damping (gear 10 N, damping 10 N s/m:
top speed about 1 m/s; the hinge gear 1 N m). ``n_blocks`` blocks (cubes of 0.1 m, 0.5 kg, each
its own colour) are added with ``mujoco.MjSpec``; each slides on the table through x and y slide
joints with damping 2 N s/m and dry friction 1 N (the table itself takes no contacts), so a block
stops within a few centimetres once the paddle leaves it.

Ids: ``mtbench/PusherBlocks-v0`` (to-goal, from-goal, to-block, from-block),
``mtbench/PusherToGoal-v0`` (to-goal: MAESN's task), ``mtbench/PusherGoalTypes-v0`` (to-goal,
from-goal: the smallest discrete jump). Default ``n_blocks`` 3 (2 to 5 allowed).

## Layout and tasks

Block i starts on lane i, y_i = linspace(−0.4, 0.4, n_blocks)[i] (plus U(−0.02, 0.02)), at
x ~ U[0.35, 0.65] (MAESN's range); the hand starts at (0, 0) facing +x. A task is its type, the
target block, the goal or the reference block, and the initial block x positions (``layout``), so
the same task always starts from the same layout. The target block is not observed: the agent
infers it (and the goal) from rewards.

| type | parameters | original reward | balanced reward | success (at the step) |
| --- | --- | --- | --- | --- |
| to-goal | target, goal (x ~ U[0.75, 0.95] on the target's lane), layout | −5·d | 5·(d₀ − d₁)/dt | d ≤ 0.1 m |
| from-goal | target, goal (as to-goal), layout | 5·d | 5·(d₁ − d₀)/dt | d ≥ d_start + 0.2 m |
| to-block | target, reference (another block), layout | −5·d | 5·(d₀ − d₁)/dt | d ≤ 0.15 m (touching is 0.1 m) |
| from-block | target, reference (another block), layout | 5·d | 5·(d₁ − d₀)/dt | d ≥ d_start + 0.2 m |

d is the distance from the target block's centre to its reference point: the goal g, or the
reference block's centre (which may move); d₀ and d₁ before and after the step, d_start at the
episode's start; dt = 0.05 s. The task reward is ``info["reward_task"]``; 'to-goal' original is
MAESN's −5·‖goal − block‖. Both modes add ``info["reward_ctrl"]`` = −0.01·‖a‖² and, with
``shaping="dense"`` (the default; the paper found agents do not find the block without it),
``info["reward_shaping"]`` for bringing the hand to the target block: −0.5·h in original mode,
0.5·(h₀ − h₁)/dt in balanced mode, h the hand-to-block distance (m); ``shaping="none"`` drops it.
The balanced terms are the time derivatives of the original ones: the task term is 5 × the
target block's speed toward ('to-') or away from ('from-') its reference point, one scale and
sign for every type, where the original distance terms differ in sign and offset (a 'from-'
task pays for standing still); the balanced shaping pays for the approach once (it telescopes).

## Task features

``task_distribution.task_features(task)`` (what ``mtbench.TaskFeaturesObservation`` appends, for
known-task and multi-task agents; meta-RL agents never see it) is the one-hot of the type over
``types``, then one block per type in ``types`` order, the task's own filled and the others zero.
Blocks: the objective, not the layout. to-goal and from-goal: the target block's one-hot over the
``n_blocks`` blocks, then the goal's (x, y) in m (n_blocks + 2 values); to-block and from-block: the
target block's one-hot, then the reference block's (2·n_blocks). ``layout`` and ``lane_jitter`` are
left out: every observation shows where the blocks are. Lengths (n_blocks 3):
``mtbench/PusherBlocks-v0`` 26, ``mtbench/PusherToGoal-v0`` 6, ``mtbench/PusherGoalTypes-v0`` 12.

## Observation (18)

With n_blocks = 3 (in general 6 + 4·n_blocks entries, in the same order):

| index | quantity | unit |
| --- | --- | --- |
| 0, 1 | hand x, y | m |
| 2 | hand angle | rad |
| 3-8 | block 0, 1, 2: x, y each | m |
| 9, 10 | hand velocity ẋ, ẏ | m/s |
| 11 | hand angular velocity | rad/s |
| 12-17 | block 0, 1, 2: ẋ, ẏ each | m/s |

## Action (3)

Motor commands for hand x, hand y and the hinge, each in [-1, 1]. Out-of-range finite actions are
clipped; NaN, infinity or the wrong shape raise ValueError.

## Episode

100 steps (MAESN's), frame_skip 5 at a 0.01 s timestep. Never terminates; TimeLimit truncates.
The hand's start is perturbed by U(−0.02, 0.02) in x and y (``reset_noise_scale``).

## Oracle

:class:`PusherOracle` knows the task: it computes the push direction u (toward or away from the
reference point), turns the paddle to face u, moves the hand to a point behind the block
(detouring around it when the block is in the way), then pushes along u while steering the
block's sideways error to zero. Success at the last step on the 40 test tasks (10 of each type)
at the default settings (``tests/tasks/test_pusher.py`` checks at least 80% and these figures):
to-goal 100%, from-goal 100%, to-block 100%, from-block 100%; also 100% of each type on the first
40 train tasks, in both reward modes. With 2 blocks every type is at 100% too; with 5 blocks
(lanes 0.2 m apart) 'to-block' falls to 50%, as the hand's sideways path meets the neighbours.

## Provenance and deliberate deviations

From MAESN: the planar 3-DoF hand, blocks on x/y slide joints, lanes, block x ~ U[.35, .65],
goal x ~ U[.75, .95], 100-step episodes, the −5·distance reward of to-goal, the observation of arm
state and every block (target hidden). mtbench adds the three other types, the balanced mode,
the shaping term, block friction as joint damping and dry friction (MAESN's blocks slid on the
table's contact friction), generated blocks for any n_blocks, and a control cost.

## Rendering

``render_mode="rgb_array"`` looks down on the table (camera ``top``). The model's green disk marks
a goal; the frame also shows the target block on a dark disk, the reference block on a grey one,
and an arrow from the target block toward ('to-') or away from ('from-') its reference point.
These are drawn into the frame, not the model (:mod:`mtbench.mujoco_env`), so physics and
observations are those of an env that never renders.

## Version history

- v0: first release.
"""

from __future__ import annotations

import math
from functools import lru_cache
from math import sqrt

import mujoco
import numpy as np
from gymnasium import spaces

from mtbench.mujoco_env import MujocoEnv, asset_path, draw_arrow, draw_disk
from mtbench.task import Task, TaskDistribution, TaskType
from mtbench.task_env import family_options, float_option, type_names

TYPES = ("to-goal", "from-goal", "to-block", "from-block")
N_BLOCKS = 3
MIN_BLOCKS, MAX_BLOCKS = 2, 5
ACT_DIM = 3
FRAME_SKIP = 5
MAX_EPISODE_STEPS = 100
NUM_TRAIN_TASKS = 100
NUM_TEST_TASKS = 40
LANE_HALF_SPAN = 0.4
BLOCK_HALF = 0.05
BLOCK_X = (0.35, 0.65)
GOAL_X = (0.75, 0.95)
DISTANCE_WEIGHT = 5.0
SHAPING_WEIGHT = 0.5
CTRL_COST_WEIGHT = 0.01
TO_GOAL_SUCCESS = 0.1
TO_BLOCK_SUCCESS = 0.15
FROM_SUCCESS_GAIN = 0.2
RESET_NOISE_SCALE = 0.02
SHAPINGS = ("dense", "none")
COLOURS = ((0.85, 0.2, 0.2), (0.2, 0.45, 0.85), (0.95, 0.75, 0.1), (0.55, 0.25, 0.7), (0.15, 0.65, 0.35))


def _norm(dx: float, dy: float) -> float:
    return math.sqrt(dx * dx + dy * dy)


def obs_dim(n_blocks: int) -> int:
    return 6 + 4 * n_blocks


def lanes(n_blocks: int) -> np.ndarray:
    return np.linspace(-LANE_HALF_SPAN, LANE_HALF_SPAN, n_blocks)


def _check_blocks(n_blocks) -> int:
    if isinstance(n_blocks, bool) or not isinstance(n_blocks, (int, np.integer)) or not MIN_BLOCKS <= n_blocks <= MAX_BLOCKS:
        raise ValueError(f"n_blocks must be an int from {MIN_BLOCKS} to {MAX_BLOCKS}, got {n_blocks!r}")
    return int(n_blocks)


def _task_type(name: str, n_blocks: int) -> TaskType:
    lane_y = lanes(n_blocks)

    def sample(rng: np.random.Generator) -> dict:
        layout = tuple(float(x) for x in rng.uniform(*BLOCK_X, size=n_blocks))
        jitter = tuple(float(y) for y in rng.uniform(-0.02, 0.02, size=n_blocks))
        target = int(rng.integers(n_blocks))
        params = {"layout": layout, "lane_jitter": jitter, "target": float(target)}
        if name.endswith("goal"):
            params["goal"] = (float(rng.uniform(*GOAL_X)), float(lane_y[target] + jitter[target]))
        else:
            others = [i for i in range(n_blocks) if i != target]
            params["reference"] = float(others[int(rng.integers(len(others)))])
        return params

    def features(params) -> list[float]:
        # The objective, not the initial layout (which every observation shows): the target block
        # one-hot, then the goal's (x, y) or the reference block one-hot.
        target = np.eye(n_blocks)[int(params["target"])].tolist()
        if name.endswith("goal"):
            return target + list(params["goal"])
        return target + np.eye(n_blocks)[int(params["reference"])].tolist()

    names = ("layout", "lane_jitter", "target", "goal" if name.endswith("goal") else "reference")
    shapes = ((n_blocks,), (n_blocks,), (), (2,) if name.endswith("goal") else ())
    num_features = n_blocks + (2 if name.endswith("goal") else n_blocks)
    return TaskType(name, names, sample, shapes, features=features, num_features=num_features)


def task_distribution(types=TYPES, *, n_blocks: int = N_BLOCKS, num_train_tasks=NUM_TRAIN_TASKS,
                      num_test_tasks=NUM_TEST_TASKS, seed=0) -> TaskDistribution:
    """The Pusher family's distribution over ``types`` (a subset of ``TYPES``) with ``n_blocks`` blocks."""
    types = type_names(types)
    unknown = [t for t in types if t not in TYPES]
    if unknown or not types:
        raise ValueError(f"Pusher task types {list(types)} must be a non-empty subset of {TYPES}")
    n_blocks = _check_blocks(n_blocks)
    return TaskDistribution(f"pusher{n_blocks}-" + "-".join(types), [_task_type(t, n_blocks) for t in types],
                            num_train_tasks=num_train_tasks, num_test_tasks=num_test_tasks, seed=seed)


@lru_cache(maxsize=None)
def _model_xml(n_blocks: int) -> str:
    """The arm and table of pusher.xml with ``n_blocks`` blocks added through MjSpec, as MJCF."""
    spec = mujoco.MjSpec.from_file(asset_path("pusher.xml"))
    for i in range(n_blocks):
        # At the origin, so that the slide joints' values are the block's world x and y.
        body = spec.worldbody.add_body(name=f"block{i}", pos=[0.0, 0.0, BLOCK_HALF])
        for axis, name in (((1, 0, 0), "x"), ((0, 1, 0), "y")):
            body.add_joint(name=f"block{i}_{name}", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=list(axis),
                           damping=2.0, frictionloss=1.0)
        body.add_geom(name=f"block{i}", type=mujoco.mjtGeom.mjGEOM_BOX, size=[BLOCK_HALF] * 3, mass=0.5,
                      rgba=[*COLOURS[i], 1.0])
    spec.compile()
    return spec.to_xml()


def build_model(n_blocks: int) -> mujoco.MjModel:
    """The compiled Pusher model with ``n_blocks`` blocks (qpos: hand x, y, angle, then x, y per block)."""
    return mujoco.MjModel.from_xml_string(_model_xml(_check_blocks(n_blocks)))


@family_options
class PusherEnv(MujocoEnv):
    """The Pusher family (module docstring: the spec). Options are keyword arguments of gym.make."""

    def __init__(self, types=TYPES, *, reward_mode: str = "original", n_blocks: int = N_BLOCKS,
                 shaping: str = "dense", num_train_tasks: int = NUM_TRAIN_TASKS, num_test_tasks: int = NUM_TEST_TASKS,
                 task_seed: int = 0, ctrl_cost_weight: float = CTRL_COST_WEIGHT, shaping_weight: float = SHAPING_WEIGHT,
                 reset_noise_scale: float = RESET_NOISE_SCALE, render_mode: str | None = None, width: int = 480,
                 height: int = 480, camera: str | int = "top"):
        if shaping not in SHAPINGS:
            raise ValueError(f"shaping {shaping!r} is not one of {SHAPINGS}")
        dist = task_distribution(types, n_blocks=n_blocks, num_train_tasks=num_train_tasks,
                                 num_test_tasks=num_test_tasks, seed=task_seed)
        self.n_blocks = int(n_blocks)
        self.shaping = shaping
        self.ctrl_cost_weight = float_option("ctrl_cost_weight", ctrl_cost_weight)
        self.shaping_weight = float_option("shaping_weight", shaping_weight) if shaping == "dense" else 0.0
        self.reset_noise_scale = float_option("reset_noise_scale", reset_noise_scale)
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(obs_dim(self.n_blocks),), dtype=np.float64)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(ACT_DIM,), dtype=np.float64)
        self._target = 0
        self._reference = None  # a goal (x, y), or a block index
        self._toward = True
        self._start_distance = 0.0
        super().__init__(build_model(self.n_blocks), FRAME_SKIP, task_distribution=dist, reward_mode=reward_mode,
                         render_mode=render_mode, width=width, height=height, camera=camera)

    # Readouts.
    def block_xy(self, i: int) -> tuple[float, float]:
        return float(self.data.qpos[3 + 2 * i]), float(self.data.qpos[4 + 2 * i])

    def hand_xy(self) -> tuple[float, float]:
        return float(self.data.qpos[0]), float(self.data.qpos[1])

    def reference_xy(self, qpos=None) -> tuple[float, float]:
        """The target block's reference point: the goal, or the reference block's centre."""
        if isinstance(self._reference, tuple):
            return self._reference
        q = self.data.qpos if qpos is None else qpos
        return float(q[3 + 2 * self._reference]), float(q[4 + 2 * self._reference])

    def body_pose(self) -> dict[str, float]:
        """The hand's x, y and angle, then every block's x, y (``block{i}_x``, ``block{i}_y``)."""
        q = self._qpos.tolist()
        pose = {"x": q[0], "y": q[1], "heading": q[2]}
        for i in range(self.n_blocks):
            pose[f"block{i}_x"], pose[f"block{i}_y"] = q[3 + 2 * i], q[4 + 2 * i]
        return pose

    def task_marks(self) -> dict:
        """The target block, and the goal (with the 'to-goal' success radius) or the reference block."""
        marks = {"target_block": self._target}
        if isinstance(self._reference, tuple):
            marks["goal"] = list(self._reference)
            if self.task.type == "to-goal":
                marks["goal_radius"] = TO_GOAL_SUCCESS
        else:
            marks["reference_block"] = self._reference
        return marks

    def _draw_task(self, scene: mujoco.MjvScene) -> None:
        """The target block on a dark disk, the reference block on a grey one, and the push's way as an arrow."""
        bx, by = self.block_xy(self._target)
        draw_disk(scene, (bx, by), 1.8 * BLOCK_HALF, (0.1, 0.1, 0.1, 0.5))
        if not isinstance(self._reference, tuple):
            draw_disk(scene, self.block_xy(self._reference), 1.8 * BLOCK_HALF, (0.5, 0.5, 0.5, 0.5))
        rx, ry = self.reference_xy()
        toward = math.atan2(ry - by, rx - bx)
        draw_arrow(scene, (bx, by, 2.5 * BLOCK_HALF), toward if self._toward else toward + math.pi,
                   length=5 * BLOCK_HALF, width=0.008, rgba=(0.1, 0.1, 0.1, 0.9))

    def _observe(self) -> np.ndarray:
        return np.concatenate((self._qpos, self._qvel))

    def _apply_task(self, task: Task) -> None:
        self._target = int(task.params["target"])
        self._toward = task.type.startswith("to-")
        self._reference = tuple(task.params["goal"]) if "goal" in task.params else int(task.params["reference"])
        self._t = 3 + 2 * self._target
        self._r = -1 if "goal" in task.params else 3 + 2 * self._reference
        self._goal = self._reference if "goal" in task.params else (0.0, 0.0)
        self._sign = 1.0 if self._toward else -1.0
        self._balanced = self.reward_mode == "balanced"
        self._success_within = TO_GOAL_SUCCESS if task.type == "to-goal" else TO_BLOCK_SUCCESS
        mocap = self.model.body("goal_marker").mocapid[0]
        self.data.mocap_pos[mocap] = (*task.params["goal"], 0.001) if "goal" in task.params else (0.0, 0.0, -1.0)
        self._start_measures()

    def _start_measures(self) -> None:
        """The distances the next step's rewards start from, and the 'from-' success line."""
        self._last = self._measure(self._qpos.tolist())
        self._start_distance = self._last[0]
        self._success_beyond = self._start_distance + FROM_SUCCESS_GAIN

    def _reset_state(self) -> np.ndarray:
        self._reset_physics()
        task = self.task
        qpos, qvel = self.init_qpos.copy(), self.init_qvel.copy()
        noise = self.reset_noise_scale
        qpos[0] += self.np_random.uniform(-noise, noise)
        qpos[1] += self.np_random.uniform(-noise, noise)
        for i, (x, y, jitter) in enumerate(zip(task.params["layout"], lanes(self.n_blocks), task.params["lane_jitter"])):
            qpos[3 + 2 * i] = x
            qpos[4 + 2 * i] = y + jitter
        self._apply_task(task)
        self.set_state(qpos, qvel)
        self._start_measures()
        return self._observe()

    def _measure(self, q: list[float]) -> tuple[float, float]:
        """(target block to its reference point, hand to target block) for qpos ``q``."""
        t, r = self._t, self._r
        bx, by = q[t], q[t + 1]
        if r < 0:
            rx, ry = self._goal
        else:
            rx, ry = q[r], q[r + 1]
        dx, dy, hx, hy = bx - rx, by - ry, q[0] - bx, q[1] - by
        return sqrt(dx * dx + dy * dy), sqrt(hx * hx + hy * hy)  # as _norm, inlined

    def _transition(self, action: np.ndarray):
        d0, h0 = self._last  # measured after the previous step (or the reset)
        if self._simulate(action):
            return self._diverged()
        d1, h1 = self._last = self._measure(self._qpos.tolist())
        if self._balanced:  # the time derivatives of the original terms
            task_reward = self._sign * DISTANCE_WEIGHT * (d0 - d1) / self._dt
            shaping = self.shaping_weight * (h0 - h1) / self._dt
        else:
            task_reward = -self._sign * DISTANCE_WEIGHT * d1
            shaping = -self.shaping_weight * h1
        a0, a1, a2 = action.tolist()
        ctrl = -self.ctrl_cost_weight * (a0 * a0 + a1 * a1 + a2 * a2)
        success = d1 <= self._success_within if self._toward else d1 >= self._success_beyond
        info = {"reward_task": task_reward, "reward_shaping": shaping, "reward_ctrl": ctrl, "success": success,
                "distance": d1}
        return np.concatenate((self._qpos, self._qvel)), task_reward + shaping + ctrl, False, False, info

    def oracle(self):
        """The scripted controller for the current task (see :func:`mtbench.oracle_policy`)."""
        return PusherOracle(self)

    # The vector env's path: the same step for a batch of envs, as arrays.
    @classmethod
    def batch_tasks(cls, envs) -> dict:
        goal = [e._reference if isinstance(e._reference, tuple) else (0.0, 0.0) for e in envs]
        return {"target": np.array([e._target for e in envs]), "toward": np.array([e._toward for e in envs]),
                "has_goal": np.array([isinstance(e._reference, tuple) for e in envs]), "goal": np.array(goal),
                "reference": np.array([0 if isinstance(e._reference, tuple) else e._reference for e in envs]),
                "kind": np.array([e.task.type for e in envs]), "balanced": envs[0].reward_mode == "balanced",
                "shaping": np.array([e.shaping_weight for e in envs]), "ctrl": np.array([e.ctrl_cost_weight for e in envs]),
                "dt": envs[0].dt}

    @classmethod
    def batch_transition(cls, envs, tasks: dict, qpos0, qpos, qvel, actions, readouts):
        n = len(envs)
        rows = np.arange(n)
        t, r = 3 + 2 * tasks["target"], 3 + 2 * tasks["reference"]

        def distances(q):
            bx, by = q[rows, t], q[rows, t + 1]
            rx = np.where(tasks["has_goal"], tasks["goal"][:, 0], q[rows, r])
            ry = np.where(tasks["has_goal"], tasks["goal"][:, 1], q[rows, r + 1])
            dx, dy, hx, hy = bx - rx, by - ry, q[:, 0] - bx, q[:, 1] - by
            return np.sqrt(dx * dx + dy * dy), np.sqrt(hx * hx + hy * hy)

        (d0, h0), (d1, h1) = distances(qpos0), distances(qpos)
        sign = np.where(tasks["toward"], 1.0, -1.0)
        if tasks["balanced"]:
            task_reward = sign * DISTANCE_WEIGHT * (d0 - d1) / tasks["dt"]
            shaping = tasks["shaping"] * (h0 - h1) / tasks["dt"]
        else:
            task_reward = -sign * DISTANCE_WEIGHT * d1
            shaping = -tasks["shaping"] * h1
        ctrl = -tasks["ctrl"] * (actions * actions).sum(axis=1)
        start = np.array([e._start_distance for e in envs])
        kind = tasks["kind"]
        success = np.where(kind == "to-goal", d1 <= TO_GOAL_SUCCESS,
                           np.where(kind == "to-block", d1 <= TO_BLOCK_SUCCESS, d1 >= start + FROM_SUCCESS_GAIN))
        ones = np.ones(n, bool)
        info = {"reward_task": task_reward, "_reward_task": ones, "reward_shaping": shaping, "_reward_shaping": ones,
                "reward_ctrl": ctrl, "_reward_ctrl": ones, "success": success, "_success": ones,
                "distance": d1, "_distance": ones}
        return np.concatenate((qpos, qvel), axis=1), task_reward + shaping + ctrl, np.zeros(n, bool), info


class PusherOracle:
    """Face the push direction, get behind the target block (around it if need be), push.

    Task-space PD control of the hand toward a moving set-point: first a point ``STANDOFF`` behind
    the block along the push direction u (via a detour point beside the block when the hand is
    on the wrong side), then, once there, a point ahead of the block along u, corrected sideways
    so the block's centre stays on the paddle's centre line.
    """

    KP, KD = 6.0, 0.6
    ANGLE_KP, ANGLE_KD = 3.0, 0.3
    STANDOFF = BLOCK_HALF + 0.015 + 0.05  # block half-size + paddle half-thickness + a gap
    SIDE = 0.17
    CONTACT = BLOCK_HALF + 0.015  # hand centre to block centre with the paddle touching the block
    LEAD = 0.2  # how far ahead of contact the pushing set-point runs

    def __init__(self, env: PusherEnv):
        self.env = env
        self.phase = "approach"  # then "align" (behind the block), then "push"

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        env = self.env
        n = env.n_blocks
        obs = np.asarray(obs, dtype=np.float64)
        hand, angle = obs[:2], obs[2]
        vel, ang_vel = obs[3 + 2 * n:5 + 2 * n], obs[5 + 2 * n]  # hand ẋ, ẏ and angular velocity
        block = obs[3 + 2 * env._target:5 + 2 * env._target]
        ref = np.array(env.reference_xy())
        u = ref - block if env._toward else block - ref
        u = u / max(np.linalg.norm(u), 1e-9)
        behind = block - self.STANDOFF * u
        rel = hand - block
        along = float(rel @ u)
        side = rel - along * u
        lateral = float(np.linalg.norm(side))
        normal = side / lateral if lateral > 1e-6 else np.array([-u[1], u[0]])
        if self.phase == "push":
            # Push with the paddle's face at the block (CONTACT behind its centre); for 'to-'
            # tasks the set-point runs out at the reference point, so the block stops there.
            remaining = float((ref - block) @ u) - (2 * BLOCK_HALF if not isinstance(env._reference, tuple) else 0.0)
            lead = min(self.LEAD, max(remaining, -0.02)) if env._toward else self.LEAD
            target = block + (lead - self.CONTACT) * u - 1.5 * side
            if along > -0.02 or lateral > 0.08:  # lost the block: start over
                self.phase = "approach"
        if self.phase == "align":
            target = behind
            if np.linalg.norm(hand - behind) < 0.03:
                self.phase = "push"
            elif along > -self.STANDOFF + 0.05:
                self.phase = "approach"
        if self.phase == "approach":
            if along <= -self.STANDOFF + 0.02:
                self.phase, target = "align", behind
            elif lateral >= self.SIDE - 0.04:  # beside the block: go to the corner behind it
                target = block + self.SIDE * normal - self.STANDOFF * u
            else:  # in front of or against the block: step sideways first
                target = block + self.SIDE * normal + max(along, -self.STANDOFF) * u
        force = self.KP * (target - hand) - self.KD * vel
        desired = math.atan2(u[1], u[0])
        error = (desired - angle + math.pi / 2) % math.pi - math.pi / 2  # the paddle is symmetric
        torque = self.ANGLE_KP * error - self.ANGLE_KD * ang_vel
        return np.clip(np.array([force[0], force[1], torque]), -1.0, 1.0)
