import numpy as np
import pytest
from dm_env import specs

from snn_arm import network as net
from snn_arm import suite


def test_layers_from_reach_and_navigate_specs():
    env = suite.load("reach", "constant")
    n = net.Network(env.observation_spec(), env.action_spec())
    assert n.n_state == 1 and len(n.state_populations) == 1
    assert n.n_populations == 20 and n.population_size == 2 and n.n_action == 40
    assert n.theta.shape == (1, 40) and not n.theta.any()

    env = suite.load("reach", "complex_xor")
    n = net.Network(env.observation_spec(), env.action_spec())
    assert [p.size for p in n.state_populations] == [2] * 20 and n.n_state == 40

    env = suite.load("navigate", "default")
    n = net.Network(env.observation_spec(), env.action_spec())
    assert n.n_state == 441 and len(n.state_populations) == 1


def test_state_is_one_hot_per_population():
    obs_spec = {"cell": specs.DiscreteArray(5), "bits": specs.BoundedArray((3,), np.int8, 0, 1),
                "ee": specs.Array((2,), np.float64)}
    n = net.Network(obs_spec, specs.BoundedArray((4,), np.int8, 0, 1))
    assert n.n_state == 5 + 6
    active = n.state(dict(cell=np.int64(3), bits=np.array([1, 0, 1], np.int8), ee=np.zeros(2)))
    assert active.tolist() == [3, 5 + 1, 7 + 0, 9 + 1]
    s = np.zeros(n.n_state)
    s[active] = 1
    n.theta[:] = np.random.default_rng(0).normal(size=n.theta.shape)
    assert np.allclose(n.potentials(active).reshape(-1), s @ n.theta)  # u_j = sum_i s_i theta_ij


def test_action_is_the_winners_bits():
    n = net.Network({"s": specs.DiscreteArray(1)}, specs.BoundedArray((3,), np.int8, 0, 1))
    action = n.action(np.array([1, 0, 1]))
    assert action.dtype == np.int8 and action.tolist() == [1, 0, 1]
    assert n.active_neurons(np.array([1, 0, 1])).tolist() == [1, 2, 5]


def test_bad_specs_are_refused():
    with pytest.raises(ValueError, match="no discrete entry"):
        net.Network({"x": specs.Array((2,), np.float64)}, specs.BoundedArray((2,), np.int8, 0, 1))
    with pytest.raises(ValueError, match="bounded integer array"):
        net.Network({"s": specs.DiscreteArray(2)}, specs.BoundedArray((2,), np.float32, -1, 1))


def test_softmax_is_finite_and_normalised_at_extremes():
    u = np.array([[1e6, -1e6], [0.0, 0.0], [1e300, 1e300], [-5.0, 3.0]])
    rho = net.softmax(u, beta=50.0)
    assert np.isfinite(rho).all() and np.allclose(rho.sum(axis=1), 1.0)
    assert rho[0].tolist() == [1.0, 0.0] and rho[1].tolist() == [0.5, 0.5] and rho[2].tolist() == [0.5, 0.5]
    moderate = np.array([[0.3, -0.2, 0.1]])
    expected = np.exp(2.5 * moderate) / np.exp(2.5 * moderate).sum()
    assert np.allclose(net.softmax(moderate, 2.5), expected)


def test_sampling_follows_the_probabilities():
    rng = np.random.default_rng(0)
    rho = np.array([[0.9, 0.1], [0.2, 0.8], [0.5, 0.5]])
    draws = np.stack([net.sample(rho, rng) for _ in range(20000)])
    assert np.allclose(draws.mean(axis=0), rho[:, 1], atol=0.015)


def test_greedy_breaks_ties_at_random_and_epsilon_explores():
    rng = np.random.default_rng(0)
    u = np.array([[0.0, 0.0], [1.0, 0.0]])
    draws = np.stack([net.greedy(u, rng) for _ in range(4000)])
    assert abs(draws[:, 0].mean() - 0.5) < 0.05 and (draws[:, 1] == 0).all()
    draws = np.stack([net.epsilon_greedy(u, 0.2, rng) for _ in range(20000)])
    # Exploring picks either neuron: the non-greedy one comes up epsilon / 2 of the time.
    assert abs(draws[:, 1].mean() - 0.1) < 0.01
    assert (np.stack([net.epsilon_greedy(u, 0.0, rng) for _ in range(200)])[:, 1] == 0).all()
