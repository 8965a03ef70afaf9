"""reports/yardstick/probes/posterior_mean.py: the run's own protocol, with z the posterior's mean."""

import importlib.util
from pathlib import Path

import numpy as np
import pytest
import torch

from baselines.pearl import PEARL, encoder_input, make_config

_PATH = Path(__file__).parents[2] / "reports" / "yardstick" / "probes" / "posterior_mean.py"
_spec = importlib.util.spec_from_file_location("posterior_mean", _PATH)
posterior_mean = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(posterior_mean)

ENV = "mtbench/WheelDirGoal-v0"


@pytest.fixture(scope="module")
def algo():
    # An untrained agent is enough: the probe's job is to run the protocol, not to score well.
    agent = PEARL(ENV, make_config(ENV, "smoke", {"num_steps_per_eval": "60", "prior_actions": "uniform"}), seed=0)
    yield agent
    agent.close()


def _returns(records):
    return {(r["split"], r["task_index"]): r["episode_returns"] for r in records}


def test_sample_mode_is_the_runs_own_evaluation(algo):
    own = algo.evaluate(3)
    records, calls = posterior_mean.protocol(algo, 3, episodes=3, mode="sample")
    assert _returns(records) == _returns(own)
    assert set(posterior_mean.variances(calls)) == {2}  # one posterior episode, inferred from the two exploring
    assert algo.evaluate(3) == own  # the agent is left as it was


def test_mean_mode_changes_only_the_posterior_episodes(algo):
    sample, _ = posterior_mean.protocol(algo, 3, episodes=4, mode="sample")
    mean, calls = posterior_mean.protocol(algo, 3, episodes=4, mode="mean")
    assert set(posterior_mean.variances(calls)) == {2, 3}
    a, b = _returns(sample), _returns(mean)
    assert all(len(v) == 4 for v in a.values())
    np.testing.assert_array_equal([v[:2] for v in a.values()], [b[k][:2] for k in a])  # exploration is shared
    assert any(a[k][2:] != b[k][2:] for k in a)


