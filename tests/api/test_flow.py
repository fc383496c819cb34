"""The whole flow against a real `tsuya serve` (tokens configured): upload, submit,
follow SSE, download, cancel, idempotency, auth, listing, and every bad input with its
exact status and message."""

from __future__ import annotations

import io
import json
import struct
import time
import zipfile
import zlib

import httpx
import numpy as np
import pytest
from PIL import Image

from tests.support.service import (
    TOKEN_A,
    TOKEN_B,
    Server,
    check_frames,
    make_spec,
    upload_all,
    wait_state,
)

LIMITS = dict(
    max_upload_bytes=1_000_000,
    max_image_pixels=1_000_000,
    max_triangles=50_000,
    max_resolution=1024,
    max_frames=200,
)


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    s = Server(
        tmp_path_factory.mktemp("flow"), tokens=[TOKEN_A, TOKEN_B], workers=1, **LIMITS
    ).start()
    yield s
    s.stop()


@pytest.fixture(scope="module")
def a(server):
    with server.client(TOKEN_A) as c:
        yield c


@pytest.fixture(scope="module")
def hashes(a, assets):
    return upload_all(a, assets)


@pytest.fixture(scope="module")
def b(server, assets):
    """Token B, holding the same demo assets (uploaded by itself: assets are per token)."""
    with server.client(TOKEN_B) as c:
        upload_all(c, assets)
        yield c


def sse(c: httpx.Client, job_id: str, timeout=120) -> list[tuple[str, dict]]:
    events, ev = [], None
    with c.stream("GET", f"/v1/jobs/{job_id}/events", timeout=timeout) as r:
        assert r.status_code == 200 and r.headers["content-type"].startswith("text/event-stream")
        for line in r.iter_lines():
            if line.startswith("event: "):
                ev = line[7:]
            elif line.startswith("data: "):
                events.append((ev, json.loads(line[6:])))
                if ev in ("done", "failed", "cancelled"):
                    break
    return events


def test_upload_is_content_addressed(a, assets, hashes):
    with open(assets["head.glb"], "rb") as fh:
        r = a.post("/v1/assets", files={"file": ("again.glb", fh)})
    assert r.status_code == 200 and r.json()["created"] is False
    assert r.json()["sha256"] == hashes["head.glb"] and r.json()["kind"] == "mesh"
    assert r.headers["location"] == f"/v1/assets/{hashes['head.glb']}"
    assert a.get(f"/v1/assets/sha256:{hashes['sparkle.png']}").json()["kind"] == "image"


def test_full_flow(server, a, hashes):
    r = a.post(
        "/v1/jobs", json={"spec": make_spec(hashes, frames=8), "chunk_size": 3, "animation": "webp"}
    )
    assert r.status_code == 202, r.text
    job = r.json()
    assert r.headers["location"] == f"/v1/jobs/{job['id']}"
    assert job["frames"] == {"done": 0, "total": 8, "first": 1} and job["chunks"]["total"] == 3
    events = sse(a, job["id"])
    assert events[-1][0] == "done"
    done = [e[1]["frames"]["done"] for e in events]
    assert done == sorted(done) and done[-1] == 8
    j = a.get(f"/v1/jobs/{job['id']}").json()
    assert j["state"] == "done" and j["error"] is None and j["timings"]["render_s"] > 0
    # frames, one by one and zipped, and the manifest
    for n in range(1, 9):
        f = a.get(f"/v1/jobs/{job['id']}/frames/{n}")
        assert f.status_code == 200 and f.headers["content-type"] == "image/png"
        assert Image.open(io.BytesIO(f.content)).size == (96, 96)
    exr = a.get(f"/v1/jobs/{job['id']}/frames/1", params={"format": "exr"})
    assert exr.status_code == 200 and exr.content[:4] == b"\x76\x2f\x31\x01"
    r = a.get(f"/v1/jobs/{job['id']}/frames/9")
    assert (
        r.status_code == 404 and r.json()["detail"] == "frame: 9 is not a frame of this job (1-8)"
    )
    arts = a.get(f"/v1/jobs/{job['id']}/artifacts").json()
    assert set(arts["links"]) == {"manifest", "zip", "animation"}
    man = a.get(arts["links"]["manifest"]).json()
    assert man["last_run"]["frames"] == 8 and man["last_run"]["chunks"] == 3
    assert man["renderer"]["GL_RENDERER"]
    z = zipfile.ZipFile(io.BytesIO(a.get(arts["links"]["zip"]).content))
    names = sorted(z.namelist())
    assert names == sorted(
        ["manifest.json", "animation.webp"]
        + [f"frame.{n:04d}.{e}" for n in range(1, 9) for e in ("png", "exr")]
    )
    anim = Image.open(io.BytesIO(a.get(arts["links"]["animation"]).content))
    assert anim.format == "WEBP" and getattr(anim, "n_frames", 1) == 8
    check_frames(server.storage / "jobs" / job["id"] / "out", man, "frame", list(range(1, 9)))


