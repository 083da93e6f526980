"""What the reach and navigate domains share: the Physics, the bits of an action, kwargs checks."""

from __future__ import annotations

import contextlib
import inspect

import mujoco
import mujoco.rollout
import numpy as np
from dm_control import mujoco as dm_mujoco
from dm_control.rl import control
from dm_env import specs

from snn_arm import checks
from snn_arm import model as model_lib

BITS_PER_JOINT = 2  # each joint is driven by two binary partial actions


class Physics(dm_mujoco.Physics):
    """The arm's physics, with the quantities the rewards are made of."""

    def _reload_from_data(self, data):
        super()._reload_from_data(data)
        m, d = self.model.ptr, self.data.ptr
        ee = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "end_effector")
        # Views into MjData, made once: wrapping a field anew costs more than reading it.
        self._ee_xy = d.site_xpos[ee, :2]
        self._qpos, self._ctrl = d.qpos, d.ctrl
        self._wall_sensor = sensor_address(m, model_lib.WALL_SENSOR)
        self._touched_wall = False
        # The state mj_resetData gives, kept to be restored in one cheap call (reset_context).
        self._state_spec = mujoco.mjtState.mjSTATE_INTEGRATION
        fresh = mujoco.MjData(m)
        self._home = np.empty(mujoco.mj_stateSize(m, self._state_spec))
        mujoco.mj_getState(m, fresh, self._home, self._state_spec)
        self._substeps = Substeps(m, d) if self._wall_sensor is not None else None

    def set_control(self, control) -> None:
        np.copyto(self._ctrl, control)

    @contextlib.contextmanager
    def check_invalid_state(self):
        """dm_control's check (a PhysicsError on new MuJoCo warnings), cheaper: the warning
        counters are compared as bytes, and dm_control's check runs only if they changed."""
        before = self._warnings.tobytes()
        yield
        if self._warnings.tobytes() != before:
            self._report_warnings(before)

    def _report_warnings(self, before: bytes) -> None:
        """dm_control's check_invalid_state on the counters as they were (``before``) and are."""
        now = self._warnings.copy()
        self._warnings[:] = np.frombuffer(before, self._warnings.dtype)
        with super().check_invalid_state():
            self._warnings[:] = now

    def end_effector_position(self) -> np.ndarray:
        """(x, y) of the end-effector site, read from MuJoCo."""
        return self._ee_xy.copy()

    def joint_angles(self) -> np.ndarray:
        """The relative joint angles q (radians)."""
        return self._qpos.copy()

    @contextlib.contextmanager
    def reset_context(self):
        """dm_control's reset, minus its cost: one-step reach episodes reset at every
        decision. Restoring the home state (everything the integration depends on) is what
        mj_resetData does for the simulation, without clearing every buffer. Controls are
        zero after it, so forward needs no masking; kinematics are computed before the
        task's initialisation, which reads them."""
        m, d = self.model.ptr, self.data.ptr
        mujoco.mj_setState(m, d, self._home, self._state_spec)
        mujoco.mj_kinematics(m, d)
        yield self
        before = self._warnings.tobytes()  # check_invalid_state, inlined: reach resets at every decision
        mujoco.mj_forward(m, d)
        if self._warnings.tobytes() != before:
            self._report_warnings(before)

    def touched_wall(self) -> bool:
        """Whether a wall was touched at any physics step of the last ``step`` call."""
        return self._touched_wall

    def cell(self, grid):
        """The grid cell (row, col) holding the end effector, or None outside the map."""
        return grid.cell_of(self.end_effector_position())

    def step(self, nstep: int = 1) -> None:
        """Advances ``nstep`` physics steps; with walls, stops after the first one that
        touches a wall.

        Checking every substep (not only at decisions) catches a wall the arm crosses
        between two decisions. Every substep runs inside MuJoCo, in dm_control's legacy
        order: mj_step2 finishes the step whose mj_step1 ran last, the middle steps run in
        one call, and mj_step1 brings positions, sites and contacts up to date for the
        last state. With walls, the middle steps are one ``mujoco.rollout`` that records
        the contact sensor at every state (see ``Substeps``).
        """
        m, d = self.model.ptr, self.data.ptr
        before = self._warnings.tobytes()  # check_invalid_state, inlined: this runs at every decision
        mujoco.mj_step2(m, d)
        if self._substeps is None:
            if nstep > 1:
                mujoco.mj_step(m, d, nstep - 1)
            mujoco.mj_step1(m, d)
        else:
            self._touched_wall = self._substeps.run(nstep - 1, self._wall_sensor)
        if self._warnings.tobytes() != before:
            self._report_warnings(before)


