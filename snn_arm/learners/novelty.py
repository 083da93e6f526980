"""A novelty bonus for VF global with traces (beyond the thesis): exploration that reaches a sparse target.

With the sparse reward a run learns nothing until its first hit, and what it does learn first is the
walls' -10: the traced rule (``traces.VFGlobal``) soon keeps the end effector away from every wall,
so a target inside a cup or a room, far from the start, is never found (the generated maps' verdict
in the report counts the runs that never hit it). Here the reward of a step gains a bonus for the
state it leads to, largest where the arm has rarely been:

    r'  = r + novelty / sqrt(n(s'))        n(s'): how often the state neurons active in s' have
                                           fired so far, this visit included (mean over them)

a count-based exploration bonus in the manner of MBIE-EB (Strehl & Littman, 2008), the one-hot cell
being its own count (Bellemare et al.'s pseudo-counts, 2016, generalise it to other states). The count
is local: each state neuron's own firing history. The bonus is shaping the task does not have; a
method with it is labelled as such, beside the unchanged rule. It enters the TD target, so it needs
gamma > 0; a step that ends the episode (a wall, the target) has no s' and no bonus.
"""

from __future__ import annotations

import numpy as np

from snn_arm import checks
from snn_arm.learners import params as P
from snn_arm.learners import traces
from snn_arm.learners.activation import activation_of


class VFGlobalNovelty(traces.VFGlobal):
    """SARSA(lambda) on the distributed Q (``traces.VFGlobal``) with ``novelty / sqrt(n(s'))`` added to
    every reward whose step goes on to a state s'."""

    PARAMS = {**traces.VFGlobal.PARAMS,
              "novelty": P.Param(1.0, lambda v, f: checks.number(v, f, low=0, low_open=True),
                                 "bonus c > 0 of a step to a state first seen; c / sqrt(n) at its n-th visit")}

    def __init__(self, network, activation, alpha, gamma, lam=traces.THESIS_GAMMA, seed=None, novelty=1.0):
        if not gamma > 0:
            raise ValueError(f"vf_global_novelty: the bonus is learnt through the TD target, so it needs gamma > 0, "
                             f"got gamma = {gamma:g}")
        super().__init__(network, activation, alpha, gamma, lam, seed)
        self.novelty = novelty
        self.visits = np.zeros(network.n_state)  # each state neuron's firings so far

    @classmethod
    def create(cls, network, params: dict, seed=None) -> "VFGlobalNovelty":
        if P.hidden_of(params):
            raise ValueError("vf_global_novelty: eligibility traces need the two-layer network; give hidden = 0")
        gamma, lam = traces.discounts(params)
        return cls(network, activation_of(params), alpha=float(params["alpha"]), gamma=gamma, lam=lam, seed=seed,
                   novelty=float(params["novelty"]))

    def state(self) -> dict:
        """A checkpoint: the weights, the sampler and the visit counts."""
        return {**super().state(), "visits": self.visits.copy()}

    def restore(self, state: dict) -> None:
        super().restore(state)
        visits = np.asarray(state["visits"], float)
        if visits.shape != self.visits.shape or not np.all(np.isfinite(visits) & (visits >= 0)):
            raise ValueError(f"the checkpoint's visit counts: {self.visits.shape[0]} counts >= 0 expected, got "
                             f"shape {visits.shape}")
        self.visits[:] = visits

    def bonus(self, observation) -> float:
        """Counts this visit of the observation's state neurons and returns their bonus."""
        s = self.network.state(observation)
        self.visits[s] += 1
        return self.novelty * float(np.mean(1.0 / np.sqrt(self.visits[s])))

    def act(self, observation):
        bonus = self.bonus(observation)
        if self._pending is not None:  # the last step led here: its reward gains the bonus before it is learnt
            self._pending += bonus
        return super().act(observation)

    def observe(self, reward: float, last: bool, next_observation=None) -> None:
        if next_observation is not None:  # cut off by the time limit: s' goes on, so it has its bonus
            reward += self.bonus(next_observation)
        super().observe(reward, last, next_observation)
