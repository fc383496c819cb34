"""schemathesis over the served OpenAPI schema: no request it makes gets a 5xx.

(Driven through each operation's hypothesis strategy inside one test: schemathesis'
lazy `from_fixture` loader does not run under pytest 9.)"""

from __future__ import annotations

import json

import httpx
import schemathesis
from hypothesis import HealthCheck, given, settings
from schemathesis.checks import not_a_server_error

EXAMPLES = 15  # per operation


def test_no_server_errors(server):
    schema = schemathesis.openapi.from_url(server.url + "/openapi.json")
    ops, failures = 0, []
    for result in schema.get_all_operations():
        op = result.ok()
        ops += 1

        @given(case=op.as_strategy())
        @settings(
            max_examples=EXAMPLES,
            deadline=None,
            suppress_health_check=list(HealthCheck),
            derandomize=True,
            database=None,
        )
        def run(case):
            case.call_and_validate(checks=[not_a_server_error], timeout=30)

        try:
            run()
        except Exception as e:  # collect them all, then report
            failures.append(f"{op.method.upper()} {op.path}: {str(e)[:2000]}")
    assert ops >= 12
    # hostile inputs schemathesis does not make: JSON nested 10,000 deep, NUL and control
    # characters in strings and paths, to every operation that takes a body or a path id
    deep = b"[" * 10_000 + b"]" * 10_000
    bodies = [
        deep,
        b'{"spec": ' + deep + b"}",
        b'{"spec": {"mesh": {"path": "a\\u0000b"}}}',
        b'{"spec": {"name": "\\u0001"}, "frame": 0}',
    ]
    with httpx.Client(base_url=server.url, timeout=30) as c:
        for result in schema.get_all_operations():
            op = result.ok()
            path = op.path.replace("{job_id}", "%00").replace("{sha256}", "%00")
            path = path.replace("{sid}", "%00").replace("{name}", "%00").replace("{n}", "1")
            if op.method.upper() in ("POST", "PUT", "PATCH"):
                for b in bodies:
                    r = c.request(
                        op.method, path, content=b, headers={"Content-Type": "application/json"}
                    )
                    if r.status_code >= 500:
                        failures.append(
                            f"{op.method.upper()} {path}: {r.status_code} {r.text[:300]}"
                        )
            else:
                r = c.request(op.method, path)
                if r.status_code >= 500:
                    failures.append(f"{op.method.upper()} {path}: {r.status_code} {r.text[:300]}")
    assert not failures, "\n\n".join(failures)
    sent, by_status = 0, {}
    for line in httpx.get(server.url + "/metrics").text.splitlines():
        if line.startswith("tsuya_http_request_seconds_count"):
            status = line.split('status="')[1].split('"')[0]
            by_status[status] = by_status.get(status, 0) + float(line.rsplit(" ", 1)[1])
            sent += float(line.rsplit(" ", 1)[1])
    print(f"schemathesis: {ops} operations, {sent:.0f} requests, by status {by_status}")
    assert sent >= 5 * ops and not any(s.startswith("5") for s in by_status)


FILE_EXAMPLES = 100  # per operation that takes files


def _file_operations(schema: dict) -> list[tuple[str, list[str]]]:
    """(path, its file fields) of every POST whose multipart body takes files."""
    out = []
    for path, ops in schema["paths"].items():
        body = (ops.get("post") or {}).get("requestBody") or {}
        form = body.get("content", {}).get("multipart/form-data", {}).get("schema", {})
        if "$ref" in form:
            form = schema["components"]["schemas"][form["$ref"].rsplit("/", 1)[1]]
        files = [k for k, v in form.get("properties", {}).items() if v.get("format") == "binary"]
        if files:
            out.append((path, files))
    return out


def _fuzz_uploads(c: httpx.Client, url: str, fields: list[str], failures: list, codes: dict):
    from hypothesis import strategies as st

    from tests.support.uploads import JSON, UPLOADS

    specs = st.one_of(
        JSON.map(json.dumps),
        st.just(json.dumps({"resolution": [16, 16], "sequence": {"kind": "still"}})),
    )

    @given(files=st.dictionaries(st.sampled_from(fields), UPLOADS, min_size=1), spec=specs)
    @settings(
        max_examples=FILE_EXAMPLES,
        deadline=None,
        suppress_health_check=list(HealthCheck),
        derandomize=True,
        database=None,
    )
    def run(files, spec):
        data = {"spec": spec} if url == "/v1/jobs" else None
        names = {k: (n, len(b)) for k, (n, b) in files.items()}
        try:
            r = c.post(url, files=files, data=data)
        except httpx.TransportError as e:  # the server dropped the connection
            failures.append(f"POST {url} {names}: no answer ({type(e).__name__})")
            return
        codes[r.status_code] = codes.get(r.status_code, 0) + 1
        if r.status_code >= 500 or (
            r.status_code >= 400 and set(r.json()) != {"detail", "field", "reason"}
        ):
            failures.append(f"POST {url} {names}: {r.status_code} {r.text[:300]}")

    run()


def test_no_server_errors_from_uploads(server):
    """The schema's every file-taking operation, sent uploads built by a strategy (key
    files, glTFs, OBJs, PLYs, zips: deep, referencing outside, clashing, lying, damaged):
    each answered below 500, errors in the one shape."""
    schema = httpx.get(server.url + "/openapi.json").json()
    ops = _file_operations(schema)
    assert {p for p, _ in ops} >= {"/v1/assets", "/v1/jobs", "/ui/api/scenes"}, ops
    failures, codes = [], {}
    with httpx.Client(base_url=server.url, timeout=60) as c:
        sid = c.post("/ui/api/scenes/demo").json()["id"]
        for path, fields in ops:
            _fuzz_uploads(c, path.replace("{sid}", sid), fields, failures, codes)
    print(f"uploads: {len(ops)} operations, by status {dict(sorted(codes.items()))}")
    assert not failures, "\n".join(failures[:20])
    assert sum(codes.values()) >= FILE_EXAMPLES * len(ops)
    assert sum(n for s, n in codes.items() if s < 300) > 0  # some uploads were taken
