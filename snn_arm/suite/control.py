"""Domains from dm_control's own suite (``cartpole``, ``pendulum``), seen through populations.

    env = snn_arm.suite.load("cartpole", "swingup", task_kwargs={"random": 0})

dm_control's physics, reward, time limit and initial states are used unchanged: the task here
wraps dm_control's task and only translates what goes in and out.

- **State**: every dimension of every observation entry is cut into bins by ``edges``
  (increasing inner edges; the outer bins are open, so a value beyond the range still has a
  bin). Dimension k of entry ``name`` is the observation ``name[k]``, a ``DiscreteArray``
  whose value is the bin index: one state population per dimension, its active neuron the bin.
  The floats themselves are passed on too, for users; the network ignores them.
- **Groups** (optional): a population per group of dimensions, one neuron per combination of
  their bins (``groups = [["orientation[0]", "orientation[1]", "velocity[0]"]]`` is a table over
  angle x speed), beside the dimensions' own populations; ``groups = "pairs"`` makes one per
  pair of dimensions. One population per dimension makes every potential a sum of one term
  per dimension, which cannot express a rule like "push with the swing, unless near the top"
  (the XOR limit of thesis 5.1.2); a group's population can.
- **Action**: ``n_bits`` binary partial actions per actuator; the force is
  ``low + (high - low) * (number of 1 bits) / n_bits`` across the actuator's control range,
  so every bit pushes the force up by the same step and half the bits set is the middle
  (0 for a symmetric range, which dm_control's control costs reward).
- **Decisions** (``repeat``): a decision holds its force for ``repeat`` of dm_control's control
  steps and its reward is the sum of theirs, so an episode's return is dm_control's return
  (0 to 1000) whatever ``repeat`` is; only the number of decisions is divided by it. One
  control step (10 ms for cart-pole) moves the state so little that one decision's effect is
  lost in the noise of the others; holding it a few steps makes it visible.

``wrap`` does this for any dm_control suite task with a 1-D action; the tasks registered in
``SUITES`` carry their bin edges (``EDGES``, with the reasons for each). dm_control rewards lie
in [0, 1] per step; the task reports ``distance_to_target`` = 1 - the last reward and
``target_hit`` when that reward was the maximum, 1 (there is no target cell; nothing is hit).
"""

from __future__ import annotations

import collections
import importlib
import inspect

import dm_env
import numpy as np
from dm_control.rl import control
from dm_control.suite import base
from dm_control.utils import containers
from dm_env import specs

from snn_arm import model as model_lib
from snn_arm.suite import common

N_BITS = 4  # force levels low, ..., high in quarters: -1, -0.5, 0, 0.5, 1 for cart-pole and pendulum


def _uniform(low, high, n_bins):
    """Inner edges of ``n_bins`` equal bins over [low, high] (the outer two reach beyond it)."""
    return tuple(np.linspace(low, high, n_bins + 1)[1:-1].round(6).tolist())


def _halving(largest, n):
    """Edges 0, +-largest, +-largest/2, ..., +-largest/2^(n-1): bins halve in width towards 0."""
    side = largest / 2.0 ** np.arange(n)
    return tuple(np.concatenate([-side, [0.0], side[::-1]]).round(6).tolist())


# Bin edges per task, per observation entry, one tuple per dimension; why these:
# - Balancing happens near the upright equilibrium, where every quantity is small (a
#   balancing pole stays within a few degrees, its speeds within a fraction of a rad/s or m/s),
#   while a swing-up covers the whole range. So the signed quantities get bins that halve in
#   width towards 0 (``_halving``): fine where balancing needs it, coarse in a swing, and an
#   edge at 0 for every sign.
# - sin of the pole angle: down to 1/64 (about 1 degree). cos: 8 equal bins over [-1, 1]
#   (near upright cos hardly changes; it tells top from bottom and sides).
# - Largest edges from the physics: the cart's slider ends at +-1.8 m (edge 1.6 m); a pole
#   falling from upright reaches about 7.7 rad/s (cart-pole) or 8.9 rad/s (pendulum: mass 1 kg
#   at 0.5 m: sqrt(2 m g 2l / (m l^2))), so the outer velocity edge is 8 rad/s; the cart, pushed
#   by at most 10 N over its 3.6 m rail, stays within a few m/s (edge 4 m/s).
EDGES = {
    "cartpole": {
        "position": (_halving(1.6, 6), _uniform(-1, 1, 8), _halving(1.0, 7)),
        "velocity": (_halving(4.0, 7), _halving(8.0, 9)),
    },
    "pendulum": {
        "orientation": (_uniform(-1, 1, 8), _halving(1.0, 7)),
        "velocity": (_halving(8.0, 9),),
    },
}

