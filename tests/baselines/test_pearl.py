from dataclasses import asdict

import numpy as np
import pytest
import torch

from baselines.networks import PooledContextEncoder, product_of_gaussians
from baselines.pearl import (FAMILY_OVERRIDES, PEARL, PRESETS, Optimizers, PEARLAgent, PEARLConfig, bellman_loss,
                             make_config, policy_loss, supervision_loss, update, value_loss)


def test_paper_preset_is_oyster_and_family_overrides_apply():
    cfg = make_config("mtbench/HalfCheetahVel-v0", "paper")
    assert (cfg.latent_size, cfg.net_size, cfg.meta_batch, cfg.num_initial_steps, cfg.num_tasks_sample) == (5, 300, 16, 2000, 5)
    assert (cfg.num_steps_prior, cfg.num_extra_rl_steps_posterior, cfg.num_train_steps_per_itr) == (400, 600, 2000)
    assert (cfg.reward_scale, cfg.kl_lambda, cfg.discount, cfg.soft_target_tau, cfg.batch_size) == (5.0, 0.1, 0.99, 0.005, 256)
    assert cfg.embedding_batch_size == 100 and cfg.precision == "fp32"
    ant = make_config("mtbench/AntForwardBackward-v0")
    assert (ant.meta_batch, ant.num_train_steps_per_itr, ant.num_extra_rl_steps_posterior) == (4, 4000, 600)
    assert make_config("mtbench/AntGoal-v0").kl_lambda == 1.0
    assert make_config("mtbench/PointGoal-v0").max_path_length == 20
    assert set(FAMILY_OVERRIDES) <= {i.id for i in __import__("mtbench").list_envs()}


def test_set_overrides_and_their_errors():
    cfg = make_config("mtbench/PointDir-v0", "fast", {"meta_batch": "3", "precision": "fp32", "kl_lambda": "0.5",
                                                      "use_next_obs_in_context": "true"})
    assert (cfg.meta_batch, cfg.kl_lambda, cfg.use_next_obs_in_context) == (3, 0.5, True)
    with pytest.raises(ValueError, match=r"unknown config field 'meta_bach'; valid fields: \[.*'meta_batch'"):
        make_config("mtbench/PointDir-v0", "fast", {"meta_bach": "3"})
    with pytest.raises(ValueError, match="--set meta_batch=three: expected int"):
        make_config("mtbench/PointDir-v0", "fast", {"meta_batch": "three"})
    with pytest.raises(ValueError, match="meta_batch must be a positive int, got 0"):
        make_config("mtbench/PointDir-v0", "fast", {"meta_batch": "0"})
    with pytest.raises(ValueError, match=r"precision 'fp8' is not one of \('fp32', 'bf16'\)"):
        make_config("mtbench/PointDir-v0", "fast", {"precision": "fp8"})
    with pytest.raises(ValueError, match=r"prior_actions 'random' is not one of \('policy', 'uniform'\)"):
        make_config("mtbench/PointDir-v0", "fast", {"prior_actions": "random"})
    assert make_config("mtbench/PointDir-v0", "fast", {"prior_actions": "uniform"}).prior_actions == "uniform"
    assert make_config("mtbench/PointDir-v0").prior_actions == "policy"  # PEARL's posterior sampling
    with pytest.raises(ValueError, match="prior_action_hold must be a positive int, got 0"):
        make_config("mtbench/PointDir-v0", "fast", {"prior_action_hold": "0"})
    with pytest.raises(ValueError, match=r"encoder 'lstm' is not one of \('product', 'pooled'\)"):
        make_config("mtbench/PointDir-v0", "fast", {"encoder": "lstm"})
    assert make_config("mtbench/PointDir-v0").encoder == "product"  # PEARL's product of Gaussians
    with pytest.raises(ValueError, match="num_train_tasks must be a non-negative int, got -1"):
        make_config("mtbench/PointDir-v0", "fast", {"num_train_tasks": "-1"})
    with pytest.raises(ValueError, match=r"preset 'quick' is not one of \['demo', 'fast', 'long', 'paper', 'smoke'\]"):
        make_config("mtbench/PointDir-v0", "quick")
    with pytest.raises(ValueError, match="unknown mtbench id"):
        make_config("mtbench/Nope-v0")
    assert set(PRESETS) == {"paper", "fast", "long", "demo", "smoke"}


