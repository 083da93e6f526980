"""A method's runs in lockstep: the thesis's rules (``hebbian``, ``traces``) and the actor-critic on many runs at once.

A decision of one Hebbian learner is a handful of numpy calls on small arrays (the potentials, the
softmax, the draw, the update), each costing more in Python than in arithmetic. Here the learners of
several runs of one method keep their weights as rows of one array with a leading run axis, and each
of those calls is made once for all of them. Each run keeps its own random stream (its learner's
Generator draws its own numbers, in its own order), and every value is computed by the same
operations in the same order as the learner's own ``act``/``observe`` do: the run files are those of
the runs one by one (the golden test and tests/test_runner.py guard it).

Supported: ``vf_global`` and ``vf_local`` (one-step, or with traces: ``learners.traces``),
``reinforce``, ``reinforce_mc`` and ``actor_critic``, without a hidden layer, softmax or epsilon-greedy
(``supports``); any other learner runs alone, as before. Eligibility traces are dense here, an array
of the weights' shape per run (``RunTraces``), decayed, dropped below ``traces.TRACE_FLOOR`` and
applied only where a run's own sparse traces would be non-zero, so each weight gets the same sums.
"""

from __future__ import annotations

import numpy as np

from snn_arm import network as net
from snn_arm.learners import traces
from snn_arm.learners.activation import Softmax
from snn_arm.learners.actor_critic import ActorCritic
from snn_arm.learners.hebbian import Reinforce, VFGlobal, VFLocal
from snn_arm.learners.reinforce_mc import ReinforceMC, learn_episode

# The learner classes of the entry points, by exact class (a subclass may change what a decision does).
RULES = (traces.VFGlobal, traces.VFLocal, Reinforce, ActorCritic, ReinforceMC)


def supports(learner) -> bool:
    """Whether ``learner`` can join a lockstep group: one of RULES, two-layer."""
    return type(learner) in RULES and not learner.network.hidden


def key(learner):
    """Learners with the same key can share a group: the same rule, activation, learning rates and
    discounts."""
    return (type(learner), learner.activation, learner.alpha, getattr(learner, "alpha_critic", None),
            getattr(learner, "gamma", 0.0), getattr(learner, "lam", 0.0), learner.network.theta.shape)


def group(learners) -> "Lockstep":
    """The lockstep group of ``learners`` (``supports`` each, one ``key``)."""
    learners = list(learners)
    if not learners or not all(supports(lr) for lr in learners) or len({key(lr) for lr in learners}) != 1:
        raise ValueError("a lockstep group takes learners of one supported rule with the same settings")
    if type(learners[0]) is ActorCritic:
        return ActorCriticLockstep(learners)
    if type(learners[0]) is ReinforceMC:
        return ReinforceMCLockstep(learners)
    return TracedVFLockstep(learners) if getattr(learners[0], "gamma", 0) > 0 else Lockstep(learners)


class RunTraces:
    """``traces.Traces`` of each run of a group, dense: e (runs, state neurons, post-synaptic
    neurons). A row is kept (non-zero) from its last activity until it decays below the floor or
    the episode ends, as there; every operation touches the kept rows only."""

    def __init__(self, n_runs: int, n_state: int, n_post: int):
        self.e = np.zeros((n_runs, n_state, n_post))
        self.kept = np.zeros((n_runs, n_state), bool)
        self.last = np.zeros((n_runs, n_state), np.int64)  # the step at which each row was last active
        self.count = np.zeros(n_runs, np.int64)            # each run's decays so far

    def decay(self, runs, factor: float) -> None:
        self.count[runs] += 1
        r, i = np.nonzero(self.kept[runs])
        kept = runs[r]
        self.e[kept, i] *= factor
        if factor < 1:  # rows inactive for so long that they fell below the floor
            old = self.count[kept] - self.last[kept, i] > np.log(traces.TRACE_FLOOR) / np.log(max(factor, 1e-300))
            self.e[kept[old], i[old]] = 0.0
            self.kept[kept[old], i[old]] = False

    def _visit(self, runs, s) -> None:
        self.last[runs[:, None], s] = self.count[runs][:, None]
        self.kept[runs[:, None], s] = True

    def replace(self, runs, s, a) -> None:
        """e_ij = 1 for each run's active state neurons ``s`` (rows) and winners ``a`` (rows)."""
        self._visit(runs, s)
        self.e[runs[:, None, None], s[:, :, None], a[:, None, :]] = 1.0

    def accumulate(self, runs, s, x) -> None:
        """e_ij += x_j for each run's active state neurons ``s`` (``x``: a row per run)."""
        self._visit(runs, s)
        self.e[runs[:, None], s] += x[:, None, :]

    def apply(self, weights, runs, step) -> None:
        """weights_ij += step_j e_ij of each run (``step``: (runs, post-synaptic neurons) or (runs, 1))."""
        r, i = np.nonzero(self.kept[runs])
        weights[runs[r], i] += step[r] * self.e[runs[r], i]

    def clear(self, runs) -> None:
        r, i = np.nonzero(self.kept[runs])
        self.e[runs[r], i] = 0.0
        self.kept[runs[r], i] = False


