"""Learner plug-ins: a package declaring a learner in the entry-point group snn_arm.learners (here the
template of examples/learner_template, "installed" as a dist-info in a temporary folder on sys.path
and PYTHONPATH, which is what entry_points reads) runs like a built-in, and breaking the contract is
said in one line."""

import os
import pathlib
import re
import textwrap

import numpy as np
import pytest
from runs import NEEDS_RAY, arrays, assert_same_arrays, stop_after

from snn_arm import cli, leaderboard, learners, results, runner
from snn_arm import spec as spec_lib

TEMPLATE = pathlib.Path(__file__).parents[1] / "examples" / "learner_template"

BROKEN = '''
import numpy as np
from one_plus_one_es import OnePlusOneES


class BadParams(OnePlusOneES):
    PARAMS = {"sigma0": 0.5}


class BadCreate(OnePlusOneES):
    @classmethod
    def create(cls, network, params, seed=None):
        return cls(network, params["beta"], seed=seed)  # forgets sigma0: TypeError


class RaisesMidRun(OnePlusOneES):
    def observe(self, reward, last):
        super().observe(reward, last)
        if last and self.sigma < 0.5 * np.exp(1 / 3) ** 2:  # after its first failure
            raise RuntimeError("the rule's bug")


class NeverLearns(OnePlusOneES):
    def observe(self, reward, last):
        pass


class WrongShape(OnePlusOneES):
    def act(self, observation):
        return super().act(observation)[:-1]


class ObjectState(OnePlusOneES):
    def state(self):
        return {**super().state(), "rng": self.rng}


class PlaysAllOnes(OnePlusOneES):
    """Its greedy policy is not its weights': it always plays every bit 1."""
    calls = 0

    def greedy(self, rng):
        def act(observation):
            PlaysAllOnes.calls += 1
            return np.ones(self.network.action_shape, self.network.action_dtype)
        return act


class ForgetsSampler(OnePlusOneES):
    def restore(self, state):
        super().restore({**state, "rng": __import__("snn_arm.checkpoint").checkpoint.generator_state(self.rng)})
'''
BROKEN_CLASSES = {"bad_params": "BadParams", "bad_create": "BadCreate", "raises_mid_run": "RaisesMidRun",
                  "never_learns": "NeverLearns", "wrong_shape": "WrongShape", "object_state": "ObjectState",
                  "forgets_sampler": "ForgetsSampler", "plays_all_ones": "PlaysAllOnes"}
ENTRY_POINTS = {"one_plus_one_es": "one_plus_one_es:OnePlusOneES",
                **{name: f"broken_learners:{cls}" for name, cls in BROKEN_CLASSES.items()}}

SPEC = """domain = "reach"
task = "constant"
runs = 2
episodes = 40
seed = 1
eval_every = 7
[task_kwargs]
n_links = 3
[[methods]]
name = "ES"
learner = "{learner}"
sigma0 = 0.3
"""


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    """A folder holding an installed distribution's metadata (what pip writes) and its module."""
    site = tmp_path_factory.mktemp("site")
    info = site / "snn_arm_plugin_test-0.1.0.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: snn-arm-plugin-test\nVersion: 0.1.0\n")
    (info / "entry_points.txt").write_text("[snn_arm.learners]\n" + "".join(
        f"{name} = {value}\n" for name, value in ENTRY_POINTS.items()))
    (site / "broken_learners.py").write_text(textwrap.dedent(BROKEN))
    return site


@pytest.fixture
def installed(site, monkeypatch):
    for path in (str(TEMPLATE), str(site)):
        monkeypatch.syspath_prepend(path)
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(TEMPLATE), str(site), os.environ.get("PYTHONPATH", "")]))
    monkeypatch.setattr(learners, "REGISTRY", {})  # plug-ins loaded here are forgotten afterwards
    return site


def _spec(tmp_path, learner="one_plus_one_es", text=SPEC) -> pathlib.Path:
    path = tmp_path / f"{learner}.toml"
    path.write_text(text.format(learner=learner))
    return path


def _one_line(capsys) -> str:
    err = [line for line in capsys.readouterr().err.splitlines() if line.strip() and "%|" not in line]
    assert len(err) == 1, err
    return err[0]


def test_the_builtins_come_through_the_entry_points():
    # snn-arm's own pyproject declares them; the thesis's four first, in thesis 4.2's order
    assert learners.available()[:4] == ["cma_es", "reinforce", "vf_local", "vf_global"]
    entry = learners.plugins.entries()["vf_global"]
    assert (entry.package, entry.value) == ("snn-arm", "snn_arm.learners.traces:VFGlobal")