def test_losses_are_zero_where_they_must_be():
    v = torch.full((1, 4, 1), 2.0)
    q = torch.full((2, 4, 1), 1.0 * 5 + 0.99 * 2.0)
    r, d = torch.ones(4, 1), torch.zeros(4, 1)
    assert bellman_loss(q, r, d, v[0], 5.0, 0.99).item() == pytest.approx(0.0)
    assert bellman_loss(torch.full((2, 4, 1), 5.0), r, torch.ones(4, 1), v[0], 5.0, 0.99).item() == pytest.approx(0.0)
    q_new, log_pi = torch.full((4, 1), 3.0), torch.full((4, 1), -1.0)
    assert value_loss(torch.full((4, 1), 4.0), q_new, log_pi).item() == pytest.approx(0.0)
    assert policy_loss(log_pi, q_new, torch.zeros(4, 2), torch.zeros(4, 2), 1e-3, 1e-3).item() == pytest.approx(-4.0)


def make_batch(tasks=3, b=16, obs=4, act=2, n_ctx=8, seed=0):
    g = torch.Generator().manual_seed(seed)
    batch = {"obs": torch.randn(tasks, b, obs, generator=g), "actions": torch.rand(tasks, b, act, generator=g) * 2 - 1,
             "rewards": torch.randn(tasks, b, 1, generator=g), "next_obs": torch.randn(tasks, b, obs, generator=g),
             "terminals": torch.zeros(tasks, b, 1)}
    return batch, torch.randn(tasks, n_ctx, obs + act + 1, generator=g)


def small_cfg(**kw):
    return PEARLConfig(net_size=16, encoder_size=16, **kw)


def test_update_trains_every_network_as_oyster_does():
    cfg = small_cfg()
    agent = PEARLAgent(4, 2, cfg, torch.Generator().manual_seed(0))
    opt = Optimizers.create(agent, cfg)
    before = {k: v.clone() for k, v in agent.state_dict().items()}
    batch, context = make_batch()
    stats = update(agent, opt, cfg, batch, context, torch.Generator().manual_seed(1))
    after = agent.state_dict()
    for prefix in ("encoder.", "policy.", "qf.", "vf.", "target_vf."):
        assert any(not torch.equal(before[k], after[k]) for k in after if k.startswith(prefix)), prefix
    # The target V moved by tau toward V.
    for k in after:
        if k.startswith("target_vf."):
            v_key = "vf." + k[len("target_vf."):]
            torch.testing.assert_close(after[k], before[k] + cfg.soft_target_tau * (after[v_key] - before[k]))
    assert all(np.isfinite(float(v)) for v in stats.values())


def test_encoder_learns_only_from_the_critic_and_the_kl():
    cfg = small_cfg(kl_lambda=0.0)
    agent = PEARLAgent(4, 2, cfg, torch.Generator().manual_seed(0))
    opt = Optimizers.create(agent, cfg)
    opt.qf.param_groups[0]["lr"] = 0.0
    batch, context = make_batch()
    update(agent, opt, cfg, batch, context, torch.Generator().manual_seed(1))
    assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in agent.encoder.parameters())
    # The policy and V losses never reach the encoder: with a zero Bellman loss weight it would not move.
    grads = [p.grad.clone() for p in agent.encoder.parameters()]
    agent.zero_grad()
    cfg_ib = small_cfg(kl_lambda=1.0)
    update(agent, opt, cfg_ib, batch, context, torch.Generator().manual_seed(1))
    assert any(not torch.equal(g, p.grad) for g, p in zip(grads, agent.encoder.parameters()))


