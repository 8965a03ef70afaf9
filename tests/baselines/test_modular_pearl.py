"""Modular PEARL: graph networks, the product of categoricals, Sim-Anneal, structure recovery, the agent."""

import math

import numpy as np
import pytest
import torch

from baselines import modular_pearl
from baselines.modular_pearl import (AnnealStats, ModularPEARL, anneal_step, make_config,
                                     structure_type_mutual_information, temperature_for_rate,
                                     chance_mutual_information)
from baselines.networks import GraphEnsemble, product_of_categoricals, product_of_gaussians


def graph_net(nodes=2, types=2, k=2, seed=0):
    return GraphEnsemble(k, 5, 8, nodes, types, 2, 3, torch.Generator().manual_seed(seed))


def relabel(structures, perm, nodes):
    """The structures with node i renamed perm[i]: edge i -> j becomes perm[i] -> perm[j]."""
    out = torch.empty_like(structures)
    for i in range(nodes):
        for j in range(nodes):
            out[:, perm[i] * nodes + perm[j]] = structures[:, i * nodes + j]
    return out


def test_graph_net_output_depends_on_the_structure_up_to_node_relabelling():
    net = graph_net(nodes=3, types=2)
    x = torch.randn(1, 4, 5).expand(6, 4, 5)
    structures = torch.randint(2, (6, 9), generator=torch.Generator().manual_seed(1))
    structures[1] = 1 - structures[0]
    out = net(x, structures)
    assert out.shape == (2, 6, 4, 3)
    assert not torch.allclose(out[:, 0], out[:, 1])
    for perm in ([1, 0, 2], [2, 0, 1]):
        torch.testing.assert_close(net(x, relabel(structures, perm, 3)), out)


def test_graph_net_rows_of_a_group_share_its_structure_and_groups_are_independent():
    net = graph_net()
    x = torch.randn(3, 4, 5)
    structures = torch.tensor([[0, 1, 1, 0], [1, 1, 1, 1], [0, 0, 1, 0]])
    together = net(x, structures)
    for t in range(3):
        torch.testing.assert_close(net(x[t:t + 1], structures[t:t + 1])[:, 0], together[:, t])


def test_edge_type_weights_get_gradient_only_where_the_type_is_used():
    net = graph_net(nodes=2, types=3)
    structures = torch.tensor([[0, 2, 2, 0], [2, 0, 0, 0]])  # type 1 unused
    net(torch.randn(2, 4, 5), structures).sum().backward()
    grad = net.edge_weights.grad  # (layers, k, types, H, H)
    assert (grad[:, :, 1] == 0).all() and (net.edge_biases.grad[:, :, 1] == 0).all()
    assert (grad[:, :, 0].abs().sum(dim=(2, 3)) > 0).all() and (grad[:, :, 2].abs().sum(dim=(2, 3)) > 0).all()


def test_one_node_graph_net_is_a_four_layer_mlp_per_edge_type():
    net = graph_net(nodes=1, types=2, k=1)
    x = torch.randn(1, 4, 5)
    in_w, in_b, edge_w, edge_b, out_w, out_b = net.params()
    for e in (0, 1):
        h = torch.relu(x[0] @ in_w[0] + in_b[0])
        for layer in range(2):
            h = torch.relu(h @ edge_w[layer, 0, e] + edge_b[layer, 0, e])
        torch.testing.assert_close(net(x, torch.tensor([[e]]))[0, 0], h @ out_w[0] + out_b[0])


def test_graph_net_equals_message_passing_written_node_by_node():
    """The batched block-matrix layers compute the docstring's message passing: node j takes the
    ReLU of the mean over i of W_{e_ij} h_i + b_{e_ij}; mean pooling; the output layer."""
    nodes, types, k = 3, 2, 2
    net = graph_net(nodes=nodes, types=types, k=k)
    x = torch.randn(2, 4, 5)
    structures = torch.tensor([[0, 1, 1, 0, 0, 1, 1, 1, 0], [1, 1, 0, 0, 1, 0, 0, 0, 1]])
    in_w, in_b, edge_w, edge_b, out_w, out_b = net.params()
    out = net(x, structures)
    expected = torch.empty_like(out)
    for member in range(k):
        for t in range(2):
            h = [torch.relu(x[t] @ in_w[member] + in_b[member])] * nodes
            for layer in range(edge_w.shape[0]):
                h = [torch.relu(sum(h[i] @ edge_w[layer, member, structures[t, i * nodes + j]]
                                    + edge_b[layer, member, structures[t, i * nodes + j]]
                                    for i in range(nodes)) / nodes) for j in range(nodes)]
            expected[member, t] = sum(h) / nodes @ out_w[member] + out_b[member]
    torch.testing.assert_close(out, expected)
    # and the same gradients: each edge type's weights sum what every edge of that type passes back
    weights = torch.randn_like(out)
    for got, want in zip(torch.autograd.grad((out * weights).sum(), net.params()),
                         torch.autograd.grad((expected * weights).sum(), net.params())):
        torch.testing.assert_close(got, want)


