"""The README is a front page; its tables and those of docs/results.md say what the committed result files say;
its examples run; the command table (docs/cli.md) says what the CLI takes."""

import argparse
import os
import pathlib
import re

import gymnasium as gym
import pytest

from snn_arm import cli, readme

ROOT = pathlib.Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()


def test_the_readme_is_a_front_page_of_at_most_150_lines():
    assert len(README.splitlines()) <= 150


def test_the_tables_are_generated_from_the_committed_files():
    names = []
    for page in readme.PAGES:
        text = (ROOT / page).read_text()
        assert text.count("<!-- begin generated:") == text.count("<!-- end generated:"), page
        assert readme.render(text) == text, f"{page} is out of date: run `python -m snn_arm.readme`"
        names += readme.block_names(text)
    assert sorted(names) == sorted(readme.BLOCKS)  # every block on one page, once


def test_the_readme_s_verdicts_are_the_report_s_claims_in_order(tmp_path):
    (tmp_path / "renders/report").mkdir(parents=True)
    (tmp_path / "renders/report/verdicts.json").write_text(
        '{"thesis": {"label": "Quick run", "claims": [{"claim": "A beats B.", "verdict": "**holds**", "evidence": "1"},'
        '{"claim": "C learns.", "verdict": "**does not hold**", "evidence": "2"}]}}')
    assert readme.verdicts(tmp_path).splitlines() == [
        "From the committed report (Quick run):", "", "| | thesis claim | on MuJoCo |", "|---|---|---|",
        "| 1 | A beats B. | **holds** |", "| 2 | C learns. | **does not hold** |"]


def test_the_readme_s_gymnasium_example_runs_and_its_ids_are_registered():
    (example,) = re.findall(r"```python\n(.*?)```", README, re.S)
    exec(example, {})  # an episode of navigate with random bits, as a reader would paste it
    ids = set(re.findall(r"snn_arm/[\w-]+-v0", README))
    assert ids and ids <= set(gym.registry), ids - set(gym.registry)


def test_the_readme_s_plug_in_is_the_template_s_entry_point():
    pyproject = (ROOT / "examples/learner_template/pyproject.toml").read_text()
    (name,) = re.findall(r'^\[project\.entry-points\."snn_arm\.learners"\]\n(\w+) =', pyproject, re.M)
    assert "pip install -e examples/learner_template" in README
    assert f'learner = "{name}"' in README and f"check-learner {name}" in README


def test_an_unknown_block_is_an_error():
    with pytest.raises(ValueError, match="generated block 'nope' has no generator"):
        readme.render("<!-- begin generated: nope -->\nx\n<!-- end generated: nope -->")


def test_the_leaderboard_block_names_each_sweep_s_budget_and_a_one_method_task_s_tuning(tmp_path):
    (tmp_path / "renders/sweeps/s5k").mkdir(parents=True)
    (tmp_path / "renders/sweeps/s5k/sweep.json").write_text(
        '{"status": "finished", "sweep": {"name": "s5k", "spec": {"runs": 30, "episodes": 5000}}}')
    (tmp_path / "renders/leaderboard.md").write_text(
        "# x\n\n## reach/constant\n\n| table |\n\n- A, best minus spec setting, run by run: -1\n"
        "- Ranking by mean final distance: A 1 < B 2\n- ... with every tuned method at its best setting: A 1 < B 2\n"
        "- The order survives tuning.\n- A minus B (tuned), run by run: -1\n\n"
        "## navigate/default\n\n- A, best minus spec setting, run by run: -2\n\n"
        "In progress (to continue, rerun with `--resume`): `u` (1 of 9 grid configurations finished)\n\n"
        "Not run yet: `t`\n")
    assert readme.leaderboard(tmp_path).splitlines() == [
        "- Sweeps run: `s5k` (30 runs x 5000 episodes per configuration)",
        "- reach/constant: Ranking by mean final distance: A 1 < B 2",
        "- reach/constant: ... with every tuned method at its best setting: A 1 < B 2",
        "- reach/constant: The order survives tuning.",
        "- navigate/default: A, best minus spec setting, run by run: -2",
        "- In progress (to continue, rerun with `--resume`): `u` (1 of 9 grid configurations finished)",
        "- Not run yet: `t`"]


