"""Tests for salnet.envs.noise: the gridworld noise is add_noise's draw; the generic model's
modes, pools and refusals; settings round-trip."""

from __future__ import annotations

import numpy as np
import pytest

from salnet.envs import gridworld as gw
from salnet.envs.noise import FeatureNoise, GridworldNoise, noise_from_settings


@pytest.fixture(scope="module")
def train():
    layout = gw.load_shipped_map("train")
    return layout, gw.make_gridworld_mdp(layout)


@pytest.mark.parametrize("mode,pool", [("uniform", "free"), ("additive", "all")])
def test_gridworld_noise_is_add_noise(train, mode, pool):
    layout, mdp = train
    for p in (0.0, 0.3, 1.0):
        noise = GridworldNoise(mode=mode, pool=pool)
        got = noise.apply(mdp, p, np.random.default_rng(5))
        phi2 = gw.add_noise(layout, p, np.random.default_rng(5), mode=mode, pool=pool)
        want = gw.make_gridworld_mdp(layout, phi2=phi2)
        assert np.array_equal(got.features.numpy(), want.features.numpy())
        # only the features change
        assert got.trans_prob is mdp.trans_prob and got.edges is mdp.edges


def test_gridworld_noise_refusals(train):
    _, mdp = train
    with pytest.raises(ValueError, match="levels"):
        GridworldNoise(levels=(1.5,))
    with pytest.raises(ValueError, match="mode"):
        GridworldNoise(mode="gauss")
    with pytest.raises(ValueError, match="feature"):
        GridworldNoise(feature=5).apply(mdp, 0.5, np.random.default_rng(0))


def test_feature_noise_modes(train, rng):
    _, mdp = train
    phi = mdp.features.numpy()
    ps = mdp.pair_state.numpy()
    zero_states = np.flatnonzero(phi[mdp.state_ptr.numpy()[:-1], 1] == 0)
    for mode in ("add_uniform", "add_gaussian", "replace_uniform", "flip"):
        noise = FeatureNoise(features=(1,), mode=mode, pool="zero", low=0.05, high=0.2)
        out = noise.apply(mdp, 0.5, np.random.default_rng(1)).features.numpy()
        changed = np.flatnonzero((out != phi).any(1))
        states = np.unique(ps[changed])
        assert set(states) <= set(zero_states)  # only the safe (zero) states
        assert len(states) == round(0.5 * len(zero_states))
        assert np.array_equal(out[:, 0], phi[:, 0])  # other features untouched
        for s in states:  # one value per state, on every action
            vals = out[ps == s, 1]
            assert np.all(vals == vals[0])
        if mode == "flip":
            assert np.all(out[changed, 1] == 1.0)
        elif mode != "add_gaussian":
            assert np.all((out[changed, 1] >= 0.05) & (out[changed, 1] <= 0.2))
    pair = FeatureNoise(features=(1,), pool="all", per="pair").apply(mdp, 1.0, rng)
    assert (pair.features.numpy()[:, 1] != phi[:, 1]).all()
    same = FeatureNoise(features=(1,)).apply(mdp, 0.0, rng)
    assert np.array_equal(same.features.numpy(), phi)


def test_feature_noise_refusals(train):
    _, mdp = train
    for kwargs, match in [
        ({"features": ()}, "features"),
        ({"features": (1, 1)}, "features"),
        ({"mode": "salt"}, "mode"),
        ({"pool": "bad"}, "pool"),
        ({"per": "edge"}, "per"),
        ({"low": 1.0, "high": 0.0}, "low"),
        ({"scale": -1.0}, "scale"),
        ({"levels": ()}, "levels"),
    ]:
        with pytest.raises(ValueError, match=match):
            FeatureNoise(**kwargs)
    with pytest.raises(ValueError, match="features"):
        FeatureNoise(features=(7,)).apply(mdp, 0.5, np.random.default_rng(0))
    with pytest.raises(ValueError, match="level"):
        FeatureNoise(features=(1,)).apply(mdp, 2.0, np.random.default_rng(0))


def test_settings_round_trip():
    for noise in (
        GridworldNoise(amplitude=0.3, levels=(0.5,)),
        FeatureNoise(features=(0, 2), mode="flip", levels=(0.2, 0.4)),
    ):
        again = noise_from_settings(noise.settings())
        assert again.settings() == noise.settings()
    with pytest.raises(ValueError, match="kind"):
        noise_from_settings({"kind": "cloud"})
