"""The template's rule, checked against the (1+1)-ES computed by hand."""

import math

import numpy as np
from dm_env import specs
from one_plus_one_es import OnePlusOneES

from snn_arm import checkpoint, learners
from snn_arm import network as net


def _network():
    """4 states, two binary action populations: theta is 4 x 4."""
    return net.Network({"s": specs.DiscreteArray(4, name="s")},
                       specs.BoundedArray((2,), np.int8, 0, 1, name="bits"))


def _episode(learner, states, rewards):
    actions = []
    for k, (s, r) in enumerate(zip(states, rewards)):
        actions.append(learner.act({"s": np.int64(s)}))
        learner.observe(r, k == len(states) - 1)
    return np.array(actions)


def test_params_are_well_formed_and_resolve_to_the_defaults():
    learners.plugins.check_class(OnePlusOneES, "the template")
    assert learners.params.resolve("one_plus_one_es", OnePlusOneES.PARAMS, {}, "p") == {"beta": 1.0, "sigma0": 0.5}


def test_a_better_candidate_becomes_the_parent_and_sigma_grows():
    es = OnePlusOneES(_network(), beta=1.0, sigma0=0.5, seed=3)
    first = es.network.theta.copy()
    assert first.any() and not es.weights.any()  # a candidate plays; the parent starts at 0
    _episode(es, [0, 1], [0.0, -1.0])  # return -1 >= the parent's -inf: accepted
    assert np.array_equal(es.weights, first) and es.parent_return == -1.0
    assert math.isclose(es.sigma, 0.5 * 1.3956124250860895)  # e^(1/3)
    second = es.network.theta.copy()
    # the next candidate: the parent plus sigma x N(0, 1) on each of the 16 synapses
    assert np.allclose((second - first).std(), es.sigma, rtol=0.8)


def test_a_worse_candidate_is_dropped_and_sigma_shrinks():
    es = OnePlusOneES(_network(), beta=1.0, sigma0=0.5, seed=3)
    _episode(es, [0, 1], [0.0, -1.0])
    parent, sigma = es.weights.copy(), es.sigma
    _episode(es, [2, 3], [-1.0, -1.0])  # -2 < -1: rejected
    assert np.array_equal(es.weights, parent) and es.parent_return == -1.0
    assert math.isclose(es.sigma, sigma * 0.9200444146293233)  # e^(-1/12)


def test_restore_of_a_saved_state_plays_the_same_next_episodes(tmp_path):
    rng = np.random.default_rng(0)
    episodes = [(rng.integers(0, 4, 5), rng.normal(size=5)) for _ in range(6)]
    es = OnePlusOneES(_network(), beta=2.0, sigma0=0.5, seed=1)
    for states, rewards in episodes[:3]:
        _episode(es, states, rewards)
    checkpoint.save(tmp_path / "es.ckpt", {"learner": es.state()})  # the runner's data-only code
    again = OnePlusOneES(_network(), beta=2.0, sigma0=0.5, seed=99)
    again.restore(checkpoint.load(tmp_path / "es.ckpt")["learner"])
    for states, rewards in episodes[3:]:
        assert np.array_equal(_episode(es, states, rewards), _episode(again, states, rewards))
    assert np.array_equal(es.weights, again.weights) and es.sigma == again.sigma
