import numpy as np
import pytest

from baselines.buffers import MultiTaskReplayBuffer, TaskBuffer


def fill(buffer, start, n):
    values = np.arange(start, start + n, dtype=np.float32)[:, None]
    buffer.add(values, values, values, values + 1, np.zeros((n, 1)))


def test_grows_then_wraps_at_capacity():
    buf = TaskBuffer(1, 1, capacity=5)
    fill(buf, 0, 3)
    assert buf.size == 3 and len(buf.data["obs"]) >= 3
    fill(buf, 3, 4)  # 7 in all: the oldest two are overwritten
    assert buf.size == 5 and sorted(buf.data["obs"][:, 0].tolist()) == [2, 3, 4, 5, 6]
    fill(buf, 100, 12)  # more than capacity at once keeps the newest
    assert sorted(buf.data["obs"][:, 0].tolist()) == [107, 108, 109, 110, 111]


def test_sampling_is_per_task_and_reproducible():
    rb = MultiTaskReplayBuffer(3, 1, 1, capacity=100)
    fill(rb[0], 0, 10)
    fill(rb[2], 50, 10)
    a = rb.sample([2, 0, 2], 8, np.random.default_rng(0))
    b = rb.sample([2, 0, 2], 8, np.random.default_rng(0))
    assert a["obs"].shape == (3, 8, 1)
    np.testing.assert_array_equal(a["obs"], b["obs"])
    assert a["obs"][0].min() >= 50 and a["obs"][1].max() < 10
    np.testing.assert_array_equal(a["next_obs"], a["obs"] + 1)
    with pytest.raises(ValueError, match="task 1 is empty"):
        rb.sample([1], 4, np.random.default_rng(0))


def test_state_round_trip_and_clear():
    rb = MultiTaskReplayBuffer(2, 1, 1, capacity=8)
    fill(rb[1], 0, 11)
    copy = MultiTaskReplayBuffer(2, 1, 1, capacity=8)
    copy.load_state_dict(rb.state_dict())
    np.testing.assert_array_equal(copy[1].data["obs"][:8], rb[1].data["obs"][:8])
    assert (copy[1].size, copy[1].top) == (rb[1].size, rb[1].top)
    fill(copy[1], 20, 1)
    fill(rb[1], 20, 1)
    np.testing.assert_array_equal(copy[1].data["obs"][:8], rb[1].data["obs"][:8])
    rb[1].clear()
    assert rb[1].size == 0
    with pytest.raises(ValueError, match="2 task buffers"):
        MultiTaskReplayBuffer(3, 1, 1, 8).load_state_dict(rb.state_dict())