def sensor_address(m: mujoco.MjModel, name: str) -> int | None:
    """Where the named sensor's value sits in ``sensordata``, or None if the model has none."""
    sensor = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SENSOR, name)
    return None if sensor < 0 else int(m.sensor_adr[sensor])


STATE = mujoco.mjtState.mjSTATE_FULLPHYSICS  # what mujoco.rollout starts from and records
# Rollout is given the data's user inputs (controls, and the target marker's mocap position),
# one row per step: given none, it steps with zero controls since MuJoCo 4.2.0 (before, with the
# data's own), and the arm would stand still; inputs left out of the spec are reset to defaults.
ROLLOUT_INPUTS = int(mujoco.mjtState.mjSTATE_USER)


class Substeps:
    """Physics steps of one MjData in one ``mujoco.rollout`` call, with the wall check.

    ``run(n, sensor)`` expects mj_step2 to have just finished a step (the data holds a state
    whose contacts are not yet known), takes ``n`` more steps and ends with mj_step1: the
    MuJoCo calls are those of ``n + 1`` legacy steps. Rollout records the sensors at the
    start of each step, i.e. for every state but the last, which mj_step1 checks. If a
    state touched a wall, the data is taken back to the start and stepped again up to that
    state, which ends the episode: rare, and its positions, velocities, time and warm start
    are then exactly those of stepping one substep at a time and stopping there.
    """

    def __init__(self, m: mujoco.MjModel, d: mujoco.MjData):
        self._m, self._d = m, d
        self._models, self._datas = [m], [d]
        self._rollout = mujoco.rollout.Rollout(nthread=0)  # on the calling thread
        self._start = np.empty((1, mujoco.mj_stateSize(m, STATE)))
        self._warmstart = np.empty((1, m.nv))
        self._sensors = np.empty((0, m.nsensordata))
        self._inputs = np.empty((0, mujoco.mj_stateSize(m, ROLLOUT_INPUTS)))
        self._qacc_warmstart, self._sensordata = d.qacc_warmstart, d.sensordata
        self._warnings = d.warning.number
        self._no_warnings = bytes(self._warnings.nbytes)

    def run(self, n: int, sensor: int) -> bool:
        """Whether a wall was touched; the data is left at the first state that touched one."""
        m, d = self._m, self._d
        if n:
            if len(self._sensors) < n:
                self._sensors = np.empty((n, self._sensors.shape[1]))
                self._inputs = np.empty((n, self._inputs.shape[1]))
            sensors, inputs = self._sensors[:n], self._inputs[:n]
            mujoco.mj_getState(m, d, inputs[0], ROLLOUT_INPUTS)  # the decision's, held for every step
            inputs[1:] = inputs[0]
            mujoco.mj_getState(m, d, self._start[0], STATE)
            np.copyto(self._warmstart[0], self._qacc_warmstart)
            counts = self._warnings.tobytes()  # rollout clears the counters; the caller compares them
            self._rollout.rollout_.rollout(self._models, self._datas, n, ROLLOUT_INPUTS, self._start,
                                           self._warmstart, inputs, None, sensors, None)
            if counts != self._no_warnings:
                self._warnings += np.frombuffer(counts, self._warnings.dtype)
            touched = sensors[:, sensor]
            if np.count_nonzero(touched):
                mujoco.mj_setState(m, d, self._start[0], STATE)
                np.copyto(self._qacc_warmstart, self._warmstart[0])
                mujoco.mj_step(m, d, int(np.flatnonzero(touched)[0]))  # sensors count contacts
                mujoco.mj_step1(m, d)
                return True
        mujoco.mj_step1(m, d)
        return bool(self._sensordata[sensor])


def action_spec(n_links: int) -> specs.BoundedArray:
    return specs.BoundedArray((BITS_PER_JOINT * n_links,), np.int8, 0, 1, name="partial_actions")


