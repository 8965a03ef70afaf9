"""Known-task SAC: PEARL's SAC told the task's features; no encoder, no KL, every rollout knows its task.

Run folders, determinism, resume after SIGKILL, corrupt files and extension are tested for every
agent in ``test_runner.py``; here is what differs from PEARL.
"""

from dataclasses import asdict

import numpy as np
import pytest
import torch

from baselines import known_task_sac, pearl
from baselines.known_task_sac import KnownTaskSAC

ENV = "mtbench/PointDirGoal-v0"


def make(seed=0, **overrides) -> KnownTaskSAC:
    cfg = known_task_sac.make_config(ENV, "smoke", {k: str(v) for k, v in overrides.items()})
    return KnownTaskSAC(ENV, cfg, seed)


def test_config_is_pearls_and_refuses_the_encoders_fields():
    for env_id, preset in [("mtbench/WheelGoal-v0", "fast"), ("mtbench/HalfCheetahForwardBackward-v0", "paper")]:
        assert asdict(known_task_sac.make_config(env_id, preset)) == asdict(pearl.make_config(env_id, preset))
    with pytest.raises(ValueError, match=r"no context encoder, so \['kl_lambda', 'latent_size'\] do nothing"):
        known_task_sac.make_config(ENV, "smoke", {"latent_size": "3", "kl_lambda": "1"})
    with pytest.raises(ValueError, match="unknown config field 'meta_bach'"):
        known_task_sac.make_config(ENV, "smoke", {"meta_bach": "2"})


def test_the_networks_see_the_features_and_there_is_no_encoder():
    algo = make()
    try:
        assert algo.agent.encoder is None and algo.opt.context is None and not algo.agent.use_ib
        width = algo.obs_dim + algo.dist.num_task_features
        assert algo.agent.policy.trunk.weights[0].shape[1] == width
        assert algo.agent.qf.weights[0].shape[1] == width + algo.act_dim
        assert algo.agent.vf.weights[0].shape[1] == width
        obs = torch.zeros(3, algo.obs_dim)
        features = algo.task_codes(algo.test_tasks[:3])
        assert features.shape == (3, algo.dist.num_task_features)
        # Two tasks that differ only in their features get different actions from the same state.
        a = algo.agent.pi(obs, features, deterministic=True)[0]
        assert not torch.allclose(a[0], a[1])
    finally:
        algo.close()


def test_every_rollout_is_given_its_tasks_features(monkeypatch):
    algo = make()
    seen = []
    act = algo.act

    def recording(obs, codes, deterministic, structures=None):
        vec = algo.collect_vec if len(codes) == algo.collect_vec.num_envs else algo.wide_vec
        expected = np.stack([algo.dist.task_features(t) for t in vec.tasks])
        assert np.array_equal(codes.numpy(), expected), "a sub-env ran without its task's features"
        assert np.array_equal(expected, vec.task_features)
        seen.append(len(codes))
        return act(obs, codes, deterministic)

    monkeypatch.setattr(algo, "act", recording)
    try:
        algo.iteration(0)
        algo.evaluate(0)
        assert {algo.collect_vec.num_envs, algo.wide_vec.num_envs} <= set(seen)
        assert all(b.size == 0 for b in algo.enc_replay.buffers), "no encoder, so no encoder buffer"
        reference = pearl.PEARL(ENV, pearl.make_config(ENV, "smoke"), 0)
        try:
            reference.iteration(0)
            assert [b.size for b in algo.replay.buffers] == [b.size for b in reference.replay.buffers], \
                "the same transitions per task as PEARL's collection, each trajectory once"
        finally:
            reference.close()
    finally:
        algo.close()


def test_a_gradient_step_trains_the_sac_networks_on_the_meta_batchs_features():
    algo = make()
    try:
        algo.iteration(0)
        indices = [0, 3, 3]
        context = algo.sample_context(indices)  # on the host, as the replay batch; both reach the device in one copy
        assert np.array_equal(context, np.stack([algo.dist.task_features(algo.train_tasks[i]) for i in indices]))
        before = {k: v.clone() for k, v in algo.agent.state_dict().items()}
        stats = algo.train_steps(2)
        assert set(stats) == set(known_task_sac.STAT_NAMES) and all(np.isfinite(list(stats.values())))
        after = algo.agent.state_dict()
        for prefix in ("policy.", "qf.", "vf.", "target_vf."):
            assert any(not torch.equal(before[k], after[k]) for k in after if k.startswith(prefix)), prefix
    finally:
        algo.close()
