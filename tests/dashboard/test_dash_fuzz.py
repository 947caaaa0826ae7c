"""Fuzz the dashboard's REST API from its own OpenAPI schema (schemathesis): never a 500."""

import pytest
import schemathesis
from hypothesis import HealthCheck, given, settings

from bftslam.inprocess import run_in_process
from bftslam.run_config import RunConfig
from dashboard.app import create_app
from dashboard.read_model import ReadModel
from simulator.scenario import default_scenario


@pytest.fixture(scope="module")
def api_schema():
    model = ReadModel("sim")
    spec = RunConfig(
        default_scenario().with_overrides(comm_range=100.0),
        byzantine=(7,),
        attack="random:9",
        seed=5,
        duration_s=300.0,
    )
    run_in_process(spec, tap=lambda key, payload, t: model.ingest(key, payload, wall=t))
    return schemathesis.openapi.from_asgi("/openapi.json", create_app(model))


def test_api_never_fails_on_any_input(api_schema):
    operations = [result.ok() for result in api_schema.get_all_operations()]
    assert len(operations) >= 10

    for operation in operations:

        @settings(max_examples=25, deadline=None, suppress_health_check=list(HealthCheck))
        @given(case=operation.as_strategy())
        def fuzz(case):
            response = case.call()
            assert response.status_code < 500, (case.path, case.query, response.text[:200])
            if response.status_code == 200:
                case.validate_response(response)

        fuzz()
