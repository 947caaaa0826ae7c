"""One description of a run, and the node's command line defined once.

``RunConfig`` is what a swarm runs: the scenario, who is Byzantine with which attack, the mode,
the seed, the genesis parameters, the faults and any node settings. It yields the genesis
(``genesis``) and each node's ``NodeConfig`` (``node_config``); both drivers take them from
here: the in-process swarm (``bftslam.inprocess.run_in_process``) directly, the process swarm
(``bftslam.swarm.run_swarm``) through ``node_args``, the command line of ``bftslam node`` that
builds the same ``NodeConfig`` in the node process. The command lines and suites describe runs
in their own terms and build a ``RunConfig``: ``bftslam.swarm.SwarmOptions.run_config`` (the
flags of ``bftslam swarm``), ``bftslam.experiment.single.run_config`` (a suite's grid point).

``NodeArgs`` is the node's command line: every flag is one ``_Flag`` row, from which
``add_arguments`` (the parser of ``bftslam node``), ``to_argv`` (what the process swarm starts)
and ``from_args`` (the parsed namespace) are all derived, so a flag renamed in one place is
renamed everywhere (``tests/cli/test_node_args.py`` round-trips every field).
"""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from contracts import ContractParams
from node.attacks import ATTACK_KINDS, parse_attack, with_group
from node.genesis import Genesis, make_dev_genesis
from node.runtime import MODES, Mode, NodeConfig
from simulator.faults import FaultSchedule
from simulator.scenario import Scenario


def last_ids(robots: int, count: int) -> tuple[int, ...]:
    """The Byzantine robots of a swarm of ``robots`` with ``count`` of them: the last ids (the
    thesis's convention, everywhere a run is described by a count)."""
    return tuple(range(robots - count, robots))


def parse_pose(text: str) -> tuple[float, float, float]:
    """``X,Y,THETA`` as three finite floats (an argparse type)."""
    try:
        x, y, theta = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not X,Y,THETA") from None
    if not all(math.isfinite(v) for v in (x, y, theta)):
        raise argparse.ArgumentTypeError(f"{text!r}: not finite")
    return (x, y, theta)


@dataclass(frozen=True)
class _Flag:
    """One node flag: the ``NodeArgs`` field it sets, its spelling and its help.
    ``negated``: a ``store_true`` flag that sets the (boolean) field to False."""

    name: str
    flag: str
    help: str
    type: Any = str
    metavar: str | None = None
    required: bool = False
    choices: tuple[str, ...] | None = None
    negated: bool = False


_FLAGS: tuple[_Flag, ...] = (
    _Flag("robot", "--id", "robot id (an authority of the genesis)", int, required=True),
    _Flag("genesis", "--genesis", "genesis JSON", Path, "FILE", required=True),
    _Flag("key", "--key", "this robot's key file", Path, "FILE", required=True),
    _Flag("data", "--data", "data directory (SQLite ledger)", Path, "DIR", required=True),
    _Flag(
        "mode",
        "--mode",
        "how the map is made: secured, contract-only, gnc or unsecured (README.md, Modes; "
        "default %(default)s)",
        choices=MODES,
    ),
    _Flag(
        "attack",
        "--attack",
        f"Byzantine behaviour, one of {', '.join(ATTACK_KINDS)} (see node.attacks; default honest)",
        metavar="KIND[:PARAM][@GROUP]",
    ),
    _Flag("seed", "--seed", "seed of the node's own randomness (default %(default)s)", int),
    _Flag(
        "start_pose",
        "--start-pose",
        "this robot's starting pose in the world frame, when it knows it (read only by the "
        "world-frame attacks constant-world and random-world; default: its odometry frame)",
        parse_pose,
        "X,Y,THETA",
    ),
    _Flag(
        "proximity_filter",
        "--no-proximity-filter",
        "process peers' messages regardless of the proximity graph",
        negated=True,
    ),
    _Flag(
        "pgo_interval_s",
        "--pgo-interval",
        "simulated seconds between map optimisations (default %(default)s)",
        float,
        "S",
    ),
)

_CONFIG_FLAGS = {"robot", "mode", "seed", "start_pose", "proximity_filter", "pgo_interval_s"}
"""``NodeConfig`` fields a node flag sets (besides ``attack``, which is parsed)."""


