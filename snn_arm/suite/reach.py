"""Domain ``reach``: the one-step reaching tasks of thesis 5.1 (docs/tasks.md).

One episode is one decision: from the home pose (all q = 0) the action's bits set the
absolute joint targets, the servos settle, the reward is ``-||EE - target||`` and the
episode ends (discount 0). Joint i takes ``VALUES[2*b[2i] + b[2i+1]]``, wrapped to
(-pi, pi] as the physical target. The target is (+R, 0) or (-R, 0), R = n_links *
link_length, chosen by the task's state; ``complex_parity`` (beyond the thesis) asks for (-R, 0) when an
odd number of the first three state bits is 1.
"""

from __future__ import annotations

import numpy as np
from dm_control.suite import base
from dm_control.utils import containers
from dm_env import specs

from snn_arm import model as model_lib
from snn_arm.suite import common

VALUES = (np.pi / 2, np.pi, 3 * np.pi / 2, 2 * np.pi)
# The physical targets: VALUES wrapped to (-pi, pi]; 2*pi is 0 and 3*pi/2 is -pi/2.
TARGET_ANGLES = np.array([np.pi / 2, np.pi, -np.pi / 2, 0.0])
SETTLE_TIME = 0.2  # s of physics per decision; see the settling measurement in docs/tasks.md
N_STATE_BITS = 20
HIT_RADIUS = 0.5  # link lengths

SUITE = containers.TaggedTasks()

# Which of the two targets a state asks for: 0 -> (+R, 0), 1 -> (-R, 0).
_LABELS = {
    "constant": lambda state: 0,
    "binary": lambda state: int(state),
    "complex_constant": lambda bits: 0,
    "complex_bit": lambda bits: int(bits[0]),
    "complex_or": lambda bits: int(bits[0] | bits[1]),
    "complex_xor": lambda bits: int(bits[0] ^ bits[1]),
    "complex_parity": lambda bits: int(bits[0] ^ bits[1] ^ bits[2]),
}
# How many of the first state bits each complex rule reads.
RULE_BITS = {"complex_constant": 0, "complex_bit": 1, "complex_or": 2, "complex_xor": 2, "complex_parity": 3}


def joint_targets(bits: np.ndarray) -> np.ndarray:
    """Absolute joint targets from (n_links, 2) bits: the first bit is the high one."""
    return TARGET_ANGLES[2 * bits[:, 0] + bits[:, 1]]


def _make(task_name: str, random, n_links, link_length, n_states, n_state_bits, environment_kwargs):
    physics = common.Physics.from_xml_string(model_lib.make_arm(n_links, link_length, task="reach"))
    task = Reach(task_name, n_links=n_links, link_length=link_length, n_states=n_states,
                 n_state_bits=n_state_bits, random=random)
    n_sub_steps = int(round(SETTLE_TIME / physics.timestep()))
    return common.make_environment(physics, task, environment_kwargs, n_sub_steps=n_sub_steps)


@SUITE.add()
def constant(random=None, n_links=10, link_length=1.0, environment_kwargs=None):
    """One state; the target is (+R, 0)."""
    return _make("constant", random, n_links, link_length, 1, None, environment_kwargs)


@SUITE.add()
def binary(random=None, n_links=10, link_length=1.0, environment_kwargs=None):
    """Two equally likely states; state 0 -> (+R, 0), state 1 -> (-R, 0)."""
    return _make("binary", random, n_links, link_length, 2, None, environment_kwargs)


def _complex(task_name):
    def factory(random=None, n_links=10, link_length=1.0, n_state_bits=N_STATE_BITS, environment_kwargs=None):
        return _make(task_name, random, n_links, link_length, None, n_state_bits, environment_kwargs)

    factory.__name__ = task_name
    factory.__doc__ = f"2^n_state_bits uniform bit-string states; target by {task_name.split('_')[1]}."
    return SUITE.add()(factory)


complex_constant = _complex("complex_constant")
complex_bit = _complex("complex_bit")
complex_or = _complex("complex_or")
complex_xor = _complex("complex_xor")
complex_parity = _complex("complex_parity")


class Reach(base.Task):
    """Reach one of two targets in one decision; the state says which."""

    def __init__(self, name, n_links, link_length, n_states=None, n_state_bits=None, random=None):
        super().__init__(random=random)
        if n_state_bits is not None:
            min_bits = max(1, RULE_BITS[name])
            if not isinstance(n_state_bits, (int, np.integer)) or n_state_bits < min_bits:
                raise ValueError(f"n_state_bits must be an integer >= {min_bits} for {name}, got {n_state_bits!r}")
        self.name = name
        self._n_links = int(n_links)
        self._n_states = n_states
        self._n_state_bits = n_state_bits
        self._label = _LABELS[name]
        self._reach = n_links * link_length
        self._link_length = link_length
        self._state = None
        self._target = None
        self.hit_wall = False  # no walls here; the same attribute as navigate's

    @property
    def targets(self) -> np.ndarray:
        """The two targets, (+R, 0) and (-R, 0), as rows: row ``label(state)`` is a state's."""
        return np.array([[self._reach, 0.0], [-self._reach, 0.0]])

    def label(self, state) -> int:
        """Which target a state asks for: 0 -> (+R, 0), 1 -> (-R, 0)."""
        return self._label(state)

    def target_of(self, state) -> np.ndarray:
        """The (x, y) target a state asks for."""
        return self.targets[self.label(state)]

    @property
    def target(self) -> np.ndarray:
        return self._target

    def initialize_episode(self, physics):
        # State distribution: uniform over states (or over bit strings).
        if self._n_state_bits is None:
            self._state = self.random.randint(self._n_states)
        else:
            self._state = self.random.randint(2, size=self._n_state_bits).astype(np.int8)
        self._target = self.target_of(self._state)
        physics.data.mocap_pos[0, :2] = self._target
        super().initialize_episode(physics)

    def before_step(self, action, physics):
        physics.set_control(joint_targets(common.check_bits(action, self._n_links)))

    def action_spec(self, physics):
        return common.action_spec(self._n_links)

    def observation_spec(self, physics):
        if self._n_state_bits is None:
            state = specs.DiscreteArray(self._n_states, dtype=np.int64, name="state")
        else:
            state = specs.BoundedArray((self._n_state_bits,), np.int8, 0, 1, name="state")
        return {"state": state, **common.extra_observation_specs(self._n_links, self._link_length,
                                                                 TARGET_ANGLES.min(), TARGET_ANGLES.max())}

    def get_observation(self, physics):
        state = np.int64(self._state) if self._n_state_bits is None else self._state.copy()
        return {"state": state, **common.extra_observations(physics)}

    def get_reward(self, physics):
        return -self.distance_to_target(physics)

    def get_termination(self, physics):
        return 0.0  # one decision per episode

    def distance_to_target(self, physics) -> float:
        """Euclidean distance from the end effector to the target."""
        return float(np.linalg.norm(physics.end_effector_position() - self._target))

    def target_hit(self, physics) -> bool:
        """The EE is on the target. Quarter-turn joints put the EE on the lattice of link
        lengths, so any pose is either on the target or at least one link away."""
        return self.distance_to_target(physics) < HIT_RADIUS * self._link_length
