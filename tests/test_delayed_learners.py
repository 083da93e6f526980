"""The learners for delayed rewards: each against its equation on hand-computed steps, the
gamma = 0 reduction to the thesis's rules bit for bit, and their input errors."""

import numpy as np
import pytest
from dm_env import specs

from snn_arm import learners, runner
from snn_arm import network as net
from snn_arm import spec as spec_lib
from snn_arm.learners import hebbian, traces
from snn_arm.suite import control


def _network(n_states, n_populations):
    return net.Network({"s": specs.DiscreteArray(n_states)}, specs.BoundedArray((n_populations,), np.int8, 0, 1))


def _s(i):
    return {"s": np.int64(i)}


def test_vf_global_traces_by_hand():
    # theta rows: state 0 -> greedy neuron 0 (u 1), state 1 -> neuron 1 (u 2), state 2 -> neuron 0 (u 0.5).
    network = _network(3, 1)
    network.theta[:] = [[1.0, 0.0], [0.0, 2.0], [0.5, 0.0]]
    learner = traces.VFGlobal(network, learners.EpsilonGreedy(0.0), alpha=0.1, gamma=0.9, lam=0.5, seed=0)
    assert learner.act(_s(0)).tolist() == [0]
    learner.observe(1.0, last=False)        # waits for Q(s', a'): r - Q(s, a) = 1 - 1 = 0
    assert network.theta[0, 0] == 1.0
    assert learner.act(_s(1)).tolist() == [1]
    # delta = 0 + 0.9 * 2 = 1.8; e(0, 0) = 1: theta(0, 0) = 1 + 0.1 * 1.8
    assert network.theta[0, 0] == pytest.approx(1.18)
    learner.observe(0.0, last=False)        # 0 - 2 = -2
    assert learner.act(_s(2)).tolist() == [0]
    # delta = -2 + 0.9 * 0.5 = -1.55; e(0, 0) = 0.45, e(1, 1) = 1
    assert network.theta[0, 0] == pytest.approx(1.18 - 0.155 * 0.45)
    assert network.theta[1, 1] == pytest.approx(2 - 0.155)
    learner.observe(2.0, last=True)         # terminal: delta = 2 - 0.5 = 1.5; e = 0.2025, 0.45, 1
    assert network.theta == pytest.approx(np.array([[1.11025 + 0.15 * 0.2025, 0.0],
                                                    [0.0, 1.845 + 0.15 * 0.45],
                                                    [0.5 + 0.15, 0.0]]))
    assert not learner.traces.e.any()  # the next episode starts without traces


def test_vf_traces_are_replaced_not_accumulated():
    # The same synapse active at two steps: its trace is 1 again, not 1 + gamma lambda.
    network = _network(1, 1)
    network.theta[:] = [[1.0, 0.0]]
    learner = traces.VFGlobal(network, learners.EpsilonGreedy(0.0), alpha=0.1, gamma=0.5, lam=1.0, seed=0)
    learner.act(_s(0))
    learner.observe(0.0, last=False)        # 0 - 1
    learner.act(_s(0))                      # delta = -1 + 0.5 * 1: theta = 1 - 0.05
    learner.observe(1.0, last=True)         # delta = 1 - 0.95 = 0.05 on e = 1
    assert network.theta[0, 0] == pytest.approx(0.95 + 0.1 * 0.05 * 1.0)


def test_vf_local_traces_have_one_td_error_per_population():
    # Two binary populations; state 0 picks neurons (0, 3), state 1 picks (1, 2).
    network = _network(2, 2)
    network.theta[:] = [[1.0, 0.0, 0.0, 3.0], [0.0, 2.0, 1.0, 0.0]]
    learner = traces.VFLocal(network, learners.EpsilonGreedy(0.0), alpha=0.1, gamma=0.5, lam=1.0, seed=0)
    assert learner.act(_s(0)).tolist() == [0, 1]
    learner.observe(1.0, last=False)        # per population: 1 - 1 = 0 and 1 - 3 = -2
    assert learner.act(_s(1)).tolist() == [1, 0]
    # deltas: 0 + 0.5 * 2 = 1 and -2 + 0.5 * 1 = -1.5, on e(0, 0) = e(0, 3) = 1
    assert network.theta[0].tolist() == pytest.approx([1.1, 0.0, 0.0, 2.85])
    learner.observe(0.0, last=True)         # deltas 0 - 2 = -2, 0 - 1 = -1; e rows 0: 0.5, rows 1: 1
    assert network.theta == pytest.approx(np.array([[1.1 - 0.1, 0.0, 0.0, 2.85 - 0.05],
                                                    [0.0, 2 - 0.2, 1 - 0.1, 0.0]]))


