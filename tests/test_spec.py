import json
import pathlib

import pytest
from runs import tiny

from snn_arm import cli
from snn_arm import spec as spec_lib
from snn_arm.suite import common

ROOT = pathlib.Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("changes, message", [
    ({"task": "far"}, "task: unknown task reach/far; valid tasks: reach/constant"),
    ({"methods": [{"learner": "sarsa"}]}, r"methods\[0\].learner: unknown learner 'sarsa'; valid learners"),
    ({"methods": [{"learner": "vf_local", "alpha": -0.1}]}, r"methods\[0\].alpha: must be >= 0, got -0.1"),
    ({"methods": [{"learner": "vf_local", "beta": 0}]}, r"methods\[0\].beta: must be > 0, got 0"),
    ({"methods": [{"learner": "vf_local", "epsilon": 1.5}]}, r"methods\[0\].epsilon: must be <= 1, got 1.5"),
    ({"methods": [{"learner": "vf_local", "epsilon": -0.5}]}, r"methods\[0\].epsilon: must be >= 0"),
    ({"methods": [{"learner": "reinforce", "epsilon": 0.1}]},
     r"methods\[0\].epsilon: reinforce does not use epsilon; it takes alpha, beta"),
    ({"methods": [{"learner": "vf_local", "sigma0": 0.9}]}, r"methods\[0\].sigma0: vf_local does not use sigma0"),
    ({"runs": 0}, "runs: must be >= 1, got 0"),
    ({"episodes": 2.5}, "episodes: must be an integer"),
    ({"task_kwargs": {"n_links": 0}}, "task_kwargs.n_links must be an integer from 1 to 100"),
    ({"task_kwargs": {"wind": 1}}, "task_kwargs: unknown task_kwargs key 'wind'"),
    ({"episode": 10}, "unknown field 'episode'"),
    ({"methods": []}, "methods: must be a non-empty list"),
    ({"methods": [{"learner": "vf_global", "name": "!!"}]}, r"methods\[0\].name: must be a string with a letter"),
    ({"methods": [{"learner": "cma_es", "options": {"popsize": "x"}}]},
     r"methods\[0\].options.popsize: must be an integer, got 'x'"),
    ({"methods": [{"learner": "cma_es", "options": {"popsize": 50_000_000}}]},
     r"methods\[0\].options.popsize: must be <= 10000"),
    ({"methods": [{"learner": "cma_es", "options": {"seed": "1+1"}}]},
     r"methods\[0\].options.seed: not an option a spec may set; allowed: popsize, CMA_diagonal"),
    ({"methods": [{"learner": "cma_es", "options": {"CMA_diagonal": 1}}]},
     r"methods\[0\].options.CMA_diagonal: must be true or false, got 1"),
    ({"methods": [{"learner": "cma_es", "options": 3}]}, r"methods\[0\].options: must be a table of pycma options"),
    ({"methods": [3]}, r"methods\[0\]: must be a table"),
    ({"task_kwargs": {"link_length": 1e-9}}, "task_kwargs.link_length must be a number from 0.01 to 100"),
    ({"task_kwargs": {"n_links": 500}}, "task_kwargs.n_links must be an integer from 1 to 100, got 500"),
    ({"task": "complex_xor", "task_kwargs": {"n_state_bits": "3"}}, "task_kwargs.n_state_bits must be an integer"),
    ({"domain": "navigate", "task": "default", "task_kwargs": {"grid": 5}},
     "task_kwargs.grid: must be a string \\(an ASCII map\\), got int"),
    ({"domain": "navigate", "task": "default", "task_kwargs": {"max_steps": True}},
     "task_kwargs.max_steps: must be an integer, got True"),
    ({"domain": "navigate", "task": "default", "task_kwargs": {"collision": 3}},
     "task_kwargs.collision must be one of"),
    ({"domain": "navigate", "task": "default", "task_kwargs": {"grid": "B" + "." * 9 + "T\n"}},
     "task_kwargs.grid: the end effector starts on the target"),
    ({"task_kwargs": {"random": 3}}, "task_kwargs: must be a table without 'random'"),
])
def test_bad_specs_fail_before_any_work(tmp_path, changes, message):
    with pytest.raises(spec_lib.SpecError, match=message):
        spec_lib.parse_spec(tiny(**changes))


def test_cli_run_with_overrides(tmp_path, capsys):
    spec_file = tmp_path / "s.toml"
    spec_file.write_text('domain = "reach"\ntask = "binary"\nruns = 5\nepisodes = 999\n[task_kwargs]\nn_links = 2\n'
                         '[[methods]]\nlearner = "vf_local"\n')
    out = tmp_path / "out"
    assert cli.main(["run", str(spec_file), "--out", str(out), "--runs", "1", "--episodes", "30",
                     "--seed", "4", "--workers", "1"]) == 0
    printed = capsys.readouterr().out
    assert str(out / "results.json") in printed and "vf_local" in printed
    stored = json.loads((out / "spec.json").read_text())
    assert (stored["runs"], stored["episodes"], stored["seed"]) == (1, 30, 4)
    with pytest.raises(SystemExit) as exit_:
        cli.main(["run", str(spec_file), "--runs", "0"])
    assert exit_.value.code == 2 and "argument --runs: must be a positive int, got '0'" in capsys.readouterr().err
    spec_file.write_text(spec_file.read_text().replace("runs = 5", "runs = -5"))
    assert cli.main(["run", str(spec_file), "--out", str(tmp_path / "o2")]) == 2
    assert "runs: must be >= 1, got -5" in capsys.readouterr().err and not (tmp_path / "o2").exists()