def test_without_snn_arm_s_metadata_the_lookup_says_so(monkeypatch):
    monkeypatch.setattr(learners.plugins.importlib.metadata, "entry_points", lambda group: [])
    monkeypatch.setattr(learners, "REGISTRY", {})  # as in a fresh process: nothing loaded yet
    with pytest.raises(ValueError, match="snn-arm's package metadata declares no learners .* pip install -e"):
        learners.learner_class("vf_global")


def test_a_plugin_lists_with_its_package_and_params(installed, capsys):
    cli.main(["learners"])
    out = capsys.readouterr().out
    assert "one_plus_one_es  (snn-arm-plugin-test 0.1.0, one_plus_one_es:OnePlusOneES)" in out
    assert "    sigma0         0.5        initial mutation step size, > 0" in out
    assert "vf_global  (snn-arm " in out
    assert "bad_params  (snn-arm-plugin-test 0.1.0): cannot be used: " in out  # listed, with why not


def test_a_plugin_runs_resumes_bit_for_bit_and_plots(installed, tmp_path, monkeypatch):
    spec_file = _spec(tmp_path)
    assert cli.main(["run", str(spec_file), "--out", str(tmp_path / "straight"), "--workers", "1"]) == 0
    spec = spec_lib.load_spec(spec_file)
    straight = arrays(tmp_path / "straight", spec)
    assert not np.array_equal(straight[("ES", 0, "snapshots")][0], straight[("ES", 0, "snapshots")][-1])
    # interrupted at episode boundaries (as Ctrl-C or SIGTERM do), then resumed by the command
    out = tmp_path / "stopped"
    runner.prepare(spec, out, resume=False)
    with monkeypatch.context() as m:
        m.setattr(runner, "CHECK_SECONDS", -1.0)  # look for a stop request after every episode
        with pytest.raises(runner.Interrupted):
            runner.run_job(spec, 0, 0, out, should_stop=stop_after(17))
    ckpt = results.run_path(out, spec.methods[0], 0).with_suffix(".ckpt")
    assert ckpt.exists() and "learner/sigma" in np.load(ckpt, allow_pickle=False).files
    assert cli.main(["run", str(spec_file), "--out", str(out), "--resume", "--workers", "1"]) == 0
    assert_same_arrays(straight, arrays(out, spec))
    assert not list(out.glob("runs/es/*.damaged-*"))  # resumed from the checkpoint, not started afresh
    assert cli.main(["plot", str(out)]) == 0
    assert (out / "figures" / "weights_es.png").exists()


@pytest.mark.parametrize("command", ["run", "plot", "render"])
def test_a_learner_not_installed_fails_in_one_line_before_any_work(installed, tmp_path, capsys, command):
    out = tmp_path / "out"
    if command == "run":
        argv = ["run", str(_spec(tmp_path, "sarsa_lambda")), "--out", str(out)]
    else:  # a received run folder whose learner this machine lacks
        assert cli.main(["run", str(_spec(tmp_path)), "--out", str(out), "--episodes", "2", "--runs", "1"]) == 0
        capsys.readouterr()
        learners.REGISTRY.clear()
        installed_info = next(installed.glob("*.dist-info"))
        installed_info.rename(installed_info.with_suffix(".off"))
        try:
            argv = ["plot", str(out)] if command == "plot" else [
                "render", "reach", "constant", "--weights", str(out / "runs/es/run_0.npz"), "--out",
                str(tmp_path / "v.gif")]
            assert cli.main(argv) == 2
        finally:
            installed_info.with_suffix(".off").rename(installed_info)
        line = _one_line(capsys)
        assert "unknown learner 'one_plus_one_es'; valid learners: cma_es, reinforce" in line
        assert "no installed package declares 'one_plus_one_es'" in line
        assert not (out / "figures").exists() and not (tmp_path / "v.gif").exists()
        return
    assert cli.main(argv) == 2
    line = _one_line(capsys)
    assert line.startswith("snn-arm run: error: methods[0].learner: unknown learner 'sarsa_lambda'; valid learners: "
                           "cma_es, reinforce, vf_local, vf_global")
    assert "one_plus_one_es" in line and "no installed package declares 'sarsa_lambda'" in line
    assert not out.exists()


