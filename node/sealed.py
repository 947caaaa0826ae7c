"""Messages sealed by the simulator's key: what a node acts on from its sensors and the swarm.

The simulator is every robot's sensor and front end, and the swarm's clock and radio: its
clock ticks, proximity graphs, control commands, sensor messages and keyframe-log replies are
all signed with the Ed25519 key the genesis lists as ``simulator_key`` (the launcher, which
ends the run, holds the same key). A node opens them with ``SealVerifier.open``, which refuses
anything unsigned, signed by another key or badly signed, before it parses a byte of JSON.

Wire form: the message's canonical JSON (``node.messages.encode_message``) with two fields
appended, so every JSON reader still reads it (the recorder stores it as it is)::

    {"type":"clock","v":1,"t":41.7,"speed":20.0,"signer":"<64 hex>","sig":"<128 hex>"}

The signature covers ``signing_bytes(chain_id, key, body)``: the domain tag ``SEAL_DOMAIN``,
the genesis hash (a seal of one swarm means nothing in another), the Zenoh key it is published
on or answered from (a clock tick cannot be replayed as a sensor message, robot 3's sensor
message not on robot 4's key) and the canonical body (the JSON above without the two fields,
closed by ``}``). Pure: no I/O, no clock.
"""

from __future__ import annotations

from dataclasses import dataclass

from node import crypto
from node.codec import Writer
from node.errors import DecodeError, Unauthenticated
from node.messages import DEFAULT_MAX_SIZE, Message, decode_message, encode_message

SEAL_DOMAIN = b"bftslam/simulator-seal/v1\x00"
_SIGNER = b',"signer":"'
_SIG = b'","sig":"'
_END = b'"}'
SEAL_SIZE = len(_SIGNER) + 2 * crypto.PUBLIC_KEY_SIZE + len(_SIG) + 2 * crypto.SIGNATURE_SIZE + 2
"""Length of the seal that replaces the body's closing ``}`` (214 bytes)."""
MAX_KEY_BYTES = 1024


def signing_bytes(chain_id: bytes, key: str, body: bytes) -> bytes:
    """What the seal signs: ``SEAL_DOMAIN | chain_id (32) | key str(u16) | body bytes(u32)``."""
    w = Writer().fixed(SEAL_DOMAIN, len(SEAL_DOMAIN)).fixed(chain_id, 32)
    return w.str_(key, MAX_KEY_BYTES).bytes_(body, 1 << 30).getvalue()


@dataclass(frozen=True)
class Sealer:
    """Signs the simulator's messages for the swarm of ``chain_id`` with the key ``seed``."""

    seed: bytes
    chain_id: bytes

    def __post_init__(self) -> None:
        object.__setattr__(self, "_key", crypto.SigningKey(self.seed))

    @property
    def public_key(self) -> bytes:
        """The key a genesis lists as ``simulator_key``."""
        return self._key.public_key  # type: ignore[attr-defined]

    def seal(self, key: str, msg: Message) -> bytes:
        """The wire form of ``msg`` published on (or answered from) ``key``, sealed."""
        return self.seal_body(key, encode_message(msg))

    def seal_body(self, key: str, body: bytes) -> bytes:
        """Seal an already encoded message ``body`` (a JSON object closed by ``}``)."""
        if not body.endswith(b"}"):
            raise ValueError("a sealed body is a JSON object")
        signature = self._key.sign(signing_bytes(self.chain_id, key, body))  # type: ignore[attr-defined]
        pub = self.public_key.hex().encode()
        return body[:-1] + _SIGNER + pub + _SIG + signature.hex().encode() + _END


@dataclass(frozen=True)
class SealVerifier:
    """Opens the sealed messages of the swarm ``chain_id`` whose ``simulator_key`` is ``signer``."""

    chain_id: bytes
    signer: bytes

    def body(self, key: str, payload: bytes) -> bytes:
        """The verified canonical body of ``payload`` received on ``key``; ``Unauthenticated``
        (reason ``unsigned``, ``unknown_signer`` or ``bad_signature``) otherwise."""
        if not isinstance(payload, (bytes, bytearray)):
            raise Unauthenticated("unsigned", "not bytes")
        payload = bytes(payload)
        n = len(payload)
        if n <= SEAL_SIZE or not payload.endswith(_END):
            raise Unauthenticated("unsigned", "no seal")
        seal = payload[n - SEAL_SIZE :]
        if not seal.startswith(_SIGNER):
            raise Unauthenticated("unsigned", "no seal")
        start = len(_SIGNER)
        signer_hex = seal[start : start + 2 * crypto.PUBLIC_KEY_SIZE]
        middle = start + 2 * crypto.PUBLIC_KEY_SIZE
        if seal[middle : middle + len(_SIG)] != _SIG:
            raise Unauthenticated("unsigned", "malformed seal")
        sig_hex = seal[middle + len(_SIG) : -len(_END)]
        try:
            signer = bytes.fromhex(signer_hex.decode("ascii"))
            signature = bytes.fromhex(sig_hex.decode("ascii"))
        except (UnicodeDecodeError, ValueError):
            raise Unauthenticated("bad_signature", "seal is not hex") from None
        if signer != self.signer:
            raise Unauthenticated("unknown_signer", f"signer {signer.hex()[:16]}")
        body = payload[: n - SEAL_SIZE] + b"}"
        if not crypto.verify(self.signer, signing_bytes(self.chain_id, key, body), signature):
            raise Unauthenticated("bad_signature", f"on {key}")
        return body

    def open(self, key: str, payload: bytes, max_size: int = DEFAULT_MAX_SIZE) -> Message:
        """``body`` then ``decode_message``: the verified message (``Unauthenticated`` or
        ``DecodeError``)."""
        if isinstance(payload, (bytes, bytearray)) and len(payload) > max_size + SEAL_SIZE:
            raise DecodeError(f"message of {len(payload)} bytes exceeds the limit of {max_size}")
        return decode_message(self.body(key, payload), max_size)
