"""Limits that hold, tenancy, lifecycle and multi-file meshes, against a real `tsuya serve`
(two tokens, small limits, no workers: jobs stay queued unless a test says otherwise)."""

from __future__ import annotations

import io
import json
import socket
import threading
import time
import zipfile
from pathlib import Path

import pytest

from tests.support import meshfiles
from tests.support.paths import SHARED_ASSETS
from tests.support.service import TOKEN_A, TOKEN_B, Server, make_spec, upload, upload_all

LIMITS = dict(
    max_spec_bytes=64_000,
    max_upload_bytes=2_000_000,
    max_unpacked_bytes=5_000_000,
    header_timeout=1,
    body_timeout=2,
    preview_cache_entries=3,
    max_stored_bytes_per_token=4_000_000,
    metrics_token="metrics-secret-1",
)
SHAPE = {"detail", "field", "reason"}


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    s = Server(tmp_path_factory.mktemp("guard"), tokens=[TOKEN_A, TOKEN_B], workers=0, **LIMITS)
    yield s.start()
    s.stop()


@pytest.fixture(scope="module")
def a(server):
    with server.client(TOKEN_A) as c:
        yield c


@pytest.fixture(scope="module")
def b(server):
    with server.client(TOKEN_B) as c:
        yield c


@pytest.fixture(scope="module")
def ha(a, assets):
    return upload_all(a, assets)


def raw(server, head: bytes, body_chunks=(), delay=0.0, read_timeout=10) -> bytes:
    """Send a request by hand (for chunked and slow bodies); returns what the server sent
    back before it closed or `read_timeout` passed."""
    s = socket.create_connection(("127.0.0.1", server.port), timeout=read_timeout)
    got = b""
    try:
        s.sendall(head)
        s.setblocking(False)
        for ch in body_chunks:
            try:
                s.sendall(ch)
            except (BlockingIOError, BrokenPipeError, ConnectionResetError):
                break
            try:
                got += s.recv(65536)
                if got:
                    break
            except BlockingIOError:
                pass
            if delay:
                time.sleep(delay)
        s.setblocking(True)
        s.settimeout(read_timeout)
        while True:
            try:
                d = s.recv(65536)
            except (TimeoutError, ConnectionResetError):
                break
            if not d:
                break
            got += d
    finally:
        s.close()
    return got


def _status(resp: bytes) -> int:
    return int(resp.split(b" ", 2)[1]) if resp.startswith(b"HTTP/1.1") else 0


def _json(resp: bytes) -> dict:
    return json.loads(resp.split(b"\r\n\r\n", 1)[1])


# ---------------------------------------------------------------- body limits


def _head(path, ctype, extra=b""):
    return (
        f"POST {path} HTTP/1.1\r\nHost: x\r\nAuthorization: Bearer {TOKEN_A}\r\n"
        f"Content-Type: {ctype}\r\n".encode()
        + extra
    )


def test_chunked_json_stops_at_the_limit(server):
    block = b"1" * 16384
    chunks = [f"{len(block):x}\r\n".encode() + block + b"\r\n" for _ in range(2000)]  # 32 MB
    r = raw(
        server, _head("/v1/jobs", "application/json", b"Transfer-Encoding: chunked\r\n\r\n"), chunks
    )
    assert _status(r) == 413, r[:300]
    assert _json(r) == {
        "detail": "body: over the limit of 64000 bytes",
        "field": "body",
        "reason": "over the limit of 64000 bytes",
    }


def test_chunked_multipart_stops_at_the_limit(server):
    block = b"\0" * 65536
    first = b'--XX\r\nContent-Disposition: form-data; name="file"; filename="a.png"\r\n\r\n'
    chunks = [f"{len(first):x}\r\n".encode() + first + b"\r\n"] + [
        f"{len(block):x}\r\n".encode() + block + b"\r\n" for _ in range(2000)
    ]  # 128 MB offered
    head = _head(
        "/v1/assets", "multipart/form-data; boundary=XX", b"Transfer-Encoding: chunked\r\n\r\n"
    )
    r = raw(server, head, chunks)
    assert _status(r) == 413 and _json(r)["field"] == "body", r[:300]
    assert "over the limit of 3048576 bytes" in _json(r)["reason"]


