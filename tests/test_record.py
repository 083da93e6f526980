"""snn_arm.gym.Recorder: an agent's own Gymnasium loop recorded as a run folder that `snn-arm plot` and
`snn-arm leaderboard --runs` read; every recorded number checked against what the loop itself saw."""

import json
import pathlib
import re

import gymnasium as gym
import numpy as np
import pytest

import snn_arm.gym  # noqa: F401 - registers the ids
from snn_arm import cli, suite
from snn_arm.gym import Recorder
from snn_arm.spec import SpecError

DOCS = pathlib.Path(__file__).parent.parent / "docs" / "gymnasium.md"
NAVIGATE = dict(runs=2, episodes=4, eval_every=2, eval_episodes=2, max_steps=10)


def run_file(folder, method, run):
    with np.load(pathlib.Path(folder) / "runs" / method / f"run_{run}.npz") as data:
        return {k: data[k] for k in data}


def env_seed(seed, run, which):
    """The runner's seed rule, written out again: SeedSequence([spec seed, run, 0 env | 1 eval])."""
    return int(np.random.SeedSequence([seed, run, which]).generate_state(1)[0])


INTO_A_WALL = np.tile([1, 0], 10).astype(np.int8)  # navigate/default: this action hits a wall at the 4th decision


def random_agent(out):
    """A random agent on navigate (every other episode it plays INTO_A_WALL): what its loop saw, per run and
    episode."""
    seen = []
    with Recorder(out, "snn_arm/navigate-default-v0", method="random bits", params={"kind": "uniform"},
                  **NAVIGATE) as recorder:
        for run in range(recorder.spec.runs):
            env = recorder.env(run, policy=lambda observation: np.zeros(20, np.int8))
            env.action_space.seed(run)
            episodes = []
            for episode in range(recorder.spec.episodes):
                env.reset()
                total, steps, done = 0.0, 0, False
                while not done:
                    action = INTO_A_WALL if episode % 2 else env.action_space.sample()
                    _, reward, terminated, truncated, info = env.step(action)
                    total, steps, done = total + reward, steps + 1, terminated or truncated
                episodes.append({"return": total, "steps": steps, "reward": reward, "truncated": truncated, **info})
            env.close()
            seen.append(episodes)
    return seen


def test_a_random_agent_is_recorded_as_its_loop_saw_it_and_read_by_plot_and_the_leaderboard(tmp_path, capsys):
    out = tmp_path / "random"
    seen = random_agent(out)
    # The greedy policy (all bits 0) replayed on a fresh env: navigate has no randomness.
    env = gym.make("snn_arm/navigate-default-v0", max_steps=10)
    env.reset(seed=0)
    done = False
    while not done:
        _, _, terminated, truncated, greedy = env.step(np.zeros(20, np.int8))
        done = terminated or truncated
    for run, episodes in enumerate(seen):
        r = run_file(out, "random_bits", run)
        assert r["return"].tolist() == [e["return"] for e in episodes]
        assert r["steps"].tolist() == [e["steps"] for e in episodes]
        assert r["final_distance"].tolist() == [e["distance"] for e in episodes]
        assert r["hit"].tolist() == [e["hit"] for e in episodes]
        assert r["wall_hit"].tolist() == [e["reward"] == -10 for e in episodes] == [False, True] * 2  # its penalty
        assert [e["truncated"] for e in episodes] == [e["steps"] == 10 for e in episodes]
        assert r["eval_episode"].tolist() == [2, 4]
        assert r["eval_distance"].tolist() == [greedy["distance"]] * 2
        assert r["eval_hit_rate"].tolist() == [float(greedy["hit"])] * 2
        assert r["seeds"].tolist()[:2] == [env_seed(0, run, 0), env_seed(0, run, 1)]
        assert "snapshots" not in r
    assert cli.main(["plot", str(out)]) == 0
    assert (out / "figures" / "learning_curves.png").exists()
    assert "random bits: recorded from an external agent, which has no weights" in capsys.readouterr().err
    board = tmp_path / "board.md"
    assert cli.main(["leaderboard", "--sweeps", str(tmp_path / "none"), "--runs", str(out), "--no-reports",
                     "--out", str(board)]) == 0  # this folder alone, not the committed report's beside it
    last = np.mean([episodes[-1]["distance"] for episodes in seen])  # the last 5 % of 4 episodes: the last one
    assert re.search(rf"\| random bits \| spec \| kind uniform \| 2 x 4 \(0\) \| {last:.3f} \[", board.read_text())