def test_actor_critic_by_hand():
    network = _network(2, 1)
    learner = learners.ActorCritic(network, learners.Softmax(1.0), alpha=0.1, alpha_critic=0.2, gamma=0.9, lam=0.5,
                                   seed=3)
    a0 = int(learner.act(_s(0))[0])        # theta = 0: rho = (0.5, 0.5)
    learner.observe(1.0, last=False)
    a1 = int(learner.act(_s(1))[0])        # delta = 1 + 0.9 V(s1) - V(s0) = 1
    learner.observe(2.0, last=True)        # delta = 2 - V(s1) = 2, traces z(0) = 0.45, z(1) = 1
    grad0, grad1 = np.eye(2)[a0] - 0.5, np.eye(2)[a1] - 0.5     # a - rho of each step
    assert learner.critic_weights[:, 0] == pytest.approx([0.2 * 1 + 0.2 * 2 * 0.45, 0.2 * 2 * 1])
    assert network.theta[0] == pytest.approx(0.1 * 1 * grad0 + 0.1 * 2 * 0.45 * grad0)
    assert network.theta[1] == pytest.approx(0.1 * 2 * grad1)
    assert learner.weights is network.theta


def test_actor_critic_actor_trace_accumulates_in_one_state():
    # Staying in state 0: the actor's trace sums gamma lambda-discounted (a - rho) of both steps.
    network = _network(1, 1)
    learner = learners.ActorCritic(network, learners.Softmax(1.0), alpha=1.0, alpha_critic=0.0, gamma=0.5, lam=1.0,
                                   seed=0)
    a0 = int(learner.act(_s(0))[0])
    learner.observe(0.0, last=False)
    a1 = int(learner.act(_s(0))[0])         # delta of step 0 is 0: nothing learned yet
    assert not network.theta.any()
    learner.observe(1.0, last=True)         # delta = 1 on e = 0.5 (a0 - rho) + (a1 - rho)
    assert network.theta[0] == pytest.approx(0.5 * (np.eye(2)[a0] - 0.5) + (np.eye(2)[a1] - 0.5))


def test_reinforce_mc_is_the_return_weighted_likelihood_gradient():
    network = _network(3, 2)
    rng = np.random.default_rng(0)
    network.theta[:] = rng.normal(size=network.theta.shape)
    theta0 = network.theta.copy()
    beta, alpha, gamma = 2.0, 0.05, 0.5
    learner = learners.ReinforceMC(network, learners.Softmax(beta), alpha=alpha, gamma=gamma, seed=1)
    states, rewards = [0, 2, 0], [1.0, 0.0, 2.0]
    winners = []
    for t, (s, r) in enumerate(zip(states, rewards)):
        winners.append(np.asarray(learner.act(_s(s)), int))
        learner.observe(r, last=t == 2)
        if t < 2:
            assert np.array_equal(network.theta, theta0)  # nothing until the episode's end
    returns = [1 + 0.25 * 2, 0 + 0.5 * 2, 2.0]  # G_t = sum_k gamma^(k-t) r_k

    def log_pi(theta, s, w):
        rho = net.softmax(network.potentials(np.array([s]), theta), beta)
        return np.log(rho[np.arange(len(w)), w]).sum()

    expected = np.zeros_like(theta0)
    h = 1e-6
    for s, w, G in zip(states, winners, returns):
        for idx in np.ndindex(theta0.shape):
            plus, minus = theta0.copy(), theta0.copy()
            plus[idx] += h
            minus[idx] -= h
            expected[idx] += alpha / beta * G * (log_pi(plus, s, w) - log_pi(minus, s, w)) / (2 * h)
    assert np.allclose(network.theta - theta0, expected, atol=1e-8)


def _random_episodes(learner, rng, n_states, episodes=30):
    actions = []
    for _ in range(episodes):
        length = int(rng.integers(1, 6))
        for t in range(length):
            actions.append(learner.act(_s(int(rng.integers(n_states)))).tolist())
            learner.observe(float(rng.normal()), last=t == length - 1)
    return actions