def test_declared_length_over_the_limit_is_refused_unread(server):
    r = raw(server, _head("/v1/jobs", "application/json", b"Content-Length: 99999999\r\n\r\n"))
    assert (
        _status(r) == 413
        and _json(r)["reason"] == "99999999 bytes is over the limit of 64000 bytes"
    )


def test_deep_json_and_control_characters(a, ha):
    deep = b'{"spec": ' + b"[" * 10_000 + b"]" * 10_000 + b"}"
    r = a.post("/v1/jobs", content=deep, headers={"Content-Type": "application/json"})
    assert r.status_code == 422 and r.json()["reason"] == "nested deeper than 32 levels", r.text
    r = a.post("/v1/preview", content=deep, headers={"Content-Type": "application/json"})
    assert r.status_code == 422 and r.json()["field"] == "body"
    spec = make_spec(ha, frames=1)
    spec["mesh"]["path"] = "head\x00.glb"
    r = a.post("/v1/jobs", json={"spec": spec})
    assert r.status_code == 422 and r.json() == {
        "detail": "spec.mesh.path: contains a control character (U+0000)",
        "field": "spec.mesh.path",
        "reason": "contains a control character (U+0000)",
    }
    r = a.post("/v1/jobs", data={"spec": json.dumps(spec)}, files={"x": ("a.txt", b"x")})
    assert r.status_code == 422 and r.json()["field"] == "spec.mesh.path", r.text
    r = a.post("/v1/jobs", data={"spec": "[" * 5000 + "]" * 5000}, files={"x": ("a.txt", b"x")})
    assert r.status_code == 422 and r.json()["reason"] == "nested deeper than 32 levels"


def test_content_type_is_enforced(a, ha):
    body = json.dumps({"spec": make_spec(ha, frames=1)})
    r = a.post("/v1/jobs", content=body, headers={"Content-Type": "text/plain"})
    assert r.status_code == 415 and r.json()["field"] == "Content-Type"
    r = a.post("/v1/preview", files={"spec": ("s.json", body.encode())})
    assert r.status_code == 415 and r.json()["reason"].startswith(
        "send the body as application/json"
    )
    r = a.post("/v1/assets", json={"file": "x"})
    assert r.status_code == 415


def test_every_error_has_the_one_shape(server, a):
    with server.client() as anon:
        r = anon.get("/v1/jobs")
        assert r.status_code == 401 and set(r.json()) == SHAPE
    for r, code in (
        (a.get("/v1/nothing"), 404),
        (a.put("/v1/jobs"), 405),
        (a.post("/v1/preview", json={"spec": {}, "frame": -1}), 422),
        (a.get("/v1/jobs/not-an-id"), 422),
        (a.post("/v1/jobs", json={"spec": {}, "chunk_size": "x"}), 422),
    ):
        assert r.status_code == code and set(r.json()) == SHAPE, r.text
        assert "/tmp" not in r.text and str(server.storage) not in r.text
    r = a.post("/v1/jobs", data={"spec": "{}", "chunk_size": "zero"}, files={"x": ("a.txt", b"x")})
    assert r.status_code == 422 and r.json()["field"] == "chunk_size"
    assert "further information" not in r.json()["reason"], r.json()


# ---------------------------------------------------------------- slow clients


def test_slow_headers_are_dropped(server):
    t0 = time.monotonic()
    r = raw(server, b"GET /healthz HTTP/1.1\r\nHost: x\r\n", [b"X-Slow: 1\r\n"] * 20, delay=0.5)
    assert r == b"" and time.monotonic() - t0 < 6  # closed after header_timeout (1 s)


def test_slow_body_gets_408(server):
    head = _head("/v1/jobs", "application/json", b"Content-Length: 100\r\n\r\n")
    t0 = time.monotonic()
    r = raw(server, head, [b" "] * 20, delay=0.5)
    assert _status(r) == 408 and _json(r)["field"] == "body", r[:300]
    assert time.monotonic() - t0 < 8


def test_many_idle_connections_do_not_block_others(server, a):
    socks = [socket.create_connection(("127.0.0.1", server.port)) for _ in range(100)]
    try:
        for s in socks:
            s.sendall(b"GET /healthz HTTP/1.1\r\n")  # headers never finished
        assert a.get("/healthz").status_code == 200
        time.sleep(2.0)
        closed = 0
        for s in socks:
            s.settimeout(2)
            try:
                closed += s.recv(1) == b""
            except (TimeoutError, ConnectionResetError):
                closed += 1
        assert closed == 100
    finally:
        for s in socks:
            s.close()