SUITES = {"cartpole": containers.TaggedTasks(), "pendulum": containers.TaggedTasks()}


def _dm_factory(domain: str, task: str):
    try:
        module = importlib.import_module(f"dm_control.suite.{domain}")
    except ImportError:
        raise ValueError(f"dm_control's suite has no domain {domain!r}") from None
    if task not in module.SUITE:
        raise ValueError(f"dm_control's {domain} domain has no task {task!r}; it has {', '.join(module.SUITE)}")
    return module.SUITE[task]


class Environment(control.Environment):
    """dm_control's Environment, one decision held for ``repeat`` of its steps (rewards summed)."""

    def __init__(self, physics, task, repeat: int = 1, **kwargs):
        super().__init__(physics, task, **kwargs)
        self.repeat = repeat

    def step(self, action):
        """dm_control's ``step`` ``repeat`` times, up to the episode's end, observing only the last
        control step (the held steps' observations are never seen: a quarter of a step's time)."""
        if self._reset_next_step:  # stepping a finished (or fresh) episode resets it, as dm_control does
            return self.reset()
        physics, task, reward = self._physics, self._task, 0.0
        for _ in range(self.repeat):
            task.before_step(action, physics)
            physics.step(self._n_sub_steps)
            task.after_step(physics)
            reward += task.get_reward(physics)
            self._step_count += 1
            discount = 1.0 if self._step_count >= self._step_limit else task.get_termination(physics)
            if discount is not None:
                break
        observation = task.get_observation(physics)
        if self._flat_observation:
            observation = control.flatten_observation(observation)
        if discount is None:
            return dm_env.TimeStep(dm_env.StepType.MID, reward, 1.0, observation)
        self._reset_next_step = True
        return dm_env.TimeStep(dm_env.StepType.LAST, reward, discount, observation)


# As many partial actions as the largest arm's (model.MAX_LINKS joints, two bits each): the network's
# action layer is never larger than on the arm's tasks.
MAX_BITS = common.BITS_PER_JOINT * model_lib.MAX_LINKS


def _positive_int(value, name, high):
    if not (isinstance(value, (int, np.integer)) and not isinstance(value, bool) and 1 <= value <= high):
        raise ValueError(f"{name} must be an integer >= 1 and <= {high}, got {value!r}")
    return int(value)


def wrap(domain: str, task: str, edges: dict, n_bits: int = N_BITS, groups=None, repeat: int = 1, random=None,
         environment_kwargs=None) -> Environment:
    """dm_control's ``domain/task`` (its physics, reward and time limit) with binned observations
    and bit actions. ``edges``: per observation entry, one sequence of increasing inner bin edges
    per dimension; ``groups``: None, "pairs" or a list of lists of dimension names ("name[k]");
    ``repeat``: dm_control control steps per decision. ``random`` seeds dm_control's initial states."""
    n_bits = _positive_int(n_bits, "n_bits", MAX_BITS)
    return held(domain, task, repeat, random, environment_kwargs,
                wrapper=lambda inner: Binned(inner.task, edges, n_bits, inner.physics, groups))


