"""Is the bins-and-bits wrapper the bottleneck? PPO on dm_control's own continuous task beside PPO on
the wrapper, at equal control steps.

    python benchmarks/wrapper_cost.py tasks/baselines_cartpole_balance.toml [--runs 10] [--workers 2]
        [--out renders/report/wrapper_cost]

The spec is a deep-RL baselines spec of a dm_control task (``tasks/baselines_<domain>_<task>.toml``);
its PPO method is trained here with Stable-Baselines3's own ``learn`` on dm_control's task through a
small Gymnasium adapter: the observation is dm_control's, flattened (floats, not bins); the action is
dm_control's continuous force (a Gaussian policy, not bits). Everything else is the spec's: the PPO
hyperparameters, ``repeat`` (control steps a decision holds, rewards summed), the episodes, and each
run's seeds (``run_seeds``: run r's ``env`` seed draws dm_control's initial states, so episode k of run r
starts where the wrapper's run r does; its ``learner`` seed seeds SB3). The metric is the report's: the
mean return over the last 5 % of episodes.

Each run is written as ``<out>/<spec>/run_<r>.json`` when it ends (atomically); a rerun skips the runs
already written, and a killed run starts again from its start. ``<out>/<spec>.json`` is the summary the
report's baselines page reads (``snn_arm.report.baselines``). Needs ``pip install 'snn-arm[baselines]'``.
"""

from __future__ import annotations

import argparse
import multiprocessing
import pathlib
import sys
import time

import gymnasium
import numpy as np

from snn_arm import files, learners, results
from snn_arm import spec as spec_lib
from snn_arm.learners import deep
from snn_arm.report import baselines
from snn_arm.suite import control as control_lib

OUT = pathlib.Path("renders/report") / baselines.WRAPPER_COST  # where the report's baselines page reads it


class Continuous(gymnasium.Env):
    """dm_control's ``domain/task`` as a Gymnasium env: flattened float observation, its continuous
    action, ``repeat`` control steps a step (held as the wrapper holds them); the time limit is a
    truncation (dm_control's tasks here never terminate)."""

    def __init__(self, domain: str, task: str, repeat: int, random: int):
        self._env = control_lib.held(domain, task, repeat, random)
        spec = self._env.action_spec()
        self.action_space = gymnasium.spaces.Box(spec.minimum.astype(np.float32), spec.maximum.astype(np.float32))
        size = sum(int(np.prod(s.shape)) for s in self._env.observation_spec().values())
        self.observation_space = gymnasium.spaces.Box(-np.inf, np.inf, (size,), np.float32)
        self.returns: list[float] = []  # one per finished episode
        self._return = 0.0

    @staticmethod
    def _flat(observation) -> np.ndarray:
        return np.concatenate([np.asarray(v, np.float32).reshape(-1) for v in observation.values()])

    def reset(self, *, seed=None, options=None):
        # ``seed`` (SB3 passes the model's) is ignored: the run's env seed was given at construction,
        # so the initial states are the wrapper's run's.
        self._return = 0.0
        return self._flat(self._env.reset().observation), {}

    def step(self, action):
        step = self._env.step(np.asarray(action, float))
        self._return += step.reward
        if step.last():
            self.returns.append(self._return)
        return self._flat(step.observation), step.reward, False, step.last(), {}


def train(spec: spec_lib.Spec, run: int) -> dict:
    """One run of the spec's PPO on the continuous task: its per-episode returns."""
    import stable_baselines3
    import torch

    torch.set_num_threads(1)  # runs are parallel as processes
    method = next(m for m in spec.methods if m.learner == "ppo")
    params = learners.resolve("ppo", method.params)
    seeds = spec_lib.run_seeds(spec, method, run)
    env = Continuous(spec.domain, spec.task, spec.task_kwargs.get("repeat", 1), random=seeds["env"])
    model = stable_baselines3.PPO("MlpPolicy", env, seed=seeds["learner"] % 2**32, device="cpu", verbose=0,
                                  **deep.sb3_kwargs(params))
    deep.log_nowhere(model)
    began = time.process_time()
    decisions = 0
    while len(env.returns) < spec.episodes:  # whole episodes: learn in chunks until the budget is played
        chunk = (spec.episodes - len(env.returns)) * _decisions_per_episode(env)
        model.learn(chunk, reset_num_timesteps=False)
        decisions += chunk
    returns = [float(r) for r in env.returns[:spec.episodes]]
    return {"run": run, "seeds": seeds, "returns": returns, "decisions": decisions,
            "cpu_seconds": time.process_time() - began}


def _decisions_per_episode(env: Continuous) -> int:
    return int(np.ceil(env._env._step_limit / env._env.repeat))


def _job(args):
    spec_path, run, out = args
    spec = spec_lib.load_spec(spec_path)
    path = out / spec.name / f"run_{run}.json"
    if not path.exists():
        files.write_json(path, train(spec, run))
    return run


def summarise(spec: spec_lib.Spec, out: pathlib.Path, runs: int) -> dict:
    """The summary of the runs written: per run, the mean return over the last 5 % of its episodes."""
    tail = results.last5_episodes(spec)
    per_run = []
    for run in range(runs):
        returns = files.read_json(out / spec.name / f"run_{run}.json")["returns"]
        per_run.append(float(np.mean(returns[-tail:])))
    return {"spec": spec.name, "domain": spec.domain, "task": spec.task, "episodes": spec.episodes,
            "repeat": spec.task_kwargs.get("repeat", 1), "last5_return_per_run": per_run}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("spec", type=pathlib.Path, help="a baselines spec of a dm_control task")
    parser.add_argument("--runs", type=int, default=None, help="runs (default: the spec's)")
    parser.add_argument("--workers", type=int, default=2, help="parallel processes")
    parser.add_argument("--out", type=pathlib.Path, default=OUT)
    args = parser.parse_args(argv)
    spec = spec_lib.load_spec(args.spec)
    if spec.domain not in control_lib.SUITES or not any(m.learner == "ppo" for m in spec.methods):
        parser.error(f"{args.spec}: needs a dm_control task ({', '.join(control_lib.SUITES)}) and a PPO method")
    runs = spec.runs if args.runs is None else args.runs
    jobs = [(args.spec, r, args.out) for r in range(runs)]
    with multiprocessing.get_context("spawn").Pool(args.workers) as pool:
        for run in pool.imap_unordered(_job, jobs):
            print(f"{spec.name}: run {run} written", file=sys.stderr)
    files.write_json(args.out / f"{spec.name}.json", summarise(spec, args.out, runs), indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