# ---------------------------------------------------------------- tenancy


def test_another_token_sees_nothing(server, a, b, ha, assets):
    sha = ha["head.glb"]
    r = b.get(f"/v1/assets/{sha}")
    assert r.status_code == 404 and r.json()["detail"] == f"asset: no asset 'sha256:{sha}'"
    r = b.post("/v1/jobs", json={"spec": make_spec(ha, frames=1)})
    assert r.status_code == 422
    assert (
        r.json()["detail"]
        == f"mesh.path: unknown asset sha256:{sha}; upload it to /v1/assets first"
    )
    with open(assets["head.glb"], "rb") as fh:
        r = b.post("/v1/assets", files={"file": ("mine.glb", fh)})
    assert r.status_code == 201 and r.json()["created"] and r.json()["filename"] == "mine.glb"
    assert a.get(f"/v1/assets/{sha}").json()["filename"] == "head.glb"  # A's own name


def test_preview_cache_is_per_owner_and_bounded(server, a, b, ha, assets):
    upload_all(b, assets)
    body = {"spec": make_spec(ha, frames=1, res=48, name="pv")}
    ra = a.post("/v1/preview", json=body)
    assert a.post("/v1/preview", json=body).headers["x-tsuya-cache"] == "hit"
    rb = b.post("/v1/preview", json=body)
    assert rb.status_code == 200 and rb.headers["x-tsuya-cache"] == "miss"
    assert rb.headers["etag"] != ra.headers["etag"]
    r = b.post("/v1/preview", json=body, headers={"If-None-Match": ra.headers["etag"]})
    assert r.status_code == 200  # A's ETag means nothing to B
    for ry in range(6):
        spec = make_spec(ha, frames=1, res=48, name="pv", camera={"ry": ry * 10})
        assert a.post("/v1/preview", json={"spec": spec}).status_code == 200
    files = [p for p in (server.storage / "previews").iterdir() if p.is_file()]
    assert len(files) <= 3


def test_metrics_need_their_token(server):
    with server.client() as anon:
        assert anon.get("/metrics").status_code == 401
    with server.client("metrics-secret-1") as m:
        r = m.get("/metrics")
        assert r.status_code == 200 and "tsuya_jobs" in r.text


def test_stored_bytes_quota(server, assets):
    with server.client(TOKEN_B) as b:
        big = io.BytesIO()
        import numpy as np
        from PIL import Image

        Image.fromarray(np.random.default_rng(0).integers(0, 255, (700, 700, 4), np.uint8)).save(
            big, "PNG"
        )
        data = big.getvalue()
        assert len(data) > 1_500_000
        r1 = b.post("/v1/assets", files={"file": ("n1.png", data)})
        r2 = b.post("/v1/assets", files={"file": ("n2.png", data[:-1] + b"\x01")})
        assert r1.status_code == 201 and r2.status_code in (413, 422), r2.text
        if r2.status_code == 413:
            assert r2.json()["field"] == "quota"


# ---------------------------------------------------------------- lifecycle


def test_delete_job_and_asset(a, ha):
    jid = a.post("/v1/jobs", json={"spec": make_spec(ha, frames=1, name="del")}).json()["id"]
    r = a.delete(f"/v1/jobs/{jid}")
    assert r.status_code == 409 and "cancel it" in r.json()["reason"]
    r = a.delete(f"/v1/assets/{ha['sparkle.png']}")
    assert r.status_code == 409 and jid in r.json()["reason"]
    assert a.post(f"/v1/jobs/{jid}/cancel").status_code == 202
    assert a.delete(f"/v1/jobs/{jid}").status_code == 204
    assert a.get(f"/v1/jobs/{jid}").status_code == 404
    assert a.delete(f"/v1/assets/{ha['sparkle.png']}").status_code == 204
    assert a.get(f"/v1/assets/{ha['sparkle.png']}").status_code == 404