def test_task_supervision_trains_a_read_out_of_the_posterior_toward_the_tasks_features():
    cfg = small_cfg(task_supervision_weight=1.0, context_lr=1e-2)
    agent = PEARLAgent(4, 2, cfg, torch.Generator().manual_seed(0))
    assert agent.task_head is None, "PEARL itself has no read-out"
    agent.add_task_head(3, torch.Generator().manual_seed(2))
    opt = Optimizers.create(agent, cfg)
    assert any(p is agent.task_head.weight for p in opt.context.param_groups[0]["params"])
    batch, context = make_batch()
    targets = torch.eye(3)[torch.arange(len(context)) % 3]  # one target per meta-batch task
    with torch.no_grad():
        before = float(supervision_loss(agent.task_head(agent.encode(context)[0]), targets))
    for step in range(100):
        update(agent, opt, cfg, batch, context, torch.Generator().manual_seed(step), task_features=targets)
    with torch.no_grad():
        after = float(supervision_loss(agent.task_head(agent.encode(context)[0]), targets))
    # Below what any prediction shared by all tasks can reach (the targets' variance, 2/3): the
    # encoder itself learned to tell the tasks' contexts apart, not only the read-out's bias.
    constant_floor = float(((targets - targets.mean(0)) ** 2).sum(-1).mean())
    assert after < 0.5 * constant_floor < before, (before, constant_floor, after)
    with pytest.raises(ValueError, match="task_supervision_weight must be >= 0"):
        small_cfg(task_supervision_weight=-1.0)


def test_a_belief_encoder_learns_from_the_supervision_alone_and_the_critic_still_from_z():
    cfg = small_cfg(task_supervision_weight=5.0, kl_lambda=0.0, encoder_gradient="supervision")
    agent = PEARLAgent(4, 2, cfg, torch.Generator().manual_seed(0))
    agent.add_task_head(3, torch.Generator().manual_seed(2))
    pearl_agent = PEARLAgent(4, 2, cfg, torch.Generator().manual_seed(0))
    pearl_agent.add_task_head(3, torch.Generator().manual_seed(2))
    batch, context = make_batch()
    targets = torch.eye(3)[torch.arange(len(context)) % 3]
    # The encoder's gradient is the supervision's, computed on its own: the Bellman loss stops at z.
    expected = torch.autograd.grad(cfg.task_supervision_weight * supervision_loss(
        agent.task_head(agent.encode(context)[0]), targets), list(agent.encoder.parameters()))
    q_before = [p.clone() for p in agent.qf.parameters()]
    update(agent, Optimizers.create(agent, cfg), cfg, batch, context, torch.Generator().manual_seed(1),
           task_features=targets)
    for g, p in zip(expected, agent.encoder.parameters()):
        torch.testing.assert_close(p.grad, g)
    assert any(not torch.equal(a, b) for a, b in zip(q_before, agent.qf.parameters()))  # the critic still learns
    # PEARL's encoder (encoder_gradient='critic') gets the Bellman loss's gradient on top.
    critic_cfg = small_cfg(task_supervision_weight=5.0, kl_lambda=0.0)
    update(pearl_agent, Optimizers.create(pearl_agent, critic_cfg), critic_cfg, batch, context,
           torch.Generator().manual_seed(1), task_features=targets)
    assert any(not torch.allclose(p.grad, g) for g, p in zip(expected, pearl_agent.encoder.parameters()))
    with pytest.raises(ValueError, match=r"encoder_gradient='supervision' .* needs task_supervision_weight > 0, got 0"):
        small_cfg(encoder_gradient="supervision")
    with pytest.raises(ValueError, match=r"encoder_gradient 'policy' is not one of \('critic', 'supervision'\)"):
        small_cfg(encoder_gradient="policy")
    assert PEARLConfig().encoder_gradient == "critic"  # PEARL's


