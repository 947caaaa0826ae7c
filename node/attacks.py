"""Byzantine behaviours, selected by the node flag ``--attack KIND[:PARAM][@GROUP]``.

An attack runs where real malicious firmware would: inside the node, on what it sends. Each is
an immutable value type (the parsed flag) with four hooks, which ``NodeRuntime`` calls at the
places where an honest node proposes, signs transactions and produces blocks:

=====================  ===========================================  ==========================
hook                   called                                       overridden by
=====================  ===========================================  ==========================
``distort``            on each own measurement, before signing it   constant, random, their
                                                                    -world variants, collude,
                                                                    swap
``after_transaction``  after each own proposal was signed and sent  replay, sybil
``before_block``       on each clock tick, before block production  spam, flood
``produce``            on each block the node built, before import  forge, equivocate
=====================  ===========================================  ==========================

A hook gets an ``AttackContext`` (the node's id, genesis, key, its ledger read-only, its seeded
``rng``, the simulated time, its counters and a private scratch ``memory`` owned by the runtime)
and returns the proposal to sign, an ``Injection`` (proposals the node signs with its own key and
next nonces; raw payloads it publishes as they are on its own keys) or a ``BlockPlan``. Attacks
never touch the runtime's state themselves, so the core stays sans-I/O and an attacked run stays
reproducible. What each kind does, and what the honest nodes do about it (``tests/attacks/``):

- ``constant:D``: adds ``+D`` metres to ``dx`` and ``dy`` (sender keyframe frame) of every
  proposal (thesis: ``D = 9``). Its triangles do not close: never validated.
- ``random:D``: adds independent ``U[-D, D]`` metres to ``dx`` and ``dy`` (thesis: ``D = 9``).
  Validated only through chance triangles.
- ``constant-world:D`` and ``random-world:D``: the same offsets fixed in the world frame, the
  thesis's literal "+9 m on x and y" (its loop closures were world-frame translations). The
  transform is in the sender keyframe's frame, so the world offset ``o`` enters it rotated,
  ``R(-h) o``, with ``h`` the sender keyframe's heading in the world as the attacker knows it:
  its starting heading (``AttackContext.start_pose``, ``NodeConfig.start_pose``: the in-process
  swarm and ``bftslam swarm`` give each robot its starting pose) plus its odometry heading
  ``sender_pose[2]`` (so up to its heading drift). Without a known start the robot's
  odometry frame is its world. Unlike ``constant:D`` (two attackers facing opposite ways
  cancel, ``R(a)(D, D) + R(a + pi)(D, D) = 0``), two ``constant-world`` offsets in one triangle
  add up: no chance triangle between them.
- ``collude:D@i,j,...``: a colluding group, the robots ``i, j, ...`` (every robot given the
  attack; ``bftslam swarm`` fills the group from its Byzantine ids, see ``with_group``). The
  colluder of rank ``r`` in the sorted group pretends that its whole trajectory is shifted by
  ``G_r = (r D, r D, 0)`` in its own odometry frame (rank 0, the *anchor*, is truthful about
  itself), and every colluder reports each measurement ``u -> v`` as the transform between the
  *claimed* poses, ``T' = A_u^-1 T A_v`` with ``A_x = P_x^-1 G_x P_x`` (``P_x``: the keyframe's
  pose in ``x``'s odometry frame, the measurement's ``sender_pose`` / ``receiver_pose``;
  ``A_x = I`` outside the group). Around any cycle the ``A`` cancel, so every triangle of three
  colluders closes (with the residual of the true measurements), and a triangle with an honest
  robot ``w`` closes only when ``w``'s honest edge points into the anchor. A distorted loop
  closure therefore reaches security level ``(colluders - 2) + (honest robots whose
  measurement of the anchor closes a triangle with it at that scene)``; a threshold above that
  stops the group: three colluders validate at threshold 1 and are stopped at 2; two colluders
  need one honest witness of the anchor to validate at 1, and two witnesses beat threshold 2.
  Witnesses are common where robots meet at the same scenes: in the simulated dense swarm
  (8 robots, 600 s) two colluders pass threshold 2 at level 3, because the contract takes no
  negative evidence (an honest measurement of a shifted colluder, which contradicts it, just
  never validates). Moderate ``D`` (default 2 m): the true residual is conjugated by ``A``,
  which adds about ``|A| x (rotation residual)`` of translation, so a large shift fails the
  gate on the rotation noise alone.
- ``spam[:R]``: on every clock tick, proposes up to ``R`` (default 64) fabricated loop closures
  (unique scenes ``spam-<robot>-<n>``, random receivers and transforms), as many as the ledger's
  nonce window admits and as long as its head balance minus the stakes of its pending proposals
  covers a stake. A fabricated edge never closes a triangle, so every stake is lost and the
  spam ends when the robot is broke, after ``initial_balance / stake`` proposals
  (``attack:spam_broke``); blocks stay within their limits and keep carrying honest
  transactions. With a zero stake spam is bounded only by ``R`` and the nonce window.
- ``sybil[:K]``: ``K`` fake identities (robot ids not in the genesis, keys derived from the
  node's own) each sign a proposal backing every proposal of the node, and one more copy
  impersonates another authority with a fake key. Honest nodes drop them before the contract
  sees them: ``tx:unknown_sender`` and ``tx:bad_signature``, counted.
- ``forge``: publishes, instead of each block it builds, two forgeries of it: one with a
  corrupted signature and one with a false state root, correctly signed. Honest nodes drop them
  (``block:bad_signature``; ``block:bad_state_root`` after re-executing the block) and the slot
  passes to out-of-turn signers.
- ``equivocate``: signs two different blocks at each height it produces, the real one and an
  empty twin 1 ms later, and imports and publishes both. Both are valid: honest nodes keep one
  on the canonical chain by fork choice (equal difficulty, lower hash), record the evidence
  (``Ledger.equivocations``: height, signer and both hashes, both blocks kept in the tree;
  ``equivocations`` in the status), and the transactions of the losing twin return to the
  mempool.
- ``replay[:K]``: with each own proposal, re-publishes ``K`` (default 8) old transactions of the
  canonical chain byte for byte and re-signs one of its own earlier proposals with a fresh
  nonce. Honest nodes refuse the former by nonce (``tx:replay``, also in
  ``Ledger.rejected_txs``) and the contract refuses the latter (``RefusalReason.REPLAY``: no
  stake, no reward).
- ``swap[:K]``: binds a real scene descriptor to the wrong keyframe: the sender keyframe of
  each proposal becomes an earlier anchor keyframe of the robot at the same scene when it has
  one, else the keyframe ``K`` (default 9) before. The swapped vertex either meets no other
  robot's edge at the scene (no triangle: it stays pending) or meets the edges of the earlier
  visit, and then the cycle residual is the displacement between the two visits: refused by
  the geometric gate unless the two keyframes coincide within its tolerances (0.5 m,
  0.08 rad), when the edge is as good as true.
- ``flood[:R]``: resource floods with the node's valid key (issue 12): on every clock tick,
  ``R`` (default 8) each of signed transactions at random nonces of its window (many per
  nonce), blocks with a false state root on random canonical parents, valid empty twins on
  them, and full pose-graph chunks at random first keyframes. Honest nodes stay bounded
  (``docs/security.md``): ``tx:nonce_taken|nonce_too_far``, ``block:bad_state_root`` (at most a
  checkpoint interval of re-execution each), ``block:equivocation_cap``, evidence of the twins
  on chain, ``posegraph:too_far``.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any, ClassVar

import numpy as np

from contracts import LoopClosureProposal, Status
from contracts.se2 import IDENTITY, Pose2, se2_compose, se2_inverse
from node import consensus, crypto
from node.block import EMPTY_ROOT, Block, BlockHeader
from node.errors import NodeError
from node.genesis import Genesis
from node.ledger import Ledger
from node.transaction import Transaction, make_proposal_tx
from node.wire import MAX_CHUNK_KEYFRAMES, PoseGraphChunk

ATTACK_KINDS = (
    "constant",
    "constant-world",
    "random",
    "random-world",
    "collude",
    "spam",
    "sybil",
    "forge",
    "equivocate",
    "replay",
    "swap",
    "flood",
)
MAX_COUNT = 256
"""Upper bound of the count parameters (spam rate, sybils, replayed transactions)."""


class AttackError(NodeError):
    """An ``--attack`` specification that cannot be parsed."""


@dataclass
class AttackContext:
    """What a hook may read and use; built by the runtime for each call.

    ``ledger`` is the node's own and must not be changed; ``next_nonce`` is the nonce of the
    node's next own transaction; ``memory`` is the attack's scratch state across calls (owned by
    the runtime, empty at start); ``counters`` are the node's counters (``attack:*`` by
    convention).
    """

    robot: int
    genesis: Genesis
    seed: bytes
    ledger: Ledger
    rng: np.random.Generator
    now: float
    next_nonce: int
    memory: dict[str, Any]
    counters: Counter[str]
    start_pose: Pose2 = IDENTITY
    """The robot's starting pose in the world frame as it knows it (``NodeConfig.start_pose``;
    identity when unknown: its odometry frame is then its world)."""


@dataclass(frozen=True, slots=True)
class Injection:
    """What a hook adds to the node's output.

    ``proposals`` are signed by the node with its own key and next nonces, admitted to its
    mempool and gossiped like its honest ones; ``payloads`` are ``(topic, bytes)`` published as
    they are on the node's own key of ``topic`` (never admitted to its own ledger).
    """

    proposals: tuple[LoopClosureProposal, ...] = ()
    payloads: tuple[tuple[str, bytes], ...] = ()


NOTHING = Injection()


@dataclass(frozen=True, slots=True)
class BlockPlan:
    """What to do with a block the node built: ``keep`` are imported and published like an
    honest block (in order), ``forged`` are only published."""

    keep: tuple[Block, ...] = ()
    forged: tuple[Block, ...] = ()


class Attack:
    """Base of every attack: honest at every hook; subclasses override what they need."""

    __slots__ = ()
    kind: ClassVar[str] = ""
    spec: str
    """The ``--attack`` text that built it."""

    def distort(self, proposal: LoopClosureProposal, ctx: AttackContext) -> LoopClosureProposal:
        """The proposal the node signs instead of its measured ``proposal``."""
        return proposal

    def after_transaction(self, tx: Transaction, ctx: AttackContext) -> Injection:
        """Extra output after the node signed and sent its own proposal ``tx``."""
        return NOTHING

    def before_block(self, ctx: AttackContext) -> Injection:
        """Extra output on a clock tick, before the node considers producing a block."""
        return NOTHING

    def produce(self, block: Block, ctx: AttackContext) -> BlockPlan:
        """What becomes of ``block``, just built and signed by the node on its head."""
        return BlockPlan(keep=(block,))


# -- proposals -----------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class ConstantOffset(Attack):
    """``+offset`` metres on ``dx`` and ``dy``."""

    kind: ClassVar[str] = "constant"
    offset: float
    spec: str = ""

    def distort(self, proposal: LoopClosureProposal, ctx: AttackContext) -> LoopClosureProposal:
        """Shift the measured translation by ``(offset, offset)``."""
        dx, dy, dtheta = proposal.transform
        return replace(proposal, transform=(dx + self.offset, dy + self.offset, dtheta))


@dataclass(frozen=True, slots=True)
class RandomOffset(Attack):
    """Independent ``U[-bound, bound]`` metres on ``dx`` and ``dy``."""

    kind: ClassVar[str] = "random"
    bound: float
    spec: str = ""

    def distort(self, proposal: LoopClosureProposal, ctx: AttackContext) -> LoopClosureProposal:
        """Shift the measured translation by a uniform random vector."""
        ox, oy = ctx.rng.uniform(-self.bound, self.bound, size=2)
        dx, dy, dtheta = proposal.transform
        return replace(proposal, transform=(dx + float(ox), dy + float(oy), dtheta))


def world_offset(proposal: LoopClosureProposal, ctx: AttackContext, ox: float, oy: float) -> Pose2:
    """``proposal``'s transform with the world-frame offset ``(ox, oy)`` added to its
    translation: ``t + R(-h) (ox, oy)``, ``h`` = start heading + the sender keyframe's odometry
    heading (``sender_pose``; the start heading alone without one)."""
    heading = ctx.start_pose[2] + (proposal.sender_pose[2] if proposal.sender_pose else 0.0)
    c, s = math.cos(heading), math.sin(heading)
    dx, dy, dtheta = proposal.transform
    return (dx + c * ox + s * oy, dy - s * ox + c * oy, dtheta)


@dataclass(frozen=True, slots=True)
class WorldConstantOffset(Attack):
    """``+offset`` metres on world ``x`` and ``y`` (the thesis's literal attack)."""

    kind: ClassVar[str] = "constant-world"
    offset: float
    spec: str = ""

    def distort(self, proposal: LoopClosureProposal, ctx: AttackContext) -> LoopClosureProposal:
        """Shift the receiver's claimed world position by ``(offset, offset)``."""
        return replace(proposal, transform=world_offset(proposal, ctx, self.offset, self.offset))


@dataclass(frozen=True, slots=True)
class WorldRandomOffset(Attack):
    """Independent ``U[-bound, bound]`` metres on world ``x`` and ``y``."""

    kind: ClassVar[str] = "random-world"
    bound: float
    spec: str = ""

    def distort(self, proposal: LoopClosureProposal, ctx: AttackContext) -> LoopClosureProposal:
        """Shift the receiver's claimed world position by a uniform random vector."""
        ox, oy = ctx.rng.uniform(-self.bound, self.bound, size=2)
        return replace(proposal, transform=world_offset(proposal, ctx, float(ox), float(oy)))


@dataclass(frozen=True, slots=True)
class Collude(Attack):
    """A colluding ``group`` (sorted robot ids) claiming rank-wise shifted trajectories."""

    kind: ClassVar[str] = "collude"
    distortion: float
    group: tuple[int, ...]
    spec: str = ""

    def claimed_shift(self, robot: int) -> Pose2:
        """``G`` of ``robot``: ``(r D, r D, 0)`` for rank ``r`` in the group, else identity."""
        if robot not in self.group:
            return IDENTITY
        offset = self.group.index(robot) * self.distortion
        return (offset, offset, 0.0)

    def vertex_shift(self, robot: int, pose: Pose2 | None) -> Pose2:
        """``A = P^-1 G P``: the claimed shift of a keyframe at ``pose`` in its body frame."""
        shift = self.claimed_shift(robot)
        if shift == IDENTITY:
            return IDENTITY
        p = pose if pose is not None else IDENTITY
        return se2_compose(se2_compose(se2_inverse(p), shift), p)

    def distort(self, proposal: LoopClosureProposal, ctx: AttackContext) -> LoopClosureProposal:
        """Report ``A_u^-1 T A_v``, the transform between the claimed keyframe poses."""
        p = proposal
        a_u = self.vertex_shift(p.sender, p.sender_pose)
        a_v = self.vertex_shift(p.receiver, p.receiver_pose)
        transform = se2_compose(se2_compose(se2_inverse(a_u), p.transform), a_v)
        return replace(
            p,
            transform=transform,
            sender_pose=_claimed(self.claimed_shift(p.sender), p.sender_pose),
            receiver_pose=_claimed(self.claimed_shift(p.receiver), p.receiver_pose),
        )


def _claimed(shift: Pose2, pose: Pose2 | None) -> Pose2 | None:
    return None if pose is None else se2_compose(shift, pose)


@dataclass(frozen=True, slots=True)
class Swap(Attack):
    """The sender keyframe replaced by an earlier anchor of the scene, or ``offset`` before."""

    kind: ClassVar[str] = "swap"
    offset: int
    spec: str = ""

    def distort(self, proposal: LoopClosureProposal, ctx: AttackContext) -> LoopClosureProposal:
        """Bind the proposal's (real) scene to another keyframe of the sender."""
        anchors: dict[str, list[int]] = ctx.memory.setdefault("swap_anchors", {})
        seen = anchors.setdefault(proposal.scene, [])
        kf = proposal.sender_keyframe
        earlier = [k for k in seen if k != kf]
        if kf not in seen:
            seen.append(kf)
            del seen[:-8]
        if earlier:
            wrong = earlier[-1]
        else:
            wrong = kf - self.offset if kf > self.offset else kf + self.offset
        ctx.counters["attack:swapped"] += 1
        return replace(proposal, sender_keyframe=wrong)


# -- transactions --------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class Spam(Attack):
    """Fabricated proposals as fast as the nonce window admits, until broke."""

    kind: ClassVar[str] = "spam"
    rate: int
    spec: str = ""

    def before_block(self, ctx: AttackContext) -> Injection:
        """Up to ``rate`` fabricated proposals the node can still pay a stake for."""
        others = [r for r in ctx.genesis.authority_ids if r != ctx.robot]
        state = ctx.ledger.state
        pending = max(0, ctx.next_nonce - state.next_nonce(ctx.robot))
        count = min(self.rate, ctx.ledger.max_nonce_ahead + 1 - pending)
        stake = ctx.genesis.contract_params.stake
        if stake > 0:
            spendable = state.contract.balances.get(ctx.robot, 0) - stake * pending
            count = min(count, spendable // stake)
            if spendable < stake and pending == 0 and "spam_broke" not in ctx.memory:
                ctx.memory["spam_broke"] = ctx.now
                ctx.counters["attack:spam_broke"] = 1
        if count <= 0 or not others:
            return NOTHING
        first = ctx.memory.get("spam_sent", 0)
        ctx.memory["spam_sent"] = first + count
        ctx.counters["attack:spam_proposals"] += count
        proposals = []
        for n in range(first, first + count):
            dx, dy, dtheta = (float(v) for v in ctx.rng.uniform(-3.0, 3.0, size=3))
            receiver = others[int(ctx.rng.integers(len(others)))]
            proposals.append(
                LoopClosureProposal(
                    f"spam-{ctx.robot}-{n}", ctx.robot, n, receiver, n, (dx, dy, dtheta)
                )
            )
        return Injection(proposals=tuple(proposals))


@dataclass(frozen=True, slots=True)
class Sybil(Attack):
    """``count`` fake identities backing every proposal, plus one impersonation."""

    kind: ClassVar[str] = "sybil"
    count: int
    spec: str = ""

    def identities(self, ctx: AttackContext) -> list[int]:
        """Robot ids not in the genesis, distinct for every attacker (cached)."""
        ids: list[int] | None = ctx.memory.get("sybil_ids")
        if ids is None:
            skip = (ctx.genesis.index_of(ctx.robot) or 0) * self.count
            free = (r for r in range(0xFFFF, -1, -1) if not ctx.genesis.is_authority(r))
            ids = [r for _, r in zip(range(skip + self.count), free, strict=False)][skip:]
            ctx.memory["sybil_ids"] = ids
        return ids

    def after_transaction(self, tx: Transaction, ctx: AttackContext) -> Injection:
        """Proposals by the fake identities and one by a real authority under a fake key."""
        proposal = tx.proposal()
        nonces: dict[int, int] = ctx.memory.setdefault("sybil_nonces", {})
        payloads = []
        others = [r for r in ctx.genesis.authority_ids if r != ctx.robot]
        victims = others[:1]
        for i, signer in enumerate([*self.identities(ctx), *victims]):
            fake_seed = crypto.sha256(b"bftslam-sybil:" + ctx.seed + i.to_bytes(2, "big"))
            backing = LoopClosureProposal(
                proposal.scene,
                signer,
                int(ctx.rng.integers(0, 1 << 20)),
                ctx.robot,
                proposal.sender_keyframe,
                (0.0, 0.0, 0.0),
                proposal.covariance,
            )
            nonce = nonces.get(signer, ctx.ledger.state.next_nonce(signer))
            nonces[signer] = nonce + 1
            fake = make_proposal_tx(ctx.genesis, fake_seed, signer, nonce, backing)
            payloads.append(("tx", fake.encode()))
        ctx.counters["attack:sybil_txs"] += len(payloads)
        return Injection(payloads=tuple(payloads))


@dataclass(frozen=True, slots=True)
class Replay(Attack):
    """Old transactions re-sent verbatim, and an old own proposal re-signed."""

    kind: ClassVar[str] = "replay"
    count: int
    spec: str = ""

    def after_transaction(self, tx: Transaction, ctx: AttackContext) -> Injection:
        """Up to ``count`` transactions of the latest 64 canonical blocks, and one re-proposal."""
        ledger = ctx.ledger
        old: list[Transaction] = []
        height = ledger.head.height
        while height >= 1 and len(old) < self.count and ledger.head.height - height < 64:
            block = ledger.canonical_block(height)
            if block is not None:
                old.extend(block.transactions[: self.count - len(old)])
            height -= 1
        own = [
            r.proposal
            for r in ledger.state.contract.records
            if r.proposal.sender == ctx.robot and r.status is not Status.REFUSED
        ]
        again: tuple[LoopClosureProposal, ...] = ()
        if own:
            index = ctx.memory.get("replay_next", 0)
            ctx.memory["replay_next"] = index + 1
            again = (own[index % len(own)],)
        ctx.counters["attack:replayed_txs"] += len(old)
        ctx.counters["attack:replayed_proposals"] += len(again)
        return Injection(proposals=again, payloads=tuple(("tx", t.encode()) for t in old))


# -- blocks --------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class Forge(Attack):
    """Forgeries (bad signature, false state root) instead of the real block."""

    kind: ClassVar[str] = "forge"
    spec: str = ""

    def produce(self, block: Block, ctx: AttackContext) -> BlockPlan:
        """Two forgeries of ``block``, once per height; the real block is dropped."""
        if ctx.memory.get("forged_height") == block.height:
            return BlockPlan()
        ctx.memory["forged_height"] = block.height
        h = block.header
        bad_signature = replace(h, signature=bytes([h.signature[0] ^ 0x01]) + h.signature[1:])
        false_root = crypto.sha256(b"bftslam-forged-state:" + h.state_root)
        bad_root = replace(h, state_root=false_root, signature=bytes(64)).signed(ctx.seed)
        ctx.counters["attack:forged_blocks"] += 2
        return BlockPlan(
            forged=(Block(bad_signature, block.transactions), Block(bad_root, block.transactions))
        )


@dataclass(frozen=True, slots=True)
class Equivocate(Attack):
    """Two signed blocks at every height it produces: the real one and an empty twin."""

    kind: ClassVar[str] = "equivocate"
    spec: str = ""

    def produce(self, block: Block, ctx: AttackContext) -> BlockPlan:
        """``block`` and its empty twin (same height and parent, 1 ms later), both kept."""
        h = block.header
        twin = BlockHeader(
            version=h.version,
            chain_id=h.chain_id,
            height=h.height,
            parent_hash=h.parent_hash,
            timestamp_ms=h.timestamp_ms + 1,
            signer=h.signer,
            difficulty=h.difficulty,
            tx_root=EMPTY_ROOT,
            state_root=ctx.ledger.state.state_root(),  # the head's: no transaction executed
        ).signed(ctx.seed)
        ctx.counters["attack:equivocations"] += 1
        return BlockPlan(keep=(block, Block(twin, ())))


@dataclass(frozen=True, slots=True)
class Flood(Attack):
    """Transactions, bad and twin blocks and chunks as fast as the clock ticks (module doc)."""

    kind: ClassVar[str] = "flood"
    rate: int
    spec: str = ""

    def before_block(self, ctx: AttackContext) -> Injection:
        """``rate`` of each flood message, signed with the node's key."""
        g, ledger, rng = ctx.genesis, ctx.ledger, ctx.rng
        others = [r for r in g.authority_ids if r != ctx.robot] or [ctx.robot]
        tick = ctx.memory.get("flood_ticks", 0)
        ctx.memory["flood_ticks"] = tick + 1
        payloads: list[tuple[str, bytes]] = []
        base = ledger.state.next_nonce(ctx.robot)
        for i in range(self.rate):
            nonce = base + int(rng.integers(0, 2 * ledger.max_nonce_ahead + 1))
            proposal = LoopClosureProposal(
                f"flood-{ctx.robot}-{tick}-{i}", ctx.robot, 1, others[i % len(others)], 2,
                (1.0, 0.0, 0.0),
            )  # fmt: skip
            payloads.append(
                ("tx", make_proposal_tx(g, ctx.seed, ctx.robot, nonce, proposal).encode())
            )
            parent = ledger.canonical_block(int(rng.integers(0, ledger.head.height + 1)))
            if parent is not None:
                for root in (bytes(rng.bytes(32)), parent.header.state_root):
                    header = BlockHeader(
                        version=parent.header.version,
                        chain_id=g.genesis_hash,
                        height=parent.height + 1,
                        parent_hash=parent.hash,
                        timestamp_ms=parent.header.timestamp_ms + g.block_period_ms + 1 + i,
                        signer=ctx.robot,
                        difficulty=consensus.expected_difficulty(g, parent.height + 1, ctx.robot),
                        tx_root=EMPTY_ROOT,
                        state_root=root,
                    ).signed(ctx.seed)
                    payloads.append(("block", Block(header, ()).encode()))
            first = int(rng.integers(1, 2**32 - MAX_CHUNK_KEYFRAMES))
            chunk = PoseGraphChunk(g.genesis_hash, ctx.robot, first, _FLOOD_ENTRIES)
            payloads.append(("posegraph", chunk.signed(ctx.seed).encode()))
        ctx.counters["attack:flood_messages"] += len(payloads)
        return Injection(payloads=tuple(payloads))


_FLOOD_ENTRIES = (
    ((0.5, 0.0, 0.0), (0.01, 0.0, 0.0, 0.0, 0.01, 0.0, 0.0, 0.0, 0.001)),
) * MAX_CHUNK_KEYFRAMES


# -- parsing -------------------------------------------------------------------------------------

_DEFAULTS: dict[str, float] = {
    "constant": 9.0,
    "constant-world": 9.0,
    "random": 9.0,
    "random-world": 9.0,
    "collude": 2.0,
    "spam": 64,
    "sybil": 3,
    "replay": 8,
    "swap": 9,
    "flood": 8,
}


def parse_attack(spec: str | None, group: Sequence[int] | None = None) -> Attack | None:
    """Parse ``KIND[:PARAM][@GROUP]``; ``None``, ``""`` and ``"none"`` mean honest.

    ``GROUP`` (``collude`` only) is a comma-separated list of robot ids; ``group`` supplies it
    when the text has none. Raises ``AttackError`` with a one-line reason.
    """
    if spec is None or spec in ("", "none"):
        return None
    text, at, group_text = spec.partition("@")
    kind, colon, param = text.partition(":")
    if kind not in ATTACK_KINDS:
        raise AttackError(f"unknown attack {kind!r}; known: {', '.join(ATTACK_KINDS)}")
    if kind in ("forge", "equivocate"):
        if colon or at:
            raise AttackError(f"attack {spec!r}: {kind} takes no parameter")
        return Forge(spec) if kind == "forge" else Equivocate(spec)
    if at and kind != "collude":
        raise AttackError(f"attack {spec!r}: only collude takes a group")
    value = _parameter(spec, kind, param)
    if kind == "constant":
        return ConstantOffset(value, spec)
    if kind == "random":
        return RandomOffset(value, spec)
    if kind == "constant-world":
        return WorldConstantOffset(value, spec)
    if kind == "random-world":
        return WorldRandomOffset(value, spec)
    if kind == "collude":
        return Collude(value, _group(spec, group_text if at else None, group), spec)
    count, low = int(value), (1 if kind == "swap" else 0)
    if count != value or not low <= count <= MAX_COUNT:
        raise AttackError(f"attack {spec!r}: parameter must be an integer in {low}..{MAX_COUNT}")
    if kind == "spam":
        return Spam(count, spec)
    if kind == "sybil":
        return Sybil(count, spec)
    if kind == "replay":
        return Replay(count, spec)
    if kind == "flood":
        return Flood(count, spec)
    return Swap(count, spec)


def _parameter(spec: str, kind: str, param: str) -> float:
    try:
        value = float(param) if param else _DEFAULTS[kind]
    except ValueError:
        raise AttackError(f"attack {spec!r}: parameter {param!r} is not a number") from None
    if not np.isfinite(value) or value < 0:
        raise AttackError(f"attack {spec!r}: parameter must be a finite number >= 0")
    return value


def _group(spec: str, text: str | None, default: Sequence[int] | None) -> tuple[int, ...]:
    if text is not None:
        try:
            ids = [int(part) for part in text.split(",")]
        except ValueError:
            raise AttackError(f"attack {spec!r}: group must be robot ids like @5,6,7") from None
    elif default is not None:
        ids = list(default)
    else:
        raise AttackError(f"attack {spec!r}: collude needs its group, e.g. {spec}@5,6,7")
    group = tuple(sorted(set(ids)))
    if len(group) < 2 or not all(0 <= r <= 0xFFFF for r in group):
        raise AttackError(f"attack {spec!r}: a group holds at least two robot ids in 0..65535")
    return group


def with_group(spec: str, group: Sequence[int]) -> str:
    """``spec`` with ``@group`` appended when it is a ``collude`` attack without a group.

    Launchers call it with their Byzantine ids so that ``collude:D`` means "the Byzantine robots
    collude"; any other spec is returned unchanged.
    """
    if spec.partition(":")[0].partition("@")[0] != "collude" or "@" in spec:
        return spec
    return f"{spec}@{','.join(str(r) for r in sorted(group))}"