@pytest.mark.parametrize("name, thesis_rule", [("vf_global", hebbian.VFGlobal), ("vf_local", hebbian.VFLocal)])
@pytest.mark.parametrize("params", [{"beta": 1.5}, {"epsilon": 0.2}, {"beta": 2.0, "gamma": 0.0, "lambda": 0.0}])
def test_gamma_zero_is_the_thesis_rule_bit_for_bit(name, thesis_rule, params):
    runs = []
    for make in (lambda n: learners.make(name, n, {"alpha": 0.3, **params}, seed=7),
                 lambda n: thesis_rule.create(n, learners.resolve(name, {"alpha": 0.3, **params}), seed=7)):
        network = _network(4, 3)
        actions = _random_episodes(make(network), np.random.default_rng(5), 4)
        runs.append((actions, network.theta.tobytes()))
    assert runs[0] == runs[1]
    assert np.frombuffer(runs[0][1]).any()


@pytest.mark.parametrize("name, thesis_rule", [("vf_global", hebbian.VFGlobal), ("vf_local", hebbian.VFLocal)])
def test_the_traces_at_a_vanishing_gamma_are_the_thesis_rule_bit_for_bit(name, thesis_rule):
    # gamma = 0 runs the thesis's rule itself; the traces' own arithmetic (replace, apply) must give
    # the same bits where nothing is left to bootstrap: one-step episodes, gamma lambda = 0.
    runs = []
    params = {"alpha": 0.3, "beta": 1.5}
    for make in (lambda n: learners.make(name, n, {**params, "gamma": 1e-300}, seed=7),
                 lambda n: thesis_rule.create(n, learners.resolve(name, params), seed=7)):
        network = _network(4, 3)
        learner, rng = make(network), np.random.default_rng(5)
        for _ in range(60):
            learner.act(_s(int(rng.integers(4))))
            learner.observe(float(rng.normal()), last=True)
        runs.append(network.theta.tobytes())
    assert runs[0] == runs[1] and np.frombuffer(runs[0]).any()


@pytest.mark.parametrize("spec_file, episodes", [("tasks/fig5_12_navigate.toml", 20),
                                                 ("tasks/fig5_3_epsilon_greedy.toml", 300)])
def test_thesis_specs_give_the_same_run_files_as_the_thesis_rules(spec_file, episodes, tmp_path, monkeypatch):
    spec = spec_lib.load_spec(spec_file, runs=1, episodes=episodes)
    runner.run_spec(spec, tmp_path / "traces", workers=1, progress_bar=False)
    monkeypatch.setitem(learners.REGISTRY, "vf_global", hebbian.VFGlobal)
    monkeypatch.setitem(learners.REGISTRY, "vf_local", hebbian.VFLocal)
    runner.run_spec(spec, tmp_path / "thesis", workers=1, progress_bar=False)
    files = sorted((tmp_path / "thesis").glob("runs/*/*.npz"))
    assert files
    for path in files:
        with np.load(path) as a, np.load(tmp_path / "traces" / path.relative_to(tmp_path / "thesis")) as b:
            for key in a.files:
                if key != "wall_time":
                    assert a[key].tobytes() == b[key].tobytes(), (path.name, key)


def test_traces_learn_what_gamma_zero_cannot():
    # A chain 0 -> 1 -> 2: only the last step is rewarded. With gamma = 0 the first step's
    # weights never move; with gamma > 0 the reward reaches them through the trace.
    for gamma, lam, moves in ((0.0, 0.0, False), (0.9, 0.8, True)):
        network = _network(3, 1)
        learner = traces.VFGlobal(network, learners.EpsilonGreedy(0.0), alpha=0.5, gamma=gamma, lam=lam, seed=0)
        for _ in range(3):
            for t in range(3):
                learner.act(_s(t))
                learner.observe(1.0 if t == 2 else 0.0, last=t == 2)
        assert bool(network.theta[0].any()) == moves


_BASE = {"domain": "navigate", "task": "default_sparse", "runs": 1, "episodes": 1}


