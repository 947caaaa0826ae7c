"""The dashboard API over a read model fed by a real in-process run (8 robots, 2 Byzantine)."""

import itertools
import json

import pytest
from fastapi.testclient import TestClient

from dashboard.app import create_app
from dashboard.canonical import MAX_CHAIN_BLOCKS
from dashboard.map_view import DEFAULT_MAX_POINTS, MAX_MAX_POINTS
from dashboard.read_model import ReadModel
from node.keys import Keys
from runfiles.recording import RunWriter, decode_payload

HEX64 = "ab" * 32
BYZANTINE = (6, 7)  # of the shared run (conftest.dense_run)


@pytest.fixture(scope="module")
def run(dense_run):
    return dense_run


@pytest.fixture(scope="module")
def model(run):
    result, messages = run
    keys = Keys(result.genesis.swarm)
    model = ReadModel(result.genesis.swarm)
    meta = {"type": "run", "v": 2, "robots": 8, "byzantine": list(BYZANTINE), "attack": "x"}
    model.ingest(keys.swarm_topic("run"), json.dumps(meta).encode(), wall=0.0)
    for key, payload, t in messages:
        model.ingest(key, payload, wall=1000.0 + t)
    return model


@pytest.fixture(scope="module")
def client(model):
    with TestClient(create_app(model)) as c:
        yield c


def test_health_counts_messages_without_drops(client, run):
    body = client.get("/healthz").json()
    assert body["status"] == "ok"
    assert body["messages"] == len(run[1]) + 1
    assert body["nodes"] == 8
    assert body["dropped"] == {}


def test_nodes_list_matches_the_runtimes(client, run):
    result, _ = run
    nodes = client.get("/api/nodes").json()
    assert [n["id"] for n in nodes] == list(range(8))
    for n in nodes:
        runtime = result.nodes[n["id"]]
        assert n["head"]["height"] == runtime.ledger.head.height
        assert n["head"]["hash"] == runtime.ledger.head.hash.hex()
        assert n["balance"] == runtime.ledger.state.contract.balances[n["id"]]
        assert n["byzantine"] == (n["id"] in BYZANTINE)
        assert n["mode"] == "secured"
        assert n["final"] is True
        assert n["last_seen_t"] == pytest.approx(600.0, abs=0.5)
        assert n["last_seen_wall"] == pytest.approx(1600.0, abs=0.5)
        assert len(n["neighbours"]) == 7


def test_blocks_pagination_and_limits(client):
    first = client.get("/api/nodes/0/blocks", params={"limit": 10}).json()
    heights = [b["height"] for b in first["blocks"]]
    assert len(heights) == 10 and heights == sorted(heights)
    second = client.get(
        "/api/nodes/0/blocks", params={"from_height": first["next_from_height"], "limit": 10}
    ).json()
    assert second["blocks"][0]["height"] > heights[-1]
    default = client.get("/api/nodes/0/blocks").json()
    assert default["limit"] == 50 and len(default["blocks"]) <= 50
    everything = client.get("/api/nodes/0/blocks", params={"limit": MAX_CHAIN_BLOCKS}).json()
    tail = client.get(
        "/api/nodes/0/blocks", params={"from_height": everything["blocks"][-1]["height"]}
    ).json()
    assert len(tail["blocks"]) == 1 and tail["next_from_height"] is None
    for bad in ({"limit": 0}, {"limit": 1000}, {"limit": "x"}, {"from_height": -1}):
        assert client.get("/api/nodes/0/blocks", params=bad).status_code == 422


def test_blocks_are_each_nodes_canonical_chain_as_gossip_shows_it(client, run):
    result, _ = run
    for robot, runtime in result.nodes.items():
        page = client.get(f"/api/nodes/{robot}/blocks", params={"limit": MAX_CHAIN_BLOCKS}).json()
        assert page["source"] == "gossip"  # no chain queryable behind an in-process tap
        canonical = [h.hex() for h in runtime.ledger.canonical_hashes()]
        served = [b["hash"] for b in page["blocks"]]
        assert served, robot
        assert served == canonical[-len(served) :], robot
        assert len(served) == min(MAX_CHAIN_BLOCKS, len(canonical) - 1), robot
        assert all(b["parent_hash"] == a["hash"] for a, b in itertools.pairwise(page["blocks"]))


