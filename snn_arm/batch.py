"""Batched physics: N arms of one task stepped together, every physics substep inside MuJoCo.

    arms = batch.Batch("navigate", "default", seeds=range(16))
    observation = arms.reset()                  # dict of (N, ...) arrays
    out = arms.step(actions)                    # actions: (N, 2 n_links) bits
    arms.reset(out.terminated | out.truncated)  # the arms whose episode ended

Arm ``i`` is the environment ``snn_arm.suite.load(domain, task, task_kwargs | {"random":
seeds[i]})``: the same states, rewards, episode ends and observations, bit for bit (the
tests compare them step by step). Its seed controls its task's state sampling, as there;
MuJoCo is deterministic.

Why it is fast: one ``step`` runs the physics of every arm on a pool of threads, each arm's
``n_sub_steps`` in one ``mujoco.rollout`` call that releases the GIL, and the task's
bookkeeping on all arms at once with numpy. Rollout records, at every state, the model's
sensors (``model.EE_SENSOR``, ``model.WALL_SENSOR``): the wall contact of every substep is
read there, not in a Python loop, and a second one-step rollout from the final states
reads them for the last state. The first state that touches a wall ends the arm's
episode, as in the single environment.

Why not rollout's own thread pool: rollout keeps, per thread, one MjData that ends with the
last arm it stepped, so the constraint solver's warm start (``qacc_warmstart``) of the other
arms would be lost, and navigate's joint limits make the solver's result depend on it. Here
every arm's rollout has a warm start in and out, so arm ``i`` follows exactly the
trajectory of its single environment whichever thread steps it.

For a runner that drives N independent runs in lockstep: ``reset(mask, seeds)`` starts the
episodes of some arms, ``step(actions, active)`` steps the arms in ``active`` (those not
stepped keep their state), ``observation(i)`` is arm i's observation as its dm_env
environment gives it, ``randoms[i]`` its task's ``RandomState`` (to save and restore with
``get_state``/``set_state``), ``observation_spec()``/``action_spec()`` the specs of every arm.
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import inspect
import os

import mujoco
import mujoco.rollout
import numpy as np
from dm_control.rl import control
from dm_env import specs

from snn_arm import model as model_lib
from snn_arm import suite
from snn_arm.suite import common, navigate, reach

# The arms' only inputs are their joint targets (rollout resets the others, the target marker's
# mocap position among them, to the model's: no dynamics depend on it).
ARM_INPUTS = int(mujoco.mjtState.mjSTATE_CTRL)


def available_cores() -> int:
    """The cores this process may run on."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


