"""The learner interface: typed options, flat keywords, the registry and the metrics sink.

* every learner, through ``salnet.learn``'s flat keywords, returns exactly (``==``) the models
  main returned before the options and the registry existed (``data/learn_golden.json``,
  written by ``learn_golden.py`` from main at c9dd7d6);
* every flat keyword maps onto one option field, and options objects learn the same model;
* unknown or doubly given settings are refused by name; each option validates itself.
"""

from __future__ import annotations

import dataclasses
import inspect
import json
import pathlib

import numpy as np
import pytest
import torch
from learn_golden import Recorder, cases, demo_of, plain, random_tabular, record
from torch import nn

import salnet
from salnet.learning import (
    LEARNERS,
    LearnOptions,
    ListMetrics,
    ModelOptions,
    NeighbourhoodOptions,
    NullMetrics,
    OptimizerOptions,
    PriorOptions,
    TensorBoardMetrics,
    learn,
    learn_with,
)
from salnet.learning.options import FLAT_KEYWORDS
from salnet.model.nets import MLPReward

GOLDEN = json.loads((pathlib.Path(__file__).parent / "data" / "learn_golden.json").read_text())

#: learn's keyword arguments on main (c9dd7d6), before the option objects.
MAIN_KEYWORDS = {
    "method", "reward_kernel", "reward_kernel_params", "edge_kernel", "policy_set",
    "learning_start", "l2", "fixed_reward", "representer", "reward_model", "edge_model",
    "restarts", "validation", "num_samples", "deviations", "seed", "max_iter", "tol_grad",
    "tol_change", "check_separable", "fixed_design", "dense_limit", "writer", "progress",
    "neighbourhoods", "init_model",
}  # fmt: skip


@pytest.fixture(scope="module")
def small():
    mdp = random_tabular(0)
    return mdp, demo_of(mdp, 0)


@pytest.mark.parametrize("name", sorted(GOLDEN))
def test_flat_calls_are_bit_identical_to_main(name):
    w = Recorder()
    got = json.loads(json.dumps(record(cases()[name](w), w)))
    assert got == GOLDEN[name]


def test_every_flat_keyword_of_main_maps_onto_an_option():
    own = {"method", "validation", "seed", "writer"}  # learn's own parameters
    assert MAIN_KEYWORDS - own <= set(FLAT_KEYWORDS)
    params = inspect.signature(learn).parameters
    assert own <= set(params) and {"metrics", "planner", "model", "prior"} <= set(params)
    for key, group in FLAT_KEYWORDS.items():
        cls = LearnOptions.GROUPS[group]
        assert key in {f.name for f in dataclasses.fields(cls)}
        assert f"``{key}``" in learn.__doc__  # the docstring's mapping table names it


def test_option_objects_learn_the_flat_keywords_model(small):
    mdp, demo = small
    flat = learn(mdp, demo, method="amn", l2=0.3, max_iter=40, policy_set="all", seed=2)
    typed = learn(
        mdp,
        demo,
        method="amn",
        seed=2,
        prior=PriorOptions(l2=0.3),
        optimizer=OptimizerOptions(max_iter=40),
        neighbourhood=NeighbourhoodOptions(policy_set="all"),
    )
    mixed = learn(mdp, demo, method="amn", seed=2, prior=PriorOptions(l2=0.3), max_iter=40,
                  policy_set="all")  # fmt: skip
    bundle = LearnOptions.from_mapping(
        {"method": "amn", "seed": 2, "l2": 0.3, "max_iter": 40, "policy_set": "all"}
    )
    bundled = learn_with(mdp, demo, bundle)
    again = learn(mdp, demo, **bundle.flat())
    for other in (typed, mixed, bundled, again):
        for (k, a), (_, b) in zip(
            flat.state_dict().items(), other.state_dict().items(), strict=False
        ):
            assert torch.equal(a, b), k
        assert other.result.objective == flat.result.objective


