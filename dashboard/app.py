"""The dashboard's FastAPI application: ``create_app(read_model)``.

Routes (thin routers per resource in ``dashboard.routers``)::

    GET /                                         the HTML page (static/index.html)
    GET /healthz                                  liveness and ingestion counters
    GET /api/nodes                                every node: head, balance, reputation, ...
    GET /api/nodes/{id}                           one node
    GET /api/nodes/{id}/blocks?from_height&limit  the node's canonical chain (its last 200
                                                  blocks), ascending (limit 1..200)
    GET /api/nodes/{id}/blocks/{height_or_hash}   one of those blocks
    GET /api/nodes/{id}/transactions/{tx_id}      one transaction
    GET /api/nodes/{id}/loop-closures?status=     contract records of the latest full status
    GET /api/reputation?node=                     reputation and balances in a node's state
    GET /api/map?node=&max_points=                a node's map vs ground truth, with APE,
                                                  scenes and loop-closure edges
    GET /api/proximity                            the latest proximity graph
    GET /api/consensus                            do heads and state roots agree, forks seen
    GET /api/run                                  run metadata (Byzantine robots)

Every endpoint only reads; there is none that changes anything.

Unknown nodes, blocks and transactions are 404 with a ``detail``; invalid parameters 422. With
``token`` set, ``/api/*`` requires ``Authorization: Bearer <token>`` (the ``HTTPBearer`` scheme
of the OpenAPI document; 401 otherwise). The page asks for the token once and keeps it in the
tab's ``sessionStorage``; a link may carry it in its fragment, ``/#token=...``, which browsers
never send to the server.
"""

from __future__ import annotations

import contextlib
import logging
from collections.abc import AsyncIterator, Callable
from contextlib import AbstractContextManager, asynccontextmanager
from pathlib import Path
from typing import Any

from fastapi import Depends, FastAPI
from fastapi.responses import FileResponse
from fastapi.staticfiles import StaticFiles

from dashboard.deps import require_token
from dashboard.read_model import ReadModel
from dashboard.routers import consensus, health, maps, nodes, proximity, reputation, run

log = logging.getLogger("bftslam.dashboard")

STATIC = Path(__file__).parent / "static"

Resource = Callable[[], AbstractContextManager[Any]]
"""Opened when the app starts and closed when it stops (e.g. the live Zenoh feed)."""


def create_app(
    read_model: ReadModel, token: str | None = None, resources: tuple[Resource, ...] = ()
) -> FastAPI:
    """The dashboard app over ``read_model``; ``resources`` are entered by the lifespan."""

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        with contextlib.ExitStack() as stack:
            for resource in resources:
                stack.enter_context(resource())
            log.info("dashboard serving swarm %s", read_model.swarm or "(any)")
            yield

    app = FastAPI(
        title="bftslam dashboard",
        description="Live view of a bftslam swarm: chains, loop closures, reputation, maps.",
        version="1",
        lifespan=lifespan,
    )
    app.state.read_model = read_model
    app.state.token = token or None
    app.include_router(health.router)
    api = [Depends(require_token)] if app.state.token is not None else []
    for module in (nodes, reputation, maps, proximity, consensus, run):
        app.include_router(module.router, dependencies=api)
    app.mount("/static", StaticFiles(directory=STATIC), name="static")

    @app.get("/", include_in_schema=False)
    def index() -> FileResponse:
        return FileResponse(STATIC / "index.html", media_type="text/html")

    return app
