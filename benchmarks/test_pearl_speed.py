"""PEARL gradient steps per second at the paper preset's sizes, against oyster's way of computing them.

Sizes: HalfCheetah-Vel (obs 20, act 6), meta_batch 16, batch 256, embedding batch 100, 300-wide
networks, synthetic buffers. The reference is oyster's ``_take_step`` computed as oyster computes
it (separate Q1 and Q2 ``nn.Linear`` MLPs, per-task loops for the product of Gaussians and the
KL, the KL and Bellman backwards separately with ``retain_graph``, min Q of the new actions with
weight gradients, separate V and policy backwards), timed in the same run, so the ratio holds on
any machine. Run: ``make bench``.
"""

import copy
import time

import pytest
import torch
import torch.nn.functional as F
from torch import nn
from torch.utils.flop_counter import FlopCounterMode

from baselines.pearl import Optimizers, PEARLAgent, PEARLConfig, make_config, update
from benchmarks.speed import interleaved_rates

OBS, ACT, T, B, E, L = 20, 6, 16, 256, 100, 5


class OysterMlp(nn.Module):
    def __init__(self, n_in, n_out, hidden=300):
        super().__init__()
        self.fcs = nn.ModuleList([nn.Linear(n_in, hidden), nn.Linear(hidden, hidden), nn.Linear(hidden, hidden)])
        self.last = nn.Linear(hidden, n_out)

    def forward(self, *inputs):
        h = torch.cat(inputs, dim=1)
        for fc in self.fcs:
            h = F.relu(fc(h))
        return self.last(h)


class OysterStep:
    """oyster's PEARLSoftActorCritic._take_step, op for op (no logging)."""

    def __init__(self):
        self.encoder = OysterMlp(OBS + ACT + 1, 2 * L, 200)
        self.policy = OysterMlp(OBS + L, 2 * ACT)
        self.qf1, self.qf2 = OysterMlp(OBS + ACT + L, 1), OysterMlp(OBS + ACT + L, 1)
        self.vf = OysterMlp(OBS + L, 1)
        self.target_vf = copy.deepcopy(self.vf)
        opt = lambda m: torch.optim.Adam(m.parameters(), lr=3e-4)  # noqa: E731
        self.opts = [opt(m) for m in (self.encoder, self.policy, self.qf1, self.qf2, self.vf)]

    def __call__(self, obs, actions, rewards, next_obs, terms, context):
        enc_opt, pol_opt, q1_opt, q2_opt, v_opt = self.opts
        params = self.encoder(context.view(T * E, -1)).view(T, E, -1)
        mu, var = params[..., :L], F.softplus(params[..., L:])
        z_params = []
        for m, s in zip(torch.unbind(mu), torch.unbind(var)):
            s = torch.clamp(s, min=1e-7)
            s_post = 1.0 / torch.sum(torch.reciprocal(s), dim=0)
            z_params.append((s_post * torch.sum(m / s, dim=0), s_post))
        z_means = torch.stack([p[0] for p in z_params])
        z_vars = torch.stack([p[1] for p in z_params])
        z = torch.stack([torch.distributions.Normal(m, s.sqrt()).rsample() for m, s in zip(z_means, z_vars)])
        task_z = torch.cat([zz.repeat(B, 1) for zz in z], dim=0)
        o, a, no = obs.view(T * B, -1), actions.view(T * B, -1), next_obs.view(T * B, -1)
        out = self.policy(o, task_z.detach())
        mean, log_std = out[:, :ACT], out[:, ACT:].clamp(-20, 2)
        normal = torch.distributions.Normal(mean, log_std.exp())
        pre = normal.rsample()
        new_a = torch.tanh(pre)
        log_pi = (normal.log_prob(pre) - torch.log(1 - new_a ** 2 + 1e-6)).sum(1, keepdim=True)
        q1, q2 = self.qf1(o, a, task_z), self.qf2(o, a, task_z)
        v_pred = self.vf(o, task_z.detach())
        with torch.no_grad():
            target_v = self.target_vf(no, task_z)
        enc_opt.zero_grad()
        prior = torch.distributions.Normal(torch.zeros(L), torch.ones(L))
        kl = torch.sum(torch.stack([torch.distributions.kl.kl_divergence(torch.distributions.Normal(m, s.sqrt()), prior)
                                    for m, s in zip(torch.unbind(z_means), torch.unbind(z_vars))]))
        (0.1 * kl).backward(retain_graph=True)
        q1_opt.zero_grad()
        q2_opt.zero_grad()
        q_target = rewards.view(T * B, -1) * 5.0 + (1.0 - terms.view(T * B, -1)) * 0.99 * target_v
        (torch.mean((q1 - q_target) ** 2) + torch.mean((q2 - q_target) ** 2)).backward()
        q1_opt.step()
        q2_opt.step()
        enc_opt.step()
        min_q = torch.min(self.qf1(o, new_a, task_z.detach()), self.qf2(o, new_a, task_z.detach()))
        v_loss = F.mse_loss(v_pred, (min_q - log_pi).detach())
        v_opt.zero_grad()
        v_loss.backward()
        v_opt.step()
        with torch.no_grad():
            for tp, p in zip(self.target_vf.parameters(), self.vf.parameters()):
                tp.mul_(1 - 0.005).add_(0.005 * p)
        p_loss = (log_pi - min_q).mean() + 1e-3 * (mean ** 2).mean() + 1e-3 * (log_std ** 2).mean()
        pol_opt.zero_grad()
        p_loss.backward()
        pol_opt.step()


