import numpy as np
import pytest
from dm_env import specs

from snn_arm import learners
from snn_arm import network as net


def _network(n_states=3, n_bits=2):
    return net.Network({"state": specs.DiscreteArray(n_states), "bits": specs.BoundedArray((2,), np.int8, 0, 1)},
                       specs.BoundedArray((n_bits,), np.int8, 0, 1))


def _step(learner, observation, reward):
    action = learner.act(observation)
    learner.observe(reward, last=True)
    return action


def _activities(network, observation, action):
    s = np.zeros(network.n_state)
    s[network.state(observation)] = 1
    a = np.zeros(network.n_action)
    a[network.active_neurons(np.asarray(action))] = 1
    return s, a


OBS = {"state": np.int64(1), "bits": np.array([0, 1], np.int8)}


@pytest.mark.parametrize("cls", [learners.VFLocal, learners.VFGlobal, learners.Reinforce])
def test_rules_equal_their_equations(cls):
    network = _network()
    rng = np.random.default_rng(0)
    network.theta[:] = rng.normal(size=network.theta.shape)
    before = network.theta.copy()
    beta, alpha, R = 1.5, 0.1, -2.0
    learner = cls(network, learners.Softmax(beta), alpha=alpha, seed=1)
    action = _step(learner, OBS, R)
    s, a = _activities(network, OBS, action)
    u = s @ before
    rho = np.exp(beta * u.reshape(-1, 2))
    rho = (rho / rho.sum(axis=1, keepdims=True)).reshape(-1)
    expected = np.zeros_like(before)
    for i in range(network.n_state):
        for j in range(network.n_action):
            if cls is learners.VFLocal:  # eq. 4.5
                expected[i, j] = alpha * s[i] * a[j] * (R - u[j])
            elif cls is learners.VFGlobal:  # eq. 4.8
                expected[i, j] = alpha * s[i] * a[j] * (R - (a * u).sum())
            else:  # eq. 4.3
                expected[i, j] = alpha * s[i] * (a[j] - rho[j]) * R
    assert np.allclose(network.theta - before, expected, atol=1e-12)
    assert (expected != 0).any()


def test_vf_global_hand_computed():
    # One state neuron, one binary population, theta = [0.5, -1]; the winner j has u_j.
    network = net.Network({"s": specs.DiscreteArray(1)}, specs.BoundedArray((1,), np.int8, 0, 1))
    network.theta[:] = [[0.5, -1.0]]
    learner = learners.VFGlobal(network, learners.EpsilonGreedy(0.0), alpha=0.1, seed=0)
    _step(learner, {"s": np.int64(0)}, reward=1.5)  # greedy picks neuron 0 (u = 0.5)
    assert network.theta.tolist() == [[0.5 + 0.1 * (1.5 - 0.5), -1.0]]


@pytest.mark.parametrize("cls, expected", [
    (learners.VFGlobal, [[0.5 + 0.07, -1.0, 0.2, 0.3 + 0.07]]),    # both winners get R - (0.5 + 0.3)
    (learners.VFLocal, [[0.5 + 0.1, -1.0, 0.2, 0.3 + 0.12]]),      # each winner gets R - its own u_j
])
def test_vf_rules_hand_computed_with_two_action_populations(cls, expected):
    """Two binary populations, so the winners' summed potential (VF global's Q) is not one u_j."""
    network = net.Network({"s": specs.DiscreteArray(1)}, specs.BoundedArray((2,), np.int8, 0, 1))
    network.theta[:] = [[0.5, -1.0, 0.2, 0.3]]
    learner = cls(network, learners.EpsilonGreedy(0.0), alpha=0.1, seed=0)
    action = _step(learner, {"s": np.int64(0)}, reward=1.5)  # greedy: neuron 0 of population 0, 1 of 1
    assert action.tolist() == [0, 1]
    assert np.allclose(network.theta, expected, atol=1e-12)


def test_reinforce_is_the_likelihood_gradient():
    """Eq. 4.3 is alpha/beta * d ln pi / d theta * R (the thesis folds beta into alpha)."""
    network = _network()
    rng = np.random.default_rng(3)
    network.theta[:] = rng.normal(size=network.theta.shape)
    theta0 = network.theta.copy()
    beta, alpha, R = 2.0, 0.05, 1.7
    learner = learners.Reinforce(network, learners.Softmax(beta), alpha=alpha, seed=4)
    action = _step(learner, OBS, R)
    winners = np.asarray(action, int)
    active = network.state(OBS)

    def log_pi(theta):
        rho = net.softmax(network.potentials(active, theta), beta)
        return np.log(rho[np.arange(len(winners)), winners]).sum()

    grad = np.zeros_like(theta0)
    h = 1e-6
    for idx in np.ndindex(theta0.shape):
        plus, minus = theta0.copy(), theta0.copy()
        plus[idx] += h
        minus[idx] -= h
        grad[idx] = (log_pi(plus) - log_pi(minus)) / (2 * h)
    assert np.allclose(network.theta - theta0, alpha / beta * grad * R, atol=1e-8)
    assert np.abs(grad).max() > 0.1