class Arms:
    """N copies of one MuJoCo model, each with its own state, advanced ``n_sub_steps`` at a
    time; the physics half of ``Batch``.

    After ``step``, ``end_effector`` (N, 2), ``joint_angles`` (N, nq) and ``touched`` (N,)
    hold each stepped arm's final state: after ``n_sub_steps`` steps, or at the first state
    that touched a wall (models with ``model.WALL_SENSOR``).
    """

    def __init__(self, m: mujoco.MjModel, n_arms: int, n_sub_steps: int, threads: int | None = None):
        self.model, self.n_arms, self.n_sub_steps = m, int(n_arms), int(n_sub_steps)
        self.threads = min(self.n_arms, threads or available_cores())
        nstate = mujoco.mj_stateSize(m, common.STATE)
        home = mujoco.MjData(m)
        mujoco.mj_forward(m, home)
        self._home = np.empty(nstate)
        mujoco.mj_getState(m, home, self._home, common.STATE)
        self._home_warmstart = home.qacc_warmstart.copy()
        self._qpos = slice(1, 1 + m.nq)  # in a FULLPHYSICS state: time, qpos, qvel, act, ...
        self._ee = common.sensor_address(m, model_lib.EE_SENSOR)
        self._wall = common.sensor_address(m, model_lib.WALL_SENSOR)
        self.home_end_effector = home.sensordata[self._ee:self._ee + 2].copy()
        self.home_joint_angles = home.qpos.copy()

        self.state = np.tile(self._home, (self.n_arms, 1))
        self.warmstart = np.tile(self._home_warmstart, (self.n_arms, 1))
        self.end_effector = np.tile(self.home_end_effector, (self.n_arms, 1))
        self.joint_angles = np.tile(self.home_joint_angles, (self.n_arms, 1))
        self.touched = np.zeros(self.n_arms, bool)
        # Rollout's input: each arm's joint targets, held for every substep; its outputs: the
        # state after each substep, the sensors at its start, and (probe) the sensors at the
        # final state.
        self._control = np.zeros((self.n_arms, self.n_sub_steps, m.nu))
        self._states = np.empty((self.n_arms, self.n_sub_steps, nstate))
        self._sensors = np.empty((self.n_arms, self.n_sub_steps, m.nsensordata))
        self._probe = np.empty((self.n_arms, 1, m.nsensordata))
        # Each arm's rows of the arrays above, as rollout takes them (views, made once).
        self._arm_views = [(self.state[i:i + 1], self.warmstart[i:i + 1], self._control[i], self._states[i],
                            self._sensors[i]) for i in range(self.n_arms)]
        self._datas = [mujoco.MjData(m) for _ in range(self.threads)]
        self._rollouts = [mujoco.rollout.Rollout(nthread=0) for _ in range(self.threads)]
        self._pool = (concurrent.futures.ThreadPoolExecutor(self.threads - 1, thread_name_prefix="snn_arm-arms")
                      if self.threads > 1 else None)

    def reset(self, arms: np.ndarray) -> None:
        """The arms (indices) back to the home state: what the single env's reset restores."""
        self.state[arms] = self._home
        self.warmstart[arms] = self._home_warmstart
        self.end_effector[arms] = self.home_end_effector
        self.joint_angles[arms] = self.home_joint_angles
        self.touched[arms] = False

    def step(self, arms: np.ndarray, ctrl: np.ndarray) -> None:
        """Advances the arms (indices) with controls ``ctrl`` (len(arms), nu)."""
        if not len(arms):
            return
        self._control[arms] = ctrl[:, None]
        if self._pool is None:
            self._advance(0, arms)
        else:
            chunks = [c for c in np.array_split(arms, self.threads) if len(c)]
            futures = [self._pool.submit(self._advance, k, chunk) for k, chunk in enumerate(chunks[1:], 1)]
            try:
                self._advance(0, chunks[0])
            finally:  # every worker done before anything reads the arrays, or raises
                for future in futures:
                    future.result()
        n, probe = self.n_sub_steps, self._probe[arms, 0]
        if self._wall is None:  # every arm took its n steps
            final = self._states[arms, -1]
            self.state[arms] = final
            self.end_effector[arms] = probe[:, self._ee:self._ee + 2]
            self.joint_angles[arms] = final[:, self._qpos]
            return
        sensors, states = self._sensors[arms], self._states[arms]
        # Contacts of states 1..n (state 0 was the last one checked before this step).
        contact = np.concatenate([sensors[:, 1:, self._wall], probe[:, None, self._wall]], axis=1) > 0
        touched = contact.any(axis=1)
        last = np.where(touched, contact.argmax(axis=1) + 1, n)
        rows = np.arange(len(arms))
        ee = np.where((last < n)[:, None], sensors[rows, np.minimum(last, n - 1), self._ee:self._ee + 2],
                      probe[:, self._ee:self._ee + 2])
        final = states[rows, last - 1]
        self.state[arms] = final
        self.end_effector[arms] = ee
        self.joint_angles[arms] = final[:, self._qpos]
        self.touched[arms] = touched

    def _advance(self, worker: int, arms: np.ndarray) -> None:
        """Rolls out ``arms`` one after another on this worker's MjData, then reads the
        sensors at their final states in one more rollout (one step, whose end is not kept)."""
        m, d, rollout = self.model, self._datas[worker], self._rollouts[worker].rollout_.rollout
        models, datas, inputs, n = [m], [d], ARM_INPUTS, self.n_sub_steps
        warmstart, warnings = d.qacc_warmstart, d.warning.number
        no_warnings = bytes(warnings.nbytes)  # rollout clears the counters at its start
        for i in arms.tolist():
            state, warmstart_i, targets, states, sensors = self._arm_views[i]
            rollout(models, datas, n, inputs, state, warmstart_i, targets, states, sensors, None)
            if warnings.tobytes() != no_warnings:  # rollout stopped stepping: a diverging simulation
                names = [name for name, count in zip(mujoco.mjtWarning.__members__, warnings) if count]
                raise control.PhysicsError(f"arm {i}: MuJoCo warning(s) {', '.join(names)}")
            np.copyto(warmstart_i[0], warmstart)
        probe = np.empty((len(arms), 1, m.nsensordata))  # position sensors: the step's controls don't matter
        rollout(models * len(arms), datas, 1, inputs, self._states[arms, -1], None, None, None, probe, None)
        self._probe[arms] = probe

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown()
            self._pool = None


