"""The genesis of a swarm: authorities, contract parameters and consensus constants.

All nodes of a swarm share it; ``genesis_hash`` (sha256 of the canonical binary encoding below,
not of the JSON) identifies the swarm and is the ``chain_id`` of every transaction and block.

JSON file::

    {"swarm": "dev", "authorities": [{"robot": 0, "public_key": "<hex>"}, ...],
     "contract_params": {...ContractParams fields...}, "block_period_s": 5.0,
     "signer_limit": 2, "out_of_turn_delay_s": 1.0, "max_block_txs": 256,
     "max_tx_bytes": 4096, "max_block_bytes": 1048576, "genesis_time": 0.0,
     "max_future_drift_s": 2.0, "simulator_key": "<hex>"}

``simulator_key``: the Ed25519 public key that seals what nodes act on from their sensors and
the swarm (clock, proximity, control, sensor, keyframe log: ``node.sealed``). A genesis without
one (version 1 encoding) still verifies chains, but no node runs on it.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field, fields, replace
from functools import cached_property
from pathlib import Path
from typing import Any

from contracts import ContractError, ContractParams
from node import crypto
from node.codec import Writer
from node.errors import GenesisError
from node.keys import SWARM_PATTERN

MAGIC_GENESIS = 0x47  # "G"
GENESIS_VERSION = 2
"""Version 2 appends the simulator key; a genesis without one encodes as version 1."""
MAX_SWARM_LENGTH = 64
MAX_AUTHORITIES = 1024
MAX_TIME_S = 1e12
"""Largest genesis time (s, ~31,700 years): block timestamps are u64 milliseconds, and a swarm
adds its run to it."""
MAX_SPAN_S = 1e9
"""Largest block period, out-of-turn delay and drift (s): sums of them stay within u64 ms."""

Authority = tuple[int, bytes]
"""``(robot id, 32-byte Ed25519 public key)``."""


@dataclass(frozen=True)
class Genesis:
    """Immutable swarm constants. ``authorities`` are sorted by robot id (done on creation).

    ``signer_limit`` L: a signer may sign at most one of any L consecutive blocks (``0`` on
    input means the Clique default ``floor(N/2)+1``; ``1`` means no limit). Times in seconds;
    ``*_ms`` properties give the integer milliseconds used by consensus.
    """

    swarm: str
    authorities: tuple[Authority, ...]
    contract_params: ContractParams = field(default_factory=ContractParams)
    block_period_s: float = 5.0
    signer_limit: int = 0
    out_of_turn_delay_s: float = 1.0
    max_block_txs: int = 256
    max_tx_bytes: int = 4096
    max_block_bytes: int = 1 << 20
    genesis_time: float = 0.0
    max_future_drift_s: float = 2.0
    simulator_key: bytes | None = None

    def __post_init__(self) -> None:
        auths = tuple(sorted((int(r), bytes(k)) for r, k in self.authorities))
        object.__setattr__(self, "authorities", auths)
        n = len(auths)
        if not isinstance(self.swarm, str) or not SWARM_PATTERN.match(self.swarm):
            raise GenesisError(
                f"swarm must be 1..{MAX_SWARM_LENGTH} of [A-Za-z0-9_-] (it names Zenoh keys)"
            )
        if not isinstance(self.contract_params, ContractParams):
            raise GenesisError("contract_params must be ContractParams")
        if not 0 < n <= MAX_AUTHORITIES:
            raise GenesisError(f"need 1..{MAX_AUTHORITIES} authorities, got {n}")
        ids = [r for r, _ in auths]
        if len(set(ids)) != n:
            raise GenesisError("duplicate authority robot id")
        if len({k for _, k in auths}) != n:
            raise GenesisError("duplicate authority public key")
        for r, k in auths:
            if not 0 <= r <= 0xFFFF:
                raise GenesisError(f"robot id {r} out of range 0..65535")
            if len(k) != crypto.PUBLIC_KEY_SIZE:
                raise GenesisError(f"public key of robot {r} must be 32 bytes")
        if self.signer_limit == 0:
            object.__setattr__(self, "signer_limit", n // 2 + 1)
        if not 1 <= self.signer_limit <= n:
            raise GenesisError(f"signer_limit must be in 1..{n}, got {self.signer_limit}")
        for name in ("block_period_s", "out_of_turn_delay_s", "max_future_drift_s"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not 0 <= v < MAX_SPAN_S:
                raise GenesisError(f"{name} must be a number in [0, {MAX_SPAN_S:g}) s")
        if not self.block_period_s > 0:
            raise GenesisError("block_period_s must be > 0")
        t = self.genesis_time
        if isinstance(t, bool) or not isinstance(t, (int, float)) or not 0 <= t < MAX_TIME_S:
            raise GenesisError(f"genesis_time must be a number in [0, {MAX_TIME_S:g}) s")
        for name in ("max_block_txs", "max_tx_bytes", "max_block_bytes"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or not 0 < v < 2**32:
                raise GenesisError(f"{name} must be a positive 32-bit integer")
        if self.max_block_bytes < self.max_tx_bytes:
            raise GenesisError("max_block_bytes must be >= max_tx_bytes")
        if self.simulator_key is not None:
            if not isinstance(self.simulator_key, bytes) or len(self.simulator_key) != 32:
                raise GenesisError("simulator_key must be 32 bytes")
            if self.simulator_key in {k for _, k in auths}:
                raise GenesisError("simulator_key must differ from every authority's key")

    # -- derived values ------------------------------------------------------------------------

    @property
    def n(self) -> int:
        """Number of authorities."""
        return len(self.authorities)

    @cached_property
    def authority_ids(self) -> tuple[int, ...]:
        """Robot ids, ascending."""
        return tuple(r for r, _ in self.authorities)

    @cached_property
    def _index(self) -> dict[int, int]:
        return {r: i for i, (r, _) in enumerate(self.authorities)}

    @cached_property
    def _keys(self) -> dict[int, bytes]:
        return dict(self.authorities)

    def index_of(self, robot: int) -> int | None:
        """Position of ``robot`` among the authorities, or None."""
        return self._index.get(robot)

    def public_key(self, robot: int) -> bytes | None:
        """Public key of ``robot``, or None when it is not an authority."""
        return self._keys.get(robot)

    def is_authority(self, robot: int) -> bool:
        """True when ``robot`` is an authority."""
        return robot in self._index

    @property
    def block_period_ms(self) -> int:
        """Minimum spacing of block timestamps, ms."""
        return round(self.block_period_s * 1000)

    @property
    def out_of_turn_delay_ms(self) -> int:
        """Wiggle step for out-of-turn signers, ms."""
        return round(self.out_of_turn_delay_s * 1000)

    @property
    def genesis_time_ms(self) -> int:
        """Timestamp of the genesis block, ms."""
        return round(self.genesis_time * 1000)

    @property
    def max_future_drift_ms(self) -> int:
        """How far in the future of the local clock a block timestamp may be, ms."""
        return round(self.max_future_drift_s * 1000)

    def encode(self) -> bytes:
        """Canonical bytes: magic 0x47, version 1, then every field in declaration order.

        swarm str(u16); N u16, N x (robot u16, key 32); contract params (security_threshold
        u32, translation_tolerance f64, rotation_tolerance f64, chi2_threshold f64,
        initial_balance i64, stake i64, reward i64, sensor_sigma_translation f64,
        sensor_sigma_rotation f64, covariance_ratio f64, max_condition f64,
        negative_evidence u8, dispute_min_failures u16, flag_min_accusers u16,
        refute_witnesses u16, strike_limit u32, odometry_cycles u8, max_odometry_span u16,
        cycle_sigma_max f64, max_cycle_candidates u16, odometry_variance_floor f64,
        odometry_variance_ceiling f64, odometry_max_condition f64); block_period_s f64;
        signer_limit u16;
        out_of_turn_delay_s f64; max_block_txs u32; max_tx_bytes u32; max_block_bytes u32;
        genesis_time f64; max_future_drift_s f64; then, in version 2 only, simulator_key 32.
        """
        version = 1 if self.simulator_key is None else GENESIS_VERSION
        w = Writer().u8(MAGIC_GENESIS).u8(version)
        w.str_(self.swarm, 4 * MAX_SWARM_LENGTH).u16(self.n)
        for robot, key in self.authorities:
            w.u16(robot).fixed(key, crypto.PUBLIC_KEY_SIZE)
        p = self.contract_params
        w.u32(p.security_threshold).f64(p.translation_tolerance).f64(p.rotation_tolerance)
        w.f64(p.chi2_threshold).i64(p.initial_balance).i64(p.stake).i64(p.reward)
        w.f64(p.sensor_sigma_translation).f64(p.sensor_sigma_rotation)
        w.f64(p.covariance_ratio).f64(p.max_condition).u8(int(p.negative_evidence))
        w.u16(p.dispute_min_failures).u16(p.flag_min_accusers).u16(p.refute_witnesses)
        w.u32(p.strike_limit).u8(int(p.odometry_cycles)).u16(p.max_odometry_span)
        w.f64(p.cycle_sigma_max).u16(p.max_cycle_candidates).f64(p.odometry_variance_floor)
        w.f64(p.odometry_variance_ceiling).f64(p.odometry_max_condition)
        w.f64(float(self.block_period_s)).u16(self.signer_limit)
        w.f64(float(self.out_of_turn_delay_s))
        w.u32(self.max_block_txs).u32(self.max_tx_bytes).u32(self.max_block_bytes)
        w.f64(float(self.genesis_time)).f64(float(self.max_future_drift_s))
        if self.simulator_key is not None:
            w.fixed(self.simulator_key, crypto.PUBLIC_KEY_SIZE)
        return w.getvalue()

    @cached_property
    def genesis_hash(self) -> bytes:
        """sha256 of ``encode()``: the swarm's chain id."""
        return crypto.sha256(self.encode())

    # -- JSON ----------------------------------------------------------------------------------

    def to_dict(self) -> dict[str, Any]:
        """JSON form."""
        out: dict[str, Any] = {
            "swarm": self.swarm,
            "authorities": [{"robot": r, "public_key": k.hex()} for r, k in self.authorities],
            "contract_params": self.contract_params.to_dict(),
            "block_period_s": self.block_period_s,
            "signer_limit": self.signer_limit,
            "out_of_turn_delay_s": self.out_of_turn_delay_s,
            "max_block_txs": self.max_block_txs,
            "max_tx_bytes": self.max_tx_bytes,
            "max_block_bytes": self.max_block_bytes,
            "genesis_time": self.genesis_time,
            "max_future_drift_s": self.max_future_drift_s,
        }
        if self.simulator_key is not None:
            out["simulator_key"] = self.simulator_key.hex()
        return out

    @classmethod
    def from_dict(cls, data: Any) -> Genesis:
        """Parse the JSON form; ``GenesisError`` with a one-line reason."""
        if not isinstance(data, dict):
            raise GenesisError("genesis must be a JSON object")
        known = {f.name for f in fields(cls)}
        unknown = sorted(repr(k)[:40] for k in set(data) - known)
        if unknown:
            raise GenesisError(f"unknown field(s): {', '.join(unknown[:5])}")
        for name in ("swarm", "authorities"):
            if name not in data:
                raise GenesisError(f"missing field: {name}")
        auths_raw = data["authorities"]
        if not isinstance(auths_raw, list):
            raise GenesisError("authorities must be a list")
        auths: list[Authority] = []
        for i, a in enumerate(auths_raw):
            if not isinstance(a, dict) or set(a) != {"robot", "public_key"}:
                raise GenesisError(f"authority #{i} must be {{'robot': id, 'public_key': hex}}")
            robot = a["robot"]
            if isinstance(robot, bool) or not isinstance(robot, int):
                raise GenesisError(f"authority #{i}: robot must be an integer")
            try:
                key = bytes.fromhex(str(a["public_key"]))
            except ValueError as exc:
                raise GenesisError(f"authority #{i}: public_key must be hex") from exc
            auths.append((robot, key))
        kwargs: dict[str, Any] = {k: v for k, v in data.items() if k not in ("authorities",)}
        kwargs["authorities"] = tuple(auths)
        if "simulator_key" in kwargs:
            try:
                kwargs["simulator_key"] = bytes.fromhex(str(kwargs["simulator_key"]))
            except ValueError as exc:
                raise GenesisError("simulator_key must be hex") from exc
        try:
            kwargs["contract_params"] = ContractParams.from_dict(data.get("contract_params") or {})
        except ContractError as exc:
            raise GenesisError(f"contract_params: {exc}") from exc
        for name in ("block_period_s", "out_of_turn_delay_s", "genesis_time", "max_future_drift_s"):
            if name in kwargs:
                v = kwargs[name]
                if isinstance(v, bool) or not isinstance(v, (int, float)):
                    raise GenesisError(f"{name} must be a number")
                if not -1e308 < v < 1e308:  # NaN, infinities, integers beyond the float range
                    raise GenesisError(f"{name} must be a finite number >= 0")
                kwargs[name] = float(v)
        if "signer_limit" in kwargs and (
            isinstance(kwargs["signer_limit"], bool) or not isinstance(kwargs["signer_limit"], int)
        ):
            raise GenesisError("signer_limit must be an integer")
        try:
            return cls(**kwargs)
        except TypeError as exc:
            raise GenesisError(str(exc)) from exc


