"""The structure studies' test-time noise (issue 9, :mod:`salnet.experiments.studies.common`):
which states are "safe", and that the spurious bad feature lands only there, checked pair by
pair against the MDP's features."""

from __future__ import annotations

import numpy as np
import pytest

import salnet
from salnet.experiments.studies import common as sb

pytest.importorskip("gymnasium")
from salnet.envs.gym import from_gymnasium


def _task(env_id, **kw):
    import gymnasium as gym

    task = from_gymnasium(gym.make(env_id, **kw), discount=0.95)
    return task, salnet.solve(task.mdp, task.reward).policy.cpu().numpy()


def _brute_safe(task, expert, rule):
    k = sb.bad_kind(task)
    f = task.mdp.features.cpu().numpy()
    ps, pa = task.mdp.pair_state.cpu().numpy(), task.mdp.pair_action.cpu().numpy()
    out = []
    for s in range(task.num_env_states):
        pairs = [
            i
            for i in range(len(ps))
            if ps[i] == s and (rule == "all_actions" or pa[i] == expert[s])
        ]
        if all(f[i, k] == 0 for i in pairs):
            out.append(s)
    return np.asarray(out)


@pytest.mark.parametrize(
    ("env_id", "kw", "rule"),
    [
        ("FrozenLake-v1", {"is_slippery": True}, "all_actions"),
        ("Taxi-v3", {}, "expert_action"),  # every Taxi state has an illegal pickup / dropoff
    ],
)
def test_safe_states_match_brute_force(env_id, kw, rule):
    task, expert = _task(env_id, **kw)
    safe, got_rule = sb.safe_states(task, expert)
    assert got_rule == rule
    np.testing.assert_array_equal(safe, _brute_safe(task, expert, rule))
    assert len(safe) > 0


def test_taxi_noise_lands_on_safe_states_only():
    task, expert = _task("Taxi-v3")
    safe, _ = sb.safe_states(task, expert)
    k = sb.bad_kind(task)
    clean = task.mdp.features.cpu().numpy()
    ps = task.mdp.pair_state.cpu().numpy()
    for p in (0.0, 0.5, 1.0):
        noised = sb.noised_features(task, p, np.random.default_rng(3), safe)
        diff = noised - clean
        assert np.all(np.delete(diff, k, axis=1) == 0)
        hit = np.unique(ps[diff[:, k] != 0])
        assert set(hit) <= set(safe) and len(hit) == round(p * len(safe))
        assert np.all((diff[:, k] >= 0) & (diff[:, k] <= 0.2))
        for s in hit:  # the same draw on every action of the state
            assert np.ptp(diff[ps == s, k]) < 1e-12
