"""Deep-RL baselines: Stable-Baselines3's PPO and A2C as snn-arm learners (the extra ``[baselines]``).

They see what the spiking network sees — the state populations' activity as a 0/1 vector (one
active neuron per population) — and answer with one winner per action population: for the arm's
two-neuron populations a ``MultiBinary`` action (the Gymnasium ids' action space: one Bernoulli
logit per population), else ``MultiDiscrete`` — so the comparison is at equal information and
equal episode budget. SB3's own loop (``learn``) steers an environment itself; here the runner
steers, so ``act``/``observe`` do what ``OnPolicyAlgorithm.collect_rollouts`` does step by step
(the same buffer, the same value bootstrap at a time-limit cut-off, SB3's own ``train``).

Randomness: SB3 samples actions from torch's global generator and shuffles minibatches with
numpy's global one. Each learner keeps its own copy of both, seeded by its ``seed``, swapped in
around every call into SB3, so runs in one process do not share streams and a checkpoint holds
them as data. Checkpoints hold the networks' and optimiser's tensors as arrays and the unfinished
rollout, never SB3's pickle-based ``save``/``load``: a killed run resumes bit for bit.
"""

from __future__ import annotations

import contextlib

import gymnasium
import numpy as np

from snn_arm import checkpoint, checks
from snn_arm import network as net
from snn_arm.learners.params import MissingDependency, Param

EXTRA = "pip install 'snn-arm[baselines]'"
MAX_UNITS = 4096  # a hidden layer wider than this is a typo on these tasks (at most a few hundred inputs)


def _positive(kind):
    def check(value, field):
        return checks.number(value, field, low=0, low_open=True, integer=kind is int)
    return check


def _fraction(value, field):
    return checks.number(value, field, low=0, high=1)


def _nonnegative(value, field):
    return checks.number(value, field, low=0)


def _net_arch(value, field):
    if (not isinstance(value, list) or not 1 <= len(value) <= 8
            or not all(isinstance(v, int) and not isinstance(v, bool) and 1 <= v <= MAX_UNITS for v in value)):
        raise ValueError(f"{field}: must be a list of 1 to 8 layer widths, integers in [1, {MAX_UNITS}], "
                         f"got {value!r}")
    return value


def _common(learning_rate, n_steps, gamma, gae_lambda, ent_coef) -> dict:
    """The hyperparameters PPO and A2C share, with SB3's defaults of each."""
    return {
        "learning_rate": Param(learning_rate, _positive(float), "the optimiser's step size, > 0"),
        "n_steps": Param(n_steps, _positive(int), "steps collected between two updates, an integer > 0"),
        "gamma": Param(gamma, _fraction, "discount factor in [0, 1]"),
        "gae_lambda": Param(gae_lambda, _fraction, "GAE's lambda in [0, 1]"),
        "ent_coef": Param(ent_coef, _nonnegative, "entropy bonus coefficient, >= 0"),
        "vf_coef": Param(0.5, _nonnegative, "value loss coefficient, >= 0"),
        "max_grad_norm": Param(0.5, _positive(float), "gradient norm clip, > 0"),
        "net_arch": Param([64, 64], _net_arch, "hidden layer widths of the policy and of the value network"),
    }


def _sb3():
    try:
        import stable_baselines3
        import torch
    except ImportError as error:
        raise MissingDependency(f"the deep-RL baselines need Stable-Baselines3 and PyTorch ({error}); install them "
                                f"with {EXTRA}") from None
    return stable_baselines3, torch


def log_nowhere(model) -> None:
    """No SB3 log: its default logger makes a /tmp/SB3-<time> folder at every ``learn`` and model."""
    from stable_baselines3.common.logger import Logger

    model.set_logger(Logger(folder=None, output_formats=[]))


def sb3_kwargs(params: dict) -> dict:
    """The SB3 constructor's keyword arguments for a method's resolved params: ``net_arch`` is the
    hidden layers of both the policy and the value network, the rest SB3's own names."""
    arch = list(params["net_arch"])
    return {**{k: v for k, v in params.items() if k != "net_arch"},
            "policy_kwargs": {"net_arch": {"pi": arch, "vf": arch}}}


class _Spaces(gymnasium.Env):
    """What SB3's constructor needs of an environment: its spaces. It is never stepped."""

    def __init__(self, observation_space, action_space):
        self.observation_space, self.action_space = observation_space, action_space

    def reset(self, *, seed=None, options=None):
        raise RuntimeError("snn-arm steps the task itself")

    step = reset


