"""The node service's inbox is bounded per source in bytes (issue 12).

Old main bounded it only by count (100,000 items): a flood of 18.5 KB chunks from one key could
queue 1.8 GB, and a live 4-process swarm under ``flood:8`` grew each honest node by ~360 MB.
"""

from __future__ import annotations

from node import crypto, service
from node.genesis import make_dev_genesis
from node.mapping.pgo import optimise
from node.runtime import NodeConfig, NodeRuntime
from node.service import NodeService

GENESIS = make_dev_genesis(4, swarm="inbox")


class NoTransport:
    """What ``NodeService`` needs of a transport before ``start`` (nothing is called)."""


def test_one_source_fills_only_its_share() -> None:
    config = NodeConfig(robot=0, pgo_interval_s=1e9, pgo_on_finish=False)
    runtime = NodeRuntime(config, GENESIS, crypto.dev_key(0), None, optimiser=optimise)
    svc = NodeService(runtime, NoTransport())  # type: ignore[arg-type]
    chunk = bytes(18_500)
    flood_key = runtime.keys.robot(3, "posegraph")
    for _ in range(2_000):  # 37 MB
        svc._on_peer_sample(flood_key, chunk)
    assert svc.queued_bytes[3] <= service.INBOX_BYTES_PER_SOURCE
    assert svc.stats.inbox_dropped == 2_000 - service.INBOX_BYTES_PER_SOURCE // len(chunk)
    queued = svc.inbox.qsize()
    svc._on_peer_sample(runtime.keys.robot(1, "tx"), bytes(200))  # an honest peer still gets in
    svc._on_sample(runtime.keys.swarm_topic("clock"), bytes(40))
    assert svc.inbox.qsize() == queued + 2
    for _ in range(queued + 2):
        svc._take(0.0)
    assert all(v == 0 for v in svc.queued_bytes.values())


def test_a_flooding_source_waits_behind_the_others() -> None:
    """Under a flood the honest nodes' clock ticks and blocks queued behind it: a live
    ``flood:8`` swarm grew its chain to 10-14 blocks in 600 s against 118 without it."""
    config = NodeConfig(robot=0, pgo_interval_s=1e9, pgo_on_finish=False)
    runtime = NodeRuntime(config, GENESIS, crypto.dev_key(0), None, optimiser=optimise)
    svc = NodeService(runtime, NoTransport())  # type: ignore[arg-type]
    flood_key, honest_key = runtime.keys.robot(3, "block"), runtime.keys.robot(1, "block")
    clock = runtime.keys.swarm_topic("clock")
    for i in range(200):  # 3.7 MB from robot 3, beyond its fast share
        svc._on_peer_sample(flood_key, i.to_bytes(2, "big") + bytes(18_500))
    svc._on_sample(clock, b"tick")
    svc._on_peer_sample(honest_key, b"block")
    order = [svc._take(0.0) for _ in range(202)]
    fast = service.INBOX_FAST_BYTES_PER_SOURCE // 18_502 + 1
    assert [item[1] for item in order[fast : fast + 2]] == [clock, honest_key]
    flood = [int.from_bytes(item[2][:2], "big") for item in order if item[1] == flood_key]
    assert flood == list(range(200))  # each source's own order is kept
