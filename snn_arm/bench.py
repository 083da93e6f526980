"""``snn-arm bench``: what the environment costs next to raw MuJoCo (measured, not asserted).

Every figure comes from one process and one run, so they compare: settling of the joint
servos, raw ``mj_step`` against ``env.step`` (dm_control's and the Gymnasium env's) on the
same model with the same number of physics steps per decision, the batched vector env
against one env, Gymnasium's SyncVectorEnv against calling the dm_control envs directly,
the cost of learner updates and rendering. Timings are the best of ``REPEATS``, the
contenders of one comparison taken in turns; on a shared machine only their ratios mean
much.
"""

from __future__ import annotations

import contextlib
import importlib.util
import itertools
import math
import os
import pathlib
import resource
import tempfile
import time

import mujoco
import numpy as np

from snn_arm import batch, files, suite
from snn_arm import model as model_lib
from snn_arm import spec as spec_lib
from snn_arm.spec import Spec, make_env
from snn_arm.suite import reach

# The targets, each stated here once: the bench prints them beside its rows and snn_arm.readme's tables
# judge the committed rows against them.
ENV_OVER_RAW = 0.90         # a single env.step against raw mj_step(n), physics steps/s
SYNC_OVER_DIRECT = 0.90     # Gymnasium's SyncVectorEnv against calling the dm_control envs directly
BATCHED_OVER_SINGLE = 1.7   # the batched vector env (N = 16, on 2 cores) against one env
# A whole `snn-arm run`, one worker, against raw mj_step on the arm's tasks (RUN_TARGET_DOMAINS): VF global
# learning at each decision (gamma 0), and every other built-in learner (run_target names each row's).
RUN_OVER_RAW = {"VF global, gamma 0": 0.85, "every other built-in learner": 0.75}
RUN_TARGET_DOMAINS = ("reach", "navigate")  # cart-pole's physics is a few microseconds of a decision's time
WORKERS_SPEEDUP = 1.8       # workers 2 against workers 1 on the same spec, wall time
REPRODUCE_QUICK_SPEEDUP = 2.0  # `snn-arm reproduce --quick` against REPRODUCE_QUICK_BASELINE's, wall time
REPRODUCE_QUICK_BASELINE = "883092d"
TRACES_OVER_ONE_STEP = 2.0  # at most: a VF global decision with traces (gamma > 0) against one with gamma 0
HIDDEN_OVER_TWO_LAYER = 2.0  # at most: a hidden-layer decision (8 populations) against a two-layer one
REPRODUCE_MINUTES = 9.0     # at most: `snn-arm reproduce`, the thesis's settings, on 2 cores
SUITE_MINUTES = 3.0         # at most: the README's test command in a fresh clone (install and tests), 2 cores


def run_target(row: dict) -> str | None:
    """The key of RUN_OVER_RAW whose ratio a row of ``whole_run`` should reach, or None: the deep-RL
    baselines (a plug-in's, of the optional extra) and the tasks outside RUN_TARGET_DOMAINS have none."""
    from snn_arm.learners import plugins

    if row["task"].split("/")[0] not in RUN_TARGET_DOMAINS or plugins.family(row["learner"]) == "deep RL":
        return None
    vf_global, other = RUN_OVER_RAW
    return vf_global if row["learner"] == "vf_global" and not row["params"].get("gamma") else other


def settling(n_links: int = 10, times=(0.05, 0.1, 0.15, 0.2, 0.25, 0.3), trials: int = 50, seed: int = 0):
    """Worst joint error (rad) at each time after a step to random reach targets from q = 0."""
    m = mujoco.MjModel.from_xml_string(model_lib.make_arm(n_links))
    d = mujoco.MjData(m)
    rng = np.random.default_rng(seed)
    steps = [int(round(t / m.opt.timestep)) for t in times]
    worst = np.zeros(len(times))
    targets = [np.full(n_links, np.pi)] + [rng.choice(reach.TARGET_ANGLES, n_links) for _ in range(trials)]
    for target in targets:
        mujoco.mj_resetData(m, d)
        d.ctrl[:] = target
        done = 0
        for i, k in enumerate(steps):
            mujoco.mj_step(m, d, k - done)
            done = k
            worst[i] = max(worst[i], np.abs(d.qpos - target).max())
    return dict(zip(times, worst.tolist()))


REPEATS = 5  # every timing is the best of this many, the contenders interleaved


def _timings(repeats: int, runs: dict, clocks) -> dict:
    """Per ``runs[name]()``, its fastest of ``repeats`` timings on each of ``clocks``, taken in turns
    so that a busy moment of the machine hits all of them alike."""
    best = {name: [math.inf] * len(clocks) for name in runs}
    for _ in range(repeats):
        for name, run in runs.items():
            start = [clock() for clock in clocks]
            run()
            best[name] = [min(b, clock() - s) for b, clock, s in zip(best[name], clocks, start)]
    return best


