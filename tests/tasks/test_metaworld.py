import json
import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest

import mtbench
from mtbench.tasks import metaworld as mtmw
from tests.helpers import feature_blocks

metaworld = pytest.importorskip("metaworld")


def test_tasks_steps_and_rewards_are_metaworlds_own(make_env):
    env = make_env("mtbench/MetaWorldReachPush-v0")
    dist = env.unwrapped.task_distribution
    for index, env_name in ((0, "reach-v3"), (3, "push-v3")):
        task = dist.train_tasks[index]
        assert task.type == env_name
        bench = metaworld.ML1(env_name, seed=0)
        goal = index // 2  # round-robin over the two types
        ref = bench.train_classes[env_name]()
        ref.set_task(bench.train_tasks[goal])
        ref_obs, _ = ref.reset()
        obs, _ = env.reset(seed=0, options={"task": task})
        np.testing.assert_array_equal(obs, ref_obs)
        rng = np.random.default_rng(index)
        for _ in range(40):
            action = rng.uniform(-1, 1, 4)
            obs, reward, terminated, truncated, info = env.step(action)
            ref_obs, ref_reward, _, _, ref_info = ref.step(action)
            np.testing.assert_array_equal(obs, ref_obs)
            assert reward == ref_reward and info["metaworld_success"] == bool(ref_info["success"])
            assert not terminated and not truncated
        np.testing.assert_array_equal(obs[36:], 0.0)  # the goal is hidden
        ref.close()


def test_ml10_tests_on_types_never_seen_in_training(make_env):
    dist = make_env("mtbench/MetaWorldML10-v0").unwrapped.task_distribution
    assert dist.train_types == mtmw.ML10_TRAIN and dist.test_types == mtmw.ML10_TEST
    assert not set(dist.train_types) & set(dist.test_types)
    assert dist.types == mtmw.ML10_TRAIN + mtmw.ML10_TEST
    assert len(dist.train_tasks) == 500 and len(dist.test_tasks) == 250
    assert [t.type for t in dist.train_tasks[:10]] == list(mtmw.ML10_TRAIN)  # round-robin
    assert {t.type for t in dist.test_tasks} == set(mtmw.ML10_TEST)
    sampled = dist.sample(20, seed=3)
    assert {t.type for t in sampled} == set(mtmw.ML10_TRAIN)
    # Meta-World's own ML10 at the same seed made these goals.
    bench = metaworld.ML10(seed=0)
    import pickle
    first_push = next(t for t in bench.train_tasks if t.env_name == "push-v3")
    assert dist.train_tasks[1].params["rand_vec"] == tuple(pickle.loads(first_push.data)["rand_vec"])


def test_ml10_features_are_rand_vec_and_the_test_types_entries_are_never_set_in_training(make_env):
    dist = make_env("mtbench/MetaWorldML10-v0").unwrapped.task_distribution
    n_train = len(dist.train_types)
    blocks = feature_blocks(dist, {t.type: len(t.params["rand_vec"]) for t in dist.train_tasks + dist.test_tasks})
    train = np.stack([dist.task_features(t) for t in dist.train_tasks])
    assert not train[:, n_train:len(dist.types)].any() and not train[:, blocks[dist.test_types[0]].start:].any()
    for task in dist.train_tasks[:n_train] + dist.test_tasks[:len(dist.test_types)]:  # one of each type
        np.testing.assert_allclose(dist.task_features(task)[blocks[task.type]], task.params["rand_vec"], rtol=1e-6)


def test_subsets_split_over_goals_within_the_same_types(make_env):
    dist = make_env("mtbench/MetaWorldDoorDrawer-v0").unwrapped.task_distribution
    assert dist.train_types == dist.test_types == mtmw.SUBSETS["DoorDrawer"]
    assert len(dist.train_tasks) == len(dist.test_tasks) == 200
    train_goals = {(t.type, t.params) for t in dist.train_tasks}
    assert not any((t.type, t.params) in train_goals for t in dist.test_tasks)


def test_sampled_tasks_come_from_the_reset_space(make_env):
    env = make_env("mtbench/MetaWorldReachPush-v0")
    base = env.unwrapped
    data = mtmw.load_goals("ReachPush", 0)
    for task in base.task_distribution.sample(6, seed=1):
        low, high = (np.array(b) for b in data["reset_space"][task.type])
        vec = np.array(task.params["rand_vec"])
        assert np.all(low <= vec) and np.all(vec <= high)
        env.reset(seed=0, options={"task": task})
        env.step(np.zeros(4))
        np.testing.assert_allclose(base.goal()[:2], vec[3:5], atol=1e-12)  # push-v3 sets its own goal height


