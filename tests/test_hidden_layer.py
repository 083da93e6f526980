"""The hidden layer (thesis figure 7.1): topology, the two computation steps, and each rule
checked element by element against its equation written with dense 0/1 activity vectors."""

import numpy as np
import pytest
from dm_env import specs

from snn_arm import learners, runner
from snn_arm import network as net
from snn_arm import spec as spec_lib

OBS_SPEC = {"state": specs.DiscreteArray(3), "bits": specs.BoundedArray((2,), np.int8, 0, 1)}
ACTION_SPEC = specs.BoundedArray((2,), np.int8, 0, 1)
OBS = {"state": np.int64(2), "bits": np.array([1, 0], np.int8)}
H = 3


def _network(hidden=H):
    return net.Network(OBS_SPEC, ACTION_SPEC, hidden=hidden)


def _random_synapses(network, seed=0):
    """Random weights on every synapse; the blocks without synapses stay 0."""
    rng = np.random.default_rng(seed)
    network.theta[network.synapses()] = rng.normal(size=int(network.synapses().sum()))


def _one_hot(n, active):
    x = np.zeros(n)
    x[active] = 1
    return x


def _softmax(u, beta, size=2):
    e = np.exp(beta * u.reshape(-1, size))
    return (e / e.sum(axis=1, keepdims=True)).reshape(-1)


def test_block_layout_of_the_weights():
    n = _network()
    n_state, n_hidden, n_action = 3 + 4, 2 * H, 4
    assert (n.n_state, n.n_hidden, n.n_action) == (n_state, n_hidden, n_action)
    assert n.theta.shape == (n_state + n_hidden, n_hidden + n_action) and not n.theta.any()
    mask = n.synapses()
    # state -> hidden (top left) and hidden -> action (bottom right); nothing else.
    assert mask[:n_state, :n_hidden].all() and mask[n_state:, n_hidden:].all()
    assert not mask[:n_state, n_hidden:].any() and not mask[n_state:, :n_hidden].any()
    assert [p.name for p in n.hidden_populations] == ["hidden[0]", "hidden[1]", "hidden[2]"]
    # hidden = 0 is the two-layer network: one block, state x action.
    two = _network(0)
    assert two.theta.shape == (n_state, n_action) and two.synapses().all() and len(two.connections) == 1
    assert two.with_hidden(0) is two and two.with_hidden(2).theta.shape == (n_state + 4, 4 + n_action)


@pytest.mark.parametrize("hidden", [-1, 1.5, True, "2"])
def test_network_refuses_a_bad_hidden(hidden):
    with pytest.raises(ValueError, match="hidden: must be"):
        _network(hidden)


def test_two_computation_steps_use_the_hidden_winners_as_state():
    n = _network()
    _random_synapses(n)
    rng = np.random.default_rng(1)
    winners, steps = n.forward(OBS, lambda u: (net.sample(net.softmax(u, 1.0), rng), None))
    assert len(steps) == 2
    s = _one_hot(n.n_state, n.state(OBS))
    W1, W2 = n.theta[:n.n_state, :n.n_hidden], n.theta[n.n_state:, n.n_hidden:]
    assert np.allclose(steps[0].u.reshape(-1), s @ W1)  # u_j = sum_i s_i theta_ij, j hidden
    h = _one_hot(n.n_hidden, steps[0].a)
    assert h.reshape(H, 2).sum(axis=1).tolist() == [1] * H  # one winner per hidden population
    assert steps[1].s.tolist() == steps[0].a.tolist()  # step 2's state layer is the hidden layer
    assert np.allclose(steps[1].u.reshape(-1), h @ W2)  # u_j = sum_k h_k theta_kj, j action
    assert (steps[1].a == 2 * np.arange(2) + winners).all()