def test_active_bound_holds_under_concurrency(tmp_path, assets):
    s = Server(tmp_path / "bound", workers=0, max_active_jobs=5).start()
    try:
        with s.client() as c:
            h = upload_all(c, assets)
            codes, barrier = [], threading.Barrier(20)

            def post(i):
                barrier.wait()
                codes.append(
                    c.post(
                        "/v1/jobs", json={"spec": make_spec(h, frames=1, name=f"b{i}")}
                    ).status_code
                )

            ts = [threading.Thread(target=post, args=(i,)) for i in range(20)]
            for t in ts:
                t.start()
            for t in ts:
                t.join()
            assert sorted(codes) == [202] * 5 + [429] * 15
    finally:
        s.stop()


def test_retention_sweeps_jobs_and_assets(tmp_path, assets):
    s = Server(
        tmp_path / "ret", workers=0, job_ttl_days=2e-5, asset_ttl_days=2e-5, sweep_seconds=1
    ).start()
    try:
        with s.client() as c:
            h = upload_all(c, assets)
            jid = c.post("/v1/jobs", json={"spec": make_spec(h, frames=1)}).json()["id"]
            c.post(f"/v1/jobs/{jid}/cancel")
            t0 = time.monotonic()
            while c.get(f"/v1/jobs/{jid}").status_code != 404:
                assert time.monotonic() - t0 < 30
                time.sleep(0.3)
            while c.get(f"/v1/assets/{h['head.glb']}").status_code != 404:
                assert time.monotonic() - t0 < 30
                time.sleep(0.3)
            assert not (s.storage / "jobs" / jid).exists()
            t1 = time.monotonic()
            while list((s.storage / "assets").glob(f"*/{h['head.glb']}.*")):
                assert time.monotonic() - t1 < 10
                time.sleep(0.3)
    finally:
        s.stop()


def test_post_while_the_queue_is_down_is_dispatched_later(tmp_path, assets, redis_server):
    s = Server(tmp_path / "q", workers=1, redis_url=redis_server.url).start()
    try:
        with s.client() as c:
            h = upload_all(c, assets)
            redis_server.kill()
            r = c.post("/v1/jobs", json={"spec": make_spec(h, frames=2, res=32)})
            assert r.status_code == 202, r.text
            ready = c.get("/readyz")
            assert ready.status_code == 503 and ready.json()["field"] == "queue"
            redis_server.start()
            from tests.support.service import wait_state

            assert wait_state(c, r.json()["id"], timeout=60)["state"] == "done"
            assert c.get("/readyz").status_code == 200
    finally:
        s.stop()


# ---------------------------------------------------------------- multi-file meshes


def _zip(files: dict[str, bytes]) -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as z:
        for n, d in files.items():
            z.writestr(n, d)
    return buf.getvalue()


SPOT = SHARED_ASSETS / "spot"


def _spot_files(with_texture=True):
    obj = b"mtllib spot.mtl\nusemtl skin\n" + (SPOT / "spot.obj").read_bytes()
    files = {"spot.obj": obj, "spot.mtl": b"newmtl skin\nKd 1 1 1\nmap_Kd tex/spot_texture.png\n"}
    if with_texture:
        files["tex/spot_texture.png"] = (SPOT / "spot_texture.png").read_bytes()
    return files


@pytest.mark.skipif(not SPOT.is_dir(), reason="the shared assets are not beside the checkout")
def test_obj_with_mtl_and_texture_as_one_zip(a):
    r = a.post("/v1/assets", files={"file": ("spot.zip", _zip(_spot_files()))})
    assert r.status_code == 201, r.text
    assert r.json()["kind"] == "mesh" and r.json()["entry"] == "spot.obj"
    spec = {"mesh": {"path": f"sha256:{r.json()['sha256']}"}, "resolution": [64, 64]}
    p = a.post("/v1/preview", json={"spec": spec})
    assert p.status_code == 200 and p.headers["content-type"] == "image/png", p.text
    r = a.post("/v1/assets", files={"file": ("spot.zip", _zip(_spot_files(with_texture=False)))})
    assert r.status_code == 422 and r.json()["reason"] == (
        "spot.zip: spot.mtl references 'tex/spot_texture.png', which the upload does not hold"
    )


