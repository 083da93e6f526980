"""Bad contents of specs, stored specs, sweep files and sweep summaries: each refused in one line that
names the file or field, what is wrong and what is allowed, before any work (no hang, no MemoryError)."""

import json
import math
import tracemalloc

import gymnasium as gym
import numpy as np
import pytest
from runs import tiny

import snn_arm.gym  # noqa: F401 - registers the ids
from snn_arm import cli, leaderboard, stats, suite, sweep
from snn_arm import spec as spec_lib
from snn_arm.suite import control


def cartpole(**task_kwargs):
    return tiny(domain="cartpole", task="balance", task_kwargs=task_kwargs,
                methods=[{"name": "VF global", "learner": "vf_global"}])


def edges(**velocity):
    e = {k: [list(d) for d in v] for k, v in control.EDGES["cartpole"].items()}
    e["velocity"] = [velocity.get("v0", e["velocity"][0]), e["velocity"][1]]
    return e


def one(learner="vf_global", **params):
    return [{"name": "M", "learner": learner, **params}]


@pytest.mark.parametrize("data, words", [
    # too large for this machine: refused from an estimate, before anything is built or played
    (tiny(methods=one(hidden=10**9)), ["methods[0].hidden:", "GiB", "allowed: at most", "hidden populations"]),
    (tiny(methods=one(hidden=30_000)), ["methods[0].hidden:", "GiB", "allowed: at most"]),
    (tiny(task="complex_bit", task_kwargs={"n_state_bits": 10**8}, methods=one()), ["200000000 state", "GiB",
                                                                                     "fewer state or action bits"]),
    (cartpole(n_bits=10**6), ["task_kwargs.n_bits", "integer >= 1 and <= 200", "1000000"]),
    (tiny(eval_episodes=10**9), ["eval_episodes:", "would play", "allowed: fewer eval_episodes"]),
    (tiny(episodes=10**12), ["episodes:", "would play", "allowed: fewer episodes"]),
    # accepted nonsense
    (cartpole(repeat=10**9), ["task_kwargs.repeat", "integer >= 1 and <= 1000"]),
    (tiny(methods=one("cma_es", sigma0=1e300)), ["methods[0].sigma0", "<= 1000000"]),
    (tiny(methods=one("vf_global_explore", theta0=1e308)), ["methods[0].theta0", "<= 1000000"]),
    (tiny(methods=one("vf_global_explore", theta0=-1e308)), ["methods[0].theta0", ">= -1000000"]),
    (tiny(methods=one("vf_global_explore", beta_start=1.0, beta_ramp=[10, 41])),
     ["methods[0].beta_ramp[1]", "within the run's 40 episodes", "41"]),
    (cartpole(edges=edges(v0=[[1.0, 2.0], [3.0, 4.0]])), ["edges.velocity[0]", "list of increasing finite numbers"]),
    (cartpole(edges=edges(v0=[[1.0], [2.0, 3.0]])), ["edges.velocity[0]", "list of increasing finite numbers"]),
    (cartpole(edges=edges(v0=["ab"])), ["edges.velocity[0]", "list of increasing finite numbers", "'ab'"]),
    # names are plain text: never markup, never a second line
    (tiny(methods=one(name="<img src=x onerror=alert(1)>")), ["methods[0].name", "letter or digit first"]),
    (tiny(methods=one(name="VF\n```\nrm -rf ~")), ["methods[0].name", "letter or digit first"]),
])
def test_a_bad_spec_is_refused_in_one_line_naming_the_field(data, words):
    with pytest.raises(spec_lib.SpecError) as error:
        spec_lib.parse_spec(data)
    message = str(error.value)
    assert "\n" not in message and all(w in message for w in words), message


