"""vf_global_explore: with no knob set it is VF global (eq. 4.8) exactly; each knob does what
its equation says."""

import numpy as np
import pytest
from dm_env import specs

from snn_arm import learners
from snn_arm import network as net
from snn_arm import spec as spec_lib

OBS = {"state": np.int64(1), "bits": np.array([0, 1], np.int8)}


def _network(hidden=0):
    return net.Network({"state": specs.DiscreteArray(3), "bits": specs.BoundedArray((2,), np.int8, 0, 1)},
                       specs.BoundedArray((4,), np.int8, 0, 1), hidden=hidden)


def _play(learner, episodes, seed=0):
    rng = np.random.default_rng(seed)
    actions = []
    for _ in range(episodes):
        obs = {"state": np.int64(rng.integers(3)), "bits": rng.integers(0, 2, 2).astype(np.int8)}
        action = learner.act(obs)
        actions.append(action.tolist())
        learner.observe(-float(np.sum(action != [1, 0, 1, 1])), last=True)
    return actions


@pytest.mark.parametrize("hidden", [0, 2])
def test_no_knob_is_vf_global_bit_for_bit(hidden):
    plain = learners.make("vf_global", _network(hidden), {"alpha": 0.05, "hidden": hidden}, seed=7)
    explore = learners.make("vf_global_explore", _network(hidden), {"alpha": 0.05, "hidden": hidden}, seed=7)
    assert _play(plain, 300) == _play(explore, 300)
    assert np.array_equal(plain.weights, explore.weights)


@pytest.mark.parametrize("R", [20.0, -20.0])
def test_hysteresis_learns_errors_below_the_prediction_at_kappa_alpha(R):
    network = _network()
    network.theta[:] = np.random.default_rng(0).normal(size=network.theta.shape)
    before = network.theta.copy()
    alpha, kappa = 0.1, 0.25
    learner = learners.VFGlobalExplore(network, learners.Softmax(2.5), alpha=alpha, seed=1, kappa=kappa)
    action = learner.act(OBS)
    learner.observe(R, last=True)
    s = np.zeros(network.n_state)
    s[network.state(OBS)] = 1
    a = np.zeros(network.n_action)
    a[network.active_neurons(np.asarray(action, int))] = 1
    delta = R - (a * (s @ before)).sum()
    rate = alpha if delta >= 0 else kappa * alpha
    assert (delta >= 0) == (R > 0)  # Q is a sum of 12 normal weights: R = +-20 lies on either side
    assert np.allclose(network.theta - before, rate * np.outer(s, a) * delta, atol=1e-12)


def test_with_a_hidden_layer_only_the_action_layer_is_lenient():
    network = _network(hidden=2)
    rng = np.random.default_rng(2)
    network.theta[network.synapses()] = rng.normal(size=int(network.synapses().sum()))
    before = network.theta.copy()
    alpha, kappa, R = 0.1, 0.25, -20.0  # below both steps' predictions
    learner = learners.VFGlobalExplore(network, learners.Softmax(2.5), alpha=alpha, seed=3, kappa=kappa)
    learner.act(OBS)
    (s1, h1, u1, _), (s2, a2, u2, _) = learner._steps
    assert R < u1.reshape(-1)[h1].sum() and R < u2.reshape(-1)[a2].sum()  # both errors negative, so leniency shows
    learner.observe(R, last=True)
    for (rows, cols), pre, post, u, rate in (((slice(0, 7), slice(0, 4)), s1, h1, u1, alpha),
                                             ((slice(7, None), slice(4, None)), s2, a2, u2, kappa * alpha)):
        expected = np.zeros((before[rows, cols].shape))
        expected[pre[:, None], post] = rate * (R - u.reshape(-1)[post].sum())
        assert np.allclose((network.theta - before)[rows, cols], expected, atol=1e-12)


def test_beta_rises_linearly_over_the_ramp():
    learner = learners.VFGlobalExplore(_network(), learners.Softmax(8.0), alpha=0.02, beta_start=2.0,
                                       beta_ramp=[100, 300])
    assert [learner.beta_at(e) for e in (0, 100, 200, 300, 1000)] == [2.0, 2.0, 5.0, 8.0, 8.0]
    _play(learner, 150)
    assert learner.episodes == 150
    u = np.array([[0.0, 1.0]])
    _, rho = learner.choose(u)
    assert np.allclose(rho, [[1 / (1 + np.exp(3.5)), 1 / (1 + np.exp(-3.5))]])  # beta 3.5 at episode 150


def test_optimistic_weights_start_every_synapse_at_theta0():
    learner = learners.make("vf_global_explore", _network(2), {"theta0": 0.5, "hidden": 2}, seed=0)
    n = learner.network
    assert (n.theta[n.synapses()] == 0.5).all() and not n.theta[~n.synapses()].any()


def test_hidden_init_draws_the_state_to_hidden_synapses_from_the_learner_seed():
    """W1 = theta0 + N(0, hidden_init) drawn by the learner's generator first; the rest is untouched."""
    sigma, seed = 0.3, 4
    learner = learners.make("vf_global_explore", _network(2), {"hidden": 2, "hidden_init": sigma, "theta0": 0.5},
                            seed=seed)
    n = learner.network
    expected = 0.5 + np.random.default_rng(seed).normal(0.0, sigma, (n.n_state, 4))  # 7 state x 4 hidden neurons
    assert np.allclose(n.theta[:n.n_state, :4], expected, rtol=0, atol=1e-12)  # one addition per weight
    assert (n.theta[n.n_state:, 4:] == 0.5).all() and not n.theta[~n.synapses()].any()
    again = learners.make("vf_global_explore", _network(2), {"hidden": 2, "hidden_init": sigma, "theta0": 0.5},
                          seed=seed)
    assert _play(learner, 50) == _play(again, 50)


@pytest.mark.parametrize("params, message", [
    ({"hidden_init": 0.1}, "hidden_init is the spread .* it needs hidden > 0"),
    ({"hidden_init": -0.1, "hidden": 2}, "hidden_init: must be >= 0"),
    ({"beta_start": 1.0}, "beta_start and beta_ramp come together"),
    ({"beta_ramp": [10, 20]}, "beta_start and beta_ramp come together"),
    ({"beta_start": 1.0, "beta_ramp": [20, 10]}, r"beta_ramp\[1\]: must be > 20"),
    ({"beta_start": 1.0, "beta_ramp": 10}, r"beta_ramp: must be \[first, last\] episodes"),
    ({"kappa": 0.0}, "kappa: must be > 0"),
    ({"kappa": 1.5}, "kappa: must be <= 1"),
    ({"epsilon": 0.1}, "vf_global_explore does not use epsilon"),
])
def test_bad_knobs_fail_before_any_work(params, message):
    data = dict(domain="reach", task="constant", task_kwargs={"n_links": 2}, runs=1, episodes=50,
                methods=[{"learner": "vf_global_explore", **params}])  # the ramps below end within the run
    with pytest.raises(spec_lib.SpecError, match=message):
        spec_lib.parse_spec(data)
