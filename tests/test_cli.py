"""The command line says what it does: its version, its defaults, the domains it renders."""

import argparse
import re

import pytest

import snn_arm
from snn_arm import cli, suite


def _commands():
    parser = cli.build_parser()
    return next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction)).choices


def test_version_prints_the_package_version(capsys):
    with pytest.raises(SystemExit) as exit_:
        cli.main(["--version"])
    assert exit_.value.code == 0 and capsys.readouterr().out == f"snn-arm {snn_arm.__version__}\n"


def test_every_option_with_a_default_shows_it_in_its_help():
    for name, command in _commands().items():
        for action in command._actions:
            if action.option_strings and action.default not in (None, False, argparse.SUPPRESS):
                assert "default:" in (action.help or ""), f"snn-arm {name} {action.option_strings[-1]}"


def test_render_help_names_every_domain_and_task():
    words = {a.dest: set(re.findall(r"\w+", a.help)) for a in _commands()["render"]._actions}
    assert {"reach", "navigate", "cartpole", "pendulum"} <= words["domain"]  # the README's domains
    for domain, task in suite.ALL_TASKS:
        assert domain in words["domain"] and {domain, task} <= words["task"], (domain, task)
