"""The four learners of thesis 4.2 (SPEC.md §5) behind one two-call interface.

    action = learner.act(observation)     # sample the network (or a CMA-ES candidate)
    learner.observe(reward, last)         # learn from the step's reward

All rules learn from the return R of a step with gamma = 0, so R is the step's reward
and the Hebbian rules update after every step (thesis 5.2). Each learner owns a
``numpy`` Generator seeded at construction: it drives the winner-take-all sampling (and
CMA-ES's candidate sampling); nothing else is random.
"""

from __future__ import annotations

import dataclasses
import math

import cma
import numpy as np

from snn_arm import network as net

# Hyperparameters of tables 5.1 (one-step tasks) used when a spec leaves them out.
DEFAULTS = {
    "cma_es": {"beta": 1.0, "sigma0": 1.0},
    "reinforce": {"alpha": 0.005, "beta": 1.0},
    "vf_local": {"alpha": 0.02, "beta": 1.5},
    "vf_global": {"alpha": 0.02, "beta": 2.5},
}
LEARNERS = tuple(DEFAULTS)
MAX_FULL_COVARIANCE = 5000  # CMA-ES weights beyond which a full covariance matrix is impractical


@dataclasses.dataclass(frozen=True)
class Softmax:
    beta: float

    def choose(self, u, rng):
        rho = net.softmax(u, self.beta)
        return net.sample(rho, rng), rho


@dataclasses.dataclass(frozen=True)
class EpsilonGreedy:
    epsilon: float

    def choose(self, u, rng):
        return net.epsilon_greedy(u, self.epsilon, rng), None


class Hebbian:
    """A reward-modulated Hebbian rule: remembers the step's activity, then ``update``s."""

    def __init__(self, network: net.Network, activation, alpha: float, seed=None):
        self.network, self.activation, self.alpha = network, activation, alpha
        self.rng = np.random.default_rng(seed)
        self._s = self._a = self._u = self._rho = None

    @property
    def weights(self) -> np.ndarray:
        return self.network.theta

    def act(self, observation):
        self._s = self.network.state(observation)
        self._u = self.network.potentials(self._s)
        winners, self._rho = self.activation.choose(self._u, self.rng)
        self._a = self.network.active_neurons(winners)
        return self.network.action(winners)

    def observe(self, reward: float, last: bool) -> None:
        self.update(self.network.theta, self._s, self._a, self._u, self._rho, R=reward)

    def update(self, theta, s, a, u, rho, R):
        """Adds the rule's dtheta to ``theta`` for active state neurons ``s``, winners ``a``."""
        raise NotImplementedError


class Reinforce(Hebbian):
    """Eq. 4.3: dtheta_ij = alpha s_i (a_j - rho_j) R (beta folded into alpha, as in the thesis)."""

    def __init__(self, network, activation, alpha, seed=None):
        if not isinstance(activation, Softmax):
            raise ValueError("REINFORCE needs the softmax activation (its rule uses rho)")
        super().__init__(network, activation, alpha, seed)

    def update(self, theta, s, a, u, rho, R):
        a_minus_rho = -rho.reshape(-1)
        a_minus_rho[a] += 1.0
        theta[s] += self.alpha * a_minus_rho * R


class VFLocal(Hebbian):
    """Eq. 4.5: dtheta_ij = alpha s_i a_j (R - u_j): each winner's potential is a local Q-value."""

    def update(self, theta, s, a, u, rho, R):
        theta[s[:, None], a] += self.alpha * (R - u.reshape(-1)[a])


class VFGlobal(Hebbian):
    """Eq. 4.8: dtheta_ij = alpha s_i a_j (R - sum_l a_l u_l): the winners' summed potential is Q(s, a)."""

    def update(self, theta, s, a, u, rho, R):
        theta[s[:, None], a] += self.alpha * (R - u.reshape(-1)[a].sum())


class _Randn:
    """CMA-ES's normal sampler drawn from the learner's own Generator (picklable)."""

    def __init__(self, rng):
        self.rng = rng

    def __call__(self, *shape):
        return self.rng.standard_normal(shape)


class CMAES:
    """Black-box CMA-ES (``cma`` package, default settings) over the whole weight vector.

    Each candidate plays one episode with the softmax policy; its fitness is that
    episode's return (CMA-ES minimises -return). Every episode counts towards the budget.
    ``weights`` is the distribution mean, the policy CMA-ES currently believes in.
    """

    def __init__(self, network: net.Network, activation, sigma0: float = 1.0, seed=None, options=None):
        if not isinstance(activation, Softmax):
            raise ValueError("CMA-ES plays its candidates with the softmax activation; give beta, not epsilon")
        self.network, self.activation = network, activation
        self.rng = np.random.default_rng(seed)
        opts = {"randn": _Randn(self.rng), "verbose": -9, "verb_log": 0, "verb_disp": 0, "seed": math.nan}
        opts.update(options or {})
        n = network.theta.size
        if n > MAX_FULL_COVARIANCE and not opts.get("CMA_diagonal"):
            raise ValueError(f"CMA-ES over {n} weights would keep a {n} x {n} covariance matrix; above "
                             f"{MAX_FULL_COVARIANCE} weights give options = {{CMA_diagonal = true}} in the spec")
        self.es = cma.CMAEvolutionStrategy(np.zeros(network.theta.size), sigma0, opts)
        self._candidates = self.es.ask()
        self._fitness = []
        self._return = 0.0
        self._load_candidate()

    def _load_candidate(self):
        self.network.theta[:] = self._candidates[len(self._fitness)].reshape(self.network.theta.shape)

    @property
    def weights(self) -> np.ndarray:
        return self.es.mean.reshape(self.network.theta.shape)

    def act(self, observation):
        u = self.network.potentials(self.network.state(observation))
        winners, _ = self.activation.choose(u, self.rng)
        return self.network.action(winners)

    def observe(self, reward: float, last: bool) -> None:
        self._return += reward
        if not last:
            return
        self._fitness.append(-self._return)
        self._return = 0.0
        if len(self._fitness) == len(self._candidates):
            self.es.tell(self._candidates, self._fitness)
            self._candidates, self._fitness = self.es.ask(), []
        self._load_candidate()


def activation_of(params: dict):
    """Softmax when ``beta`` is given, epsilon-greedy when ``epsilon`` is."""
    if "epsilon" in params:
        return EpsilonGreedy(float(params["epsilon"]))
    return Softmax(float(params["beta"]))


def make(learner: str, network: net.Network, params: dict, seed=None):
    """A learner by name (one of ``LEARNERS``) with hyperparameters ``params`` over DEFAULTS."""
    if learner not in DEFAULTS:
        raise ValueError(f"unknown learner {learner!r}; valid learners: {', '.join(LEARNERS)}")
    p = dict(DEFAULTS[learner])
    if "epsilon" in params:
        p.pop("beta", None)
    p.update(params)
    activation = activation_of(p)
    if learner == "cma_es":
        return CMAES(network, activation, sigma0=float(p["sigma0"]), seed=seed, options=p.get("options"))
    cls = {"reinforce": Reinforce, "vf_local": VFLocal, "vf_global": VFGlobal}[learner]
    return cls(network, activation, alpha=float(p["alpha"]), seed=seed)
