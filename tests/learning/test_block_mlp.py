"""salnet.model.nets.BlockMLPReward: one MLP per gated feature block (the grasp MDP's stage
structure with MLP rewards), and the grasp trainer's ``reward="mlp"``."""

from __future__ import annotations

import pytest
import torch

from salnet.model.nets import BlockMLPReward, MLPReward


def test_each_block_sees_its_columns_and_is_switched_by_its_gate():
    net = BlockMLPReward([([1, 2], 0), ([4, 5], 3), ([6], None)], hidden=3, seed=2)
    x = torch.randn(7, 7, dtype=torch.float64, generator=torch.Generator().manual_seed(0))
    x[:, 0] = torch.tensor([1.0, 0, 1, 0, 1, 0, 1], dtype=torch.float64)
    x[:, 3] = torch.tensor([0.0, 1, 1, 0, 0, 1, 0], dtype=torch.float64)
    f = [net.mlps[j] for j in range(3)]
    expected = x[:, 0] * f[0](x[:, [1, 2]]) + x[:, 3] * f[1](x[:, [4, 5]]) + f[2](x[:, [6]])
    assert torch.equal(net(x), expected)
    # block j is MLPReward seeded seed + j: reproducible without the global RNG
    ref = MLPReward(2, hidden=3, seed=3)
    assert all(torch.equal(a, b) for a, b in zip(ref.parameters(), f[1].parameters(), strict=True))
    assert net.hparams == {
        "blocks": [[[1, 2], 0], [[4, 5], 3], [[6], None]],
        "hidden": [3],
        "activation": "tanh",
        "seed": 2,
    }
    assert BlockMLPReward(**net.hparams)(x).equal(net(x))  # the checkpoint's arguments rebuild it


@pytest.mark.parametrize(
    ("blocks", "match"),
    [
        ([], "blocks: expected at least one"),
        ([([], 0)], r"blocks\[0\]: expected non-empty non-negative"),
        ([([1], -1)], r"blocks\[0\]: expected non-empty non-negative"),
        ([5], r"blocks\[0\]: expected a \(cols, gate\) pair"),
    ],
)
def test_bad_blocks_are_refused(blocks, match):
    with pytest.raises(ValueError, match=match):
        BlockMLPReward(blocks)


def test_too_few_columns_is_refused():
    net = BlockMLPReward([([1, 2], 0)])
    with pytest.raises(ValueError, match=r"features: expected shape \(N, >= 3\)"):
        net(torch.zeros(4, 2, dtype=torch.float64))


def test_stage_mlp_reward_uses_the_kernel_rewards_columns_and_gates():
    from salnet.envs.grasp.mdp import BITS, EIG, GATE1, GATE2
    from salnet.experiments.grasp.train import stage_mlp_reward

    net = stage_mlp_reward(hidden=4, seed=1)
    assert net.cols == [EIG, BITS] and net.gates == [GATE1, GATE2]
    assert stage_mlp_reward(r2=False).cols == [EIG]


def test_the_grasp_trainer_refuses_an_unknown_reward_by_name():
    from salnet.experiments.grasp.train import train_grasp_method

    with pytest.raises(ValueError, match=r"reward: expected one of \('kernel', 'mlp'\), got 'net'"):
        train_grasp_method("sal", None, [], reward="net")  # type: ignore[arg-type]
