"""CUDA agrees with the CPU (skipped where no GPU is present)."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from tabular import random_tabular

from salnet import PolicyNeighbourhood, StructuredMDP
from salnet.evaluation import exact_expected_return, simulate
from salnet.learning import Demonstration, learn
from salnet.planning import make_planner

cuda = pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device")


@cuda
@pytest.mark.parametrize("policy_set", ["one_state", "all", "sampled"])
def test_likelihood_on_cuda_matches_cpu(rng, policy_set):
    T, phi, edges, mu0 = random_tabular(rng, 5, 3, 2)
    cpu = StructuredMDP(T, phi, edges, mu0, 0.9)
    gpu = cpu.to("cuda")
    pi = rng.integers(0, 3, size=5)
    r = torch.tensor(rng.normal(size=cpu.num_pairs))
    w = torch.tensor(rng.normal(size=cpu.num_edges))
    a = PolicyNeighbourhood(cpu, pi, policy_set)(r, w)
    b = PolicyNeighbourhood(gpu, pi, policy_set)(r.cuda(), w.cuda())
    assert float(b) == pytest.approx(float(a), abs=1e-9)


@cuda
def test_learn_plan_and_simulate_on_cuda(rng):
    T, phi, edges, mu0 = random_tabular(rng, 6, 3, 2)
    cpu = StructuredMDP(T, phi, edges, mu0, 0.9)
    gpu = cpu.to("cuda")
    pi = rng.integers(0, 3, size=6)
    m_cpu = learn(cpu, Demonstration.full(cpu, pi), l2=0.1)
    m_gpu = learn(gpu, Demonstration.full(gpu, pi), l2=0.1)
    np.testing.assert_allclose(m_gpu.theta.cpu().numpy(), m_cpu.theta.numpy(), atol=1e-6)
    planner = make_planner("alpha_expansion")
    plan = planner.plan(
        gpu, m_gpu.reward_of(gpu).detach(), m_gpu.edge_weights_of(gpu).detach().clamp(min=0), 5
    )
    reward = gpu.features @ torch.tensor([1.0, -1.0], device="cuda", dtype=torch.float64)
    mc = simulate(
        gpu,
        plan.policy,
        reward,
        num_trials=20000,
        generator=torch.Generator(device="cuda").manual_seed(0),
        device="cuda",
    )
    exact = exact_expected_return(gpu, plan.policy, reward)
    assert abs(mc.mean - exact) < 4 * mc.stderr + 1e-9
