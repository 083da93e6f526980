"""Delayed rewards for the distributed VF rules: a TD target and eligibility traces (thesis ch. 7).

The rules of eq. 4.5 and 4.8 learn from the step's own reward (gamma = 0). Here they become
SARSA(lambda) on the network's distributed Q (docs/delayed_rewards.md derives them):

    VF global:  Q(s, a) = sum_l a_l u_l         delta   = r + gamma Q(s', a') - Q(s, a)
    VF local:   Q_p(s, a) = u_{a_p}, per        delta_p = r + gamma u'_{a'_p} - u_{a_p}
                action population p
    e_ij <- 1 if s_i a_j = 1, else gamma lambda e_ij          (replacing traces)
    dtheta_ij = alpha delta_{p(j)} e_ij

After a step that ends the episode Q(s', a') = 0. A step cut off by the time limit did not end the
task: there the runner hands ``observe`` the observation s' it led to, and delta bootstraps
gamma Q(s', a') with a' sampled as the next ``act`` would (Pardo et al., "Time Limits in
Reinforcement Learning", 2018). With gamma = lambda = 0 the trace is s_i a_j and
delta is R - Q(s, a): eq. 4.5 and 4.8 exactly, updating at the same moment — so gamma = 0 runs
hebbian's rule itself, without traces to keep (the tests check that the traces give the same bits).

Replacing, not accumulating, traces: the state is the end effector's cell, and the arm
stays in one cell for many decisions; an accumulating trace would grow towards
1 / (1 - gamma lambda) there and multiply the step size alpha that eq. 4.8 was tuned with.
A replaced trace is at most 1, so no update is larger than the one-step rule's.
"""

from __future__ import annotations

import numpy as np

from snn_arm import checks
from snn_arm.learners import hebbian
from snn_arm.learners import params as P
from snn_arm.learners.activation import activation_of

THESIS_GAMMA = 0.0  # gamma and lambda when a spec leaves them out: the thesis's one-step rules
GAMMA = P.Param(P.OPTIONAL, lambda v, f: checks.number(v, f, low=0, high=1),
                f"discount of the TD target in [0, 1]; {THESIS_GAMMA:g} (the thesis) when left out")
LAMBDA = P.Param(P.OPTIONAL, lambda v, f: checks.number(v, f, low=0, high=1),
                 f"decay of the eligibility traces in [0, 1] (they decay by gamma lambda); {THESIS_GAMMA:g} "
                 "when left out")


def discounts(params: dict) -> tuple[float, float]:
    """(gamma, lambda) from resolved params; ValueError when lambda is given without a gamma > 0
    (the traces decay by gamma lambda, so lambda would change nothing)."""
    gamma, lam = float(params.get("gamma", THESIS_GAMMA)), float(params.get("lambda", THESIS_GAMMA))
    if lam > 0 and gamma == 0:
        raise ValueError(f"lambda = {lam:g} has no effect with gamma = 0 (traces decay by gamma lambda); "
                         "give gamma > 0 or lambda = 0")
    return gamma, lam


def learn_or_keep(learner, delta: float, last: bool) -> None:
    """The TD error of a step is r - V(s) (or Q) plus gamma times the next step's value, known only at
    the next ``act``: keep ``delta`` there in ``learner._pending``, or learn now after the last step
    or with gamma = 0 (nothing to add)."""
    learner._pending = None if last or learner.gamma == 0 else delta
    if learner._pending is None:
        learner._learn(delta)


TRACE_FLOOR = 1e-6  # a row whose trace has decayed below this (relative) is dropped, so a step costs what is recent


class Traces:
    """Eligibility traces ``e[i, j]`` of the synapses from state neuron i to the neurons j of a
    layer. Only rows of recently active state neurons are non-zero, and only those are decayed
    and applied: a row not active for so long that gamma lambda to that power is below
    ``TRACE_FLOOR`` is set to 0 and dropped (with gamma lambda = 1 none is)."""

    def __init__(self, n_state: int, n_post: int):
        self.e = np.zeros((n_state, n_post))
        self._kept = np.zeros(n_state, bool)
        self._last = np.zeros(n_state, np.int64)  # the step at which each row was last active
        self._step = 0
        self.rows = np.empty(0, np.intp)

    def _visit(self, s):
        self._last[s] = self._step
        if not self._kept[s].all():
            self._kept[s] = True
            self.rows = np.flatnonzero(self._kept)

    def decay(self, factor: float) -> None:
        self._step += 1
        self.e[self.rows] *= factor
        if factor < 1:
            old = self.rows[self._step - self._last[self.rows] > np.log(TRACE_FLOOR) / np.log(max(factor, 1e-300))]
            if old.size:
                self.e[old] = 0.0
                self._kept[old] = False
                self.rows = np.flatnonzero(self._kept)

    def replace(self, s, a) -> None:
        """e_ij = 1 for the active state neurons ``s`` and the winners ``a``."""
        self._visit(s)
        self.e[s[:, None], a] = 1.0

    def accumulate(self, s, x) -> None:
        """e_ij += x_j for the active state neurons ``s``."""
        self._visit(s)
        self.e[s] += x

    def apply(self, weights, step) -> None:
        """weights_ij += step_j e_ij (``step`` a number or one per post-synaptic neuron)."""
        weights[self.rows] += step * self.e[self.rows]

    def clear(self) -> None:
        self.e[self.rows] = 0.0
        self._kept[self.rows] = False
        self.rows = np.empty(0, np.intp)