def test_block_by_height_and_hash_and_transactions(client):
    blocks = client.get("/api/nodes/0/blocks", params={"limit": 200}).json()["blocks"]
    with_tx = next(b for b in blocks if b["transactions"])
    by_height = client.get(f"/api/nodes/0/blocks/{with_tx['height']}").json()
    by_hash = client.get(f"/api/nodes/0/blocks/{with_tx['hash'].upper()}").json()
    assert by_height == by_hash == with_tx
    tx = with_tx["transactions"][0]
    found = client.get(f"/api/nodes/0/transactions/{tx['tx_id']}").json()
    assert found["tx"] == tx
    assert found["block_hash"] == with_tx["hash"]
    assert found["block_height"] == with_tx["height"]
    assert "proposal" in tx


def test_unknown_things_are_404_and_bad_ids_422(client):
    cases_404 = [
        "/api/nodes/99",
        "/api/nodes/99/blocks",
        "/api/nodes/99/loop-closures",
        "/api/nodes/0/blocks/999999",
        f"/api/nodes/0/blocks/{HEX64}",
        f"/api/nodes/0/transactions/{HEX64}",
        "/api/reputation?node=99",
        "/api/map?node=99",
    ]
    for url in cases_404:
        r = client.get(url)
        assert r.status_code == 404, url
        assert r.json()["detail"]
    cases_422 = [
        "/api/nodes/x",
        "/api/nodes/-1/blocks",
        "/api/nodes/0/blocks/not-a-hash",
        "/api/nodes/0/transactions/xyz",
        "/api/nodes/0/loop-closures?status=maybe",
        "/api/reputation?node=-2",
        "/api/map?node=abc",
        "/api/map?max_points=1",
    ]
    for url in cases_422:
        assert client.get(url).status_code == 422, url


def test_loop_closure_status_filter(client, run):
    result, _ = run
    everything = client.get("/api/nodes/0/loop-closures").json()
    assert everything["t"] == pytest.approx(600.0)
    records = result.nodes[0].ledger.state.contract.records
    assert len(everything["items"]) == len(records) > 0
    total = 0
    for status in ("validated", "pending", "refused"):
        body = client.get("/api/nodes/0/loop-closures", params={"status": status}).json()
        assert all(item["status"] == status for item in body["items"])
        assert len(body["items"]) == everything["counts"][status]
        total += len(body["items"])
    assert total == len(everything["items"])
    validated = client.get("/api/nodes/0/loop-closures?status=validated").json()["items"]
    assert validated, "the dense run validates loop closures"
    assert all(item["security_level"] >= 1 for item in validated)
    # the constant attack never gets a Byzantine robot's closure validated
    assert not any(item["sender"] in BYZANTINE for item in validated)


def test_consensus_agrees_at_the_end_of_the_run(client, run):
    result, _ = run
    body = client.get("/api/consensus").json()
    assert body["nodes"] == 8
    assert body["heads_agree"] is True
    assert body["state_roots_agree"] is True
    assert body["min_height"] == body["max_height"] == result.nodes[0].ledger.head.height
    for head in body["heads"]:
        runtime = result.nodes[head["node"]]
        assert head["reorgs"] == runtime.counters["reorgs"]
        assert head["equivocations"] == len(runtime.ledger.equivocations)
    assert body["forks_seen"] == len(body["forks"]) or len(body["forks"]) == 20
    for fork in body["forks"]:
        assert len({b["hash"] for b in fork["blocks"]}) >= 2


def test_reputation_defaults_to_a_node_and_marks_byzantine(client, run):
    result, _ = run
    body = client.get("/api/reputation", params={"node": 3}).json()
    contract = result.nodes[3].ledger.state.contract
    assert body["node"] == 3
    assert {e["robot"]: e["balance"] for e in body["entries"]} == dict(contract.balances)
    assert {e["robot"] for e in body["entries"] if e["byzantine"]} == set(BYZANTINE)
    assert client.get("/api/reputation").status_code == 200


