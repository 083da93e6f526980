"""Gymnasium environments: every id passes check_env, episodes are the suite's, and the
batched vector env is Gymnasium's SyncVectorEnv step for step."""

import os
import pathlib
import re
import subprocess
import sys
import warnings

import gymnasium as gym
import imageio.v2 as imageio
import numpy as np
import pytest
from gymnasium import error
from gymnasium.utils.env_checker import check_env

import snn_arm.gym
from snn_arm import batch, suite
from snn_arm.gym import ArmEnv, ArmVectorEnv, env_id
from snn_arm.suite import navigate

IDS = [env_id(domain, task) for domain, task in suite.ALL_TASKS]
ARM_IDS = [env_id(domain, task) for domain, task in suite.ALL_TASKS if domain in batch.DOMAINS]  # batched
DOCS = pathlib.Path(__file__).parent.parent / "docs" / "gymnasium.md"


@pytest.mark.parametrize("name", IDS)
def test_every_id_passes_check_env_with_warnings_as_errors(name):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        env = gym.make(name)
        assert isinstance(env.unwrapped, ArmEnv)
        check_env(env.unwrapped)  # with its render check: make(render_mode="rgb_array"), render()
        env.close()


def test_make_takes_the_task_kwargs():
    grid = "T....\n..B..\n.....\n"
    env = gym.make("snn_arm/navigate-default-v0", n_links=2, grid=grid, max_steps=3)
    assert env.action_space == gym.spaces.MultiBinary(4)
    assert env.observation_space["state"] == gym.spaces.Discrete(15)
    assert env.observation_space["joint_angles"].shape == (2,)
    env.reset(seed=0)
    for k in range(3):
        _, reward, terminated, truncated, info = env.step(np.zeros(4, np.int8))
        assert not terminated and truncated == (k == 2)
    assert info == {"distance": 5, "hit": False, "wall": False}  # the start cell (1, 4): 1 + 4 moves from T
    with pytest.raises(ValueError, match=r"reset\(seed"):
        gym.make("snn_arm/reach-binary-v0", random=1)
    with pytest.raises(ValueError, match="unknown task_kwargs key 'n_link'.*valid keys: random, n_links"):
        gym.make("snn_arm/reach-binary-v0", n_link=3)


@pytest.mark.parametrize("domain, task", [("reach", "binary"), ("reach", "complex_xor"), ("navigate", "default")])
def test_a_seeded_reset_gives_the_suite_episodes(domain, task):
    env = gym.make(env_id(domain, task))
    kwargs = {"max_steps": 30} if domain == "navigate" else {}
    env = gym.make(env_id(domain, task), **kwargs)
    reference = suite.load(domain, task, task_kwargs={"random": 5, **kwargs})
    rng = np.random.default_rng(0)
    cut_off = 0
    for episode in range(12):
        observation, info = env.reset(seed=5) if episode == 0 else env.reset()  # then the stream goes on
        timestep = reference.reset()
        assert info == {}
        while True:
            for key in observation:
                assert np.array_equal(observation[key], timestep.observation[key])
            if timestep.last():
                break
            bits = rng.integers(0, 2, env.action_space.shape).astype(np.int8)
            observation, reward, terminated, truncated, info = env.step(bits)
            timestep = reference.step(bits)
            assert reward == timestep.reward and terminated == (timestep.last() and timestep.discount == 0)
            assert truncated == (timestep.last() and timestep.discount == 1)
            cut_off += truncated
            task_ = reference.task
            assert info == {"distance": task_.distance_to_target(reference.physics),
                            "hit": task_.target_hit(reference.physics), "wall": task_.hit_wall}
    assert cut_off > 0 or domain != "navigate"  # the time limit's flag is compared where it happens
    first = env.reset(seed=5)[0]
    assert np.array_equal(first["state"], suite.load(domain, task, task_kwargs={"random": 5, **kwargs})
                          .reset().observation["state"])


def test_episode_ends_and_infos():
    env = gym.make("snn_arm/reach-constant-v0")
    env.reset(seed=0)
    straight = np.ones(20, np.int8)  # every joint 2 pi: the arm stays straight, on the target
    _, reward, terminated, truncated, info = env.step(straight)
    assert terminated is True and truncated is False
    assert info["distance"] == -reward and info["distance"] < 1e-3 and info["hit"] is True
    env = gym.make("snn_arm/navigate-default-v0")
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    while True:
        _, reward, terminated, truncated, info = env.step(rng.integers(0, 2, 20).astype(np.int8))
        if terminated or truncated:
            break
    assert terminated and info["wall"] and not info["hit"] and reward == navigate.WALL_REWARD


def test_stepping_an_ended_episode_needs_a_reset():
    env = ArmEnv("reach", "constant")
    with pytest.raises(error.ResetNeeded):
        env.step(np.zeros(20, np.int8))
    env.reset(seed=1)
    env.step(np.zeros(20, np.int8))
    with pytest.raises(error.ResetNeeded):
        env.step(np.zeros(20, np.int8))
    with pytest.raises(ValueError, match=r"seed must be an integer in \[0, 4294967295\]"):
        env.reset(seed=2 ** 32)
    with pytest.raises(ValueError, match="render_mode must be None or one of"):
        ArmEnv("reach", "constant", render_mode="human")


