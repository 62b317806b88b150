"""Property-based fuzzing of the OpenAPI schema (schemathesis) against the running service:
no 5xx, and every response matches its documented status, content type and schema; then
every parameter and body field of every operation with hostile values (NaN, Infinity,
huge and tiny numbers, long strings, NUL, traversal): still no 5xx, and valid JSON back."""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path
from typing import Any
from urllib.parse import quote

import httpx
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


CONTENT_CHECKED = ("POST /capture", "POST /sequences", "POST /capture/stop")
"""Operations whose schema-valid requests may still be refused with a reason (422/415/409):
the sim rig's actions, the longest take and an archive's content are checked by the running
service, beyond what a schema can say, and there may be no capture to stop."""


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


HOSTILE_VALUES: tuple[object, ...] = (
    float("nan"),
    float("inf"),
    float("-inf"),
    1e308,
    -1e308,
    1e-300,
    2**64,
    -(2**63),
    "x" * 20_000,
    "",
    "\x00",
    "../../../etc/passwd",
    [],
    {},
    None,
    True,
)
VALID_PATH = {"sequence_id": "20260101T000000-abcdef", "frame_index": "0", "camera_id": "cam00"}


def _body_fields(spec: dict[str, Any], operation: dict[str, Any]) -> list[str]:
    """Property names of an operation's JSON body (through $ref and anyOf)."""
    content = operation.get("requestBody", {}).get("content", {})
    schema = content.get("application/json", {}).get("schema")
    if schema is None:
        return []
    names: set[str] = set()
    pending = [schema]
    while pending:
        item = pending.pop()
        if "$ref" in item:
            item = spec["components"]["schemas"][item["$ref"].rsplit("/", 1)[1]]
        names.update(item.get("properties", {}))
        pending += item.get("anyOf", []) + item.get("oneOf", [])
    return sorted(names)


def _hostile_requests(spec: dict[str, Any]) -> Iterator[tuple[str, str, dict[str, Any]]]:
    for path, methods in spec["paths"].items():
        for method, operation in methods.items():
            params = operation.get("parameters", [])
            base_path = path.format(**VALID_PATH)
            for param in params:
                for value in HOSTILE_VALUES:
                    text = json.dumps(value) if not isinstance(value, str) else value
                    if param["in"] == "path":
                        url = path.format(**{**VALID_PATH, param["name"]: quote(text, safe="")})
                        yield method, url, {}
                    elif param["in"] == "query":
                        yield method, base_path, {"params": {param["name"]: text}}
            for field in _body_fields(spec, operation):
                for value in HOSTILE_VALUES:
                    body = json.dumps({"frames": 2, field: value})  # NaN stays a bare NaN
                    yield method, base_path, {"content": body}


def _not_json(constant: str) -> None:
    raise AssertionError(f"{constant} is not JSON")


def test_hostile_values_in_every_field_give_no_5xx(live_url: str) -> None:
    spec = httpx.get(f"{live_url}/openapi.json").json()
    headers = {**AUTH, "Content-Type": "application/json"}
    failures, sent = [], 0
    with httpx.Client(base_url=live_url, headers=headers, timeout=30) as client:
        for method, url, extra in _hostile_requests(spec):
            if url == "/events":
                continue
            if method.upper() == "POST" and url == "/sequences":
                extra = {**extra, "headers": {"Content-Type": "application/octet-stream"}}
                extra.setdefault("content", b"not an archive")
            reply = client.request(method.upper(), url, **extra)
            sent += 1
            if reply.status_code >= 500:
                failures.append((method, url, extra, reply.status_code, reply.text[:200]))
            elif "json" in reply.headers.get("content-type", ""):
                json.loads(reply.text, parse_constant=_not_json)  # no bare NaN in an error
            if method.upper() == "POST" and url == "/capture" and reply.status_code == 202:
                client.post("/capture/stop")
    assert failures == [], failures[:5]
    assert sent > 300, sent
