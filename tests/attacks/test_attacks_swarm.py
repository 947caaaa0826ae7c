"""Every attack in a short simulated swarm (``bftslam.inprocess``): the honest nodes agree on
one chain and one state, and each attack leaves the trace its unit test predicts.

Six robots in radio range of each other for 400 simulated seconds, robots 4 and 5 Byzantine.
"""

from __future__ import annotations

from collections import Counter

import pytest
from attack_harness import canonical_signers

from bftslam.inprocess import InProcessResult, run_in_process
from bftslam.run_config import RunConfig
from contracts import RefusalReason, Status
from simulator.scenario import default_scenario

BYZANTINE = (4, 5)
SCENARIO = default_scenario().with_overrides(
    comm_range=100.0, n_robots=6, initial_poses=(), seed=2, duration_s=400.0
)
SPECS = {
    "constant": "constant:9",
    "random": "random:9",
    "collude": "collude:2@4,5",
    "spam": "spam",
    "sybil": "sybil:3",
    "forge": "forge",
    "equivocate": "equivocate",
    "replay": "replay:8",
    "swap": "swap",
}


@pytest.fixture(scope="module", params=sorted(SPECS))
def run(request: pytest.FixtureRequest) -> tuple[str, InProcessResult]:
    spec = RunConfig(
        SCENARIO,
        byzantine=BYZANTINE,
        attack=SPECS[request.param],
        seed=3,
        node_overrides={"pgo_interval_s": 1e9},
    )
    return request.param, run_in_process(spec)


def honest(result: InProcessResult) -> dict:
    return {r: n for r, n in result.nodes.items() if r not in BYZANTINE}


def drops(result: InProcessResult) -> Counter[str]:
    total: Counter[str] = Counter()
    for node in honest(result).values():
        total.update({k: v for k, v in node.counters.items() if k.startswith("dropped:")})
    return total


def attack_counters(result: InProcessResult) -> Counter[str]:
    total: Counter[str] = Counter()
    for robot in BYZANTINE:
        counters = result.nodes[robot].counters
        total.update({k: v for k, v in counters.items() if k.startswith("attack:")})
    return total


def test_honest_nodes_agree(run: tuple[str, InProcessResult]) -> None:
    _, result = run
    nodes = honest(result).values()
    assert len({(n.ledger.head.hash, n.ledger.state.state_root()) for n in nodes}) == 1
    assert all(n.counters["runtime_errors"] == 0 for n in nodes)
    assert min(n.ledger.head.height for n in nodes) >= 0.6 * 400 / 5  # forge costs the most


def test_the_attack_leaves_its_trace(run: tuple[str, InProcessResult]) -> None:
    kind, result = run
    observer = honest(result)[0]
    ledger = observer.ledger
    records = ledger.state.contract.records
    byzantine = [r for r in records if r.proposal.sender in BYZANTINE]
    dropped, acted = drops(result), attack_counters(result)
    if kind in ("constant", "random", "swap"):
        assert byzantine and all(r.status is not Status.VALIDATED for r in byzantine)
    elif kind == "collude":
        assert byzantine  # two colluders validate only with honest witnesses of the anchor
    elif kind == "spam":
        assert acted["attack:spam_broke"] == 2
        assert all(ledger.state.contract.balances[r] == 0 for r in BYZANTINE)
        spam = [r for r in byzantine if r.proposal.scene.startswith("spam-")]
        assert len(spam) == 2 * 100
    elif kind == "sybil":
        assert dropped["dropped:tx:unknown_sender"] > 0 and dropped["dropped:tx:bad_signature"] > 0
        assert {r.proposal.sender for r in records} <= set(result.genesis.authority_ids)
    elif kind == "forge":
        assert dropped["dropped:block:bad_signature"] == dropped["dropped:block:bad_state_root"] > 0
        assert not canonical_signers(observer) & set(BYZANTINE)
    elif kind == "equivocate":
        evidence = {tuple(n.ledger.equivocations) for n in honest(result).values()}
        assert len(evidence) == 1  # every honest node holds the same evidence
        (found,) = evidence
        assert len(found) == acted["attack:equivocations"] > 0
        assert {e.signer for e in found} <= set(BYZANTINE)
    elif kind == "replay":
        assert dropped["dropped:tx:replay"] > 0
        assert any(r.reason is RefusalReason.REPLAY for r in byzantine)
    else:  # pragma: no cover - every kind has its check
        pytest.fail(kind)
