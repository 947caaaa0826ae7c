"""Ed25519 identities (pynacl) and SHA-256.

A private key is its 32-byte Ed25519 *seed*; a public key is 32 bytes; a signature is 64 bytes.

Development keys: ``dev_key(robot)`` derives a seed from the public string
``b"bftslam-dev-key-INSECURE:" + str(robot)``. Anyone can recompute it, so dev keys are for
tests, simulations and demos only; key files holding them carry ``"insecure_dev_key": true``.

Key file (JSON)::

    {"robot": 3, "public_key": "<64 hex>", "private_key": "<64 hex seed>",
     "insecure_dev_key": false}
"""

from __future__ import annotations

import functools
import hashlib
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import nacl.exceptions
import nacl.signing
import nacl.utils

from node.errors import InvalidSignature, KeyFileError

SEED_SIZE = 32
PUBLIC_KEY_SIZE = 32
SIGNATURE_SIZE = 64
DEV_KEY_PREFIX = b"bftslam-dev-key-INSECURE:"


def sha256(data: bytes) -> bytes:
    """SHA-256 digest (32 bytes)."""
    return hashlib.sha256(data).digest()


@dataclass(frozen=True)
class SigningKey:
    """A private Ed25519 key given by its 32-byte seed."""

    seed: bytes

    def __post_init__(self) -> None:
        if not isinstance(self.seed, bytes) or len(self.seed) != SEED_SIZE:
            raise ValueError("an Ed25519 seed is 32 bytes")
        object.__setattr__(self, "_nacl", nacl.signing.SigningKey(self.seed))

    @property
    def public_key(self) -> bytes:
        """The 32-byte public key."""
        return bytes(self._nacl.verify_key)  # type: ignore[attr-defined]

    def sign(self, message: bytes) -> bytes:
        """Detached 64-byte signature of ``message``."""
        return bytes(self._nacl.sign(message).signature)  # type: ignore[attr-defined]


@dataclass(frozen=True)
class VerifyKey:
    """A public Ed25519 key (32 bytes)."""

    key: bytes

    def __post_init__(self) -> None:
        if not isinstance(self.key, bytes) or len(self.key) != PUBLIC_KEY_SIZE:
            raise ValueError("an Ed25519 public key is 32 bytes")

    def verify(self, message: bytes, signature: bytes) -> bool:
        """True when ``signature`` is valid; never raises on a bad signature."""
        return verify(self.key, message, signature)


def sign(key: bytes | SigningKey, message: bytes) -> bytes:
    """Sign ``message`` with a seed or ``SigningKey``; returns 64 bytes."""
    signer = key if isinstance(key, SigningKey) else SigningKey(key)
    return signer.sign(message)


def public_key(seed: bytes) -> bytes:
    """Public key of a 32-byte seed."""
    return SigningKey(seed).public_key


def verify(public_key: bytes, message: bytes, signature: bytes) -> bool:
    """True when ``signature`` is a valid Ed25519 signature of ``message`` by ``public_key``.

    Never raises for a bad signature, a malformed key or wrong lengths: returns False. The
    answer for an exact ``(key, message, signature)`` triple is memoised (bounded LRU, see
    ``VERIFY_CACHE_SIZE``): gossip delivers the same transaction and pose-graph chunk again
    inside blocks, relays and echoes, and a verification is a pure function of the triple.
    """
    if len(public_key) != PUBLIC_KEY_SIZE or len(signature) != SIGNATURE_SIZE:
        return False
    if len(message) > MAX_MEMO_MESSAGE_BYTES:
        return _verify_uncached(bytes(public_key), bytes(message), bytes(signature))
    return _verify_exact(bytes(public_key), bytes(message), bytes(signature))


def clear_verify_cache() -> None:
    """Forget every memoised verification (benchmarks time first sight with it)."""
    _verify_exact.cache_clear()


VERIFY_CACHE_SIZE = 16384
"""Triples remembered by ``verify`` (~ the transactions and headers of a long 8-robot run)."""
MAX_MEMO_MESSAGE_BYTES = 512
"""Longer messages (pose-graph chunks, large transactions) are verified without memo: the
cache then holds at most ``VERIFY_CACHE_SIZE`` x ~0.8 KB (~13 MB) whatever a flood sends."""


@functools.lru_cache(maxsize=VERIFY_CACHE_SIZE)
def _verify_exact(public_key: bytes, message: bytes, signature: bytes) -> bool:
    return _verify_uncached(public_key, message, signature)


def _verify_uncached(public_key: bytes, message: bytes, signature: bytes) -> bool:
    try:
        nacl.signing.VerifyKey(public_key).verify(message, signature)
    except (nacl.exceptions.BadSignatureError, nacl.exceptions.CryptoError, ValueError):
        return False
    return True


def check_signature(public_key: bytes, message: bytes, signature: bytes) -> None:
    """Raise ``InvalidSignature`` unless ``verify`` holds."""
    if not verify(public_key, message, signature):
        raise InvalidSignature("signature does not verify")