def held(domain: str, task: str, repeat: int = 1, random=None, environment_kwargs=None, wrapper=None) -> Environment:
    """dm_control's ``domain/task`` (physics, reward, time limit, initial states seeded by ``random``),
    each decision held for ``repeat`` control steps; its task is ``wrapper(inner env)`` if given, else
    dm_control's own (its float observations and continuous action, as the deep-RL comparison of
    benchmarks/wrapper_cost.py uses it)."""
    factory = _dm_factory(domain, task)
    time_limit = inspect.signature(factory).parameters["time_limit"].default
    inner = factory(random=random)
    # A decision holds at most the episode's control steps (dm_control's time limit).
    repeat = _positive_int(repeat, "repeat", int(round(time_limit / inner.control_timestep())))
    return common.make_environment(inner.physics, inner.task if wrapper is None else wrapper(inner),
                                   environment_kwargs, environment_class=Environment, repeat=repeat,
                                   time_limit=time_limit,
                                   n_sub_steps=int(round(inner.control_timestep() / inner.physics.timestep())))


def _check_edges(edges, observation) -> dict:
    """``edges`` as float arrays, checked against an observation of the task: ValueError naming the entry."""
    if not isinstance(edges, dict):
        raise ValueError(f"edges must be a table of observation entries ({', '.join(observation)}), got {edges!r}")
    checked = {}
    for name, value in observation.items():
        if name not in edges:
            raise ValueError(f"edges: missing for observation entry {name!r} (entries: {', '.join(observation)})")
        n_dims = np.asarray(value).size
        dims = edges[name]
        if not isinstance(dims, (list, tuple)) or len(dims) != n_dims:
            raise ValueError(f"edges.{name}: {n_dims} dimensions need {n_dims} lists of edges, got {dims!r}")
        checked[name] = []
        for k, dim in enumerate(dims):
            # Only a flat list of real numbers: a nested or ragged one is not flattened into edges.
            numbers = (isinstance(dim, np.ndarray) and dim.ndim == 1 and dim.dtype.kind in "iuf") or (
                isinstance(dim, (list, tuple)) and all(
                    isinstance(x, (int, float, np.integer, np.floating)) and not isinstance(x, bool) for x in dim))
            e = np.asarray(dim, float) if numbers else None
            if e is None or e.size < 1 or not np.isfinite(e).all() or (np.diff(e) <= 0).any():
                raise ValueError(f"edges.{name}[{k}]: must be a non-empty list of increasing finite numbers, "
                                 f"got {dim!r}")
            checked[name].append(e)
    extra = set(edges) - set(observation)
    if extra:
        raise ValueError(f"edges: unknown observation entry {sorted(extra)[0]!r} (entries: {', '.join(observation)})")
    return checked


def _check_groups(groups, dimensions: list[str]) -> list[tuple[str, ...]]:
    """``groups`` as tuples of dimension names: ValueError naming what is wrong."""
    if groups is None:
        return []
    if groups == "pairs":
        return [(a, b) for i, a in enumerate(dimensions) for b in dimensions[i + 1:]]
    if not isinstance(groups, (list, tuple)):
        raise ValueError(f'groups must be "pairs" or a list of lists of dimension names, got {groups!r}')
    checked = []
    for k, group in enumerate(groups):
        if not isinstance(group, (list, tuple)) or len(group) < 2 or len(set(group)) != len(group):
            raise ValueError(f"groups[{k}]: must be a list of two or more different dimension names, got {group!r}")
        for name in group:
            if name not in dimensions:
                raise ValueError(f"groups[{k}]: unknown dimension {name!r}; dimensions: {', '.join(dimensions)}")
        checked.append(tuple(group))
    return checked


