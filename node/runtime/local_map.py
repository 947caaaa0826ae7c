"""This node's map: which loop closures its mode admits, and the optimisation it publishes.

Inputs: the ledger's contract records and mempool (through the context), the node's pose graph
and the injected ``Optimiser`` (``node.runtime.ports``; the drivers pass
``node.mapping.pgo.optimise``). Outputs: ``optimise_map(mode) -> (MapEstimate, edges)``, pure in
the node's state, and ``publish_estimate(final)``, which optimises in the node's own mode and
publishes the ``estimate`` document (``Documents.estimate_json``) on ``robot/<us>/estimate``,
keeping it as ``latest_estimate_json``.
"""

from __future__ import annotations

import json
from collections.abc import Collection, Iterable
from typing import Any

from contracts import LoopClosureContract, LoopClosureProposal, Status
from node.errors import DecodeError
from node.mapping.estimate import MapEstimate
from node.mapping.pose_graph import LoopClosureEdge, PoseGraph
from node.runtime.config import ROBUST_MODES, Mode
from node.runtime.context import NodeContext
from node.runtime.documents import Documents
from node.runtime.ports import Optimiser


class LocalMap:
    """Optimises one node's pose graph with the loop closures its mode lets in."""

    def __init__(
        self,
        ctx: NodeContext,
        pose_graph: PoseGraph,
        optimiser: Optimiser,
        documents: Documents,
    ) -> None:
        self._ctx = ctx
        self._pose_graph = pose_graph
        self._optimise = optimiser
        self._documents = documents
        self.estimate: MapEstimate | None = None
        self.latest_estimate_json: dict[str, Any] | None = None

    def flagged_senders(self) -> frozenset[int]:
        """``flagged_senders`` of the node's contract."""
        return flagged_senders(self._ctx.ledger.state.contract)

    def map_inputs(self, mode: Mode | None = None) -> tuple[list[LoopClosureProposal], set[int]]:
        """The loop closures ``mode`` (default: this node's) lets into its map, and the indices
        of those it trusts as known inliers: ``select_loop_closures`` over the contract of the
        node's canonical chain and its mempool."""
        ctx = self._ctx
        mempool = []
        for tx in ctx.ledger.mempool_transactions():
            try:
                mempool.append(tx.proposal())
            except DecodeError:
                continue
        return select_loop_closures(
            ctx.ledger.state.contract, mode or ctx.config.mode, mempool, self.flagged_senders()
        )

    def usable_loop_closures(self, mode: Mode | None = None) -> list[LoopClosureProposal]:
        """The loop closures ``mode`` (default: this node's) lets into its map (``map_inputs``)."""
        return self.map_inputs(mode)[0]

    def optimise_map(self, mode: Mode | None = None) -> tuple[MapEstimate, list[LoopClosureEdge]]:
        """Optimise this node's pose graph as ``mode`` (default: this node's) would.

        Returns the estimate and the loop-closure edges it was given (``used_loop_closures``
        index them): the usable proposals, then ``config.prior_loop_closures``. ``secured`` and
        ``gnc`` solve with GNC-TLS (``secured`` with its validated loop closures as known
        inliers), ``contract-only`` and ``unsecured`` with plain Levenberg-Marquardt. Pure in the
        node's state, so an experiment may ask for every mode at the end of one run. Raises
        ``RuntimeError`` / ``ValueError`` from the optimiser (GTSAM).
        """
        config = self._ctx.config
        mode = mode or config.mode
        proposals, known_inliers = self.map_inputs(mode)
        edges = [LoopClosureEdge.from_proposal(p) for p in proposals]
        edges.extend(config.prior_loop_closures)
        estimate = self._optimise(
            self._pose_graph,
            edges,
            anchor_robot=self._ctx.robot,
            robust="gnc" if mode in ROBUST_MODES else "none",
            known_inliers=known_inliers,
        )
        return estimate, edges

    def publish_estimate(self, final: bool) -> None:
        """Optimise in our own mode and publish the estimate; a failure, or a solve that did not
        converge (``MapEstimate.converged``), is counted as a drop and publishes nothing. Loop
        closures left out and covariances clamped for their covariance are counted
        (``pgo:covariance_*``, ``pgo:odometry_*``, ``pgo:loop_closure_*``)."""
        ctx = self._ctx
        try:
            estimate, edges = self.optimise_map()
        except (RuntimeError, ValueError) as exc:  # GTSAM raises RuntimeError subclasses
            ctx.drop("pgo:failed", str(exc))
            return
        for reason in estimate.rejected_loop_closures.values():
            ctx.counters[f"pgo:{reason}"] += 1
        for what, count in estimate.covariance_adjustments.items():
            ctx.counters[f"pgo:{what}"] += count
        if not estimate.converged:  # refused: the last converged map stays published
            ctx.drop("pgo:not_converged", f"error {estimate.final_error:.3g}")
            return
        self.estimate = estimate
        ctx.counters["pgo_runs"] += 1
        self.latest_estimate_json = self._documents.estimate_json(estimate, edges, final=final)
        ctx.publish("estimate", json.dumps(self.latest_estimate_json).encode())


def flagged_senders(contract: LoopClosureContract) -> frozenset[int]:
    """Senders the contract flags as inconsistent (``LoopClosureContract.flagged_senders``, from
    its negative evidence); empty while the contract keeps no such evidence."""
    flagged = getattr(contract, "flagged_senders", None)
    return frozenset(flagged()) if callable(flagged) else frozenset()


def select_loop_closures(
    contract: LoopClosureContract,
    mode: Mode,
    mempool: Iterable[LoopClosureProposal] = (),
    flagged: Collection[int] = frozenset(),
) -> tuple[list[LoopClosureProposal], set[int]]:
    """The loop closures ``mode`` lets into a map, and the indices of those it trusts.

    ``secured``: the contract's validated loop closures (the known inliers, indices
    ``0..v-1``), then its pending ones and those still in ``mempool``, none of a ``flagged``
    sender. ``contract-only``: the
    validated ones. ``unsecured`` and ``gnc``: every proposal (on chain and not refused, or
    refused only by the contract's negative evidence, then ``mempool``). Pure: nodes and the
    dataset replay (``bftslam.experiment.dataset``) share it.
    """
    if mode == "contract-only":
        return [r.proposal for r in contract.records if r.status is Status.VALIDATED], set()
    if mode == "secured":
        kept = [r for r in contract.records if r.proposal.sender not in flagged]
        validated = _unique(r.proposal for r in kept if r.status is Status.VALIDATED)
        keys = {p.edge_key for p in validated}
        pending = _unique(
            r.proposal
            for r in kept
            if r.status is Status.PENDING and r.proposal.edge_key not in keys
        )
        keys |= {p.edge_key for p in pending}
        # Proposals still in the mempool are pending too (the newest keyframes' closures).
        waiting = _unique(p for p in mempool if p.sender not in flagged and p.edge_key not in keys)
        return [*validated, *pending, *waiting], set(range(len(validated)))
    proposals = [r.proposal for r in contract.records if r.measured]
    return _unique([*proposals, *mempool]), set()


def _unique(proposals: Iterable[LoopClosureProposal]) -> list[LoopClosureProposal]:
    """``proposals`` without repeated edges (the first of each ``edge_key``), in order."""
    seen: set[Any] = set()
    out = []
    for p in proposals:
        if p.edge_key not in seen:
            seen.add(p.edge_key)
            out.append(p)
    return out