def test_a_hand_wired_hidden_layer_computes_xor():
    """A two-layer network cannot represent XOR (thesis 5.1.3); two hidden populations can:
    h1 = b0 AND NOT b1, h2 = NOT b0 AND b1, action = h1 OR h2 (weights derived by hand)."""
    n = net.Network({"bits": specs.BoundedArray((2,), np.int8, 0, 1)}, specs.BoundedArray((1,), np.int8, 0, 1),
                    hidden=2)
    b0_off, b0_on, b1_off, b1_on = 0, 1, 2, 3  # state neurons
    h1_off, h1_on, h2_off, h2_on = 0, 1, 2, 3  # hidden neurons (columns of the first block)
    W1 = n.theta[:4, :4]
    W1[[b0_off, b0_on], h1_off] = 1.5   # the "off" neurons get a constant 1.5 ...
    W1[[b0_off, b0_on], h2_off] = 1.5
    W1[b0_on, h1_on] = W1[b1_off, h1_on] = 1.0  # ... the "on" neurons 2 only when both inputs agree
    W1[b0_off, h2_on] = W1[b1_on, h2_on] = 1.0
    W2 = n.theta[4:, 4:]
    W2[[h1_off, h1_on], 0] = 0.5   # action 0: a constant 0.5
    W2[[h1_on, h2_on], 1] = 1.0    # action 1: 1 when either hidden population is on
    act = n.policy(n.theta, np.random.default_rng(0))
    for b0 in (0, 1):
        for b1 in (0, 1):
            assert act({"bits": np.array([b0, b1], np.int8)}).tolist() == [b0 ^ b1]


def _learn_one_step(cls, alpha=0.1, beta=1.5, R=-2.0, seed=3, hidden_alpha=None):
    n = _network()
    _random_synapses(n, seed)
    before = n.theta.copy()
    learner = cls(n, learners.Softmax(beta), alpha=alpha, seed=seed, hidden_alpha=hidden_alpha)
    action = learner.act(OBS)
    hidden_active = learner._steps[0].a
    learner.observe(R, last=True)
    s = _one_hot(n.n_state, n.state(OBS))
    h = _one_hot(n.n_hidden, hidden_active)
    a = _one_hot(n.n_action, 2 * np.arange(2) + np.asarray(action, int))
    W1, W2 = before[:n.n_state, :n.n_hidden], before[n.n_state:, n.n_hidden:]
    return n, before, (s, h, a), (s @ W1, h @ W2), (alpha, beta, R)


def _expected(rule, pre, post, u, rho, alpha, R):
    """dtheta of one computation step, element by element from the written equation."""
    d = np.zeros((len(pre), len(post)))
    for i in range(len(pre)):
        for j in range(len(post)):
            if rule == "vf_global":    # eq. 4.8, Q = the step's winners' summed potential
                d[i, j] = alpha * pre[i] * post[j] * (R - (post * u).sum())
            elif rule == "vf_local":   # eq. 4.5, each winner's own potential
                d[i, j] = alpha * pre[i] * post[j] * (R - u[j])
            else:                      # eq. 4.3 for each stochastic unit (Williams 1992)
                d[i, j] = alpha * pre[i] * (post[j] - rho[j]) * R
    return d


@pytest.mark.parametrize("hidden_alpha", [None, 0.03])
@pytest.mark.parametrize("cls, rule", [(learners.VFGlobal, "vf_global"), (learners.VFLocal, "vf_local"),
                                       (learners.Reinforce, "reinforce")])
def test_each_step_learns_by_its_equation(cls, rule, hidden_alpha):
    n, before, (s, h, a), (u_h, u_a), (alpha, beta, R) = _learn_one_step(cls, hidden_alpha=hidden_alpha)
    expected = np.zeros_like(before)
    alpha_1 = alpha if hidden_alpha is None else hidden_alpha  # the state -> hidden synapses' rate
    expected[:n.n_state, :n.n_hidden] = _expected(rule, s, h, u_h, _softmax(u_h, beta), alpha_1, R)
    expected[n.n_state:, n.n_hidden:] = _expected(rule, h, a, u_a, _softmax(u_a, beta), alpha, R)
    assert np.allclose(n.theta - before, expected, atol=1e-12)
    assert (expected[:n.n_state, :n.n_hidden] != 0).any() and (expected[n.n_state:, n.n_hidden:] != 0).any()
    assert not (n.theta - before)[~n.synapses()].any()  # no synapse, no change


