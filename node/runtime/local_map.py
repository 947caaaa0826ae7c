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
from typing import Any

from contracts import LoopClosureProposal, Status
from node.errors import DecodeError
from node.mapping.estimate import MapEstimate
from node.mapping.pose_graph import LoopClosureEdge, PoseGraph
from node.runtime.config import Mode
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

    def usable_loop_closures(self, mode: Mode | None = None) -> list[LoopClosureProposal]:
        """The loop closures ``mode`` (default: this node's) lets into its map.

        ``secured``: validated by the contract on the canonical chain. ``unsecured`` and ``gnc``:
        every proposal the node knows (on chain and not refused, or refused only by the
        contract's negative evidence, or in the mempool).
        """
        ctx = self._ctx
        contract = ctx.ledger.state.contract
        if (mode or ctx.config.mode) == "secured":
            return [r.proposal for r in contract.records if r.status is Status.VALIDATED]
        seen = set()
        out = []
        for r in contract.records:
            if r.measured and r.proposal.edge_key not in seen:
                seen.add(r.proposal.edge_key)
                out.append(r.proposal)
        for tx in ctx.ledger.mempool_transactions():
            try:
                p = tx.proposal()
            except DecodeError:
                continue
            if p.edge_key not in seen:
                seen.add(p.edge_key)
                out.append(p)
        return out

    def optimise_map(self, mode: Mode | None = None) -> tuple[MapEstimate, list[LoopClosureEdge]]:
        """Optimise this node's pose graph as ``mode`` (default: this node's) would.

        Returns the estimate and the loop-closure edges it was given (``used_loop_closures``
        index them): the usable proposals, then ``config.prior_loop_closures``. Pure in the
        node's state, so an experiment may ask for every mode at the end of one run. Raises
        ``RuntimeError`` / ``ValueError`` from the optimiser (GTSAM).
        """
        config = self._ctx.config
        mode = mode or config.mode
        edges = [LoopClosureEdge.from_proposal(p) for p in self.usable_loop_closures(mode)]
        edges.extend(config.prior_loop_closures)
        estimate = self._optimise(
            self._pose_graph,
            edges,
            anchor_robot=self._ctx.robot,
            robust="gnc" if mode == "gnc" else "none",
        )
        return estimate, edges

    def publish_estimate(self, final: bool) -> None:
        """Optimise in our own mode and publish the estimate; a failure is counted as a drop."""
        ctx = self._ctx
        try:
            estimate, edges = self.optimise_map()
        except (RuntimeError, ValueError) as exc:  # GTSAM raises RuntimeError subclasses
            ctx.drop("pgo:failed", str(exc))
            return
        self.estimate = estimate
        ctx.counters["pgo_runs"] += 1
        self.latest_estimate_json = self._documents.estimate_json(estimate, edges, final=final)
        ctx.publish("estimate", json.dumps(self.latest_estimate_json).encode())
