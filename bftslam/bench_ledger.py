"""Micro-benchmark: Ed25519 block-header verification through the ledger's validation path.

``bench_signature_verification()`` times ``consensus.validate_header`` (decode-free header
checks: chain id, signer lookup, signature over ``signing_bytes()``, difficulty, signer limit,
timestamp) on freshly built headers, against raw ``nacl.signing.VerifyKey.verify`` on the same
messages and signatures. Wall-clock timing lives here, never in the node core or in tests.
"""

from __future__ import annotations

import time
from typing import Any

import nacl.signing

from node import consensus, crypto
from node.block import BLOCK_VERSION, EMPTY_ROOT, BlockHeader
from node.genesis import make_dev_genesis
from node.ledger import genesis_block


def _headers(n_blocks: int, n_robots: int) -> tuple[Any, list[BlockHeader], BlockHeader]:
    genesis = make_dev_genesis(n_robots, swarm="bench", signer_limit=1)
    parent = genesis_block(genesis).header
    headers = []
    for i in range(n_blocks):
        signer = consensus.inturn_signer(genesis, 1)
        header = BlockHeader(
            version=BLOCK_VERSION,
            chain_id=genesis.genesis_hash,
            height=1,
            parent_hash=parent.hash,
            timestamp_ms=parent.timestamp_ms + genesis.block_period_ms + i,
            signer=signer,
            difficulty=2,
            tx_root=EMPTY_ROOT,
            state_root=EMPTY_ROOT,
        ).signed(crypto.dev_key(signer))
        headers.append(header)
    return genesis, headers, parent


def bench_signature_verification(n_blocks: int = 500, n_robots: int = 8) -> dict[str, float]:
    """Return ``{"blocks_per_s", "raw_verifies_per_s", "ratio", "repeat_blocks_per_s",
    "message_bytes", "n"}``.

    ``ratio = blocks_per_s / raw_verifies_per_s`` on blocks seen for the first time (the
    verification memo cleared; 1.0 means the validation path adds nothing over the bare
    signature check); ``repeat_blocks_per_s`` validates the same blocks again (memoised).
    """
    genesis, headers, parent = _headers(n_blocks, n_robots)
    now_ms = 2**62
    for h in headers:  # warm caches of signing bytes, as a node would after decoding
        h.signing_bytes()
    key = nacl.signing.VerifyKey(genesis.public_key(headers[0].signer))
    pairs = [(h.signing_bytes(), h.signature) for h in headers]
    path_s = raw_s = float("inf")
    memo_s = float("inf")
    for _ in range(3):  # alternate and keep the best of three runs of each
        crypto.clear_verify_cache()  # first sight: a node meeting these blocks for the first time
        start = time.perf_counter()
        for h in headers:
            consensus.validate_header(genesis, h, parent, (), now_ms)
        path_s = min(path_s, time.perf_counter() - start)
        start = time.perf_counter()  # the same blocks again (relays, sync): memoised
        for h in headers:
            consensus.validate_header(genesis, h, parent, (), now_ms)
        memo_s = min(memo_s, time.perf_counter() - start)
        start = time.perf_counter()
        for message, signature in pairs:
            key.verify(message, signature)
        raw_s = min(raw_s, time.perf_counter() - start)

    blocks_per_s = n_blocks / path_s
    raw_per_s = n_blocks / raw_s
    return {
        "n": float(n_blocks),
        "message_bytes": float(len(pairs[0][0])),
        "blocks_per_s": blocks_per_s,
        "raw_verifies_per_s": raw_per_s,
        "ratio": blocks_per_s / raw_per_s,
        "repeat_blocks_per_s": n_blocks / memo_s,
    }


if __name__ == "__main__":
    print(bench_signature_verification())
