"""A method's runs in lockstep: the thesis's three rules (``hebbian``) on many runs at once.

A decision of one Hebbian learner is a handful of numpy calls on small arrays (the potentials,
the softmax, the draw, the update), each costing more in Python than in arithmetic. Here the
learners of several runs of one method keep their weights as rows of one array with a leading
run axis, and each of those calls is made once for all of them. Each run keeps its own random
stream (its learner's Generator draws its own numbers, in its own order), and every value is
computed by the same operations in the same order as ``Hebbian.act``/``observe`` do: the run
files are those of the runs one by one (the golden test guards it).

Supported: ``vf_global`` and ``vf_local`` at gamma = 0 (the thesis's one-step rules) and
``reinforce``, without a hidden layer, softmax or epsilon-greedy (``supports``); any other
learner runs alone, as before.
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
    """Whether ``learner`` can join a lockstep group: one of RULES, one-step, two-layer."""
    return (type(learner) in RULES and getattr(learner, "gamma", 0) == 0 and not learner.network.hidden)


def key(learner):
    """Learners with the same key can share a group: the same rule, activation and learning rate."""
    return type(learner), learner.activation, learner.alpha, learner.network.theta.shape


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

    def act(self, runs: np.ndarray, observations: dict) -> np.ndarray:
        """The actions (len(runs), action bits) of the group's runs ``runs`` (indices into the
        group) for their observations (each entry stacked, one row per run of ``runs``)."""
        network, theta = self.network, self.theta
        s = network.states(observations)                                # (R, k) active state neurons
        u = theta[runs[:, None], s].sum(axis=1)                         # u_j = sum_i s_i theta_ij
        u = u.reshape(len(runs), network.n_populations, network.population_size)
        if isinstance(self.activation, Softmax):
            rho = net.softmax(u, self.activation.beta)
            cumulative = np.cumsum(rho, axis=2)
            r = np.empty((len(runs), network.n_populations, 1))
            for row, i in zip(r, runs.tolist()):  # each run's own stream, as net.sample draws it
                self.learners[i].rng.random(out=row)
            r *= cumulative[:, :, -1:]
            winners = np.minimum((cumulative <= r).sum(axis=2), network.population_size - 1)
        else:
            rho = None
            winners = np.stack([self.learners[i].activation.choose(ui, self.learners[i].rng)[0]
                                for ui, i in zip(u, runs.tolist())])
        self.runs, self._s, self._a, self._u, self._rho = runs, s, self._firsts + winners, u, rho
        return (winners + network.action_low).astype(network.action_dtype)

    def observe(self, rewards: np.ndarray) -> None:
        """Each acting run's update (eq. 4.3, 4.5 or 4.8) from its reward (one per run of ``act``)."""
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

