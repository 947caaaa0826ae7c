"""The loop-closure smart contract: pure, deterministic, no I/O, no clock, no threads.

Public API: ``LoopClosureContract``, ``LoopClosureProposal``, ``ContractParams``,
``elect_sender`` and the SE(2) functions in ``contracts.se2``.
"""

from contracts.election import elect_sender
from contracts.errors import ContractError, InvalidProposal
from contracts.loop_closure import (
    LoopClosureContract,
    LoopClosureRecord,
    ProposalOutcome,
    RefusalReason,
    Status,
    triangle_holds,
)
from contracts.params import ContractParams
from contracts.proposal import LoopClosureProposal, Vertex

__all__ = [
    "ContractError",
    "ContractParams",
    "InvalidProposal",
    "LoopClosureContract",
    "LoopClosureProposal",
    "LoopClosureRecord",
    "ProposalOutcome",
    "RefusalReason",
    "Status",
    "Vertex",
    "elect_sender",
    "triangle_holds",
]
