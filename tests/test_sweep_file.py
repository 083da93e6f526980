"""Sweep files: configurations, folder names and every refusal, before any work (no Ray needed)."""

import pathlib
import re
import sys

import pytest

from snn_arm import cli, suite, sweep
from snn_arm import spec as spec_lib

ROOT = pathlib.Path(__file__).resolve().parents[1]

SPEC = """domain = "reach"
task = "constant"
runs = 2
episodes = 300
seed = 1
[task_kwargs]
n_links = 3
[[methods]]
name = "VF global"
learner = "vf_global"
alpha = 0.02
beta = 2.5
[[methods]]
name = "CMA-ES"
learner = "cma_es"
[[methods]]
name = "REINFORCE"
learner = "reinforce"
"""


def write(tmp_path, text, spec=SPEC, name="s.toml"):
    (tmp_path / "tiny.toml").write_text(spec)
    path = tmp_path / name
    path.write_text(text)
    return path


def test_each_method_s_fields_are_crossed_with_each_other_not_with_another_method_s(tmp_path):
    path = write(tmp_path, 'spec = "tiny.toml"\nruns = 4\nepisodes = 200\nseed = 7\n[grid]\n'
                           '"VF global.alpha" = [0.01, 0.04, 0.08]\n"VF global.beta" = [1.5, 4.0]\n'
                           '"CMA-ES.options.popsize" = [6, 12]\n"CMA-ES.sigma0" = [0.5]\n')
    s = sweep.load_sweep(path)
    got = [(c.method.name, c.folder) for c in s.configurations]
    expected = [("VF global", f"grid/vf_global/alpha_{a}-beta_{b}") for a in (0.01, 0.04, 0.08) for b in (1.5, 4.0)]
    expected += [("CMA-ES", "grid/cma_es/options.popsize_6-sigma0_0.5"),
                 ("CMA-ES", "grid/cma_es/options.popsize_12-sigma0_0.5"),
                 ("REINFORCE", "grid/reinforce/spec")]  # not swept, no [confirm]: the spec's setting
    assert got == expected
    base = spec_lib.load_spec(tmp_path / "tiny.toml")
    for c in s.configurations:
        assert (c.spec.runs, c.spec.episodes, c.spec.seed, c.spec.eval_every) == (4, 200, 7, 2)
        assert (c.spec.domain, c.spec.task, c.spec.task_kwargs) == (base.domain, base.task, base.task_kwargs)
        assert len(c.spec.methods) == 1
    vf = s.configurations[3].method  # alpha 0.04, beta 4.0; the name kept: the same seeds as the spec's method
    assert (vf.name, vf.learner, vf.params) == ("VF global", "vf_global", {"alpha": 0.04, "beta": 4.0})
    cma = s.configurations[7].method
    assert cma.params == {"beta": 1.0, "sigma0": 0.5, "options": {"popsize": 12}}
    assert s.configurations[8].method.params == base.methods[2].params


def test_with_confirm_an_unswept_method_waits_for_the_confirmation_stage(tmp_path):
    s = sweep.load_sweep(write(tmp_path, 'spec = "tiny.toml"\nmethods = ["VF global", "REINFORCE"]\n'
                                         '[grid]\n"VF global.alpha" = [0.01]\n[confirm]\nseed = 5\n'))
    assert [c.folder for c in s.configurations] == ["grid/vf_global/alpha_0.01"]
    assert s.confirm == {"seed": 5, "runs": 2}
    assert [m.name for m in s.base.methods] == ["VF global", "REINFORCE"]


