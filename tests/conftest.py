import os

os.environ.setdefault("MUJOCO_GL", "egl")

import gymnasium as gym  # noqa: E402
import pytest  # noqa: E402

import mtbench  # noqa: E402

ALL_IDS = [info.id for info in mtbench.list_envs()]
ORACLE_IDS = [info.id for info in mtbench.list_envs() if info.has_oracle]


@pytest.fixture
def make_env():
    """gym.make that closes every env it made at the end of the test."""
    made = []

    def make(env_id, **kwargs):
        env = gym.make(env_id, **kwargs)
        made.append(env)
        return env

    yield make
    for env in made:
        env.close()


@pytest.fixture(autouse=True)
def _mujoco_log_in_tmp(tmp_path, monkeypatch):
    """MuJoCo appends warnings to MUJOCO_LOG.TXT in the working directory: keep it out of the repo."""
    monkeypatch.chdir(tmp_path)
