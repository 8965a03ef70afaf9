import json
import math
import subprocess
import sys

import numpy as np
import pytest

from mtbench.task import Params, Task, TaskDistribution, TaskType, angle_task, disk_goal_task, fixed_task


def make_dist(**kwargs):
    args = dict(num_train_tasks=10, num_test_tasks=6, seed=3)
    args.update(kwargs)
    return TaskDistribution("toy-dir-goal", [angle_task("dir"), disk_goal_task("goal", 2.0)], **args)


def test_task_is_frozen_hashable_and_json_round_trips():
    task = make_dist().train_tasks[1]
    assert task.type == "goal" and task.split == "train" and task.index == 1 and task.source == "toy-dir-goal"
    with pytest.raises(AttributeError):
        task.type = "dir"
    with pytest.raises(TypeError):
        task.params["goal"] = (0.0, 0.0)
    assert Task.from_json(task.to_json()) == task
    assert hash(Task.from_dict(json.loads(json.dumps(task.to_dict())))) == hash(task)
    assert isinstance(task.params["goal"], tuple) and all(type(v) is float for v in task.params["goal"])
    assert len({task, Task.from_json(task.to_json())}) == 1


def test_task_rejects_bad_fields():
    with pytest.raises(ValueError, match="split 'valid'"):
        Task("dir", {"direction": 0.0}, 0, "valid", "x")
    with pytest.raises(ValueError, match="index"):
        Task("dir", {"direction": 0.0}, -1, "train", "x")
    with pytest.raises(ValueError, match="finite"):
        Task("dir", {"direction": float("nan")})
    with pytest.raises(ValueError, match="exactly the keys"):
        Task.from_dict({"type": "dir", "params": {}})


def test_params_compare_like_dicts():
    assert Params({"goal": np.array([1.0, 2.0])}) == {"goal": (1.0, 2.0)}
    assert Params({"a": 1}) != Params({"a": 2})


def test_types_alternate_and_splits_are_disjoint():
    dist = make_dist()
    assert dist.types == ("dir", "goal")
    assert [t.type for t in dist.train_tasks] == ["dir", "goal"] * 5
    assert [t.index for t in dist.test_tasks] == list(range(6))
    train = {(t.type, t.params) for t in dist.train_tasks}
    assert train.isdisjoint({(t.type, t.params) for t in dist.test_tasks})


def test_same_arguments_same_tasks_other_seed_other_tasks():
    assert make_dist().train_tasks == make_dist().train_tasks
    assert make_dist().test_tasks == make_dist().test_tasks
    assert make_dist().train_tasks != make_dist(seed=4).train_tasks


def test_tasks_are_identical_across_processes():
    code = ("import json; from tests.test_task import make_dist; "
            "print(json.dumps([t.to_dict() for t in make_dist().train_tasks + make_dist().test_tasks]))")
    root = __file__.rsplit("/tests/", 1)[0]
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=root)
    dist = make_dist()
    assert [Task.from_dict(d) for d in json.loads(out.stdout)] == list(dist.train_tasks + dist.test_tasks)


def test_sample_is_reproducible_and_new():
    dist = make_dist()
    a, b = dist.sample(8, seed=0), dist.sample(8, seed=0)
    assert a == b and a != dist.sample(8, seed=1)
    assert all(t.split == "sampled" for t in a)
    assert {t.params for t in a}.isdisjoint({t.params for t in dist.train_tasks})
    rng = np.random.default_rng(0)
    assert len(dist.sample(3, seed=rng)) == 3
    assert dist.sample(0, seed=0) == ()


@pytest.mark.parametrize("n", [-1, 2.5, "3"])
def test_sample_rejects_a_bad_count(n):
    with pytest.raises(ValueError, match="number of tasks"):
        make_dist().sample(n, seed=0)


def test_sampling_never_touches_the_global_rng():
    np.random.seed(123)
    before = np.random.get_state()[1].copy()
    make_dist().sample(5, seed=1)
    assert np.array_equal(np.random.get_state()[1], before)


