"""The shared MuJoCo base: a fast step, divergence handling, headless rendering.

It keeps gymnasium's MujocoEnv conventions (``env.unwrapped.model``, ``.data``, ``.frame_skip``,
``.dt``, ``.init_qpos``, ``.init_qvel``, ``set_state``, ``render_mode="rgb_array"``) without its
per-step cost: a family's step is one ``mj_step(model, data, nstep=frame_skip)`` plus reading a
few numbers as Python floats. Nothing is allocated per step except the observation array the
caller keeps (a fresh one each step, so a replay buffer never aliases a reused buffer) and the
info dict.

Divergence: MuJoCo resets the state itself when qpos, qvel or qacc turns NaN, infinite or huge
(its ``BADQPOS/BADQVEL/BADQACC`` warnings). The base watches those warning counters; a step in
which one rises ends the episode (``truncated=True``, reward 0, ``info["physics_diverged"] =
True``) with the finite, reset observation, so no NaN reaches a replay buffer.

Rendering: ``render_mode="rgb_array"`` or ``"depth_array"``, headless through EGL (``import
mtbench`` sets ``MUJOCO_GL=egl`` unless it is set or a display is present), which works on a
CPU-only machine with Mesa's software renderer. Shadows are off by default
(``shadows=True`` turns them on; they cost more than the rest of a software-rendered frame).
A family whose model has no marker bodies of its own shows its task by drawing into the rendered
scene (``_draw_task``, with :func:`draw_disk` and :func:`draw_arrow`): such geoms exist in that
frame alone, never in the model, so physics and observations cannot change with rendering. The
camera is a model camera's name, -1 (the free camera) or a ``mujoco.MjvCamera``
(:func:`follow_camera`: a view that tracks a body and adds nothing to the model either).
The renderer and its EGL context are released on ``close()``, when the env is garbage-collected
and at interpreter exit, whichever comes first, with no traceback (a test runs a script that
never closes its env).
"""

from __future__ import annotations

import atexit
import math
import weakref
from collections.abc import Callable
from importlib import resources

import mujoco
import numpy as np

from mtbench.task import TaskDistribution
from mtbench.task_env import TaskEnv, int_option

_DIVERGENCE_WARNINGS = slice(int(mujoco.mjtWarning.mjWARN_BADQPOS), int(mujoco.mjtWarning.mjWARN_BADQACC) + 1)
_NO_DIVERGENCE = [0, 0, 0]
assert _DIVERGENCE_WARNINGS.stop - _DIVERGENCE_WARNINGS.start == len(_NO_DIVERGENCE)


GOAL_RGBA = (0.2, 0.8, 0.3, 0.6)  # the Wheel's goal_marker colour, so every family shows a goal alike
DIRECTION_RGBA = (0.2, 0.5, 0.9, 0.8)  # the Wheel's dir_marker colour


def released_renderer(owner, model: mujoco.MjModel, height: int, width: int) -> tuple[mujoco.Renderer, Callable[[], None]]:
    """A ``mujoco.Renderer`` and the function that closes it now. It is also closed when ``owner`` is
    garbage-collected, and at interpreter exit before MuJoCo's EGL teardown (:func:`close_before_egl_exits`):
    left to the Renderer's own ``__del__``, an env never closed frees its EGL context after MuJoCo's EGL
    module is gone and prints a traceback at exit."""
    renderer = mujoco.Renderer(model, height, width)
    finalizer = weakref.finalize(owner, renderer.close)
    close_before_egl_exits(finalizer)

    def release() -> None:
        atexit.unregister(finalizer)
        finalizer()
    return renderer, release


def close_before_egl_exits(close: Callable[[], None]) -> None:
    """Run ``close`` at interpreter exit, before MuJoCo terminates its EGL display. atexit runs the
    last-registered callback first, and MuJoCo registers its ``eglTerminate`` when it makes its first
    context, so this is called after a context is made: it moves ``close`` to the end of the queue."""
    atexit.unregister(close)
    atexit.register(close)