@pytest.mark.parametrize("change, words", [
    ({"episodes": "20"}, ["episodes: must be an integer, got '20'"]),
    ({"eval_every": 0}, ["eval_every: must be >= 1, got 0"]),
    ({"episodes": 10**12}, ["episodes:", "would play"]),
    ({"methods": [{"name": "M", "learner": "vf_global", "params": {"hidden": 10**9}}]}, ["methods[0].hidden:", "GiB"]),
    ({"methods": "x"}, ["methods are tables of name, learner, params"]),
])
def test_a_run_folder_s_stored_spec_goes_through_the_spec_checks(tmp_path, capsys, change, words):
    """`snn-arm plot` reads spec.json before anything else: one line naming the file and the field."""
    stored = {**spec_lib.parse_spec(tiny()).to_dict(), **change}
    (tmp_path / "spec.json").write_text(json.dumps(stored))
    assert cli.main(["plot", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and str(tmp_path / "spec.json") in err, err
    assert all(w in err for w in words), err


def test_kwargs_that_are_not_a_table_and_files_that_are_not_utf8_are_named(tmp_path):
    with pytest.raises(ValueError, match=r"task_kwargs: must be a dict of keyword arguments \(or None\), got \[1\]"):
        suite.load("reach", "constant", task_kwargs=[1])
    (tmp_path / "s.toml").write_bytes(b'title = "\xff"\n')
    with pytest.raises(spec_lib.SpecError, match=r"s.toml: not valid TOML \(UTF-8 text\)"):
        spec_lib.load_spec(tmp_path / "s.toml")
    with pytest.raises(sweep.SweepError, match=r"s.toml: not valid TOML \(UTF-8 text\)"):
        sweep.load_sweep(tmp_path / "s.toml")


SPEC = 'domain = "reach"\ntask = "constant"\nruns = 2\nepisodes = 40\n[task_kwargs]\nn_links = 2\n' \
       '[[methods]]\nname = "VF global"\nlearner = "vf_global"\n'


@pytest.mark.parametrize("text, words", [
    # 160 000 settings: counted from the grid's lengths, never expanded
    ('[grid]\n"VF global.alpha" = [%s]\n"VF global.beta" = [%s]' % (", ".join(f"{0.001 * k:.3f}" for k in
                                                                            range(1, 401)),
                                                                   ", ".join(f"{0.1 * k:.1f}" for k in range(1, 401))),
     ["grid: 160000 configurations, more than max_configurations = 100"]),
    ('[search]\nsamples = 1000000000\n[grid]\n"VF global.alpha" = {uniform = [0.0, 0.1]}',
     ["grid: 1000000000 draws", "more than max_configurations = 100"]),
])
def test_a_sweep_too_large_is_refused_before_its_settings_are_made(tmp_path, text, words):
    (tmp_path / "tiny.toml").write_text(SPEC)
    (tmp_path / "s.toml").write_text('spec = "tiny.toml"\n' + text)
    with pytest.raises(sweep.SweepError) as error:
        sweep.load_sweep(tmp_path / "s.toml")
    assert all(w in str(error.value) for w in words), error.value


def test_a_sweep_s_name_is_plain_text(tmp_path):
    (tmp_path / "tiny.toml").write_text(SPEC)
    path = tmp_path / "a\nsnn-arm rm.toml"
    path.write_text('spec = "tiny.toml"\n')
    with pytest.raises(sweep.SweepError, match="a sweep's name .* must be letters, digits"):
        sweep.load_sweep(path)


def entry(folder="grid/vf_global/spec", method="VF global", runs=2, **changes):
    per_run = {"final_distance": [1.0] * runs, "return": [-1.0] * runs, "hit_rate": [0.0] * runs,
               "final_greedy_hit_rate": [0.0] * runs, "first_greedy_hit": [None] * runs, "wall_time": [1.0] * runs}
    return {"stage": "grid", "method": method, "learner": "vf_global", "params": {"alpha": 0.02}, "setting": {},
            "folder": folder, "seed": 1, "runs": runs, "episodes": 40, "status": "done", "mean": 1.0,
            "per_run": per_run, **changes}


def summary(**changes):
    return {"sweep": {"name": "s", "metric": "final_distance", "configurations": ["grid/vf_global/spec"],
                      "spec": {"domain": "reach", "task": "constant", "task_kwargs": {}}},
            "status": "finished", "configurations": [entry()],
            "methods": {"VF global": {"tuned": False, "spec": "grid/vf_global/spec", "best": None}}, **changes}


def nan_run():
    e = entry()
    e["per_run"]["final_distance"][1] = math.nan
    return e


@pytest.mark.parametrize("data, words", [
    ([1, 2], ["the file: must be a table"]),
    ({"status": "finished"}, ["sweep: must be present"]),
    (summary(methods={"VF global": {"spec": "grid/vf_global/spec", "best": "grid/x/y"}}),
     ["methods.VF global.best: must be null or a folder of configurations, got 'grid/x/y'"]),
    (summary(configurations=[entry(mean="1.0")]), ["configurations[0].mean[0]: must be a finite number, got '1.0'"]),
    (summary(configurations=[nan_run()]), ["configurations[0].per_run.final_distance[1]: must be a finite number, "
                                           "got nan"]),
    (summary(configurations=[{**entry(), "runs": 3}]),
     ["configurations[0].per_run.final_distance: must be a list of 3"]),
    (summary(configurations=[entry(method="<script>x</script>")]), ["configurations[0].method: must be a method name"]),
    ({**summary(), "sweep": {**summary()["sweep"], "name": "s\nrm -rf ~"}},
     ["sweep.name: must be a name of letters, digits"]),
])
def test_a_malformed_sweep_summary_is_named_with_its_field(tmp_path, capsys, data, words):
    (tmp_path / "sweeps").mkdir()
    (tmp_path / "sweeps" / "s.toml").write_text("")
    (tmp_path / "res" / "s").mkdir(parents=True)
    path = tmp_path / "res" / "s" / "sweep.json"
    path.write_text(json.dumps(data))
    out = tmp_path / "lb.md"
    assert cli.main(["leaderboard", "--sweeps", str(tmp_path / "sweeps"), "--results", str(tmp_path / "res"),
                     "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and str(path) in err and all(w in err for w in words), err
    assert not out.exists()


def test_resume_on_a_malformed_summary_names_it_instead_of_a_traceback(tmp_path):
    (tmp_path / "tiny.toml").write_text(SPEC)
    (tmp_path / "s.toml").write_text('spec = "tiny.toml"\n')
    definition = sweep.load_sweep(tmp_path / "s.toml")
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "sweep.json").write_text(json.dumps({"sweep": [], "status": "running"}))
    with pytest.raises(ValueError, match=r"out/sweep.json: sweep: must be a table, got \[\]"):
        sweep.Ledger(definition, tmp_path / "out")


def test_leaderboard_cells_are_text_not_markup():
    assert leaderboard.cell("a | <b>x</b> & `y`\nz") == r"a \| &lt;b&gt;x&lt;/b&gt; &amp; \`y\` z"


def test_the_bootstrap_of_many_runs_stays_small_and_draws_as_one_call():
    values = np.random.default_rng(1).normal(size=20_000)
    tracemalloc.start()
    mean, low, high = stats.bootstrap_ci(values)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert peak < 200 * 2**20, f"{peak / 2**20:.0f} MiB"
    x = values[:30]  # the same interval as resampling in one call (the committed leaderboard's numbers)
    means = x[np.random.default_rng(0).integers(0, 30, (stats.RESAMPLES, 30))].mean(axis=1)
    tail = (1 - 0.95) / 2
    assert stats.bootstrap_ci(x)[1:] == tuple(np.quantile(means, [tail, 1 - tail]))


def test_gym_refuses_a_boolean_env_count_and_complex_actions():
    with pytest.raises(ValueError, match="num_envs must be an integer >= 1, got True"):
        gym.make_vec("snn_arm/reach-constant-v0", num_envs=True, vectorization_mode="vector_entry_point", n_links=2)
    env = gym.make("snn_arm/reach-constant-v0", n_links=2)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"action entries must be 0 or 1, got .*complex128; real numbers only"):
        env.step(np.array([1, 0, 1, 0]) + 0j)
    pole = gym.make("snn_arm/cartpole-balance-v0")
    pole.reset(seed=0)
    with pytest.raises(ValueError, match=r"action must be 4 bits \(0 or 1\), got \[\(1\+0j\)"):
        pole.step(np.array([1, 0, 1, 0]) + 0j)
    envs = gym.make_vec("snn_arm/reach-constant-v0", num_envs=2, vectorization_mode="vector_entry_point", n_links=2)
    envs.reset(seed=0)
    with pytest.raises(ValueError, match=r"actions must be 0 or 1, got .*real numbers only"):
        envs.step(np.ones((2, 4)) + 0j)
    envs.close()
