"""Pydantic models of the JSON views of blocks and transactions the dashboard serves.

Shapes follow ``node.wire.block_to_json`` / ``transaction_to_json``. The status and estimate
documents are ``node.documents.NodeStatus`` and ``Estimate`` (their one parser). Unknown extra
fields are kept (``extra="allow"``) so newer nodes still show.
"""

from __future__ import annotations

from typing import Any

from pydantic import BaseModel, ConfigDict, Field

from node.documents import LoopClosureStatus

__all__ = ["BlockDoc", "LoopClosureStatus", "TxDoc"]


class _Doc(BaseModel):
    model_config = ConfigDict(extra="allow", frozen=True, allow_inf_nan=False)


class TxDoc(_Doc):
    """A transaction's JSON view (``node.wire.transaction_to_json``)."""

    tx_id: str = Field(min_length=64, max_length=64)
    kind: int
    sender: int
    nonce: int
    signature: str
    proposal: dict[str, Any] | None = None
    payload_error: str | None = None
    payload: str | None = None


class BlockDoc(_Doc):
    """A block's JSON view (``node.wire.block_to_json``)."""

    hash: str = Field(min_length=64, max_length=64)
    height: int = Field(ge=0)
    parent_hash: str
    timestamp_ms: int
    signer: int
    difficulty: int
    tx_root: str
    state_root: str
    signature: str
    transactions: list[TxDoc]