def test_multipart_one_shot(a, assets):
    spec = {
        "name": "mp",
        "resolution": [64, 64],
        "highlights": [
            {"texture": "hair_band.png", "keys": "hair_band.json", "mask": {"groups": ["hair"]}}
        ],
    }
    files = [
        ("mesh", ("head.glb", assets["head.glb"].read_bytes())),
        ("texture", ("hair_band.png", assets["hair_band.png"].read_bytes())),
        ("keys", ("hair_band.json", assets["hair_band.json"].read_bytes())),
    ]
    r = a.post("/v1/jobs", data={"spec": json.dumps(spec)}, files=files)
    assert r.status_code == 202, r.text
    j = wait_state(a, r.json()["id"])
    assert j["state"] == "done", j
    assert a.get(f"/v1/jobs/{j['id']}/frames/1").status_code == 200


def test_idempotency(a, b, hashes):
    body = {"spec": make_spec(hashes, frames=1, name="idem")}
    r1 = a.post("/v1/jobs", json=body, headers={"Idempotency-Key": "k-1"})
    r2 = a.post("/v1/jobs", json=body, headers={"Idempotency-Key": "k-1"})
    assert r1.status_code == r2.status_code == 202
    assert r1.json()["id"] == r2.json()["id"] and r2.json()["replayed"] is True
    other = {"spec": make_spec(hashes, frames=2, name="idem")}
    r3 = a.post("/v1/jobs", json=other, headers={"Idempotency-Key": "k-1"})
    assert r3.status_code == 422
    assert r3.json()["detail"] == "Idempotency-Key: already used with a different request body"
    r4 = b.post("/v1/jobs", json=body, headers={"Idempotency-Key": "k-1"})  # keys are per token
    assert r4.status_code == 202 and r4.json()["id"] != r1.json()["id"]
    wait_state(a, r1.json()["id"])


def test_auth(server, a, hashes):
    with server.client() as anon:
        r = anon.get("/v1/jobs")
        assert (
            r.status_code == 401
            and r.json()["detail"] == "Authorization: a bearer token is required"
        )
        assert r.headers["www-authenticate"] == "Bearer"
        assert anon.get("/healthz").status_code == 200
    with server.client("token-not-known") as bad:
        r = bad.post("/v1/jobs", json={"spec": {}})
        assert r.status_code == 401 and r.json()["detail"] == "Authorization: unknown token"
    job = a.post("/v1/jobs", json={"spec": make_spec(hashes, frames=1, name="mine")}).json()
    with server.client(TOKEN_B) as b:
        for path in ("", "/events", "/artifacts", "/frames/1"):
            r = b.get(f"/v1/jobs/{job['id']}{path}")
            assert r.status_code == 404 and r.json()["detail"] == f"job: no job {job['id']!r}", path
        assert b.post(f"/v1/jobs/{job['id']}/cancel").status_code == 404
        assert job["id"] not in [
            j["id"] for j in b.get("/v1/jobs", params={"limit": 100}).json()["jobs"]
        ]
    assert job["id"] in [j["id"] for j in a.get("/v1/jobs", params={"limit": 100}).json()["jobs"]]
    wait_state(a, job["id"])


