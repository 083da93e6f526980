"""A method's runs in lockstep: the thesis's three rules (``hebbian``) on many runs at once.

A decision of one Hebbian learner is a handful of numpy calls on small arrays (the potentials,
the softmax, the draw, the update), each costing more in Python than in arithmetic. Here the
learners of several runs of one method keep their weights as rows of one array with a leading
run axis, and each of those calls is made once for all of them. Each run keeps its own random
stream (its learner's Generator draws its own numbers, in its own order), and every value is
computed by the same operations in the same order as ``Hebbian.act``/``observe`` (and
``traces``' subclasses) do: the run files are those of the runs one by one (the golden test and
tests/test_runner.py guard it).

Supported: ``vf_global`` and ``vf_local`` (one-step, or with traces: ``learners.traces``) and
``reinforce``, without a hidden layer, softmax or epsilon-greedy (``supports``); any other learner
runs alone, as before. The traced rules' eligibility traces are dense here, an array of the
weights' shape per run, decayed, dropped below ``traces.TRACE_FLOOR`` and applied only where a
run's own sparse traces would be non-zero, so each weight gets the same sums.
"""

from __future__ import annotations

import numpy as np

from snn_arm import network as net
from snn_arm.learners import traces
from snn_arm.learners.activation import Softmax
from snn_arm.learners.hebbian import Reinforce, VFGlobal, VFLocal

# The learner classes of the entry points, by exact class (a subclass may change what a decision does).
RULES = (traces.VFGlobal, traces.VFLocal, Reinforce)


def supports(learner) -> bool:
    """Whether ``learner`` can join a lockstep group: one of RULES, two-layer."""
    return type(learner) in RULES and not learner.network.hidden


def _discounts(learner) -> tuple[float, float]:
    return getattr(learner, "gamma", 0.0), getattr(learner, "lam", 0.0)


def key(learner):
    """Learners with the same key can share a group: the same rule, activation, learning rate and
    discounts."""
    return type(learner), learner.activation, learner.alpha, _discounts(learner), learner.network.theta.shape