def test_the_precision_weighted_mean_trains_the_factors_variances_without_a_kl():
    """mean_without_bottleneck='precision': z is the product's mean, deterministic, with no KL, and the
    factors' variances (which weight the transitions) learn; oyster's plain mean leaves them untrained."""
    batch, context = make_batch()
    targets = torch.eye(3)[torch.arange(len(context)) % 3]
    grads = {}
    for mean in ("plain", "precision"):
        cfg = small_cfg(use_information_bottleneck=False, mean_without_bottleneck=mean, task_supervision_weight=5.0,
                        encoder_gradient="supervision")
        agent = PEARLAgent(4, 2, cfg, torch.Generator().manual_seed(0))
        agent.add_task_head(3, torch.Generator().manual_seed(2))
        factor_mu, factor_var = agent.encoder(context)
        mu, var = agent.encode(context)
        expected_mu = product_of_gaussians(factor_mu, factor_var)[0] if mean == "precision" else factor_mu.mean(1)
        torch.testing.assert_close(mu, expected_mu)
        assert torch.all(var == 0)
        stats = update(agent, Optimizers.create(agent, cfg), cfg, batch, context, torch.Generator().manual_seed(1),
                       task_features=targets)
        assert float(stats["loss_kl"]) == 0.0
        last = agent.encoder.net.weights[-1]  # (1, in, 2 * latent): the factors' means, then their variances
        grads[mean] = last.grad[..., cfg.latent_size:].abs().sum().item()
    assert grads["plain"] == 0.0 < grads["precision"]


def test_the_precision_weighted_mean_is_refused_where_it_would_do_nothing():
    with pytest.raises(ValueError, match=r"mean_without_bottleneck 'median' is not one of \('plain', 'precision'\)"):
        small_cfg(use_information_bottleneck=False, mean_without_bottleneck="median")
    with pytest.raises(ValueError, match="needs use_information_bottleneck=false"):
        small_cfg(mean_without_bottleneck="precision")
    with pytest.raises(ValueError, match="encoder 'pooled' has none"):
        small_cfg(use_information_bottleneck=False, mean_without_bottleneck="precision", encoder="pooled")
    assert PEARLConfig().mean_without_bottleneck == "plain"  # oyster's


def test_the_pooled_encoder_is_trained_by_the_same_update():
    cfg = small_cfg(encoder="pooled")
    agent = PEARLAgent(4, 2, cfg, torch.Generator().manual_seed(0))
    assert isinstance(agent.encoder, PooledContextEncoder)
    opt = Optimizers.create(agent, cfg)
    before = {k: v.clone() for k, v in agent.state_dict().items() if k.startswith("encoder.")}
    stats = update(agent, opt, cfg, *make_batch(), torch.Generator().manual_seed(1))
    assert all(not torch.equal(before[k], agent.state_dict()[k]) for k in before)  # every encoder tensor moved
    assert all(np.isfinite(float(v)) for v in stats.values())


def test_more_train_tasks_extend_the_split_and_keep_the_test_tasks():
    own = PEARL("mtbench/PointGoal-v0", make_config("mtbench/PointGoal-v0", "smoke"), seed=0)
    more = PEARL("mtbench/PointGoal-v0", make_config("mtbench/PointGoal-v0", "smoke", {"num_train_tasks": "300"}), seed=0)
    try:
        assert len(more.train_tasks) == 300 and len(own.train_tasks) < 300
        assert more.train_tasks[:len(own.train_tasks)] == own.train_tasks
        assert more.test_tasks == own.test_tasks
        assert len(more.replay.buffers) == len(more.enc_replay.buffers) == 300
    finally:
        own.close()
        more.close()


