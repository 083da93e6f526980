"""The deep-RL baselines (snn_arm.learners.deep): SB3's PPO and A2C behind the learner contract, their
resuming, sweeps and the BASELINES.md page. They need the extra ``[baselines]`` (Stable-Baselines3 and
PyTorch, which CI installs); without it this module is skipped, saying so (test_baselines.py still runs).
"""

import json
import pathlib

import gymnasium
import numpy as np
import pytest
from runs import arrays, assert_same_arrays, stop_after, tiny

from snn_arm import results, runner, stats
from snn_arm import spec as spec_lib

ROOT = pathlib.Path(__file__).resolve().parents[1]
sb3 = pytest.importorskip("stable_baselines3", reason="the deep-RL baselines need pip install 'snn-arm[baselines]'")
torch = pytest.importorskip("torch")
import snn_arm.gym  # noqa: E402, F401 - registers the Gymnasium ids
from snn_arm.learners import deep  # noqa: E402


class OneHot(gymnasium.ObservationWrapper):
    """The state as the populations' activity, written out independently of the network: a
    Discrete(n) state s is neuron s of n; bit k of a MultiBinary state with value v is neuron 2k + v."""

    def __init__(self, env):
        super().__init__(env)
        state = env.observation_space["state"]
        self.bits = isinstance(state, gymnasium.spaces.MultiBinary)
        n = 2 * int(np.prod(state.n)) if self.bits else int(state.n)
        self.observation_space = gymnasium.spaces.Box(0.0, 1.0, (n,), np.float32)

    def observation(self, observation):
        x = np.zeros(self.observation_space.shape, np.float32)
        state = observation["state"]
        x[2 * np.arange(len(state)) + state if self.bits else state] = 1.0
        return x


class Bits(gymnasium.ActionWrapper):
    """SB3's Bernoulli samples are floats; the arm takes 0/1 integers."""

    def action(self, action):
        return np.asarray(action, np.int8)


PARAMS = {"ppo": dict(n_steps=32, batch_size=16, n_epochs=3), "a2c": dict(n_steps=8)}


@pytest.mark.parametrize("name, domain, task, kwargs", [
    ("ppo", "reach", "complex_bit", {"n_links": 10}),
    ("a2c", "navigate", "default", {"max_steps": 5}),  # many episodes cut off by the time limit
])
def test_a_baseline_learns_as_sb3s_own_learn_loop_does(name, domain, task, kwargs):
    """Driven by act/observe, the learner ends where SB3's ``learn`` on the same task, seed and
    settings ends (its parameters after three updates), so the step-by-step loop is SB3's,
    its bootstrap at a time-limit cut-off included."""
    seed, steps = 3, 3 * PARAMS[name]["n_steps"]
    params = spec_lib.parse_spec(dict(domain=domain, task=task, task_kwargs=kwargs, runs=1, episodes=1,
                                      methods=[{"learner": name, **PARAMS[name]}]), name="t").methods[0].params
    reference = getattr(sb3, name.upper())(
        "MlpPolicy", Bits(OneHot(gymnasium.make(f"snn_arm/{domain}-{task}-v0", **kwargs))), seed=seed, device="cpu",
        policy_kwargs={"net_arch": {"pi": [64, 64], "vf": [64, 64]}},
        **{k: v for k, v in params.items() if k != "net_arch"})
    from stable_baselines3.common.logger import Logger

    reference.set_logger(Logger(folder=None, output_formats=[]))  # SB3's default makes a folder in the temp dir
    reference.learn(total_timesteps=steps)

    env = gymnasium.make(f"snn_arm/{domain}-{task}-v0", **kwargs)
    from snn_arm.learners import make
    from snn_arm.network import Network
    learner = make(name, Network(env.unwrapped._env.observation_spec(), env.unwrapped._env.action_spec()), params,
                   seed=seed)
    observation, _ = env.reset(seed=seed)
    cut_off = 0
    for _ in range(steps):
        observation, reward, terminated, truncated, _ = env.step(learner.act(observation))
        learner.observe(reward, terminated or truncated, observation if truncated and not terminated else None)
        cut_off += truncated and not terminated
        if terminated or truncated:
            observation, _ = env.reset()
    assert cut_off > 0 or domain != "navigate"  # the bootstrap at a cut-off is exercised where it is promised
    learner.act(observation)  # an update due mid-episode is made at the next decision, with its value
    assert learner.updates == 3
    ours, theirs = learner.policy.state_dict(), reference.policy.state_dict()
    assert ours.keys() == theirs.keys()
    for key in ours:  # the same operations in the same order: equal up to float32 rounding at most
        np.testing.assert_allclose(ours[key].numpy(), theirs[key].numpy(), rtol=1e-5, atol=1e-7, err_msg=key)
    fresh = learner.__class__.create(learner.network, params, seed).policy.state_dict()
    assert any(not np.allclose(v.numpy(), fresh[k].numpy()) for k, v in ours.items())  # it did learn


