"""An actor-critic of two spiking layers over one state layer (thesis ch. 7): the critic's TD
error is the actor's reward.

    critic:  V(s) = sum_i s_i w_i                       (a value neuron fed by the state layer)
             delta = r + gamma V(s') - V(s)             (V(s') = 0 after the last step)
             z_i <- 1 if s_i = 1, else gamma lambda z_i    (replacing traces, as in ``traces``)
             dw_i = alpha_critic delta z_i              (TD(lambda))
    actor:   the action layer of eq. 4.3 with R = delta:
             e_ij <- gamma lambda e_ij + s_i (a_j - rho_j)   (accumulating: the likelihood
             dtheta_ij = alpha delta e_ij                      gradient of every past step)

The actor's trace accumulates because its terms are signed gradients (a_j - rho_j) that
partly cancel, as in Williams' REINFORCE; replacing would drop past steps' gradients. With
gamma = 0 this is eq. 4.3 with the critic's V(s) as a baseline: R - V(s).
"""

from __future__ import annotations

import numpy as np

from snn_arm import network as net
from snn_arm.learners import hebbian
from snn_arm.learners import params as P
from snn_arm.learners import traces as T
from snn_arm.learners.activation import Softmax, activation_of


class ActorCritic:
    """Actor: the network's action layer (``weights``); critic: one value neuron (``critic_weights``)."""

    PARAMS = {
        "alpha": P.alpha(0.01),  # defaults: tuned in pilot runs on navigate/default_sparse
        "alpha_critic": P.Param(0.05, P.alpha(0).check, "the critic's learning rate, >= 0"),
        "beta": P.beta(1.0),
        "gamma": P.Param(0.98, T.GAMMA.check, "discount of the TD target in [0, 1]"),
        "lambda": P.Param(0.9, T.LAMBDA.check, "decay of both layers' eligibility traces in [0, 1]"),
    }

    def __init__(self, network: net.Network, activation, alpha: float, alpha_critic: float, gamma: float,
                 lam: float, seed=None):
        if not isinstance(activation, Softmax):
            raise ValueError("the actor-critic's actor needs the softmax activation (eq. 4.3 uses rho)")
        self.network, self.activation = network, activation
        self.alpha, self.alpha_critic, self.gamma, self.lam = alpha, alpha_critic, gamma, lam
        self.rng = np.random.default_rng(seed)
        self.critic_weights = np.zeros((network.n_state, 1))
        self.actor_traces = T.Traces(network.n_state, network.n_action)
        self.critic_traces = T.Traces(network.n_state, 1)
        self._s = None
        self._pending = None  # r - V(s) of the last step, waiting for gamma V(s')

    @classmethod
    def create(cls, network, params: dict, seed=None) -> "ActorCritic":
        gamma, lam = T.discounts(params)
        return cls(network, activation_of(params), alpha=float(params["alpha"]),
                   alpha_critic=float(params["alpha_critic"]), gamma=gamma, lam=lam, seed=seed)

    @property
    def weights(self) -> np.ndarray:
        return self.network.theta

    def state(self) -> dict:
        """At an episode boundary the traces are empty: the two layers' weights and the sampler."""
        return {**hebbian.Hebbian.state(self), "critic": self.critic_weights.copy()}

    def restore(self, state: dict) -> None:
        hebbian.Hebbian.restore(self, state)
        critic = np.asarray(state["critic"], float)
        if critic.shape != self.critic_weights.shape or not np.isfinite(critic).all():
            raise ValueError(f"the checkpoint's critic weights are shaped {critic.shape} or not finite, the network "
                             f"needs {self.critic_weights.shape}")
        self.critic_weights[:] = critic

    def value(self, s) -> float:
        """V(s) = sum_i s_i w_i: the value neuron's potential."""
        return self.critic_weights[s, 0].sum()

    def act(self, observation):
        s = self.network.state(observation)
        if self._pending is not None:
            self._learn(self._pending + self.gamma * self.value(s))
        u = self.network.potentials(s)
        winners, rho = self.activation.choose(u, self.rng)
        a_minus_rho = -rho.reshape(-1)
        a_minus_rho[self.network.active_neurons(winners)] += 1.0
        decay = self.gamma * self.lam
        self.critic_traces.decay(decay)
        self.critic_traces.replace(s, np.zeros(1, np.intp))
        self.actor_traces.decay(decay)
        self.actor_traces.accumulate(s, a_minus_rho)
        self._s = s
        return self.network.action(winners)

    def observe(self, reward: float, last: bool, next_observation=None) -> None:
        delta = reward - self.value(self._s)
        if next_observation is not None and self.gamma > 0:  # cut off by the time limit: bootstrap gamma V(s')
            delta += self.gamma * self.value(self.network.state(next_observation))
        T.learn_or_keep(self, delta, last)
        if last:
            self.critic_traces.clear()
            self.actor_traces.clear()

    def _learn(self, delta: float) -> None:
        self.critic_traces.apply(self.critic_weights, self.alpha_critic * delta)
        self.actor_traces.apply(self.network.theta, self.alpha * delta)