@pytest.mark.parametrize("learner, message", [
    ("bad_params", r"methods\[0\].learner: learner 'bad_params' \(snn-arm-plugin-test 0.1.0\): PARAMS\['sigma0'\] "
                   r"must be a snn_arm.learners.Param"),
    ("bad_create", r"methods\[0\]: learner 'bad_create' \(snn-arm-plugin-test 0.1.0\): create raised TypeError"),
])
def test_a_plugin_with_bad_params_or_constructor_is_named_before_any_work(installed, tmp_path, capsys, learner,
                                                                          message):
    out = tmp_path / "out"
    assert cli.main(["run", str(_spec(tmp_path, learner, SPEC.replace("sigma0 = 0.3\n", ""))), "--out",
                     str(out)]) == 2
    assert re.search(message, _one_line(capsys))
    assert not out.exists()


def test_a_plugin_raising_mid_run_is_named_with_its_run_and_other_files_stay(installed, tmp_path, capsys):
    spec_file = _spec(tmp_path, "raises_mid_run")
    out = tmp_path / "out"
    assert cli.main(["run", str(spec_file), "--out", str(out), "--workers", "1"]) == 2
    line = _one_line(capsys)
    assert line.startswith("snn-arm run: error: ES run ") and "failed after " in line
    assert line.endswith("learner 'raises_mid_run' (snn-arm-plugin-test 0.1.0) raised RuntimeError: the rule's bug")
    assert (out / "spec.json").exists() and not (out / "results.json").exists()


@pytest.mark.parametrize("learner, step, message", [
    ("one_plus_one_es", None, "one_plus_one_es: follows the contract"),
    ("bad_params", "load", "PARAMS['sigma0'] must be a snn_arm.learners.Param"),
    ("never_learns", "learns", "neither weights nor the greedy policy changed in 30 episodes"),
    ("wrong_shape", "act", "the task wants shape (6,)"),
    ("object_state", "state", "rng: 'Generator' is not data"),
    ("forgets_sampler", "restore", "played other actions than the original"),
])
def test_check_learner_names_the_broken_part_of_the_contract(installed, capsys, learner, step, message):
    assert cli.main(["check-learner", learner]) == (0 if step is None else 1)
    out = capsys.readouterr().out.splitlines()
    assert any(message in line for line in out), out
    if step is not None:
        assert [line.split()[1] for line in out if line.startswith("  FAIL")] == [step]
        assert out[-1].startswith(f"{learner}: failed the {step} check")


def test_the_greedy_evaluation_plays_the_learner_s_greedy_hook(installed, tmp_path):
    spec = spec_lib.load_spec(_spec(tmp_path, "plays_all_ones"), runs=1, episodes=14)
    runner.run_spec(spec, tmp_path / "out", workers=1, progress_bar=False)
    evaluated = learners.learner_class("plays_all_ones").calls
    assert evaluated == 2  # evaluations after episodes 7 and 14, of one one-step episode each (reach/constant)
    # every bit 1 folds the 3-link arm into one pose: the same final distance in every evaluation
    distances = results.load_runs(tmp_path / "out", spec, spec.methods[0])[0]["eval_distance"]
    assert distances[0] == distances[1]


def test_check_learner_of_a_builtin_passes(capsys):
    assert cli.main(["check-learner", "vf_local", "--param", "alpha=0.1", "--episodes", "5"]) == 0
    out = capsys.readouterr().out
    assert "alpha = 0.1" in out and out.count("  ok  ") == 8


def test_a_checkpoint_refuses_objects(tmp_path):
    from snn_arm import checkpoint

    with pytest.raises(ValueError, match="learner/opt: 'object' is not data"):
        checkpoint.save(tmp_path / "x.ckpt", {"learner": {"opt": object()}})
    assert not (tmp_path / "x.ckpt").exists()


def test_a_sweep_of_a_plugin_on_ray_and_its_leaderboard(installed, tmp_path):
    ray = pytest.importorskip("ray", reason=NEEDS_RAY)
    _spec(tmp_path, text=SPEC.replace("episodes = 40", "episodes = 20"))
    (tmp_path / "sweeps").mkdir()
    (tmp_path / "sweeps" / "es.toml").write_text('spec = "../one_plus_one_es.toml"\n[grid]\n"ES.sigma0" = [0.1, 1.0]\n')
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, logging_level="ERROR")  # sees PYTHONPATH
    try:
        assert cli.main(["sweep", str(tmp_path / "sweeps" / "es.toml"), "--out", str(tmp_path / "res" / "es")]) == 0
    finally:
        ray.shutdown()
    page = leaderboard.write(tmp_path / "sweeps", tmp_path / "res", tmp_path / "board.md")
    assert "ES" in pathlib.Path(page).read_text()