def test_check_accepts_members_and_rejects_strangers():
    dist = make_dist()
    for task in dist.train_tasks + dist.test_tasks + dist.sample(2, seed=0):
        assert dist.check(task) is task
    with pytest.raises(ValueError, match="comes from distribution 'other'"):
        dist.check(Task("dir", {"direction": 0.0}, 0, "sampled", "other"))
    with pytest.raises(ValueError, match=r"'push' is not one of .*\('dir', 'goal'\)"):
        dist.check(Task("push", {}, 0, "sampled", "toy-dir-goal"))
    with pytest.raises(ValueError, match="parameters"):
        dist.check(Task("goal", {"direction": 0.0}, 0, "sampled", "toy-dir-goal"))
    with pytest.raises(ValueError, match="shape"):
        dist.check(Task("goal", {"goal": 1.0}, 0, "sampled", "toy-dir-goal"))
    stranger = make_dist(seed=9).train_tasks[0]
    with pytest.raises(ValueError, match="not in this distribution's train tasks"):
        dist.check(stranger)
    with pytest.raises(TypeError, match="mtbench.Task"):
        dist.check({"type": "dir"})


def test_fixed_types_need_test_is_train():
    types = [fixed_task("forward"), fixed_task("backward")]
    with pytest.raises(ValueError, match="test_is_train"):
        TaskDistribution("fb", types, num_train_tasks=2, num_test_tasks=2)
    dist = TaskDistribution("fb", types, num_train_tasks=2, num_test_tasks=2, test_is_train=True)
    assert [t.type for t in dist.test_tasks] == ["forward", "backward"]
    assert [t.split for t in dist.test_tasks] == ["test", "test"]


def test_bad_distribution_arguments():
    with pytest.raises(ValueError, match="num_train_tasks"):
        make_dist(num_train_tasks=-2)
    with pytest.raises(ValueError, match="seed"):
        make_dist(seed=-1)
    with pytest.raises(ValueError, match="unique"):
        TaskDistribution("x", [angle_task("dir"), angle_task("dir")], num_train_tasks=1, num_test_tasks=1)
    with pytest.raises(ValueError, match="split 'val'"):
        make_dist().tasks("val")


def test_from_splits_keeps_given_tasks_and_each_splits_types():
    types = [angle_task("dir"), disk_goal_task("goal", 2.0), angle_task("spin")]
    train = [("dir", {"direction": 0.5}), ("goal", {"goal": (1.0, 0.0)}), ("dir", {"direction": 1.5})]
    test = [("spin", {"direction": 2.0})]
    dist = TaskDistribution.from_splits("given", types, train, test, seed=4)
    assert dist.types == ("dir", "goal", "spin")
    assert dist.train_types == ("dir", "goal") and dist.test_types == ("spin",)
    assert [t.params for t in dist.train_tasks] == [p for _, p in train]
    assert [(t.split, t.index, t.source) for t in dist.test_tasks] == [("test", 0, "given")]
    assert {t.type for t in dist.sample(6, seed=1)} == {"dir", "goal"}
    assert "train_types=('dir', 'goal'), test_types=('spin',)" in repr(dist)
    dist.check(dist.test_tasks[0])
    with pytest.raises(ValueError, match=r"test tasks of types \['push'\] are not among the types \['dir', 'goal', 'spin'\]"):
        TaskDistribution.from_splits("given", types, train, [("push", {})])
    with pytest.raises(ValueError, match="task type names must be unique"):
        TaskDistribution.from_splits("given", types + [angle_task("dir")], train, test)


def given_dist():
    """A from_splits distribution whose test type ('spin') never occurs in training, as ML10's."""
    types = [angle_task("dir"), disk_goal_task("goal", 2.0), angle_task("spin")]
    train = [("dir", {"direction": 0.5}), ("goal", {"goal": (1.0, -0.25)}), ("dir", {"direction": 1.5})]
    test = [("spin", {"direction": 2.0}), ("goal", {"goal": (0.0, 1.5)})]
    return TaskDistribution.from_splits("given", types, train, test)


def expected_features(task):
    """given_dist's layout written out: type one-hot (dir, goal, spin), then dir (cos, sin), goal (x, y), spin (cos, sin)."""
    out = np.zeros(3 + 2 + 2 + 2, dtype=np.float32)
    out[("dir", "goal", "spin").index(task.type)] = 1.0
    block = {"dir": 3, "goal": 5, "spin": 7}[task.type]
    value = task.params["goal"] if task.type == "goal" else (math.cos(task.params["direction"]), math.sin(task.params["direction"]))
    out[block:block + 2] = value
    return out


def test_task_features_are_the_type_one_hot_then_one_block_per_type():
    dist = given_dist()
    assert dist.num_task_features == 9
    for task in dist.train_tasks + dist.test_tasks:
        features = dist.task_features(task)
        assert features.dtype == np.float32 and features.shape == (dist.num_task_features,)
        np.testing.assert_allclose(features, expected_features(task), rtol=1e-6)


