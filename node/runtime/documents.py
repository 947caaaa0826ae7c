"""The JSON documents a node publishes: ``status`` (and the ``state`` query) and ``estimate``.

Inputs: the shared context (ledger, counters, clock), our neighbours and the pose graph.
Outputs: ``node.documents.NodeStatus`` (head, ledger figures, counters, with ``full`` every
contract record) and ``Estimate`` (the optimised map as ``PoseRow``s per robot and the loop
closures it used); their JSON shape is defined there. ``publish_status`` puts a status on
``robot/<us>/status``.
"""

from __future__ import annotations

import json
from typing import Any

from node.documents import Estimate, Head, LoopClosureRecord, LoopClosureRow, NodeStatus, PoseRow
from node.mapping.estimate import MapEstimate
from node.mapping.pose_graph import LoopClosureEdge, PoseGraph
from node.runtime.config import Mode
from node.runtime.context import NodeContext
from node.runtime.pose_graph_relay import pose_graph_summary
from node.runtime.proximity import Proximity


class Documents:
    """Builds and publishes the status and estimate documents of one node."""

    def __init__(self, ctx: NodeContext, proximity: Proximity, pose_graph: PoseGraph) -> None:
        self._ctx = ctx
        self._proximity = proximity
        self._pose_graph = pose_graph

    def status(self, full: bool) -> NodeStatus:
        """The status document published on ``status`` and served on ``state``."""
        ctx = self._ctx
        ledger = ctx.ledger
        head = ledger.head
        state = ledger.state
        contract = state.contract
        return NodeStatus(
            robot=ctx.robot,
            t=ctx.now,
            full=full,
            final=ctx.finished,
            mode=ctx.config.mode,
            attack=ctx.config.attack.spec if ctx.config.attack else None,
            head=Head(
                height=head.height, hash=head.hash.hex(), total_difficulty=head.total_difficulty
            ),
            state_root=state.state_root().hex(),
            balances=dict(contract.balances),
            reputation=dict(contract.reputation),
            neighbours=tuple(sorted(self._proximity.neighbours)),
            mempool=len(ledger.mempool_transactions()),
            counters=dict(sorted(ctx.counters.items())),
            pose_graph=dict(pose_graph_summary(self._pose_graph)),
            equivocations=len(ledger.equivocations),
            loop_closures=self._loop_closures() if full else None,
        )

    def status_json(self, full: bool) -> dict[str, Any]:
        """``status(full).to_json()``."""
        return self.status(full).to_json()

    def _loop_closures(self) -> tuple[LoopClosureRecord, ...]:
        ledger = self._ctx.ledger
        state = ledger.state
        out = []
        for r in state.contract.records:
            p = r.proposal
            tx_id, height = state.proposal_txs[r.index]
            validated_height = state.validated_at.get(r.index)
            validated_t = None
            if validated_height is not None:
                block = ledger.canonical_block(validated_height)
                if block is not None:
                    validated_t = block.header.timestamp_ms / 1000.0
            out.append(
                LoopClosureRecord(
                    index=r.index,
                    scene=p.scene,
                    sender=p.sender,
                    sender_keyframe=p.sender_keyframe,
                    receiver=p.receiver,
                    receiver_keyframe=p.receiver_keyframe,
                    transform=p.transform,
                    status=r.status.value,
                    security_level=r.security_level,
                    reason=r.reason.value if r.reason else None,
                    robot_sets=tuple(tuple(s) for s in sorted(sorted(s) for s in r.robot_sets)),
                    tx_id=tx_id.hex(),
                    block_height=height,
                    validated_height=validated_height,
                    validated_t=validated_t,
                )
            )
        return tuple(out)

    def publish_status(self, full: bool) -> None:
        """Publish ``status_json(full)`` on ``robot/<us>/status``."""
        self._ctx.publish("status", json.dumps(self.status_json(full)).encode())

    def estimate(
        self,
        estimate: MapEstimate,
        edges: list[LoopClosureEdge],
        mode: Mode | None = None,
        final: bool = False,
    ) -> Estimate:
        """The ``estimate`` document of an ``optimise_map`` result (poses ``[kf, x, y, th]``)."""
        ctx = self._ctx
        used = [edges[i] for i in estimate.used_loop_closures]
        return Estimate(
            robot=ctx.robot,
            t=ctx.now,
            mode=mode or ctx.config.mode,
            anchor=ctx.robot,
            poses={
                robot: tuple(PoseRow(kf, *pose) for kf, pose in sorted(poses.items()))
                for robot, poses in sorted(estimate.poses.items())
            },
            included=tuple(estimate.included_robots),
            excluded=tuple(estimate.excluded_robots),
            loop_closures=tuple(
                LoopClosureRow(
                    e.sender, e.sender_keyframe, e.receiver, e.receiver_keyframe, *e.transform
                )
                for e in used
            ),
            final=final,
            converged=estimate.converged,
            rejected_loop_closures=len(estimate.rejected_loop_closures),
            covariance_adjustments=dict(estimate.covariance_adjustments),
        )

    def estimate_json(
        self,
        estimate: MapEstimate,
        edges: list[LoopClosureEdge],
        mode: Mode | None = None,
        final: bool = False,
    ) -> dict[str, Any]:
        """``estimate(...).to_json()``."""
        return self.estimate(estimate, edges, mode, final).to_json()
