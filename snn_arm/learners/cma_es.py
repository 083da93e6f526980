"""CMA-ES (the ``cma`` package, default settings) as a black-box learner of the network's weights (thesis 4.2.1)."""

from __future__ import annotations

import math

import numpy as np

from snn_arm import checkpoint, checks
from snn_arm import network as net
from snn_arm.learners import params as P
from snn_arm.learners.activation import Softmax, activation_of

MAX_FULL_COVARIANCE = 5000  # weights beyond which a full covariance matrix is impractical
MAX_POPSIZE = 10_000        # candidates per generation: each plays an episode


# The pycma options a spec may set, each with its check. Values are data: pycma would evaluate
# a string option as a Python expression, so no option takes a string.
OPTIONS = {
    "popsize": lambda v, f: checks.number(v, f, low=2, high=MAX_POPSIZE, integer=True),
    "CMA_diagonal": P.flag,
    "CMA_active": P.flag,
    "CMA_elitist": P.flag,
}


def _options(value, field):
    if not isinstance(value, dict):
        raise ValueError(f"{field}: must be a table of pycma options ({', '.join(OPTIONS)})")
    for key in value:
        if key not in OPTIONS:
            raise ValueError(f"{field}.{key}: not an option a spec may set; allowed: {', '.join(OPTIONS)}")
    return {key: OPTIONS[key](v, f"{field}.{key}") for key, v in value.items()}


class _Randn:
    """CMA-ES's normal sampler drawn from the learner's own Generator."""

    def __init__(self, rng):
        self.rng = rng

    def __call__(self, *shape):
        return self.rng.standard_normal(shape)


class CMAES:
    """Black-box CMA-ES over the vector of the network's synapses (with a hidden layer: the
    state -> hidden and hidden -> action blocks; the blocks without synapses stay 0).

    Each candidate plays one episode with the softmax policy; its fitness is that
    episode's return (CMA-ES minimises -return). Every episode counts towards the budget.
    ``weights`` is the distribution mean, the policy CMA-ES currently believes in.

    A checkpoint holds no pycma object: pycma is deterministic given its normal draws, so the
    state is the sampler's state before every ``ask`` and the fitnesses told, and ``restore``
    replays the generations.
    """

    PRELOAD = ("cma",)  # imported once in the runner's fork server, not in every worker
    PARAMS = {
        "beta": P.beta(1.0),
        "sigma0": P.Param(1.0, lambda v, f: checks.number(P.weight(v, f), f, low=0, low_open=True),
                          f"initial step size, in (0, {P.MAX_WEIGHT:g}] (Decision: the thesis gives none)"),
        "options": P.Param(P.OPTIONAL, _options, "a table of pycma options, e.g. {CMA_diagonal = true}"),
        "hidden": P.HIDDEN,
        "fixed_neuron": P.Param(P.OPTIONAL, P.flag,
                                "true: the first neuron of every winner-take-all population has no synapses and "
                                "potential 0, which halves the parameters of binary populations without changing "
                                "what the network can express (thesis 5.1.1); absent or false: every synapse"),
    }

    def __init__(self, network: net.Network, activation, sigma0: float = 1.0, seed=None, options=None,
                 fixed_neuron: bool = False):
        if not isinstance(activation, Softmax):
            raise ValueError("CMA-ES plays its candidates with the softmax activation; give beta, not epsilon")
        self.network, self.activation = network, activation
        self.rng = np.random.default_rng(seed)
        self._opts = {"randn": _Randn(self.rng), "verbose": -9, "verb_log": 0, "verb_disp": 0, "seed": math.nan}
        self._opts.update(options or {})
        self._sigma0 = sigma0
        self._free = self.free_weights(network, fixed_neuron)  # the weights CMA-ES searches over
        n = int(self._free.sum())
        if n > MAX_FULL_COVARIANCE and not self._opts.get("CMA_diagonal"):
            raise ValueError(f"CMA-ES over {n} weights would keep a {n} x {n} covariance matrix; above "
                             f"{MAX_FULL_COVARIANCE} weights give options = {{CMA_diagonal = true}} in the spec")
        self._start()
        self._return = 0.0
        self._load_candidate()

    def _start(self):
        import cma  # here, not at the top: importing pycma costs seconds (scipy.stats, pyplot) and only CMA-ES needs it

        self.es = cma.CMAEvolutionStrategy(np.zeros(int(self._free.sum())), self._sigma0, self._opts)
        self._ask_states, self._told = [], []  # the replay record: sampler state before each ask, fitnesses told
        self._ask()

    def _ask(self):
        self._ask_states.append(checkpoint.generator_state(self.rng))
        self._candidates, self._fitness = self.es.ask(), []

    def state(self) -> dict:
        """At an episode boundary: the replay record, this generation's fitnesses so far, the sampler."""
        return {"ask_states": np.array(self._ask_states), "told": np.array(self._told, float).reshape(
                    len(self._told), len(self._candidates)), "fitness": np.array(self._fitness, float),
                "rng": checkpoint.generator_state(self.rng)}

    def restore(self, state: dict) -> None:
        """Replays every told generation from the stored sampler states: the same pycma state, bit for bit."""
        ask_states, told = state["ask_states"], state["told"]
        if told.ndim != 2 or len(ask_states) != len(told) + 1:
            raise ValueError(f"the checkpoint's CMA-ES record is inconsistent ({len(ask_states)} asks, "
                             f"{len(told)} generations told)")
        checkpoint.set_generator_state(self.rng, ask_states[0])
        self._start()
        for ask_state, fitness in zip(ask_states[1:], told):
            self.es.tell(self._candidates, list(fitness))
            self._told.append(list(fitness))
            checkpoint.set_generator_state(self.rng, ask_state)
            self._ask()
        self._fitness = [float(f) for f in state["fitness"]]
        checkpoint.set_generator_state(self.rng, state["rng"])
        self._load_candidate()

    @classmethod
    def create(cls, network, params: dict, seed=None) -> "CMAES":
        return cls(network.with_hidden(P.hidden_of(params)), activation_of(params), sigma0=float(params["sigma0"]),
                   seed=seed, options=params.get("options"), fixed_neuron=params.get("fixed_neuron", False))

    @staticmethod
    def free_weights(network: net.Network, fixed_neuron: bool = False) -> np.ndarray:
        """A mask over theta of the weights CMA-ES searches over: every synapse, or with
        ``fixed_neuron`` all but those into the first neuron of each population. Softmax depends
        only on differences of potentials within a population, so fixing one at 0 loses nothing."""
        free = network.synapses()
        if fixed_neuron:
            for c in network.connections:
                first = c.cols.start + c.population_size * np.arange(c.n_populations)
                free[c.rows, first] = False
        return free

    def _load_candidate(self):
        self.network.theta[self._free] = self._candidates[len(self._fitness)]

    @property
    def weights(self) -> np.ndarray:
        weights = np.zeros(self.network.theta.shape)
        weights[self._free] = self.es.mean
        return weights

    def act(self, observation):
        winners, _ = self.network.forward(observation, lambda u: self.activation.choose(u, self.rng))
        return self.network.action(winners)

    def observe(self, reward: float, last: bool) -> None:
        self._return += reward
        if not last:
            return
        self._fitness.append(-self._return)
        self._return = 0.0
        if len(self._fitness) == len(self._candidates):
            self.es.tell(self._candidates, self._fitness)
            self._told.append(self._fitness)
            self._ask()
        self._load_candidate()
