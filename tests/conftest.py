import os

os.environ.setdefault("MUJOCO_GL", "egl")

import gymnasium as gym  # noqa: E402
import pytest  # noqa: E402
from hypothesis import HealthCheck, settings  # noqa: E402
from hypothesis.database import DirectoryBasedExampleDatabase  # noqa: E402

import mtbench  # noqa: E402

# Property-based tests (hypothesis): the default profile keeps every one of them together well within a
# minute on one busy core; HYPOTHESIS_PROFILE=deep runs many more examples. No deadline: the machines are
# shared and noisy, and speed lives in benchmarks/. The example database stays in the checkout's
# .hypothesis/ (ignored by git), whatever directory a test runs in.
_DATABASE = DirectoryBasedExampleDatabase(os.path.join(os.path.dirname(os.path.dirname(__file__)), ".hypothesis", "examples"))
# The autouse fixture that moves into tmp_path is harmless to share between a test's examples.
_COMMON = dict(deadline=None, database=_DATABASE, suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
settings.register_profile("default", max_examples=20, **_COMMON)
settings.register_profile("deep", max_examples=400, **_COMMON)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "default"))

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