def test_product_of_categoricals_equals_a_direct_computation():
    logits = torch.tensor([[[[0.0, 1.0, 2.0]], [[1.0, 0.0, -1.0]]]])  # 1 task, 2 transitions, 1 edge, 3 types
    p1, p2 = torch.softmax(logits[0, 0, 0], 0), torch.softmax(logits[0, 1, 0], 0)
    direct = p1 * p2 / (p1 * p2).sum()
    torch.testing.assert_close(product_of_categoricals(logits)[0, 0].exp(), direct)
    empty = product_of_categoricals(torch.zeros(1, 0, 4, 2))
    torch.testing.assert_close(empty.exp(), torch.full((1, 4, 2), 0.5))


def synthetic_loss(table):
    """A loss that is table[structure as a binary number] for every task."""
    def loss(structures, rows=None):
        weights = 2 ** torch.arange(structures.shape[-1] - 1, -1, -1)
        return table[(structures * weights).sum(-1)]
    return loss


def test_sim_anneal_accepts_worse_proposals_with_probability_exp_of_minus_delta_over_tau():
    tasks, delta, tau = 20000, 0.7, 0.5
    table = torch.tensor([0.0, delta])  # one edge: type 0 costs 0, type 1 costs delta
    current = torch.zeros(tasks, 1, dtype=torch.long)
    certain_one = torch.log(torch.tensor([[[1e-12, 1.0]]])).expand(tasks, 1, 2)
    gen = torch.Generator().manual_seed(0)
    new, increases, stats = anneal_step(synthetic_loss(table), current, certain_one, tau, gen)
    rate = new.float().mean().item()
    assert rate == pytest.approx(math.exp(-delta / tau), abs=0.01)
    assert stats.worse == tasks and stats.worse_accepted == int(new.sum()) and stats.improving == 0
    torch.testing.assert_close(increases, torch.full((tasks,), delta))
    # Improvements are always taken; at tau -> 0 nothing worse is.
    back, _, stats = anneal_step(synthetic_loss(table), torch.ones(tasks, 1, dtype=torch.long),
                                 torch.log(torch.tensor([[[1.0, 1e-12]]])).expand(tasks, 1, 2), 1e-9, gen)
    assert (back == 0).all() and stats.improving == tasks
    for tau in (1e-9, 0.0):
        frozen, _, stats = anneal_step(synthetic_loss(table), current, certain_one, tau, gen)
        assert (frozen == 0).all() and stats.worse_accepted == 0


def test_temperature_for_rate_inverts_the_acceptance_rate():
    increases = np.random.default_rng(0).exponential(2.0, 1000)
    for rate in (0.3, 0.01, 3e-4):
        tau = temperature_for_rate(rate, increases)
        assert np.mean(np.exp(-increases / tau)) == pytest.approx(rate, rel=1e-3)
    assert temperature_for_rate(0.3, np.zeros(0)) is None


def test_annealing_and_training_recover_each_tasks_structure():
    """Regression tasks of 3 kinds, each kind generated by a teacher under one structure: a student
    with random weights and random per-task structures, trained by gradient steps alternating with
    annealing steps (Algorithm 1's inner loop, with a uniform proposal), ends with one structure per
    kind, different between kinds."""
    gen = torch.Generator().manual_seed(0)
    types, per_type = 3, 8
    teacher = GraphEnsemble(1, 2, 16, 1, types, 2, 1, gen)
    with torch.no_grad():  # make the kinds' functions far apart (rlkit's output init is tiny)
        teacher.output.weights[0].uniform_(-1, 1, generator=gen)
        teacher.edge_weights.mul_(3.0)
    kinds = torch.arange(types).repeat_interleave(per_type)
    x = torch.randn(len(kinds), 32, 2, generator=gen)
    with torch.no_grad():
        y = teacher(x, kinds[:, None])[0]
    student = GraphEnsemble(1, 2, 16, 1, types, 2, 1, gen)
    opt = torch.optim.Adam(student.parameters(), lr=3e-3)
    structures = torch.randint(types, (len(kinds), 1), generator=gen)
    uniform = torch.full((len(kinds), 1, types), -math.log(types))

    def loss(candidates, rows):
        s, t, _ = candidates.shape
        with torch.no_grad():
            pred = student(x[rows].repeat(s, 1, 1), candidates.reshape(s * t, 1))[0]
        return ((pred - y[rows].repeat(s, 1, 1)) ** 2).mean(dim=(1, 2)).reshape(s, t)

    steps = 1200  # recovered from 10 of 10 seeds with this schedule (8 of 10 with 600 steps from 0.05)
    for step in range(steps):
        tau = 0.2 * (1e-4 / 0.2) ** (step / steps)
        structures, _, _ = anneal_step(loss, structures, uniform, tau, gen)
        opt.zero_grad()
        ((student(x, structures)[0] - y) ** 2).mean().backward()
        opt.step()
    found = [set(structures[kinds == k, 0].tolist()) for k in range(types)]
    assert all(len(f) == 1 for f in found), found
    assert len(set().union(*found)) == types, found


