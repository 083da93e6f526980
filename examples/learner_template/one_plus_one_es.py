"""A (1+1)-ES over the network's weights: a template learner plug-in for snn-arm (docs/learners.md).

One parent (the weights it believes in) and one candidate at a time: the candidate is the parent
plus Gaussian noise of step size sigma on every synapse, and plays one episode with the softmax
policy. If its return is at least the parent's, it becomes the parent. Sigma follows the 1/5
success rule (Rechenberg): times exp(1/3) after a success, times exp(-1/12) after a failure, so it
stays put when one candidate in five succeeds. The parent's return is the one episode it was
accepted on (no re-evaluation), so on tasks whose states differ between episodes a lucky parent
can hold on for a while: this is a template, not a tuned method.
"""

from __future__ import annotations

import math

import numpy as np

from snn_arm import checkpoint, checks
from snn_arm import network as net
from snn_arm.learners import Param
from snn_arm.learners import params as P

SUCCESS, FAILURE = math.exp(1 / 3), math.exp(-1 / 12)  # sigma's factors: the 1/5 success rule


class OnePlusOneES:
    PARAMS = {
        "beta": P.beta(1.0),
        "sigma0": Param(0.5, lambda v, f: checks.number(v, f, low=0, low_open=True),
                        "initial mutation step size, > 0"),
    }

    def __init__(self, network: net.Network, beta: float, sigma0: float, seed=None):
        self.network, self.beta, self.sigma = network, beta, sigma0
        self.rng = np.random.default_rng(seed)  # the only randomness: candidates and softmax sampling
        self.parent = np.zeros(network.theta.shape)
        self.parent_return = -math.inf  # the first candidate is always accepted
        self._synapses = network.synapses()
        self._return = 0.0
        self._mutate()

    @classmethod
    def create(cls, network: net.Network, params: dict, seed=None) -> "OnePlusOneES":
        """``params`` are resolved: checked against PARAMS, defaults filled in."""
        return cls(network, beta=float(params["beta"]), sigma0=float(params["sigma0"]), seed=seed)

    def _mutate(self) -> None:
        """The next candidate, into the network's weights (what ``act`` plays)."""
        theta = self.network.theta
        theta[:] = self.parent
        theta[self._synapses] += self.sigma * self.rng.standard_normal(int(self._synapses.sum()))

    @property
    def weights(self) -> np.ndarray:
        """The parent: what the greedy evaluation plays and the run file's snapshots hold."""
        return self.parent

    def act(self, observation):
        def choose(u):  # u: (populations, neurons per population) potentials
            return net.sample(net.softmax(u, self.beta), self.rng), None
        winners, _ = self.network.forward(observation, choose)
        return self.network.action(winners)

    def observe(self, reward: float, last: bool) -> None:
        self._return += reward
        if not last:
            return
        if self._return >= self.parent_return:
            self.parent, self.parent_return = self.network.theta.copy(), self._return
            self.sigma *= SUCCESS
        else:
            self.sigma *= FAILURE
        self._return = 0.0
        self._mutate()

    def state(self) -> dict:
        """At an episode boundary: data only (arrays and numbers), no objects."""
        return {"parent": self.parent.copy(), "candidate": self.network.theta.copy(),
                "parent_return": self.parent_return, "sigma": self.sigma,
                "rng": checkpoint.generator_state(self.rng)}

    def restore(self, state: dict) -> None:
        """``state`` as a checkpoint gives it back: numpy arrays (0-d for the numbers)."""
        self.parent = self.network.check_weights(np.array(state["parent"], float), "the checkpoint's parent")
        self.network.theta[:] = self.network.check_weights(state["candidate"], "the checkpoint's candidate")
        self.parent_return, self.sigma = float(state["parent_return"]), float(state["sigma"])
        checkpoint.set_generator_state(self.rng, state["rng"])
        self._return = 0.0