def test_the_ranking_is_the_leaderboard_s_families_table_in_one_line(tmp_path):
    (tmp_path / "renders").mkdir()
    table = ("| family | methods (best per task) | tasks x runs | IQM [95 % CI] | optimality gap [95 % CI] |\n"
             "|---|---|---|---|---|\n"
             "| SNN rules | VF global; VF local | 2 x 30 | 0.90 [0.80, 0.95] | 0.10 [0.05, 0.20] |\n"
             "| deep RL | PPO | 2 x 10 | 0.50 [0.40, 0.60] | 0.50 [0.40, 0.60] |\n\n- P(...)\n")
    (tmp_path / "renders/leaderboard.md").write_text(
        "# x\n\n| random | table |\n\nFamilies on the 2 tasks every family has: reach/constant, 25000 episodes; "
        "navigate/default, 1000 episodes.\n\n" + table)
    assert readme.ranking(tmp_path) == ("  SNN rules (VF global; VF local) 0.90 [0.80, 0.95]; deep RL (PPO) 0.50 "
                                        "[0.40, 0.60] (on the 2 tasks every family has).")
    (tmp_path / "renders/leaderboard.md").write_text(
        "Families on the 1 tasks every family has: reach/binary, 50000 episodes.\n\n" + table)
    assert readme.ranking(tmp_path).endswith("(on the task every family has, reach/binary, 50000 episodes).")


def test_a_claim_about_one_spec_says_how_many_runs_it_rests_on(tmp_path):
    (tmp_path / "renders/report/s").mkdir(parents=True)
    (tmp_path / "renders/report/s/results.json").write_text('{"spec": {"runs": 5, "episodes": 1000}}')
    (tmp_path / "renders/report/verdicts.json").write_text(
        '{"thesis": {}, "delayed": {"label": "Full run", "claims": ['
        '{"claim": "s: Goal", "verdict": "**not reached**", "evidence": "best 5%", "spec": "s"},'
        '{"claim": "about two specs", "verdict": "**met**", "evidence": "e"}]}}')
    assert readme.beyond_claims(tmp_path).splitlines()[-2:] == [
        "| s: Goal | **not reached** | 5 runs x 1000 episodes: best 5% |", "| about two specs | **met** | e |"]


def test_the_command_table_lists_every_command_and_flag():
    assert "(docs/cli.md)" in README
    rows = dict(re.findall(r"^\| `snn-arm ([\w-]+)(.*?)` \|", (ROOT / "docs/cli.md").read_text(), re.M))
    parser = cli.build_parser()
    commands = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction)).choices
    assert sorted(rows) == sorted(commands)
    for name, command in commands.items():
        for flag in (f for a in command._actions for f in a.option_strings if f not in ("-h", "--help")):
            assert re.search(re.escape(flag) + r"(?![\w-])", rows[name]), f"README's table lacks snn-arm {name} {flag}"


def test_the_readme_and_the_sweeps_page_install_ray_alike():
    install = re.compile(r"pip install [^\n`&]*\[ray\][^\s`]*")
    assert set(install.findall(README)) == \
        set(install.findall((ROOT / "docs" / "sweeps.md").read_text())) != set()


def test_the_two_commands_are_there_verbatim_and_ci_runs_the_second():
    commands = re.findall(r"```sh\n(.*?)\n```", README, re.S)[:2]
    ci = (ROOT / ".ci/run").read_text().splitlines()[-1]
    assert commands == ["python3 -m venv .venv && .venv/bin/pip install . && .venv/bin/snn-arm reproduce --quick",
                        'python3 -m venv .venv && .venv/bin/pip install ".[test]" && .venv/bin/python -m pytest'] == \
        [commands[0], ci]


@pytest.mark.skipif(not os.environ.get("SNN_ARM_CI"), reason="only under .ci/run, which installs every extra")
def test_ci_has_every_extra_so_that_no_test_skips_for_want_of_one():
    """The tests of Ray's sweeps and of the deep-RL baselines skip where their extra is missing (it is optional);
    under CI a missing extra must fail here rather than leave those tests skipped."""
    import importlib

    for module in ("ray.tune", "stable_baselines3", "torch"):
        importlib.import_module(module)


@pytest.mark.parametrize("page", ["README.md", "docs/results.md", "docs/cli.md", "docs/README.md"])
def test_every_link_of_the_front_pages_leads_to_a_file(page):
    path = ROOT / page
    targets = re.findall(r"\]\(([^)#\s]+)\)", path.read_text())
    missing = [t for t in targets if "://" not in t and not (path.parent / t).exists()]
    assert targets and not missing, missing