def test_equal_tasks_give_equal_features_and_different_tasks_differ():
    dist, again = make_dist(), make_dist()
    tasks = dist.train_tasks + dist.test_tasks
    for task in tasks:
        features = dist.task_features(task)
        for twin in (Task.from_dict(json.loads(json.dumps(task.to_dict()))), Task.from_json(task.to_json())):
            np.testing.assert_array_equal(dist.task_features(twin), features)
        np.testing.assert_array_equal(again.task_features(task), features)
    assert len({dist.task_features(t).tobytes() for t in tasks}) == len(tasks), "two tasks share their features"


def test_task_features_are_a_new_array_every_call():
    dist = make_dist()
    task = dist.train_tasks[1]
    first = dist.task_features(task)
    kept = first.copy()
    first[:] = 7.0
    second = dist.task_features(task)
    np.testing.assert_array_equal(second, kept)
    assert not np.shares_memory(first, second)


def test_task_features_refuse_a_task_of_another_distribution():
    dist = make_dist()
    member = dist.train_tasks[0]
    foreign = Task(member.type, member.params, member.index, member.split, "other")
    misplaced = Task(member.type, member.params, 5, member.split, member.source)
    for _ in range(2):  # before and after the member's features are cached
        with pytest.raises(ValueError, match="comes from distribution 'other'"):
            dist.task_features(foreign)
        with pytest.raises(ValueError, match="not in this distribution's train tasks"):
            dist.task_features(misplaced)
        dist.task_features(member)
    with pytest.raises(ValueError, match="not in this distribution's train tasks"):
        dist.task_features(make_dist(seed=9).train_tasks[0])
    with pytest.raises(TypeError, match="mtbench.Task"):
        dist.task_features({"type": "dir"})


def test_default_features_are_the_params_flattened_in_param_names_order():
    def sample(rng):
        return {"speed": float(rng.uniform()), "goal": tuple(rng.uniform(-1, 1, 2))}
    kind = TaskType("mix", ("speed", "goal"), sample, ((), (2,)))  # Params sort their keys: goal first
    assert kind.num_features == 3
    dist = TaskDistribution("mix", [kind], num_train_tasks=3, num_test_tasks=2)
    for task in dist.train_tasks + dist.test_tasks:
        np.testing.assert_allclose(dist.task_features(task), [1.0, task.params["speed"], *task.params["goal"]], rtol=1e-6)


def test_fixed_types_give_the_one_hot_alone():
    dist = TaskDistribution("fb", [fixed_task("forward"), fixed_task("backward")], num_train_tasks=2,
                            num_test_tasks=2, test_is_train=True)
    assert dist.num_task_features == 2
    np.testing.assert_array_equal(np.stack([dist.task_features(t) for t in dist.test_tasks]), np.eye(2))


def test_a_features_function_of_the_wrong_length_is_refused():
    kind = TaskType("dir", ("direction",), angle_task("dir").sample, features=lambda params: (params["direction"],),
                    num_features=2)
    dist = TaskDistribution("short", [kind], num_train_tasks=2, num_test_tasks=1)
    with pytest.raises(ValueError, match="task type 'dir' gave 1 features, not its num_features 2"):
        dist.task_features(dist.train_tasks[0])


@pytest.mark.parametrize("num_features", [None, -1, True, 2.0])
def test_a_features_function_needs_a_count(num_features):
    with pytest.raises(ValueError, match="a features function needs num_features"):
        TaskType("dir", ("direction",), angle_task("dir").sample, features=lambda params: (0.0, 0.0),
                 num_features=num_features)


def test_num_features_without_a_features_function_is_refused():
    with pytest.raises(ValueError, match="num_features is given only with a features function"):
        TaskType("goal", ("goal",), disk_goal_task("goal", 1.0).sample, ((2,),), num_features=2)


def test_describe_tasks_names_each_split_s_indices_as_runs():
    from mtbench.task import describe_tasks, index_ranges

    assert index_ranges([8, 0, 2, 1, 5, 7, 2]) == "0-2, 5, 7-8" and index_ranges([]) == ""
    tasks = [Task("a", index=i, split="train") for i in (3, 0, 1, 2)] + [Task("b", index=1, split="test")]
    assert describe_tasks(tasks) == "train 0-3; test 1"
    assert describe_tasks(reversed(tasks)) == describe_tasks(tasks + tasks)  # order and repeats do not count
    assert describe_tasks([]) == ""
