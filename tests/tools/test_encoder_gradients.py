"""reports/yardstick/probes/encoder_gradients.py: its loss terms are the ones PEARL's update trains the encoder with."""

import importlib.util
from pathlib import Path

import pytest
import torch

from baselines import pearl

_PATH = Path(__file__).parents[2] / "reports" / "yardstick" / "probes" / "encoder_gradients.py"
_spec = importlib.util.spec_from_file_location("encoder_gradients", _PATH)
encoder_gradients = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(encoder_gradients)


def test_terms_are_the_losses_of_pearls_own_update():
    env_id = "mtbench/WheelGoal-v0"
    cfg = pearl.make_config(env_id, "smoke", {"precision": "fp32", "task_supervision_weight": "10"})
    algo = pearl.PEARL(env_id, cfg, seed=0)
    try:
        algo.iteration(0)  # fills the buffers
        indices = [0, 1]
        inputs = algo.step_inputs(indices)
        state = algo.torch_gen.get_state()
        terms = encoder_gradients.terms(algo, inputs)
        with torch.no_grad():  # the supervision by hand: the read-out of the posterior mean against the features
            rows = pearl.encoder_input({k: torch.as_tensor(v) for k, v in inputs["context"].items()}, False)
            mu, _ = algo.agent.encode(rows)
            error = algo.agent.task_head(mu) - torch.as_tensor(inputs["task_features"], dtype=torch.float32)
            supervision = cfg.task_supervision_weight * (error ** 2).sum(dim=1).mean().item()
        algo.torch_gen.set_state(state)  # the update samples the same z
        stats = algo.train_step(indices, algo.to_device(inputs))
    finally:
        algo.close()
    values = {name: term.item() for name, term in terms.items()}
    assert values["bellman"] == pytest.approx(stats["loss_qf"].item(), rel=1e-5)
    assert values["kl_lambda × KL"] == pytest.approx(cfg.kl_lambda * stats["loss_kl"].item(), rel=1e-5)
    assert values["weight × supervision"] == pytest.approx(supervision, rel=1e-5)
    assert supervision > 0


def test_with_a_belief_encoder_the_bellman_term_does_not_reach_the_encoder():
    env_id = "mtbench/WheelGoal-v0"
    cfg = pearl.make_config(env_id, "smoke", {"precision": "fp32", "task_supervision_weight": "10",
                                              "encoder_gradient": "supervision"})
    algo = pearl.PEARL(env_id, cfg, seed=0)
    try:
        algo.iteration(0)
        terms = encoder_gradients.terms(algo, algo.step_inputs([0, 1]))
    finally:
        algo.close()
    params = list(algo.agent.encoder.parameters())
    bellman = torch.autograd.grad(terms["bellman"], params, retain_graph=True, allow_unused=True)
    supervision = torch.autograd.grad(terms["weight × supervision"], params, allow_unused=True)
    assert all(g is None for g in bellman)
    assert any(g is not None and g.abs().sum() > 0 for g in supervision)