@dataclass(frozen=True)
class NodeArgs:
    """The command line of one ``bftslam node`` process; defaults are ``NodeConfig``'s."""

    robot: int
    genesis: Path
    key: Path
    data: Path
    mode: Mode = "secured"
    attack: str | None = None
    seed: int = 0
    start_pose: tuple[float, float, float] | None = None
    proximity_filter: bool = True
    pgo_interval_s: float = 60.0

    @staticmethod
    def add_arguments(parser: argparse.ArgumentParser) -> None:
        """Add every node flag to ``parser`` (each lands in ``args.<field>``)."""
        defaults = NodeArgs(0, Path(), Path(), Path())
        for f in _FLAGS:
            if f.negated:
                parser.add_argument(f.flag, dest=f.name, action="store_false", help=f.help)
                continue
            kwargs: dict[str, Any] = {"dest": f.name, "type": f.type, "help": f.help}
            if f.required:
                kwargs["required"] = True
            else:
                kwargs["default"] = getattr(defaults, f.name)
            if f.metavar is not None:
                kwargs["metavar"] = f.metavar
            if f.choices is not None:
                kwargs["choices"] = f.choices
            parser.add_argument(f.flag, **kwargs)

    @classmethod
    def from_args(cls, args: argparse.Namespace) -> NodeArgs:
        """The node's command line from a namespace parsed with ``add_arguments``."""
        return cls(**{f.name: getattr(args, f.name) for f in _FLAGS})

    def to_argv(self) -> list[str]:
        """``["node", flags...]``: what ``add_arguments``' parser reads back as ``self``."""
        argv = ["node"]
        for f in _FLAGS:
            value = getattr(self, f.name)
            if f.negated:
                if not value:
                    argv.append(f.flag)
            elif isinstance(value, tuple):  # one word: a leading "-" is no flag
                argv.append(f"{f.flag}={','.join(repr(float(v)) for v in value)}")
            elif value is not None:
                argv += [f.flag, str(value)]  # str(float) is its repr: exact
        return argv

    def config(self) -> NodeConfig:
        """The node's ``NodeConfig``; ``AttackError``, ``NodeError``."""
        values = {name: getattr(self, name) for name in _CONFIG_FLAGS}
        return NodeConfig(attack=parse_attack(self.attack), **values)


@dataclass(frozen=True)
class RunConfig:
    """What to run: the scenario plus the genesis and node settings of the whole swarm.
    ``byzantine`` robots run ``attack``; ``node_overrides`` are further ``NodeConfig`` fields
    (a process swarm can only pass those a node flag sets, ``node_args``)."""

    scenario: Scenario
    byzantine: tuple[int, ...] = ()
    attack: str | None = None
    mode: Mode = "secured"
    seed: int = 1
    duration_s: float | None = None
    """Simulated seconds (default: the scenario's)."""
    swarm: str = "sim"
    signer_limit: int | None = None
    proximity_filter: bool = True
    node_overrides: dict[str, Any] = field(default_factory=dict)
    contract: ContractParams | None = None
    """Contract parameters of the genesis (default: ``ContractParams()``)."""
    faults: FaultSchedule | None = None
    """Faults to inject (``simulator.faults``)."""

    @property
    def robots(self) -> int:
        """How many robots (the scenario's)."""
        return self.scenario.n_robots

    @property
    def duration(self) -> float:
        """Simulated seconds of the run."""
        return self.duration_s if self.duration_s is not None else self.scenario.duration_s

    def genesis(self) -> Genesis:
        """Dev genesis for the scenario's robots (deterministic dev keys)."""
        extra: dict[str, Any] = {}
        if self.signer_limit is not None:
            extra["signer_limit"] = self.signer_limit
        if self.contract is not None:
            extra["contract_params"] = self.contract
        return make_dev_genesis(self.robots, swarm=self.swarm, **extra)

    def node_config(self, robot: int) -> NodeConfig:
        """What node ``robot`` is asked to be."""
        attack = self.attack if robot in self.byzantine else None
        poses = self.scenario.initial_poses
        # A Byzantine robot knows where it started (world-frame attacks read it).
        start = poses[robot] if attack and robot < len(poses) else None
        return NodeConfig(
            robot=robot,
            mode=self.mode,
            attack=parse_attack(attack, group=self.byzantine),
            seed=self.seed,
            start_pose=start,
            proximity_filter=self.proximity_filter,
            **self.node_overrides,
        )

    def node_args(self, robot: int, genesis: Path, key: Path, data: Path) -> NodeArgs:
        """The command line of node ``robot``'s process: the same ``NodeConfig`` as
        ``node_config`` (the collusion group spelled out); ``ValueError`` when a node override
        has no flag."""
        config = self.node_config(robot)
        defaults = NodeConfig(robot=robot)
        unflagged = sorted(
            f.name
            for f in fields(NodeConfig)
            if f.name not in _CONFIG_FLAGS | {"attack"}
            and getattr(config, f.name) != getattr(defaults, f.name)
        )
        if unflagged:
            raise ValueError(f"node setting {unflagged[0]!r} has no node flag")
        attack = self.attack if robot in self.byzantine else None
        return NodeArgs(
            genesis=genesis,
            key=key,
            data=data,
            attack=with_group(attack, self.byzantine) if attack else None,
            **{name: getattr(config, name) for name in _CONFIG_FLAGS},
        )