class OnPolicy:
    """An SB3 on-policy algorithm (``ALGORITHM``: "PPO" or "A2C") behind the learner contract."""

    ALGORITHM: str
    PARAMS: dict
    PRELOAD = ("stable_baselines3", "torch")  # seconds to import: once in the runner's fork server

    def __init__(self, network: net.Network, params: dict, seed):
        sb3, torch = _sb3()
        spaces = gymnasium.spaces

        self.network, self._torch = network, torch
        # One thread: runs are parallel as processes (workers), and threads would change the sums' order.
        torch.set_num_threads(1)
        seed = 0 if seed is None else int(seed)
        self._torch_random = torch.Generator().manual_seed(seed).get_state()
        self._np_random = np.random.RandomState(seed % 2**32)
        observation_space = spaces.Box(0.0, 1.0, (network.n_state,), np.float32)
        self._bits = network.population_size == 2
        action_space = (spaces.MultiBinary(network.n_populations) if self._bits
                        else spaces.MultiDiscrete([network.population_size] * network.n_populations))
        with self._own_random(numpy=True):
            self.model = getattr(sb3, self.ALGORITHM)(
                "MlpPolicy", _Spaces(observation_space, action_space), device="cpu", seed=None, verbose=0,
                **sb3_kwargs(params))
        log_nowhere(self.model)
        self.policy, self.buffer = self.model.policy, self.model.rollout_buffer
        self._pending = None           # (x, action, value, log_prob) of the step acted, not yet observed
        self._episode_start = True
        self._due = False              # the buffer is full: update at the next decision, given its value
        self.updates = 0
        self._table, self._table_at = None, -1

    @classmethod
    def create(cls, network: net.Network, params: dict, seed=None):
        return cls(network, params, seed)

    @contextlib.contextmanager
    def _own_random(self, numpy: bool = False):
        """This learner's torch global stream in place of the process's for one call (and numpy's
        global one: only SB3's ``train`` draws from it, to shuffle minibatches)."""
        torch, distribution = self._torch, self._torch.distributions.Distribution
        outer_torch, validate = torch.get_rng_state(), distribution._validate_args
        torch.set_rng_state(self._torch_random)
        if numpy:
            outer_np = np.random.get_state()
            np.random.set_state(self._np_random.get_state())
        distribution.set_default_validate_args(False)  # argument checks only: a third of a decision's time
        try:
            yield
        finally:
            self._torch_random = torch.get_rng_state()
            torch.set_rng_state(outer_torch)
            if numpy:
                self._np_random.set_state(np.random.get_state())
                np.random.set_state(outer_np)
            distribution.set_default_validate_args(validate)

    def _encode(self, observation) -> np.ndarray:
        x = np.zeros((1, self.network.n_state), np.float32)
        x[0, self.network.state(observation)] = 1.0
        return x

    def _update(self, last_x: np.ndarray | None) -> None:
        """SB3's end of a rollout: returns and advantages (bootstrapped from ``last_x`` unless the
        episode ended), then its ``train``."""
        torch = self._torch
        with torch.no_grad():
            values = (torch.zeros(1) if last_x is None else self.policy.predict_values(torch.as_tensor(last_x)))
        self.buffer.compute_returns_and_advantage(last_values=values, dones=np.array([last_x is None]))
        with self._own_random(numpy=True):
            self.model.train()
        self.buffer.reset()
        self.policy.set_training_mode(False)
        self._due, self.updates = False, self.updates + 1

    def act(self, observation):
        torch = self._torch
        x = self._encode(observation)
        if self._due:
            self._update(x)
        with torch.no_grad(), self._own_random():
            action, value, log_prob = self.policy(torch.as_tensor(x))
        action = action.numpy()
        self._pending = (x, action, value, log_prob)
        return self.network.action(action.reshape(-1).astype(np.int64))

    def observe(self, reward, last, next_observation=None):
        torch = self._torch
        x, action, value, log_prob = self._pending
        if next_observation is not None:  # the time limit cut the episode off: bootstrap, as SB3 does
            with torch.no_grad():
                reward = reward + self.model.gamma * float(self.policy.predict_values(
                    torch.as_tensor(self._encode(next_observation)))[0])
        self.buffer.add(x, action, np.array([reward], np.float32), np.array([self._episode_start]), value, log_prob)
        self._pending, self._episode_start = None, bool(last)
        if self.buffer.full:
            if last:
                self._update(None)
            else:
                self._due = True  # the next decision's value is the bootstrap

    def greedy(self, rng):
        """The deterministic policy (each population's most probable neuron); draws nothing."""
        torch = self._torch

        def act(observation):
            with torch.no_grad(), self._own_random():  # draws nothing; the argument checks off
                action = self.policy.get_distribution(torch.as_tensor(self._encode(observation))).get_actions(
                    deterministic=True)
            return self.network.action(action.numpy().reshape(-1).astype(np.int64))
        return act

    @property
    def weights(self) -> np.ndarray:
        """The policy's action logits with each state neuron active alone, shaped like theta: for a
        one-population state (reach/constant, navigate, the maze) exactly the policy's table, which
        the greedy network policy then plays; for several populations a read-out, not the policy."""
        if self._table_at != self.updates:
            torch = self._torch
            with torch.no_grad():
                eye = torch.eye(self.network.n_state)
                logits = self.policy.action_net(self.policy.mlp_extractor.forward_actor(
                    self.policy.extract_features(eye, self.policy.pi_features_extractor)))
            logits = logits.numpy().astype(np.float64)
            if self._bits:  # a Bernoulli logit l is the two neurons' potentials (0, l)
                logits = np.stack([np.zeros_like(logits), logits], axis=-1).reshape(len(logits), -1)
            self._table, self._table_at = logits, self.updates
        return self._table

    # --- checkpoints: data only ----------------------------------------------------------

    def state(self) -> dict:
        torch, n = self._torch, self.buffer.pos
        optimiser = self.policy.optimizer.state_dict()["state"]
        buffer = {name: getattr(self.buffer, name)[:n].copy() for name in self._BUFFER}
        # The observations are one-hot: their active neurons are kept, not the vectors.
        buffer["observations"] = np.argwhere(self.buffer.observations[:n, 0] > 0)[:, 1].reshape(
            n, len(self.network.state_populations))
        return {
            "policy": {k.replace(".", ":"): v.numpy().copy() for k, v in self.policy.state_dict().items()},
            "optimiser": {str(i): {k: (v.numpy().copy() if torch.is_tensor(v) else v) for k, v in s.items()}
                          for i, s in optimiser.items()},
            "buffer": buffer, "pos": n, "updates": self.updates,
            "torch_random": self._torch_random.numpy().copy(),
            "numpy_random": checkpoint.random_state(self._np_random),
        }

    _BUFFER = ("actions", "rewards", "episode_starts", "values", "log_probs")

    def restore(self, state: dict) -> None:
        torch = self._torch
        policy = self.policy.state_dict()
        self.policy.load_state_dict({k: torch.as_tensor(np.asarray(state["policy"][k.replace(".", ":")]))
                                     .to(v.dtype).reshape(v.shape) for k, v in policy.items()})
        optimiser = self.policy.optimizer.state_dict()
        optimiser["state"] = {int(i): {k: torch.as_tensor(np.array(v)) for k, v in s.items()}
                              for i, s in state.get("optimiser", {}).items()}
        self.policy.optimizer.load_state_dict(optimiser)
        n = int(state["pos"])
        self.buffer.reset()
        if n:
            b = state["buffer"]
            for name in self._BUFFER:
                getattr(self.buffer, name)[:n] = np.asarray(b[name]).reshape(getattr(self.buffer, name)[:n].shape)
            rows = np.repeat(np.arange(n), np.asarray(b["observations"]).shape[1])
            self.buffer.observations[rows, 0, np.asarray(b["observations"]).reshape(-1)] = 1.0
        self.buffer.pos = n
        self.updates, self._table_at = int(state["updates"]), -1
        self._torch_random = torch.as_tensor(np.asarray(state["torch_random"], np.uint8))
        checkpoint.set_random_state(self._np_random, state["numpy_random"])
        self._pending, self._episode_start, self._due = None, True, False


class PPO(OnPolicy):
    """Proximal Policy Optimisation (Schulman et al. 2017), SB3's implementation; defaults SB3's."""

    ALGORITHM = "PPO"
    PARAMS = {
        **_common(learning_rate=3e-4, n_steps=2048, gamma=0.99, gae_lambda=0.95, ent_coef=0.0),
        "batch_size": Param(64, _positive(int), "minibatch size, an integer > 0"),
        "n_epochs": Param(10, _positive(int), "passes over each rollout, an integer > 0"),
        "clip_range": Param(0.2, _positive(float), "the policy ratio's clipping, > 0"),
    }


class A2C(OnPolicy):
    """Advantage Actor-Critic (Mnih et al. 2016, synchronous), SB3's implementation (RMSprop); defaults SB3's."""

    ALGORITHM = "A2C"
    PARAMS = _common(learning_rate=7e-4, n_steps=5, gamma=0.99, gae_lambda=1.0, ent_coef=0.0)