@pytest.mark.parametrize("data, every", [
    (tiny(task="binary", task_kwargs={"n_links": 4}, runs=1, episodes=60, eval_every=7,
          methods=[{"learner": "ppo", "n_steps": 16, "batch_size": 8, "n_epochs": 2}]), 10),  # updates at 16, 32
    (dict(domain="navigate", task="default", task_kwargs={"max_steps": 12}, runs=1, episodes=12, seed=2, eval_every=4,
          methods=[{"learner": "a2c", "n_steps": 7}]), 3),
], ids=["ppo-reach", "a2c-navigate"])
def test_a_baseline_stopped_and_resumed_equals_one_never_stopped(tmp_path, monkeypatch, data, every):
    """Stopped at episode boundaries with a part-filled rollout (and, on navigate, mid-episode
    updates and time-limit cut-offs), resumed from its data-only checkpoint: the same run file
    as an uninterrupted run, bit for bit."""
    spec = spec_lib.parse_spec(data, name="tiny")
    runner.run_spec(spec, tmp_path / "straight", workers=1, progress_bar=False)
    monkeypatch.setattr(runner, "CHECK_SECONDS", -1.0)  # look for a stop request after every episode
    out = tmp_path / "stopped"
    runner.prepare(spec, out, resume=False)
    for _ in range(3):  # after episodes every, 2 every, 3 every
        with pytest.raises(runner.Interrupted):
            runner.run_job(spec, 0, 0, out, should_stop=stop_after(every))
        with np.load(results.run_path(out, spec.methods[0], 0).with_suffix(".ckpt"), allow_pickle=False) as z:
            assert int(z["episode"]) > 0
    assert runner.run_job(spec, 0, 0, out) == "done"
    assert_same_arrays(arrays(tmp_path / "straight", spec), arrays(out, spec))


def test_the_weights_are_the_policys_table_on_a_one_population_state():
    """With one state population, the greedy network policy of ``weights`` is the deterministic
    policy itself, state by state."""
    from snn_arm import suite
    from snn_arm.network import Network

    env = suite.load("navigate", "default")
    network = Network.from_env(env)
    params = spec_lib.parse_spec(dict(domain="navigate", task="default", runs=1, episodes=1,
                                      methods=[{"learner": "ppo"}]), name="t").methods[0].params
    learner = deep.PPO.create(network, params, seed=5)
    with torch.no_grad():  # move it off its symmetric start
        for p in learner.policy.parameters():
            p.add_(torch.randn(p.shape, generator=torch.Generator().manual_seed(1)))
    greedy = learner.greedy(None)
    table = network.policy(learner.weights, np.random.default_rng(0))
    for cell in range(network.n_state):
        observation = {"state": np.array(cell)}
        np.testing.assert_array_equal(greedy(observation), table(observation))