class Bandit:
    """A tabular agent: per state, the mean reward of eight fixed actions; epsilon-greedy."""

    def __init__(self, seed):
        self.rng = np.random.default_rng(seed)
        self.actions = np.random.default_rng(99).integers(0, 2, (8, 20), dtype=np.int8)
        self.value, self.count = np.zeros((2, 8)), np.zeros((2, 8))
        self.greedy_calls = []  # (state, action index, episodes learned from)

    def act(self, state):
        return self.rng.integers(8) if self.rng.random() < 0.2 else int(self.value[state].argmax())

    def greedy(self, observation):
        k = int(self.value[observation["state"]].argmax())
        self.greedy_calls.append((int(observation["state"]), k, int(self.count.sum())))
        return self.actions[k]


def distance_table(actions):
    """Reach: the final distance and hit of each (state, action), measured on envs of their own."""
    table = {}
    for seed in range(50):
        env = gym.make("snn_arm/reach-binary-v0")
        observation, _ = env.reset(seed=seed)
        state = int(observation["state"])
        if state not in table:
            table[state] = []
            for action in actions:
                env.reset(seed=seed)
                info = env.step(action)[4]
                table[state].append((info["distance"], info["hit"]))
        if len(table) == 2:
            return table


def test_a_tabular_agent_meets_the_runners_task_states_is_evaluated_after_learning_and_ranks_beside_a_sweep(
        tmp_path):
    out, seed, episodes = tmp_path / "bandit", 3, 20
    agents, states = [], []
    with Recorder(out, "snn_arm/reach-binary-v0", method="bandit", params={"epsilon": 0.2}, runs=2,
                  episodes=episodes, seed=seed, eval_every=5, eval_episodes=3) as recorder:
        for run in range(2):
            agent, rewards, run_states = Bandit(run), [], []
            env = recorder.env(run, policy=agent.greedy)
            for _ in range(episodes):
                observation, _ = env.reset()
                state = int(observation["state"])
                k = agent.act(state)
                _, reward, terminated, _, _ = env.step(agent.actions[k])
                assert terminated  # reach: one decision per episode
                agent.count[state, k] += 1
                agent.value[state, k] += (reward - agent.value[state, k]) / agent.count[state, k]
                rewards.append(reward)
                run_states.append(state)
            env.close()
            agents.append((agent, rewards))
            states.append(run_states)
    table = distance_table(agents[0][0].actions)
    for run, (agent, rewards) in enumerate(agents):
        r = run_file(out, "bandit", run)
        assert r["return"].tolist() == rewards and r["steps"].tolist() == [1] * episodes
        assert np.allclose(r["final_distance"], -np.array(rewards))  # reach's reward is minus the distance
        # The task states of `snn-arm run`'s run `run` with this seed: its env seed's stream.
        task = suite.load("reach", "binary", task_kwargs={"random": env_seed(seed, run, 0)})
        assert states[run] == [int(task.reset().observation["state"]) for _ in range(episodes)]
        # Evaluations after episodes 5, 10, 15, 20, each once the agent had learned from all of them, on the
        # eval seed's states; their numbers are those of the (state, action) pairs the greedy policy chose.
        assert r["eval_episode"].tolist() == [5, 10, 15, 20]
        calls = agent.greedy_calls
        assert [learned for _, _, learned in calls] == [n for n in (5, 10, 15, 20) for _ in range(3)]
        task = suite.load("reach", "binary", task_kwargs={"random": env_seed(seed, run, 1)})
        assert [s for s, _, _ in calls] == [int(task.reset().observation["state"]) for _ in range(12)]
        outcomes = np.array([table[s][k] for s, k, _ in calls], float).reshape(4, 3, 2).mean(axis=1)
        assert np.allclose(r["eval_distance"], outcomes[:, 0]) and np.allclose(r["eval_hit_rate"], outcomes[:, 1])
    # Beside a sweep's rows of the same task, budget, seed and runs: one section, compared run by run.
    per_run = {"final_distance": [5.0, 6.0], "return": [-5.0, -6.0], "hit_rate": [0.0, 0.0],
               "final_greedy_hit_rate": [0.0, 0.0], "first_greedy_hit": [None, None], "wall_time": [1.0, 1.0]}
    configurations = [{"stage": "confirm", "method": "VF global", "learner": "vf_global", "folder": folder,
                       "seed": seed, "runs": 2, "episodes": episodes, "params": {"alpha": alpha}, "setting": {},
                       "status": "done", "mean": 5.5, "per_run": per_run}
                      for folder, alpha in (("confirm/vf/spec", 0.02), ("confirm/vf/alpha_0.1", 0.1))]
    sweep = {"sweep": {"name": "tiny", "metric": "final_distance",
                       "spec": {"domain": "reach", "task": "binary", "task_kwargs": {}}},
             "status": "finished", "configurations": configurations,
             "methods": {"VF global": {"tuned": True, "spec": "confirm/vf/spec", "best": "confirm/vf/alpha_0.1",
                                       "grid_configurations": 2, "best_on_its_selection_seeds": False}}}
    (tmp_path / "sweeps").mkdir()
    (tmp_path / "sweeps" / "tiny.toml").write_text("")
    (tmp_path / "res" / "tiny").mkdir(parents=True)
    (tmp_path / "res" / "tiny" / "sweep.json").write_text(json.dumps(sweep))
    board = tmp_path / "board.md"
    assert cli.main(["leaderboard", "--sweeps", str(tmp_path / "sweeps"), "--results", str(tmp_path / "res"),
                     "--runs", str(out), "--no-reports", "--out", str(board)]) == 0  # only this sweep and run folder
    section = board.read_text().split(f"## reach/binary, {episodes} episodes")[1].split("Made by")[0]
    assert "| VF global | spec |" in section and f"| {out} |" in section and "## " not in section
    assert "VF global minus bandit (tuned), run by run" in section or "bandit minus VF global (tuned)" in section
    assert cli.main(["plot", str(out)]) == 0


