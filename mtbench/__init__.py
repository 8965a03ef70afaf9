"""mtbench: meta-RL task distributions that mix discrete task types.

``import mtbench`` registers every id with gymnasium; ``gym.make("mtbench/WheelDirGoal-v0")``
then builds one. This module only re-exports the public API, after one piece of set-up: unless
``MUJOCO_GL`` is set or a display is present, it sets ``MUJOCO_GL=egl`` so that rendering works
headless (MuJoCo picks its GL backend when it is first imported, so this must come first).
"""

import os

if "MUJOCO_GL" not in os.environ and not os.environ.get("DISPLAY"):
    os.environ["MUJOCO_GL"] = "egl"

from mtbench.oracle import oracle_policy  # noqa: E402
from mtbench.registry import EnvInfo, env_info, list_envs, register_all  # noqa: E402
from mtbench.task import Task, TaskDistribution, TaskType  # noqa: E402
from mtbench.task_env import REWARD_MODES  # noqa: E402
from mtbench.wrappers import TaskFeaturesObservation  # noqa: E402

__version__ = "0.1.0"
__all__ = ["EnvInfo", "REWARD_MODES", "Task", "TaskDistribution", "TaskFeaturesObservation", "TaskType", "env_info", "list_envs",
           "oracle_policy", "__version__"]

register_all()