def test_posterior_means_follow_the_evaluations_order(algo):
    _, calls = posterior_mean.protocol(algo, 3, episodes=4, mode="sample", repeats=2)
    means = posterior_mean.posterior_means(algo, calls, episodes=4, repeats=2)
    assert set(means) == {(split, held) for split in ("train", "test") for held in (2, 3)}
    assert len(means[("test", 2)]) == len(algo.eval_test_tasks)
    # the first run of the protocol's last chunk of test tasks, after their two exploration episodes
    width = algo.wide_vec.num_envs
    last = (len(algo.eval_test_tasks) - 1) // width * width
    n_test_calls = 2 * 2 * -(-len(algo.eval_test_tasks) // width)
    first_of_last_chunk = calls[len(calls) - n_test_calls + 2 * (last // width)]
    np.testing.assert_array_equal(means[("test", 2)][last:], first_of_last_chunk["mu"])
    assert posterior_mean.posterior_means(algo, calls[:-1], episodes=4, repeats=2) is None
    assert posterior_mean.posterior_means(algo, calls[1:] + calls[:1], episodes=4, repeats=2) is None


def test_mean_codes_are_the_posterior_mean(algo):
    rng = np.random.default_rng(0)
    n = 2 * algo.cfg.max_path_length
    obs_dim, act_dim = algo.obs_dim, algo.act_dim
    contexts = [{"obs": rng.normal(size=(n, obs_dim)).astype(np.float32),
                 "actions": rng.uniform(-1, 1, size=(n, act_dim)).astype(np.float32),
                 "rewards": rng.normal(size=(n, 1)).astype(np.float32),
                 "next_obs": rng.normal(size=(n, obs_dim)).astype(np.float32),
                 "terminals": np.zeros((n, 1), np.float32)} for _ in range(3)]
    calls = []
    codes = posterior_mean.posterior_codes(algo, "mean", calls)(contexts)
    rows = encoder_input(algo.to_device({k: np.stack([c[k] for c in contexts]) for k in contexts[0]}),
                         algo.cfg.use_next_obs_in_context)
    with torch.no_grad():
        mu, var = algo.agent.encode(rows)
    torch.testing.assert_close(codes, mu)
    assert calls[0]["held"] == [2, 2, 2]
    np.testing.assert_allclose(calls[0]["mu"], mu.numpy())
    assert posterior_mean.variances(calls) == pytest.approx({2: float(var.mean())})
    # The sample mode draws as PEARL does: the same generator state gives PEARL's own codes.
    state = algo.torch_gen.get_state()
    ours = posterior_mean.posterior_codes(algo, "sample", [])(contexts)
    algo.torch_gen.set_state(state)
    torch.testing.assert_close(ours, algo.posterior_codes(contexts))
    with pytest.raises(ValueError, match=r"mode 'median' is not one of \('sample', 'mean'\)"):
        posterior_mean.posterior_codes(algo, "median", [])


def test_normalised_is_the_runs_ratio_of_means():
    records = [{"split": "test", "task_index": i, "task_type": kind, "episode_returns": [r0, r1]}
               for i, (kind, r0, r1) in enumerate([("dir", 0.0, 10.0), ("dir", 0.0, 30.0), ("goal", 5.0, 5.0)])]
    refs = {("test", 0): {"oracle": 20.0, "random": 0.0}, ("test", 1): {"oracle": 40.0, "random": 0.0},
            ("test", 2): {"oracle": 10.0, "random": 0.0}}
    scores = posterior_mean.normalised(records, refs)
    np.testing.assert_allclose(scores[("test", "dir")], [0.0, 20.0 / 30.0])
    np.testing.assert_allclose(scores[("test", "goal")], [0.5, 0.5])
    np.testing.assert_allclose(scores[("test", "all")], [5.0 / 3 / (70.0 / 3), 45.0 / 3 / (70.0 / 3)])


@pytest.mark.parametrize("bottleneck", ["true", "false"])
def test_training_codes_read_the_encoder_buffers(bottleneck):
    cfg = make_config(ENV, "smoke", {"task_supervision_weight": "1", "encoder_gradient": "supervision",
                                     "use_information_bottleneck": bottleneck})
    agent = PEARL(ENV, cfg, seed=0)
    try:
        rng = np.random.default_rng(0)
        n = 2 * cfg.embedding_batch_size
        for task in agent.eval_train_tasks:
            agent.enc_replay[task.index].add(rng.normal(size=(n, agent.obs_dim)), rng.uniform(-1, 1, (n, agent.act_dim)),
                                             rng.normal(size=(n, 1)), rng.normal(size=(n, agent.obs_dim)), np.zeros((n, 1)))
        codes = posterior_mean.training_codes(agent, np.random.default_rng(1))
        replay = agent.enc_replay.sample([t.index for t in agent.eval_train_tasks], cfg.embedding_batch_size,
                                         np.random.default_rng(1))
        with torch.no_grad():
            mu, var = agent.agent.encode(torch.as_tensor(encoder_input(replay, cfg.use_next_obs_in_context)))
        assert codes["mean |mu|"] == pytest.approx(float(mu.abs().mean()))
        assert codes["mean variance"] == pytest.approx(float(var.mean()))
        assert codes["spread of mu"] == pytest.approx(float(mu.std(dim=0).mean()))
        if bottleneck == "true":
            assert codes["signal to noise"] == pytest.approx(float(mu.std(dim=0).mean() / var.mean().sqrt()))
        else:  # z is mu: no noise, no ratio
            assert codes["mean variance"] == 0 and "signal to noise" not in codes
        assert codes["read-out weight norm"] == pytest.approx(float(agent.agent.task_head.weight.detach().norm()))
    finally:
        agent.close()
