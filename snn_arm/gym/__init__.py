"""Gymnasium environments for every task of ``snn_arm.suite`` (ids ``snn_arm/<domain>-<task>-v0``).

    import gymnasium as gym
    import snn_arm.gym  # registers the ids

    env = gym.make("snn_arm/navigate-default-v0", n_links=10)       # task_kwargs as keywords
    envs = gym.make_vec("snn_arm/navigate-default-v0", num_envs=16,
                        vectorization_mode="vector_entry_point")    # batched physics

``ArmEnv`` (snn_arm/gym/env.py) wraps the task's dm_control environment; ``ArmVectorEnv``
(snn_arm/gym/vector.py) steps N arms at once through ``snn_arm.batch`` — the arm's tasks only:
the vector entry point of dm_control's own (cart-pole, pendulum) is ``sync_vector_env``, what
``vectorization_mode="sync"`` makes. ``Recorder`` (snn_arm/gym/record.py) writes an agent's
episodes as a run folder of ``snn-arm run``'s.
"""

import functools

import gymnasium
from gymnasium.vector import AutoresetMode, SyncVectorEnv

from snn_arm import batch, suite
from snn_arm.gym.env import ArmEnv, env_id
from snn_arm.gym.vector import ArmVectorEnv

__all__ = ["ArmEnv", "ArmVectorEnv", "RecordEpisodes", "Recorder", "env_id", "sync_vector_env"]


def __getattr__(name: str):
    # The recorder reads and writes run folders (snn-arm's learners, hence cma and scipy): imported when used.
    if name in ("Recorder", "RecordEpisodes"):
        from snn_arm.gym import record

        return getattr(record, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def sync_vector_env(domain: str, task: str, num_envs: int, autoreset_mode=AutoresetMode.NEXT_STEP, **kwargs):
    """``num_envs`` ``ArmEnv`` stepped one after another (Gymnasium's ``SyncVectorEnv``): the vector
    entry point of the tasks that have no batched engine (dm_control's)."""
    if not isinstance(num_envs, int) or isinstance(num_envs, bool) or num_envs < 1:
        raise ValueError(f"num_envs must be an integer >= 1, got {num_envs!r}")
    return SyncVectorEnv([functools.partial(gymnasium.make, env_id(domain, task), **kwargs)] * num_envs,
                         autoreset_mode=autoreset_mode)


for _domain, _task in suite.ALL_TASKS:
    gymnasium.register(id=env_id(_domain, _task), entry_point="snn_arm.gym.env:ArmEnv",
                       vector_entry_point="snn_arm.gym.vector:ArmVectorEnv" if _domain in batch.DOMAINS
                       else "snn_arm.gym:sync_vector_env", kwargs={"domain": _domain, "task": _task})
