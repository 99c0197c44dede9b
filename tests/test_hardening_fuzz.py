"""Schema-driven fuzz of the HTTP API: schemathesis generates requests from ``app.openapi()`` —
valid ones and deliberately invalid ones (wrong types, missing and extra fields, odd strings,
huge numbers) — and sends them in-process to the real app (``create_app`` with the study router
over a real SQLite file, its lifespan started). No request may get a 5xx answer or crash the
app; after the fuzz the app still serves a participant and keeps what was stored.

Bounded: a few examples per operation and mode, derandomized (the same cases every run).
"""

from __future__ import annotations

import json

import pytest
from fastapi.testclient import TestClient
from hypothesis import HealthCheck, given, settings

schemathesis = pytest.importorskip("schemathesis")
from schemathesis import GenerationMode  # noqa: E402

from tests.test_security import CRED, R, build_app  # noqa: E402

EXAMPLES = 12


def _send(client: TestClient, case) -> tuple[int, str]:
    kw = case.as_transport_kwargs(base_url="http://localhost")
    body = {}
    if "json" in kw:
        body["content"] = json.dumps(kw["json"], allow_nan=True).encode()
        kw.setdefault("headers", {})["Content-Type"] = "application/json"
    elif kw.get("data") is not None:
        data = kw["data"]
        body["content"] = data if isinstance(data, bytes) else str(data).encode()
    headers = {k: str(v) for k, v in (kw.get("headers") or {}).items()}
    r = client.request(kw["method"], kw["url"], headers=headers, params=kw.get("params"),
                       content=body.get("content"))
    return r.status_code, r.text[:300]


@pytest.fixture(scope="module")
def fuzz_env(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("fuzz")
    api, router, store = build_app(tmp)
    with TestClient(api, raise_server_exceptions=False, base_url="http://localhost") as client:
        made = client.post("/study/api/researcher/participants", headers=R).json()
        yield client, api, made["token"], store
    store.close()


def test_fuzz_the_openapi_spec_finds_no_server_error(fuzz_env) -> None:
    client, api, token, store = fuzz_env
    schema = schemathesis.openapi.from_dict(api.openapi())
    ops = [o.ok() for o in schema.get_all_operations()]
    assert len(ops) >= 12
    authed = {"authorization": f"Bearer {CRED}", "x-participant-token": token}
    failures: list[str] = []
    statuses: dict[int, int] = {}
    sent = 0
    for op in ops:
        header_names = {p.name.lower() for p in op.headers} if op.headers else set()
        fixed = {k: v for k, v in authed.items() if k in header_names}
        for mode in (GenerationMode.POSITIVE, GenerationMode.NEGATIVE):
            for headers in ({}, fixed) if fixed else ({},):
                strategy = op.as_strategy(generation_mode=mode, headers=headers or None)

                @settings(max_examples=EXAMPLES, deadline=None, derandomize=True, database=None,
                          suppress_health_check=list(HealthCheck))
                @given(case=strategy)
                def run(case) -> None:
                    nonlocal sent
                    status, text = _send(client, case)
                    sent += 1
                    statuses[status] = statuses.get(status, 0) + 1
                    if status >= 500:
                        failures.append(f"{case.method} {case.formatted_path} -> {status}: {text}")

                try:
                    run()
                except Exception as exc:  # schemathesis could not build a case for this mode
                    if "Unsatisfiable" not in type(exc).__name__:
                        raise
    assert sent > 200
    # both refusals and accepted requests were exercised (the credentials reached the routes)
    assert statuses.get(200, 0) > 10 and statuses.get(422, 0) > 20 and statuses.get(401, 0) > 20, statuses
    assert not failures, "\n".join(failures[:10])
    # the app still works and kept its state
    assert client.get("/healthz").json()["status"] == "ok"
    step = client.get("/study/api/me/next", headers={"X-Participant-Token": token})
    assert step.status_code == 200
    prog = client.get("/study/api/researcher/progress", headers=R).json()
    assert len(prog["participants"]) >= 1
