"""Conventions of the command line: ``--version`` from the package metadata, a description for
every (sub)command, help for every flag and argument."""

from __future__ import annotations

import argparse
import importlib.metadata
import subprocess
import sys
from collections.abc import Iterator

import pytest

from bftslam.cli import COMMAND_MODULES, build_parser


def parsers(
    parser: argparse.ArgumentParser, path: tuple[str, ...] = ("bftslam",)
) -> Iterator[tuple[str, argparse.ArgumentParser, list[argparse.Action]]]:
    """Every parser of the tree with its name and the subcommand pseudo-actions it lists."""
    listed: list[argparse.Action] = []
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            listed += action._choices_actions
    yield " ".join(path), parser, listed
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield from parsers(sub, (*path, name))


TREE = list(parsers(build_parser()))


def test_the_walk_sees_every_command():
    names = {name for name, _, _ in TREE}
    assert len(COMMAND_MODULES) == 14
    assert {"bftslam swarm", "bftslam contract replay", "bftslam ledger verify"} <= names
    assert len(names) == 1 + len(COMMAND_MODULES) + 2  # + contract replay, ledger verify


@pytest.mark.parametrize("name", [name for name, _, _ in TREE])
def test_every_command_is_described(name: str):
    parser = next(p for n, p, _ in TREE if n == name)
    assert parser.description and len(parser.description) > 20, name


@pytest.mark.parametrize("name", [name for name, _, _ in TREE])
def test_every_flag_and_subcommand_has_help(name: str):
    parser, listed = next((p, sub) for n, p, sub in TREE if n == name)
    missing = [
        action.option_strings or action.dest
        for action in parser._actions
        if not isinstance(action, argparse._SubParsersAction) and not action.help
    ]
    missing += [action.dest for action in listed if not action.help]
    assert missing == [], f"{name}: no help for {missing}"


def test_version_comes_from_the_package_metadata():
    proc = subprocess.run(
        [sys.executable, "-m", "bftslam", "--version"], capture_output=True, text=True, timeout=60
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == f"bftslam {importlib.metadata.version('bftslam')}"