class _TracedVF:
    """SARSA(lambda) on the distributed Q; the subclass says what Q is (``q``, ``per_neuron``).

    The TD error of a step needs Q(s', a'), known only when the next ``act`` has chosen a'.
    So ``observe`` keeps r - Q(s, a) and the next ``act`` adds gamma Q(s', a') and learns; after
    the last step, or with gamma = 0, there is nothing to add and ``observe`` learns at once
    (as eq. 4.5 / 4.8 do).
    """

    def __init__(self, network, activation, alpha, gamma=THESIS_GAMMA, lam=THESIS_GAMMA, seed=None,
                 hidden_alpha=None):
        if gamma > 0 and network.hidden:
            raise ValueError(f"gamma = {gamma:g} (eligibility traces) needs the two-layer network; give hidden = 0, "
                             "or gamma = 0 for the one-step rule on every computation step")
        super().__init__(network, activation, alpha, seed, hidden_alpha)
        self.gamma, self.lam = gamma, lam
        self.traces = Traces(network.n_state, network.n_action)
        self._pending = None  # r - Q(s, a) of the last step, waiting for gamma Q(s', a')

    @classmethod
    def create(cls, network, params: dict, seed=None):
        gamma, lam = discounts(params)
        return cls(network.with_hidden(P.hidden_of(params)), activation_of(params), alpha=float(params["alpha"]),
                   gamma=gamma, lam=lam, seed=seed, hidden_alpha=params.get("hidden_alpha"))

    def act(self, observation):
        action = super().act(observation)
        if self.network.hidden or self.gamma == 0:  # the one-step rule, hebbian's: no trace to keep
            return action
        step = self._steps[0]
        if self._pending is not None:
            self._learn(self._pending + self.gamma * self.q(step.u, step.a))
            # Q(s, a) for the next delta, under the new weights
            self._steps[0] = step = step._replace(u=self.network.potentials(step.s))
        self.traces.decay(self.gamma * self.lam)
        self.traces.replace(step.s, step.a)
        return action

    def observe(self, reward: float, last: bool, next_observation=None) -> None:
        if self.network.hidden or self.gamma == 0:  # eq. 4.5 / 4.8 themselves, the same bits as traces of 0
            return super().observe(reward, last)
        step = self._steps[0]
        delta = reward - self.q(step.u, step.a)
        if next_observation is not None and self.gamma > 0:  # cut off by the time limit: s' goes on
            _, (following,) = self.network.forward(next_observation, self.choose)
            delta += self.gamma * self.q(following.u, following.a)
        learn_or_keep(self, delta, last)
        if last:
            self.traces.clear()

    def _learn(self, delta) -> None:
        """dtheta_ij = alpha delta_{p(j)} e_ij."""
        self.traces.apply(self.network.theta, self.per_neuron(self.alpha * delta))

    def q(self, u, a):
        raise NotImplementedError

    def per_neuron(self, x):
        raise NotImplementedError


class VFGlobal(_TracedVF, hebbian.VFGlobal):
    """Eq. 4.8 with traces: delta = r + gamma Q(s', a') - Q(s, a), Q(s, a) = sum_l a_l u_l;
    dtheta_ij = alpha delta e_ij."""

    PARAMS = {**hebbian.VFGlobal.PARAMS, "gamma": GAMMA, "lambda": LAMBDA}

    def q(self, u, a):
        return u.reshape(-1)[a].sum()

    def per_neuron(self, x):
        return x  # one TD error for every synapse


class VFLocal(_TracedVF, hebbian.VFLocal):
    """Eq. 4.5 with traces: per action population p, delta_p = r + gamma u'_{a'_p} - u_{a_p};
    dtheta_ij = alpha delta_{p(j)} e_ij."""

    PARAMS = {**hebbian.VFLocal.PARAMS, "gamma": GAMMA, "lambda": LAMBDA}

    def q(self, u, a):
        return u.reshape(-1)[a]  # the winners' potentials, one local Q per population

    def per_neuron(self, x):
        return np.repeat(x, self.network.population_size)  # population p's delta for each of its neurons