def test_relabelled_tasks_get_new_tasks_of_their_type_and_rewards_recomputed_for_them():
    env_id = "mtbench/PointDirGoal-v0"
    cfg = make_config(env_id, "smoke", {"relabel_tasks": "2", "task_supervision_weight": "1", "meta_batch": "4"})
    algo = PEARL(env_id, cfg, seed=0)
    plain = PEARL(env_id, make_config(env_id, "smoke", {"task_supervision_weight": "1", "meta_batch": "4"}), seed=0)
    try:
        algo.initial_collection()
        plain.initial_collection()
        indices = [0, 1, 2, 3]  # PointDirGoal's train split alternates dir, goal
        got, same = algo.step_inputs(indices), plain.step_inputs(indices)
        for part in ("batch", "context"):  # the first meta_batch - relabel_tasks entries are untouched
            for name in ("obs", "actions", "rewards", "next_obs"):
                np.testing.assert_array_equal(got[part][name][:2], same[part][name][:2])
                if name != "rewards":
                    np.testing.assert_array_equal(got[part][name][2:], same[part][name][2:])
        features = {tuple(algo.dist.task_features(t)): t for t in algo.dist.train_tasks}
        for j in (2, 3):
            source = algo.train_tasks[indices[j]]
            assert tuple(got["task_features"][j]) not in features  # a new task, not a train task's
            assert got["task_features"][j][:2].tolist() == algo.dist.task_features(source)[:2].tolist()  # its type
            for part in ("batch", "context"):
                rewards = got[part]["rewards"][j, :, 0]
                assert np.abs(rewards - same[part]["rewards"][j, :, 0]).max() > 1e-3
                # the new task's rewards, from its features (one-hot, then dir's (cos, sin), then goal's (x, y))
                obs, next_obs, f = got[part]["obs"][j], got[part]["next_obs"][j], got["task_features"][j]
                if source.type == "goal":
                    expected = -np.linalg.norm(next_obs - f[4:6], axis=1)
                else:
                    expected = (next_obs - obs) @ f[2:4] / algo.relabel_env.dt
                np.testing.assert_allclose(rewards, expected, atol=1e-4)
    finally:
        algo.close()
        plain.close()


def test_relabelling_across_types_draws_the_new_type_whatever_the_sources_and_rewards_follow_it():
    env_id = "mtbench/PointDirGoal-v0"
    over = {"relabel_tasks": "2", "task_supervision_weight": "1", "meta_batch": "4"}
    algo = PEARL(env_id, make_config(env_id, "smoke", {**over, "relabel_types": "any"}), seed=0)
    same = PEARL(env_id, make_config(env_id, "smoke", over), seed=0)
    try:
        algo.initial_collection()
        same.initial_collection()
        indices = [0, 1, 2, 3]  # the relabelled entries' sources: train task 2 ('dir') and 3 ('goal')
        seen = set()
        for _ in range(24):
            got, kept = algo.step_inputs(indices), same.step_inputs(indices)
            for j in (2, 3):
                source, f = algo.train_tasks[indices[j]], got["task_features"][j]
                new_type = algo.dist.types[int(np.argmax(f[:2]))]
                seen.add((source.type, new_type))
                assert kept["task_features"][j][:2].tolist() == same.dist.task_features(source)[:2].tolist()
                for part in ("batch", "context"):
                    obs, next_obs, rewards = got[part]["obs"][j], got[part]["next_obs"][j], got[part]["rewards"][j, :, 0]
                    if new_type == "goal":
                        expected = -np.linalg.norm(next_obs - f[4:6], axis=1)
                    else:
                        expected = (next_obs - obs) @ f[2:4] / algo.relabel_env.dt
                    np.testing.assert_allclose(rewards, expected, atol=1e-4)
        # Every source type was relabelled to every type; 'same' kept each source's type throughout.
        assert seen == {("dir", "dir"), ("dir", "goal"), ("goal", "dir"), ("goal", "goal")}
    finally:
        algo.close()
        same.close()


def test_relabel_types_errors():
    with pytest.raises(ValueError, match=r"relabel_types 'other' is not one of \('same', 'any'\)"):
        make_config("mtbench/PointDirGoal-v0", "smoke", {"relabel_types": "other"})
    with pytest.raises(ValueError, match=r"relabel_types='any' chooses the type of relabelled tasks, and relabel_tasks is 0"):
        make_config("mtbench/PointDirGoal-v0", "smoke", {"relabel_types": "any"})
    cfg = make_config("mtbench/PointGoal-v0", "smoke", {"relabel_types": "any", "relabel_tasks": "1"})
    with pytest.raises(ValueError, match=r"relabel_types='any' relabels tasks across types, and mtbench/PointGoal-v0 "
                                         r"trains on one type \('goal',\)"):
        PEARL("mtbench/PointGoal-v0", cfg, seed=0)