def test_mutual_information_between_types_and_structures():
    types = ["dir", "dir", "goal", "goal"]
    assert structure_type_mutual_information(types, np.array([[0, 1], [0, 1], [1, 1], [1, 1]])) == \
        pytest.approx(math.log(2))
    assert structure_type_mutual_information(types, np.array([[0], [1], [0], [1]])) == pytest.approx(0.0)


def test_chance_mutual_information_is_the_estimators_reading_without_any_dependence():
    types = ["dir", "goal"] * 75
    rng = np.random.default_rng(0)
    independent = rng.integers(2, size=(150, 4))  # 16 structures, unrelated to the types
    chance = chance_mutual_information(types, independent)
    # The plug-in bias for independent variables: about (16 - 1)(2 - 1) / (2 * 150) = 0.05 nats.
    assert 0.02 < chance < 0.09
    assert chance_mutual_information(types, independent, seed=1) != chance
    separated = np.array([[0, 0, 0, 0] if t == "dir" else [1, 1, 1, 1] for t in types])
    assert structure_type_mutual_information(types, separated) == pytest.approx(math.log(2))
    assert chance_mutual_information(types, separated) < 0.02


def test_config_family_defaults_and_errors():
    assert make_config("mtbench/WheelDirGoal-v0").num_nodes == 2
    ant = make_config("mtbench/AntForwardBackward-v0", "fast", {"latent": "false"})
    assert ant.num_nodes == 1 and ant.num_edge_types == 2 and ant.latent is False and ant.meta_batch == 8
    with pytest.raises(ValueError, match="accept_rate_end"):
        make_config("mtbench/WheelDirGoal-v0", "fast", {"accept_rate_end": "0.5", "accept_rate_start": "0.3"})
    with pytest.raises(ValueError, match="num_edge_types must be at least 2"):
        make_config("mtbench/WheelDirGoal-v0", "fast", {"num_edge_types": "1"})
    with pytest.raises(ValueError, match="unknown config field 'num_node'"):
        make_config("mtbench/WheelDirGoal-v0", "fast", {"num_node": "2"})
    with pytest.raises(ValueError, match="encoder_gradient is PEARL's .* got 'supervision'"):
        make_config("mtbench/WheelDirGoal-v0", "fast", {"encoder_gradient": "supervision"})


def test_its_z_encoder_takes_pearls_precision_weighted_mean():
    cfg = make_config("mtbench/WheelDirGoal-v0", "smoke", {"use_information_bottleneck": "false",
                                                         "mean_without_bottleneck": "precision"})
    agent = modular_pearl.ModularPEARLAgent(4, 2, cfg, torch.Generator().manual_seed(0))
    context = torch.randn(3, 8, agent.encoder.net.weights[0].shape[1])
    mu, var = agent.encode(context)
    torch.testing.assert_close(mu, product_of_gaussians(*agent.encoder(context))[0])
    assert torch.all(var == 0)


@pytest.mark.parametrize("latent", [True, False])
def test_agent_trains_anneals_and_reports_its_diagnostics(latent):
    cfg = make_config("mtbench/WheelDirGoal-v0", "smoke", {"latent": str(latent), "num_train_steps_per_itr": "6"})
    algo = ModularPEARL("mtbench/WheelDirGoal-v0", cfg, seed=0)
    try:
        stats = algo.iteration(0)
        assert stats["anneal_target_rate"] == pytest.approx(0.3)
        assert 0.0 <= stats["anneal_structures_changed"] <= 1.0 and stats["anneal_structure_type_mi"] >= 0.0
        assert 0.0 < stats["anneal_proposal_entropy"] <= 4 * math.log(2) + 1e-6
        assert len(algo.increases) > 0 and math.isfinite(stats["anneal_temperature"])
        assert ("loss_kl" in stats) == latent
        records = algo.evaluate(0)
        assert all(len(r["structure"][0]) == 4 and set(r["structure"][0]) <= {0, 1} for r in records)
        # Codes carry z and the structure; the agent acts with both.
        codes = algo.prior_codes(3)
        assert codes.shape == (3, (5 if latent else 0) + 4)
        assert algo.act(np.zeros((3, 10)), codes, deterministic=True).shape == (3, 2)
    finally:
        algo.close()


def test_anneal_stats_add_up():
    a = AnnealStats(3, 1, 2, 1)
    a.add(AnnealStats(1, 1, 0, 0))
    assert (a.proposals, a.improving, a.worse, a.worse_accepted) == (4, 2, 2, 1)
    assert modular_pearl.geometric(0.3, 3e-4, 4) == pytest.approx([0.3, 0.03, 0.003, 3e-4])