def draw_disk(scene: mujoco.MjvScene, xy: tuple[float, float], radius: float, rgba: tuple[float, ...],
              z: float = 0.003) -> None:
    """A flat disk on the floor at ``xy``, in this frame only (nothing is added to the model)."""
    geom = scene.geoms[scene.ngeom]
    mujoco.mjv_initGeom(geom, mujoco.mjtGeom.mjGEOM_CYLINDER, np.array([radius, 0.002, 0.0]),
                        np.array([xy[0], xy[1], z]), np.eye(3).ravel(), np.asarray(rgba, np.float32))
    scene.ngeom += 1


def draw_arrow(scene: mujoco.MjvScene, start: tuple[float, float, float], direction: float, length: float,
               width: float, rgba: tuple[float, ...]) -> None:
    """A horizontal arrow from ``start`` along ``direction`` (rad in the x-y plane), in this frame only: a
    shaft and a two-barbed head, each a capsule from one point to another."""
    tip = (start[0] + length * math.cos(direction), start[1] + length * math.sin(direction), start[2])
    barb = 0.3 * length
    segments = [(start, tip)] + [(tip, (tip[0] + barb * math.cos(direction + turn),
                                        tip[1] + barb * math.sin(direction + turn), tip[2]))
                                 for turn in (0.8 * math.pi, -0.8 * math.pi)]
    for a, b in segments:
        geom = scene.geoms[scene.ngeom]
        mujoco.mjv_initGeom(geom, mujoco.mjtGeom.mjGEOM_CAPSULE, np.zeros(3), np.zeros(3), np.eye(3).ravel(),
                            np.asarray(rgba, np.float32))
        mujoco.mjv_connector(geom, mujoco.mjtGeom.mjGEOM_CAPSULE, width, np.asarray(a, np.float64),
                             np.asarray(b, np.float64))
        scene.ngeom += 1


def follow_camera(body: int, distance: float, elevation: float = -90.0, azimuth: float = 90.0) -> mujoco.MjvCamera:
    """A camera that tracks ``body`` from ``distance`` m at ``elevation`` degrees (-90: straight down)."""
    camera = mujoco.MjvCamera()
    camera.type = mujoco.mjtCamera.mjCAMERA_TRACKING
    camera.trackbodyid = body
    camera.distance, camera.elevation, camera.azimuth = distance, elevation, azimuth
    return camera


def asset_path(name: str) -> str:
    """The path of an MJCF file shipped in ``mtbench/assets``."""
    return str(resources.files("mtbench") / "assets" / name)


