"""Property-based fuzzing of the OpenAPI schema (schemathesis) against the running service:
no 5xx, and every response matches its documented status, content type and schema."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest
import schemathesis
from hypothesis import HealthCheck, given, settings
from schemathesis.specs.openapi.checks import positive_data_acceptance

from tests.test_api_helpers import AUTH, live_server, make_app


@pytest.fixture(scope="module")
def live_url(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    tmp = tmp_path_factory.mktemp("fuzz")
    # short captures only: a fuzzed POST /capture really records on the small sim rig
    app = make_app(Path(tmp), max_capture_frames=6, max_upload_mb=1.0)
    with live_server(app) as url:
        yield url


@pytest.fixture(scope="module")
def api_schema(live_url: str) -> schemathesis.BaseSchema:
    schema = schemathesis.openapi.from_url(f"{live_url}/openapi.json")
    return schema.exclude(path="/events")  # an endless stream, tested in test_api_live


CONTENT_CHECKED = ("POST /capture", "POST /sequences")
"""Operations whose schema-valid requests may still be refused with a reason (422/415): the
sim rig's actions, the longest take and an archive's content are checked by the running
service, beyond what a schema can say."""


def _fuzz(operation: schemathesis.APIOperation) -> None:
    excluded = [positive_data_acceptance] if operation.label in CONTENT_CHECKED else []

    @given(case=operation.as_strategy())
    @settings(
        max_examples=12,
        deadline=None,
        derandomize=True,
        database=None,
        suppress_health_check=list(HealthCheck),
    )
    def check(case: schemathesis.Case) -> None:
        case.call_and_validate(headers=AUTH, timeout=30, excluded_checks=excluded)

    check()


def test_openapi_contract(api_schema: schemathesis.BaseSchema) -> None:
    # schemathesis' pytest plugin does not run on pytest 9, so each operation gets its own
    # hypothesis test here
    labels = []
    for result in api_schema.get_all_operations():
        operation = result.ok()
        _fuzz(operation)
        labels.append(operation.label)
    assert len(labels) >= 12, labels