@dataclasses.dataclass
class Step:
    """What ``Batch.step`` returns: (N,) arrays, and the observation as a dict of (N, ...)
    arrays. Arms not stepped have reward 0 and all flags False."""

    observation: dict
    reward: np.ndarray
    terminated: np.ndarray  # a wall, leaving the map or the target ended the episode (discount 0)
    truncated: np.ndarray   # cut off after max_steps decisions (discount 1)
    distance: np.ndarray    # the task's distance_to_target
    hit: np.ndarray         # the task's target_hit
    wall: np.ndarray        # the task's hit_wall


class _Reach:
    """reach's MDP (snn_arm/suite/reach.py) on N arms at once."""

    def __init__(self, env, n_arms: int, link_length: float):
        self._task = env.task
        spec = env.observation_spec()["state"]
        self._n_states = spec.num_values if isinstance(spec, specs.DiscreteArray) else None
        self.state = np.zeros((n_arms, *spec.shape), spec.dtype)
        self.target = np.zeros((n_arms, 2))
        self.distance = np.zeros(n_arms)
        self._hit_radius = reach.HIT_RADIUS * link_length

    def reset(self, arms, randoms, home_end_effector) -> None:
        task, labels = self._task, np.empty(len(arms), np.intp)
        for k, i in enumerate(arms):  # each arm's own RandomState, drawn as Reach.initialize_episode draws
            if self._n_states is None:
                self.state[i] = randoms[i].randint(2, size=self.state.shape[1]).astype(np.int8)
            else:
                self.state[i] = randoms[i].randint(self._n_states)
            labels[k] = task.label(self.state[i])
        targets = task.targets
        self.target[arms] = targets[labels]
        # the same call as Reach's, once per target
        self.distance[arms] = np.array([np.linalg.norm(home_end_effector - target) for target in targets])[labels]

    def controls(self, arms, bits) -> np.ndarray:
        return reach.joint_targets(bits.reshape(-1, 2)).reshape(len(arms), -1)

    def transition(self, arms, end_effector, touched):
        """(reward, terminated, truncated) of the arms after their step."""
        for i, ee in zip(arms, end_effector):
            self.distance[i] = np.linalg.norm(ee - self.target[i])  # the same call as Reach's
        ones = np.ones(len(arms), bool)
        return -self.distance[arms], ones, ~ones

    def hit(self, arms):
        return self.distance[arms] < self._hit_radius

    def wall(self, arms):
        return np.zeros(len(arms), bool)


