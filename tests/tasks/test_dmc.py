import numpy as np
import pytest

from mtbench.tasks import dmc

suite = pytest.importorskip("dm_control.suite")


@pytest.mark.parametrize("env_id, domain, task_type, dm_task", [
    ("mtbench/DMCWalker-v0", "walker", "walk", "walk"), ("mtbench/DMCWalker-v0", "walker", "stand", "stand"),
    ("mtbench/DMCCheetah-v0", "cheetah", "forward", "run"), ("mtbench/DMCHopper-v0", "hopper", "hop", "hop"),
])
def test_rewards_and_observations_are_dm_controls_own(make_env, env_id, domain, task_type, dm_task):
    env = make_env(env_id)
    base = env.unwrapped
    task = next(t for t in base.task_distribution.train_tasks if t.type == task_type)
    env.reset(seed=3, options={"task": task})
    ref = suite.load(domain, dm_task, task_kwargs={"random": 0})
    ref.reset()
    with ref.physics.reset_context():
        ref.physics.set_state(base.physics.get_state())
    rng = np.random.default_rng(0)
    for _ in range(30):
        action = rng.uniform(-1, 1, env.action_space.shape)
        obs, reward, *_ = env.step(action)
        step = ref.step(action)
        assert reward == pytest.approx(step.reward, abs=1e-12)
        assert obs.dtype == np.float32
        np.testing.assert_array_equal(obs, np.concatenate([np.ravel(v) for v in step.observation.values()]).astype(np.float32))


def test_types_switch_per_episode_on_one_physics(make_env):
    env = make_env("mtbench/DMCWalker-v0")
    base = env.unwrapped
    physics = base.physics
    rewards = {}
    for task in base.task_distribution.train_tasks:
        env.reset(seed=0, options={"task": task})
        assert base.physics is physics
        _, rewards[task.type], *_ = env.step(np.zeros(6))
    # The same start (same seed) rewarded three ways: walking and running pay standing × speed terms.
    assert rewards["stand"] > rewards["walk"] > 0 and rewards["stand"] > rewards["run"] > 0
    assert base.task_distribution.test_tasks[1].params == base.task_distribution.train_tasks[1].params


def test_backward_cheetah_rewards_the_negated_speed(make_env):
    env = make_env("mtbench/DMCCheetah-v0")
    base = env.unwrapped
    forward, backward = base.task_distribution.train_tasks
    env.reset(seed=0, options={"task": backward})
    with base.physics.reset_context():
        base.physics.data.qvel[0] = -12.0  # the root's x velocity: running backward fast
    _, reward, *_ = env.step(np.zeros(6))
    assert reward > 0.5
    base.set_task(forward)
    with base.physics.reset_context():
        base.physics.data.qvel[0] = -12.0
    _, reward, *_ = env.step(np.zeros(6))
    assert reward == 0.0


def test_unknown_body_and_types():
    with pytest.raises(ValueError, match="body 'dog' is not one of"):
        dmc.task_distribution("dog")
    with pytest.raises(ValueError, match=r"DMC walker task types \['hop'\] must be"):
        dmc.task_distribution("walker", ("hop",))
