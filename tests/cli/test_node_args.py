"""The node's command line is defined once: what the process swarm writes is what ``bftslam
node`` parses, field for field, and it builds the ``NodeConfig`` the in-process swarm builds."""

from __future__ import annotations

import argparse
from dataclasses import fields, replace
from pathlib import Path

import pytest

from bftslam.commands.node import register
from bftslam.run_config import NodeArgs, RunConfig
from node.runtime import NodeConfig
from simulator.scenario import default_scenario

NON_DEFAULT = NodeArgs(
    robot=5,
    genesis=Path("/g/genesis.json"),
    key=Path("/k/robot5.json"),
    data=Path("/d/node5"),
    mode="gnc",
    attack="collude:2.5@4,5",
    seed=17,
    start_pose=(-7.0, 3.25, 0.1 + 0.2),
    proximity_filter=False,
    pgo_interval_s=612.125,
)


def node_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="bftslam")
    register(parser.add_subparsers())
    return parser


def parse(argv: list[str]) -> NodeArgs:
    return NodeArgs.from_args(node_parser().parse_args(argv))


def test_every_field_differs_from_its_default_so_the_round_trip_covers_it():
    defaults = NodeArgs(0, Path(), Path(), Path())
    assert all(getattr(NON_DEFAULT, f.name) != getattr(defaults, f.name) for f in fields(NodeArgs))


def test_to_argv_round_trips_every_field_through_the_node_command():
    assert parse(NON_DEFAULT.to_argv()) == NON_DEFAULT


@pytest.mark.parametrize("value", [float("inf"), 1e-7, 0.1 + 0.2])
def test_floats_survive_the_command_line_exactly(value):
    args = replace(NON_DEFAULT, pgo_interval_s=value)
    assert parse(args.to_argv()).pgo_interval_s == value


def test_the_defaults_are_node_configs_and_the_command_lines():
    minimal = NodeArgs(3, Path("g"), Path("k"), Path("d"))
    assert minimal.config() == NodeConfig(robot=3)
    bare = ["node", "--id", "3", "--genesis", "g", "--key", "k", "--data", "d"]
    assert parse(bare) == parse(minimal.to_argv()) == minimal


def test_a_process_node_gets_the_config_an_in_process_node_gets():
    config = RunConfig(
        default_scenario(),
        byzantine=(6, 7),
        attack="constant:9",
        mode="unsecured",
        seed=4,
        proximity_filter=False,
        node_overrides={"pgo_interval_s": 600.0},
    )
    for robot in (0, 7):
        argv = config.node_args(robot, Path("g"), Path("k"), Path("d")).to_argv()
        assert parse(argv).config() == config.node_config(robot)


def test_a_collusion_group_is_spelled_out_for_the_process():
    config = RunConfig(default_scenario(), byzantine=(6, 7), attack="collude:2")
    args = config.node_args(7, Path("g"), Path("k"), Path("d"))
    assert args.attack == "collude:2@6,7"
    assert parse(args.to_argv()).config().attack.group == (6, 7)  # type: ignore[union-attr]


def test_a_node_setting_without_a_flag_cannot_reach_a_process():
    config = RunConfig(default_scenario(), node_overrides={"status_interval_s": 1.0})
    with pytest.raises(ValueError, match="status_interval_s"):
        config.node_args(0, Path("g"), Path("k"), Path("d"))