def load_genesis(path: str | Path) -> Genesis:
    """Read a genesis JSON file; ``GenesisError`` with one line naming the file and problem."""
    try:
        text = Path(path).read_text(encoding="utf-8")
    except OSError as exc:
        raise GenesisError(f"{path}: cannot read: {exc.strerror or exc}") from exc
    except UnicodeDecodeError as exc:
        raise GenesisError(f"{path}: not UTF-8 text") from exc
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise GenesisError(f"{path}: not valid JSON (line {exc.lineno})") from exc
    except (ValueError, RecursionError):  # huge integers, deep nesting
        raise GenesisError(f"{path}: not valid JSON (number too long or too deep)") from None
    try:
        return Genesis.from_dict(data)
    except GenesisError as exc:
        raise GenesisError(f"{path}: {exc}") from exc


def save_genesis(path: str | Path, genesis: Genesis) -> None:
    """Write the JSON form."""
    Path(path).write_text(json.dumps(genesis.to_dict(), indent=2) + "\n", encoding="utf-8")


def make_dev_genesis(n_robots: int, swarm: str = "dev", **overrides: Any) -> Genesis:
    """Genesis of robots ``0..n_robots-1`` with INSECURE ``crypto.dev_key`` identities and the
    INSECURE ``crypto.dev_simulator_key`` as its simulator key (unless overridden)."""
    auths = tuple((r, crypto.public_key(crypto.dev_key(r))) for r in range(n_robots))
    overrides.setdefault("simulator_key", crypto.public_key(crypto.dev_simulator_key()))
    return Genesis(swarm=swarm, authorities=auths, **overrides)


def with_overrides(genesis: Genesis, **changes: Any) -> Genesis:
    """A copy with ``changes`` (``signer_limit`` kept unless given)."""
    return replace(genesis, **changes)