class Lockstep:
    """The learners of several runs, acting and learning together: the one-step rules (eq. 4.3,
    4.5, 4.8); the subclasses add traces.

    Their weights become views into one (runs, state neurons, action neurons) array, so each
    learner (its ``weights``, ``state``, ``restore``, greedy policy) stays what it was.
    """

    def __init__(self, learners):
        self.learners = learners
        first = learners[0]
        self.network, self.rule, self.activation, self.alpha = first.network, type(first), first.activation, \
            first.alpha
        self.gamma, self.lam = getattr(first, "gamma", 0.0), getattr(first, "lam", 0.0)
        self.theta = np.stack([lr.network.theta for lr in learners])
        for i, lr in enumerate(learners):
            lr.network.theta = self.theta[i]
        network = self.network
        self._firsts = network.population_size * np.arange(network.n_populations)
        self.runs = self._s = self._a = self._u = self._rho = None

    def _potentials(self, runs, s):
        """u_j = sum_i s_i theta_ij of each run, shaped (runs, populations, neurons per population)."""
        network = self.network
        u = self.theta[runs[:, None], s].sum(axis=1)
        return u.reshape(len(runs), network.n_populations, network.population_size)

    def _choose(self, runs, u):
        """(winners, rho) of each run, each drawing from its own learner's Generator as it would alone."""
        network = self.network
        if isinstance(self.activation, Softmax):
            rho = net.softmax(u, self.activation.beta)
            cumulative = np.cumsum(rho, axis=2)
            r = np.empty((len(runs), network.n_populations, 1))
            for row, i in zip(r, runs.tolist()):  # each run's own stream, as net.sample draws it
                self.learners[i].rng.random(out=row)
            r *= cumulative[:, :, -1:]
            return np.minimum((cumulative <= r).sum(axis=2), network.population_size - 1), rho
        return np.stack([self.learners[i].activation.choose(ui, self.learners[i].rng)[0]
                         for ui, i in zip(u, runs.tolist())]), None

    def act(self, runs: np.ndarray, observations: dict) -> np.ndarray:
        """The actions (len(runs), action bits) of the group's runs ``runs`` (indices into the
        group) for their observations (each entry stacked, one row per run of ``runs``)."""
        return self._decide(runs, self.network.states(observations))  # (R, k) active state neurons

    def _decide(self, runs, s):
        """The actions of the runs whose active state neurons are ``s``; their activity kept for ``observe``."""
        u = self._potentials(runs, s)
        winners, rho = self._choose(runs, u)
        self.runs, self._s, self._a, self._u, self._rho = runs, s, self._firsts + winners, u, rho
        return (winners + self.network.action_low).astype(self.network.action_dtype)

    def _a_minus_rho(self):
        """a_j - rho_j of each acting run's last decision (softmax): eq. 4.3's factor."""
        a_minus_rho = -self._rho.reshape(len(self.runs), -1)
        a_minus_rho[np.arange(len(self.runs))[:, None], self._a] += 1.0
        return a_minus_rho

    def observe(self, rewards: np.ndarray, last=None, next_observations=None, cut=None) -> None:
        """Each acting run's update from its reward (one per run of ``act``). The subclasses with
        traces also need ``last`` (the episode ended) and, where the time limit ``cut`` it off,
        the ``next_observations`` (rows of those runs) that the TD target bootstraps from."""
        runs, s, a, alpha = self.runs, self._s, self._a, self.alpha
        u = self._u.reshape(len(runs), -1)
        rows = np.arange(len(runs))[:, None]
        if issubclass(self.rule, Reinforce):
            self.theta[runs[:, None], s] += (alpha * self._a_minus_rho() * rewards[:, None])[:, None, :]
            return
        if issubclass(self.rule, VFGlobal):
            delta = (alpha * (rewards - u[rows, a].sum(axis=1)))[:, None, None]
        else:
            assert issubclass(self.rule, VFLocal)
            delta = (alpha * (rewards[:, None] - u[rows, a]))[:, None, :]
        self.theta[runs[:, None, None], s[:, :, None], a[:, None, :]] += delta