def test_two_processes_get_identical_tasks_and_trajectories():
    code = ("import json, numpy as np, gymnasium as gym, mtbench\n"
            "env = gym.make('mtbench/MetaWorldReachPush-v0')\n"
            "dist = env.unwrapped.task_distribution\n"
            "obs, _ = env.reset(seed=5, options={'task': dist.test_tasks[3]})\n"
            "rng = np.random.default_rng(0)\n"
            "trace = [obs.tolist()]\n"
            "for _ in range(30):\n"
            "    obs, r, *_ = env.step(rng.uniform(-1, 1, 4)); trace.append(obs.tolist() + [r])\n"
            "print(json.dumps({'tasks': [t.to_dict() for t in dist.train_tasks[:8] + dist.test_tasks[:8]], 'trace': trace}))\n")
    # One process warms its global RNG first: Meta-World's seeding must not depend on it.
    outs = [subprocess.run([sys.executable, "-c", prefix + code], capture_output=True, text=True)
            for prefix in ("", "import numpy as np; np.random.seed(123); np.random.rand(7)\n")]
    for out in outs:
        assert out.returncode == 0, out.stderr
    assert json.loads(outs[0].stdout) == json.loads(outs[1].stdout)


def test_set_task_between_resets_starts_the_new_tasks_scene(make_env):
    env = make_env("mtbench/MetaWorldReachPush-v0")
    base = env.unwrapped
    reach, push = base.task_distribution.train_tasks[:2]
    env.reset(seed=0, options={"task": reach})
    for _ in range(5):
        env.step(np.ones(4))
    base.set_task(push)
    _, _, _, _, info = env.step(np.zeros(4))
    assert info["task_type"] == "push-v3"
    fresh = make_env("mtbench/MetaWorldReachPush-v0")
    fresh.reset(seed=0, options={"task": push})
    _, _, _, _, ref = fresh.step(np.zeros(4))
    assert info["reward_task"] == ref["reward_task"]


@pytest.mark.parametrize("env_id", ["mtbench/MetaWorldReachPush-v0", "mtbench/MetaWorldDoorDrawer-v0"])
def test_scripted_policies_succeed_on_every_type(make_env, env_id):
    env = make_env(env_id)
    base = env.unwrapped
    policy = mtbench.oracle_policy(env)
    dist = base.task_distribution
    for task_type in dist.test_types:
        tasks = [t for t in dist.test_tasks if t.type == task_type][:3]
        wins = []
        for task in tasks:
            obs, _ = env.reset(seed=0, options={"task": task})
            done = False
            while not done:
                obs, _, terminated, truncated, info = env.step(policy(obs))
                done = terminated or truncated
            wins.append(info["success"])
        assert all(wins), f"{task_type}: {wins}"


def test_success_stays_once_reached(make_env):
    env = make_env("mtbench/MetaWorldReachPush-v0")
    base = env.unwrapped
    policy = mtbench.oracle_policy(env)
    obs, _ = env.reset(seed=0, options={"task": base.task_distribution.train_tasks[0]})
    flags = []
    for _ in range(200):
        obs, _, _, _, info = env.step(policy(obs))
        flags.append(info["success"])
    first = flags.index(True)
    assert all(flags[first:]) and not any(flags[:first])
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.zeros(4))
    assert info["success"] is False


def test_a_corrupt_task_cache_is_reported_and_rebuilt(tmp_path, monkeypatch):
    good = mtmw.load_goals("ReachPush", 0)
    monkeypatch.setenv("MTBENCH_CACHE", str(tmp_path))
    built = []
    monkeypatch.setattr(mtmw, "_build", lambda benchmark, seed: built.append((benchmark, seed)) or good)
    path = tmp_path / f"metaworld-{metaworld_version()}-ReachPush-seed0.json"
    path.write_text('{"benchmark": "ReachPush", "tr')
    with pytest.warns(UserWarning, match=rf"task cache {path} is corrupt"):
        assert mtmw.load_goals("ReachPush", 0) == good
    assert built == [("ReachPush", 0)]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert mtmw.load_goals("ReachPush", 0) == good  # rebuilt atomically: read back, not rebuilt again
    assert len(built) == 1


def test_bad_benchmark_and_types_are_named():
    with pytest.raises(ValueError, match=r"Meta-World benchmark 'ML7' is not one of \['ML10', 'ML45', 'ReachPush', 'DoorDrawer'\]"):
        mtmw.benchmark_types("ML7")
    with pytest.raises(ValueError, match=r"must be a subset of .* with at least one train type .* and one test type"):
        mtmw.task_distribution("ML10", types=("reach-v3",))


def metaworld_version():
    from importlib.metadata import version
    return version("metaworld")


def test_both_reward_modes_give_metaworlds_reward(make_env):
    runs = {}
    for mode in mtbench.REWARD_MODES:
        env = make_env("mtbench/MetaWorldDoorDrawer-v0", reward_mode=mode)
        env.reset(seed=0, options={"task": env.unwrapped.task_distribution.test_tasks[2]})
        rng = np.random.default_rng(0)
        runs[mode] = [env.step(rng.uniform(-1, 1, 4))[1] for _ in range(20)]
    assert runs["original"] == runs["balanced"]