def test_map_aligns_the_estimate_and_reports_ape(client, run):
    result, _ = run
    body = client.get("/api/map", params={"node": 0}).json()
    assert body["node"] == 0
    assert body["byzantine"] == list(BYZANTINE)
    estimated = {t["robot"] for t in body["estimate"]}
    assert estimated == set(result.nodes[0].latest_estimate_json["included"])
    assert {t["robot"] for t in body["ground_truth"]} == set(range(8))
    assert len(body["positions"]) == 8
    assert body["aligned"] is True
    ape = body["ape"]
    assert 0.0 <= ape["rmse"] < 5.0
    assert ape["matched"] >= 2
    assert client.get("/api/map").status_code == 200


def test_map_thins_long_trajectories_to_max_points(client):
    full = client.get("/api/map", params={"node": 0, "max_points": MAX_MAX_POINTS}).json()
    default = client.get("/api/map", params={"node": 0}).json()
    thin = client.get("/api/map", params={"node": 0, "max_points": 10}).json()
    assert default["max_points"] == DEFAULT_MAX_POINTS and thin["max_points"] == 10
    assert thin["ape"] == full["ape"]  # the APE uses every pose
    for kind in ("estimate", "ground_truth"):
        for whole, few, some in zip(full[kind], thin[kind], default[kind], strict=True):
            assert len(whole["poses"]) == whole["total_poses"] == few["total_poses"]
            assert len(few["poses"]) == min(10, whole["total_poses"])
            assert len(some["poses"]) == min(DEFAULT_MAX_POINTS, whole["total_poses"])
            assert few["poses"][0] == whole["poses"][0]
            assert few["poses"][-1] == whole["poses"][-1]
            assert all(p in whole["poses"] for p in few["poses"])
    for bad in (1, MAX_MAX_POINTS + 1, "x"):
        assert client.get("/api/map", params={"max_points": bad}).status_code == 422


def test_map_draws_loop_closures_between_optimised_keyframes(client, run):
    result, _ = run
    body = client.get("/api/map", params={"node": 0, "max_points": MAX_MAX_POINTS}).json()
    records = result.nodes[0].ledger.state.contract.records
    assert body["loop_closures_total"] == len(records)
    edges = body["loop_closure_edges"]
    statuses = {e["status"] for e in edges}
    assert "validated" in statuses and statuses - {"validated"}, statuses
    assert len(edges) == len(records)  # an aligned map places every end
    shown = {
        (kind, t["robot"], int(p[0])): p[1:3]
        for kind in ("estimate", "ground_truth")
        for t in body[kind]
        for p in t["poses"]
    }
    used = {tuple(int(v) for v in lc[:4]) for lc in body["loop_closures"]}
    details = {r["index"]: r for r in client.get("/api/nodes/0/loop-closures").json()["items"]}
    for e in edges:
        r = details[e["index"]]
        assert all(e[k] == r[k] for k in ("status", "security_level", "sender", "receiver"))
        assert e["sender_xy"] == shown[(e["sender_end"], e["sender"], r["sender_keyframe"])]
        assert e["receiver_xy"] == shown[(e["receiver_end"], e["receiver"], r["receiver_keyframe"])]
        for end in ("sender", "receiver"):  # only robots the map leaves out stand at the truth
            in_map = e[end] in body["included"]
            assert e[f"{end}_end"] == ("estimate" if in_map else "ground_truth"), e
        key = (e["sender"], r["sender_keyframe"], e["receiver"], r["receiver_keyframe"])
        assert e["used"] == (key in used)
        if e["used"]:  # secured mode: validated and pending closures enter, refused never
            assert e["status"] != "refused"
    assert [e["index"] for e in edges] == sorted(e["index"] for e in edges)


def test_map_places_scenes_where_their_keyframes_are(client, run):
    result, _ = run
    body = client.get("/api/map", params={"node": 0}).json()
    names = {s["name"] for s in body["scenes"]}
    closed = {r.proposal.scene for r in result.nodes[0].ledger.state.contract.records}
    assert closed <= names
    xs = [p[1] for t in body["ground_truth"] for p in t["poses"]]
    ys = [p[2] for t in body["ground_truth"] for p in t["poses"]]
    for scene in body["scenes"]:
        assert scene["observations"] >= 1
        assert min(xs) <= scene["x"] <= max(xs) and min(ys) <= scene["y"] <= max(ys)


