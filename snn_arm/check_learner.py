"""``snn-arm check-learner NAME``: a short smoke run of a learner on a small task, saying which part of
the contract (docs/learners.md) it breaks, if any.

The checks, in order (a failed one stops those that need it): the class loads and its PARAMS are
well-formed (each default passes its own check); a learner is built from a spec; every action has
the task's shape and bounds; ``weights`` is shaped like the network's theta and finite; weights or
greedy policy change over the episodes; ``state()`` is data a checkpoint holds without pickle; a
fresh learner (another seed) given ``restore(state())`` plays the next episodes as the original.
"""

from __future__ import annotations

import pathlib
import tempfile

import numpy as np

from snn_arm import checkpoint, learners
from snn_arm import spec as spec_lib
from snn_arm.learners import params as P
from snn_arm.runner import play_episode

TASK = {"domain": "reach", "task": "binary", "task_kwargs": {"n_links": 3}}  # one-step episodes: fast
SEED = 0
REPLAY_EPISODES = 3  # played by the original and by the restored copy


class Broken(Exception):
    """One check failed; the message says what the contract wants."""


def _validated(action, action_spec, where: str):
    """``action`` if the task can take it, else Broken saying what it wants."""
    try:
        action_spec.validate(action)
    except ValueError as error:
        raise Broken(f"{where} returned {np.asarray(action)!r} (shape {np.shape(action)}); the task wants shape "
                     f"{action_spec.shape} of integers in [{action_spec.minimum}, {action_spec.maximum}] "
                     f"({error})") from None
    return action


def _greedy_actions(learner, observations, action_spec) -> np.ndarray:
    """The greedy policy's actions on ``observations`` (its ties broken by a fixed seed)."""
    policy = learners.greedy_policy(learner, np.random.default_rng(SEED))
    return np.array([_validated(policy(o), action_spec, "the greedy policy") for o in observations])


def _episodes(env, learner, n: int, where: str) -> tuple[list, list]:
    """Plays ``n`` learning episodes; (actions, observations)."""
    actions, observations = [], []

    def act(observation):
        observations.append(observation)
        actions.append(np.array(_validated(learner.act(observation), env.action_spec(), where)))
        return actions[-1]
    for _ in range(n):
        play_episode(env, act, learners.observer(learner))
    return actions, observations


def _weights(learner) -> np.ndarray:
    weights = np.asarray(learner.weights)
    theta = learner.network.theta
    if weights.shape != theta.shape:
        raise Broken(f"weights has shape {weights.shape}; it must be shaped like the network's theta {theta.shape}: "
                     "the run file's snapshots, plots and render --weights play it through the network")
    if not np.isfinite(weights).all():
        raise Broken("weights holds NaN or infinite values (the runner stops such a run as diverged)")
    return weights.copy()


def check(name: str, params: dict | None = None, episodes: int = 30):
    """Yields (check, passed, detail) for each check of the learner ``name`` with ``params``."""
    step = "load"
    try:
        cls = learners.learner_class(name)
        yield step, True, f"{learners.describe(name)}: {cls.__module__}.{cls.__qualname__}"
        step = "PARAMS"
        for key, param in cls.PARAMS.items():
            if param.default not in (P.REQUIRED, P.OPTIONAL):
                try:
                    param.check(param.default, f"PARAMS[{key!r}]")
                except Exception as error:  # noqa: BLE001 - reported
                    raise Broken(f"the default {param.default!r} of {key} fails its own check: {error}") from None
        yield step, True, ", ".join(cls.PARAMS) or "no hyperparameters"
        step = "create"
        spec = spec_lib.parse_spec({**TASK, "runs": 1, "episodes": episodes + REPLAY_EPISODES, "seed": SEED,
                                    "methods": [{"learner": name, **(params or {})}]}, name="check")
        method = spec.methods[0]
        env = spec_lib.make_env(spec, SEED)
        learner = spec_lib.make_learner(method, env, SEED)
        yield step, True, ", ".join(f"{k} = {v!r}" for k, v in method.params.items()) or "no hyperparameters"
        step = "weights"
        before = _weights(learner)
        yield step, True, f"shape {before.shape}"
        step = "act"
        actions, observations = _episodes(env, learner, episodes, "act")
        yield step, True, f"{len(actions)} actions in {episodes} episodes, each of shape {env.action_spec().shape}"
        step = "learns"
        after = _weights(learner)
        fresh = spec_lib.make_learner(method, spec_lib.make_env(spec, SEED), SEED)
        policy_before = _greedy_actions(fresh, observations, env.action_spec())
        policy_after = _greedy_actions(learner, observations, env.action_spec())
        if np.array_equal(before, after) and np.array_equal(policy_before, policy_after):
            raise Broken(f"neither weights nor the greedy policy changed in {episodes} episodes: does observe update "
                         "anything? (the Activity's s and a are index arrays, not 0/1 vectors)")
        changed = int((before != after).sum())
        yield step, True, f"{changed} of {after.size} weights changed"
        step = "state"
        state = learners.data_state(learner)
        with tempfile.TemporaryDirectory() as tmp:
            path = pathlib.Path(tmp) / "learner.ckpt"
            checkpoint.save(path, {"learner": state})
            stored = checkpoint.load(path)["learner"]
        yield step, True, f"{len(checkpoint.flatten(state))} arrays, saved and loaded without pickle"
        step = "restore"
        env_state = checkpoint.random_state(env.task.random)
        original, _ = _episodes(env, learner, REPLAY_EPISODES, "act")
        copy = spec_lib.make_learner(method, env, SEED + 1)  # another seed: the sampler must come from the state
        copy.restore(stored)
        checkpoint.set_random_state(env.task.random, env_state)
        replayed, _ = _episodes(env, copy, REPLAY_EPISODES, "act after restore")
        if len(original) != len(replayed) or any(not np.array_equal(a, b) for a, b in zip(original, replayed)):
            first = next((k for k, (a, b) in enumerate(zip(original, replayed)) if not np.array_equal(a, b)),
                         min(len(original), len(replayed)))
            raise Broken(f"a learner restored from state() played other actions than the original from action {first} "
                         "on: state() must hold everything the next actions depend on, the sampler's state too")
        if not np.array_equal(_weights(learner), _weights(copy)):
            raise Broken("a learner restored from state() ended the next episodes with other weights than the "
                         "original")
        yield step, True, f"the next {REPLAY_EPISODES} episodes ({len(original)} actions) and weights the same"
    except Broken as error:
        yield step, False, str(error)
    except Exception as error:  # noqa: BLE001 - whatever the learner raises is this check's failure
        yield step, False, str(error) if type(error) in (ValueError, spec_lib.SpecError) else \
            f"{type(error).__name__}: {error}"


def run(name: str, params: dict | None = None, episodes: int = 30, out=print) -> int:
    """Prints one line per check; 0 when all pass, 1 otherwise."""
    failed = None
    for step, passed, detail in check(name, params, episodes):
        out(f"  {'ok  ' if passed else 'FAIL'} {step:8s} {detail}")
        failed = failed or (None if passed else step)
    out(f"{name}: " + (f"failed the {failed} check" if failed else "follows the contract") + " (docs/learners.md)")
    return 1 if failed else 0
