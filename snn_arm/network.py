"""The stochastic spiking network (thesis 4.1, and the hidden layer of its figure 7.1), built
from dm_env specs.

State layer: one population per discrete observation entry (a ``DiscreteArray(n)`` gives
n neurons; an integer vector with bounds [lo, hi] gives one population of hi - lo + 1
neurons per element, so a 0/1 bit vector gives binary populations); float entries are
not part of the state. Exactly one neuron per population is active (one-hot).
Action layer: one winner-take-all population per element of the action array.

Two-layer (``hidden = 0``, the thesis): every state neuron i connects to every action
neuron j with weight ``theta[i, j]``; the potential of action neuron j is
``u_j = sum_i s_i theta_ij``. One computation step per decision.

With ``hidden = H`` a hidden layer of H binary winner-take-all populations sits between
them, and a decision takes two computation steps (figure 7.1): the hidden layer is the
action layer of the first step and the state layer of the second. All weights are one
block matrix ``theta`` whose rows are [state neurons; hidden neurons] and whose columns are
[hidden neurons; action neurons]: the state -> hidden synapses fill the top-left block,
the hidden -> action synapses the bottom-right one, and the other two blocks are no
synapses (always 0). With H = 0 the blocks reduce to today's state x action matrix.
"""

from __future__ import annotations

import dataclasses
import math
from typing import NamedTuple

import numpy as np
from dm_env import specs

from snn_arm import checks

HIDDEN_POPULATION_SIZE = 2  # hidden populations are binary


@dataclasses.dataclass(frozen=True)
class Population:
    """A population of ``size`` neurons, numbered from ``start`` within its layer."""

    name: str
    start: int
    size: int


@dataclasses.dataclass(frozen=True)
class Connection:
    """One computation step: a layer of active neurons fully connected to a layer of
    winner-take-all populations, through the block ``theta[rows, cols]``."""

    rows: slice            # the pre-synaptic layer's neurons, as rows of theta
    cols: slice            # the post-synaptic layer's neurons, as columns of theta
    n_populations: int     # post-synaptic winner-take-all populations
    population_size: int   # neurons in each of them


class Activity(NamedTuple):
    """What one computation step did: active pre-synaptic neurons ``s`` and winners ``a``
    (indices within the step's block), potentials ``u`` (populations x neurons) and the
    softmax probabilities ``rho`` (None for epsilon-greedy)."""

    s: np.ndarray
    a: np.ndarray
    u: np.ndarray
    rho: np.ndarray | None


def _integer_bounds(spec, what):
    if not isinstance(spec, specs.BoundedArray) or not np.issubdtype(spec.dtype, np.integer):
        raise ValueError(f"{what} {spec.name!r} must be a bounded integer array (a DiscreteArray or a 0/1 "
                         f"vector), got {spec!r}")
    low, high = np.unique(spec.minimum), np.unique(spec.maximum)
    if low.size != 1 or high.size != 1:
        raise ValueError(f"{what} {spec.name!r} must have the same bounds for every element")
    return int(low[0]), int(high[0])


# Copies of theta a run holds at once: the weights, a learner's traces or gradient of the same
# shape, and the run file's snapshots (five at most) with the array being written.
RUN_COPIES = 8


def _neurons(spec) -> int:
    low, high = _integer_bounds(spec, spec.name)
    return int(np.prod(spec.shape, dtype=np.int64)) * (high - low + 1)


def _check_size(observation_spec, action_spec, hidden: int) -> None:
    """Before any population is made: ValueError when a run's copies of theta would not fit in memory,
    naming ``hidden`` (and how many fit) when the network without a hidden layer would."""
    n_state = sum(_neurons(s) for s in observation_spec.values() if np.issubdtype(s.dtype, np.integer))
    n_action, h = _neurons(action_spec), HIDDEN_POPULATION_SIZE * hidden
    entries = checks.MEMORY / 2 / (RUN_COPIES * 8)  # the weights that fit
    what = (f"a network of ({n_state} state + {h} hidden) x ({h} hidden + {n_action} action) weights, "
            f"{RUN_COPIES} copies")
    if hidden and n_state * n_action <= entries:
        # (n_state + h) (h + n_action) <= entries, solved for h
        most = (math.sqrt((n_state - n_action) ** 2 + 4 * entries) - n_state - n_action) / 2
        allowed = f"allowed: at most {int(most) // HIDDEN_POPULATION_SIZE} hidden populations for this task"
        checks.fits_memory(RUN_COPIES * 8 * (n_state + h) * (h + n_action), "hidden", what, allowed)
    checks.fits_memory(RUN_COPIES * 8 * (n_state + h) * (h + n_action), "the task", what,
                       "allowed: a task with fewer state or action bits")


