"""What a process swarm's launcher holds to steer its nodes: the simulator's key.

``prepare`` (``bftslam.swarm``) writes a fresh simulator key per run into ``keys/simulator.json``
(mode 0600) and lists its public key as the genesis's ``simulator_key``; the simulator seals
what it publishes with it and the launcher seals the ``finish`` command (``node.sealed``).
"""

from __future__ import annotations

from pathlib import Path

from node import crypto
from node.genesis import load_genesis
from node.keys import Keys
from node.messages import MAX_TIME_S, ControlCommand
from node.sealed import Sealer, SealVerifier

SIMULATOR_KEY_FILE = "simulator.json"


def run_sealer(genesis_path: Path, keys_dir: Path) -> Sealer:
    """The simulator's sealer of a prepared run (``keys_dir/simulator.json`` for its genesis)."""
    seed = crypto.load_simulator_key_file(keys_dir / SIMULATOR_KEY_FILE)
    return Sealer(seed, load_genesis(genesis_path).genesis_hash)


def verifier_of(sealer: Sealer) -> SealVerifier:
    """The verifier of what ``sealer`` seals."""
    return SealVerifier(sealer.chain_id, sealer.public_key)


def finish_command(keys: Keys, sealer: Sealer, t: float, wall_s: float) -> tuple[str, bytes]:
    """``(key, payload)`` of the sealed ``finish`` control command at simulated ``t``."""
    key = keys.swarm_topic("control")
    command = ControlCommand("finish", min(max(t, 0.0), MAX_TIME_S), min(wall_s, MAX_TIME_S))
    return key, sealer.seal(key, command)
