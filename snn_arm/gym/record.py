"""Recording an agent that trains with its own loop (any Gymnasium library) as a run folder of
snn-arm's, so that ``snn-arm plot`` and ``snn-arm leaderboard --runs`` put it beside the thesis's rules.

    recorder = Recorder("results/my_agent", "snn_arm/reach-binary-v0", method="my agent", runs=3, episodes=500)
    for run in range(recorder.spec.runs):
        env = recorder.env(run, policy=my_greedy_policy)  # a Gymnasium env: train on it as usual
        ...                                              # at least spec.episodes whole episodes
        env.close()
    recorder.close()

The folder is ``snn-arm run``'s (``snn_arm.results``): spec.json (its one method has the learner
``external`` and the agent's descriptive params), ``runs/<method>/run_<r>.npz`` per run with the
per-episode arrays of ``results.FIELDS``, the greedy evaluations and the seeds (no weight
snapshots: the agent has no SNN weights), wall_time.json, and results.json once every run is
recorded. What is recorded is what the runner records:

- the first ``spec.episodes`` episodes of each run: return (the sum of the rewards), final distance,
  hit, steps and wall hit (the step ``info`` of the episode's end); later episodes are played, not
  recorded;
- after every ``eval_every`` episodes and the last, ``eval_episodes`` episodes of ``policy``
  (observation -> action, the agent's greedy policy) on an evaluation env of the recorder's own;
  played at the agent's next ``reset()`` or ``close()``, so after it has learned from the episode's
  last step, as the runner's learners have;
- seeds (``spec.run_seeds``, from the spec's seed and the run, as ``snn-arm run``'s): the env's task
  is seeded once, at the run's first reset, with the run's ``env`` seed, and every later reset
  continues that stream, so run r meets the same task states as every method of ``snn-arm run``
  with the same seed (the leaderboard compares them run by run); the evaluation env likewise with
  the ``eval`` seed. On a generated map's id without ``map_seed`` both play the run's map
  (``spec.run_task_kwargs``), as snn-arm run's run r does. The ``learner`` seed is offered to the
  agent (``env.seeds["learner"]``) and recorded whether or not the agent uses it.
  ``reset(seed=...)`` is refused: the recorder seeds.
"""

from __future__ import annotations

import json
import pathlib
import time

import gymnasium
import numpy as np

from snn_arm import files, results, runner, suite
from snn_arm import spec as spec_lib
from snn_arm.gym import env as env_lib

IDS = {env_lib.env_id(domain, task): (domain, task) for domain, task in suite.ALL_TASKS}