def synthetic():
    g = torch.Generator().manual_seed(0)
    return (torch.randn(T, B, OBS, generator=g), torch.rand(T, B, ACT, generator=g) * 2 - 1,
            torch.randn(T, B, 1, generator=g), torch.randn(T, B, OBS, generator=g), torch.zeros(T, B, 1),
            torch.randn(T, E, OBS + ACT + 1, generator=g))


def paper_update(precision: str):
    """One mtbench PEARL update at the paper preset's sizes on the synthetic buffers, as a call."""
    obs, actions, rewards, next_obs, terms, context = synthetic()
    cfg = PEARLConfig(precision=precision, embedding_batch_size=E, embedding_mini_batch_size=E)
    gen = torch.Generator().manual_seed(0)
    agent = PEARLAgent(OBS, ACT, cfg, gen)
    opt = Optimizers.create(agent, cfg)
    batch = {"obs": obs, "actions": actions, "rewards": rewards, "next_obs": next_obs, "terminals": terms}
    return lambda: update(agent, opt, cfg, batch, context, gen)


def _has_fast_bf16() -> bool:
    try:
        flags = open("/proc/cpuinfo").read()
    except OSError:
        return False
    return "amx_bf16" in flags or "avx512_bf16" in flags


@pytest.mark.parametrize("precision", ["fp32", "bf16"])
def test_update_steps_per_second_vs_oyster(benchmark, precision):
    if precision == "bf16" and not _has_fast_bf16():
        pytest.skip("this CPU has neither AMX nor AVX-512 BF16: bfloat16 matmul is emulated and far slower than fp32")
    torch.set_num_threads(2)
    obs, actions, rewards, next_obs, terms, context = synthetic()
    step = paper_update(precision)
    reference = OysterStep()

    def ours(n):
        for _ in range(n):
            step()

    def oyster(n):
        for _ in range(n):
            reference(obs, actions, rewards, next_obs, terms, context)

    ours_rate, oyster_rate = interleaved_rates(ours, oyster, steps=10, rounds=5)
    ratio = ours_rate / oyster_rate
    target = 2.0 if precision == "fp32" else 4.0
    # The matmul bound: if every matmul of our step ran at the rate of the step's largest matmul
    # (4096 x 300 x 300, timed in a tight loop) and nothing else took any time.
    ours_flops, oyster_flops = step_flops(lambda: ours(1)), step_flops(lambda: oyster(1))
    ceiling = matmul_rate(torch.bfloat16 if precision == "bf16" else torch.float32) / ours_flops / oyster_rate
    benchmark.extra_info.update(steps_per_s=round(ours_rate, 2), oyster_steps_per_s=round(oyster_rate, 2),
                                ratio=round(ratio, 3), target=target, gflop_per_step=round(ours_flops / 1e9, 2),
                                oyster_gflop_per_step=round(oyster_flops / 1e9, 2), matmul_bound_ratio=round(ceiling, 2))
    benchmark.pedantic(ours, args=(2,), rounds=1, iterations=1)
    print(f"\nPEARL update {precision}: {ours_rate:.2f} steps/s, oyster-style {oyster_rate:.2f} steps/s, "
          f"ratio {ratio:.2f} (target {target}); {ours_flops / 1e9:.1f} against {oyster_flops / 1e9:.1f} GFLOP a step, "
          f"matmul bound on the ratio {ceiling:.2f}")


def step_flops(step) -> float:
    """Floating-point operations of one call of ``step``, as torch's FLOP counter counts them (matmuls)."""
    with FlopCounterMode(display=False) as counter:
        step()
    return float(counter.get_total_flops())


def matmul_rate(dtype: torch.dtype, n: int = 30) -> float:
    """FLOP/s of a (4096 x 300) @ (300 x 300) matmul in a tight loop: about the best these sizes get."""
    x, w = torch.randn(4096, 300, dtype=dtype), torch.randn(300, 300, dtype=dtype)
    for _ in range(3):
        x @ w
    start = time.perf_counter()
    for _ in range(n):
        x @ w
    return n * 2 * 4096 * 300 * 300 / (time.perf_counter() - start)