def test_random_search_draws_the_same_settings_every_time_within_the_ranges(tmp_path):
    text = ('spec = "tiny.toml"\nmethods = ["VF global"]\n[search]\nsamples = 6\nseed = 3\n[grid]\n'
            '"VF global.alpha" = {log_uniform = [0.001, 0.1]}\n"VF global.beta" = [1.5, 2.5]\n')
    first = sweep.load_sweep(write(tmp_path, text))
    again = sweep.load_sweep(write(tmp_path, text))
    assert [c.setting for c in first.configurations] == [c.setting for c in again.configurations]
    assert 1 <= len(first.configurations) <= 6
    alphas = [dict(c.setting)["alpha"] for c in first.configurations]
    assert all(0.001 <= a <= 0.1 for a in alphas) and len(set(alphas)) == len(alphas)
    assert all(float(f"{a:.3g}") == a for a in alphas)
    assert {dict(c.setting)["beta"] for c in first.configurations} <= {1.5, 2.5}
    other = sweep.load_sweep(write(tmp_path, text.replace("seed = 3", "seed = 4")))
    assert [c.setting for c in other.configurations] != [c.setting for c in first.configurations]


@pytest.mark.parametrize("text, message", [
    ('spec = "nowhere.toml"', "spec: no spec file .*nowhere.toml .the path is relative to the sweep file"),
    ('runs = 3', "spec: missing"),
    ('spec = "tiny.toml"\nrunz = 3', "runz: unknown field; valid fields: spec, runs"),
    ('spec = "tiny.toml"\nruns = 0', "runs: must be >= 1, got 0"),
    ('spec = "tiny.toml"\n[grid]\n"VF globl.alpha" = [0.1]',
     r'grid."VF globl.alpha": not "method name.field" with a method of the sweep \(VF global, CMA-ES, REINFORCE\)'),
    ('spec = "tiny.toml"\n[grid]\n"VF global.kappa" = [0.1]', 'grid."VF global.kappa": .*does not use kappa; it takes'),
    ('spec = "tiny.toml"\n[grid]\n"CMA-ES.options.popsiz" = [4]', 'grid."CMA-ES.options.popsiz": .*popsiz: not an '
                                                                  'option a spec may set'),
    ('spec = "tiny.toml"\n[grid]\n"VF global.alpha" = []', 'grid."VF global.alpha": an empty list of values'),
    ('spec = "tiny.toml"\n[grid]\n"VF global.alpha" = [0.1, -1.0]', 'grid."VF global.alpha": alpha: must be >= 0, '
                                                                   'got -1.0'),
    ('spec = "tiny.toml"\n[grid]\n"VF global.alpha" = [0.1, 0.1]', 'grid."VF global.alpha": 0.1 is listed twice'),
    ('spec = "tiny.toml"\n[grid]\n"VF global.alpha" = 0.1', 'grid."VF global.alpha": must be a list of values'),
    ('spec = "tiny.toml"\n[grid]\n"VF global.alpha" = {log_uniform = [0.001, 0.1]}', "needs a .search. table"),
    ('spec = "tiny.toml"\n[grid]\n"CMA-ES.epsilon" = [0.1]', 'grid."CMA-ES.epsilon": .*cma_es does not use epsilon'),
    ('spec = "tiny.toml"\n[grid]\n"VF global.epsilon" = [0.1]', r'grid."VF global.epsilon": give beta \(softmax\) or '
                                                                  'epsilon'),
    ('spec = "tiny.toml"\nmethods = ["VF local"]', "methods: no method 'VF local' in"),
    ('spec = "tiny.toml"\nmetric = "distance"', "metric: must be one of final_distance, return"),
    ('spec = "tiny.toml"\n[grid]\n"VF global.alpha" = [0.1]\n[confirm]\nseed = 1',
     r"confirm.seed: must differ from the sweep's seed \(1\)"),
    ('spec = "tiny.toml"\n[confirm]\nseed = 2', "confirm: the grid tunes no method"),
    # 3 x 2 for VF global, CMA-ES and REINFORCE at their spec's setting:
    ('spec = "tiny.toml"\nmax_configurations = 5\n[grid]\n"VF global.alpha" = [0.1, 0.2, 0.3]\n'
     '"VF global.beta" = [1.0, 2.0]', "grid: 8 configurations, more than max_configurations = 5"),
])
def test_a_bad_sweep_file_is_refused_naming_the_field_before_any_work(tmp_path, capsys, text, message):
    path = write(tmp_path, text)
    out = tmp_path / "out"
    assert cli.main(["sweep", str(path), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("snn-arm sweep: error: ")

    assert re.search(message, err), err
    assert not out.exists()


def test_the_default_limit_counts_configurations_over_every_method(tmp_path):
    values = ", ".join(str(0.001 * k) for k in range(1, 11))
    text = f'spec = "tiny.toml"\n[grid]\n"VF global.alpha" = [{values}]\n"VF global.beta" = [{values}]\n' \
           '"REINFORCE.alpha" = [0.01]\n'
    with pytest.raises(sweep.SweepError, match=f"grid: 102 configurations, more than max_configurations = "
                                               f"{sweep.MAX_CONFIGURATIONS}"):
        sweep.load_sweep(write(tmp_path, text))  # 10 x 10 + 1 + CMA-ES at the spec's setting
    assert sweep.MAX_CONFIGURATIONS == 100


def test_without_ray_the_command_says_in_one_line_how_to_install_it(tmp_path, capsys, monkeypatch):
    path = write(tmp_path, 'spec = "tiny.toml"\n[grid]\n"VF global.alpha" = [0.1]\n')
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray raises ImportError
    monkeypatch.delitem(sys.modules, "snn_arm.sweep.ray_tune", raising=False)  # imported afresh
    monkeypatch.delattr(sweep, "ray_tune", raising=False)
    out = tmp_path / "out"
    assert cli.main(["sweep", str(path), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err == ("snn-arm sweep: error: snn-arm sweep runs on Ray Tune, which is not installed: pip install "
                   "'snn-arm[ray]' (in the repository: pip install '.[ray]')")
    assert not out.exists()


def test_the_example_sweep_of_the_docs_is_small():
    (path,) = (ROOT / "tasks" / "sweeps" / "examples").glob("*.toml")
    s = sweep.load_sweep(path)
    jobs = sum(c.spec.runs * c.spec.episodes for c in s.configurations)
    assert len(s.configurations) == 9 and jobs <= 100_000 and s.confirm is not None


def test_the_committed_sweeps_tune_every_method_of_the_thesis_ranking():
    """The sweeps behind the leaderboard: >= 30 runs per row on the arm's tasks (>= 10 on dm_control's,
    as their specs), fresh confirmation seeds, and on reach/constant and reach/binary every method
    tuned: CMA-ES's sigma0 and population, REINFORCE's alpha, the VF rules' alpha and beta, each grid
    holding the spec's own value (or the default)."""
    found = {}
    for path in sorted((ROOT / "tasks" / "sweeps").glob("*.toml")):
        s = sweep.load_sweep(path)
        runs = s.confirm["runs"] if s.confirm else s.base.runs
        least = 10 if suite.score(s.base.domain) == "return" else 30  # as test_baselines holds the specs
        assert runs >= least and s.base.runs >= least, path.name
        found[s.base.name] = s
    thesis = {p.stem for p in (ROOT / "tasks").glob("fig*.toml")}
    assert thesis <= set(found)  # every thesis experiment has its sweep
    wanted = {"cma_es": {"sigma0", "options.popsize"}, "reinforce": {"alpha"}, "vf_local": {"alpha", "beta"},
              "vf_global": {"alpha", "beta"}}
    for name in ("fig5_2_constant", "fig5_2_binary"):
        s = found[name]
        assert s.confirm is not None and s.confirm["seed"] != s.base.seed
        assert {m.learner: {p for p, _ in s.fields[m.name]} for m in s.base.methods} == wanted
        for m in s.base.methods:
            for (path, values), (_, own) in zip(s.fields[m.name], sweep.spec_setting(s, m)):
                assert own is None or own in values, (name, m.name, path)