class Recorder:
    """A run folder ``out`` being recorded: one method (``method``, described by ``params``) on the
    task of ``env_id`` with ``task_kwargs``; ``runs``, ``episodes``, ``seed``, ``eval_every``,
    ``eval_episodes`` as a spec's (their defaults too). The folder may hold runs recorded before with
    the same spec; it is locked until ``close()`` (or the end of the process)."""

    def __init__(self, out, env_id: str, method: str = "external agent", params: dict | None = None, runs: int = 1,
                 episodes: int = 1000, seed: int = 0, eval_every: int | None = None,
                 eval_episodes: int | None = None, name: str | None = None, **task_kwargs):
        if env_id not in IDS:
            raise ValueError(f"env_id: must be one of snn-arm's ids ({', '.join(IDS)}), got {env_id!r}")
        self.out, self.env_id = pathlib.Path(out), env_id
        domain, task = IDS[env_id]
        data = {"domain": domain, "task": task, "task_kwargs": task_kwargs, "runs": runs, "episodes": episodes,
                "seed": seed, "methods": [{"name": method, "learner": spec_lib.EXTERNAL, **(params or {})}]}
        data.update({k: v for k, v in (("eval_every", eval_every), ("eval_episodes", eval_episodes)) if v is not None})
        self.spec = spec_lib.parse_spec(data, name=name or self.out.name)
        self.method = self.spec.methods[0]
        self._lock = files.FolderLock(self.out)
        self._lock.__enter__()
        try:
            self._prepare()
            self._clock = runner.WallClock(self.out)
        except BaseException:
            self.close()
            raise

    def _prepare(self) -> None:
        """Writes spec.json; a folder holding results must hold this spec's (more runs are recorded into it)."""
        wanted = json.loads(json.dumps(self.spec.to_dict()))
        path = self.out / "spec.json"
        files.check_inside(self.out, self.out / results.RUNS / self.method.slug)
        files.remove_leftovers(self.out / results.RUNS / self.method.slug)  # of a killed recorder
        stored = files.read_json(path, "spec file") if path.exists() else None
        if (self.out / results.RUNS).exists() and stored != wanted:
            diff = sorted(k for k in wanted if not isinstance(stored, dict) or stored.get(k) != wanted[k])
            raise ValueError(f"{self.out} already holds results of another spec (fields differ: {', '.join(diff)}); "
                             "choose another folder")
        files.write_json(path, wanted, indent=1)

    def env(self, run: int, policy) -> "RecordEpisodes":
        """The env the agent trains on in run ``run``; ``policy(observation) -> action`` is its greedy
        policy, played in the evaluations."""
        if self._lock is None:
            raise ValueError(f"the recorder of {self.out} is closed")
        if not (isinstance(run, int) and 0 <= run < self.spec.runs):
            raise ValueError(f"run: must be an integer in [0, {self.spec.runs - 1}] (the spec's runs), got {run!r}")
        if not callable(policy):
            raise ValueError(f"policy: must be a callable observation -> action (the agent's greedy policy), got "
                             f"{policy!r}")
        if results.run_path(self.out, self.method, run).exists():
            raise ValueError(f"{results.run_path(self.out, self.method, run)} exists: run {run} is recorded already")
        return RecordEpisodes(self, run, policy)

    def recorded(self) -> list[int]:
        """The runs whose run file is written."""
        return [r for r in range(self.spec.runs) if results.run_path(self.out, self.method, r).exists()]

    def _run_written(self) -> None:
        self._clock.tick()
        if len(self.recorded()) == self.spec.runs:
            self._clock.write()  # the summary's wall time covers this invocation so far
            results.summarise(self.spec, self.out)

    def close(self) -> None:
        """Releases the folder (the runs' envs should be closed first: a pending evaluation is played then)."""
        if self._lock is None:
            return
        if hasattr(self, "_clock"):
            self._clock.write("finished" if len(self.recorded()) == self.spec.runs else "interrupted")
        self._lock.__exit__(None, None, None)
        self._lock = None

    def __enter__(self) -> "Recorder":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class RecordEpisodes(gymnasium.Wrapper):
    """One run's env (made by ``Recorder.env``): the task's ``ArmEnv``, each whole episode booked."""

    def __init__(self, recorder: Recorder, run: int, policy):
        spec = recorder.spec
        super().__init__(gymnasium.make(recorder.env_id, **spec_lib.run_task_kwargs(spec, run)))
        self.recorder, self.run, self.policy = recorder, run, policy
        self.seeds = spec_lib.run_seeds(spec, recorder.method, run)
        self.log = {k: np.zeros(spec.episodes, results.DTYPES[k]) for k in results.FIELDS}
        self.episode, self.evals = 0, []  # episodes recorded; (episode, mean final distance, hit rate)
        self._eval_env = None
        self._playing = self._due = self._written = False
        self._total, self._steps, self._began = 0.0, 0, None

    def reset(self, *, seed=None, options=None):
        if seed is not None:
            raise ValueError(f"reset(seed={seed!r}): the recorder seeds the task itself (run {self.run}'s env seed "
                             f"{self.seeds['env']}, from the spec's seed, as snn-arm run does); reset without a seed")
        if self._playing and self.episode < self.recorder.spec.episodes:
            raise ValueError(f"reset() during episode {self.episode + 1} of run {self.run}: the recorder records "
                             "whole episodes of the task; step until terminated or truncated")
        self._flush()
        first = self._began is None
        if first:
            self._began = time.perf_counter()
        observation, info = self.env.reset(seed=self.seeds["env"] if first else None, options=options)
        self._playing, self._total, self._steps = True, 0.0, 0
        return observation, info

    def step(self, action):
        observation, reward, terminated, truncated, info = self.env.step(action)
        if self.episode < self.recorder.spec.episodes:
            self._total += float(reward)
            self._steps += 1
            if terminated or truncated:
                self._book(info)
        return observation, reward, terminated, truncated, info

    def _book(self, info: dict) -> None:
        spec, n = self.recorder.spec, self.episode
        for key, value in zip(results.FIELDS, (self._total, info["distance"], info["hit"], self._steps, info["wall"])):
            self.log[key][n] = value
        self.episode, self._playing = n + 1, False
        self._due = self.episode % spec.eval_every == 0 or self.episode == spec.episodes

    def _flush(self) -> None:
        """The evaluation due after the last episode, then the run file when the run is complete."""
        if self._due:
            self._due = False
            self.evals.append((self.episode, *self._evaluate()))
        if self.episode == self.recorder.spec.episodes and not self._written:
            self._write()

    def _evaluate(self) -> tuple[float, float]:
        """``eval_episodes`` episodes of the agent's greedy policy: mean final distance, hit rate."""
        first = self._eval_env is None
        if first:
            self._eval_env = gymnasium.make(self.recorder.env_id,
                                            **spec_lib.run_task_kwargs(self.recorder.spec, self.run))
        outcomes = []
        for k in range(self.recorder.spec.eval_episodes):
            observation, _ = self._eval_env.reset(seed=self.seeds["eval"] if first and k == 0 else None)
            over = False
            while not over:
                observation, _, terminated, truncated, info = self._eval_env.step(self.policy(observation))
                over = terminated or truncated
            outcomes.append((info["distance"], info["hit"]))
        distances, hits = zip(*outcomes)
        return float(np.mean(distances)), float(np.mean(hits))

    def _write(self) -> None:
        arrays = dict(self.log)
        arrays.update(eval_episode=np.array([e[0] for e in self.evals], np.int64),
                      eval_distance=np.array([e[1] for e in self.evals]),
                      eval_hit_rate=np.array([e[2] for e in self.evals]),
                      seeds=np.array([self.seeds["env"], self.seeds["eval"], self.seeds["learner"]], np.uint64),
                      wall_time=np.array(time.perf_counter() - self._began))
        files.atomic_write(results.run_path(self.recorder.out, self.recorder.method, self.run),
                           lambda f: np.savez_compressed(f, **arrays))
        self._written = True
        self.recorder._run_written()

    def close(self):
        """Plays a pending evaluation and writes the run file when the run is complete, then closes the envs."""
        self._flush()
        if self._eval_env is not None:
            self._eval_env.close()
        super().close()