def test_render_is_the_top_camera_frame():
    env = gym.make("snn_arm/navigate-default-v0", render_mode="rgb_array", width=320, height=240)
    env.reset(seed=0)
    first = env.render()
    assert first.shape == (240, 320, 3) and first.dtype == np.uint8
    turn = np.zeros(20, np.int8)
    turn[0] = 1
    for _ in range(5):
        env.step(turn)
    assert np.abs(env.render().astype(int) - first).sum() > 0  # the arm turned
    with pytest.warns(UserWarning, match="render_mode"):
        assert ArmEnv("reach", "constant").render() is None


def _python_blocks(text):
    return re.findall(r"```python\n(.*?)```", text, re.S)


def test_the_docs_example_records_a_random_episode(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    example = _python_blocks(DOCS.read_text())[0]
    scope = {}
    exec(compile(example, str(DOCS), "exec"), scope)
    frames = imageio.mimread(tmp_path / "videos" / "rl-video-episode-0.mp4")
    # The same episode again: a frame after reset and one per decision.
    env = gym.make("snn_arm/navigate-default-v0")
    env.action_space.seed(0)
    env.reset(seed=0)
    steps = 0
    while True:
        steps += 1
        _, _, terminated, truncated, info = env.step(env.action_space.sample())
        if terminated or truncated:
            break
    # RecordVideo keeps a frame after reset and one per decision; moviepy (2.2), which writes
    # the file, drops the last one.
    assert len(frames) in (steps, steps + 1) and frames[0].shape == (480, 480, 3)
    assert all(np.abs(a.astype(int) - b).mean() > 0.01 for a, b in zip(frames[:5], frames[1:6]))  # the arm moves
    assert scope["info"] == info


def test_the_docs_vector_example_runs():
    first, second = _python_blocks(DOCS.read_text())[:2]
    scope = {"gym": gym}
    exec(compile(second.replace("range(1000)", "range(50)"), str(DOCS), "exec"), scope)
    assert isinstance(scope["envs"].unwrapped, ArmVectorEnv) and scope["observations"]["state"].shape == (16,)


def test_no_opengl_is_needed_until_render():
    # GLFW without a display cannot make a context; everything but render() works.
    code = """
import numpy as np, gymnasium as gym, snn_arm.gym
from snn_arm import render
env = gym.make("snn_arm/navigate-default-v0", render_mode="rgb_array")
env.reset(seed=0)
env.step(np.zeros(20, np.int8))
envs = gym.make_vec("snn_arm/reach-binary-v0", num_envs=2)
envs.reset(seed=0)
envs.step(np.zeros((2, 20), np.int8))
try:
    env.render()
except render.RenderError:
    print("render failed cleanly")
"""
    environment = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    environment["MUJOCO_GL"] = "glfw"
    done = subprocess.run([sys.executable, "-c", code], env=environment, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "render failed cleanly"


# --- the batched vector env ----------------------------------------------------------

def same(a, b, where=""):
    """a == b: the same structure, types, dtypes, shapes and values (object arrays item by item)."""
    if isinstance(a, (dict, tuple)):
        assert type(a) is type(b) and len(a) == len(b), where
        keys = a.keys() if isinstance(a, dict) else range(len(a))
        assert isinstance(a, tuple) or a.keys() == b.keys(), (where, a.keys(), b.keys())
        for k in keys:
            same(a[k], b[k], f"{where}[{k!r}]")
    elif isinstance(a, np.ndarray) and a.dtype == object:
        assert isinstance(b, np.ndarray) and b.dtype == object and a.shape == b.shape, where
        for k, (x, y) in enumerate(zip(a, b)):
            same(x, y, f"{where}[{k}]")
    elif a is None:
        assert b is None, where
    else:
        assert type(a) is type(b), (where, type(a), type(b))
        assert np.asarray(a).dtype == np.asarray(b).dtype and np.array_equal(a, b), (where, a, b)


def play_against_sync(name, mode, steps, n=4, seed=7, **kwargs):
    """Both vector envs, the same seeds and actions: every returned value compared."""
    sync = gym.make_vec(name, num_envs=n, vectorization_mode="sync", vector_kwargs={"autoreset_mode": mode}, **kwargs)
    batched = gym.make_vec(name, num_envs=n, vectorization_mode="vector_entry_point", autoreset_mode=mode, **kwargs)
    assert isinstance(batched.unwrapped, ArmVectorEnv)
    assert batched.observation_space == sync.observation_space and batched.action_space == sync.action_space
    assert batched.metadata["autoreset_mode"] == sync.metadata["autoreset_mode"]
    same(batched.reset(seed=seed), sync.reset(seed=seed), "reset")
    batched.action_space.seed(seed)
    ends = 0
    for k in range(steps):
        actions = batched.action_space.sample()
        result = batched.step(actions)
        same(result, sync.step(actions), f"step {k}")
        assert result[0] in batched.observation_space
        ended = result[2] | result[3]
        ends += int(ended.sum())
        if mode == "Disabled" and ended.any():
            options = {"reset_mask": ended}
            same(batched.reset(options=dict(options)), sync.reset(options=dict(options)), f"reset_mask {k}")
    batched.close(), sync.close()
    return ends


@pytest.mark.parametrize("name", ARM_IDS)
def test_batched_vector_env_is_sync_step_for_step(name):
    navigating = name.startswith("snn_arm/navigate")
    one_map = {"map_seed": 3} if "generated" in name else {}  # a batch of arms plays one map
    ends = play_against_sync(name, "NextStep", steps=150 if navigating else 20,
                             **({"max_steps": 40, **one_map} if navigating else {}))
    assert ends >= (8 if navigating else 40)


@pytest.mark.parametrize("mode", ["SameStep", "Disabled"])
@pytest.mark.parametrize("name, kwargs", [("snn_arm/reach-complex_or-v0", {}),
                                          ("snn_arm/navigate-maze-v0", {"max_steps": 25, "collision": "arm"})])
def test_batched_vector_env_is_sync_in_every_autoreset_mode(name, kwargs, mode):
    assert play_against_sync(name, mode, steps=100 if "navigate" in name else 15, n=5, **kwargs) >= 15


def test_observations_stay_in_their_spaces():
    for name in ("snn_arm/reach-binary-v0", "snn_arm/navigate-default-v0", "snn_arm/navigate-maze-v0"):
        envs = gym.make_vec(name, num_envs=8, autoreset_mode="SameStep")
        observations, _ = envs.reset(seed=0)
        envs.action_space.seed(0)
        for _ in range(300 if "navigate" in name else 20):
            observations, *_ = envs.step(envs.action_space.sample())
            assert observations in envs.observation_space
        envs.close()


def test_make_vec_uses_the_batched_env_by_default_and_seeds_like_sync():
    envs = gym.make_vec("snn_arm/reach-binary-v0", num_envs=3)
    assert isinstance(envs.unwrapped, ArmVectorEnv)
    states = envs.reset(seed=[4, 9, 2])[0]["state"]
    assert states.tolist() == [int(suite.load("reach", "binary", task_kwargs={"random": s}).reset()
                                    .observation["state"]) for s in (4, 9, 2)]


@pytest.mark.parametrize("call, message", [
    (lambda: ArmVectorEnv("reach", "binary", 2, render_mode="rgb_array"), "does not render"),
    (lambda: ArmVectorEnv("reach", "binary", 0), "num_envs must be an integer >= 1"),
    (lambda: ArmVectorEnv("reach", "binary", 2, random=3), r"reset\(seed"),
    (lambda: ArmVectorEnv("reach", "binary", 2).reset(seed=[1]), "length must match num_envs=2"),
    (lambda: ArmVectorEnv("reach", "binary", 2).reset(options={"reset_mask": np.array([1, 0])}), "reset_mask"),
    (lambda: ArmVectorEnv("reach", "binary", 2).reset(seed=-1), "seed must be an integer"),
])
def test_bad_vector_env_input_is_refused(call, message):
    with pytest.raises(ValueError, match=message):
        call()


def test_registration_covers_every_task():
    registered = {name for name in gym.registry if name.startswith("snn_arm/")}
    assert registered == set(IDS)
    for name in IDS:
        spec = gym.spec(name)
        assert spec.entry_point == "snn_arm.gym.env:ArmEnv"
        assert spec.vector_entry_point == ("snn_arm.gym.vector:ArmVectorEnv" if name in ARM_IDS
                                           else "snn_arm.gym:sync_vector_env")
    assert len(ARM_IDS) == 7 + 6 and len(IDS) > len(ARM_IDS)  # reach + navigate; dm_control's: SyncVectorEnv


def test_dm_control_tasks_observe_their_populations_and_report_the_raw_floats():
    env = gym.make("snn_arm/cartpole-balance-v0")
    observation, _ = env.reset(seed=3)
    assert set(observation) == set(env.observation_space.spaces) and observation in env.observation_space
    assert all(isinstance(space, gym.spaces.Discrete) for space in env.observation_space.spaces.values())
    observation, reward, terminated, truncated, info = env.step(env.action_space.sample())
    inner = suite.load("cartpole", "balance", task_kwargs={"random": 3})
    inner.reset()
    raw = {key: value for key, value in inner.observation_spec().items() if key not in observation}
    assert set(info["raw"]) == set(raw) == {"position", "velocity"}
    with pytest.raises(ValueError, match="batched physics steps the arm's tasks"):
        ArmVectorEnv("cartpole", "balance", 2)
    assert snn_arm.gym.ArmEnv is ArmEnv