def _best_of_each(repeats: int, runs: dict, clock=time.perf_counter) -> dict:
    """The fastest of ``repeats`` timings of each ``runs[name]()`` on ``clock``, taken in turns."""
    return {name: best for name, (best,) in _timings(repeats, runs, (clock,)).items()}


def _play(env, actions) -> None:
    """Steps ``env`` through ``actions``, resetting after each episode."""
    env.reset()
    for action in actions:
        if env.step(action).last():
            env.reset()


def _raw_mj_step(env, actions, n_sub: int, calls: int, extra: int = 0):
    """``raw()``: ``calls`` raw ``mj_step(n_sub)`` on ``env``'s model, then ``mj_step(extra)``; the
    controls are those ``env`` sets for ``actions`` (recorded now, repeated if ``calls`` is more),
    and the state goes back home where ``env``'s episodes ended."""
    controls = np.empty((len(actions), env.physics.model.nu))
    resets = np.zeros(len(actions), bool)
    env.reset()
    for i, action in enumerate(actions):
        resets[i] = env.step(action).last()
        controls[i] = env.physics.data.ctrl
        if resets[i]:
            env.reset()
    controls, resets = np.resize(controls, (calls, controls.shape[1])), np.resize(resets, calls)
    m = env.physics.model.ptr
    d = mujoco.MjData(m)
    spec = mujoco.mjtState.mjSTATE_INTEGRATION
    home = np.empty(mujoco.mj_stateSize(m, spec))
    mujoco.mj_getState(m, d, home, spec)

    def raw():
        mujoco.mj_setState(m, d, home, spec)
        for i in range(calls):
            d.ctrl[:] = controls[i]
            mujoco.mj_step(m, d, n_sub)
            if resets[i]:
                mujoco.mj_setState(m, d, home, spec)  # the cheapest reset to the home state
        if extra:
            mujoco.mj_step(m, d, extra)
    return raw


def physics_throughput(domain: str, task: str, decisions: int = 3000, seed: int = 0, repeats: int = REPEATS) -> dict:
    """Physics steps/s of ``env.step`` (the dm_control env, and the Gymnasium env around
    it) against raw ``mj_step(n)`` replaying the same controls on the same model."""
    from snn_arm import gym as snn_gym

    env = suite.load(domain, task, task_kwargs={"random": seed})
    gym_env = snn_gym.ArmEnv(domain, task)
    rng = np.random.default_rng(seed)
    actions = rng.integers(0, 2, (decisions, env.action_spec().shape[0])).astype(np.int8)
    n_sub = int(round(env.control_timestep() / env.physics.timestep()))
    raw_loop = _raw_mj_step(env, actions, n_sub, decisions)

    def gym_loop():
        gym_env.reset(seed=seed)
        for action in actions:
            _, _, terminated, truncated, _ = gym_env.step(action)
            if terminated or truncated:
                gym_env.reset()

    seconds = _best_of_each(repeats, {"raw": raw_loop, "env": lambda: _play(env, actions), "gym": gym_loop})
    return {
        "task": f"{domain}/{task}", "substeps_per_decision": n_sub, "decisions": decisions,
        "env_decisions_per_s": decisions / seconds["env"],
        "env_physics_steps_per_s": decisions * n_sub / seconds["env"],
        "gym_physics_steps_per_s": decisions * n_sub / seconds["gym"],
        "raw_physics_steps_per_s": decisions * n_sub / seconds["raw"],
        "env_over_raw": seconds["raw"] / seconds["env"],
        "gym_over_raw": seconds["raw"] / seconds["gym"],
    }


def _decisions_of_vector_env(envs, actions, seed) -> int:
    """Steps a vector env through ``actions`` (calls, arms, bits); the arm-decisions taken
    (with next-step autoreset, an arm whose episode ended spends the next call resetting)."""
    envs.reset(seed=seed)
    resetting = np.zeros(envs.num_envs, bool)
    taken = 0
    for action in actions:
        taken += envs.num_envs - int(resetting.sum())
        _, _, terminated, truncated, _ = envs.step(action)
        resetting = terminated | truncated
    return taken