def test_cancel(a, hashes):
    r = a.post(
        "/v1/jobs",
        json={"spec": make_spec(hashes, frames=120, res=128, name="long"), "chunk_size": 2},
    )
    jid = r.json()["id"]
    t0 = time.monotonic()
    while a.get(f"/v1/jobs/{jid}").json()["frames"]["done"] < 2:
        assert time.monotonic() - t0 < 60
        time.sleep(0.05)
    r = a.post(f"/v1/jobs/{jid}/cancel")
    assert r.status_code == 202 and r.json()["state"] == "cancelled"
    assert sse(a, jid)[-1][0] == "cancelled"
    time.sleep(1.0)
    j1 = a.get(f"/v1/jobs/{jid}").json()
    time.sleep(1.0)
    j2 = a.get(f"/v1/jobs/{jid}").json()
    assert j1["frames"]["done"] == j2["frames"]["done"] < 120
    r = a.post(f"/v1/jobs/{jid}/cancel")
    assert r.status_code == 409 and r.json()["detail"] == f"state: job {jid} is already cancelled"
    r = a.get(f"/v1/jobs/{jid}/artifacts/frames.zip")
    assert r.status_code == 409


def test_failing_render_fails_the_job(a, hashes):
    spec = make_spec(hashes, frames=4, name="bad")
    spec["highlights"][0]["mask"] = {"groups": ["nope"]}
    jid = a.post("/v1/jobs", json={"spec": spec}).json()["id"]
    j = wait_state(a, jid, timeout=60)
    assert j["state"] == "failed"
    assert (
        j["error"]
        == "highlights[0].mask.groups: no part 'nope' in the mesh; it has: eyes, hair, head"
    )


def test_a_posed_avatar_with_an_uploaded_vrma(a, assets, tmp_path):
    """pose, expressions and look_at go through the service unchanged: a .vrma is an
    asset like a texture (kind animation), the job is posed in the worker, the manifest
    records the pose; a name the avatar lacks fails the job with the field named."""
    from tests.support.service import upload
    from tests.support.vrma import write_vrma

    q = [np.sin(np.pi / 4), 0.0, 0.0, np.cos(np.pi / 4)]
    vrma = write_vrma(
        tmp_path / "wave.vrma",
        {
            "hips": (None, (0, 0.85, 0), (0, 0, 0, 1)),
            "leftUpperArm": ("hips", (0.2, 0.4, 0), (0, 0, 0, 1)),
        },
        rotations={"leftUpperArm": ([0.0, 1.0], [[0, 0, 0, 1], q])},
    )
    with open(vrma, "rb") as fh:
        r = a.post("/v1/assets", files={"file": ("wave.vrma", fh)})
    assert r.status_code in (200, 201) and r.json()["kind"] == "animation", r.text
    spec = {
        "name": "posed",
        "mesh": {"path": f"sha256:{upload(a, assets['avatar_vrm1.vrm'])}"},
        "resolution": [64, 64],
        "pose": {"vrma": f"sha256:{r.json()['sha256']}", "time": 1.0},
        "expressions": {"blink": 1.0},
        "look_at": {"yaw": 10, "pitch": 0},
    }
    jid = a.post("/v1/jobs", json={"spec": spec}).json()["id"]
    j = wait_state(a, jid, timeout=120)
    assert j["state"] == "done", j
    man = a.get(a.get(f"/v1/jobs/{jid}/artifacts").json()["links"]["manifest"]).json()
    assert man["mesh"]["pose"]["pose"] == {"vrma": f"{r.json()['sha256']}.vrma", "time": 1.0}
    assert man["mesh"]["pose"]["expressions"] == {"blink": 1.0}
    bad = a.post("/v1/jobs", json={"spec": {**spec, "expressions": {"wink": 1.0}}}).json()["id"]
    j = wait_state(a, bad, timeout=120)
    assert j["state"] == "failed" and j["error"].startswith("expressions.wink: ")
    r = a.post("/v1/jobs", json={"spec": {**spec, "pose": {"vrma": "../../x.vrma"}}})
    assert r.status_code == 422 and r.json()["detail"].startswith("pose.vrma: ")