def test_gltf_with_bin_as_one_zip(a, assets):
    import trimesh

    files = trimesh.load(assets["head.glb"]).export(file_type="gltf")
    r = a.post(
        "/v1/assets", files={"file": ("head.zip", _zip({f"m/{k}": v for k, v in files.items()}))}
    )
    assert r.status_code == 201 and r.json()["entry"] == "m/model.gltf", r.text
    missing = {k: v for k, v in files.items() if not k.endswith(".bin")}
    r = a.post("/v1/assets", files={"file": ("head.zip", _zip(missing))})
    assert r.status_code == 422 and "which the upload does not hold" in r.json()["reason"]


def test_zip_slip_and_bombs_are_refused(a):
    r = a.post(
        "/v1/assets",
        files={"file": ("evil.zip", _zip({"m.obj": b"v 0 0 0\n", "../evil.sh": b"x"}))},
    )
    assert r.status_code == 422 and r.json()["reason"] == (
        "evil.zip: entry '../evil.sh' would unpack outside the archive's folder"
    )
    bomb = _zip({"m.obj": b"v 0 0 0\n", "pad.bin": b"\0" * 20_000_000})
    assert len(bomb) < 100_000
    r = a.post("/v1/assets", files={"file": ("bomb.zip", bomb)})
    assert r.status_code == 413 and "over the limit of 5000000 bytes" in r.json()["reason"], r.text
    r = a.post("/v1/assets", files={"file": ("two.zip", _zip({"a.obj": b"", "b.ply": b""}))})
    assert r.status_code == 422 and "several mesh files (a.obj, b.ply)" in r.json()["reason"]


def test_upload_helper_still_content_addresses(a, assets):
    assert upload(a, Path(assets["sparkle.png"]), "again.png")


# ---------------------------------------------------------------- the trust boundary
# An uploaded mesh may name only its own files (or data: URIs): every reference that
# leaves its folder is refused at upload, before anything outside is read, with a
# message that does not say whether the outside file exists.

OUTSIDE = "outside the asset's own folder"


def _asset(c, name, data):
    return c.post("/v1/assets", files={"file": (name, data)})


def test_gltf_image_outside_the_upload_is_refused(a, assets):
    ref = str(assets["sparkle.png"])  # a readable file on the server
    r = _asset(a, "abs.gltf", meshfiles.gltf_triangle(image_uri=ref))
    assert r.status_code == 422, r.text
    assert r.json() == {
        "detail": f"file: abs.gltf references {ref!r}, {OUTSIDE}",
        "field": "file",
        "reason": f"abs.gltf references {ref!r}, {OUTSIDE}",
    }
    r = _asset(a, "buf.gltf", meshfiles.gltf_triangle(buffer_uri=ref))
    assert r.status_code == 422 and OUTSIDE in r.json()["reason"], r.text
    assert "allow_anywhere" not in r.text  # no library's hint


def test_another_tokens_stored_texture_cannot_be_named(a, b, assets):
    sha = upload(a, Path(assets["sparkle.png"]), "mine.png")
    for ref in (f"../../assets/{sha[:2]}/{sha}.png", f"../{sha[:2]}/{sha}.png"):
        r = _asset(b, "steal.gltf", meshfiles.gltf_triangle(image_uri=ref))
        assert r.status_code == 422 and r.json()["reason"] == (
            f"steal.gltf references {ref!r}, {OUTSIDE}"
        ), r.text
    # nor through the editor's uploads
    r = b.post(
        "/ui/api/scenes",
        files={
            "mesh": (
                "steal.gltf",
                meshfiles.gltf_triangle(image_uri=f"../../../assets/{sha[:2]}/{sha}.png"),
            )
        },
    )
    assert r.status_code == 422 and OUTSIDE in r.json()["reason"], r.text


def test_no_existence_oracle(a):
    reasons = []
    for ref in ("/etc/shadow", "/no/such/file.png", "../../../../../etc/passwd", "file:///etc/x"):
        r = _asset(a, "probe.gltf", meshfiles.gltf_triangle(image_uri=ref))
        assert r.status_code == 422, r.text
        reasons.append(r.json()["reason"].replace(repr(ref), "REF"))
    assert len(set(reasons)) == 1, reasons
    assert reasons[0] == f"probe.gltf references REF, {OUTSIDE}"