def test_envs_share_a_pool_and_a_reused_instance_changes_nothing(make_env):
    a = make_env("mtbench/MetaWorldReachPush-v0").unwrapped
    reach, push = a.task_distribution.test_tasks[:2]
    a.reset(seed=0, options={"task": reach})
    for _ in range(30):
        a.step(np.ones(4))  # leave the reach env mid-episode, far from its start
    used = a.metaworld_env
    a.reset(seed=0, options={"task": push})  # hands the reach env back to the pool
    b = make_env("mtbench/MetaWorldReachPush-v0").unwrapped
    b.set_task(push)
    b.reset(seed=1, options={"task": reach})
    assert b.metaworld_env is used
    fresh_cls = metaworld.ML1("reach-v3", seed=0).train_classes["reach-v3"]
    ref = fresh_cls()
    ref.set_task(metaworld.Task(env_name="reach-v3", data=__import__("pickle").dumps(
        {"rand_vec": np.array(reach.params["rand_vec"]), "env_cls": fresh_cls, "partially_observable": True})))
    ref_obs, _ = ref.reset()
    obs, _ = b.reset(seed=1, options={"task": reach})
    np.testing.assert_array_equal(obs, ref_obs)
    rng = np.random.default_rng(0)
    for _ in range(20):
        action = rng.uniform(-1, 1, 4)
        obs, reward, *_ = b.step(action)
        ref_obs, ref_reward, *_ = ref.step(action)
        np.testing.assert_array_equal(obs, ref_obs)
        assert reward == ref_reward
    ref.close()


class _Hung(Exception):
    pass


def _within(seconds, fn, *args, **kwargs):
    """``fn(*args, **kwargs)``, or _Hung after ``seconds`` (Meta-World's redraw loop is Python, so a signal
    interrupts it)."""
    import signal

    def hung(*_):
        raise _Hung(f"{fn} still running after {seconds} s")

    previous = signal.signal(signal.SIGALRM, hung)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        return fn(*args, **kwargs)
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)


def test_a_task_whose_reset_would_redraw_forever_is_an_error_not_a_hang(make_env):
    """push-v3's reset redraws the rand_vec until the puck and the goal are 0.15 m apart; a task fixes it."""
    env = make_env("mtbench/MetaWorldReachPush-v0")
    dist = env.unwrapped.task_distribution
    good = dist.train_tasks[1]
    assert good.type == "push-v3"
    vec = list(good.params["rand_vec"])
    bad = mtbench.Task("push-v3", {"rand_vec": vec[:3] + vec[:2] + vec[5:]}, 0, "sampled", dist.name)
    with pytest.raises(ValueError, match=r"push-v3 reset rejects this task's rand_vec .* would redraw it forever"):
        _within(60, env.reset, seed=0, options={"task": bad})
    obs, _ = _within(60, env.reset, seed=0, options={"task": good})  # the env still works
    env.step(np.zeros(4))
    env.unwrapped.set_task(bad)
    with pytest.raises(ValueError, match="would redraw it forever"):
        _within(60, env.step, np.zeros(4))  # a switch between resets resets the scene at the next step


def test_sample_gives_only_tasks_metaworld_can_reset_and_keeps_the_others(make_env, monkeypatch):
    env = make_env("mtbench/MetaWorldReachPush-v0")
    dist = env.unwrapped.task_distribution
    sampled = _within(120, dist.sample, 40, seed=0)
    for task in sampled:
        _within(60, env.reset, seed=0, options={"task": task})
    monkeypatch.setattr(mtmw, "_reset_accepts", lambda env_name, rand_vec: True)  # the uniform draws of before
    uniform = dist.sample(40, seed=0)
    replaced = [i for i, (a, b) in enumerate(zip(sampled, uniform)) if a != b]
    assert replaced, "seed 0 draws no rand_vec that Meta-World rejects: pick a seed that does"
    for i in replaced:
        rand_vec = np.array(uniform[i].params["rand_vec"])
        assert np.linalg.norm(rand_vec[:2] - rand_vec[3:5]) < 0.15  # push's and reach's rejection
    assert len(replaced) < len(sampled) // 2


def test_a_frame_is_the_same_after_another_env_rendered(make_env):
    """gymnasium's MuJoCo renderer makes its EGL context current only when it holds several viewers, so a
    Meta-World env rendered after any other env rendered drew into that env's context: a black frame (found by
    benchmarks/soak.py's render loops)."""
    env = make_env("mtbench/MetaWorldReachPush-v0", render_mode="rgb_array", width=64, height=64)
    other = make_env("mtbench/WheelGoal-v0", render_mode="rgb_array", width=64, height=64)
    env.reset(seed=0)
    other.reset(seed=0)
    first = env.render()
    assert first.any()
    other.render()
    np.testing.assert_array_equal(env.render(), first)


def _live_gl_contexts():
    import gc

    from mujoco.egl import GLContext
    gc.collect()
    return sum(1 for o in gc.get_objects() if isinstance(o, GLContext) and o._context)


def test_close_releases_the_egl_context_of_a_rendering_env():
    """A closed rendering env kept its EGL context in the pool's idle env until the interpreter exited (found by
    benchmarks/soak.py's render loop)."""
    before = _live_gl_contexts()
    for _ in range(2):
        env = gym.make("mtbench/MetaWorldReachPush-v0", render_mode="rgb_array", width=32, height=32)
        env.reset(seed=0)
        assert env.render().any()
        env.close()
        assert _live_gl_contexts() == before