def test_listing_paging(b, hashes):
    if True:
        ids = [
            b.post("/v1/jobs", json={"spec": make_spec(hashes, frames=1, name=f"p{i}")}).json()[
                "id"
            ]
            for i in range(3)
        ]
        for jid in ids:
            wait_state(b, jid)
        seen, cursor = [], None
        while True:
            r = b.get(
                "/v1/jobs", params={"limit": 2, **({"cursor": cursor} if cursor else {})}
            ).json()
            seen += [j["id"] for j in r["jobs"]]
            cursor = r["next_cursor"]
            if not cursor:
                break
        assert set(ids) <= set(seen) and len(seen) == len(set(seen))
        assert seen.index(ids[2]) < seen.index(ids[0])  # newest first
        done = b.get("/v1/jobs", params={"state": "done", "limit": 100}).json()["jobs"]
        assert all(j["state"] == "done" for j in done) and set(ids) <= {j["id"] for j in done}
        assert b.get("/v1/jobs", params={"state": "sleeping"}).status_code == 422


# ---------------------------------------------------------------- bad input


def _png_bomb(w=50_000, h=50_000) -> bytes:
    """A tiny PNG whose header claims w x h pixels."""

    def chunk(t, d):
        return struct.pack(">I", len(d)) + t + d + struct.pack(">I", zlib.crc32(t + d) & 0xFFFFFFFF)

    raw = zlib.compress(b"\x00" * (w + 1) * 4)
    return (
        b"\x89PNG\r\n\x1a\n"
        + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 0, 0, 0, 0))
        + chunk(b"IDAT", raw)
        + chunk(b"IEND", b"")
    )


def _png(w, h) -> bytes:
    buf = io.BytesIO()
    Image.fromarray(np.zeros((h, w, 4), np.uint8)).save(buf, format="PNG")
    return buf.getvalue()


def _big_grid(nx=250, ny=120) -> bytes:
    """A binary PLY grid of 2*nx*ny = 60000 triangles in under 1 MB (16-bit indices)."""
    xs, ys = np.meshgrid(np.arange(nx + 1, dtype=np.float32), np.arange(ny + 1, dtype=np.float32))
    verts = np.stack([xs.ravel(), ys.ravel(), np.zeros(xs.size, np.float32)], 1)
    i = (np.arange(ny)[:, None] * (nx + 1) + np.arange(nx)[None, :]).ravel()
    tris = np.concatenate(
        [np.stack([i, i + 1, i + nx + 2], 1), np.stack([i, i + nx + 2, i + nx + 1], 1)]
    )
    head = (
        f"ply\nformat binary_little_endian 1.0\nelement vertex {len(verts)}\nproperty float x\n"
        f"property float y\nproperty float z\nelement face {len(tris)}\n"
        "property list uchar ushort vertex_indices\nend_header\n"
    ).encode()
    faces = np.zeros(len(tris), dtype=[("n", "u1"), ("i", "<u2", 3)])
    faces["n"], faces["i"] = 3, tris
    return head + verts.astype("<f4").tobytes() + faces.tobytes()


UPLOADS = [
    (
        "nan.obj",
        b"v 0 0 0\nv 1 0 nan\nv 0 1 0\nf 1 2 3\n",
        422,
        "file: part 'nan.obj': 1 of 3 vertices have non-finite positions (NaN or inf)",
    ),
    (
        "lines.obj",
        b"v 0 0 0\nv 1 0 0\nv 0 1 0\nl 1 2\n",
        422,
        "file: no triangles: the file holds 3 points/vertices but no triangle faces",
    ),
    (
        "model.fbx",
        b"Kaydara FBX Binary",
        415,
        "file: unsupported format (.fbx) for 'model.fbx'; meshes: obj, ply, stl, off, gltf, glb, vrm, "
        "or a zip of a mesh and its files; "
        "images: png, jpg, jpeg, exr, tif, tiff, webp, hdr, tga, bmp; key files: json; animations: vrma",
    ),
    (
        "big.png",
        _png(1100, 1000),
        422,
        "file: image big.png is 1100x1000 = 1100000 pixels, over the limit of 1000000 pixels",
    ),
    (
        "bomb.png",
        _png_bomb(),
        422,
        "file: cannot read image bomb.png: png header claims a 2384 MB image from a 274 byte file; "
        "probably a corrupt or malicious header",
    ),
    ("empty.png", b"", 422, "file: 'empty.png' is empty"),
    ("keys.json", b'{"version": 1, "keys": [{"u": 0.5}]}', 422, None),
    ("grid.ply", _big_grid(), 422, "file: 60000 triangles is more than the limit of 50000"),
    ("huge.png", b"\0" * 1_500_000, 413, "file: over the upload limit of 1000000 bytes"),
    (
        "huger.png",
        b"\0" * 3_000_000,
        413,
        "body: 3000*** bytes is over the limit of 2048576 bytes",
    ),
]


