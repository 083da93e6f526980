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

import math
import os
import pathlib
import time

import mujoco
import numpy as np

from snn_arm import files, suite
from snn_arm import model as model_lib
from snn_arm.batch import available_cores
from snn_arm.suite import reach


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


def _best_of_each(repeats: int, runs: dict, clock=time.perf_counter) -> dict:
    """The fastest of ``repeats`` timings of each ``runs[name]()`` on ``clock``, taken in turns so
    that a busy moment of the machine hits all of them alike."""
    best = dict.fromkeys(runs, math.inf)
    for _ in range(repeats):
        for name, run in runs.items():
            start = clock()
            run()
            best[name] = min(best[name], clock() - start)
    return best


def _play(env, actions) -> None:
    """Steps ``env`` through ``actions``, resetting after each episode."""
    env.reset()
    for action in actions:
        if env.step(action).last():
            env.reset()


def physics_throughput(domain: str, task: str, decisions: int = 3000, seed: int = 0, repeats: int = REPEATS) -> dict:
    """Physics steps/s of ``env.step`` (the dm_control env, and the Gymnasium env around
    it) against raw ``mj_step(n)`` replaying the same controls on the same model."""
    from snn_arm import gym as snn_gym

    env = suite.load(domain, task, task_kwargs={"random": seed})
    gym_env = snn_gym.ArmEnv(domain, task)
    rng = np.random.default_rng(seed)
    actions = rng.integers(0, 2, (decisions, env.action_spec().shape[0])).astype(np.int8)
    n_sub = int(round(env.control_timestep() / env.physics.timestep()))
    # Record the controls the environment sets, to replay them through raw mj_step.
    controls = np.empty((decisions, env.physics.model.nu))
    resets = np.zeros(decisions, bool)
    env.reset()
    for i, action in enumerate(actions):
        resets[i] = env.step(action).last()
        controls[i] = env.physics.data.ctrl
        if resets[i]:
            env.reset()

    m = env.physics.model.ptr
    d = mujoco.MjData(m)
    spec = mujoco.mjtState.mjSTATE_INTEGRATION
    home = np.empty(mujoco.mj_stateSize(m, spec))
    mujoco.mj_getState(m, d, home, spec)

    def raw_loop():
        mujoco.mj_setState(m, d, home, spec)
        for i in range(decisions):
            d.ctrl[:] = controls[i]
            mujoco.mj_step(m, d, n_sub)
            if resets[i]:
                mujoco.mj_setState(m, d, home, spec)  # the cheapest reset to the home state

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
            "cores": available_cores(), **{f"{k}_physics_steps_per_s": v for k, v in rates.items()},
            "batched_over_single": rates["batched"] / rates["single"],
            "sync_over_direct": rates["sync"] / rates["direct"]}


def learner_cost(domain: str, task: str, learner: str, params: dict, decisions: int = 3000, seed: int = 0,
                 repeats: int = 3, task_kwargs: dict | None = None) -> dict:
    """CPU microseconds per decision of ``env.step`` and of the learner's act + observe on the
    same observations (recorded first, so the two are timed apart); process CPU time, so that
    other work on the machine does not count (the learner runs on one thread)."""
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
    def learner_loop():
        agent = learners.make(learner, network.Network.from_env(env), params, seed=seed)
        for observation, reward, last in zip(observations, rewards, lasts):
            agent.act(observation)
            agent.observe(reward, last)

    seconds = _best_of_each(repeats, {"env": lambda: _play(env, actions), "learner": learner_loop},
                            clock=time.process_time)
    env_seconds, learner_seconds = seconds["env"], seconds["learner"]
    return {"task": f"{domain}/{task}", "learner": learner,
            "env_us_per_decision": 1e6 * env_seconds / decisions,
            "learner_us_per_decision": 1e6 * learner_seconds / decisions,
            "learner_over_env": learner_seconds / env_seconds}


def render_rate(size=(480, 480), frames: int = 200) -> dict:
    """Frames/s of the ``top`` camera alone, and of a whole rendered navigate episode
    (physics, caption and mp4 encoding included)."""
    import tempfile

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
        result = render.render_episodes(env, policy, 3, pathlib.Path(tmp) / "bench.mp4", size=size)
    return {"size": size, "camera_fps": camera_fps, "episode_fps": result["fps_rendered"]}


