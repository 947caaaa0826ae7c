"""Messages sealed by the in-process simulator's key (``node.sealed``), for tests that hand a
node runtime its clock, proximity, control, sensor or keyframe-log payloads directly."""

from __future__ import annotations

from node import crypto
from node.genesis import Genesis
from node.messages import Message
from node.sealed import Sealer


def dev_sealer(genesis: Genesis) -> Sealer:
    """The sealer of ``make_dev_genesis``'s INSECURE dev simulator key for ``genesis``."""
    return Sealer(crypto.dev_simulator_key(), genesis.genesis_hash)


def seal(genesis: Genesis, key: str, msg: Message) -> bytes:
    """``msg`` as the simulator publishes it on ``key`` for ``genesis``'s swarm."""
    return dev_sealer(genesis).seal(key, msg)