@pytest.mark.parametrize("method, message", [
    ({"learner": "vf_global", "gamma": 1.5}, r"methods\[0\]\.gamma: must be <= 1, got 1.5"),
    ({"learner": "vf_local", "gamma": 0.9, "lambda": -0.1}, r"methods\[0\]\.lambda: must be >= 0"),
    ({"learner": "vf_global", "lambda": 0.9}, r"methods\[0\]: lambda = 0.9 has no effect with gamma = 0"),
    ({"learner": "actor_critic", "gamma": 0.0}, r"lambda = 0.9 has no effect with gamma = 0"),
    ({"learner": "cma_es", "gamma": 0.9}, r"methods\[0\]\.gamma: cma_es does not use gamma"),
    ({"learner": "cma_es", "lambda": 0.9}, r"methods\[0\]\.lambda: cma_es does not use lambda"),
    ({"learner": "reinforce", "gamma": 0.9}, r"methods\[0\]\.gamma: reinforce does not use gamma"),
    ({"learner": "reinforce_mc", "lambda": 0.5}, r"methods\[0\]\.lambda: reinforce_mc does not use lambda"),
    ({"learner": "vf_global", "alpha_critic": 0.1}, r"vf_global does not use alpha_critic"),
    ({"learner": "actor_critic", "epsilon": 0.1}, r"actor_critic does not use epsilon"),
    ({"learner": "actor_critic", "alpha_critic": -1.0}, r"methods\[0\]\.alpha_critic: must be >= 0"),
])
def test_bad_delayed_reward_params_fail_before_any_work(method, message):
    with pytest.raises(spec_lib.SpecError, match=message):
        spec_lib.parse_spec({**_BASE, "methods": [method]})


def test_thesis_specs_keep_their_resolved_params():
    # gamma and lambda are stored only when a spec gives them: the thesis specs' spec.json is unchanged.
    spec = spec_lib.load_spec("tasks/fig5_2_constant.toml")
    assert {m.name: m.params for m in spec.methods}["VF global"] == {"alpha": 0.02, "beta": 2.5}


def test_interrupted_delayed_runs_resume_to_the_same_files(tmp_path, monkeypatch):
    # dm_control's cart-pole (its initial states are the task's randomness), a decision every 50 steps, in
    # episodes of 2 s instead of 10 (4 decisions, each episode cut off by its time limit as the 10-s ones
    # are): dm_control's own Python at each of 1000 control steps was most of the test's time.
    dm_factory = control._dm_factory

    def short_episodes(domain, task):
        factory = dm_factory(domain, task)
        return lambda time_limit=2.0, random=None: factory(time_limit=time_limit, random=random)

    monkeypatch.setattr(control, "_dm_factory", short_episodes)
    spec = spec_lib.parse_spec({"domain": "cartpole", "task": "balance", "runs": 1, "episodes": 6, "eval_every": 3,
                                "eval_episodes": 1, "task_kwargs": {"repeat": 50}, "methods": [
                                    {"name": "VF global, traces", "learner": "vf_global", "gamma": 0.9,
                                     "lambda": 0.8},
                                    {"name": "Actor-critic", "learner": "actor_critic"},
                                    {"name": "REINFORCE MC", "learner": "reinforce_mc"}]}, name="tiny")

    def arrays(out):
        files = sorted(out.glob("runs/*/*.npz"))
        assert len(files) == 3
        return {(f.parent.name, k): np.load(f)[k] for f in files for k in np.load(f).files if k != "wall_time"}

    runner.run_spec(spec, tmp_path / "straight", workers=1, progress_bar=False)
    expected = arrays(tmp_path / "straight")
    monkeypatch.setattr(runner, "CHECK_SECONDS", -1.0)
    monkeypatch.setattr(runner, "CHECKPOINT_SECONDS", -1.0)  # a checkpoint after every episode
    real = runner.play_episode
    stops = {"ActorCritic": 3, "ReinforceMC": 4}  # interrupt each of these jobs at its n-th learning episode

    def flaky(env, act, observe=None, first=None):
        name = type(getattr(act, "__self__", None)).__name__
        if observe is not None and name in stops:
            stops[name] -= 1
            if stops[name] == 0:
                del stops[name]
                raise KeyboardInterrupt
        return real(env, act, observe, first)

    monkeypatch.setattr(runner, "play_episode", flaky)
    out = tmp_path / "resumed"
    for _ in range(2):
        with pytest.raises(KeyboardInterrupt):
            runner.run_spec(spec, out, workers=1, resume=True, progress_bar=False)
        assert list(out.rglob("*.ckpt"))
    monkeypatch.setattr(runner, "play_episode", real)
    runner.run_spec(spec, out, workers=1, resume=True, progress_bar=False)
    got = arrays(out)
    assert got.keys() == expected.keys()
    for key in expected:
        assert np.array_equal(expected[key], got[key]), key


# --- a time limit is not a terminal state: the TD error bootstraps gamma V(s') there ---

