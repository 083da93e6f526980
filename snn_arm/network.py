"""The two-layer stochastic spiking network (thesis 4.1, SPEC.md §4), built from dm_env specs.

State layer: one population per discrete observation entry (a ``DiscreteArray(n)`` gives
n neurons; an integer vector with bounds [lo, hi] gives one population of hi - lo + 1
neurons per element, so a 0/1 bit vector gives binary populations); float entries are
not part of the state. Exactly one neuron per population is active (one-hot).
Action layer: one winner-take-all population per element of the action array. Every
state neuron i connects to every action neuron j with weight ``theta[i, j]``; the
potential of action neuron j is ``u_j = sum_i s_i theta_ij``.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from dm_env import specs


@dataclasses.dataclass(frozen=True)
class Population:
    """A population of ``size`` neurons, numbered from ``start`` within its layer."""

    name: str
    start: int
    size: int


def _integer_bounds(spec, what):
    if not isinstance(spec, specs.BoundedArray) or not np.issubdtype(spec.dtype, np.integer):
        raise ValueError(f"{what} {spec.name!r} must be a bounded integer array (a DiscreteArray or a 0/1 "
                         f"vector), got {spec!r}")
    low, high = np.unique(spec.minimum), np.unique(spec.maximum)
    if low.size != 1 or high.size != 1:
        raise ValueError(f"{what} {spec.name!r} must have the same bounds for every element")
    return int(low[0]), int(high[0])


class Network:
    """State populations x winner-take-all action populations; all weights start at 0."""

    def __init__(self, observation_spec, action_spec):
        self.state_populations: list[Population] = []
        self._state_entries = []  # (key, first neuron of each element, lowest value)
        start = 0
        for key, spec in observation_spec.items():
            if not np.issubdtype(spec.dtype, np.integer):
                continue  # float entries (EE position, joint angles) are not part of the state
            low, high = _integer_bounds(spec, "observation entry")
            n_elements = int(np.prod(spec.shape, dtype=int))
            size = high - low + 1
            firsts = start + size * np.arange(n_elements)
            for k, first in enumerate(firsts):
                name = key if spec.shape == () else f"{key}[{k}]"
                self.state_populations.append(Population(name, int(first), size))
            self._state_entries.append((key, firsts, low))
            start += size * n_elements
        if not self.state_populations:
            raise ValueError("the observation spec has no discrete entry to build a state layer from")
        self.n_state = start

        low, high = _integer_bounds(action_spec, "action")
        self.action_shape, self.action_dtype, self._action_low = action_spec.shape, action_spec.dtype, low
        self.n_populations = int(np.prod(action_spec.shape, dtype=int))
        self.population_size = high - low + 1
        self.action_populations = [Population(f"action[{p}]", p * self.population_size, self.population_size)
                                   for p in range(self.n_populations)]
        self.n_action = self.n_populations * self.population_size
        self._first_action_neuron = self.population_size * np.arange(self.n_populations)
        self.theta = np.zeros((self.n_state, self.n_action))

    @classmethod
    def from_env(cls, env) -> "Network":
        """The network for a dm_env environment's observation and action specs."""
        return cls(env.observation_spec(), env.action_spec())

    def check_weights(self, weights: np.ndarray, where: str = "the weights") -> np.ndarray:
        """``weights`` if shaped (state neurons, action neurons), else a ValueError naming both."""
        expected = (self.n_state, self.n_action)
        if np.shape(weights) != expected:
            raise ValueError(f"{where} have shape {np.shape(weights)}, but this task's network (state x action "
                             f"neurons) needs {expected}; were they trained on another task?")
        return weights

    def state(self, observation) -> np.ndarray:
        """Indices of the active state neurons (one per population) for an observation."""
        active = [firsts + (np.asarray(observation[key]).reshape(-1) - low) for key, firsts, low in self._state_entries]
        return active[0] if len(active) == 1 else np.concatenate(active)

    def potentials(self, active_state: np.ndarray, theta: np.ndarray | None = None) -> np.ndarray:
        """``u_j = sum_i s_i theta_ij``, shaped (populations, neurons per population)."""
        theta = self.theta if theta is None else theta
        return theta[active_state].sum(axis=0).reshape(self.n_populations, self.population_size)

    def active_neurons(self, winners: np.ndarray) -> np.ndarray:
        """Layer indices of the winning action neurons, one per population."""
        return self._first_action_neuron + winners

    def action(self, winners: np.ndarray) -> np.ndarray:
        """The environment action that the winners encode (for bits: the winner's index)."""
        return (winners + self._action_low).astype(self.action_dtype).reshape(self.action_shape)

    def policy(self, weights: np.ndarray, rng: np.random.Generator, beta: float | None = None,
               epsilon: float | None = None):
        """``act(observation) -> action`` under fixed ``weights``: softmax at ``beta``,
        epsilon-greedy at ``epsilon``, or greedy (top neuron per population) when neither."""
        def act(observation):
            u = self.potentials(self.state(observation), weights)
            if beta is not None:
                return self.action(sample(softmax(u, beta), rng))
            return self.action(greedy(u, rng) if epsilon is None else epsilon_greedy(u, epsilon, rng))
        return act


def softmax(u: np.ndarray, beta: float) -> np.ndarray:
    """rho_j = exp(beta u_j) / sum_{l in p(j)} exp(beta u_l), per population (row).

    The row maximum is subtracted first, so it stays finite at any beta and |u|.
    """
    z = u - u.max(axis=1, keepdims=True)
    z *= beta
    np.exp(z, out=z)
    z /= z.sum(axis=1, keepdims=True)
    return z


def sample(rho: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """One winner per population, drawn with probabilities ``rho`` (rows)."""
    cumulative = np.cumsum(rho, axis=1)
    r = rng.random((rho.shape[0], 1))
    r *= cumulative[:, -1:]  # rows sum to 1 up to rounding
    # The winner is the first neuron whose cumulative probability exceeds r.
    return np.minimum((cumulative <= r).sum(axis=1), rho.shape[1] - 1)


def greedy(u: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """The neuron of highest potential per population, ties broken at random."""
    top = u == u.max(axis=1, keepdims=True)
    # A random key among the tied neurons: the argmax of uniform noise masked to the ties.
    return np.where(top, rng.random(u.shape), -1.0).argmax(axis=1)


def epsilon_greedy(u: np.ndarray, epsilon: float, rng: np.random.Generator) -> np.ndarray:
    """Greedy per population; with probability epsilon a uniformly random neuron instead."""
    winners = greedy(u, rng)
    explore = rng.random(u.shape[0]) < epsilon
    if explore.any():
        winners[explore] = rng.integers(0, u.shape[1], explore.sum())
    return winners