def dev_key(robot: int) -> bytes:
    """INSECURE deterministic seed of ``robot``: sha256(b"bftslam-dev-key-INSECURE:" + id).

    For tests and simulations only: anyone can derive it.
    """
    return sha256(DEV_KEY_PREFIX + str(robot).encode("ascii"))


DEV_SIMULATOR_NAME = "simulator"


def dev_simulator_key() -> bytes:
    """INSECURE deterministic seed of the simulator (``dev_key``'s rule with the name
    ``simulator``): the in-process swarm and dev genesis files; anyone can derive it."""
    return sha256(DEV_KEY_PREFIX + DEV_SIMULATOR_NAME.encode("ascii"))


def random_seed() -> bytes:
    """A fresh random 32-byte seed from the OS (used by ``bftslam keygen`` only)."""
    return bytes(nacl.utils.random(SEED_SIZE))


@dataclass(frozen=True)
class KeyFile:
    """Contents of a key file."""

    robot: int
    public_key: bytes
    private_key: bytes
    insecure_dev_key: bool = False

    def to_dict(self) -> dict[str, Any]:
        """JSON form."""
        return {
            "robot": self.robot,
            "public_key": self.public_key.hex(),
            "private_key": self.private_key.hex(),
            "insecure_dev_key": self.insecure_dev_key,
        }


def make_key_file(robot: int, seed: bytes, insecure_dev_key: bool = False) -> KeyFile:
    """Build a ``KeyFile`` from a seed."""
    return KeyFile(robot, public_key(seed), seed, insecure_dev_key)


def save_key_file(path: str | Path, key: KeyFile) -> None:
    """Write ``key`` as JSON (mode 0600)."""
    p = Path(path)
    p.write_text(json.dumps(key.to_dict(), indent=2) + "\n", encoding="utf-8")
    p.chmod(0o600)


SIMULATOR_ROLE = "simulator"


def save_simulator_key_file(path: str | Path, seed: bytes, insecure_dev_key: bool = False) -> None:
    """Write the simulator's key file (mode 0600): ``{"role": "simulator", "public_key",
    "private_key", "insecure_dev_key"}``; the genesis lists its public key as
    ``simulator_key``."""
    p = Path(path)
    data = {
        "role": SIMULATOR_ROLE,
        "public_key": public_key(seed).hex(),
        "private_key": seed.hex(),
        "insecure_dev_key": insecure_dev_key,
    }
    p.touch(mode=0o600)
    p.chmod(0o600)
    p.write_text(json.dumps(data, indent=2) + "\n", encoding="utf-8")


def load_simulator_key_file(path: str | Path) -> bytes:
    """The seed in the simulator's key file; ``KeyFileError`` with a one-line message."""
    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
    except OSError as exc:
        raise KeyFileError(f"{path}: cannot read: {exc.strerror or exc}") from exc
    except (ValueError, RecursionError):
        raise KeyFileError(f"{path}: not valid JSON") from None
    if not isinstance(data, dict) or data.get("role") != SIMULATOR_ROLE:
        raise KeyFileError(f"{path}: not a simulator key file (role must be 'simulator')")
    return _key_pair(path, data)


def _key_pair(path: str | Path, data: dict[str, Any]) -> bytes:
    """The seed of a key file's hex ``public_key``/``private_key`` pair, checked for size and
    for matching; ``KeyFileError`` naming the file otherwise."""
    try:
        pub = bytes.fromhex(str(data["public_key"]))
        seed = bytes.fromhex(str(data["private_key"]))
    except KeyError as exc:
        raise KeyFileError(f"{path}: missing field {exc}") from exc
    except ValueError as exc:
        raise KeyFileError(f"{path}: keys must be hex strings") from exc
    if len(pub) != PUBLIC_KEY_SIZE or len(seed) != SEED_SIZE:
        raise KeyFileError(f"{path}: keys must be 32 bytes (64 hex digits)")
    if public_key(seed) != pub:
        raise KeyFileError(f"{path}: public_key does not match private_key")
    return seed


def load_key_file(path: str | Path) -> KeyFile:
    """Read a key file; ``KeyFileError`` with a one-line message naming the file."""
    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
    except OSError as exc:
        raise KeyFileError(f"{path}: cannot read: {exc.strerror or exc}") from exc
    except (ValueError, RecursionError):  # bad UTF-8 or JSON, huge integers, deep nesting
        raise KeyFileError(f"{path}: not valid JSON") from None
    if not isinstance(data, dict):
        raise KeyFileError(f"{path}: a key file must be a JSON object")
    robot = data.get("robot")
    if isinstance(robot, bool) or not isinstance(robot, int) or not 0 <= robot <= 0xFFFF:
        raise KeyFileError(f"{path}: 'robot' must be an integer in 0..65535")
    seed = _key_pair(path, data)
    insecure = data.get("insecure_dev_key", False)
    if not isinstance(insecure, bool):
        raise KeyFileError(f"{path}: 'insecure_dev_key' must be true or false")
    return KeyFile(robot, public_key(seed), seed, insecure)