def test_vf_global_bootstraps_at_a_time_limit_cut_off_by_hand():
    # The episode of test_vf_global_traces_by_hand, its last step cut off by the time limit in state 1.
    network = _network(3, 1)
    network.theta[:] = [[1.0, 0.0], [0.0, 2.0], [0.5, 0.0]]
    learner = traces.VFGlobal(network, learners.EpsilonGreedy(0.0), alpha=0.1, gamma=0.9, lam=0.5, seed=0)
    for s, r in ((0, 1.0), (1, 0.0)):
        learner.act(_s(s))
        learner.observe(r, last=False)
    learner.act(_s(2))
    # theta is now [[1.11025, 0], [0, 1.845], [0.5, 0]]; s' = 1 picks neuron 1: Q(s', a') = 1.845
    learner.observe(2.0, last=True, next_observation=_s(1))
    delta = 2.0 + 0.9 * 1.845 - 0.5                         # 3.1605, not the terminal 1.5
    assert network.theta == pytest.approx(np.array([[1.11025 + 0.1 * delta * 0.2025, 0.0],
                                                    [0.0, 1.845 + 0.1 * delta * 0.45],
                                                    [0.5 + 0.1 * delta, 0.0]]))
    assert not learner.traces.e.any()


def test_actor_critic_bootstraps_at_a_time_limit_cut_off_by_hand():
    # test_actor_critic_by_hand's episode, cut off after its second step in state 0.
    network = _network(2, 1)
    learner = learners.ActorCritic(network, learners.Softmax(1.0), alpha=0.1, alpha_critic=0.2, gamma=0.9, lam=0.5,
                                   seed=3)
    a0 = int(learner.act(_s(0))[0])
    learner.observe(1.0, last=False)
    a1 = int(learner.act(_s(1))[0])        # delta = 1: V(s0) = 0.2
    learner.observe(2.0, last=True, next_observation=_s(0))
    delta = 2.0 + 0.9 * 0.2 - 0.0          # r + gamma V(s') - V(s1), not the terminal 2
    grad0, grad1 = np.eye(2)[a0] - 0.5, np.eye(2)[a1] - 0.5
    assert learner.critic_weights[:, 0] == pytest.approx([0.2 + 0.2 * delta * 0.45, 0.2 * delta])
    assert network.theta[0] == pytest.approx(0.1 * grad0 + 0.1 * delta * 0.45 * grad0)
    assert network.theta[1] == pytest.approx(0.1 * delta * grad1)


def test_gamma_0_rules_ignore_a_cut_off():
    # gamma = 0 has nothing to bootstrap: the same weights with or without the next observation.
    made = []
    for next_observation in (None, _s(1)):
        network = _network(2, 1)
        learner = traces.VFGlobal(network, learners.Softmax(2.5), alpha=0.1, seed=5)
        learner.act(_s(0))
        learner.observe(-1.0, last=True, next_observation=next_observation)
        made.append(network.theta.copy())
    assert np.array_equal(*made) and made[0].any()


class _Spy(traces.VFGlobal):
    """VF global that notes, per step, whether the runner handed it the next observation."""

    seen = []

    def observe(self, reward, last, next_observation=None):
        self.seen.append((last, next_observation is not None))
        super().observe(reward, last, next_observation)


@pytest.mark.parametrize("domain, task, kwargs", [("navigate", "default", {"max_steps": 3}),
                                                  ("reach", "constant", {"n_links": 3})])
def test_the_runner_hands_the_next_observation_only_at_a_time_limit(tmp_path, monkeypatch, domain, task, kwargs):
    monkeypatch.setitem(learners.REGISTRY, "spy", _Spy)
    monkeypatch.setattr(_Spy, "seen", [])
    data = dict(domain=domain, task=task, task_kwargs=kwargs, runs=1, episodes=6, seed=0, eval_every=6,
                eval_episodes=1, methods=[{"name": "spy", "learner": "spy", "alpha": 0.001, "gamma": 0.9}])
    spec = spec_lib.parse_spec(data, name="spy")
    runner.run_spec(spec, tmp_path, workers=1, progress_bar=False)
    run = np.load(tmp_path / "runs" / "spy" / "run_0.npz")
    # a cut-off: navigate's third decision when the task did not end it (no wall, no target);
    # reach's one decision always ends the task
    cut = (run["steps"] == kwargs.get("max_steps", 0)) & ~run["wall_hit"] & ~run["hit"]
    lasts = [given for last, given in _Spy.seen if last]
    assert len(lasts) == spec.episodes and lasts == cut.tolist()
    assert cut.any() == (domain == "navigate")
    assert not any(given for last, given in _Spy.seen if not last)