class Lockstep:
    """The learners (``supports`` each, one ``key``) of several runs, acting and learning together.

    Their weights become views into one (runs, state neurons, action neurons) array, so each
    learner (its ``weights``, ``state``, ``restore``, greedy policy) stays what it was.
    """

    def __init__(self, learners):
        learners = list(learners)
        if not learners or not all(supports(lr) for lr in learners) or len({key(lr) for lr in learners}) != 1:
            raise ValueError("a lockstep group takes learners of one supported rule with the same settings")
        self.learners = learners
        first = learners[0]
        self.network, self.rule, self.activation, self.alpha = first.network, type(first), first.activation, \
            first.alpha
        self.theta = np.stack([lr.network.theta for lr in learners])
        for i, lr in enumerate(learners):
            lr.network.theta = self.theta[i]
        network = self.network
        self._firsts = network.population_size * np.arange(network.n_populations)
        self.runs = self._s = self._a = self._u = self._rho = None
        self.gamma, self.lam = _discounts(first)
        if self.gamma > 0:  # every run at an episode boundary: no trace, no delta waiting
            self._e = np.zeros_like(self.theta)                      # e_ij of each run
            self._kept = np.zeros(self.theta.shape[:2], bool)          # rows of a run's non-zero traces
            self._last = np.zeros(self.theta.shape[:2], np.int64)     # the step each row was last active
            self._count = np.zeros(len(learners), np.int64)           # each run's decays so far
            self._waiting = np.zeros(len(learners), bool)             # r - Q(s, a) kept for gamma Q(s', a')
            self._pending = np.zeros((len(learners), network.n_populations) if issubclass(self.rule, VFLocal)
                                     else len(learners))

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
        network = self.network
        s = network.states(observations)                                # (R, k) active state neurons
        u = self._potentials(runs, s)
        winners, rho = self._choose(runs, u)
        a = self._firsts + winners
        if self.gamma > 0:
            self._before_step(runs, s, a, u)
        self.runs, self._s, self._a, self._u, self._rho = runs, s, a, u, rho
        return (winners + network.action_low).astype(network.action_dtype)

    def _before_step(self, runs, s, a, u) -> None:
        """traces.VFGlobal/VFLocal.act after the draw: the waiting deltas plus gamma Q(s, a) learnt
        (u then recomputed under the new weights), the traces decayed and replaced at (s, a)."""
        waiting = np.flatnonzero(self._waiting[runs])
        if waiting.size:
            q = self._q(u[waiting].reshape(len(waiting), -1), a[waiting])
            self._learn(runs[waiting], self._pending[runs[waiting]] + self.gamma * q)
            u[waiting] = self._potentials(runs[waiting], s[waiting])
        factor = self.gamma * self.lam
        self._count[runs] += 1
        r, i = np.nonzero(self._kept[runs])  # the rows of non-zero traces, as traces.Traces.decay keeps them
        kept = runs[r]
        self._e[kept, i] *= factor
        if factor < 1:  # rows inactive for so long that they fell below the floor
            old = self._count[kept] - self._last[kept, i] > np.log(traces.TRACE_FLOOR) / np.log(max(factor, 1e-300))
            self._e[kept[old], i[old]] = 0.0
            self._kept[kept[old], i[old]] = False
        self._last[runs[:, None], s] = self._count[runs][:, None]
        self._kept[runs[:, None], s] = True
        self._e[runs[:, None, None], s[:, :, None], a[:, None, :]] = 1.0

    def _drop(self, runs, rows) -> None:
        """Zeroes the traces of ``rows`` (a (len(runs), state neurons) mask)."""
        r, i = np.nonzero(rows)
        self._e[runs[r], i] = 0.0
        self._kept[runs[r], i] = False

    def _q(self, u, a):
        """Q(s, a) of each run from its potentials (runs, action neurons): the winners' sum (VF
        global) or each population's winner (VF local)."""
        q = u[np.arange(len(u))[:, None], a]
        return q if issubclass(self.rule, VFLocal) else q.sum(axis=1)

    def _learn(self, runs, delta) -> None:
        """dtheta_ij = alpha delta_{p(j)} e_ij on each run's kept rows (traces.Traces.apply)."""
        step = self.alpha * delta
        step = np.repeat(step, self.network.population_size, axis=1) if step.ndim == 2 else step[:, None]
        r, i = np.nonzero(self._kept[runs])
        self.theta[runs[r], i] += step[r] * self._e[runs[r], i]

    def observe(self, rewards: np.ndarray, last=None, next_observations=None, cut=None) -> None:
        """Each acting run's update (eq. 4.3, 4.5 or 4.8) from its reward (one per run of ``act``).
        With traces also ``last`` (the episode ended) and, where the time limit ``cut`` it off,
        the ``next_observations`` (rows of those runs) that the TD target bootstraps from."""
        if self.gamma > 0:
            return self._observe_traced(rewards, np.asarray(last, bool), next_observations, cut)
        runs, s, a, alpha = self.runs, self._s, self._a, self.alpha
        u = self._u.reshape(len(runs), -1)
        rows = np.arange(len(runs))[:, None]
        if issubclass(self.rule, Reinforce):
            a_minus_rho = -self._rho.reshape(len(runs), -1)
            a_minus_rho[rows, a] += 1.0
            self.theta[runs[:, None], s] += (alpha * a_minus_rho * rewards[:, None])[:, None, :]
            return
        if issubclass(self.rule, VFGlobal):
            delta = (alpha * (rewards - u[rows, a].sum(axis=1)))[:, None, None]
        else:
            assert issubclass(self.rule, VFLocal)
            delta = (alpha * (rewards[:, None] - u[rows, a]))[:, None, :]
        self.theta[runs[:, None, None], s[:, :, None], a[:, None, :]] += delta

    def _observe_traced(self, rewards, last, next_observations, cut) -> None:
        """traces.VFGlobal/VFLocal.observe: delta = r - Q(s, a) (+ gamma Q(s', a') where cut off),
        learnt now after the last step, else kept for the next act."""
        runs = self.runs
        q = self._q(self._u.reshape(len(runs), -1), self._a)
        delta = (rewards[:, None] if q.ndim == 2 else rewards) - q
        cut = np.flatnonzero(cut) if cut is not None else np.empty(0, np.intp)
        if cut.size:
            s = self.network.states({k: v[cut] for k, v in next_observations.items()})
            u = self._potentials(runs[cut], s)
            winners, _ = self._choose(runs[cut], u)  # a' drawn as the next act would
            delta[cut] += self.gamma * self._q(u.reshape(len(cut), -1), self._firsts + winners)
        self._waiting[runs] = ~last
        self._pending[runs[~last]] = delta[~last]
        if last.any():
            self._learn(runs[last], delta[last])
            self._drop(runs[last], self._kept[runs[last]])
