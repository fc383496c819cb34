"""Single-flight previews: identical previews in flight at once share one render, and
under load (200 previews of 40 distinct specs from 10 clients, each client going through
its specs in the same order, so that identical requests arrive together) the renders are
at most the distinct specs. The latencies are docs/service.md's load table."""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

from tests.support.load import coalesced_previews
from tests.support.service import make_spec, upload_all


def test_identical_concurrent_previews_render_once(server, assets):
    with server.client() as c:
        h = upload_all(c, assets)
        body = {"spec": make_spec(h, frames=1, res=96, name="once", camera={"ry": 17.0})}

        def post(_):
            r = c.post("/v1/preview", json=body)
            assert r.status_code == 200, r.text
            return r.headers["x-tsuya-cache"], r.content

        with ThreadPoolExecutor(5) as ex:
            got = list(ex.map(post, range(5)))
    kinds = [k for k, _ in got]
    assert kinds.count("miss") == 1, kinds
    assert len({d for _, d in got}) == 1  # every caller got the one render's bytes


def test_misses_are_at_most_the_distinct_specs(tmp_path, assets):
    r = coalesced_previews(tmp_path, assets, previews=200, distinct=40, clients=10)
    print("\nPREVIEWS", r)
    assert r["errors"] == 0, r
    assert r["renders"] <= 40, r
