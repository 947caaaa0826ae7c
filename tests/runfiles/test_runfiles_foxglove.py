"""A recording Foxglove can open: every schema keeps to the rules of Foxglove's JSON-schema
parser, every recorded message of a real run validates against its channel's schema, and the
derived ``foxglove.*`` channels draw the map."""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path

import jsonschema
import pytest
from mcap.reader import make_reader

from bftslam.inprocess import run_in_process
from bftslam.recorder import Recorder
from bftslam.run_config import RunConfig
from node.documents import RunInfo
from node.keys import Keys
from runfiles.recording import read_run
from runfiles.recording.foxglove import SCHEMAS
from runfiles.recording.schemas import KIND_SCHEMAS, foxglove_problems, topic_schema
from simulator.scenario import default_scenario

SWARM = "fox"
KEYS = Keys(SWARM)
SHORT = default_scenario().with_overrides(comm_range=100.0, duration_s=400.0)


@pytest.mark.parametrize("kind", sorted(KIND_SCHEMAS))
def test_every_topic_schema_keeps_to_foxglove_s_rules(kind):
    schema = topic_schema(kind)
    jsonschema.Draft202012Validator.check_schema(schema)
    assert foxglove_problems(schema) == []
    assert all(p.get("type") or p.get("oneOf") for p in schema["properties"].values())


@pytest.mark.parametrize("name", sorted(SCHEMAS))
def test_the_derived_schemas_keep_to_foxglove_s_rules(name):
    jsonschema.Draft202012Validator.check_schema(SCHEMAS[name])
    assert SCHEMAS[name]["title"] == name
    assert foxglove_problems(SCHEMAS[name]) == []


@pytest.mark.parametrize(
    ("schema", "problem"),
    [
        ({"title": "x", "oneOf": [{"type": "object"}]}, "not an object schema"),
        ({"type": "object", "properties": {"robot": {}}}, "$.robot: type None"),
        ({"type": "object", "properties": {"t": {"type": ["number", "null"]}}}, "type ['number'"),
        (
            {
                "type": "object",
                "properties": {"poses": {"type": "array", "items": {"type": "array"}}},
            },
            "array items of type 'array'",
        ),
        ({"type": "object", "properties": {"head": {"type": "object"}}}, "$.head: not an object"),
    ],
)
def test_the_rule_checker_finds_what_foxglove_refuses(schema, problem):
    """The schemas of the recorder before this change: a oneOf root, untyped properties."""
    found = foxglove_problems(schema)
    assert found and problem in found[0]


@pytest.fixture(scope="module")
def recording(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("fox") / "run.mcap"
    recorder = Recorder(SWARM, out)
    recorder.start()
    run = RunInfo(swarm=SWARM, robots=8, byzantine=(7,), attack="constant:9", mode="secured")
    recorder.on_sample(KEYS.swarm_topic("run"), json.dumps(run.to_json()).encode())
    spec = RunConfig(SHORT, byzantine=(7,), attack="constant:9", seed=2, swarm=SWARM)
    run_in_process(spec, tap=lambda key, payload, _t: recorder.on_sample(key, payload))
    control = {"type": "control", "v": 1, "command": "finish", "t": 400.0, "wall_s": 3.0}
    recorder.on_sample(KEYS.swarm_topic("control"), json.dumps(control).encode())
    summary = recorder.stop()
    assert summary.dropped == 0 and summary.undecodable == {}
    return out


def test_every_recorded_message_validates_against_its_channel_schema(recording):
    kinds: Counter[str] = Counter()
    with recording.open("rb") as stream:
        reader = make_reader(stream)
        summary = reader.get_summary()
        assert summary is not None
        for schema in summary.schemas.values():
            assert schema.encoding == "jsonschema"
            assert foxglove_problems(json.loads(schema.data)) == [], schema.name
        validators = {
            sid: jsonschema.Draft202012Validator(json.loads(s.data))
            for sid, s in summary.schemas.items()
        }
        for schema, channel, message in reader.iter_messages():
            record = json.loads(message.data)
            errors = list(validators[schema.id].iter_errors(record))
            assert not errors, f"{channel.topic}: {errors[0].message}"
            kinds[schema.name] += 1
            if schema.name.startswith("bftslam."):
                t = record.get("t")
                if isinstance(t, int | float):  # simulated time in publish_time
                    assert message.publish_time == round(t * 1e9)
    for topic in ("clock", "proximity", "groundtruth", "sensor", "estimate", "status"):
        assert kinds[f"bftslam.{topic}"] > 0, topic
    for topic in ("tx", "block", "head", "posegraph", "run", "control"):
        assert kinds[f"bftslam.{topic}"] > 0, topic
    assert kinds["foxglove.PosesInFrame"] > 0 and kinds["foxglove.SceneUpdate"] > 0


def test_the_derived_channels_draw_every_robot_and_the_map(recording):
    derived = [(t, m) for t, _ns, m in read_run(recording, derived=True) if "/foxglove/" in t]
    topics = {t for t, _ in derived}
    prefix = f"bftslam/{SWARM}/foxglove"
    assert f"{prefix}/robots" in topics and f"{prefix}/scenes" in topics
    estimates = [m for t, _ns, m in read_run(recording) if t.endswith("/robot/0/estimate")]
    mapped = [entry["robot"] for entry in estimates[-1]["poses"]]
    assert {f"{prefix}/robot/0/trajectory/{r}" for r in mapped} <= topics
    robots = [m for t, m in derived if t == f"{prefix}/robots"][-1]
    assert sorted(e["id"] for e in robots["entities"]) == sorted(f"robot {r}" for r in range(8))
    trajectory = [m for t, m in derived if t == f"{prefix}/robot/0/trajectory/0"][-1]
    assert trajectory["frame_id"] == "map_0"
    assert len(trajectory["poses"]) == len(estimates[-1]["poses"][0]["poses"]) > 10
    assert not any("/foxglove/" in t for t, _ns, _m in read_run(recording))  # swarm only