def test_byzantine_robots_without_run_metadata_come_from_the_statuses(run):
    result, messages = run
    model = ReadModel(result.genesis.swarm)
    keys = Keys(result.genesis.swarm)
    for key, payload, t in messages:
        if keys.parse(key)[1] == "status":
            model.ingest(key, payload, wall=t)
    assert model.run() is None
    assert model.byzantine() == set(BYZANTINE)
    with TestClient(create_app(model)) as c:
        nodes = c.get("/api/nodes").json()
        assert {n["id"] for n in nodes if n["byzantine"]} == set(BYZANTINE)
        entries = c.get("/api/reputation", params={"node": 0}).json()["entries"]
        assert {e["robot"] for e in entries if e["byzantine"]} == set(BYZANTINE)


def test_proximity_and_run(client):
    prox = client.get("/api/proximity").json()
    assert prox["t"] == pytest.approx(600.0, abs=0.5)
    assert len(prox["edges"]) == 28  # everyone in range: 8 choose 2
    run_info = client.get("/api/run").json()
    assert run_info["known"] is True and run_info["byzantine"] == list(BYZANTINE)


def test_static_page_and_openapi(client):
    page = client.get("/")
    assert page.status_code == 200 and "text/html" in page.headers["content-type"]
    assert "app.js" in page.text
    for asset in ("/static/app.js", "/static/style.css"):
        assert client.get(asset).status_code == 200
    paths = client.get("/openapi.json").json()["paths"]
    assert "/api/nodes/{node_id}/blocks" in paths and "/api/map" in paths


def test_token_protects_the_api_only(model):
    with TestClient(create_app(model, token="s3cret")) as c:
        assert c.get("/healthz").status_code == 200
        assert c.get("/").status_code == 200
        assert c.get("/api/nodes").status_code == 401
        assert c.get("/api/nodes", headers={"Authorization": "Bearer nope"}).status_code == 401
        assert c.get("/api/nodes", headers={"Authorization": "Bearer s3cret"}).status_code == 200
        assert c.get("/api/nodes", headers={"Authorization": "Basic s3cret"}).status_code == 401
        unauthorised = c.get("/api/consensus")
        assert unauthorised.headers["www-authenticate"] == "Bearer"


def test_a_token_in_the_query_string_no_longer_authenticates(model):
    """Query strings end up in access logs and browser histories: only the header counts."""
    with TestClient(create_app(model, token="s3cret")) as c:
        assert c.get("/api/consensus", params={"token": "s3cret"}).status_code == 401
        assert c.get("/api/nodes?token=s3cret").status_code == 401
        header = {"Authorization": "Bearer s3cret"}
        assert c.get("/api/nodes?token=wrong", headers=header).status_code == 200


def test_openapi_shows_the_bearer_scheme_only_when_a_token_is_required(model):
    with TestClient(create_app(model, token="s3cret")) as c:
        schema = c.get("/openapi.json").json()
    scheme = schema["components"]["securitySchemes"]["HTTPBearer"]
    assert scheme["type"] == "http" and scheme["scheme"] == "bearer"
    assert "Authorization: Bearer" in scheme["description"]
    api = {p: item for p, item in schema["paths"].items() if p.startswith("/api")}
    assert len(api) >= 8
    for path, item in api.items():
        assert all(op["security"] == [{"HTTPBearer": []}] for op in item.values()), path
    assert "security" not in schema["paths"]["/healthz"]["get"]
    with TestClient(create_app(model)) as c:
        open_schema = c.get("/openapi.json").json()
    assert "securitySchemes" not in open_schema.get("components", {})


def test_empty_model_serves_every_endpoint_without_500():
    with TestClient(create_app(ReadModel("lab"))) as c:
        assert c.get("/api/nodes").json() == []
        assert c.get("/api/consensus").json()["heads_agree"] is False
        assert c.get("/api/proximity").json() == {"t": None, "edges": []}
        assert c.get("/api/run").json()["known"] is False
        assert c.get("/api/map").status_code == 404
        assert c.get("/api/reputation").status_code == 404


