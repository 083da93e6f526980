"""How a learner declares its hyperparameters: once, with default and check, read by the spec checker."""

from __future__ import annotations

import dataclasses
from typing import Any, Callable

from snn_arm import checks


class MissingDependency(ValueError):
    """Raised by a learner's ``create`` when an optional dependency it needs is not installed; the
    message says what to install. Results of such a learner can still be read (``spec.parse_spec``)."""


REQUIRED = object()  # a Param default: the spec must give it
OPTIONAL = object()  # a Param default: absent unless the spec gives it


@dataclasses.dataclass(frozen=True)
class Param:
    """One hyperparameter: its default (or REQUIRED / OPTIONAL), a check ``check(value, field) -> value``
    that raises ValueError naming ``field``, and what it means."""

    default: Any
    check: Callable[[Any, str], Any]
    help: str


# The largest initial weight (or CMA-ES step) a spec may give. Every reward and return of the tasks
# lies within +-2e4 (an arm of model.MAX_LINKS links of length 100 spans 2e4; dm_control's returns 0
# to 1000), so a weight of 1e6 already decides every softmax alone; a larger start is a slip that ends
# in overflow ("diverged") or in meaningless weights.
MAX_WEIGHT = 1e6


def weight(value, field):
    """A weight-sized number, |value| <= MAX_WEIGHT: ValueError naming ``field``."""
    return checks.number(value, field, low=-MAX_WEIGHT, high=MAX_WEIGHT)


def alpha(default: float) -> Param:
    return Param(default, lambda v, f: checks.number(v, f, low=0), "learning rate, >= 0")


def beta(default: float) -> Param:
    return Param(default, lambda v, f: checks.number(v, f, low=0, low_open=True),
                 "softmax inverse temperature, > 0 (the default activation)")


EPSILON = Param(OPTIONAL, lambda v, f: checks.number(v, f, low=0, high=1),
                "epsilon-greedy exploration rate in [0, 1]; replaces the softmax's beta")


def flag(value, field):
    """``value`` if it is true or false, else ValueError naming ``field``."""
    if not isinstance(value, bool):
        raise ValueError(f"{field}: must be true or false, got {value!r}")
    return value


HIDDEN = Param(OPTIONAL, lambda v, f: checks.number(v, f, low=0, integer=True),
               "hidden binary populations between the state and action layers (thesis figure 7.1), an "
               "integer >= 0; 0 or absent: the two-layer network")


HIDDEN_ALPHA = Param(OPTIONAL, lambda v, f: checks.number(v, f, low=0),
                     "learning rate of the state -> hidden synapses, >= 0 (needs hidden > 0); absent: alpha")


def hidden_of(params: dict) -> int:
    """The hidden populations a method's network has (absent: none, the two-layer network)."""
    return int(params.get("hidden", 0))


def resolve(name: str, declared: dict[str, Param], given: dict, where: str) -> dict:
    """The learner's hyperparameters: ``given`` checked field by field, defaults filled in for the rest.

    Raises ValueError naming ``where.field`` for a field the learner does not take, a bad value, a
    missing required one, or both ``beta`` and ``epsilon`` (softmax or epsilon-greedy, not both).
    """
    for key in given:
        if key not in declared:
            raise ValueError(f"{where}.{key}: {name} does not use {key}; it takes {', '.join(declared)}")
    checked = {key: declared[key].check(value, f"{where}.{key}") for key, value in given.items()}
    if "epsilon" in checked and "beta" in checked:
        raise ValueError(f"{where}: give beta (softmax) or epsilon (epsilon-greedy), not both")
    defaults = {}
    for key, param in declared.items():
        if param.default is REQUIRED and key not in checked:
            raise ValueError(f"{where}.{key}: missing; {name} needs it ({param.help})")
        if param.default is REQUIRED or param.default is OPTIONAL or (key == "beta" and "epsilon" in checked):
            continue
        defaults[key] = param.default
    return {**defaults, **checked}  # stored resolved: defaults first, as the table lists them