def test_fast_preset_update_bf16_vs_fp32(benchmark):
    """At the ``fast`` preset's sizes (WheelDir: 128-wide networks, meta-batch 8, one thread), bf16 against fp32."""
    if not _has_fast_bf16():
        pytest.skip("this CPU has neither AMX nor AVX-512 BF16: bfloat16 matmul is emulated and far slower than fp32")
    torch.set_num_threads(1)
    obs_dim, act_dim = 29, 2  # mtbench/WheelDir-v0
    cfgs = {p: make_config("mtbench/WheelDir-v0", "fast", {"precision": p}) for p in ("bf16", "fp32")}
    c = cfgs["fp32"]
    g = torch.Generator().manual_seed(0)
    t, b = c.meta_batch, c.batch_size
    batch = {"obs": torch.randn(t, b, obs_dim, generator=g), "actions": torch.rand(t, b, act_dim, generator=g) * 2 - 1,
             "rewards": torch.randn(t, b, 1, generator=g), "next_obs": torch.randn(t, b, obs_dim, generator=g),
             "terminals": torch.zeros(t, b, 1)}
    context = torch.randn(t, c.embedding_batch_size, obs_dim + act_dim + 1, generator=g)
    steps = {}
    for precision, cfg in cfgs.items():
        agent = PEARLAgent(obs_dim, act_dim, cfg, torch.Generator().manual_seed(0))
        opt = Optimizers.create(agent, cfg)
        steps[precision] = lambda n, agent=agent, opt=opt, cfg=cfg: [update(agent, opt, cfg, batch, context, g)
                                                                      for _ in range(n)]
    bf16_rate, fp32_rate = interleaved_rates(steps["bf16"], steps["fp32"], steps=50, rounds=5)
    benchmark.extra_info.update(bf16_steps_per_s=round(bf16_rate, 1), fp32_steps_per_s=round(fp32_rate, 1),
                                ratio=round(bf16_rate / fp32_rate, 3))
    benchmark.pedantic(steps["bf16"], args=(5,), rounds=1, iterations=1)
    print(f"\nfast preset update: bf16 {bf16_rate:.1f} steps/s, fp32 {fp32_rate:.1f} steps/s, "
          f"ratio {bf16_rate / fp32_rate:.2f}")


def _median_ms(fn, n: int = 30, rounds: int = 5) -> float:
    fn()
    times = []
    for _ in range(rounds):
        start = time.perf_counter()
        for _ in range(n):
            fn()
        times.append((time.perf_counter() - start) / n * 1e3)
    return sorted(times)[rounds // 2]


@pytest.mark.parametrize("precision", ["fp32", "bf16"])
def test_where_an_update_goes(benchmark, precision):
    """What the paper-size update spends its time on, against the cost of its biggest matmul.

    Prints the share of the step's operator time in matmul kernels (torch.profiler self time of
    bmm/baddbmm/mm/addmm; a baddbmm's bias broadcast counts as not matmul), the step in units of
    one 4096 x 300 x 300 matmul against its FLOPs in those units, and the cost of two memory-bound
    kernels in the same units: the Q heads' 300 -> 1 output layer and a ReLU over a Q layer's
    activations. Ratios measured in one run; nothing is asserted.
    """
    if precision == "bf16" and not _has_fast_bf16():
        pytest.skip("this CPU has neither AMX nor AVX-512 BF16: bfloat16 matmul is emulated and far slower than fp32")
    from torch.profiler import ProfilerActivity, profile

    torch.set_num_threads(2)
    dtype = torch.bfloat16 if precision == "bf16" else torch.float32
    step = paper_update(precision)
    x, w = torch.randn(4096, 300, dtype=dtype), torch.randn(300, 300, dtype=dtype)
    h, w_out, b_out = torch.randn(2, 4096, 300, dtype=dtype), torch.randn(2, 300, 1, dtype=dtype), torch.zeros(2, 1, 1, dtype=dtype)
    big = _median_ms(lambda: x @ w)
    step_ms = _median_ms(step, n=5)
    out_layer = _median_ms(lambda: torch.baddbmm(b_out, h, w_out))
    relu = _median_ms(lambda: h.relu_())
    with profile(activities=[ProfilerActivity.CPU]) as prof:
        for _ in range(3):
            step()
    events = prof.key_averages()
    total = sum(e.self_cpu_time_total for e in events)
    matmul = sum(e.self_cpu_time_total for e in events if e.key in ("aten::bmm", "aten::baddbmm", "aten::mm", "aten::addmm"))
    flops = step_flops(step) / (2 * 4096 * 300 * 300)
    figures = dict(matmul_share=round(matmul / total, 3), step_in_big_matmuls=round(step_ms / big, 1),
                   flops_in_big_matmuls=round(flops, 1), output_layer_in_big_matmuls=round(out_layer / big, 2),
                   relu_in_big_matmuls=round(relu / big, 2))
    benchmark.extra_info.update(figures)
    benchmark.pedantic(step, rounds=1, iterations=1)
    print(f"\nPEARL update {precision}: {100 * matmul / total:.0f}% of operator time in matmul kernels; a step costs "
          f"{step_ms / big:.1f} big (4096x300x300) matmuls and does the FLOPs of {flops:.1f}; a 300->1 output layer "
          f"(2 heads) costs {out_layer / big:.2f} of one, a ReLU over (2, 4096, 300) {relu / big:.2f}")