class _Navigate:
    """navigate's MDP (snn_arm/suite/navigate.py) on N arms at once."""

    def __init__(self, env, n_arms: int, link_length: float):
        task = env.task
        self._grid, self._distances, self._max_steps, self._sparse = task.grid, task.distances, task.max_steps, \
            task.sparse
        self._low, self._high = task.joint_limits
        n_links = env.action_spec().shape[0] // common.BITS_PER_JOINT
        self._targets = np.zeros((n_arms, n_links))
        self._steps = np.zeros(n_arms, int)
        self.state = np.zeros(n_arms, np.int64)
        self.distance = np.zeros(n_arms, int)
        self._done = np.zeros(n_arms, bool)
        self._hit_wall = np.zeros(n_arms, bool)

    def reset(self, arms, randoms, home_end_effector) -> None:
        cell = self._grid.cell_of(home_end_effector)
        self._targets[arms] = 0.0
        self._steps[arms] = 0
        self.state[arms] = self._grid.index(cell)
        self.distance[arms] = self._distances[cell]
        self._done[arms] = False
        self._hit_wall[arms] = False

    def controls(self, arms, bits) -> np.ndarray:
        targets = self._targets[arms] + navigate.joint_deltas(bits.reshape(-1, 2)).reshape(len(arms), -1)
        np.minimum(targets, self._high, out=targets)
        np.maximum(targets, self._low, out=targets)
        self._targets[arms] = targets
        return targets

    def transition(self, arms, end_effector, touched):
        rewards = np.empty(len(arms))
        for k, (i, ee) in enumerate(zip(arms, end_effector)):  # Navigate.after_step, arm by arm
            self._steps[i] += 1
            self.state[i], self.distance[i], rewards[k], self._done[i], self._hit_wall[i] = navigate.decision_outcome(
                self._grid, self._distances, self._sparse, int(self.distance[i]), ee, touched[k])
        terminated = self._done[arms]
        return rewards, terminated, ~terminated & (self._steps[arms] >= self._max_steps)

    def hit(self, arms):
        return self._done[arms] & ~self._hit_wall[arms]

    def wall(self, arms):
        return self._hit_wall[arms].copy()


_DOMAINS = {"reach": (reach, _Reach), "navigate": (navigate, _Navigate)}
DOMAINS = tuple(_DOMAINS)  # the arm's domains; dm_control's own have no batched engine


