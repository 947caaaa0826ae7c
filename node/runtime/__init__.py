"""The node runtime: one robot's whole service as a single-threaded, sans-I/O state machine.

``NodeRuntime`` (``node.runtime.router``) routes each input to the component that owns it and
schedules the periodic work. The public names are re-exported here.
"""

from node.runtime.actions import Action, Publish, Request
from node.runtime.config import MODES, Mode, NodeConfig
from node.runtime.ports import NodeStore, Optimiser
from node.runtime.router import NodeRuntime, decode_broadcast

__all__ = [
    "MODES",
    "Action",
    "Mode",
    "NodeConfig",
    "NodeRuntime",
    "NodeStore",
    "Optimiser",
    "Publish",
    "Request",
    "decode_broadcast",
]