def test_the_baselines_page_compares_families_run_by_run(tmp_path):
    """BASELINES.md's verdict rows, against the run files read independently: per family its method
    with the lowest mean final distance over the last 5 %, deep RL's minus it run by run (signed:
    > 0 is deep RL better), and the verdict the interval gives."""
    from snn_arm.report import baselines

    specs = {name: spec_lib.load_spec(ROOT / "tasks" / f"{name}.toml", runs=3, episodes=120)
             for name in ("baselines_reach_constant", "fig5_2_constant")}
    for name, spec in specs.items():
        runner.run_spec(spec, tmp_path / name, workers=1, progress_bar=False)
    ours = specs["baselines_reach_constant"]
    baselines.figures(tmp_path, [ours])
    page = baselines.write(tmp_path, ROOT / "tasks").read_text()
    rows = json.loads((tmp_path / baselines.VERDICTS).read_text())["claims"]
    assert "Scaled down: baselines_reach_constant 3 x 120 runs x episodes" in page
    assert "baselines_reach_binary" in page.split("not run yet: ")[1].split("\n")[0]
    assert "![versus_snn](baselines_reach_constant/figures/versus_snn.png)" in page
    assert all(f"{r['verdict']}: {r['evidence']}" in page for r in rows)
    seconds = json.loads((tmp_path / ours.name / "results.json").read_text())["cpu_time_of_runs"]  # a rerun's cost
    assert f"beside `fig5_2_constant`; its runs took {seconds / 60:.2g} core-minutes\n" in page
    # the unit by hand, and an older summary without the field: no cost said
    assert (baselines._run_time(1187.0), baselines._run_time(25985.0)) == ("20 core-minutes", "7.2 core-hours")
    summary = tmp_path / ours.name / "results.json"
    kept = {k: v for k, v in json.loads(summary.read_text()).items() if k != "cpu_time_of_runs"}
    summary.write_text(json.dumps(kept))
    assert "its runs took" not in baselines.write(tmp_path, ROOT / "tasks").read_text()

    def last5(spec, m):  # per run: mean final distance over the last 5 % of episodes, from the run files
        n = results.last5_episodes(spec)
        return np.array([r["final_distance"][-n:].mean() for r in results.load_runs(tmp_path / spec.name, spec, m)])

    def best(spec, learners):
        return min((last5(spec, m) for m in spec.methods if m.learner in learners), key=np.mean)

    deep = best(ours, ("ppo", "a2c"))
    for family, learners in (("SNN rules", ("reinforce", "vf_local", "vf_global")), ("black box", ("cma_es",))):
        (row,) = [r for r in rows if r["claim"] == f"{ours.name}: deep RL against the {family}"]
        d = stats.bootstrap_ci(best(specs["fig5_2_constant"], learners) - deep)  # lower distance is better
        verdict = "deep RL ahead" if d[1] > 0 else f"{family} ahead" if d[2] < 0 else "level"
        assert row["verdict"] == f"**{verdict}**"
        assert stats.fmt_ci(*d) in row["evidence"]
    assert [r["claim"] for r in rows if r["spec"] is None] == ["Tasks deep RL solves that no SNN rule does",
                                                               "Tasks an SNN rule solves that deep RL does not"]


def test_every_baselines_spec_has_a_sweep_holding_its_own_settings():
    from snn_arm import sweep
    from snn_arm.report import baselines

    for name in baselines.BESIDE:
        s = sweep.load_sweep(ROOT / "tasks" / "sweeps" / "baselines" / f"{name.removeprefix('baselines_')}.toml")
        assert s.base.name == name and s.confirm is not None and s.confirm["seed"] != s.base.seed
        assert {m.learner: {p for p, _ in s.fields[m.name]} for m in s.base.methods} == {
            "ppo": {"learning_rate", "n_steps"}, "a2c": {"learning_rate", "n_steps"}}
        for m in s.base.methods:
            for (path, values), (_, own) in zip(s.fields[m.name], sweep.spec_setting(s, m)):
                assert own in values, (name, m.name, path)


def test_a_reproduction_with_the_baselines_judges_the_report_it_has_just_written(tmp_path):
    """reproduce(parts=delayed, baselines) on a fresh folder: BASELINES.md names the pendulum target the
    report's methods miss with the report's own evidence (its verdicts.json of this invocation, not an
    earlier one)."""
    from snn_arm import report

    tasks = tmp_path / "tasks"
    tasks.mkdir()
    for name in ("beyond_pendulum", "baselines_pendulum_swingup"):
        text = (ROOT / "tasks" / f"{name}.toml").read_text().replace("\nepisodes = ", "\nepisodes = 2\n# was ")
        (tasks / f"{name}.toml").write_text(text)
    # An earlier invocation's verdicts, which the page must not read.
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "verdicts.json").write_text(json.dumps({"delayed": {"label": "an earlier run", "claims": [
        {"spec": "beyond_pendulum", "claim": "Target", "target": "Target", "verdict": "**missed**",
         "evidence": "evidence of an earlier invocation"}]}}))
    path = report.reproduce(tmp_path / "out", tasks_dir=tasks, parts=("delayed", "baselines"), runs=1, workers=1,
                            progress_bar=False)
    assert path.name == "REPORT.md"
    (missed,) = [c for c in json.loads((tmp_path / "out" / "verdicts.json").read_text())["delayed"]["claims"]
                 if c["spec"] == "beyond_pendulum"]
    assert missed["verdict"] == "**missed**"
    page = (tmp_path / "out" / "BASELINES.md").read_text()
    assert f"- beyond_pendulum: {missed['target']} (missed by the report's methods: {missed['evidence']})" in page
    assert "an earlier invocation" not in page and missed["evidence"] != "evidence of an earlier invocation"