def are_bits(bits: np.ndarray) -> bool:
    """Whether every entry is 0 or 1 as a real number (a complex 1+0j is not a bit, nor is an object)."""
    return bits.dtype.kind in "biuf" and bool(((bits == 0) | (bits == 1)).all())


def check_bits(action, n_links: int) -> np.ndarray:
    """The action as an (n_links, 2) int8 array of bits; ValueError if it is not 0/1 bits."""
    bits = np.asarray(action)
    expected = (BITS_PER_JOINT * n_links,)
    # Fast path for the spec's int8: deleting the bytes 0 and 1 leaves nothing.
    if bits.dtype == np.int8 and bits.shape == expected and not bits.tobytes().translate(None, b"\0\1"):
        return bits.reshape(n_links, BITS_PER_JOINT)
    if bits.shape != expected:
        raise ValueError(f"action must have shape {expected} (two bits per joint), got shape {bits.shape}")
    if not are_bits(bits):
        bad = bits[(bits != 0) & (bits != 1)] if bits.dtype.kind in "biuf" else bits.reshape(-1)
        raise ValueError(f"action entries must be 0 or 1, got {bad[:5].tolist()} ({bits.dtype}; real numbers only)")
    return bits.astype(np.int8).reshape(n_links, BITS_PER_JOINT)


# rad: how far a joint angle may stray outside its targets' range (the servos' overshoot, the
# joint limits' soft constraint; in random episodes by less than 1e-3 rad), in the specs' bounds.
ANGLE_MARGIN = 0.1


def extra_observation_specs(n_links: int, link_length: float, angle_low, angle_high) -> dict:
    """Float observations for users who want them; policies use the discrete 'state'.

    Bounded by what the arm can do: the end effector stays within reach (n_links link
    lengths, plus its own radius), each joint angle within ``[angle_low, angle_high]``, the
    range of its targets, widened by ``ANGLE_MARGIN``.
    """
    ee = n_links * link_length + model_lib.EE_RADIUS * link_length
    low = np.broadcast_to(np.asarray(angle_low, float) - ANGLE_MARGIN, (n_links,))
    high = np.broadcast_to(np.asarray(angle_high, float) + ANGLE_MARGIN, (n_links,))
    return {
        "end_effector": specs.BoundedArray((2,), np.float64, -ee, ee, name="end_effector"),
        "joint_angles": specs.BoundedArray((n_links,), np.float64, low, high, name="joint_angles"),
    }


def extra_observations(physics: Physics) -> dict:
    return {"end_effector": physics.end_effector_position(), "joint_angles": physics.joint_angles()}


def _boolean(value, field):
    if not isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{field}: must be true or false, got {value!r}")
    return value


# control.Environment's keyword arguments, each with its check.
ENVIRONMENT_KWARGS = {
    "time_limit": lambda v, f: checks.number(v, f, low=0, low_open=True) if v != float("inf") else v,
    "n_sub_steps": lambda v, f: checks.number(v, f, low=1, integer=True),
    "flat_observation": _boolean,
}


def make_environment(physics, task, environment_kwargs, environment_class=control.Environment,
                     **defaults) -> control.Environment:
    """A control.Environment (or subclass); ``environment_kwargs`` may override the domain's defaults."""
    kwargs = dict(defaults)
    for key, value in (environment_kwargs or {}).items():
        if key not in ENVIRONMENT_KWARGS:
            raise ValueError(f"unknown environment_kwargs key {key!r}; valid keys: {', '.join(ENVIRONMENT_KWARGS)}")
        kwargs[key] = ENVIRONMENT_KWARGS[key](value, f"environment_kwargs.{key}")
    return environment_class(physics, task, **kwargs)


def check_random(random) -> None:
    """``random`` seeds a task's state sampling: None, an integer >= 0 or a numpy RandomState."""
    if random is None or isinstance(random, np.random.RandomState):
        return
    checks.number(random, "random", low=0, integer=True)


def check_kwargs(factory, kwargs: dict, where: str) -> None:
    """Raises ValueError naming the valid keys when ``kwargs`` has one the factory lacks."""
    valid = [p for p in inspect.signature(factory).parameters if p != "environment_kwargs"]
    for key in kwargs:
        if key not in valid:
            raise ValueError(f"unknown task_kwargs key {key!r} for {where}; valid keys: {', '.join(valid)}")
    check_random(kwargs.get("random"))
