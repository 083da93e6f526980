"""N arms of one task as one Gymnasium ``VectorEnv``, stepped by ``snn_arm.batch``.

    envs = gymnasium.make_vec("snn_arm/navigate-default-v0", num_envs=16,
                              vectorization_mode="vector_entry_point")

Arm ``i`` is ``make_vec(..., vectorization_mode="sync")``'s sub-environment ``i``: with the
same seeds the same observations, rewards, flags and infos, step for step (tested), for
each of Gymnasium's autoreset modes (``autoreset_mode=``, default next-step). Its physics
runs on a pool of ``threads`` threads (default: the cores this process may use).
"""

from __future__ import annotations

import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from snn_arm import batch as batch_lib
from snn_arm.gym import env as env_lib
from snn_arm.gym import spaces as spaces_lib

INFO_KEYS = ("distance", "hit", "wall")  # ArmEnv.info()


class ArmVectorEnv(VectorEnv):
    """``num_envs`` arms of a (domain, task); ``task_kwargs`` as for ``ArmEnv``. ``batch`` is
    the ``snn_arm.batch.Batch`` that steps them."""

    def __init__(self, domain: str, task: str, num_envs: int, autoreset_mode=AutoresetMode.NEXT_STEP,
                 threads: int | None = None, render_mode: str | None = None, **task_kwargs):
        if render_mode is not None:
            raise ValueError("the batched vector env does not render; use vectorization_mode='sync' to render")
        if not isinstance(num_envs, (int, np.integer)) or isinstance(num_envs, bool) or num_envs < 1:
            raise ValueError(f"num_envs must be an integer >= 1, got {num_envs!r}")
        if "random" in task_kwargs:
            raise ValueError("random is not a task_kwargs key here: seed the arms with envs.reset(seed=...)")
        self.autoreset_mode = AutoresetMode(autoreset_mode)
        self.batch = batch_lib.Batch(domain, task, [None] * num_envs, task_kwargs, threads)
        self.num_envs = int(num_envs)
        self.single_action_space = spaces.MultiBinary(self.batch.action_spec().shape[0])
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.single_observation_space = spaces_lib.space(self.batch.observation_spec())
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.metadata = {"autoreset_mode": self.autoreset_mode, "render_modes": []}
        self.render_mode = None
        self._autoreset = np.zeros(self.num_envs, bool)

    def reset(self, *, seed=None, options: dict | None = None):
        """``seed``: None, an int (arm i gets seed + i) or one seed (or None) per arm, as
        ``SyncVectorEnv``; ``options={"reset_mask": mask}`` resets only those arms."""
        n = self.num_envs
        if seed is None or isinstance(seed, (int, np.integer)):
            seeds = [None if seed is None else seed + i for i in range(n)]
        else:
            seeds = list(seed)
            if len(seeds) != n:
                raise ValueError(f"If seeds are passed as a list the length must match num_envs={n} "
                                 f"but got length={len(seeds)}.")
        for s in seeds:
            env_lib.check_seed(s)
        super().reset(seed=seed if isinstance(seed, (int, np.integer)) else None)
        mask = (options or {}).get("reset_mask")
        if mask is not None and (not isinstance(mask, np.ndarray) or mask.shape != (n,) or mask.dtype != np.bool_
                                 or not mask.any()):
            raise ValueError(f"options['reset_mask'] must be a bool numpy array of shape ({n},) with at least "
                             f"one True value, got {mask!r}")
        self._autoreset[mask if mask is not None else slice(None)] = False
        return self.batch.reset(mask, seeds), {}

    def step(self, actions):
        actions = np.asarray(actions)
        if self.autoreset_mode is AutoresetMode.NEXT_STEP:
            resetting = self._autoreset.copy()
            out = self.batch.step(actions, ~resetting)
            if resetting.any():
                out.observation = self.batch.reset(resetting)
            infos = _infos(out, ~resetting)
        elif self.autoreset_mode is AutoresetMode.SAME_STEP:
            out = self.batch.step(actions)
            ended = out.terminated | out.truncated
            infos = _infos(out, ~ended)
            if ended.any():
                final_obs = np.full(self.num_envs, None, dtype=object)
                for i in np.flatnonzero(ended):
                    final_obs[i] = self.batch.observation(i)
                infos.update(final_obs=final_obs, _final_obs=ended, final_info=_infos(out, ended),
                             _final_info=ended.copy())
                out.observation = self.batch.reset(ended)
        else:  # DISABLED: the caller resets ended arms with reset(options={"reset_mask": ...})
            out = self.batch.step(actions)
            infos = _infos(out, np.ones(self.num_envs, bool))
        self._autoreset = out.terminated | out.truncated
        return out.observation, out.reward, out.terminated, out.truncated, infos

    def close_extras(self, **kwargs):
        self.batch.close()


def _infos(out: batch_lib.Step, arms: np.ndarray) -> dict:
    """The step's info of the ``arms`` (bool mask) as a vector env gathers them: each key
    with an array (zero elsewhere) and ``_key`` the mask; empty when no arm has one."""
    if not arms.any():
        return {}
    infos = {}
    for key in INFO_KEYS:
        values = getattr(out, key)
        infos[key] = np.where(arms, values, np.zeros_like(values))
        infos[f"_{key}"] = arms.copy()
    return infos
