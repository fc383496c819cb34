"""schemathesis over the served OpenAPI schema: no request it makes gets a 5xx.

(Driven through each operation's hypothesis strategy inside one test: schemathesis'
lazy `from_fixture` loader does not run under pytest 9.)"""

from __future__ import annotations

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