def test_obj_and_ply_references_outside_the_upload_are_refused(a, assets, tmp_path):
    mtl = tmp_path / "outside.mtl"
    mtl.write_bytes(meshfiles.mtl_with_map(str(assets["sparkle.png"])))
    r = _asset(a, "abs.obj", meshfiles.obj_with_mtllib(str(mtl)))
    assert r.status_code == 422 and r.json()["reason"] == (
        f"abs.obj references {str(mtl)!r}, {OUTSIDE}"
    ), r.text
    r = _asset(a, "tex.ply", meshfiles.ply_with_texture(str(assets["sparkle.png"])))
    assert r.status_code == 422 and OUTSIDE in r.json()["reason"], r.text
    # in a zip: the material library is the upload's own, its map is not
    z = meshfiles.zip_of(
        {
            "m.obj": meshfiles.obj_with_mtllib("m.mtl"),
            "m.mtl": meshfiles.mtl_with_map(str(assets["sparkle.png"])),
        }
    )
    r = _asset(a, "m.zip", z)
    assert r.status_code == 422 and r.json()["reason"] == (
        f"m.zip: m.mtl references {str(assets['sparkle.png'])!r}, {OUTSIDE}"
    ), r.text
    # a lone OBJ that names a material library it was not uploaded with
    r = _asset(a, "lone.obj", meshfiles.obj_with_mtllib("lone.mtl"))
    assert r.status_code == 422 and r.json()["reason"] == (
        "lone.obj references 'lone.mtl', which the upload does not hold "
        "(upload a mesh with the files it names as one zip)"
    ), r.text


def test_references_inside_the_upload_still_work(a):
    png = meshfiles.png_bytes((0, 255, 0, 255))
    r = _asset(
        a, "ok.gltf", meshfiles.gltf_triangle(image_uri=meshfiles.data_uri(png, "image/png"))
    )
    assert r.status_code == 201, r.text
    z = meshfiles.zip_of(
        {"m/m.gltf": meshfiles.gltf_triangle(image_uri="tex/t%20x.png"), "m/tex/t x.png": png}
    )
    r = _asset(a, "ok.zip", z)
    assert r.status_code == 201 and r.json()["entry"] == "m/m.gltf", r.text


# ---------------------------------------------------------------- no 500 from input

DEEP = b"[" * 10_000 + b"]" * 10_000


def test_deep_json_in_files_is_422(a):
    r = _asset(a, "deep.json", DEEP)
    assert r.status_code == 422 and r.json()["field"] == "file", r.text
    assert "nested" in r.json()["reason"]
    r = _asset(a, "deep.zip", meshfiles.zip_of({"m.gltf": DEEP}))
    assert r.status_code == 422 and "nested" in r.json()["reason"], r.text
    r = _asset(a, "deep.gltf", DEEP)
    assert r.status_code == 422 and "nested" in r.json()["reason"], r.text
    r = a.post(
        "/ui/api/scenes",
        files={"mesh": ("t.obj", meshfiles.OBJ_BODY), "keys": ("k.json", DEEP)},
    )
    assert r.status_code == 422 and r.json()["field"] == "keys", r.text


def test_zip_name_clashes_and_lying_headers_are_422(a):
    for files in (
        {"a": b"x", "a/m.obj": meshfiles.OBJ_BODY},
        {"a/m.obj": meshfiles.OBJ_BODY, "a": b"x"},
    ):
        r = _asset(a, "clash.zip", meshfiles.zip_of(files))
        assert r.status_code == 422 and r.json()["reason"] == (
            "clash.zip: entry 'a' is a file and also a folder of 'a/m.obj'"
        ), r.text
    r = _asset(a, "liar.zip", meshfiles.lying_zip())
    assert r.status_code == 422, r.text
    assert r.json()["reason"].startswith("liar.zip: entry 'm.obj' is damaged"), r.text


def test_an_error_leaves_the_connection_usable(server):
    """Two requests on one keep-alive connection, the first refused: the second is answered."""
    body = b'--XX\r\nContent-Disposition: form-data; name="file"; filename="a.zip"\r\n\r\nPK\r\n--XX--\r\n'
    first = (
        _head(
            "/v1/assets",
            "multipart/form-data; boundary=XX",
            f"Content-Length: {len(body)}\r\n\r\n".encode(),
        )
        + body
    )
    second = b"GET /healthz HTTP/1.1\r\nHost: x\r\n\r\n"
    r = raw(server, first + second, read_timeout=3)
    statuses = [int(x.split(b" ", 2)[1]) for x in r.split(b"HTTP/1.1")[1:]]
    assert statuses == [422, 200], r[:600]