def test_relabelling_needs_relabellable_rewards_and_at_most_a_meta_batch():
    with pytest.raises(ValueError, match=r"relabel_tasks must be between 0 and meta_batch \(16\), got 17"):
        make_config("mtbench/PointGoal-v0", "smoke", {"relabel_tasks": "17", "meta_batch": "16"})
    cfg = make_config("mtbench/HalfCheetahForwardBackward-v0", "smoke", {"relabel_tasks": "1"})
    with pytest.raises(ValueError, match=r"relabel_tasks=1 needs an id whose rewards can be relabelled; "
                                         r"mtbench/HalfCheetahForwardBackward-v0 cannot"):
        PEARL("mtbench/HalfCheetahForwardBackward-v0", cfg, seed=0)


def test_bf16_update_runs_and_stays_finite():
    cfg = small_cfg(precision="bf16")
    agent = PEARLAgent(4, 2, cfg, torch.Generator().manual_seed(0))
    stats = update(agent, Optimizers.create(agent, cfg), cfg, *make_batch(), torch.Generator().manual_seed(1))
    assert all(np.isfinite(float(v)) for v in stats.values())
    assert next(agent.parameters()).dtype == torch.float32


def test_collection_follows_oysters_protocol():
    cfg = make_config("mtbench/PointGoal-v0", "smoke")
    algo = PEARL("mtbench/PointGoal-v0", cfg, seed=0)
    try:
        algo.initial_collection()
        n = len(algo.train_tasks)
        assert all(algo.replay[i].size == cfg.num_initial_steps == algo.enc_replay[i].size for i in range(n))
        algo.collect_iteration()
        grown = [i for i in range(n) if algo.replay[i].size > cfg.num_initial_steps]
        assert 1 <= len(grown) <= cfg.num_tasks_sample
        for i in grown:  # the encoder buffer was cleared and holds only this iteration's prior-z data
            assert algo.enc_replay[i].size == cfg.num_steps_prior
            assert algo.replay[i].size == cfg.num_initial_steps + cfg.num_steps_prior + cfg.num_extra_rl_steps_posterior
    finally:
        algo.close()


@pytest.mark.parametrize("preset", ["paper", "fast", "demo"])
def test_every_id_gets_episodes_no_longer_than_its_own(preset):
    import mtbench
    for info in mtbench.list_envs():
        cfg = make_config(info.id, preset)
        assert cfg.max_path_length <= info.max_episode_steps, info.id
        assert cfg.num_steps_per_eval // cfg.max_path_length == 3, info.id  # oyster's 3 adaptation episodes