class _TDLockstep(Lockstep):
    """The learners whose TD error waits for the next decision's value (``traces.learn_or_keep``):
    ``_traces`` (their ``RunTraces``) and ``_learn`` are the subclass's."""

    def __init__(self, learners, pending_shape=()):
        super().__init__(learners)
        self._waiting = np.zeros(len(learners), bool)  # a delta kept for gamma Q(s') (none at an episode boundary)
        self._pending = np.zeros((len(learners), *pending_shape))

    def _cut(self, cut):
        return np.flatnonzero(cut) if cut is not None and self.gamma > 0 else np.empty(0, np.intp)

    def _keep_or_learn(self, delta, last) -> None:
        """traces.learn_or_keep for each acting run: learn now after the last step (or with gamma 0),
        else keep delta for the next act; the last step's traces cleared."""
        runs = self.runs
        keep = ~last if self.gamma > 0 else np.zeros(len(runs), bool)
        self._waiting[runs] = keep
        self._pending[runs[keep]] = delta[keep]
        if (~keep).any():
            self._learn(runs[~keep], delta[~keep])
        for t in self._traces:
            t.clear(runs[last])


class TracedVFLockstep(_TDLockstep):
    """``traces.VFGlobal``/``VFLocal`` at gamma > 0: SARSA(lambda) on the distributed Q."""

    def __init__(self, learners):
        network = learners[0].network  # VF local: a delta per action population
        super().__init__(learners, (network.n_populations,) if isinstance(learners[0], VFLocal) else ())
        self.traces = RunTraces(len(learners), network.n_state, network.n_action)
        self._traces = (self.traces,)

    def act(self, runs, observations):
        action = super().act(runs, observations)
        s, a, u = self._s, self._a, self._u
        waiting = np.flatnonzero(self._waiting[runs])
        if waiting.size:  # delta + gamma Q(s, a) learnt; u again under the new weights
            q = self._q(u[waiting].reshape(len(waiting), -1), a[waiting])
            self._learn(runs[waiting], self._pending[runs[waiting]] + self.gamma * q)
            u[waiting] = self._potentials(runs[waiting], s[waiting])
        self.traces.decay(runs, self.gamma * self.lam)
        self.traces.replace(runs, s, a)
        return action

    def _q(self, u, a):
        """Q(s, a) of each run from its potentials (runs, action neurons): the winners' sum (VF
        global) or each population's winner (VF local)."""
        q = u[np.arange(len(u))[:, None], a]
        return q if issubclass(self.rule, VFLocal) else q.sum(axis=1)

    def _learn(self, runs, delta) -> None:
        """dtheta_ij = alpha delta_{p(j)} e_ij."""
        step = self.alpha * delta
        step = np.repeat(step, self.network.population_size, axis=1) if step.ndim == 2 else step[:, None]
        self.traces.apply(self.theta, runs, step)

    def observe(self, rewards, last=None, next_observations=None, cut=None) -> None:
        """delta = r - Q(s, a), plus gamma Q(s', a') where cut off (a' drawn as the next act would)."""
        runs = self.runs
        q = self._q(self._u.reshape(len(runs), -1), self._a)
        delta = (rewards[:, None] if q.ndim == 2 else rewards) - q
        cut = self._cut(cut)
        if cut.size:
            s = self.network.states({k: v[cut] for k, v in next_observations.items()})
            u = self._potentials(runs[cut], s)
            winners, _ = self._choose(runs[cut], u)
            delta[cut] += self.gamma * self._q(u.reshape(len(cut), -1), self._firsts + winners)
        self._keep_or_learn(delta, np.asarray(last, bool))


