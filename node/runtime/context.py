"""What every component of a node shares: identity, ledger, clock, counters and the outbox.

One ``NodeContext`` per node, owned by ``NodeRuntime`` and handed to each component; only the
runtime loop touches it (no locks). Inputs: the clock (``now``, simulated seconds, set by the
router on each ``ClockTick``) and ``finished`` (set by ``NodeRuntime.finish``). Outputs:
``publish`` / ``request`` append ``Action`` values to ``outbox`` (drained by the driver);
``drop`` counts a refused input as ``counters["dropped:<reason>"]`` and logs it.
"""

from __future__ import annotations

import logging
from collections import Counter

from node.errors import NodeError
from node.genesis import Genesis
from node.keys import Keys
from node.ledger import Ledger
from node.runtime.actions import Action, Publish, Request
from node.runtime.config import NodeConfig
from node.runtime.ports import NodeStore
from node.sealed import SealVerifier

log = logging.getLogger("bftslam.node")

ROUTINE_DROPS = frozenset({"out_of_range", "tx:replay", "sensor:duplicate"})
"""Drops that gossip produces all the time (counted, logged only at debug level)."""


class NodeContext:
    """The state every component reads: who we are, our ledger and store, the time, the outbox."""

    def __init__(
        self,
        config: NodeConfig,
        genesis: Genesis,
        seed: bytes,
        store: NodeStore | None,
        ledger: Ledger,
    ) -> None:
        self.config = config
        self.robot = config.robot
        self.genesis = genesis
        self.keys = Keys(genesis.swarm)
        if genesis.simulator_key is None:
            raise NodeError(
                f"the genesis of swarm {genesis.swarm} lists no simulator_key: a node cannot "
                "authenticate its clock, sensors and control"
            )
        self.sealed = SealVerifier(genesis.genesis_hash, genesis.simulator_key)
        """Opens what the simulator sealed (``node.sealed``): clock, proximity, control,
        sensor, keyframe log."""
        self.seed = seed
        self.store = store
        self.ledger = ledger
        # Until the first clock tick, the newest time we know of: our head's (after a restart,
        # statuses must not claim t = 0 and blocks up to our head's time are not from the future).
        head = ledger.head
        self.now = head.timestamp_ms / 1000.0 if head.height > 0 else 0.0
        self.finished = False
        self.counters: Counter[str] = Counter()
        self.outbox: list[Action] = []

    def now_ms(self) -> int:
        """``now`` in whole milliseconds (block timestamps)."""
        return round(self.now * 1000.0)

    def publish(self, topic: str, payload: bytes) -> None:
        """Publish ``payload`` on our own ``robot/<us>/<topic>`` key."""
        self.outbox.append(Publish(self.keys.robot(self.robot, topic), payload))

    def request(self, key: str, payload: bytes, tag: str) -> None:
        """Query ``key``; its replies come back to ``NodeRuntime.handle_reply(tag, ...)``."""
        self.outbox.append(Request(key, payload, tag))

    def drop(self, reason: str, detail: str = "") -> None:
        """Count (and log once per reason) a dropped message; routine drops are only counted
        (a node sees every robot's gossip and drops what comes from out of range)."""
        key = f"dropped:{reason}"
        self.counters[key] += 1
        if reason in ROUTINE_DROPS:
            return
        if self.counters[key] == 1:
            log.warning("robot %d dropped a message: %s %s", self.robot, reason, detail)
        else:
            log.debug("robot %d dropped a message: %s %s", self.robot, reason, detail)