def oysters_take_step(agent, opt, cfg, batch, context, generator):
    """oyster's ``PEARLSoftActorCritic._take_step`` written out as it is there: a loop over tasks
    for the product of Gaussians, ``torch.distributions`` for the KL, one Adam per network group,
    the KL backward before the Q backward, and the policy through the full (not frozen) Q."""
    tasks, b, _ = batch["obs"].shape
    latent = cfg.latent_size
    params = agent.encoder.net(context.reshape(tasks * context.shape[1], -1))[0].reshape(tasks, -1, 2 * latent)
    mus, sigmas = params[..., :latent], torch.nn.functional.softplus(params[..., latent:])
    z_means, z_vars = [], []
    for mu, sigma in zip(torch.unbind(mus), torch.unbind(sigmas)):
        sigma = torch.clamp(sigma, min=1e-7)
        var = 1.0 / torch.sum(torch.reciprocal(sigma), dim=0)
        z_means.append(var * torch.sum(mu / sigma, dim=0))
        z_vars.append(var)
    z_means, z_vars = torch.stack(z_means), torch.stack(z_vars)
    z = z_means + torch.sqrt(z_vars) * torch.randn(z_means.shape, generator=generator)
    obs, actions, next_obs = (batch[k].reshape(tasks * b, -1) for k in ("obs", "actions", "next_obs"))
    task_z = torch.cat([row.repeat(b, 1) for row in z], dim=0)
    out = agent.policy.heads(torch.relu(agent.policy.trunk(torch.cat([obs, task_z.detach()], 1))))[0]
    act_dim = actions.shape[1]
    mean, log_std = out[:, :act_dim], out[:, act_dim:].clamp(-20, 2)
    std = log_std.exp()
    pre_tanh = mean + std * torch.randn(mean.shape, generator=generator)
    new_actions = torch.tanh(pre_tanh)
    log_pi = (torch.distributions.Normal(mean, std).log_prob(pre_tanh)
              - torch.log(1 - new_actions * new_actions + 1e-6)).sum(1, keepdim=True)
    q1, q2 = agent.qf(torch.cat([obs, actions, task_z], 1))
    v_pred = agent.vf(torch.cat([obs, task_z.detach()], 1))[0]
    with torch.no_grad():
        target_v = agent.target_vf(torch.cat([next_obs, task_z], 1))[0]
    opt["context"].zero_grad()
    prior = torch.distributions.Normal(torch.zeros(latent), torch.ones(latent))
    kl = torch.sum(torch.stack([torch.distributions.kl.kl_divergence(torch.distributions.Normal(m, torch.sqrt(v)), prior)
                                for m, v in zip(torch.unbind(z_means), torch.unbind(z_vars))]))
    (cfg.kl_lambda * kl).backward(retain_graph=True)
    opt["qf"].zero_grad()
    q_target = batch["rewards"].reshape(tasks * b, -1) * cfg.reward_scale \
        + (1.0 - batch["terminals"].reshape(tasks * b, -1)) * cfg.discount * target_v
    (torch.mean((q1 - q_target) ** 2) + torch.mean((q2 - q_target) ** 2)).backward()
    opt["qf"].step()
    opt["context"].step()
    q_new = agent.qf(torch.cat([obs, new_actions, task_z.detach()], 1))
    min_q_new = torch.min(q_new[0], q_new[1])
    opt["vf"].zero_grad()
    torch.nn.functional.mse_loss(v_pred, (min_q_new - log_pi).detach()).backward()
    opt["vf"].step()
    with torch.no_grad():
        for target, source in zip(agent.target_vf.parameters(), agent.vf.parameters()):
            target.copy_(target * (1 - cfg.soft_target_tau) + source * cfg.soft_target_tau)
    policy_loss = (log_pi - min_q_new).mean() + cfg.policy_mean_reg_weight * (mean ** 2).mean() \
        + cfg.policy_std_reg_weight * (log_std ** 2).mean()
    opt["policy"].zero_grad()
    policy_loss.backward()
    opt["policy"].step()


def test_update_equals_oysters_take_step():
    """The batched update (one tensor op per meta-batch, stacked twin Q, frozen Q for the policy
    loss) makes the same parameters as oyster's step, over several steps (so Adam's state too)."""
    # Regularisers weighted up from 1e-3 so that leaving one out would show.
    cfg = small_cfg(reward_scale=20.0, kl_lambda=0.1, policy_mean_reg_weight=0.1, policy_std_reg_weight=0.1)
    ours = PEARLAgent(4, 2, cfg, torch.Generator().manual_seed(0))
    # Away from the initialisation (whose output layers are near zero), so that every term of
    # every loss, the discounted target V included, moves the parameters.
    g = torch.Generator().manual_seed(1)
    with torch.no_grad():
        for p in ours.parameters():
            p.add_(0.3 * torch.randn(p.shape, generator=g))
    start = {k: v.clone() for k, v in ours.state_dict().items()}
    theirs = PEARLAgent(4, 2, cfg, torch.Generator().manual_seed(0))
    theirs.load_state_dict(start)
    our_opt = Optimizers.create(ours, cfg)
    their_opt = {"policy": torch.optim.Adam(theirs.policy.parameters(), lr=cfg.policy_lr),
                 "qf": torch.optim.Adam(theirs.qf.parameters(), lr=cfg.qf_lr),
                 "vf": torch.optim.Adam(theirs.vf.parameters(), lr=cfg.vf_lr),
                 "context": torch.optim.Adam(theirs.encoder.parameters(), lr=cfg.context_lr)}
    for step in range(4):
        batch, context = make_batch(seed=step)
        update(ours, our_opt, cfg, batch, context, torch.Generator().manual_seed(100 + step))
        oysters_take_step(theirs, their_opt, cfg, batch, context, torch.Generator().manual_seed(100 + step))
    for (name, a), b in zip(ours.state_dict().items(), theirs.state_dict().values()):
        torch.testing.assert_close(a, b, msg=name)
        assert not torch.equal(a, start[name]), name


