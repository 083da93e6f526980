"""Exploration for the distributed global VF rule (beyond the thesis): ways out of the near-miss trap.

On reach/constant some VF-global runs settle on a pose one link off the target (a two-joint jog
of opposite quarter turns) whose way out needs three partial actions to change at once. Each
knob below is local (a synapse still sees only its own neurons' activity and the global R) and
off by default, so ``vf_global_explore`` with no knob set is eq. 4.8 exactly:

- ``kappa`` (hysteretic, or lenient, learning): the action layer learns errors below the
  prediction at ``kappa * alpha``. A partial action that failed because the other populations chose badly is
  blamed less, so its value stays closer to the best outcomes it took part in, and a rare
  success of several changes together is not undone by the many failures of each alone.
- ``theta0`` (optimistic initial weights): every synapse starts at ``theta0``; while the
  potentials are above the returns, every neuron not yet tried is preferred.
- ``beta_start`` with ``beta_ramp = [first, last]`` (a schedule for beta): the softmax's beta is
  ``beta_start`` until episode ``first``, then rises linearly to ``beta`` at episode ``last``:
  explore while the values are still moving, then exploit them.
- ``hidden_init`` (symmetry breaking, with a hidden layer): the state -> hidden synapses start
  at Gaussian weights of this standard deviation, drawn from the learner's generator before its
  first decision, so every hidden population starts as a different (random) feature of the state
  instead of a fair coin that waits for the action layer to use it.

See docs/hidden_layer.md (its exploration section) for the equations and what was measured.
"""

from __future__ import annotations

import numpy as np

from snn_arm import checks
from snn_arm import network as net
from snn_arm.learners import params as P
from snn_arm.learners.activation import Softmax, activation_of
from snn_arm.learners.hebbian import VFGlobal


def _ramp(value, field):
    if not (isinstance(value, list) and len(value) == 2):
        raise ValueError(f"{field}: must be [first, last] episodes, got {value!r}")
    first = checks.number(value[0], f"{field}[0]", low=0, integer=True)
    last = checks.number(value[1], f"{field}[1]", low=first, low_open=True, integer=True)
    return [first, last]


class VFGlobalExplore(VFGlobal):
    """Eq. 4.8 with hysteresis, optimistic initial weights and a beta schedule:

        delta = R - sum_l a_l u_l
        dtheta_ij = alpha s_i a_j delta          if delta >= 0
        dtheta_ij = kappa alpha s_i a_j delta    if delta <  0

    With a hidden layer the leniency is the action layer's only: the hidden -> action synapses
    learn as above, the state -> hidden ones by eq. 4.8 (kappa = 1), since a hidden population
    becomes a feature only by telling good outcomes from bad ones.
    """

    PARAMS = {
        "alpha": P.alpha(0.02), "beta": P.beta(2.5), "hidden": P.HIDDEN, "hidden_alpha": P.HIDDEN_ALPHA,
        "kappa": P.Param(1.0, lambda v, f: checks.number(v, f, low=0, low_open=True, high=1),
                         "factor on alpha for errors below the prediction, in (0, 1]; 1: the thesis's rule"),
        "theta0": P.Param(0.0, P.weight, f"initial weight of every synapse, within +-{P.MAX_WEIGHT:g}; 0: the thesis"),
        "beta_start": P.Param(P.OPTIONAL, lambda v, f: checks.number(v, f, low=0, low_open=True),
                              "softmax beta before the ramp, > 0 (needs beta_ramp)"),
        "beta_ramp": P.Param(P.OPTIONAL, _ramp, "[first, last] episodes over which beta rises from beta_start "
                                                "to beta (needs beta_start)"),
        "hidden_init": P.Param(0.0, lambda v, f: checks.number(v, f, low=0, high=P.MAX_WEIGHT),
                               "standard deviation of the state -> hidden synapses' Gaussian initial weights, "
                               ">= 0 (needs hidden > 0); 0: they start at theta0"),
    }

    def __init__(self, network, activation, alpha, seed=None, hidden_alpha=None, kappa=1.0, theta0=0.0,
                 beta_start=None, beta_ramp=None, hidden_init=0.0):
        if not isinstance(activation, Softmax):
            raise ValueError("vf_global_explore samples with the softmax activation (its schedule is for beta)")
        if (beta_start is None) != (beta_ramp is None):
            raise ValueError("beta_start and beta_ramp come together: give both for a beta schedule, or neither")
        if hidden_init and not network.hidden:
            raise ValueError("hidden_init is the spread of the state -> hidden synapses' initial weights; "
                             "it needs hidden > 0")
        super().__init__(network, activation, alpha, seed, hidden_alpha)
        self.kappa, self.beta_start, self.beta_ramp = kappa, beta_start, beta_ramp
        if theta0:  # a fresh network starts at 0 already
            self.network.theta[self.network.synapses()] = theta0
        if hidden_init:  # drawn only when asked: without it the sampling stream is the rule's own
            w1 = self.network.blocks()[0]
            w1 += self.rng.normal(0.0, hidden_init, w1.shape)
        self.episodes = 0  # finished episodes: the schedule's clock

    @classmethod
    def create(cls, network, params: dict, seed=None) -> "VFGlobalExplore":
        return cls(network.with_hidden(P.hidden_of(params)), activation_of(params), alpha=float(params["alpha"]),
                   seed=seed, hidden_alpha=params.get("hidden_alpha"), kappa=float(params["kappa"]),
                   theta0=float(params["theta0"]), beta_start=params.get("beta_start"),
                   beta_ramp=params.get("beta_ramp"), hidden_init=float(params["hidden_init"]))

    def state(self) -> dict:
        """A checkpoint: the weights, the sampler and the schedule's clock."""
        return {**super().state(), "episodes": np.array(self.episodes)}

    def restore(self, state: dict) -> None:
        super().restore(state)
        self.episodes = int(state["episodes"])

    def beta_at(self, episode: int) -> float:
        """The softmax's beta in (0-based) ``episode``."""
        if self.beta_ramp is None:
            return self.activation.beta
        first, last = self.beta_ramp
        progress = min(1.0, max(0.0, (episode - first) / (last - first)))
        return self.beta_start + progress * (self.activation.beta - self.beta_start)

    def choose(self, u):
        rho = net.softmax(u, self.beta_at(self.episodes))
        return net.sample(rho, self.rng), rho

    def observe(self, reward: float, last: bool) -> None:
        action_layer = len(self._steps) - 1
        for k, (theta, step, alpha) in enumerate(zip(self.network.blocks(), self._steps, self.alphas)):
            self.update(theta, step.s, step.a, step.u, step.rho, R=reward, alpha=alpha,
                        kappa=self.kappa if k == action_layer else 1.0)
        self.episodes += bool(last)

    def update(self, theta, s, a, u, rho, R, alpha, kappa=1.0):
        delta = R - u.reshape(-1)[a].sum()
        theta[s[:, None], a] += alpha * (delta if delta >= 0 else kappa * delta)