def test_bad_input_is_counted_never_raised():
    model = ReadModel("lab")
    keys = Keys("lab")
    bad = [
        (keys.robot(1, "status"), b"\xff\xfe"),
        (keys.robot(1, "status"), b"[1, 2]"),
        (keys.robot(1, "status"), b'{"type": "status", "t": NaN}'),
        (keys.robot(1, "estimate"), b'{"type": "estimate", "robot": 2}'),
        (keys.robot(1, "block"), b"\x00garbage"),
        (keys.robot(1, "tx"), b""),
        (keys.swarm_topic("proximity"), b'{"type": "proximity"}'),
        (keys.swarm_topic("groundtruth"), b"{}"),
        (keys.swarm_topic("run"), b'{"type": "run", "x": Infinity}'),
        (keys.swarm_topic("clock"), b'{"t": "soon"}'),
        ("other/lab/robot/1/status", b"{}"),
        ("bftslam/lab/robot/x/status", b"{}"),
    ]
    for key, payload in bad:
        model.ingest(key, payload)
    model.ingest_record(keys.robot(1, "block"), {"undecodable": "decode_error", "hex": ""})
    model.ingest_record(keys.robot(1, "block"), {"type": "block", "hash": "zz"})
    model.ingest(keys.robot(1, "status"), None)  # type: ignore[arg-type]
    drops = model.drops()
    assert sum(drops.values()) == len(bad) + 3
    assert model.node_ids() == []
    assert model.messages == len(bad) + 3


def _block_record(height):
    tx = {"tx_id": f"{height:064x}", "kind": 1, "sender": 0, "nonce": height, "signature": ""}
    return {
        "type": "block",
        "hash": f"{height + 10**6:064x}",
        "height": height,
        "parent_hash": "00" * 32,
        "timestamp_ms": height * 1000,
        "signer": 0,
        "difficulty": 2,
        "tx_root": "00" * 32,
        "state_root": "00" * 32,
        "signature": "",
        "transactions": [tx],
    }


def test_block_window_keeps_the_last_200_and_forgets_their_transactions():
    model = ReadModel("lab")
    key = Keys("lab").robot(0, "block")
    for height in range(300):
        model.ingest_record(key, _block_record(height))
        model.ingest_record(key, _block_record(height))  # duplicates are not double-counted
    kept = model.blocks(0, 0, 1000)
    assert kept.source == "gossip"
    assert [b.height for b in kept.blocks] == list(range(100, 300))
    assert model.block(0, height=99) is None
    assert model.block(0, hash_=_block_record(99)["hash"]) is None
    assert model.block(0, height=100).hash == _block_record(100)["hash"]
    assert model.transaction(0, f"{99:064x}") is None
    assert model.transaction(0, f"{299:064x}").block_height == 299
    assert model.drops() == {}


def test_from_mcap_gives_the_same_view_as_live_bytes(run, client, tmp_path):
    result, messages = run
    path = tmp_path / "run.mcap"
    keys = Keys(result.genesis.swarm)
    with RunWriter(path) as writer:
        for i, (key, payload, _t) in enumerate(messages):
            topic = keys.parse(key)[1]
            if topic not in ("posegraph", "head", "sensor"):  # not compared: keep the test fast
                writer.write(key, decode_payload(topic, payload), 10**9 + i)
    replayed = ReadModel.from_mcap(path)
    assert replayed.swarm == result.genesis.swarm
    assert replayed.drops() == {}
    with TestClient(create_app(replayed)) as c:
        for url in ("/api/consensus", "/api/proximity", "/api/nodes/2/loop-closures"):
            assert c.get(url).json() == client.get(url).json(), url
        assert (
            c.get("/api/nodes/0/blocks?limit=200").json()
            == client.get("/api/nodes/0/blocks?limit=200").json()
        )
        assert c.get("/api/map?node=1").json()["ape"] == client.get("/api/map?node=1").json()["ape"]


def test_from_mcap_rejects_other_files(tmp_path):
    bad = tmp_path / "x.mcap"
    bad.write_bytes(b"not an mcap file")
    with pytest.raises(ValueError):
        ReadModel.from_mcap(bad)
