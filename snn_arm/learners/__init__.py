"""The learners of thesis 4.2 (and ``vf_global_explore``, beyond it) behind one two-call interface.

    action = learner.act(observation)     # sample the network (or a CMA-ES candidate)
    learner.observe(reward, last)         # learn from the step's reward (or keep it for later);
                                          # at a time-limit cut-off, also next_observation= (``observer``)

Every learner class declares its hyperparameters once, in ``PARAMS`` (default and check, see
``params``); table 5.1's values are the defaults. Learners are found by name through one door,
``learner_class``: the entry-point group ``snn_arm.learners``, where snn-arm declares its own and an
installed package its plug-ins (``plugins``; the contract: docs/learners.md). ``make`` builds one
by name, and the spec checker reads ``PARAMS`` through ``resolve``.
"""

from __future__ import annotations

import inspect

from snn_arm import checkpoint
from snn_arm import network as net
from snn_arm.learners import plugins
from snn_arm.learners.activation import EpsilonGreedy, Softmax, activation_of
from snn_arm.learners.actor_critic import ActorCritic
from snn_arm.learners.cma_es import CMAES, MAX_FULL_COVARIANCE
from snn_arm.learners.explore import VFGlobalExplore
from snn_arm.learners.hebbian import Hebbian, Reinforce, VFGlobal, VFLocal
from snn_arm.learners.params import MissingDependency, Param
from snn_arm.learners.plugins import GROUP
from snn_arm.learners.reinforce_mc import ReinforceMC

__all__ = ["ActorCritic", "CMAES", "EpsilonGreedy", "GROUP", "Hebbian", "MAX_FULL_COVARIANCE", "MissingDependency",
           "Param", "REGISTRY", "Reinforce", "ReinforceMC", "Softmax", "VFGlobal", "VFGlobalExplore", "VFLocal",
           "activation_of", "available", "data_state", "describe", "greedy_policy", "learner_class", "make",
           "observer", "resolve"]

# The learner classes loaded so far, by name (a test may plant one here).
REGISTRY: dict[str, type] = {}


def available() -> list[str]:
    """The names a spec may give: every learner declared in the entry-point group (snn-arm's first)."""
    return list(dict.fromkeys([*plugins.entries(), *REGISTRY]))


def describe(learner: str) -> str:
    """``'name' (package version)``: a learner and where it comes from, for messages."""
    entry = plugins.entries().get(learner)
    return f"{learner!r} ({entry.origin})" if entry is not None else repr(learner)


def learner_class(learner: str):
    """The class of the learner named ``learner`` — the one lookup of a learner name (specs, runs,
    plots, render, sweeps). ValueError naming it when no installed package declares it, or when
    its plug-in cannot be loaded or breaks the contract."""
    if learner in REGISTRY:
        return REGISTRY[learner]
    found = plugins.entries()
    if not isinstance(learner, str) or learner not in found:
        raise ValueError(f"unknown learner {learner!r}; valid learners: {', '.join(available())} (no installed "
                         f"package declares {learner!r} in the entry-point group {GROUP})")
    REGISTRY[learner] = plugins.load(found[learner])
    return REGISTRY[learner]


def _plugin_error(learner: str, what: str, error: Exception) -> ValueError:
    return ValueError(f"learner {describe(learner)}: {what} raised {type(error).__name__}: {error}")


def resolve(learner: str, params: dict, where: str = "params") -> dict:
    """``params`` checked against the learner's declared ones, with its defaults filled in."""
    from snn_arm.learners import params as P

    declared = learner_class(learner).PARAMS
    try:
        return P.resolve(learner, declared, params, where)
    except ValueError:
        raise
    except Exception as error:  # noqa: BLE001 - a plug-in's broken check: one line naming it
        raise _plugin_error(learner, "a PARAMS check", error) from error


def make(learner: str, network: net.Network, params: dict, seed=None):
    """A learner by name (one of ``available()``) with hyperparameters ``params`` over its defaults."""
    cls = learner_class(learner)
    resolved = resolve(learner, params)
    try:
        made = cls.create(network, resolved, seed=seed)
        missing = [name for name in ("network", "weights") if not hasattr(made, name)]
    except ValueError:
        raise  # a hyperparameter the learner refuses: the spec checker names the method
    except Exception as error:  # noqa: BLE001 - a plug-in's broken constructor: one line naming it
        raise _plugin_error(learner, "create", error) from error
    if missing:
        raise ValueError(f"learner {describe(learner)}: the learner create returns has no {', '.join(missing)} "
                         "(docs/learners.md)")
    return made


def data_state(learner) -> dict:
    """``learner.state()``, once it is data a checkpoint can hold without pickle (nested dicts of
    arrays, numbers, strings); ValueError naming the entry that is not."""
    state = learner.state()
    if not isinstance(state, dict):
        raise ValueError(f"state() must return a dict, got {type(state).__name__}")
    checkpoint.flatten(state)
    return state


def observer(learner):
    """``observe(reward, last, next_observation)`` as the runner calls it. ``next_observation`` is
    the observation a step led to when the time limit cut the episode off (last, yet the task did not
    end: dm_env's discount > 0, Gymnasium's ``truncated``), else None. A learner whose ``observe``
    takes a ``next_observation`` keyword receives it, to bootstrap gamma V(s') from; others are
    called as ``observe(reward, last)``."""
    observe = learner.observe
    if "next_observation" in inspect.signature(observe).parameters:
        return observe
    return lambda reward, last, next_observation=None: observe(reward, last)


def greedy_policy(learner, rng):
    """``act(observation) -> action``: the learner's greedy policy, which the runner evaluates. A
    learner whose policy is not the network's weights defines ``greedy(rng)``; by default the
    network plays ``weights`` greedily (top neuron per population, ties broken by ``rng``)."""
    if hasattr(learner, "greedy"):
        return learner.greedy(rng)
    return learner.network.policy(learner.weights, rng)
