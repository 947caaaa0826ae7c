"""FastAPI dependencies: the read model of the app, the optional bearer token, node lookups."""

from __future__ import annotations

import hmac
from typing import Annotated

from fastapi import Depends, HTTPException, Path, Request, status
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer

from dashboard.read_model import NodeSnapshot, ReadModel


def get_read_model(request: Request) -> ReadModel:
    """The ``ReadModel`` given to ``create_app``."""
    model: ReadModel = request.app.state.read_model
    return model


ReadModelDep = Annotated[ReadModel, Depends(get_read_model)]


bearer = HTTPBearer(
    auto_error=False,  # our own 401 below, and none at all when no token is configured
    description="The dashboard's token (`bftslam dashboard --token`, "
    "$BFTSLAM_DASHBOARD_TOKEN), sent as `Authorization: Bearer <token>`.",
)
"""The security scheme of ``/api`` (OpenAPI: ``HTTPBearer``); never a query parameter, which
would end up in access logs and browser histories."""


def require_token(
    request: Request,
    credentials: Annotated[HTTPAuthorizationCredentials | None, Depends(bearer)],
) -> None:
    """With a token configured, demand ``Authorization: Bearer <token>``; 401 otherwise."""
    expected: str | None = request.app.state.token
    if expected is None:
        return
    given = None if credentials is None else credentials.credentials
    if given is None or not hmac.compare_digest(given.encode(), expected.encode()):
        raise HTTPException(
            status.HTTP_401_UNAUTHORIZED,
            detail="missing or wrong token",
            headers={"WWW-Authenticate": "Bearer"},
        )


NodeId = Annotated[int, Path(ge=0, le=99999, description="robot id")]


def get_node(node_id: NodeId, model: ReadModelDep) -> NodeSnapshot:
    """The node of the path, 404 when never heard of."""
    snapshot = model.node(node_id)
    if snapshot is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, detail=f"unknown node {node_id}")
    return snapshot


NodeDep = Annotated[NodeSnapshot, Depends(get_node)]


def reference_node(model: ReadModel, node: int | None) -> NodeSnapshot:
    """``node`` (404 when unknown) or, when ``None``, the node with a status at the highest head
    (lowest id on ties); 404 when no node has published a status yet."""
    if node is not None:
        snapshot = model.node(node)
        if snapshot is None:
            raise HTTPException(status.HTTP_404_NOT_FOUND, detail=f"unknown node {node}")
        return snapshot
    best: NodeSnapshot | None = None
    for s in model.nodes():
        if s.status is None:
            continue
        if best is None or _height(s) > _height(best):
            best = s
    if best is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, detail="no node has published a status")
    return best


def _height(s: NodeSnapshot) -> int:
    return s.status.head.height if s.status is not None else -1