def test_reinforce_follows_the_likelihood_gradient_of_both_steps():
    """Williams' REINFORCE for a network of stochastic units: alpha/beta d ln pi(h, a | s) / d theta * R,
    ln pi(h, a | s) = ln pi(h | s) + ln pi(a | h), by central differences over every weight."""
    n, before, (s, h, a), _, (alpha, beta, R) = _learn_one_step(learners.Reinforce, alpha=0.05, beta=2.0, R=1.3)

    def log_pi(theta):
        W1, W2 = theta[:n.n_state, :n.n_hidden], theta[n.n_state:, n.n_hidden:]
        return np.log(_softmax(s @ W1, beta))[h == 1].sum() + np.log(_softmax(h @ W2, beta))[a == 1].sum()

    grad = np.zeros_like(before)
    for idx in zip(*np.nonzero(n.synapses())):
        plus, minus = before.copy(), before.copy()
        plus[idx] += 1e-6
        minus[idx] -= 1e-6
        grad[idx] = (log_pi(plus) - log_pi(minus)) / 2e-6
    assert np.allclose(n.theta - before, alpha / beta * grad * R, atol=1e-8)
    assert np.abs(grad[:n.n_state, :n.n_hidden]).max() > 0.05


def test_cma_es_searches_the_synapses_only():
    n = _network()
    learner = learners.CMAES(n, learners.Softmax(1.0), seed=0)
    assert learner.es.N == n.n_state * n.n_hidden + n.n_hidden * n.n_action
    for _ in range(2 * learner.es.popsize):
        learner.act(OBS)
        learner.observe(-1.0, last=True)
        assert not n.theta[~n.synapses()].any() and n.theta[n.synapses()].any()
    assert learner.weights.shape == n.theta.shape and not learner.weights[~n.synapses()].any()


@pytest.mark.parametrize("hidden", [0, H])
def test_cma_es_with_a_fixed_neuron_has_half_the_parameters(hidden):
    n = _network(hidden)
    learner = learners.CMAES(n, learners.Softmax(1.0), seed=0, fixed_neuron=True)
    assert learner.es.N == int(n.synapses().sum()) // 2  # binary populations: one of two neurons
    for _ in range(learner.es.popsize + 1):
        learner.act(OBS)
        learner.observe(-1.0, last=True)
        for c in n.connections:
            block = n.theta[c.rows, c.cols]
            assert not block[:, 0::2].any() and block[:, 1::2].all()  # the first neuron's potential stays 0
    for c in n.connections:  # the distribution mean too: the weights a run file stores
        assert not learner.weights[c.rows, c.cols][:, 0::2].any()


def _tiny(methods, episodes=30):
    return dict(domain="reach", task="complex_xor", task_kwargs={"n_links": 2, "n_state_bits": 3}, runs=1,
                episodes=episodes, seed=2, methods=methods)


def test_hidden_zero_or_absent_is_the_two_layer_network_bit_for_bit(tmp_path):
    results = []
    for k, extra in enumerate([{}, {"hidden": 0}]):
        spec = spec_lib.parse_spec(_tiny([{"name": "VF global", "learner": "vf_global", **extra}]))
        runner.run_spec(spec, tmp_path / str(k), workers=1, progress_bar=False)
        with np.load(tmp_path / str(k) / "runs" / "vf_global" / "run_0.npz") as z:
            results.append({key: z[key] for key in z.files if key != "wall_time"})
    assert results[0].keys() == results[1].keys()
    assert all(np.array_equal(results[0][key], results[1][key]) for key in results[0])


@pytest.mark.parametrize("learner", ["vf_global", "vf_local", "reinforce", "cma_es", "vf_global_explore"])
def test_every_learner_runs_a_hidden_layer(tmp_path, learner):
    spec = spec_lib.parse_spec(_tiny([{"learner": learner, "hidden": 2}], episodes=12))
    runner.run_spec(spec, tmp_path, workers=1, progress_bar=False)
    with np.load(tmp_path / "runs" / spec.methods[0].slug / "run_0.npz") as z:
        n_state, n_action = 6, 8  # 3 binary state populations; 2 links = 4 binary action populations
        assert z["snapshots"].shape == (3, n_state + 4, 4 + n_action)  # episodes 1, 10 and the last