@pytest.mark.parametrize("name,data,status,detail", UPLOADS, ids=[u[0] for u in UPLOADS])
def test_bad_upload(a, name, data, status, detail):
    r = a.post("/v1/assets", files={"file": (name, data)})
    assert r.status_code == status, r.text
    if detail and "***" in detail:  # the multipart framing's length varies with the boundary
        head, tail = detail.split("***")
        assert r.json()["detail"].startswith(head) and r.json()["detail"].endswith(tail), r.json()
    elif detail is None:
        assert r.json()["detail"].startswith("file.keys[0].view: Field required"), r.json()
    else:
        assert r.json()["detail"] == detail


def _bad_specs(h):
    z = "0" * 64
    out = []

    def case(label, status, detail, **mutate):
        out.append((label, mutate, status, detail))

    case(
        "unknown-asset",
        422,
        f"mesh.path: unknown asset sha256:{z}; upload it to /v1/assets first",
        mesh={"path": f"sha256:{z}"},
    )
    case(
        "wrong-kind",
        422,
        f"mesh.path: asset sha256:{h['sparkle.png']} is a image file, not a mesh file",
        mesh={"path": f"sha256:{h['sparkle.png']}"},
    )
    case(
        "escape",
        422,
        "mesh.path: path '../../../etc/passwd' escapes the job folder",
        mesh={"path": "../../../etc/passwd"},
    )
    case(
        "absolute",
        422,
        "mesh.path: path '/etc/passwd' escapes the job folder",
        mesh={"path": "/etc/passwd"},
    )
    case("missing-file", 422, "mesh.path: file not found: 'head.glb'", mesh={"path": "head.glb"})
    case(
        "resolution",
        422,
        "resolution: 2048x2048 is over the limit of 1024 pixels per side",
        resolution=[2048, 2048],
    )
    case(
        "frames",
        422,
        "sequence.frames: 500 frames is over the limit of 200",
        sequence={"kind": "turntable", "frames": 500},
    )
    case(
        "bad-field",
        422,
        "resolution[0]: Input should be greater than or equal to 1",
        resolution=[0, 64],
    )
    case("unknown-field", 422, "colour: Extra inputs are not permitted", colour=1)
    return out


@pytest.fixture(scope="module")
def bad_specs(hashes):
    return {c[0]: c for c in _bad_specs(hashes)}


@pytest.mark.parametrize(
    "label",
    [
        "unknown-asset",
        "wrong-kind",
        "escape",
        "absolute",
        "missing-file",
        "resolution",
        "frames",
        "bad-field",
        "unknown-field",
    ],
)
def test_bad_spec(a, hashes, bad_specs, label):
    _, mutate, status, detail = bad_specs[label]
    spec = make_spec(hashes, frames=2)
    spec.update(mutate)
    r = a.post("/v1/jobs", json={"spec": spec})
    assert r.status_code == status, r.text
    assert r.json()["detail"] == detail


def test_bad_request_bodies(a, hashes):
    r = a.post("/v1/jobs", content=b"{not json", headers={"content-type": "application/json"})
    assert r.status_code == 422 and r.json()["detail"].startswith("body: not valid JSON")
    r = a.post("/v1/jobs", json=[1, 2])
    assert (
        r.status_code == 422
        and r.json()["detail"] == "body: must be a JSON object with 'spec', got list"
    )
    r = a.post("/v1/jobs", json={"spec": make_spec(hashes), "chunk_size": 0})
    assert (
        r.status_code == 422
        and r.json()["detail"] == "chunk_size: Input should be greater than or equal to 1"
    )
    r = a.post("/v1/jobs", data={"chunk_size": "2"}, files={"x": ("a.txt", b"x")})
    assert r.status_code == 422
    assert (
        r.json()["detail"]
        == "spec: a multipart job needs a 'spec' field holding the job spec as JSON"
    )