class ActorCriticLockstep(_TDLockstep):
    """``actor_critic.ActorCritic``: each run's critic weights also views into one array."""

    def __init__(self, learners):
        super().__init__(learners)
        network, n = self.network, len(learners)
        self.alpha_critic = learners[0].alpha_critic
        self.critic = np.stack([lr.critic_weights for lr in learners])
        for i, lr in enumerate(learners):
            lr.critic_weights = self.critic[i]
        self.critic_traces = RunTraces(n, network.n_state, 1)
        self.actor_traces = RunTraces(n, network.n_state, network.n_action)
        self._traces = (self.critic_traces, self.actor_traces)

    def _value(self, runs, s):
        """V(s) = sum_i s_i w_i of each run."""
        return self.critic[runs[:, None], s, 0].sum(axis=1)

    def _learn(self, runs, delta) -> None:
        self.critic_traces.apply(self.critic, runs, (self.alpha_critic * delta)[:, None])
        self.actor_traces.apply(self.theta, runs, (self.alpha * delta)[:, None])

    def act(self, runs, observations):
        s = self.network.states(observations)
        waiting = np.flatnonzero(self._waiting[runs])
        if waiting.size:  # delta + gamma V(s) learnt before this decision's potentials
            self._learn(runs[waiting], self._pending[runs[waiting]] + self.gamma * self._value(runs[waiting],
                                                                                                 s[waiting]))
        action = self._decide(runs, s)
        decay = self.gamma * self.lam
        self.critic_traces.decay(runs, decay)
        self.critic_traces.replace(runs, s, np.zeros((len(runs), 1), np.intp))
        self.actor_traces.decay(runs, decay)
        self.actor_traces.accumulate(runs, s, self._a_minus_rho())
        return action

    def observe(self, rewards, last=None, next_observations=None, cut=None) -> None:
        """delta = r - V(s), plus gamma V(s') where cut off."""
        runs = self.runs
        delta = rewards - self._value(runs, self._s)
        cut = self._cut(cut)
        if cut.size:
            s = self.network.states({k: v[cut] for k, v in next_observations.items()})
            delta[cut] += self.gamma * self._value(runs[cut], s)
        self._keep_or_learn(delta, np.asarray(last, bool))


class ReinforceMCLockstep(Lockstep):
    """``reinforce_mc.ReinforceMC``: each run's episode remembered, and learnt at its own end."""

    def __init__(self, learners):
        super().__init__(learners)
        self._episodes = [[] for _ in learners]  # (s, a - rho) per step of each run's episode
        self._rewards = [[] for _ in learners]

    def act(self, runs, observations):
        action = super().act(runs, observations)
        for i, s, x in zip(runs.tolist(), self._s, self._a_minus_rho()):
            self._episodes[i].append((s, x))
        return action

    def observe(self, rewards, last=None, next_observations=None, cut=None) -> None:
        """The rewards kept; a run whose episode ended learns from its returns (no bootstrap: Monte Carlo)."""
        for i, reward, ended in zip(self.runs.tolist(), rewards, np.asarray(last, bool).tolist()):
            self._rewards[i].append(reward)
            if ended:
                learn_episode(self.theta[i], self._episodes[i], self._rewards[i], self.alpha, self.gamma)
                self._episodes[i], self._rewards[i] = [], []
