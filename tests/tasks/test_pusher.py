import math

import mujoco
import numpy as np
import pytest

import mtbench
from mtbench.tasks import pusher
from tests.helpers import feature_blocks

BLOCKS = "mtbench/PusherBlocks-v0"


def run(env, policy, steps=pusher.MAX_EPISODE_STEPS):
    total, info = 0.0, {}
    obs = None
    for _ in range(steps):
        obs, reward, _, _, info = env.step(policy(obs))
        total += reward
    return obs, total, info


def test_constants_are_the_docstring_s():
    doc = pusher.__doc__
    assert f"{pusher.MAX_EPISODE_STEPS} steps" in doc and f"Default ``n_blocks`` {pusher.N_BLOCKS}" in doc
    assert f"d ≤ {pusher.TO_GOAL_SUCCESS} m" in doc and f"d ≤ {pusher.TO_BLOCK_SUCCESS} m" in doc
    assert f"d_start + {pusher.FROM_SUCCESS_GAIN} m" in doc
    assert f"−{pusher.CTRL_COST_WEIGHT}·‖a‖²" in doc and f"−{pusher.SHAPING_WEIGHT}·h" in doc
    assert f"x ~ U[{pusher.GOAL_X[0]}, {pusher.GOAL_X[1]}]" in doc and f"U(−{pusher.RESET_NOISE_SCALE}" in doc


@pytest.mark.parametrize("n_blocks", [2, 3, 5])
def test_model_has_n_coloured_blocks_on_slide_joints(n_blocks):
    model = pusher.build_model(n_blocks)
    assert model.nq == 3 + 2 * n_blocks and model.nu == 3
    colours = {tuple(model.geom(f"block{i}").rgba) for i in range(n_blocks)}
    assert len(colours) == n_blocks
    for i in range(n_blocks):
        assert model.joint(f"block{i}_x").type == mujoco.mjtJoint.mjJNT_SLIDE
    env = pusher.PusherEnv(n_blocks=n_blocks)
    assert env.observation_space.shape == (pusher.obs_dim(n_blocks),)
    with pytest.raises(ValueError, match="n_blocks must be an int from 2 to 5, got 6"):
        pusher.PusherEnv(n_blocks=6)


def test_a_task_fixes_the_layout_and_the_target_is_not_observed(make_env):
    env = make_env(BLOCKS, reset_noise_scale=0.0)
    task = env.unwrapped.task_distribution.test_tasks[2]
    a, _ = env.reset(seed=0, options={"task": task})
    b, _ = env.reset(seed=5, options={"task": task})
    np.testing.assert_array_equal(a, b)
    np.testing.assert_allclose(a[3:9:2], task.params["layout"])  # block x positions
    assert len(a) == 18 and a[0] == 0.0 and a[1] == 0.0


@pytest.mark.parametrize("reward_mode", mtbench.REWARD_MODES)
def test_rewards_follow_the_table(make_env, reward_mode):
    env = make_env(BLOCKS, reward_mode=reward_mode)
    base = env.unwrapped
    for task in base.task_distribution.train_tasks[:4]:  # one of each type
        env.reset(seed=0, options={"task": task})
        policy = base.oracle()
        obs = base._observe()
        d_prev = base._measure(base._qpos.tolist())[0]
        for _ in range(30):
            obs, reward, _, _, info = env.step(policy(obs))
            d = info["distance"]
            sign = 1.0 if task.type.startswith("to-") else -1.0
            if reward_mode == "original":
                assert info["reward_task"] == pytest.approx(-sign * 5.0 * d)
            else:
                assert info["reward_task"] == pytest.approx(sign * 5.0 * (d_prev - d) / base.dt)
            d_prev = d


def test_shaping_none_drops_the_hand_term(make_env):
    env = make_env(BLOCKS, shaping="none")
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.zeros(3))
    assert info["reward_shaping"] == 0.0
    with pytest.raises(ValueError, match="shaping 'sparse' is not one of"):
        make_env(BLOCKS, shaping="sparse")


def test_oracle_succeeds_on_80_percent_of_every_types_test_tasks(make_env):
    """The module docstring's figures: every test task (10 of each type), success at the last step."""
    env = make_env(BLOCKS)
    base = env.unwrapped
    per_type = {t: [] for t in pusher.TYPES}
    for task in base.task_distribution.test_tasks:
        obs, _ = env.reset(seed=0, options={"task": task})
        policy = mtbench.oracle_policy(env)
        for _ in range(pusher.MAX_EPISODE_STEPS):
            obs, _, _, truncated, info = env.step(policy(obs))
        per_type[task.type].append(info["success"])
    rates = {t: np.mean(v) for t, v in per_type.items()}
    assert all(len(v) == pusher.NUM_TEST_TASKS // 4 for v in per_type.values())
    assert all(rate >= 0.8 for rate in rates.values()), rates
    for t, rate in rates.items():
        assert f"{t} {round(100 * rate)}%" in pusher.__doc__


def test_random_actions_rarely_succeed(make_env):
    env = make_env(BLOCKS)
    rng = np.random.default_rng(0)
    successes = 0
    for task in env.unwrapped.task_distribution.test_tasks[:8]:
        env.reset(seed=0, options={"task": task})
        _, _, info = run(env, lambda obs: rng.uniform(-1, 1, 3))
        successes += info["success"]
    assert successes <= 2
    assert math.isfinite(info["distance"])


@pytest.mark.parametrize("n_blocks", [2, pusher.N_BLOCKS, 5])
def test_task_features_are_the_target_one_hot_then_the_goal_or_the_reference_one_hot(n_blocks):
    dist = pusher.task_distribution(n_blocks=n_blocks)
    sizes = {"to-goal": n_blocks + 2, "from-goal": n_blocks + 2, "to-block": 2 * n_blocks, "from-block": 2 * n_blocks}
    assert dist.types == tuple(sizes) and dist.num_task_features == len(sizes) + sum(sizes.values())
    blocks = feature_blocks(dist, sizes)
    for task in dist.test_tasks:
        features = dist.task_features(task)
        np.testing.assert_array_equal(features[:len(sizes)], np.eye(len(sizes))[dist.types.index(task.type)])
        others = np.ones(len(features), dtype=bool)
        others[:len(sizes)] = others[blocks[task.type]] = False
        assert not features[others].any(), "another type's block is set"
        block = features[blocks[task.type]]
        np.testing.assert_array_equal(block[:n_blocks], np.eye(n_blocks)[int(task.params["target"])])
        if task.type.endswith("goal"):
            np.testing.assert_allclose(block[n_blocks:], task.params["goal"], rtol=1e-6)
        else:
            np.testing.assert_array_equal(block[n_blocks:], np.eye(n_blocks)[int(task.params["reference"])])


def test_task_features_leave_out_the_layout():
    dist = pusher.task_distribution()
    for task in dist.test_tasks[:4]:  # one of each type
        moved = {**task.params, "layout": tuple(x + 0.05 for x in task.params["layout"]),
                 "lane_jitter": tuple(-y for y in task.params["lane_jitter"])}
        elsewhere = mtbench.Task(task.type, moved, 0, "sampled", dist.name)
        np.testing.assert_array_equal(dist.task_features(elsewhere), dist.task_features(task))