def vector_throughput(domain: str, task: str, n_envs: int = 16, decisions: int = 3000, seed: int = 0,
                      repeats: int = REPEATS) -> dict:
    """Physics steps/s of the batched vector env (N arms on all cores), of Gymnasium's
    SyncVectorEnv over N Gymnasium envs, of N dm_control envs called directly in a loop,
    and of one Gymnasium env, all on the same random bits."""
    import gymnasium

    from snn_arm import gym as snn_gym

    name = snn_gym.env_id(domain, task)
    batched = gymnasium.make_vec(name, num_envs=n_envs, vectorization_mode="vector_entry_point")
    sync = gymnasium.make_vec(name, num_envs=n_envs, vectorization_mode="sync")
    direct = [suite.load(domain, task, task_kwargs={"random": seed + i}) for i in range(n_envs)]
    single = gymnasium.make(name)
    n_sub = batched.unwrapped.batch.arms.n_sub_steps
    rng = np.random.default_rng(seed)
    calls = max(1, decisions // n_envs)
    actions = rng.integers(0, 2, (calls, n_envs, batched.single_action_space.n)).astype(np.int8)
    taken = {}

    def vector(name, envs):
        def run():
            taken[name] = _decisions_of_vector_env(envs, actions, seed)
        return run

    def direct_loop():
        for env in direct:
            env.reset()
        for action in actions:
            for env, bits in zip(direct, action):
                if env.step(bits).last():
                    env.reset()
        taken["direct"] = calls * n_envs

    def single_loop():
        single.reset(seed=seed)
        for bits in actions.reshape(-1, actions.shape[-1]):
            _, _, terminated, truncated, _ = single.step(bits)
            if terminated or truncated:
                single.reset()
        taken["single"] = calls * n_envs

    seconds = _best_of_each(repeats, {"batched": vector("batched", batched), "sync": vector("sync", sync),
                                      "direct": direct_loop, "single": single_loop})
    rates = {k: taken[k] * n_sub / seconds[k] for k in seconds}
    batched.close(), sync.close()
    return {"task": f"{domain}/{task}", "n_envs": n_envs, "threads": batched.unwrapped.batch.arms.threads,
            "cores": batch.available_cores(), **{f"{k}_physics_steps_per_s": v for k, v in rates.items()},
            "batched_over_single": rates["batched"] / rates["single"],
            "sync_over_direct": rates["sync"] / rates["direct"]}


def learner_cost(domain: str, task: str, learner: str, params: dict, decisions: int = 3000, seed: int = 0,
                 repeats: int = 3, task_kwargs: dict | None = None, base: tuple[str, dict] | None = None) -> dict:
    """CPU microseconds per decision of ``env.step`` and of the learner's act + observe on the
    same observations (recorded first, so the two are timed apart); process CPU time, so that
    other work on the machine does not count (the learner runs on one thread). ``base`` (a learner
    and its params): timed too, in turns with the learner (``base_us_per_decision``), for a ratio of
    the two: on a shared machine the same loop's CPU time drifts by half between calls minutes apart."""
    from snn_arm import learners, network

    env = suite.load(domain, task, task_kwargs={**(task_kwargs or {}), "random": seed})
    rng = np.random.default_rng(seed)
    actions = rng.integers(0, 2, (decisions, env.action_spec().shape[0])).astype(np.int8)
    observations, rewards, lasts = [], [], []
    step = env.reset()
    for action in actions:
        observations.append(step.observation)
        step = env.step(action)
        rewards.append(step.reward)
        lasts.append(step.last())
        if step.last():
            step = env.reset()
    def learner_loop(learner, params):
        def loop():
            agent = learners.make(learner, network.Network.from_env(env), params, seed=seed)
            for observation, reward, last in zip(observations, rewards, lasts):
                agent.act(observation)
                agent.observe(reward, last)
        return loop

    loops = {"env": lambda: _play(env, actions), "learner": learner_loop(learner, params)}
    if base is not None:
        loops["base"] = learner_loop(*base)
    seconds = _best_of_each(repeats, loops, clock=time.process_time)
    env_seconds, learner_seconds = seconds["env"], seconds["learner"]
    return {"task": f"{domain}/{task}", "learner": learner,
            "env_us_per_decision": 1e6 * env_seconds / decisions,
            "learner_us_per_decision": 1e6 * learner_seconds / decisions,
            "learner_over_env": learner_seconds / env_seconds,
            **({"base_us_per_decision": 1e6 * seconds["base"] / decisions} if base is not None else {})}


# --- a whole `snn-arm run` against its physics -----------------------------------------

# The whole-run rows: (spec file in tasks/, method, episodes, runs): runs of a committed spec's method, with its
# task, hyperparameters and greedy evaluations as often as in the spec's own runs; 10 runs where they step in
# lockstep (runner.run_lockstep, as a spec's runs do), one otherwise; about 1-10 s each.
RUNS = (("fig5_2_constant.toml", "VF global", 2000, 10), ("fig5_2_constant.toml", "VF local", 2000, 10),
        ("fig5_2_constant.toml", "REINFORCE", 2000, 10), ("fig5_2_constant.toml", "CMA-ES", 2000, 1),
        ("fig5_12_navigate.toml", "VF global", 30, 10), ("beyond_navigate_sparse.toml", "VF global, traces", 30, 10),
        ("beyond_navigate_sparse.toml", "Actor-critic", 30, 10),
        ("beyond_navigate_sparse.toml", "REINFORCE, Monte Carlo returns", 30, 10),
        ("beyond_cartpole.toml", "VF global (gamma 0)", 2, 1), ("beyond_cartpole.toml", "VF global, traces", 2, 1),
        ("beyond_cartpole.toml", "Actor-critic", 2, 1),
        ("beyond_cartpole.toml", "REINFORCE, Monte Carlo returns", 2, 1))
# The deep-RL baselines, plug-ins of the optional extra .[baselines]: measured when it is installed.
DEEP_RUNS = (("baselines_reach_constant.toml", "PPO", 300, 1), ("baselines_reach_constant.toml", "A2C", 300, 1))
# workers 2 against workers 1: one method of a spec at the spec's own runs and episodes (None: the spec's;
# --quick: a tenth of its episodes, too few to show the scaling), as `snn-arm run` of the spec plays it.
# Starting the pool (a fork server, two workers) costs a few CPU-seconds whatever the spec, so on runs of
# seconds it swamps the scaling and on a spec's own runs it does not.
WORKERS = (("fig5_2_constant.toml", "VF global", None, None),)
WORKERS_REPEATS = 2  # each worker count's wall time is the best of this many, taken in turns
RUN_REPEATS = 3  # a whole run is timed the best of this many (after one run that counts its physics steps)


def bench_spec(tasks, file: str, method: str, episodes: int | None, runs: int | None = 1, scale: float = 1.0) -> Spec:
    """``runs`` runs of ``episodes`` episodes (None: the spec's own; episodes times ``scale``) of one method
    of the spec ``tasks/file``, evaluated as often as the spec's own runs are (its ``eval_every`` and
    ``eval_episodes``)."""
    stored = spec_lib.load_spec(pathlib.Path(tasks) / file).to_dict()
    methods = [m for m in stored["methods"] if m["name"] == method]
    if not methods:
        raise ValueError(f"{pathlib.Path(tasks) / file} has no method {method!r}; its methods: "
                         + ", ".join(m["name"] for m in stored["methods"]))
    episodes = max(1, round((stored["episodes"] if episodes is None else episodes) * scale))
    runs = stored["runs"] if runs is None else runs
    return Spec.from_dict({**stored, "runs": runs, "episodes": episodes, "methods": methods})


@contextlib.contextmanager
def _counting_physics_steps():
    """Counts the decisions and physics steps of every env ``suite.load`` makes meanwhile (the runner's
    learning and evaluation envs) and of the arms of runs in lockstep, from each ``step``'s advance of
    the physics clock: with walls a decision stops at the first physics step that touches one."""
    count = {"decisions": 0, "steps": 0, "most": 0}
    load = suite.load

    def tally(advanced, dt) -> None:
        """Books decisions from their physics clocks' advance (0: a step that only reset an episode)."""
        n = np.round(np.atleast_1d(advanced) / dt).astype(int)
        count["decisions"] += int(np.count_nonzero(n))
        count["steps"] += int(n.sum())
        count["most"] = max(count["most"], int(n.max(initial=0)))

    def counting_load(*args, **kwargs):
        env = load(*args, **kwargs)
        step, dt = env.step, env.physics.timestep()

        def counted(action):
            before = env.physics.data.time
            result = step(action)
            tally(env.physics.data.time - before, dt)
            return result
        env.step = counted
        return env

    def counting_arms_step(arms, indices, ctrl):  # the runs in lockstep: their arms' clocks
        before = arms.state[indices, 0]
        arms_step(arms, indices, ctrl)
        tally(arms.state[indices, 0] - before, arms.model.opt.timestep)

    arms_step = batch.Arms.step
    suite.load, batch.Arms.step = counting_load, counting_arms_step
    try:
        yield count
    finally:
        suite.load, batch.Arms.step = load, arms_step


def whole_run(spec: Spec, seed: int = 0, repeats: int = RUN_REPEATS) -> dict:
    """Physics steps/s of a whole ``snn-arm run`` of ``spec`` (one worker, in this process: its
    episodes, greedy evaluations, run file and summary) against raw ``mj_step(n)`` stepping as many
    physics steps on the same model, n those of one decision."""
    from snn_arm import results, runner

    method = spec.methods[0]
    with tempfile.TemporaryDirectory() as tmp:
        folders = (pathlib.Path(tmp) / str(n) for n in itertools.count())

        def run():
            runner.run_spec(spec, next(folders), workers=1, progress_bar=False)

        with _counting_physics_steps() as count:
            run()  # also the warm-up: imports, caches
        learning = int(np.load(results.run_path(pathlib.Path(tmp) / "0", method, 0))["steps"].sum()) * spec.runs
        if count["decisions"] < learning:
            raise RuntimeError(f"counted {count['decisions']} decisions of a run that logged {learning}: the runner "
                               "no longer makes its envs with snn_arm.suite.load, which the bench counts on")
        env = make_env(spec, seed)
        n_sub, steps = count["most"], count["steps"]
        actions = np.random.default_rng(seed).integers(0, 2, (min(steps // n_sub, 2000), env.action_spec().shape[0]))
        raw = _raw_mj_step(env, actions.astype(np.int8), n_sub, steps // n_sub, steps % n_sub)
        # Wall time is what a user waits; process CPU time shows what the machine's load took of it.
        (run_wall, run_cpu), (raw_wall, raw_cpu) = _timings(repeats, {"run": run, "raw": raw},
                                                            (time.perf_counter, time.process_time)).values()
    return {"task": f"{spec.domain}/{spec.task}", "method": method.name, "learner": method.learner,
            "params": method.params, "runs": spec.runs, "episodes": spec.episodes, "eval_every": spec.eval_every,
            "eval_episodes": spec.eval_episodes, "learning_decisions": learning, "decisions": count["decisions"],
            "physics_steps": steps, "substeps_per_decision": n_sub, "run_seconds": run_wall, "raw_seconds": raw_wall,
            "run_physics_steps_per_s": steps / run_wall, "raw_physics_steps_per_s": steps / raw_wall,
            "run_over_raw": raw_wall / run_wall, "run_over_raw_cpu": raw_cpu / run_cpu}


def _cpu_with_children() -> float:
    """CPU seconds of this process and of its children that have ended (a pool's workers, once shut down)."""
    children = resource.getrusage(resource.RUSAGE_CHILDREN)
    return time.process_time() + children.ru_utime + children.ru_stime


def _stop_fork_server() -> None:
    """Stops this process's fork server (the workers' parent), if one runs: the next timed run starts its own,
    as each `snn-arm run` does, and the stopped server's and its workers' CPU time counts among this process's
    children's."""
    from multiprocessing import forkserver

    forkserver._forkserver._stop()


def workers_speedup(spec: Spec, repeats: int = WORKERS_REPEATS) -> dict:
    """Wall time of ``snn-arm run`` of ``spec`` with one worker against two (each its own process), and
    their CPU time: two workers whose wall time is about their CPU time had one core between them."""
    from snn_arm import runner

    with tempfile.TemporaryDirectory() as tmp:
        folders = (pathlib.Path(tmp) / str(n) for n in itertools.count())

        def run(workers):
            def once():
                runner.run_spec(spec, next(folders), workers=workers, progress_bar=False)
                _stop_fork_server()
            return once

        _stop_fork_server()  # one left by an earlier run would bring its workers' time into a timed one
        (wall_1, cpu_1), (wall_2, cpu_2) = _timings(repeats, {1: run(1), 2: run(2)},
                                                    (time.perf_counter, _cpu_with_children)).values()
    method = spec.methods[0]
    return {"task": f"{spec.domain}/{spec.task}", "method": method.name, "learner": method.learner,
            "runs": spec.runs, "episodes": spec.episodes, "workers_1_seconds": wall_1, "workers_2_seconds": wall_2,
            "workers_1_cpu_seconds": cpu_1, "workers_2_cpu_seconds": cpu_2, "speedup": wall_1 / wall_2}


# Where a profiled run's time goes: by the module spending it (matched in this order on its file, or on
# the name of a built-in); time of numpy, the standard library and other built-ins goes to their callers.
PROFILE_PARTS = (("physics (MuJoCo)", ("<built-in method mujoco.",)),
                 ("learner", ("/snn_arm/learners/", "/snn_arm/network.py", "/cma/")),
                 ("task and env (Python)",
                  ("/snn_arm/suite/", "/snn_arm/batch.py", "/dm_control/", "/snn_arm/grid.py")),
                 ("runner (loop, evaluations, run file)", ("/snn_arm/runner.py",)),
                 ("files and summary", ("/snn_arm/results.py", "/snn_arm/checkpoint.py", "/snn_arm/files.py",
                                        "/snn_arm/stats.py")))
PROFILED = (0, 4, 8)  # the rows of RUNS profiled: VF global on reach, navigate and cart-pole


def _part(function) -> str | None:
    filename, _, name = function
    text = name if filename == "~" else filename.replace(os.sep, "/")
    return next((part for part, marks in PROFILE_PARTS if any(mark in text for mark in marks)), None)


def decision_profile(spec: Spec) -> dict:
    """The share of each of PROFILE_PARTS in a whole run of ``spec`` (one worker) under cProfile,
    whose own cost per call inflates the Python parts' shares somewhat."""
    import cProfile
    import pstats

    from snn_arm import runner

    with tempfile.TemporaryDirectory() as tmp:
        runner.run_spec(spec, pathlib.Path(tmp) / "warm-up", workers=1, progress_bar=False)
        profile = cProfile.Profile()
        profile.runcall(runner.run_spec, spec, pathlib.Path(tmp) / "profiled", workers=1, progress_bar=False)
    stats = pstats.Stats(profile).stats  # function -> (calls, primitive calls, own time, cumulative, callers)
    shares: dict = {}

    def owners(function, seen=()) -> dict:
        """{part: fraction} of ``function``'s own time: its part's, else shared by its callers' parts
        in proportion to the time it spent for each."""
        if function in shares:
            return shares[function]
        part = _part(function)
        callers = stats[function][4] if function in stats else {}
        weight = sum(edge[2] for edge in callers.values())
        if part is not None or not weight or function in seen:
            result = {part or "other": 1.0}
        else:
            result = {}
            for caller, edge in callers.items():
                for owner, fraction in owners(caller, (*seen, function)).items():
                    result[owner] = result.get(owner, 0.0) + fraction * edge[2] / weight
        shares[function] = result
        return result

    total = sum(entry[2] for entry in stats.values())
    parts = dict.fromkeys([name for name, _ in PROFILE_PARTS] + ["other"], 0.0)
    for function, entry in stats.items():
        for owner, fraction in owners(function).items():
            parts[owner] += fraction * entry[2] / total
    method = spec.methods[0]
    return {"task": f"{spec.domain}/{spec.task}", "method": method.name, "learner": method.learner,
            "episodes": spec.episodes, "profiled_seconds": total, "parts": parts}


def render_rate(size=(480, 480), frames: int = 200, episodes: int = 3) -> dict:
    """Frames/s of the ``top`` camera alone, and of whole rendered navigate episodes
    (physics, caption and mp4 encoding included)."""
    from snn_arm import render

    env = suite.load("navigate", "default")
    env.reset()
    camera = render.TopCamera(env.physics, size)
    camera.render()  # the first frame makes the OpenGL context
    start = time.perf_counter()
    for _ in range(frames):
        camera.render()
    camera_fps = frames / (time.perf_counter() - start)
    with tempfile.TemporaryDirectory() as tmp:
        policy = render.random_policy(env.action_spec(), np.random.default_rng(0))
        result = render.render_episodes(env, policy, episodes, pathlib.Path(tmp) / "bench.mp4", size=size)
    return {"size": size, "camera_fps": camera_fps, "episode_fps": result["fps_rendered"]}


def _deep_rl_installed() -> bool:
    return importlib.util.find_spec("stable_baselines3") is not None  # the extra .[baselines], not imported yet


def run(args) -> int:
    results = pathlib.Path(args.results) if args.results else None
    if results is not None and not list(results.glob("*/results.json")):
        raise FileNotFoundError(f"no */results.json in {results}: is it a `snn-arm reproduce` folder?")
    json_path = pathlib.Path(args.out) if args.out else None
    if json_path is not None:
        files.check_writable(json_path)
    scale = 0.1 if args.quick else 1.0
    decisions = max(1, round(args.decisions * scale))
    # The whole runs' specs first: a spec file missing or wrong is one line before any measurement.
    run_specs, workers_specs = ([bench_spec(args.tasks, file, method, episodes, runs, scale)
                                 for file, method, episodes, runs in rows]
                                for rows in (RUNS + (DEEP_RUNS if _deep_rl_installed() else ()), WORKERS))
    # What --out keeps: every row printed below, and the load on the machine (a shared one skews the timings).
    record = {"cores": batch.available_cores(), "loadavg_before": os.getloadavg(), "quick": args.quick, "physics": [],
              "vector": [], "learners": [], "ratios": {}, "runs": [], "workers": [], "profile": []}
    print("Settling after a step to random reach targets from the home pose (10 links):")
    for t, err in settling().items():
        print(f"  t = {t:.2f} s  worst joint error {err:.2e} rad")
    print(f"Physics throughput (one process, best of {REPEATS} interleaved; targets: env >= {ENV_OVER_RAW:.0%} of raw, "
          f"batched >= {BATCHED_OVER_SINGLE}x one env, sync >= {SYNC_OVER_DIRECT:.0%} of direct):")
    print(f"  {'task':20s} {'substeps':>8s} {'raw mj_step/s':>14s} {'env steps/s':>12s} {'env/raw':>8s} "
          f"{'gym env steps/s':>16s} {'gym/raw':>8s}")
    for domain, task in (("reach", "constant"), ("navigate", "default")):
        r = physics_throughput(domain, task, decisions=decisions)
        record["physics"].append(r)
        print(f"  {r['task']:20s} {r['substeps_per_decision']:8d} {r['raw_physics_steps_per_s']:14,.0f} "
              f"{r['env_physics_steps_per_s']:12,.0f} {r['env_over_raw']:8.0%} {r['gym_physics_steps_per_s']:16,.0f} "
              f"{r['gym_over_raw']:8.0%}")
    print(f"  {'task':20s} {'N':>3s} {'threads':>7s} {'batched':>10s} {'one gym env':>12s} {'batched/one':>12s} "
          f"{'sync':>10s} {'direct':>10s} {'sync/direct':>12s}   (physics steps/s; {batch.available_cores()} cores)")
    for domain, task in (("reach", "constant"), ("navigate", "default")):
        r = vector_throughput(domain, task, decisions=decisions)
        record["vector"].append(r)
        print(f"  {r['task']:20s} {r['n_envs']:3d} {r['threads']:7d} {r['batched_physics_steps_per_s']:10,.0f} "
              f"{r['single_physics_steps_per_s']:12,.0f} {r['batched_over_single']:11.2f}x "
              f"{r['sync_physics_steps_per_s']:10,.0f} {r['direct_physics_steps_per_s']:10,.0f} "
              f"{r['sync_over_direct']:12.0%}")
    print("Learner cost per decision (act + observe), against env.step (reset included); 'traces': gamma > 0, "
          "'hidden H': H hidden populations:")
    print(f"  {'task':24s} {'learner':19s} {'env.step us':>12s} {'learner us':>11s} {'learner/env':>12s}")
    navigate = {"alpha": 0.001, "beta": 50.0}
    delayed = {"gamma": 0.98, "lambda": 0.9}
    one_step = {"default_sparse": ("vf_global", navigate), "balance": ("vf_global", {})}
    two_layer = ("vf_global", {"alpha": 0.002})
    # (domain, task, learner, params, the ratio a row is timed for: its key and the learner timed in turns
    # with it, since the same loop's CPU time drifts between calls minutes apart on a shared machine)
    rows = (("reach", "constant", "vf_global", {}, None),
            ("reach", "constant", "reinforce", {}, None),
            ("reach", "constant", "cma_es", {}, None),
            ("reach", "complex_xor", *two_layer, None),
            ("reach", "complex_xor", "vf_global", {"alpha": 0.005, "hidden": 8},
             ("hidden_8_over_two_layer_complex_xor", two_layer)),
            ("navigate", "default", "vf_global", navigate, None),
            ("navigate", "default_sparse", *one_step["default_sparse"], None),
            ("navigate", "default_sparse", "vf_global", {**navigate, **delayed},
             ("traces_over_one_step_default_sparse", one_step["default_sparse"])),
            ("navigate", "default_sparse", "vf_local", {**navigate, **delayed}, None),
            ("navigate", "default_sparse", "actor_critic", {}, None),
            ("navigate", "default_sparse", "reinforce_mc", {}, None),
            ("cartpole", "balance", *one_step["balance"], None),
            ("cartpole", "balance", "vf_global", delayed, ("traces_over_one_step_balance", one_step["balance"])),
            ("cartpole", "balance", "actor_critic", {}, None))
    timed = {}
    for domain, task, learner, params, ratio in rows:
        r = learner_cost(domain, task, learner, params, decisions=decisions, base=ratio and ratio[1])
        label = learner + (" traces" if params.get("gamma", 0) > 0 else "") + \
            (f" hidden {params['hidden']}" if params.get("hidden") else "")
        record["learners"].append({**r, "label": label})
        print(f"  {r['task']:24s} {label:19s} {r['env_us_per_decision']:12.1f} "
              f"{r['learner_us_per_decision']:11.1f} {r['learner_over_env']:12.0%}")
        if ratio:
            record["ratios"][ratio[0]] = r["learner_us_per_decision"] / r["base_us_per_decision"]
            timed[ratio[0]] = f"{r['learner_us_per_decision']:.1f} us against {r['base_us_per_decision']:.1f} us"
    ratios = record["ratios"]
    for task in ("default_sparse", "balance"):
        key = f"traces_over_one_step_{task}"
        print(f"  {task}: a VF global decision with traces costs {ratios[key]:.2f}x one with gamma = 0 "
              f"({timed[key]}, timed in turns)")
    key = "hidden_8_over_two_layer_complex_xor"
    print(f"  a hidden-layer decision (8 hidden populations) costs {ratios[key]:.2f} two-layer decisions "
          f"(complex_xor; {timed[key]}, timed in turns)")
    _whole_runs(run_specs, workers_specs, record)
    from snn_arm import render

    try:
        r = render_rate()
        record["render"] = r
        print(f"Rendering {r['size'][0]}x{r['size'][1]} (MUJOCO_GL={os.environ.get('MUJOCO_GL')}): top camera "
              f"{r['camera_fps']:.0f} frames/s; whole navigate episodes into mp4 {r['episode_fps']:.0f} frames/s")
    except render.RenderError as error:
        print(f"Rendering skipped: {error}")
    if results is not None:
        _reproduction_time(results)
    if json_path is not None:
        record["loadavg_after"] = os.getloadavg()
        files.write_json(json_path, record, indent=1)
        print(f"written: {json_path}")
    return 0


def _whole_runs(run_specs, workers_specs, record) -> None:
    """The rows of whole runs (against raw mj_step, and workers 2 against 1) and the profile, printed and kept."""
    print(f"A whole `snn-arm run` (one worker, in this process: episodes, greedy evaluations, run files, summary; "
          f"10 runs in lockstep, else one) against raw mj_step(n) of as many physics steps on the same model "
          f"(best of {RUN_REPEATS} "
          f"interleaved after one that counts them; CPU: the same on process CPU time; targets on "
          f"{' and '.join(RUN_TARGET_DOMAINS)}: " + ", ".join(f"{k} >= {v}" for k, v in RUN_OVER_RAW.items()) + "):")
    print(f"  {'task':24s} {'method':31s} {'runs':>4s} {'episodes':>8s} {'decisions':>9s} {'raw steps/s':>12s} "
          f"{'run steps/s':>12s} {'run/raw':>8s} {'CPU':>5s} {'target':>7s}")
    for spec in run_specs:
        r = whole_run(spec, repeats=RUN_REPEATS)
        record["runs"].append(r)
        target = run_target(r)
        print(f"  {r['task']:24s} {r['method']:31s} {r['runs']:4d} {r['episodes']:8d} {r['decisions']:9d} "
              f"{r['raw_physics_steps_per_s']:12,.0f} {r['run_physics_steps_per_s']:12,.0f} {r['run_over_raw']:8.2f} "
              f"{r['run_over_raw_cpu']:5.2f} {'-' if target is None else f'>= {RUN_OVER_RAW[target]}':>7s}")
    print(f"Workers 2 against workers 1 on the same spec (wall time; target >= {WORKERS_SPEEDUP}x):")
    for spec in workers_specs:
        r = workers_speedup(spec, repeats=WORKERS_REPEATS)
        record["workers"].append(r)
        print(f"  {r['task']:24s} {r['method']:31s} {r['runs']:3d} runs x {r['episodes']:5d} episodes: workers 1 "
              f"{r['workers_1_seconds']:.1f} s (CPU {r['workers_1_cpu_seconds']:.1f} s), workers 2 "
              f"{r['workers_2_seconds']:.1f} s (CPU {r['workers_2_cpu_seconds']:.1f} s), {r['speedup']:.2f}x")
    print("Where a whole run's time goes (one worker, under cProfile, whose own cost inflates the Python parts):")
    for k in PROFILED:
        r = decision_profile(run_specs[k])
        record["profile"].append(r)
        print(f"  {r['task']:24s} {r['method']:20s} "
              + ", ".join(f"{part} {share:.0%}" for part, share in r["parts"].items()))


def _reproduction_time(folder: pathlib.Path) -> None:
    """Wall and CPU time of a reproduction, from its results.json files."""
    print(f"Reproduction in {folder}:")
    total_wall = total_cpu = 0.0
    for path in sorted(folder.glob("*/results.json")):
        res = files.read_json(path, "results file")
        total_wall += res["wall_time"]
        total_cpu += res["cpu_time_of_runs"]
        print(f"  {path.parent.name:28s} wall {res['wall_time'] / 60:6.1f} min   "
              f"runs {res['cpu_time_of_runs'] / 60:6.1f} CPU-min")
    print(f"  {'total':28s} wall {total_wall / 60:6.1f} min   runs {total_cpu / 60:6.1f} CPU-min")
