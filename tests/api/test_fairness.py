"""Fair shares: one tenant cannot take the service from another. Event streams and
requests in flight are capped per token (429 with Retry-After, in the one error shape),
below the server's own connection bound; editor scenes count against the storage quota
and go with retention."""

from __future__ import annotations

import asyncio
import socket
import time

import httpx

from tests.support import meshfiles
from tests.support.service import TOKEN_A, TOKEN_B, Server, make_spec, upload_all

SHAPE = {"detail", "field", "reason"}


def test_one_tokens_streams_do_not_starve_another(tmp_path, assets):
    s = Server(tmp_path / "fair", tokens=[TOKEN_A, TOKEN_B], workers=0, max_connections=20).start()
    try:
        with s.client(TOKEN_B) as b:
            h = upload_all(b, assets)
            jid = b.post("/v1/jobs", json={"spec": make_spec(h, frames=1)}).json()["id"]

        async def run():
            hb = {"Authorization": f"Bearer {TOKEN_B}"}
            ha = {"Authorization": f"Bearer {TOKEN_A}"}
            limits = httpx.Limits(max_connections=40, max_keepalive_connections=0)
            async with httpx.AsyncClient(base_url=s.url, timeout=30, limits=limits) as ac:
                opened, refused = [], []

                async def stream():
                    async with ac.stream("GET", f"/v1/jobs/{jid}/events", headers=hb) as r:
                        if r.status_code != 200:
                            await r.aread()
                            refused.append(r)
                            return
                        opened.append(r)
                        async for _ in r.aiter_lines():
                            pass

                tasks = [asyncio.create_task(stream()) for _ in range(19)]
                await asyncio.sleep(2.0)
                a_codes = [(await ac.get("/v1/jobs", headers=ha)).status_code for _ in range(5)]
                for t in tasks:
                    t.cancel()
                await asyncio.gather(*tasks, return_exceptions=True)
                return len(opened), refused, a_codes

        n_open, refused, a_codes = asyncio.run(run())
        assert a_codes == [200] * 5, a_codes  # A is served while B streams
        # max_connections=20: a token may hold 5 requests in flight, 2 of them streams
        assert n_open == 2 and len(refused) == 17, (n_open, refused)
        for r in refused:
            assert r.status_code == 429 and r.headers["retry-after"], r.headers
            assert set(r.json()) == SHAPE, r.json()
        assert {r.json()["field"] for r in refused} == {"streams", "requests"}
    finally:
        s.stop()


def test_the_connection_bound_answers_in_the_one_shape(tmp_path):
    s = Server(tmp_path / "conns", workers=0, max_connections=8, header_timeout=5).start()
    socks = [socket.create_connection(("127.0.0.1", s.port)) for _ in range(8)]
    try:
        time.sleep(0.3)
        r = httpx.get(s.url + "/healthz", timeout=10)
        assert r.status_code == 503 and set(r.json()) == SHAPE, r.text
        assert r.headers["retry-after"] and r.headers["connection"] == "close"
    finally:
        for x in socks:
            x.close()
        s.stop()


def _big_png(seed: int) -> bytes:
    import io

    import numpy as np
    from PIL import Image

    buf = io.BytesIO()
    px = np.random.default_rng(seed).integers(0, 255, (620, 620, 4), np.uint8)
    Image.fromarray(px).save(buf, "PNG")
    return buf.getvalue()


def test_editor_scenes_count_against_the_quota_and_retention(tmp_path):
    s = Server(
        tmp_path / "quota",
        tokens=[TOKEN_A],
        workers=0,
        max_stored_bytes_per_token=4_000_000,
        asset_ttl_days=1e-4,
        sweep_seconds=1,
    ).start()
    try:
        with s.client(TOKEN_A) as a:
            codes, ids = [], []
            for i in range(3):
                tex = _big_png(i)
                assert len(tex) > 1_200_000
                r = a.post(
                    "/ui/api/scenes",
                    files={"mesh": ("t.obj", meshfiles.OBJ_BODY), "texture": ("t.png", tex)},
                )
                codes.append(r.status_code)
                if r.status_code == 201:
                    ids.append(r.json()["id"])
                else:
                    assert r.json()["field"] == "quota", r.text
            assert codes == [201, 201, 413], codes
            scenes = list((s.storage / "ui" / "scenes").iterdir())
            assert len(scenes) == 2  # the refused one left nothing behind
            # retention: unused scenes go with the assets' time to live
            t0 = time.monotonic()
            while a.get(f"/ui/api/scenes/{ids[0]}").status_code != 404:
                assert time.monotonic() - t0 < 30, "the scene was not swept"
                time.sleep(0.5)
            assert not (s.storage / "ui" / "scenes" / ids[0]).exists()
    finally:
        s.stop()
