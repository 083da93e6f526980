"""The deep-RL baselines without their extra: what a user without PyTorch gets (a clear error, readable
results) and the specs' pairing with the SNN specs. Their learning, resuming and page are tested in
test_baselines_sb3.py, which needs the extra ``[baselines]`` (CI installs it).
"""

import pathlib
import sys

import pytest
from runs import tiny

from snn_arm import spec as spec_lib

ROOT = pathlib.Path(__file__).resolve().parents[1]


def test_without_the_extra_a_spec_naming_a_baseline_says_what_to_install(monkeypatch):
    monkeypatch.setitem(sys.modules, "stable_baselines3", None)  # import fails as if not installed
    with pytest.raises(ValueError, match=r"methods\[0\].*pip install 'snn-arm\[baselines\]'"):
        spec_lib.parse_spec(tiny(methods=[{"learner": "ppo"}]), name="tiny")


def test_without_the_extra_a_stored_spec_naming_a_baseline_still_reads(monkeypatch):
    """Summaries of the baselines (a committed results.json, a folder someone sends) are data: read and
    ranked without PyTorch; running them, or reading their run files, needs the extra."""
    monkeypatch.setitem(sys.modules, "stable_baselines3", None)
    data = spec_lib.Spec.from_dict({**tiny(methods=[]), "name": "t",
                                    "methods": [{"name": "PPO", "learner": "ppo", "params": {"n_steps": 8}}]})
    assert data.methods[0].learner == "ppo" and data.methods[0].params["n_steps"] == 8
    assert data.methods[0].params["batch_size"] == 64  # the defaults filled in as for a spec file


def test_every_baselines_spec_poses_the_task_of_the_spec_it_sits_beside():
    """Same task, task settings, episode budget, seed and evaluation as the SNN spec it is compared
    with, so run r of both meets the same task states; >= 30 runs on the arm's tasks, >= 10 on dm_control's."""
    from snn_arm import suite
    from snn_arm.report import baselines

    found = {p.stem for p in (ROOT / "tasks").glob(baselines.SPEC_GLOB)}
    assert found == set(baselines.BESIDE)
    same = ("domain", "task", "task_kwargs", "episodes", "seed", "eval_every", "eval_episodes")
    for name, beside in baselines.BESIDE.items():
        ours = spec_lib.load_spec(ROOT / "tasks" / f"{name}.toml", stored=True)
        theirs = spec_lib.load_spec(ROOT / "tasks" / f"{beside}.toml", stored=True)
        assert {k: getattr(ours, k) for k in same} == {k: getattr(theirs, k) for k in same}, name
        assert ours.runs >= (10 if suite.score(ours.domain) == "return" else 30), name
        assert [m.learner for m in ours.methods] == ["ppo", "a2c"], name