class Binned(base.Task):
    """A dm_control task seen through bins (observations) and bits (actions); everything else is
    the wrapped task's."""

    def __init__(self, task: base.Task, edges: dict, n_bits: int, physics, groups=None):
        super().__init__(random=task.random)
        self.task = task
        inner_spec = task.action_spec(physics)
        if inner_spec.shape != (1,):
            raise ValueError(f"the wrapper maps bits to one actuator; this task's action has shape {inner_spec.shape}")
        self._low, self._high = float(inner_spec.minimum[0]), float(inner_spec.maximum[0])
        self.n_bits = int(n_bits)
        self.edges = _check_edges(edges, task.get_observation(physics))
        self.sizes = {f"{name}[{k}]": e.size + 1 for name, dims in self.edges.items() for k, e in enumerate(dims)}
        self.groups = _check_groups(groups, list(self.sizes))
        # All edges in one table, rows padded with +inf: a value's bin is the count of edges <= it.
        dims = [e for entry in self.edges.values() for e in entry]
        self._table = np.full((len(dims), max(e.size for e in dims)), np.inf)
        for row, e in zip(self._table, dims):
            row[:e.size] = e
        names = list(self.sizes)
        self._keys = names + ["x".join(group) for group in self.groups]
        self._group_index = [([names.index(d) for d in group], [self.sizes[d] for d in group]) for group in self.groups]
        self._reward = 0.0
        self.hit_wall = False  # no walls: the runner and the videos read it for every task

    @property
    def random(self):
        return self.task.random  # the wrapped task's initial states are the episode's randomness

    def force(self, action) -> np.ndarray:
        """The actuator's command: low + (high - low) * (number of 1 bits) / n_bits."""
        bits = np.asarray(action)
        if bits.shape != (self.n_bits,) or not common.are_bits(bits):
            raise ValueError(f"action must be {self.n_bits} bits (0 or 1), got {bits.tolist()!r}")
        return np.array([self._low + (self._high - self._low) * bits.sum() / self.n_bits])

    def bins(self, observation) -> dict:
        """{"name[k]": bin index of dimension k of entry name}: the active neuron per population."""
        values = np.concatenate([np.asarray(observation[name], float).reshape(-1) for name in self.edges])
        index = (self._table <= values[:, None]).sum(axis=1)
        # A group's neuron: the combination's index, the group's last dimension counting fastest.
        groups = [np.ravel_multi_index(index[dims], sizes) for dims, sizes in self._group_index]
        return dict(zip(self._keys, np.concatenate([index, groups]).astype(np.int64)))

    def initialize_episode(self, physics):
        self.task.initialize_episode(physics)
        self._reward = 0.0

    def before_step(self, action, physics):
        self.task.before_step(self.force(action), physics)

    def after_step(self, physics):
        self.task.after_step(physics)

    def action_spec(self, physics):
        return specs.BoundedArray((self.n_bits,), np.int8, 0, 1, name="partial_actions")

    def observation_spec(self, physics):
        spec = collections.OrderedDict()
        for name, dims in self.edges.items():
            for k, e in enumerate(dims):
                spec[f"{name}[{k}]"] = specs.DiscreteArray(e.size + 1, dtype=np.int64, name=f"{name}[{k}]")
        for group in self.groups:
            name = "x".join(group)
            spec[name] = specs.DiscreteArray(int(np.prod([self.sizes[d] for d in group])), dtype=np.int64, name=name)
        for name, value in self.task.get_observation(physics).items():
            value = np.asarray(value)
            spec[name] = specs.Array(value.shape, value.dtype, name=name)
        return spec

    def get_observation(self, physics):
        observation = self.task.get_observation(physics)
        return collections.OrderedDict(**self.bins(observation), **observation)

    def get_reward(self, physics):
        self._reward = float(self.task.get_reward(physics))
        return self._reward

    def get_termination(self, physics):
        return self.task.get_termination(physics)

    def distance_to_target(self, physics=None) -> float:
        """1 - the last step's reward: how far below dm_control's per-step maximum it was."""
        return 1.0 - self._reward

    def target_hit(self, physics=None) -> bool:
        """Whether the last step's reward was the maximum, 1 (e.g. the pendulum within 8 degrees of upright)."""
        return self._reward >= 1.0


def _register(domain: str, task: str):
    def factory(random=None, edges=None, n_bits=N_BITS, groups=None, repeat=1, environment_kwargs=None):
        return wrap(domain, task, EDGES[domain] if edges is None else edges, n_bits, groups, repeat, random,
                    environment_kwargs)

    factory.__name__ = task
    factory.__doc__ = f"dm_control's {domain}/{task} through bins and bits (edges: ``EDGES[{domain!r}]``)."
    SUITES[domain].add()(factory)


for _domain, _task in (("cartpole", "balance"), ("cartpole", "swingup"), ("pendulum", "swingup")):
    _register(_domain, _task)