def test_preview(a, hashes):
    body = {"spec": make_spec(hashes, frames=1, res=128, name="pv")}
    r1 = a.post("/v1/preview", json=body)
    assert r1.status_code == 200 and r1.headers["content-type"] == "image/png", r1.text
    assert Image.open(io.BytesIO(r1.content)).size == (128, 128)
    assert r1.headers["x-tsuya-cache"] == "miss"
    r2 = a.post("/v1/preview", json=body)
    assert r2.content == r1.content and r2.headers["x-tsuya-cache"] == "hit"
    assert r2.headers["etag"] == r1.headers["etag"]
    r3 = a.post("/v1/preview", json=body, headers={"If-None-Match": r1.headers["etag"]})
    assert r3.status_code == 304 and r3.content == b""
    w = a.post("/v1/preview", json={**body, "format": "webp"})
    assert w.status_code == 200 and Image.open(io.BytesIO(w.content)).format == "WEBP"
    r = a.post("/v1/preview", json={"spec": make_spec(hashes, frames=1, res=600)})
    assert (
        r.status_code == 422
        and r.json()["detail"] == "resolution: 600x600 is over the limit of 512 pixels per side"
    )
    r = a.post("/v1/preview", json={**body, "frame": 3})
    assert r.status_code == 422
    assert r.json()["detail"] == "frame: 3 is not a frame of this sequence (1-1)"


def test_preview_frames_are_numbered_as_the_files_are(a, hashes):
    """`frame` is a frame number, from `outputs.first_frame`, as GET .../frames/{n} and
    the files name them: the preview of frame 12 is the job's frame 12."""
    # fixed settings: at `auto` a preview is a draft, the job's frames the pilot's choice
    fixed = {"env": {"mode": "direct"}, "aa": {"mode": "ssaa", "samples": 2}}
    spec = make_spec(hashes, frames=4, res=64, name="num", outputs={"first_frame": 10}, **fixed)
    job = a.post("/v1/jobs", json={"spec": spec}).json()
    assert job["frames"]["first"] == 10
    assert wait_state(a, job["id"])["state"] == "done"
    batch = np.asarray(Image.open(io.BytesIO(a.get(f"/v1/jobs/{job['id']}/frames/12").content)))
    pv = a.post("/v1/preview", json={"spec": spec, "frame": 12})
    assert pv.status_code == 200, pv.text
    got = np.asarray(Image.open(io.BytesIO(pv.content)))
    assert got.shape == batch.shape
    assert np.abs(got.astype(int) - batch.astype(int)).max() <= 1  # 8-bit rounding
    first = a.post("/v1/preview", json={"spec": spec})  # no frame: the first, 10
    assert (
        first.headers["etag"]
        == a.post("/v1/preview", json={"spec": spec, "frame": 10}).headers["etag"]
    )
    assert not np.array_equal(np.asarray(Image.open(io.BytesIO(first.content))), got)
    r = a.post("/v1/preview", json={"spec": spec, "frame": 9})
    assert r.status_code == 422
    assert r.json()["detail"] == "frame: 9 is not a frame of this sequence (10-13)"


def test_health_ready_metrics(server):
    with server.client() as c:
        assert c.get("/healthz").json()["ok"] is True
        rz = c.get("/readyz").json()
        assert (rz["ready"] is True and "llvmpipe" in rz["renderer"]) or rz["renderer"]
        m = c.get("/metrics").text
        for name in (
            'tsuya_jobs{state="done"}',
            "tsuya_queue_depth",
            "tsuya_frame_seconds_count",
            "tsuya_preview_seconds_bucket",
        ):
            assert name in m, name
        assert c.get("/openapi.json").json()["paths"]["/v1/jobs"]["post"]


def test_queue_bound(tmp_path, hashes, assets):
    s = Server(tmp_path / "bound", workers=0, max_active_jobs=2, retry_after_seconds=7).start()
    try:
        with s.client() as c:
            h = upload_all(c, assets)
            for _ in range(2):
                assert c.post("/v1/jobs", json={"spec": make_spec(h, frames=1)}).status_code == 202
            r = c.post("/v1/jobs", json={"spec": make_spec(h, frames=1)})
            assert r.status_code == 429 and r.headers["retry-after"] == "7"
            assert r.json()["detail"] == "queue: 2 jobs are queued or running; retry later"
    finally:
        s.stop()
