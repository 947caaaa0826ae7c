"""``--attack`` parsing, the launcher's group filling, the honest defaults of the hooks, and
the documentation of every kind."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

import node.attacks as attacks_module
from contracts import ContractParams, LoopClosureContract, LoopClosureProposal, Status
from contracts.se2 import Pose2, se2_between, se2_compose
from node.attacks import (
    ATTACK_KINDS,
    Attack,
    AttackError,
    BlockPlan,
    Collude,
    ConstantOffset,
    Equivocate,
    Forge,
    RandomOffset,
    Replay,
    Spam,
    Swap,
    Sybil,
    WorldConstantOffset,
    WorldRandomOffset,
    parse_attack,
    with_group,
)

README = Path(__file__).resolve().parents[2] / "README.md"


@pytest.mark.parametrize(
    ("spec", "expected"),
    [
        ("constant:9", ConstantOffset(9.0, "constant:9")),
        ("random", RandomOffset(9.0, "random")),
        ("constant-world:9", WorldConstantOffset(9.0, "constant-world:9")),
        ("random-world:1.2", WorldRandomOffset(1.2, "random-world:1.2")),
        ("random-world", WorldRandomOffset(9.0, "random-world")),
        ("collude:1.5@7,5,6", Collude(1.5, (5, 6, 7), "collude:1.5@7,5,6")),
        ("collude@1,2", Collude(2.0, (1, 2), "collude@1,2")),
        ("spam", Spam(64, "spam")),
        ("spam:10", Spam(10, "spam:10")),
        ("sybil:2", Sybil(2, "sybil:2")),
        ("forge", Forge("forge")),
        ("equivocate", Equivocate("equivocate")),
        ("replay", Replay(8, "replay")),
        ("swap:3", Swap(3, "swap:3")),
    ],
)
def test_every_kind_parses(spec: str, expected: Attack) -> None:
    assert parse_attack(spec) == expected
    assert expected.spec == spec and expected.kind == spec.split(":")[0].split("@")[0]


def test_honest_specs() -> None:
    assert parse_attack(None) is None and parse_attack("") is None and parse_attack("none") is None


@pytest.mark.parametrize(
    ("spec", "fragment"),
    [
        ("bogus", "unknown attack 'bogus'"),
        ("constant:x", "not a number"),
        ("random:-1", ">= 0"),
        ("constant:nan", "finite"),
        ("collude:2", "collude needs its group"),
        ("collude:2@5", "at least two"),
        ("collude:2@a,b", "robot ids"),
        ("spam:1.5", "integer"),
        ("sybil:9999", "integer in 0..256"),
        ("swap:0", "integer in 1..256"),
        ("forge:1", "takes no parameter"),
        ("equivocate@1,2", "takes no parameter"),
        ("replay@1,2", "only collude takes a group"),
        ("constant-world@1,2", "only collude takes a group"),
        ("random-world:-3", ">= 0"),
    ],
)
def test_bad_specs_raise_one_line(spec: str, fragment: str) -> None:
    with pytest.raises(AttackError, match=fragment) as info:
        parse_attack(spec)
    assert "\n" not in str(info.value)


def test_group_from_the_launcher() -> None:
    assert with_group("collude:2", (7, 6)) == "collude:2@6,7"
    assert with_group("collude", (1, 2)) == "collude@1,2"
    assert with_group("collude:2@1,2", (6, 7)) == "collude:2@1,2"  # an explicit group stays
    assert with_group("constant:9", (6, 7)) == "constant:9"
    assert parse_attack("collude:2", group=(3, 4)) == Collude(2.0, (3, 4), "collude:2")


def test_base_hooks_are_honest() -> None:
    class Honest(Attack):
        __slots__ = ()
        spec = "honest"

    proposal = LoopClosureProposal("s", 1, 2, 3, 4, (1.0, 0.0, 0.0))
    attack = Honest()
    ctx = None  # the base hooks never look at the context
    assert attack.distort(proposal, ctx) is proposal  # type: ignore[arg-type]
    assert attack.after_transaction(None, ctx) == attacks_module.NOTHING  # type: ignore[arg-type]
    assert attack.before_block(ctx) == attacks_module.NOTHING  # type: ignore[arg-type]
    block = object()
    assert attack.produce(block, ctx) == BlockPlan(keep=(block,))  # type: ignore[arg-type]


def test_random_offset_draws_from_the_node_generator() -> None:
    from attack_harness import Swarm

    node = Swarm(3).nodes[0]
    proposal = LoopClosureProposal("s", 0, 2, 1, 4, (1.0, 0.0, 0.0))
    ctx = node.proposer.attack_context()
    ctx.rng = np.random.default_rng(5)
    a = RandomOffset(9.0).distort(proposal, ctx)
    ctx.rng = np.random.default_rng(5)
    assert RandomOffset(9.0).distort(proposal, ctx) == a  # same generator, same offset
    assert a.transform != proposal.transform and a.transform[2] == 0.0
    assert all(abs(v - w) <= 9.0 for v, w in zip(a.transform, proposal.transform, strict=True))


@pytest.mark.parametrize("start", [(0.0, 0.0, 0.0), (-7.0, 3.0, math.pi), (2.0, 1.0, -1.2)])
def test_world_offsets_move_the_receiver_by_d_on_world_x_and_y(start: Pose2) -> None:
    # The thesis's literal attack: the receiver keyframe's world position claimed +9 m on x and
    # y, whichever way the sender faces; the body-frame constant:9 rotates with the sender.
    from attack_harness import Swarm

    ctx = Swarm(3).nodes[0].proposer.attack_context()
    ctx = dataclasses.replace(ctx, start_pose=start)
    sender_odometry: Pose2 = (1.5, -2.0, 0.7)
    sender_world = se2_compose(start, sender_odometry)
    receiver_world: Pose2 = (sender_world[0] + 0.3, sender_world[1] - 0.2, 2.0)
    truth = se2_between(sender_world, receiver_world)
    proposal = LoopClosureProposal(
        "s", 0, 2, 1, 4, truth, sender_pose=sender_odometry, receiver_pose=(0.0, 0.0, 0.0)
    )
    claimed = se2_compose(sender_world, WorldConstantOffset(9.0).distort(proposal, ctx).transform)
    assert claimed == pytest.approx((receiver_world[0] + 9, receiver_world[1] + 9, 2.0))
    body = se2_compose(sender_world, ConstantOffset(9.0).distort(proposal, ctx).transform)
    assert body[:2] != pytest.approx(claimed[:2])  # the body-frame variant is not world-fixed
    ctx.rng = np.random.default_rng(5)
    random_world = WorldRandomOffset(9.0).distort(proposal, ctx).transform
    ctx.rng = np.random.default_rng(5)
    ox, oy = ctx.rng.uniform(-9.0, 9.0, size=2)
    moved = se2_compose(sender_world, random_world)
    assert moved[:2] == pytest.approx((receiver_world[0] + ox, receiver_world[1] + oy))


@pytest.mark.parametrize(
    ("attack", "validated"), [(ConstantOffset(9.0), True), (WorldConstantOffset(9.0), False)]
)
def test_two_byzantine_senders_facing_opposite_ways(attack: Attack, validated: bool) -> None:
    # Robots 1 and 2 attack; robot 1 faces east, robot 2 west. constant:9 in the sender frame
    # cancels around the triangle, R(a)(9, 9) + R(a + pi)(9, 9) = 0: a chance triangle
    # validates. Fixed in the world frame the two offsets add up to (18, 18) m: refused by the
    # gate, whatever the headings.
    from attack_harness import Swarm

    ctx = Swarm(3).nodes[0].proposer.attack_context()
    world: dict[int, Pose2] = {0: (0.0, 0.0, 0.5), 1: (1.0, 0.2, 0.0), 2: (0.4, 1.1, math.pi)}
    contract = LoopClosureContract(ContractParams(), (0, 1, 2))
    for sender, receiver in ((0, 1), (1, 2), (2, 0)):
        proposal = LoopClosureProposal(
            "s",
            sender,
            10,
            receiver,
            10,
            se2_between(world[sender], world[receiver]),
            sender_pose=world[sender],  # odometry frame = world frame (start pose identity)
            receiver_pose=world[receiver],
        )
        if sender != 0:
            proposal = attack.distort(proposal, ctx)
        contract.propose(proposal)
    statuses = {r.status for r in contract.records}
    assert statuses == ({Status.VALIDATED} if validated else {Status.PENDING})


@pytest.mark.parametrize("kind", ATTACK_KINDS)
def test_every_kind_is_documented(kind: str) -> None:
    assert f"``{kind}" in (attacks_module.__doc__ or "")
    assert f"`{kind}" in README.read_text()


def test_the_node_refuses_to_collude_outside_its_group(tmp_path: Path) -> None:
    from bftslam import cli
    from node import crypto
    from node.genesis import make_dev_genesis, save_genesis

    save_genesis(tmp_path / "g.json", make_dev_genesis(3))
    key = tmp_path / "k.json"
    crypto.save_key_file(key, crypto.make_key_file(0, crypto.dev_key(0)))
    argv = ["node", "--id", "0", "--genesis", str(tmp_path / "g.json"), "--key", str(key)]
    argv += ["--data", str(tmp_path / "d"), "--attack", "collude:2@1,2"]
    assert cli.main(argv) == 2
    assert not (tmp_path / "d").exists()
