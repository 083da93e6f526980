"""The README's result tables say what the committed result files say; its command table, what the CLI takes."""

import argparse
import pathlib
import re

import pytest

from snn_arm import cli, readme

ROOT = pathlib.Path(__file__).resolve().parents[1]


def test_the_readme_s_tables_are_generated_from_the_committed_files():
    text = (ROOT / "README.md").read_text()
    assert text.count("<!-- begin generated:") == text.count("<!-- end generated:")
    assert sorted(readme.block_names(text)) == sorted(readme.BLOCKS)  # every block present, each once
    assert readme.render(text) == text, "README.md is out of date: run `python -m snn_arm.readme`"


def test_an_unknown_block_is_an_error():
    with pytest.raises(ValueError, match="README block 'nope' has no generator"):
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
    rows = dict(re.findall(r"^\| `snn-arm ([\w-]+)(.*?)` \|", (ROOT / "README.md").read_text(), re.M))
    parser = cli.build_parser()
    commands = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction)).choices
    assert sorted(rows) == sorted(commands)
    for name, command in commands.items():
        for flag in (f for a in command._actions for f in a.option_strings if f not in ("-h", "--help")):
            assert re.search(re.escape(flag) + r"(?![\w-])", rows[name]), f"README's table lacks snn-arm {name} {flag}"


def test_the_readme_and_the_sweeps_page_install_ray_alike():
    install = re.compile(r"pip install [^\n`&]*\[ray\][^\s`]*")
    assert set(install.findall((ROOT / "README.md").read_text())) == \
        set(install.findall((ROOT / "docs" / "sweeps.md").read_text())) != set()
