"""mtbench: meta-RL task distributions that mix discrete task types.

``import mtbench`` registers every id with gymnasium; ``gym.make("mtbench/WheelDirGoal-v0")``
then builds one. This module only re-exports the public API.
"""

from mtbench.oracle import oracle_policy
from mtbench.registry import EnvInfo, env_info, list_envs, register_all
from mtbench.task import Task, TaskDistribution, TaskType
from mtbench.task_env import REWARD_MODES

__version__ = "0.1.0"
__all__ = ["EnvInfo", "REWARD_MODES", "Task", "TaskDistribution", "TaskType", "env_info", "list_envs",
           "oracle_policy", "__version__"]

register_all()