def test_methods_take_only_their_own_hyperparameters_and_are_stored_resolved():
    with pytest.raises(spec_lib.SpecError, match=r"methods\[0\].alpha: cma_es does not use alpha; it takes beta"):
        spec_lib.parse_spec(tiny(methods=[{"learner": "cma_es", "alpha": 0.1}]))
    with pytest.raises(spec_lib.SpecError, match=r"methods\[0\].sigma0: vf_global does not use sigma0"):
        spec_lib.parse_spec(tiny(methods=[{"learner": "vf_global", "sigma0": 2.0}]))
    spec = spec_lib.parse_spec(tiny(methods=[{"learner": "cma_es"}, {"learner": "vf_local", "epsilon": 0.1}]))
    assert spec.methods[0].params == {"beta": 1.0, "sigma0": 1.0}
    assert spec.methods[1].params == {"alpha": 0.02, "epsilon": 0.1}


# The thesis's chapter 5 (tables 5.1, 5.2, sections 5.1-5.2): task, per method (learner, alpha, beta or
# epsilon), episodes.
THESIS = {
    "fig5_2_constant": ("constant", [("cma_es", None, 1.0), ("reinforce", 0.005, 1.0), ("vf_local", 0.02, 1.5),
                                     ("vf_global", 0.02, 2.5)], 25000),
    "fig5_2_binary": ("binary", [("cma_es", None, 1.0), ("reinforce", 0.005, 1.0), ("vf_local", 0.02, 1.5),
                                 ("vf_global", 0.02, 2.5)], 50000),
    "fig5_3_epsilon_greedy": ("constant", [("vf_local", 0.02, 1.5), ("vf_global", 0.02, 2.5),
                                           ("vf_local", 0.001, "eps 0.03"), ("vf_global", 0.001, "eps 0.03")], 25000),
    "fig5_4_complex_constant": ("complex_constant", [("vf_global", 0.002, 2.5)], 50000),
    "fig5_5_complex_bit": ("complex_bit", [("vf_global", 0.002, 2.5)], 50000),
    "fig5_6_complex_or": ("complex_or", [("vf_global", 0.002, 2.5)], 50000),
    "fig5_7_complex_xor": ("complex_xor", [("vf_global", 0.002, 2.5)], 50000),
    "fig5_12_navigate": ("default", [("vf_global", 0.001, 50.0)], 1000),
}


@pytest.mark.parametrize("name", sorted(THESIS))
def test_thesis_specs_match_the_thesis(name):
    spec = spec_lib.load_spec(ROOT / "tasks" / f"{name}.toml")
    task, methods, episodes = THESIS[name]
    assert (spec.task, spec.episodes, spec.runs, spec.seed) == (task, episodes, 10, 0)
    got = [(m.learner, m.params.get("alpha"),
            f"eps {m.params['epsilon']}" if "epsilon" in m.params else m.params["beta"]) for m in spec.methods]
    assert got == methods
    assert sorted(p.stem for p in (ROOT / "tasks").glob("fig*.toml")) == sorted(THESIS)


@pytest.mark.parametrize("kwargs, message", [
    ({"n_sub_steps": 0}, "environment_kwargs.n_sub_steps: must be >= 1, got 0"),
    ({"time_limit": 0.0}, "environment_kwargs.time_limit: must be > 0, got 0.0"),
    ({"time_limit": -1}, "environment_kwargs.time_limit: must be > 0"),
    ({"flat_observation": "yes"}, "environment_kwargs.flat_observation: must be true or false"),
    ({"physics": 1}, "unknown environment_kwargs key 'physics'"),
])
def test_bad_environment_kwargs_name_the_field(kwargs, message):
    from snn_arm import suite

    with pytest.raises(ValueError, match=message):
        suite.load("reach", "constant", environment_kwargs=kwargs)


@pytest.mark.parametrize("random", ["x", -1, 2.5, True])
def test_bad_random_names_the_field(random):
    with pytest.raises(ValueError, match="random: must be"):
        common.check_random(random)


def test_a_spec_checked_again_is_built_again_when_its_learner_is_another_class(monkeypatch):
    """The task and learners a spec names are built once per distinct build (a leaderboard reads every
    folder's spec, a report each spec several times); a learner name given to another class since, a
    plug-in's new version say, is built again and its refusal named."""
    from snn_arm import learners

    spec_lib.parse_spec(tiny(), name="tiny")

    class Refusing(learners.learner_class("vf_global")):
        @classmethod
        def create(cls, network, params, seed=None):
            raise ValueError("alpha: refused by the new version")

    monkeypatch.setitem(learners.REGISTRY, "vf_global", Refusing)
    with pytest.raises(spec_lib.SpecError, match=r"methods\[0\]: alpha: refused by the new version"):
        spec_lib.parse_spec(tiny(), name="tiny")