def test_unknown_and_doubly_given_settings_are_refused_by_name(small):
    mdp, demo = small
    with pytest.raises(TypeError, match="unknown setting 'l2_strength'"):
        learn(mdp, demo, l2_strength=0.1)
    with pytest.raises(TypeError, match="'l2' given both as a keyword and in prior="):
        learn(mdp, demo, prior=PriorOptions(fixed_reward={0: 1.0}), l2=0.1)
    with pytest.raises(TypeError, match="metrics, writer: give one sink"):
        learn(mdp, demo, metrics=ListMetrics(), writer=Recorder())
    with pytest.raises(TypeError, match="prior: expected a PriorOptions"):
        learn(mdp, demo, prior=OptimizerOptions())
    with pytest.raises(ValueError, match=r"method\.tol: not a learn setting"):
        LearnOptions.from_mapping({"tol": 1e-3}, name="method")
    with pytest.raises(ValueError, match=r"optimizer\.iters: not a OptimizerOptions field"):
        LearnOptions.from_mapping({"optimizer": {"iters": 3}})
    with pytest.raises(ValueError, match="'max_iter' given both"):
        LearnOptions.from_mapping({"optimizer": {"max_iter": 3}, "max_iter": 4})
    with pytest.raises(ValueError, match="method: expected one of"):
        LearnOptions.from_mapping({"method": "sal2"})
    nested = LearnOptions.from_mapping({"optimizer": {"max_iter": 3}, "l2": 0.5})
    assert nested.optimizer.max_iter == 3 and nested.prior.l2 == 0.5


@pytest.mark.parametrize(
    "cls, bad, match",
    [
        (ModelOptions, {"reward_kernel": "cubic"}, "reward_kernel: expected one of"),
        (ModelOptions, {"edge_kernel": 3}, "edge_kernel: expected one of"),
        (ModelOptions, {"representer": "yes"}, "representer: expected True or False"),
        (ModelOptions, {"reward_kernel_params": 1.0}, "reward_kernel_params: expected a mapping"),
        (ModelOptions, {"reward_model": np.zeros(3)}, "reward_model: expected a torch.nn.Module"),
        (ModelOptions, {"init_model": "last.pt"}, "init_model: expected a LearnedModel"),
        (PriorOptions, {"l2": True}, "l2: expected a finite number >= 0"),
        (PriorOptions, {"l2": []}, "l2: expected a number or a non-empty list"),
        (PriorOptions, {"l2": [0.1, -1]}, "l2: expected a finite number >= 0, got -1"),
        (PriorOptions, {"fixed_reward": [1.0]}, "fixed_reward: expected a mapping"),
        (OptimizerOptions, {"max_iter": 0}, "max_iter: expected an integer >= 1"),
        (OptimizerOptions, {"tol_change": -1.0}, "tol_change: expected a finite number >= 0"),
        (OptimizerOptions, {"restarts": 1.5}, "restarts: expected an integer >= 1"),
        (OptimizerOptions, {"fixed_design": 1}, "fixed_design: expected True, False or None"),
        (OptimizerOptions, {"check_separable": None}, "check_separable: expected True or"),
        (OptimizerOptions, {"progress": "false"}, "progress: expected True or False"),
        (NeighbourhoodOptions, {"policy_set": "two_state"}, "policy_set: expected one of"),
        (NeighbourhoodOptions, {"num_samples": 0}, "num_samples: expected an integer >= 1"),
        (NeighbourhoodOptions, {"deviations": True}, "deviations: expected an integer >= 1"),
        (NeighbourhoodOptions, {"learning_start": "start"}, "learning_start: expected one of"),
        (NeighbourhoodOptions, {"dense_limit": -1}, "dense_limit: expected an integer >= 0"),
        (NeighbourhoodOptions, {"max_rounds": -1}, "max_rounds: expected an integer >= 0"),
        (NeighbourhoodOptions, {"neighbourhoods": [3]}, r"neighbourhoods\[0\]: expected a"),
        (LearnOptions, {"seed": -1}, "seed: expected an integer >= 0"),
        (LearnOptions, {"method": "irl"}, "method: expected one of"),
    ],
)
def test_each_option_validates_itself_naming_the_field(cls, bad, match):
    with pytest.raises((ValueError, TypeError), match=match):
        cls(**bad)