class Network:
    """State populations (-> hidden binary populations) -> winner-take-all action populations;
    all weights start at 0."""

    def __init__(self, observation_spec, action_spec, hidden: int = 0):
        self.observation_spec, self.action_spec = observation_spec, action_spec
        hidden = int(checks.number(hidden, "hidden", low=0, integer=True))
        _check_size(observation_spec, action_spec, hidden)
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
        self.action_shape, self.action_dtype, self.action_low = action_spec.shape, action_spec.dtype, low
        self.n_populations = int(np.prod(action_spec.shape, dtype=int))
        self.population_size = high - low + 1
        self.action_populations = [Population(f"action[{p}]", p * self.population_size, self.population_size)
                                   for p in range(self.n_populations)]
        self.n_action = self.n_populations * self.population_size
        self._first_action_neuron = self.population_size * np.arange(self.n_populations)

        self.hidden = hidden
        self.hidden_populations = [Population(f"hidden[{p}]", p * HIDDEN_POPULATION_SIZE, HIDDEN_POPULATION_SIZE)
                                   for p in range(self.hidden)]
        self.n_hidden = self.hidden * HIDDEN_POPULATION_SIZE
        h = self.n_hidden
        # The action layer's pre-synaptic layer: the hidden layer when there is one, else the state layer.
        action = Connection(slice(self.n_state if h else 0, None), slice(h, None), self.n_populations,
                            self.population_size)
        first = Connection(slice(0, self.n_state), slice(0, h), self.hidden, HIDDEN_POPULATION_SIZE)
        self.connections = (first, action) if h else (action,)
        # Per connection, the first post-synaptic neuron of each population (winners -> neurons).
        self._first_neurons = [c.population_size * np.arange(c.n_populations) for c in self.connections]
        self.theta = np.zeros((self.n_state + h, h + self.n_action))

    @classmethod
    def from_env(cls, env, hidden: int = 0) -> "Network":
        """The network for a dm_env environment's observation and action specs."""
        return cls(env.observation_spec(), env.action_spec(), hidden=hidden)

    def with_hidden(self, hidden: int) -> "Network":
        """This network, or a fresh one over the same specs with ``hidden`` hidden populations."""
        return self if hidden == self.hidden else Network(self.observation_spec, self.action_spec, hidden)

    def synapses(self) -> np.ndarray:
        """A boolean mask over theta: True where a synapse exists (the connections' blocks)."""
        mask = np.zeros(self.theta.shape, bool)
        for c in self.connections:
            mask[c.rows, c.cols] = True
        return mask

    def blocks(self, theta: np.ndarray | None = None) -> list[np.ndarray]:
        """Each connection's weights, as views into ``theta`` (in computation order)."""
        theta = self.theta if theta is None else theta
        return [theta[c.rows, c.cols] for c in self.connections]

    def check_weights(self, weights: np.ndarray, where: str = "the weights") -> np.ndarray:
        """``weights`` if shaped like theta, else a ValueError naming both shapes."""
        expected = self.theta.shape
        if np.shape(weights) != expected:
            h = self.n_hidden
            layers = f"(state + {h} hidden) x ({h} hidden + action)" if h else "state x action"
            raise ValueError(f"{where} have shape {np.shape(weights)}, but this task's network ({layers} "
                             f"neurons) needs {expected}; were they trained on another task or hidden layer?")
        return weights

    def state(self, observation) -> np.ndarray:
        """Indices of the active state neurons (one per population) for an observation."""
        return self.states({key: np.asarray(observation[key]).reshape(1, -1) for key, _, _ in self._state_entries})[0]

    def states(self, observations: dict) -> np.ndarray:
        """The active state neurons of several observations at once (runs in lockstep): ``observations``
        maps each entry to its values stacked on a leading axis; one row per observation."""
        active = [firsts + (np.asarray(observations[key]).reshape(len(observations[key]), -1) - low)
                  for key, firsts, low in self._state_entries]
        return active[0] if len(active) == 1 else np.concatenate(active, axis=1)

    def potentials(self, active: np.ndarray, theta: np.ndarray | None = None,
                   connection: Connection | None = None) -> np.ndarray:
        """``u_j = sum_i s_i theta_ij`` of a connection's post-synaptic populations (by default the
        first: the action layer of a two-layer network), shaped (populations, neurons per population).
        ``active`` indexes the connection's pre-synaptic layer."""
        theta = self.theta if theta is None else theta
        c = self.connections[0] if connection is None else connection
        return theta[c.rows, c.cols][active].sum(axis=0).reshape(c.n_populations, c.population_size)

    def forward(self, observation, choose, theta: np.ndarray | None = None) -> tuple[np.ndarray, list[Activity]]:
        """The computation steps of one decision: (action winners, one Activity per step).

        ``choose(u) -> (winners, rho)`` is the winner-take-all activation; the winners of a
        step are the active neurons of the next step's pre-synaptic layer.
        """
        active, steps = self.state(observation), []
        for c, firsts in zip(self.connections, self._first_neurons):
            u = self.potentials(active, theta, c)
            winners, rho = choose(u)
            post = firsts + winners
            steps.append(Activity(active, post, u, rho))
            active = post
        return winners, steps

    def active_neurons(self, winners: np.ndarray) -> np.ndarray:
        """Layer indices of the winning action neurons, one per population."""
        return self._first_action_neuron + winners

    def action(self, winners: np.ndarray) -> np.ndarray:
        """The environment action that the winners encode (for bits: the winner's index)."""
        return (winners + self.action_low).astype(self.action_dtype).reshape(self.action_shape)

    def policy(self, weights: np.ndarray, rng: np.random.Generator, beta: float | None = None,
               epsilon: float | None = None):
        """``act(observation) -> action`` under fixed ``weights``: softmax at ``beta``,
        epsilon-greedy at ``epsilon``, or greedy (top neuron per population) when neither;
        every computation step chooses its winners the same way."""
        if beta is not None:
            def choose(u):
                return sample(softmax(u, beta), rng), None
        elif epsilon is not None:
            def choose(u):
                return epsilon_greedy(u, epsilon, rng), None
        else:
            def choose(u):
                return greedy(u, rng), None

        def act(observation):
            return self.action(self.forward(observation, choose, weights)[0])
        return act


def softmax(u: np.ndarray, beta: float) -> np.ndarray:
    """rho_j = exp(beta u_j) / sum_{l in p(j)} exp(beta u_l), per population (the last axis: rows of
    (populations, neurons), or of (runs, populations, neurons) for runs in lockstep).

    The row maximum is subtracted first, so it stays finite at any beta and |u|.
    """
    z = u - u.max(axis=-1, keepdims=True)
    z *= beta
    np.exp(z, out=z)
    z /= z.sum(axis=-1, keepdims=True)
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
