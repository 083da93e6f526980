"""REINFORCE with Monte Carlo returns (Williams 1992), the textbook baseline for delayed rewards.

Eq. 4.3 with the step's reward replaced by its discounted return, applied once the episode
has ended (the returns are known only then):

    G_t = sum_{k >= t} gamma^(k - t) r_k
    dtheta_ij = alpha sum_t G_t s_i(t) (a_j(t) - rho_j(t))       (beta folded into alpha, as in 4.3)

No baseline is subtracted: this is the plain estimator, to show what the critic's TD error
(``actor_critic``) and the traces (``traces``) add.
"""

from __future__ import annotations

import numpy as np

from snn_arm import network as net
from snn_arm.learners import hebbian
from snn_arm.learners import params as P
from snn_arm.learners import traces as T
from snn_arm.learners.activation import Softmax, activation_of


class ReinforceMC:
    """Remembers each step's active state neurons, a - rho and reward; learns at the episode's end."""

    PARAMS = {"alpha": P.alpha(0.001), "beta": P.beta(1.0),  # defaults: tuned on navigate/default_sparse
              "gamma": P.Param(0.98, T.GAMMA.check, "discount of the returns in [0, 1]")}

    def __init__(self, network: net.Network, activation, alpha: float, gamma: float, seed=None):
        if not isinstance(activation, Softmax):
            raise ValueError("REINFORCE needs the softmax activation (its rule uses rho)")
        self.network, self.activation, self.alpha, self.gamma = network, activation, alpha, gamma
        self.rng = np.random.default_rng(seed)
        self._episode = []  # (s, a - rho) per step
        self._rewards = []

    @classmethod
    def create(cls, network, params: dict, seed=None) -> "ReinforceMC":
        return cls(network, activation_of(params), alpha=float(params["alpha"]), gamma=float(params["gamma"]),
                   seed=seed)

    @property
    def weights(self) -> np.ndarray:
        return self.network.theta

    # At an episode boundary the episode's memory is empty: the weights and the sampler, as the one-step rules.
    state = hebbian.Hebbian.state
    restore = hebbian.Hebbian.restore

    def act(self, observation):
        s = self.network.state(observation)
        winners, rho = self.activation.choose(self.network.potentials(s), self.rng)
        a_minus_rho = -rho.reshape(-1)
        a_minus_rho[self.network.active_neurons(winners)] += 1.0
        self._episode.append((s, a_minus_rho))
        return self.network.action(winners)

    def observe(self, reward: float, last: bool) -> None:
        self._rewards.append(reward)
        if not last:
            return
        learn_episode(self.network.theta, self._episode, self._rewards, self.alpha, self.gamma)
        self._episode, self._rewards = [], []


def learn_episode(theta, episode, rewards, alpha: float, gamma: float) -> None:
    """dtheta_ij = alpha sum_t G_t s_i(t) (a_j(t) - rho_j(t)) for an episode's (s, a - rho) steps and
    rewards, the returns summed from its end."""
    G = 0.0
    for (s, a_minus_rho), r in zip(reversed(episode), reversed(rewards)):
        G = r + gamma * G
        theta[s] += alpha * G * a_minus_rho
