import gymnasium as gym
import numpy as np
import pytest

import mtbench
from mtbench.tasks import cheetah


def test_constants_are_the_docstring_s():
    doc = cheetah.__doc__
    assert f"U[{cheetah.VELOCITY_RANGE[0]}, {cheetah.VELOCITY_RANGE[1]}]" in doc
    assert f"− {cheetah.CTRL_COST_WEIGHT}‖a‖²" in doc
    assert f"{cheetah.NUM_TRAIN_TASKS} train / {cheetah.NUM_TEST_TASKS} test" in doc
    dist = cheetah.task_distribution()
    velocities = [t.params["velocity"] for t in dist.train_tasks + dist.test_tasks]
    assert len(dist.train_tasks) == 100 and len(dist.test_tasks) == 30
    assert min(velocities) >= 0.0 and max(velocities) <= 3.0 and max(velocities) > 2.0, "samples [0, 3], not [0, 2]"


def run_at(env, velocity, steps=5):
    base = env.unwrapped
    for _ in range(steps):
        qvel = np.zeros(base.model.nv)
        qvel[0] = velocity
        base.set_state(base.data.qpos, qvel)
        _, reward, _, _, info = env.step(np.zeros(6))
    return reward, info


def test_velocity_reward_peaks_at_the_target(make_env):
    env = make_env("mtbench/HalfCheetahVel-v0")
    target = mtbench.Task("vel", {"velocity": 1.5}, 0, "sampled", env.unwrapped.task_distribution.name)
    env.reset(seed=0, options={"task": target})
    near = run_at(env, 1.5)[0]
    assert near > run_at(env, 0.5)[0] and near > run_at(env, 2.8)[0]
    assert near == pytest.approx(0.0, abs=0.3)


@pytest.mark.parametrize("reward_mode", mtbench.REWARD_MODES)
def test_forward_backward_reward_is_the_signed_velocity(reward_mode, make_env):
    env = make_env("mtbench/HalfCheetahForwardBackward-v0", reward_mode=reward_mode)
    forward, backward = env.unwrapped.task_distribution.train_tasks
    assert (forward.type, backward.type) == ("forward", "backward")
    env.reset(seed=0, options={"task": forward})
    assert run_at(env, 2.0)[1]["reward_progress"] > 1.0
    env.reset(seed=0, options={"task": backward})
    assert run_at(env, 2.0)[1]["reward_progress"] < -1.0
    assert run_at(env, -2.0)[1]["reward_progress"] > 1.0


def test_observation_layout(make_env):
    env = make_env("mtbench/HalfCheetahVel-v0")
    obs, _ = env.reset(seed=0)
    data = env.unwrapped.data
    np.testing.assert_array_equal(obs, np.concatenate((data.qpos[1:], data.qvel, data.body("torso").xpos)))


def test_bad_type_sets():
    with pytest.raises(ValueError, match=r"HalfCheetah task types \['vel', 'forward'\] must be one of"):
        gym.make("mtbench/HalfCheetahVel-v0", types=("vel", "forward"))