class Batch:
    """N arms of one (domain, task) of ``suite.ALL_TASKS``, stepped in lockstep.

    ``seeds`` (one per arm, None for a fresh random seed) seed each arm's task state
    sampling; ``task_kwargs`` are ``suite.load``'s (without ``random``), the same for every
    arm; ``threads`` defaults to the cores this process may use.
    """

    def __init__(self, domain: str, task: str, seeds, task_kwargs: dict | None = None,
                 threads: int | None = None):
        task_kwargs = dict(task_kwargs or {})
        if domain not in _DOMAINS:
            raise ValueError(f"batched physics steps the arm's tasks ({', '.join(DOMAINS)}), not {domain}/{task}")
        if "random" in task_kwargs:
            raise ValueError("task_kwargs must not hold 'random': give each arm's seed in seeds")
        seeds = list(seeds)
        if not seeds:
            raise ValueError("seeds must name at least one arm (one seed, or None, per arm)")
        if threads is not None and (not isinstance(threads, (int, np.integer)) or threads < 1):
            raise ValueError(f"threads must be an integer >= 1, got {threads!r}")
        self.env = suite.load(domain, task, task_kwargs=task_kwargs)  # checks the kwargs; the arms' template
        if suite.draws_map(domain, task) and "map_seed" not in task_kwargs:
            raise ValueError(f"{domain}/{task} draws each arm's map from its seed, and a batch of arms has one map: "
                             "give task_kwargs map_seed, or run the arms one by one")
        self.domain, self.task, self.n_arms = domain, task, len(seeds)
        module, mdp = _DOMAINS[domain]
        factory = module.SUITE[task]
        link_length = task_kwargs.get("link_length", inspect.signature(factory).parameters["link_length"].default)
        self._mdp = mdp(self.env, self.n_arms, link_length)
        n_sub_steps = int(round(self.env.control_timestep() / self.env.physics.timestep()))
        self.arms = Arms(self.env.physics.model.ptr, self.n_arms, n_sub_steps, threads)
        self.randoms = [np.random.RandomState(seed) for seed in seeds]
        self._n_bits = self.env.action_spec().shape[0]
        self._needs_reset = np.ones(self.n_arms, bool)

    def observation_spec(self):
        return self.env.observation_spec()

    def action_spec(self):
        return self.env.action_spec()

    def reset(self, mask=None, seeds=None) -> dict:
        """Starts a new episode on the arms in ``mask`` (bool (N,); all if None); ``seeds``
        (one per arm, None to keep an arm's RandomState going) re-seed their state sampling
        first. Returns every arm's observation."""
        arms = self._arms(mask, "mask")
        if seeds is not None:
            seeds = list(seeds)
            if len(seeds) != self.n_arms:
                raise ValueError(f"seeds must have one entry per arm ({self.n_arms}), got {len(seeds)}")
            for i in arms:
                if seeds[i] is not None:
                    self.randoms[i].seed(seeds[i])
        self.arms.reset(arms)
        self._mdp.reset(arms, self.randoms, self.arms.home_end_effector)
        self._needs_reset[arms] = False
        return self.observations()

    def step(self, actions, active=None) -> Step:
        """Steps the arms in ``active`` (bool (N,); all if None) with ``actions`` (N, 2 n_links)
        0/1 bits (rows of arms not stepped are not read)."""
        arms = self._arms(active, "active")
        bits = np.asarray(actions)
        if bits.shape != (self.n_arms, self._n_bits):
            raise ValueError(f"actions must have shape {(self.n_arms, self._n_bits)} (one row of bits per arm), "
                             f"got {bits.shape}")
        bits = bits[arms]
        if not common.are_bits(bits):
            bad = bits[(bits != 0) & (bits != 1)] if bits.dtype.kind in "biuf" else bits.reshape(-1)
            raise ValueError(f"actions must be 0 or 1, got {np.unique(bad)[:5].tolist()} "
                             f"({bits.dtype}; real numbers only)")
        if self._needs_reset[arms].any():
            raise RuntimeError(f"arms {arms[self._needs_reset[arms]].tolist()} must be reset before they step "
                               "(their episode is over or never began)")
        mdp, n = self._mdp, self.n_arms
        reward, terminated, truncated = np.zeros(n), np.zeros(n, bool), np.zeros(n, bool)
        distance, hit, wall = np.zeros_like(mdp.distance), np.zeros(n, bool), np.zeros(n, bool)
        if len(arms):
            self.arms.step(arms, mdp.controls(arms, bits.astype(np.int8).reshape(len(arms), -1, 2)))
            reward[arms], terminated[arms], truncated[arms] = mdp.transition(
                arms, self.arms.end_effector[arms], self.arms.touched[arms])
            self._needs_reset[arms] = terminated[arms] | truncated[arms]
            distance[arms], hit[arms], wall[arms] = mdp.distance[arms], mdp.hit(arms), mdp.wall(arms)
        return Step(self.observations(), reward, terminated, truncated, distance, hit, wall)

    def observations(self) -> dict:
        """Every arm's observation: the single environment's entries, stacked (copies)."""
        return {"state": self._mdp.state.copy(), "end_effector": self.arms.end_effector.copy(),
                "joint_angles": self.arms.joint_angles.copy()}

    def observation(self, i: int) -> dict:
        """Arm ``i``'s observation, as its dm_env environment gives it."""
        state = self._mdp.state[i]
        return {"state": state.copy() if state.ndim else np.int64(state),
                "end_effector": self.arms.end_effector[i].copy(), "joint_angles": self.arms.joint_angles[i].copy()}

    def _arms(self, mask, name) -> np.ndarray:
        if mask is None:
            return np.arange(self.n_arms)
        mask = np.asarray(mask)
        if mask.shape != (self.n_arms,) or mask.dtype != bool:
            raise ValueError(f"{name} must be a bool array of shape ({self.n_arms},), got {mask.dtype} {mask.shape}")
        return np.flatnonzero(mask)

    def close(self) -> None:
        self.arms.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