def run(args) -> int:
    results = pathlib.Path(args.results) if args.results else None
    if results is not None and not list(results.glob("*/results.json")):
        raise FileNotFoundError(f"no */results.json in {results}: is it a `snn-arm reproduce` folder?")
    json_path = pathlib.Path(args.json) if getattr(args, "json", None) else None
    if json_path is not None:
        files.check_writable(json_path)
    # What --json keeps: every row printed below, and the load on the machine (a shared one skews the timings).
    record = {"cores": available_cores(), "loadavg_before": os.getloadavg(), "physics": [], "vector": [],
              "learners": [], "ratios": {}}
    print("Settling after a step to random reach targets from the home pose (10 links):")
    for t, err in settling().items():
        print(f"  t = {t:.2f} s  worst joint error {err:.2e} rad")
    print(f"Physics throughput (one process, best of {REPEATS} interleaved; targets: env >= 90 % of raw, batched "
          f">= 1.7x one env, sync within 10 % of direct):")
    print(f"  {'task':20s} {'substeps':>8s} {'raw mj_step/s':>14s} {'env steps/s':>12s} {'env/raw':>8s} "
          f"{'gym env steps/s':>16s} {'gym/raw':>8s}")
    for domain, task in (("reach", "constant"), ("navigate", "default")):
        r = physics_throughput(domain, task, decisions=args.decisions)
        record["physics"].append(r)
        print(f"  {r['task']:20s} {r['substeps_per_decision']:8d} {r['raw_physics_steps_per_s']:14,.0f} "
              f"{r['env_physics_steps_per_s']:12,.0f} {r['env_over_raw']:8.0%} {r['gym_physics_steps_per_s']:16,.0f} "
              f"{r['gym_over_raw']:8.0%}")
    print(f"  {'task':20s} {'N':>3s} {'threads':>7s} {'batched':>10s} {'one gym env':>12s} {'batched/one':>12s} "
          f"{'sync':>10s} {'direct':>10s} {'sync/direct':>12s}   (physics steps/s; {available_cores()} cores)")
    for domain, task in (("reach", "constant"), ("navigate", "default")):
        r = vector_throughput(domain, task, decisions=args.decisions)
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
    costs = {}
    for domain, task, learner, params in (("reach", "constant", "vf_global", {}),
                                          ("reach", "constant", "reinforce", {}),
                                          ("reach", "constant", "cma_es", {}),
                                          ("reach", "complex_xor", "vf_global", {"alpha": 0.002}),
                                          ("reach", "complex_xor", "vf_global", {"alpha": 0.005, "hidden": 8}),
                                          ("navigate", "default", "vf_global", navigate),
                                          ("navigate", "default_sparse", "vf_global", navigate),
                                          ("navigate", "default_sparse", "vf_global", {**navigate, **delayed}),
                                          ("navigate", "default_sparse", "vf_local", {**navigate, **delayed}),
                                          ("navigate", "default_sparse", "actor_critic", {}),
                                          ("navigate", "default_sparse", "reinforce_mc", {}),
                                          ("cartpole", "balance", "vf_global", {}),
                                          ("cartpole", "balance", "vf_global", delayed),
                                          ("cartpole", "balance", "actor_critic", {})):
        r = learner_cost(domain, task, learner, params, decisions=args.decisions)
        label = learner + (" traces" if params.get("gamma", 0) > 0 else "") + \
            (f" hidden {params['hidden']}" if params.get("hidden") else "")
        costs[(task, label)] = r["learner_us_per_decision"]
        record["learners"].append({**r, "label": label})
        print(f"  {r['task']:24s} {label:19s} {r['env_us_per_decision']:12.1f} "
              f"{r['learner_us_per_decision']:11.1f} {r['learner_over_env']:12.0%}")
    for task in ("default_sparse", "balance"):
        ratio = costs[(task, "vf_global traces")] / costs[(task, "vf_global")]
        print(f"  {task}: a VF global decision with traces costs {ratio:.2f}x one with gamma = 0")
        record["ratios"][f"traces_over_one_step_{task}"] = ratio
    ratio = costs[("complex_xor", "vf_global hidden 8")] / costs[("complex_xor", "vf_global")]
    record["ratios"]["hidden_8_over_two_layer_complex_xor"] = ratio
    print(f"  a hidden-layer decision (8 hidden populations) costs {ratio:.2f} two-layer decisions (complex_xor)")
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