def test_each_tasks_buffers_hold_only_that_tasks_transitions():
    """After collection over the vector env, every reward in task i's replay and encoder buffers
    is PointGoal's −‖p' − g_i‖ for task i's own goal (and not its neighbour's), and within an
    episode each transition starts where the previous one ended."""
    env_id = "mtbench/PointGoal-v0"
    cfg = make_config(env_id, "smoke")
    algo = PEARL(env_id, cfg, seed=3)
    try:
        algo.initial_collection()
        for _ in range(3):
            algo.collect_iteration()
        checked = 0
        for buffers in (algo.replay, algo.enc_replay):
            for i, task in enumerate(algo.train_tasks):
                b = buffers[i]
                if b.size == 0:
                    continue
                next_xy, rewards = b.data["next_obs"][:b.size, :2], b.data["rewards"][:b.size, 0]
                own = -np.linalg.norm(next_xy - np.array(task.params["goal"]), axis=1)
                other_goal = algo.train_tasks[(i + 1) % len(algo.train_tasks)].params["goal"]
                other = -np.linalg.norm(next_xy - np.array(other_goal), axis=1)
                np.testing.assert_allclose(rewards, own, atol=1e-5)
                assert np.abs(rewards - other).max() > 1e-3
                obs, next_obs = b.data["obs"][:b.size], b.data["next_obs"][:b.size]
                within = [t for t in range(b.size - 1) if (t + 1) % cfg.max_path_length]
                np.testing.assert_allclose(next_obs[within], obs[[t + 1 for t in within]])
                checked += 1
        assert checked > len(algo.train_tasks)
    finally:
        algo.close()


def test_long_is_fast_for_six_times_the_iterations():
    for env_id in ("mtbench/WheelDirGoal-v0", "mtbench/HalfCheetahForwardBackward-v0", "mtbench/MetaWorldReachPush-v0"):
        fast, long = asdict(make_config(env_id, "fast")), asdict(make_config(env_id, "long"))
        assert {k for k in fast if fast[k] != long[k]} == {"num_iterations"}
        assert long["num_iterations"] == 6 * fast["num_iterations"]


def test_a_sub_env_whose_physics_diverges_mid_collection_ends_its_episode_and_poisons_no_buffer():
    """Two divergences of one sub-env of the collecting vector env, both during collection: its qvel set to
    1e30 before a step (MuJoCo sees it and resets the state) and its state set to NaN after a step, as a blow-up
    in a step's last integration leaves it (MuJoCo's checks would only see it at the next step). Each shows as
    ``physics_diverged`` at the step it came, the run goes on, and every replay-buffer value is finite."""
    cfg = make_config("mtbench/WheelDir-v0", "smoke")
    algo = PEARL("mtbench/WheelDir-v0", cfg, 0)
    sub_env = algo.collect_vec.envs[1]
    simulate, steps, injected = sub_env._simulate, [0], []

    def diverging(action):
        steps[0] += 1
        if steps[0] % 15 == 5:
            sub_env.data.qvel[:] = 1e30
        diverged = simulate(action)
        if steps[0] % 15 == 10:
            sub_env.data.qpos[:] = np.nan
            sub_env.data.qvel[:] = np.nan
        injected.append(steps[0] % 15 in (5, 10))
        return diverged

    sub_env._simulate = diverging  # the vector env calls each sub-env's own _simulate
    diverged_steps = []
    step = algo.collect_vec.step

    def watched(actions):
        out = step(actions)
        if "physics_diverged" in out[4]:
            diverged_steps.append(bool(out[4]["_physics_diverged"][1]))
        return out

    algo.collect_vec.step = watched
    try:
        algo.iteration(0)  # the initial collection (another vector env), then this iteration's
    finally:
        algo.close()
    assert sum(injected) >= 4 and diverged_steps.count(True) == sum(injected), "every injected divergence shows"
    for buffers in (algo.replay, algo.enc_replay):
        for buffer in buffers.buffers:
            for name, values in buffer.data.items():
                assert np.isfinite(values[:buffer.size]).all(), f"non-finite {name} in a replay buffer"
