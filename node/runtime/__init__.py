"""The node runtime: one robot's whole service as a single-threaded, sans-I/O state machine.

``NodeRuntime`` (``router.py``) routes each input to the component that owns it and schedules
the periodic work; the drivers (``node.service``, ``bftslam.inprocess``) inject the store and
the optimiser. One module per job::

    router.py            NodeRuntime: inputs -> components, periodic jobs (``schedule.py``)
    chain.py             ChainGossip: tx/block/head gossip, block import, sync
    proposer.py          Proposer, OwnBacklog: nonce, own proposals and backlog, mempool
                         persistence, attack hooks, block production
    own_odometry.py      OwnOdometry: own keyframes, keyframe-log fetch, gap bridging,
                         restore, chunk signing
    pose_graph_relay.py  PoseGraphRelay: peers' chunks, relay to lagging neighbours
    local_map.py         LocalMap: the mode's loop closures, optimisation, estimate
    documents.py         Documents: status and estimate JSON
    proximity.py         Proximity: neighbours, the ``delay`` fault's ingress hold
    context.py           NodeContext: what the components share (ledger, clock, outbox, drops)
    ports.py             NodeStore, Optimiser: what the runtime needs from outside
    config.py, actions.py  NodeConfig, Mode; Publish, Request, Listen

The runtime imports no SQLite, GTSAM nor Zenoh (``tests/architecture``). The public names are
re-exported here.
"""

from node.runtime.actions import Action, Listen, Publish, Request
from node.runtime.config import MODES, ROBUST_MODES, Mode, NodeConfig
from node.runtime.ports import NodeStore, Optimiser
from node.runtime.router import NodeRuntime, decode_broadcast

__all__ = [
    "MODES",
    "ROBUST_MODES",
    "Action",
    "Listen",
    "Mode",
    "NodeConfig",
    "NodeRuntime",
    "NodeStore",
    "Optimiser",
    "Publish",
    "Request",
    "decode_broadcast",
]