@pytest.mark.parametrize("cls", [learners.VFLocal, learners.VFGlobal])
def test_one_state_and_one_action_population_is_a_q_table(cls):
    # 4 states x one population of 5 actions: theta is the Q-table.
    network = net.Network({"s": specs.DiscreteArray(4)}, specs.BoundedArray((), np.int64, 0, 4))
    learner = cls(network, learners.EpsilonGreedy(0.5), alpha=0.3, seed=0)
    q = np.zeros((4, 5))
    rng = np.random.default_rng(1)
    for _ in range(200):
        s = int(rng.integers(4))
        a = int(learner.act({"s": np.int64(s)}))
        R = float(rng.normal(loc=a - s))
        learner.observe(R, last=True)
        q[s, a] += 0.3 * (R - q[s, a])  # Q-learning's one-step (bandit) update
        assert np.allclose(network.theta, q)


def test_cma_es_plays_each_candidate_for_one_episode():
    network = _network()
    learner = learners.CMAES(network, learners.Softmax(1.0), sigma0=1.0, seed=0)
    lam = learner.es.popsize
    seen = []
    for episode in range(2 * lam):
        seen.append(network.theta.copy())
        learner.act(OBS)
        learner.observe(-float(episode), last=False)
        learner.act(OBS)
        learner.observe(0.0, last=True)
    assert learner.es.countiter == 2  # two generations told
    assert len({t.tobytes() for t in seen}) == 2 * lam  # a new candidate every episode
    assert learner.weights.shape == network.theta.shape


def test_cma_es_weights_are_the_distribution_mean():
    """docs/learners.md: what CMA-ES reports as its weights is the distribution's mean, not a candidate: all
    zeros at the start, then pycma's default recombination, the best floor(lambda/2) candidates weighted by
    ln((lambda + 1) / 2) - ln(rank), normalised (Hansen's CMA-ES tutorial; the mean starts at 0, c_m = 1)."""
    network = _network()
    learner = learners.CMAES(network, learners.Softmax(1.0), sigma0=1.0, seed=0)
    assert network.theta.any() and not learner.weights.any()  # the network plays a candidate, not the mean
    lam, free = learner.es.popsize, network.synapses()
    candidates, returns = [], (np.arange(lam) * 7 % lam).astype(float)  # every return distinct, unsorted
    for episode_return in returns:
        candidates.append(network.theta[free].copy())
        learner.act(OBS)
        learner.observe(episode_return, last=True)
    mu = lam // 2
    rank = np.log((lam + 1) / 2) - np.log(np.arange(1, mu + 1))
    best = np.argsort(-returns)[:mu]
    expected = np.zeros(network.theta.shape)
    expected[free] = sum(w * candidates[i] for w, i in zip(rank / rank.sum(), best))
    assert np.allclose(learner.weights, expected, atol=1e-12)


def test_cma_es_is_seeded():
    def run(seed):
        network = _network()
        learner = learners.CMAES(network, learners.Softmax(1.0), seed=seed)
        out = []
        for _k in range(30):
            out.append(learner.act(OBS).tolist())
            learner.observe(float(np.sum(out[-1])), last=True)
        return out, learner.weights.copy()
    a, b, c = run(5), run(5), run(6)
    assert a[0] == b[0] and np.array_equal(a[1], b[1]) and not np.array_equal(a[1], c[1])


def test_make_uses_thesis_defaults_and_checks_activations():
    network = _network()
    vf = learners.make("vf_global", network, {})
    assert vf.alpha == 0.02 and vf.activation == learners.Softmax(2.5)
    eg = learners.make("vf_local", network, {"alpha": 0.001, "epsilon": 0.03})
    assert eg.activation == learners.EpsilonGreedy(0.03)
    with pytest.raises(ValueError, match="unknown learner 'sarsa'; valid learners: cma_es, reinforce"):
        learners.make("sarsa", network, {})
    with pytest.raises(ValueError, match="params.epsilon: reinforce does not use epsilon"):
        learners.make("reinforce", network, {"epsilon": 0.1})


def test_cma_es_refuses_a_full_covariance_over_too_many_weights():
    network = net.Network({"s": specs.DiscreteArray(441)}, specs.BoundedArray((20,), np.int8, 0, 1))
    with pytest.raises(ValueError, match="17640 weights would keep a 17640 x 17640 covariance matrix"):
        learners.CMAES(network, learners.Softmax(1.0))
    diagonal = learners.CMAES(network, learners.Softmax(1.0), options={"CMA_diagonal": True}, seed=0)
    assert diagonal.weights.shape == (441, 40)