# ---------------------------------------------------------------- quiet errors


def test_messages_carry_no_repr_or_path(a, server):
    z = meshfiles.zip_of({"m.gltf": meshfiles.gltf_triangle(image_uri="x.png"), "x.png": b"no"})
    r = _asset(a, "bad.zip", z)
    assert r.status_code == 422, r.text
    assert "0x" not in r.text and "BytesIO" not in r.text and "<" not in r.text, r.text
    assert str(server.storage) not in r.text


def test_h11_errors_have_the_one_shape(server):
    r = raw(server, b"NOT HTTP AT ALL\r\n\r\n")
    assert _status(r) == 400, r[:300]
    assert set(_json(r)) == SHAPE and b"connection: close" in r.lower(), r[:300]


def test_get_bodies_are_bounded(server):
    r = raw(server, b"GET /healthz HTTP/1.1\r\nHost: x\r\nContent-Length: 99999999\r\n\r\n")
    assert _status(r) == 413 and _json(r)["field"] == "body", r[:300]
    chunked = [f"{16384:x}\r\n".encode() + b"x" * 16384 + b"\r\n"] * 200
    r = raw(
        server, b"GET /healthz HTTP/1.1\r\nHost: x\r\nTransfer-Encoding: chunked\r\n\r\n", chunked
    )
    assert _status(r) == 413, r[:300]


def test_names_have_a_length_cap(a, ha):
    r = a.post("/v1/jobs", json={"spec": make_spec(ha, frames=1, name="n" * 10_000)})
    assert r.status_code == 422 and r.json()["field"] == "name", r.text[:300]


def test_an_answer_before_the_body_closes_instead_of_draining(server):
    """A job refused before its body is read (no token: 401) says Connection: close, so
    the server does not go on reading what the client sends (32 MB offered, chunked)."""
    first = b'--XX\r\nContent-Disposition: form-data; name="file"; filename="a.png"\r\n\r\n'
    chunks = [f"{len(first):x}\r\n".encode() + first + b"\r\n"]
    chunks += [f"{16384:x}\r\n".encode() + b"\0" * 16384 + b"\r\n"] * 2000
    head = (
        b"POST /v1/jobs HTTP/1.1\r\nHost: x\r\nTransfer-Encoding: chunked\r\n"
        b"Content-Type: multipart/form-data; boundary=XX\r\n\r\n"
    )
    r = raw(server, head, chunks)
    assert _status(r) == 401 and b"connection: close" in r.lower(), r[:400]
    assert set(_json(r)) == SHAPE


def _with_outside_buffer(glb: bytes, uri: str) -> bytes:
    """The GLB with one more buffer, named by `uri` (and a view into it, as a reader would
    need)."""
    import struct

    from tsuya.io.gltf import split_glb

    doc, bin_chunk = split_glb(glb, "x.vrma", "file")
    doc["buffers"].append({"uri": uri, "byteLength": 4})
    doc.setdefault("bufferViews", []).append({"buffer": len(doc["buffers"]) - 1, "byteLength": 4})
    js = json.dumps(doc).encode()
    js += b" " * (-len(js) % 4)
    bin_chunk += b"\0" * (-len(bin_chunk) % 4)
    body = (
        struct.pack("<I4s", len(js), b"JSON") + js + struct.pack("<I4s", len(bin_chunk), b"BIN\0")
    )
    body += bin_chunk
    return struct.pack("<4sII", b"glTF", 2, 12 + len(body)) + body


def test_vrma_references_outside_the_upload_are_refused(a, assets, tmp_path):
    """A .vrma is a GLB: a buffer it names outside its own folder is refused as a mesh's
    is, whether or not that file exists."""
    from tests.support.vrma import write_vrma

    vrma = write_vrma(tmp_path / "w.vrma", {"hips": (None, (0, 0.85, 0), (0, 0, 0, 1))})
    reasons = []
    for ref in (str(assets["sparkle.png"]), "/no/such/file.bin", "../../x.bin"):
        r = _asset(a, "w.vrma", _with_outside_buffer(vrma.read_bytes(), ref))
        assert r.status_code == 422, r.text
        reasons.append(r.json()["reason"].replace(repr(ref), "REF"))
    assert reasons == [f"w.vrma references REF, {OUTSIDE}"] * 3