class MujocoEnv(TaskEnv):
    """A :class:`TaskEnv` on a MuJoCo model.

    Args:
        model_file: an MJCF file name in ``mtbench/assets``, or a compiled ``mujoco.MjModel``
            (for models built with ``mujoco.MjSpec``).
        frame_skip: physics steps per env step.
        task_distribution, reward_mode, render_mode: see :class:`TaskEnv`.
        width, height: rendered image size in pixels.
        camera: a camera name in the model, -1 for the free camera, or a ``mujoco.MjvCamera``.
        shadows: render shadows (slow in software).
        post_step: a MuJoCo function ``f(model, data)`` run after every step's ``mj_step`` (the Ant's
            ``mj_rnePostConstraint``, for its contact forces), or None. It is data, not an override, so
            that the vector env can run it in its own physics loop.
    """

    metadata = {"render_modes": ["rgb_array", "depth_array"], "render_fps": 20}

    def __init__(self, model_file: str | mujoco.MjModel, frame_skip: int, *, task_distribution: TaskDistribution,
                 reward_mode: str, render_mode: str | None = None, width: int = 480, height: int = 480,
                 camera: str | int | mujoco.MjvCamera = -1, shadows: bool = False,
                 post_step: Callable[[mujoco.MjModel, mujoco.MjData], None] | None = None):
        if isinstance(model_file, mujoco.MjModel):
            self.model = model_file
        else:
            self.model = mujoco.MjModel.from_xml_path(asset_path(model_file))
        self.data = mujoco.MjData(self.model)
        self.frame_skip = int(frame_skip)
        self.post_step = post_step
        if self.frame_skip < 1:
            raise ValueError(f"frame_skip must be a positive int, got {frame_skip!r}")
        self._dt = self.model.opt.timestep * self.frame_skip  # `model.opt` builds a wrapper per access
        self.init_qpos = self.data.qpos.copy()
        self.init_qvel = self.data.qvel.copy()
        self.metadata = {**self.metadata, "render_fps": int(round(1.0 / self.dt))}
        if isinstance(camera, str) and mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_CAMERA, camera) < 0:
            names = [self.model.camera(i).name for i in range(self.model.ncam)]
            raise ValueError(f"camera {camera!r} is not in the model; cameras: {names + [-1]}")
        self._camera, self._width, self._height, self._shadows = camera, int_option("width", width), int_option("height", height), bool(shadows)
        self._renderer: mujoco.Renderer | None = None
        # Live views into MjData, made once: each `data.qpos` access builds a new numpy view.
        self._qpos, self._qvel, self._ctrl = self.data.qpos, self.data.qvel, self.data.ctrl
        self._qpos_xy = self._qpos[:2]  # the root's x, y for the planar families
        self._divergence_counts = self.data.warning.number[_DIVERGENCE_WARNINGS]
        super().__init__(task_distribution, reward_mode, render_mode)

    @property
    def dt(self) -> float:
        """Seconds of simulated time per env step."""
        return self._dt

    def set_state(self, qpos: np.ndarray, qvel: np.ndarray) -> None:
        """Set the joint positions and velocities, and recompute derived quantities."""
        self.data.qpos[:] = qpos
        self.data.qvel[:] = qvel
        mujoco.mj_forward(self.model, self.data)

    def _reset_physics(self) -> None:
        """Back to the model's initial state (time 0, zero controls, warnings cleared)."""
        mujoco.mj_resetData(self.model, self.data)

    def _reset_with_noise(self, scale: float) -> None:
        """The initial state with qpos + U(-scale, scale) and qvel + scale·N(0, 1), as gym's
        locomotion envs and PEARL reset (all randomness from ``self.np_random``)."""
        self._reset_physics()
        qpos = self.init_qpos + self.np_random.uniform(-scale, scale, size=self.model.nq)
        qvel = self.init_qvel + scale * self.np_random.standard_normal(self.model.nv)
        self.set_state(qpos, qvel)

    def _simulate(self, action: np.ndarray) -> bool:
        """Apply ``action`` as controls for ``frame_skip`` steps; True if the physics diverged."""
        self._ctrl[:] = action
        mujoco.mj_step(self.model, self.data, nstep=self.frame_skip)
        if self.post_step is not None:
            self.post_step(self.model, self.data)
        if self._divergence_counts.tolist() == _NO_DIVERGENCE:
            return False
        self._divergence_counts[:] = 0  # so that the next divergence shows again
        return True

    @classmethod
    def batch_readouts(cls, env: MujocoEnv) -> list[np.ndarray]:
        """The live views of ``env``'s MjData, beyond qpos and qvel, that ``batch_transition`` reads after a
        step (its ``readouts``, row i from sub-env i, flattened and in this order); none by default."""
        return []

    def _diverged(self):
        """The step result that ends an episode whose physics diverged (see the module docstring)."""
        return self._observe(), 0.0, False, True, {"physics_diverged": True}

    def _observe(self) -> np.ndarray:
        raise NotImplementedError

    def render(self):
        if self.render_mode is None:
            raise RuntimeError(f"render() needs a render_mode; make the env with render_mode in "
                               f"{self.metadata['render_modes']}")
        if self._renderer is None:
            self._renderer, self._release_renderer = released_renderer(self, self.model, self._height, self._width)
            self._renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = self._shadows
            if self.render_mode == "depth_array":
                self._renderer.enable_depth_rendering()
        self._renderer.update_scene(self.data, camera=self._camera)
        self._draw_task(self._renderer.scene)
        return self._renderer.render()

    def _draw_task(self, scene: mujoco.MjvScene) -> None:
        """Add the geoms that show the current task to a frame's scene; none by default (the Wheel's own
        marker bodies show its task)."""

    def close(self):
        if self._renderer is not None:
            self._release_renderer()
            self._renderer = None
        super().close()