@pytest.mark.parametrize("hidden, message", [
    (-1, r"methods\[0\].hidden: must be >= 0, got -1"),
    (1.5, r"methods\[0\].hidden: must be an integer, got 1.5"),
    (True, r"methods\[0\].hidden: must be an integer, got True"),
    ("2", r"methods\[0\].hidden: must be an integer, got '2'"),
])
def test_bad_hidden_fails_before_any_work(tmp_path, hidden, message):
    with pytest.raises(spec_lib.SpecError, match=message):
        spec_lib.parse_spec(_tiny([{"learner": "vf_global", "hidden": hidden}]))


def test_hidden_on_a_learner_that_cannot_use_it_names_the_field(monkeypatch):
    class TwoLayerOnly(learners.VFGlobal):
        PARAMS = {k: v for k, v in learners.VFGlobal.PARAMS.items() if k != "hidden"}

    monkeypatch.setitem(learners.REGISTRY, "two_layer_only", TwoLayerOnly)
    with pytest.raises(spec_lib.SpecError, match=r"methods\[0\].hidden: two_layer_only does not use hidden"):
        spec_lib.parse_spec(_tiny([{"learner": "two_layer_only", "hidden": 2}]))


def test_hidden_alpha_needs_a_hidden_layer():
    with pytest.raises(spec_lib.SpecError, match=r"methods\[0\]: hidden_alpha is the learning rate of the state "
                                                 r"-> hidden synapses; it needs hidden > 0"):
        spec_lib.parse_spec(_tiny([{"learner": "vf_local", "hidden_alpha": 0.01}]))
    with pytest.raises(spec_lib.SpecError, match=r"methods\[0\].hidden_alpha: must be >= 0"):
        spec_lib.parse_spec(_tiny([{"learner": "vf_global", "hidden": 2, "hidden_alpha": -0.1}]))


def test_fixed_neuron_must_be_a_flag():
    with pytest.raises(spec_lib.SpecError, match=r"methods\[0\].fixed_neuron: must be true or false, got 1"):
        spec_lib.parse_spec(_tiny([{"learner": "cma_es", "fixed_neuron": 1}]))
    with pytest.raises(spec_lib.SpecError, match=r"methods\[0\].fixed_neuron: vf_global does not use fixed_neuron"):
        spec_lib.parse_spec(_tiny([{"learner": "vf_global", "fixed_neuron": True}]))


def test_resumed_runs_equal_plain_ones_with_a_hidden_layer(tmp_path, monkeypatch):
    """Hidden-layer methods (and vf_global_explore's beta schedule, crossing the stops) give the same
    run files stopped at episode boundaries and resumed as in one plain job."""
    from runs import arrays, assert_same_arrays, stop_after

    data = _tiny([{"learner": "vf_global", "hidden": 2, "hidden_alpha": 0.05},
                  {"learner": "vf_global_explore", "hidden": 2, "beta_start": 1.0, "beta": 5.0,
                   "beta_ramp": [10, 40], "kappa": 0.5}, {"learner": "cma_es", "hidden": 2, "fixed_neuron": True}],
                 episodes=60)
    spec = spec_lib.parse_spec(data, name="tiny")
    runner.run_spec(spec, tmp_path / "plain", workers=1, progress_bar=False)
    expected = arrays(tmp_path / "plain", spec)
    monkeypatch.setattr(runner, "CHECK_SECONDS", -1.0)  # look for a stop request after every episode
    out = tmp_path / "stopped"
    runner.prepare(spec, out, resume=False)
    for k in range(len(spec.methods)):
        for stop_at in (7, 25):
            with pytest.raises(runner.Interrupted):
                runner.run_job(spec, k, 0, out, should_stop=stop_after(stop_at))
        assert runner.run_job(spec, k, 0, out) == "done"
    assert_same_arrays(expected, arrays(out, spec))


def test_traces_on_a_hidden_layer_are_refused_before_any_work():
    # gamma > 0 needs the two-layer network (its traces are over state x action synapses)
    with pytest.raises(ValueError, match=r"methods\[0\]: gamma = 0.9 \(eligibility traces\) needs the two-layer"):
        spec_lib.parse_spec({"domain": "reach", "task": "complex_xor", "runs": 1, "episodes": 10,
                             "methods": [{"learner": "vf_global", "hidden": 4, "gamma": 0.9}]}, name="bad")