def test_the_docs_recorder_example_runs_verbatim(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    example = next(b for b in re.findall(r"```python\n(.*?)```", DOCS.read_text(), re.S) if "Recorder(" in b)
    exec(compile(example, str(DOCS), "exec"), {})
    summary = json.loads((tmp_path / "results" / "bandit" / "results.json").read_text())
    assert summary["spec"]["methods"] == [{"name": "bandit", "learner": "external",
                                           "params": {"epsilon": 0.1, "actions": 8}}]
    for run in range(3):
        r = run_file(tmp_path / "results" / "bandit", "bandit", run)
        assert np.allclose(r["final_distance"], -r["return"]) and len(r["eval_episode"]) == 10
    assert cli.main(["leaderboard", "--runs", "results/bandit", "--out", "results/board.md"]) == 0


def test_run_and_resume_refuse_a_recorded_folder_in_one_line_and_leave_it_untouched(tmp_path, capsys):
    out = tmp_path / "random"
    random_agent(out)
    before = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    toml = tmp_path / "random.toml"
    toml.write_text('domain = "navigate"\ntask = "default"\ntask_kwargs = {max_steps = 10}\nruns = 2\nepisodes = 4\n'
                    'eval_every = 2\neval_episodes = 2\n[[methods]]\nname = "random bits"\nlearner = "external"\n'
                    'kind = "uniform"\n')
    capsys.readouterr()
    refusal = "recorded from an external agent; snn-arm cannot run it"
    for argv in (["run", str(toml), "--out", str(out), "--resume"], ["run", str(toml), "--out", str(tmp_path / "new")],
                 ["run", "tasks/fig5_2_constant.toml", "--out", str(out), "--resume"]):
        assert cli.main(argv) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and refusal in err, err
    assert {p: p.read_bytes() for p in out.rglob("*") if p.is_file()} == before
    assert not (tmp_path / "new").exists()
    weights = out / "runs" / "random_bits" / "run_0.npz"
    assert cli.main(["render", "navigate", "default", "--weights", str(weights), "--out", str(tmp_path / "v.mp4")]) != 0
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "recorded from an external agent, which has no weights to play" in err


def test_bad_use_is_refused_in_one_line(tmp_path):
    with pytest.raises(ValueError, match="env_id: must be one of snn-arm's ids"):
        Recorder(tmp_path / "a", "CartPole-v1")
    with pytest.raises(SpecError, match=r"methods\[0\]\.lr: an external agent's params describe it"):
        Recorder(tmp_path / "a", "snn_arm/reach-constant-v0", params={"lr": {"actor": 0.1}})
    with Recorder(tmp_path / "a", "snn_arm/navigate-default-v0", runs=1, episodes=2, max_steps=5) as recorder:
        with pytest.raises(ValueError, match="policy: must be a callable"):
            recorder.env(0, policy=None)
        with pytest.raises(ValueError, match=r"run: must be an integer in \[0, 0\]"):
            recorder.env(1, policy=print)
        env = recorder.env(0, policy=lambda observation: np.zeros(20, np.int8))
        with pytest.raises(ValueError, match=r"reset\(seed=1\): the recorder seeds the task itself"):
            env.reset(seed=1)
        env.reset()
        env.step(np.zeros(20, np.int8))
        with pytest.raises(ValueError, match="reset\\(\\) during episode 1 of run 0: the recorder records whole"):
            env.reset()
        for episode in range(2):  # the run recorded (the first episode goes on): its folder now holds results
            if episode:
                env.reset()
            done = False
            while not done:
                _, _, terminated, truncated, _ = env.step(np.zeros(20, np.int8))
                done = terminated or truncated
        env.close()
    assert (tmp_path / "a" / "results.json").exists()
    with pytest.raises(ValueError, match="already holds results of another spec"):
        Recorder(tmp_path / "a", "snn_arm/navigate-default-v0", runs=1, episodes=3, max_steps=5)


# The spaces docs/gymnasium.md's table gives, by hand; each id's env constructed.
ARM_KEYS = {"end_effector", "joint_angles"}
SPACES = {"reach-constant": (20, {"state": gym.spaces.Discrete(1)}),
          "reach-binary": (20, {"state": gym.spaces.Discrete(2)}),
          **{f"reach-complex_{rule}": (20, {"state": gym.spaces.MultiBinary((20,))})
             for rule in ("constant", "bit", "or", "xor", "parity")},
          **{f"navigate-{m}": (20, {"state": gym.spaces.Discrete(441)})
             for m in ("default", "maze", "default_sparse", "maze_sparse", "generated", "generated_sparse")},
          **{f"cartpole-{t}": (4, {"position[0]": 14, "position[1]": 8, "position[2]": 16, "velocity[0]": 16,
                                   "velocity[1]": 20}) for t in ("balance", "swingup")},
          "pendulum-swingup": (4, {"orientation[0]": 8, "orientation[1]": 16, "velocity[0]": 20})}


def test_the_docs_spaces_are_the_real_ones_and_make_vec_works_for_dm_control_ids():
    assert {f"snn_arm/{k}-v0" for k in SPACES} == {name for name in gym.registry if name.startswith("snn_arm/")}
    for key, (bits, entries) in SPACES.items():
        env = gym.make(f"snn_arm/{key}-v0")
        assert env.action_space == gym.spaces.MultiBinary(bits)
        space = env.observation_space.spaces
        arm = key.split("-")[0] in ("reach", "navigate")
        assert set(space) == set(entries) | (ARM_KEYS if arm else set())
        for name, expected in entries.items():
            assert space[name] == (gym.spaces.Discrete(expected) if isinstance(expected, int) else expected)
        if arm:
            assert space["end_effector"].shape == (2,) and space["joint_angles"].shape == (10,)
    for name in ("snn_arm/cartpole-balance-v0", "snn_arm/pendulum-swingup-v0"):
        vector = gym.make_vec(name, num_envs=2, vectorization_mode="vector_entry_point", repeat=50)
        sync = gym.make_vec(name, num_envs=2, vectorization_mode="sync", repeat=50)
        a, b = vector.reset(seed=4)[0], sync.reset(seed=4)[0]
        truncated = False
        for action in np.random.default_rng(0).integers(0, 2, (25, 2, 4)).astype(np.int8):
            (a, *rest_a), (b, *rest_b) = vector.step(action), sync.step(action)  # reward, terminated, truncated
            assert all(np.array_equal(a[k], b[k]) for k in a)
            assert all(np.array_equal(x, y) for x, y in zip(rest_a[:3], rest_b[:3]))
            assert not rest_a[1].any()  # dm_control's tasks never terminate: their time limit truncates
            truncated |= rest_a[2].any()
        assert truncated  # 20 decisions of 50 control steps: an episode ended and the arms were reset