def test_options_normalise_and_are_frozen():
    prior = PriorOptions(l2=[0.1, np.float64(1)], fixed_reward={np.int64(0): 1})
    assert prior.l2 == (0.1, 1.0) and prior.fixed_reward == {0: 1.0}
    assert OptimizerOptions(max_iter=5.0, fixed_design=np.bool_(True)).fixed_design is True
    with pytest.raises(dataclasses.FrozenInstanceError):
        prior.l2 = 0.5  # type: ignore[misc]
    assert LearnOptions().replace(l2=0.5, method="amn").prior.l2 == 0.5


def test_registry_is_a_dict_of_callables_and_dispatches(small):
    mdp, demo = small
    assert sorted(LEARNERS) == sorted(["sal", "maxent", "amn", "logreg", "mce_irl"])
    assert all(callable(f) for f in LEARNERS.values())
    calls = []

    def spy(mdp, demonstrations, options, *, validation, metrics, planner):
        calls.append(options.method)
        return LEARNERS["sal"](
            mdp, demonstrations, options.replace(method="sal"), validation=validation,
            metrics=metrics, planner=planner,
        )  # fmt: skip

    LEARNERS["spy"] = spy
    try:
        model = learn(mdp, demo, method="spy", max_iter=5)
    finally:
        del LEARNERS["spy"]
    assert calls == ["spy"] and model.method == "sal"


def test_mce_irl_refuses_every_setting_it_does_not_have(small):
    mdp, demo = small
    for bad in (
        {"num_samples": 10},
        {"dense_limit": 5},
        {"fixed_design": True},
        {"init_model": learn(mdp, demo, max_iter=2)},
        {"planner": salnet.PlannerInTheLoop()},
    ):
        with pytest.raises(ValueError, match=f"{next(iter(bad))}.*do not apply"):
            learn(mdp, demo, method="mce_irl", **bad)
    # what an experiment passes to every method is accepted (check_separable: not applicable)
    learn(mdp, demo, method="mce_irl", check_separable=True, seed=3, max_iter=5)


def test_metrics_sink_records_the_writers_tags(small):
    mdp, demo = small
    for deep in (False, True):
        sink, writer = ListMetrics(), Recorder()
        for out in (sink, TensorBoardMetrics(writer)):
            kwargs = {"reward_model": MLPReward(2, hidden=2, seed=0), "restarts": 2} if deep else {}
            learn(mdp, demo, metrics=out, max_iter=5, **kwargs)
        kept = [[t, float(v), int(s)] for t, v, s in sink.records if not t.endswith("/seconds")]
        assert kept == writer.calls and kept
        tags = {t.split("/")[0] for t, _, _ in sink.records}
        assert tags == ({"train", "train_fit1"} if deep else {"train"})
    learn(mdp, demo, metrics=NullMetrics(), max_iter=5)
    with pytest.raises(TypeError, match="metrics: expected an object with record"):
        learn(mdp, demo, metrics=print)


def test_a_users_modules_plug_into_model_options(small):
    """issue 16's contract through ModelOptions: autograd for a plain module, restarts,
    several MDPs and validation selection."""
    mdp, demo = small
    other = random_tabular(1)

    class Edge(nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.w = nn.Parameter(torch.tensor([0.2], dtype=torch.float64))

        def forward(self, x: torch.Tensor) -> torch.Tensor:
            return nn.functional.softplus(x @ self.w)

        def reset_parameters(self, generator: torch.Generator | None = None) -> None:
            with torch.no_grad():
                self.w.uniform_(0.0, 1.0, generator=generator)

    net, edge = MLPReward(2, hidden=3, seed=0), Edge()
    model = learn(
        [(mdp, demo), (other, demo_of(other, 1))],
        model=ModelOptions(reward_model=net, edge_model=edge),
        optimizer=OptimizerOptions(restarts=2, max_iter=30),
        validation=(random_tabular(2), demo_of(random_tabular(2), 2)),
        l2=[0.01, 0.1],
    )
    assert model.reward is net and model.edge is edge and model.separable is None
    assert model.selection["criterion"] == "held-out log-likelihood"
    assert len(model.selection["candidates"]) == 4
    assert plain(model.reward_of(mdp)) == plain(net(mdp.features))
