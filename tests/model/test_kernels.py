"""Kernel formulas against direct element-wise computation, and the primal/dual equivalence."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from salnet.model.kernels import (
    KernelReward,
    LinearReward,
    hamming_kernel,
    linear_kernel,
    quadratic_kernel,
    rbf_kernel,
    unique_rows,
)


def test_kernel_formulas(rng):
    x, y = rng.normal(size=(4, 3)), rng.normal(size=(5, 3))
    X, Y = torch.tensor(x), torch.tensor(y)
    for i in range(4):
        for j in range(5):
            assert float(linear_kernel(X, Y)[i, j]) == pytest.approx(x[i] @ y[j])
            assert float(quadratic_kernel(X, Y, c=2.0)[i, j]) == pytest.approx(
                (x[i] @ y[j] + 2) ** 2
            )
            assert float(rbf_kernel(X, Y, sigma=0.7)[i, j]) == pytest.approx(
                np.exp(-np.sum((x[i] - y[j]) ** 2) / (2 * 0.49))
            )
    b1, b2 = rng.integers(0, 2, size=(6, 30)), rng.integers(0, 2, size=(7, 30))
    H = hamming_kernel(torch.tensor(b1, dtype=torch.float64), torch.tensor(b2, dtype=torch.float64))
    for i in range(6):
        for j in range(7):
            assert float(H[i, j]) == 30 - np.sum(b1[i] != b2[j])


def test_kernel_errors():
    with pytest.raises(ValueError, match="same K"):
        linear_kernel(torch.zeros(2, 3), torch.zeros(2, 4))
    with pytest.raises(ValueError, match="sigma"):
        rbf_kernel(torch.zeros(2, 3), torch.zeros(2, 3), sigma=0)
    with pytest.raises(ValueError, match="unknown kernel"):
        KernelReward(torch.zeros(2, 3), "cosine")
    with pytest.raises(ValueError, match="non-empty"):
        KernelReward(torch.zeros(0, 3))
    with pytest.raises(ValueError, match="binary"):
        hamming_kernel(torch.tensor([[2.0, 0.0]]), torch.tensor([[1.0, 0.0]]))
    with pytest.raises(ValueError, match="kernel_params"):
        KernelReward(torch.zeros(2, 3), "rbf", {"sgima": 1.0})
    with pytest.raises(ValueError, match=r"features: expected shape \(N, 3\)"):
        LinearReward(3)(torch.zeros(4, 2))


def test_linear_representer_equals_primal(rng):
    support = torch.tensor(rng.normal(size=(6, 3)))
    model = KernelReward(support, "linear")
    with torch.no_grad():
        model.weights.copy_(torch.tensor(rng.normal(size=6)))
    x = torch.tensor(rng.normal(size=(10, 3)))
    primal = LinearReward(3, init=model.theta.detach())
    torch.testing.assert_close(model(x), primal(x))
    assert float(model.squared_norm().detach()) == pytest.approx(
        float(primal.squared_norm().detach())
    )


def test_fixed_coordinates_and_unique_rows():
    m = LinearReward(2, init=torch.tensor([5.0, -2.0]), fixed={0: 1.0})
    assert m.theta.tolist() == [1.0, -2.0]
    assert float(m.squared_norm().detach()) == pytest.approx(4.0)
    with pytest.raises(ValueError, match="fixed: index 3"):
        LinearReward(2, fixed={3: 1.0})
    u = unique_rows(torch.tensor([[1.0, 0], [0, 1], [1, 0]]))
    assert u.shape == (2, 2)


def test_feature_block_reward_gates_each_block(rng):
    from salnet.model.kernels import FeatureBlockReward

    # columns: [gate1, a, b, gate2, c0, c1, c2]
    x = torch.tensor(rng.normal(size=(8, 7)))
    x[:, 0] = torch.tensor([1, 1, 0, 0, 1, 0, 0, 0.0])
    x[:, 3] = torch.tensor([0, 0, 1, 1, 0, 1, 0, 0.0])
    x[:, 4:] = (x[:, 4:] > 0).double()
    quad = KernelReward(x[:2, 1:3], "quadratic")
    ham = KernelReward(x[2:4, 4:7], "hamming")
    with torch.no_grad():
        quad.weights.copy_(torch.tensor([0.5, -1.0]))
        ham.weights.copy_(torch.tensor([2.0, 0.3]))
    model = FeatureBlockReward([(quad, [1, 2], 0), (ham, [4, 5, 6], 3)])
    expected = x[:, 0] * quad(x[:, 1:3]) + x[:, 3] * ham(x[:, 4:7])
    torch.testing.assert_close(model(x), expected)
    out = model(x).detach()
    assert float(out[6]) == 0.0 and float(out[7]) == 0.0  # both gates off
    assert float(model.squared_norm().detach()) == pytest.approx(
        float(quad.squared_norm().detach() + ham.squared_norm().detach())
    )
