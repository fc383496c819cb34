"""The service's engine, below HTTP: assets, job submission, the Huey queue, workers, the
lease reaper, finalisation and previews. Nothing here imports FastAPI; errors are domain
errors (`tsuya.errors`) plus the few below, which the API maps to status codes.

Durability: the job table (`store.Store`) is the source of truth. A chunk is claimed
with a lease that its worker renews while it renders; a worker that dies (SIGKILL, OOM,
machine lost) stops renewing, and the reaper (a thread in every API and worker process)
puts the chunk back on the queue. Frames are idempotent and written atomically (the
runner writes temporary files and renames them; a chunk renders into its own folder
and its frames are renamed into the job's output folder), so a chunk rendered twice
still leaves each frame once, whole.
"""

from __future__ import annotations

import hashlib
import io
import json
import logging
import os
import re
import shutil
import signal
import socket
import sys
import tempfile
import threading
import time
import uuid
from pathlib import Path

from ..errors import ImageError, MeshError, SpecError, TsuyaError
from ..io import manifest as manifest_io
from ..io.atomic import write_bytes
from ..settings import Settings
from .store import ACTIVE, Store

log = logging.getLogger("tsuya.service")

MESH_EXT = ("obj", "ply", "stl", "off", "gltf", "glb", "vrm")
IMAGE_EXT = ("png", "jpg", "jpeg", "exr", "tif", "tiff", "webp", "hdr", "tga", "bmp")
KEYS_EXT = ("json",)
SHA_RE = re.compile(r"^(?:sha256:)?([0-9a-f]{64})$")
ANIMATIONS = ("webp", "apng")


class TooLarge(TsuyaError):
    """A payload over a size limit (HTTP 413)."""


class Unsupported(TsuyaError):
    """A file of a format the service does not take (HTTP 415)."""


class NotFound(TsuyaError):
    """No such job, frame or asset, or not this token's (HTTP 404)."""


class Conflict(TsuyaError):
    """The request does not fit the job's state (HTTP 409)."""


class QueueFull(TsuyaError):
    """Too many active jobs (HTTP 429 with Retry-After)."""


class IdempotencyMismatch(TsuyaError):
    """An Idempotency-Key reused with another body (HTTP 422)."""


# ================================================================ assets


def asset_kind(filename: str | None, field: str = "file") -> tuple[str, str]:
    """(kind, ext) of an upload from its file name."""
    ext = Path(filename or "").suffix.lower().lstrip(".")
    if ext in MESH_EXT:
        return "mesh", ext
    if ext in IMAGE_EXT:
        return "image", ext
    if ext in KEYS_EXT:
        return "keys", ext
    shown = f".{ext}" if ext else "no extension"
    raise Unsupported(
        field,
        f"unsupported format ({shown}) for {filename!r}; meshes: "
        f"{', '.join(MESH_EXT)}; images: {', '.join(IMAGE_EXT)}; key files: json",
    )


def asset_path(settings: Settings, sha: str, ext: str) -> Path:
    return settings.storage / "assets" / sha[:2] / f"{sha}.{ext}"


def copy_limited(src, dst, limit: int, field: str) -> tuple[str, int]:
    """Copy a binary stream to `dst`, hashing it; TooLarge past `limit` bytes."""
    h, n = hashlib.sha256(), 0
    with open(dst, "wb") as out:
        while True:
            block = src.read(1 << 20)
            if not block:
                break
            n += len(block)
            if n > limit:
                raise TooLarge(field, f"over the upload limit of {limit} bytes")
            h.update(block)
            out.write(block)
    return h.hexdigest(), n


def check_asset(path: Path, kind: str, settings: Settings, field: str, filename: str) -> None:
    """The format check, by the loaders the renderer itself uses; the error names `field`."""
    try:
        if kind == "mesh":
            from ..io.meshes import load_mesh

            load_mesh(path, field=field, max_triangles=settings.max_triangles)
        elif kind == "image":
            from ..io.images import read_image

            read_image(path, field=field, max_pixels=settings.max_image_pixels)
        else:
            from ..spec import load_keys

            load_keys(path, field)
    except TsuyaError as e:
        raise type(e)(
            e.field, e.reason.replace(str(path), filename).replace(path.name, filename)
        ) from None


def ingest_asset(
    settings: Settings, store: Store, stream, filename: str | None, field: str = "file"
) -> tuple[dict, bool]:
    """Store an upload by its sha256 after checking it. Returns (asset, created)."""
    kind, ext = asset_kind(filename, field)
    tmpdir = settings.storage / "assets" / "tmp"
    tmpdir.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(suffix=f".{ext}", dir=tmpdir)
    os.close(fd)
    tmp = Path(tmp)
    try:
        sha, size = copy_limited(stream, tmp, settings.max_upload_bytes, field)
        row = store.asset(sha)
        if row is not None:
            return dict(row), False
        if size == 0:
            raise (MeshError if kind == "mesh" else ImageError if kind == "image" else SpecError)(
                field, f"{filename!r} is empty"
            )
        check_asset(tmp, kind, settings, field, filename or "")
        final = asset_path(settings, sha, ext)
        final.parent.mkdir(parents=True, exist_ok=True)
        os.replace(tmp, final)
        created = store.add_asset(sha, kind, ext, size, filename)
        return dict(store.asset(sha)), created
    finally:
        if tmp.exists():
            tmp.unlink()


# ================================================================ specs


def _path_fields(data: dict):
    """(field, container, key, kind) of each path in a raw spec dict."""
    if not isinstance(data, dict):
        return
    m = data.get("mesh")
    if isinstance(m, dict) and isinstance(m.get("path"), str):
        yield "mesh.path", m, "path", "mesh"
    hs = data.get("highlights")
    if isinstance(hs, list):
        for i, h in enumerate(hs):
            if not isinstance(h, dict):
                continue
            f = f"highlights[{i}]"
            if isinstance(h.get("texture"), str):
                yield f"{f}.texture", h, "texture", "image"
            if isinstance(h.get("keys"), str):
                yield f"{f}.keys", h, "keys", "keys"
            bg = h.get("background")
            if isinstance(bg, dict) and isinstance(bg.get("image"), str):
                yield f"{f}.background.image", bg, "image", "image"
            mk = h.get("mask")
            if isinstance(mk, dict) and isinstance(mk.get("texture"), str):
                yield f"{f}.mask.texture", mk, "texture", "image"


def canonical_spec(data, names: dict[str, str] | None = None) -> dict:
    """The spec with every asset reference as `sha256:HEX` (uploaded file names resolved)."""
    if not isinstance(data, dict):
        raise SpecError("spec", f"must be a JSON object, got {type(data).__name__}")
    data = json.loads(json.dumps(data))
    for _field, box, key, _kind in _path_fields(data):
        v = box[key]
        m = SHA_RE.match(v)
        if m:
            box[key] = f"sha256:{m.group(1)}"
        elif names and v in names:
            box[key] = f"sha256:{names[v]}"
    return data


def digest(obj) -> str:
    return hashlib.sha256(
        json.dumps(obj, sort_keys=True, separators=(",", ":")).encode()
    ).hexdigest()


def materialise(settings: Settings, store: Store, data: dict, folder: Path):
    """Link the spec's assets into `folder`, rewrite their paths, validate: -> (Job, spec dict).

    The existing spec rules then apply against that folder: a path that is not an asset
    reference must name a file inside it, and may not escape it."""
    from ..spec import parse_spec

    folder.mkdir(parents=True, exist_ok=True)
    data = json.loads(json.dumps(data))
    for field, box, key, kind in _path_fields(data):
        m = SHA_RE.match(box[key])
        if not m:
            continue
        sha = m.group(1)
        row = store.asset(sha)
        if row is None:
            raise SpecError(field, f"unknown asset sha256:{sha}; upload it to /v1/assets first")
        if row["kind"] != kind:
            raise SpecError(field, f"asset sha256:{sha} is a {row['kind']} file, not a {kind} file")
        name = f"{sha}.{row['ext']}"
        dst = folder / name
        if not dst.exists():
            src = asset_path(settings, sha, row["ext"])
            try:
                os.link(src, dst)
            except OSError:
                shutil.copyfile(src, dst)
        box[key] = name
    try:
        job = parse_spec(data, folder)
    except TsuyaError as e:
        raise type(e)(
            e.field,
            e.reason.replace(f" (looked in {folder.resolve()})", "").replace(
                f" {folder.resolve()}", ""
            ),
        ) from None
    return job, data


def check_limits(settings: Settings, job, side: int | None = None) -> None:
    w, h = job.spec.resolution
    lim = side or settings.max_resolution
    if w > lim or h > lim:
        raise SpecError("resolution", f"{w}x{h} is over the limit of {lim} pixels per side")
    n = job.spec.frame_count()
    if n > settings.max_frames:
        raise SpecError("sequence.frames", f"{n} frames is over the limit of {settings.max_frames}")


# ================================================================ queue

_WORKER: Worker | None = None


def render_chunk(job_id: str, idx: int) -> None:
    """The Huey task: render one chunk of a job in this worker process."""
    if _WORKER is None:
        raise RuntimeError("render_chunk runs only in a `tsuya worker` process")
    _WORKER.run_chunk(job_id, idx)


def make_queue(settings: Settings):
    """The Huey instance: SqliteHuey in the storage folder, or RedisHuey."""
    if settings.redis_url:
        from huey import RedisHuey

        h = RedisHuey(
            settings.queue_name,
            url=settings.redis_url,
            results=False,
            blocking=True,
            read_timeout=1,
        )
    else:
        from huey import SqliteHuey

        settings.storage.mkdir(parents=True, exist_ok=True)
        h = SqliteHuey(
            settings.queue_name, filename=str(settings.queue_path), results=False, timeout=60
        )
    task = h.task(name="render_chunk", retries=0)(render_chunk)
    h.render_chunk = task
    return h


def job_dir(settings: Settings, job_id: str) -> Path:
    return settings.storage / "jobs" / job_id


def submit(
    settings: Settings,
    store: Store,
    queue,
    owner: str,
    data,
    *,
    names=None,
    idem_key: str | None = None,
    chunk_size: int | None = None,
    animation: str | None = None,
) -> tuple[dict, bool]:
    """Validate and enqueue a job. Returns (job row, created)."""
    spec = canonical_spec(data, names)
    cs = chunk_size or settings.chunk_size
    if not 1 <= cs <= 10_000:
        raise SpecError("chunk_size", f"must be 1-10000, got {cs}")
    if animation is not None and animation not in ANIMATIONS:
        raise SpecError("animation", f"must be one of {', '.join(ANIMATIONS)}, got {animation!r}")
    req_hash = digest({"spec": spec, "chunk_size": cs, "animation": animation})
    if idem_key is not None:
        if not 1 <= len(idem_key) <= 200:
            raise SpecError("Idempotency-Key", "must be 1-200 characters")
        old = store.job_by_idem(owner, idem_key)
        if old is not None:
            if old["request_hash"] != req_hash:
                raise IdempotencyMismatch(
                    "Idempotency-Key", "already used with a different request body"
                )
            return dict(old), False
    if store.active_jobs() >= settings.max_active_jobs:
        raise QueueFull(
            "queue", f"{settings.max_active_jobs} jobs are queued or running; retry later"
        )
    job_id = uuid.uuid4().hex
    folder = job_dir(settings, job_id)
    try:
        job, mat = materialise(settings, store, spec, folder / "input")
        check_limits(settings, job)
        n = job.spec.frame_count()
        chunks = [list(range(i, min(i + cs, n))) for i in range(0, n, cs)]
        import sqlite3

        try:
            store.insert_job(
                {
                    "id": job_id,
                    "owner": owner,
                    "name": job.spec.name,
                    "spec": json.dumps(mat),
                    "request_hash": req_hash,
                    "idem_key": idem_key,
                    "frames_total": n,
                    "chunk_size": cs,
                    "animation": animation,
                },
                chunks,
            )
        except sqlite3.IntegrityError:  # the same Idempotency-Key raced in
            shutil.rmtree(folder, ignore_errors=True)
            old = store.job_by_idem(owner, idem_key)
            if old is None or old["request_hash"] != req_hash:
                raise IdempotencyMismatch(
                    "Idempotency-Key", "already used with a different request body"
                ) from None
            return dict(old), False
    except BaseException:
        shutil.rmtree(folder, ignore_errors=True)
        raise
    for i in range(len(chunks)):
        queue.render_chunk(job_id, i)
    return dict(store.job(job_id)), True


def cancel(store: Store, job_id: str) -> bool:
    now = time.time()
    with store.tx() as c:
        n = c.execute(
            "UPDATE jobs SET state='cancelled', finished=? WHERE id=? AND state IN ('queued','running')",
            (now, job_id),
        ).rowcount
        if n:
            c.execute(
                "UPDATE chunks SET state='cancelled', lease_until=NULL WHERE job_id=? "
                "AND state IN ('queued','running')",
                (job_id,),
            )
    return bool(n)


def fail(store: Store, job_id: str, message: str) -> bool:
    now = time.time()
    with store.tx() as c:
        n = c.execute(
            "UPDATE jobs SET state='failed', error=?, finished=? WHERE id=? AND state IN ('queued','running')",
            (message, now, job_id),
        ).rowcount
        if n:
            c.execute(
                "UPDATE chunks SET state='cancelled', lease_until=NULL WHERE job_id=? "
                "AND state IN ('queued','running')",
                (job_id,),
            )
    if n:
        log.warning("job %s failed: %s", job_id, message)
    return bool(n)


def finalize(settings: Settings, store: Store, job_id: str) -> bool:
    """If every chunk is done: merge the chunk manifests, make the animation, mark done."""
    row = store.job(job_id)
    if row is None or row["state"] != "running":
        return False
    chunks = store.chunks(job_id)
    if not chunks or any(c["state"] != "done" for c in chunks):
        return False
    folder = job_dir(settings, job_id)
    out = folder / "out"
    parts = [json.loads((folder / "parts" / f"{c['idx']}.json").read_text()) for c in chunks]
    manifest = dict(parts[0], frames=manifest_io.merge_frames(*(p["frames"] for p in parts)))
    manifest["fingerprints"] = manifest_io.fingerprints(manifest)
    manifest["last_run"] = {
        "frames": len(manifest["frames"]),
        "chunks": len(parts),
        "seconds": round(sum(p["last_run"]["seconds"] for p in parts), 3),
        "cube_rebuilds": sum(p["last_run"]["cube_rebuilds"] for p in parts),
    }
    manifest["service"] = {
        "job_id": job_id,
        "chunk_size": row["chunk_size"],
        "workers": sorted({c["worker"] for c in chunks if c["worker"]}),
    }
    if row["animation"]:
        manifest["animation"] = _animation(out, manifest, row["animation"])
    manifest_io.write(out, manifest)
    n = store.x(
        "UPDATE jobs SET state='done', finished=? WHERE id=? AND state='running'",
        (time.time(), job_id),
    ).rowcount
    return bool(n)


def _animation(out: Path, manifest: dict, kind: str) -> str | None:
    """An animated turntable preview (WebP or APNG, ≤ 512 px) from the PNG frames."""
    from PIL import Image

    pngs = [out / r["files"]["png"] for r in manifest["frames"] if "png" in r.get("files", {})]
    if not pngs:
        return None
    imgs = []
    for p in pngs:
        im = Image.open(p).convert("RGBA")
        im.thumbnail((512, 512))
        imgs.append(im)
    name = "animation.webp" if kind == "webp" else "animation.apng"
    buf = io.BytesIO()
    fmt = "WEBP" if kind == "webp" else "PNG"
    extra = {"lossless": False, "quality": 85} if kind == "webp" else {}
    imgs[0].save(
        buf, format=fmt, save_all=True, append_images=imgs[1:], duration=1000 // 24, loop=0, **extra
    )
    write_bytes(out / name, buf.getvalue())
    return name


def reap(settings: Settings, store: Store, queue) -> int:
    """Put chunks whose lease ran out back on the queue (or fail the job after
    max_attempts); finish jobs whose every chunk is done. Returns chunks requeued."""
    now = time.time()
    n = 0
    for r in store.x(
        "SELECT job_id, idx, attempts, frames FROM chunks WHERE state='running' AND lease_until<?",
        (now,),
    ).fetchall():
        if r["attempts"] >= settings.max_attempts:
            fr = json.loads(r["frames"])
            fail(
                store,
                r["job_id"],
                f"chunk {r['idx']} (frames {fr[0]}-{fr[-1]} by index): its worker was "
                f"lost {r['attempts']} times",
            )
            continue
        c = store.x(
            "UPDATE chunks SET state='queued', lease_until=NULL, worker=NULL, progress=0 "
            "WHERE job_id=? AND idx=? AND state='running' AND lease_until<?",
            (r["job_id"], r["idx"], now),
        ).rowcount
        if c:
            log.warning("job %s chunk %d: lease expired, requeued", r["job_id"], r["idx"])
            queue.render_chunk(r["job_id"], r["idx"])
            n += 1
    for r in store.x("SELECT id FROM jobs WHERE state='running'").fetchall():
        left = store.x(
            "SELECT COUNT(*) FROM chunks WHERE job_id=? AND state!='done'", (r["id"],)
        ).fetchone()[0]
        if left == 0:
            try:
                finalize(settings, store, r["id"])
            except Exception as e:  # a broken part file: the job fails, not the reaper
                fail(store, r["id"], f"finalising failed: {e}")
    return n


def start_reaper(settings: Settings, queue, stop: threading.Event) -> threading.Thread:
    def loop():
        store = Store(settings.db_path)
        while not stop.wait(max(0.5, settings.lease_seconds / 3)):
            try:
                reap(settings, store, queue)
            except Exception:
                log.exception("reaper")

    t = threading.Thread(target=loop, name="tsuya-reaper", daemon=True)
    t.start()
    return t


# ================================================================ workers


class _Stop(Exception):
    pass


class Worker:
    """One worker process: a warm Renderer, a Huey dequeue loop, a lease heartbeat."""

    def __init__(self, settings: Settings, queue):
        self.settings = settings
        self.queue = queue
        self.store = Store(settings.db_path)
        self.name = f"{socket.gethostname()}:{os.getpid()}"
        self.renderer = None
        self.jobs_seen: set[str] = set()
        self.stopping = (
            threading.Event()
        )  # for the helper threads; set only outside signal handlers
        self._signalled = False  # set by the signal handler (no locks there)
        self.current: tuple[str, int] | None = None
        self._lock = threading.Lock()

    # -------------------------------------------------------------- leases
    def _renew(self, store: Store) -> None:
        with self._lock:
            cur = self.current
        if cur:
            store.x(
                "UPDATE chunks SET lease_until=? WHERE job_id=? AND idx=? AND worker=? AND state='running'",
                (time.time() + self.settings.lease_seconds, cur[0], cur[1], self.name),
            )

    def _heartbeat(self):
        store = Store(self.settings.db_path)
        while not self.stopping.wait(self.settings.lease_seconds / 4):
            try:
                self._renew(store)
            except Exception:
                log.exception("heartbeat")

    # -------------------------------------------------------------- one chunk
    def run_chunk(self, job_id: str, idx: int) -> None:
        st, s = self.store, self.settings
        now = time.time()
        claimed = st.x(
            "UPDATE chunks SET state='running', attempts=attempts+1, lease_until=?, worker=?, "
            "progress=0, started=? WHERE job_id=? AND idx=? AND state='queued'",
            (now + s.lease_seconds, self.name, now, job_id, idx),
        ).rowcount
        if not claimed:
            return  # done, cancelled, or taken by another worker: a duplicate message
        row = st.job(job_id)
        if row is None or row["state"] not in ACTIVE:
            st.x(
                "UPDATE chunks SET state='cancelled' WHERE job_id=? AND idx=? AND worker=?",
                (job_id, idx, self.name),
            )
            return
        st.x(
            "UPDATE jobs SET state='running', started=COALESCE(started, ?) WHERE id=? AND state='queued'",
            (now, job_id),
        )
        chunk = st.x("SELECT * FROM chunks WHERE job_id=? AND idx=?", (job_id, idx)).fetchone()
        frames = json.loads(chunk["frames"])
        folder = job_dir(s, job_id)
        work = folder / "work" / f"{idx}.{chunk['attempts']}.{os.getpid()}"
        with self._lock:
            self.current = (job_id, idx)
        self.jobs_seen.add(job_id)
        t0 = time.perf_counter()
        try:
            from ..runner import Cancelled, render_job
            from ..spec import parse_spec

            job = parse_spec(json.loads(row["spec"]), folder / "input")
            shutil.rmtree(work, ignore_errors=True)

            def progress(k, total):
                n = st.x(
                    "UPDATE chunks SET progress=?, lease_until=? WHERE job_id=? AND idx=? AND worker=? "
                    "AND state='running'",
                    (k, time.time() + s.lease_seconds, job_id, idx, self.name),
                ).rowcount
                if not n:
                    raise _Stop()  # cancelled, or the lease went to another worker

            def cancelled():
                if self.stop_requested():
                    return True
                r = st.x("SELECT state FROM jobs WHERE id=?", (job_id,)).fetchone()
                return r is None or r["state"] not in ACTIVE

            manifest = render_job(
                job,
                frames=frames,
                out_dir=work,
                renderer=self.renderer,
                progress=progress,
                cancelled=cancelled,
            )
            out = folder / "out"
            out.mkdir(parents=True, exist_ok=True)
            for rec in manifest["frames"]:
                for fname in rec["files"].values():
                    os.replace(work / fname, out / fname)
            (folder / "parts").mkdir(exist_ok=True)
            write_bytes(folder / "parts" / f"{idx}.json", json.dumps(manifest).encode())
            seconds = time.perf_counter() - t0
            st.x(
                "UPDATE chunks SET state='done', finished=?, seconds=?, progress=?, lease_until=NULL, worker=? "
                "WHERE job_id=? AND idx=? AND state IN ('queued','running')",
                (time.time(), seconds, len(frames), self.name, job_id, idx),
            )
            finalize(s, st, job_id)
        except (Cancelled, _Stop):
            if self.stop_requested():  # shutting down: hand the chunk back, this try not counted
                n = st.x(
                    "UPDATE chunks SET state='queued', attempts=attempts-1, lease_until=NULL, worker=NULL, "
                    "progress=0 WHERE job_id=? AND idx=? AND worker=? AND state='running'",
                    (job_id, idx, self.name),
                ).rowcount
                if n:
                    self.queue.render_chunk(job_id, idx)
        except TsuyaError as e:  # bad input or the renderer's own error: deterministic, no retry
            fail(st, job_id, str(e))
        except Exception as e:
            log.exception("job %s chunk %d", job_id, idx)
            if chunk["attempts"] >= s.max_attempts:
                fail(st, job_id, f"chunk {idx}: {type(e).__name__}: {e}")
            else:
                n = st.x(
                    "UPDATE chunks SET state='queued', lease_until=NULL, worker=NULL, progress=0 "
                    "WHERE job_id=? AND idx=? AND worker=? AND state='running'",
                    (job_id, idx, self.name),
                ).rowcount
                if n:
                    self.queue.render_chunk(job_id, idx)
        finally:
            with self._lock:
                self.current = None
            shutil.rmtree(work, ignore_errors=True)

    def stop_requested(self) -> bool:
        return self._signalled or self.stopping.is_set()

    # -------------------------------------------------------------- the loop
    def run(self) -> int:
        """Dequeue and execute until stopped or recycled. Returns 0, or 75 to be restarted."""
        global _WORKER
        from ..runner import Renderer

        _WORKER = self

        def on_signal(
            *_,
        ):  # a flag only: Event.set here could deadlock with an Event.wait it interrupted
            self._signalled = True

        for sig in (signal.SIGTERM, signal.SIGINT):
            signal.signal(sig, on_signal)
        self.renderer = Renderer()
        info = self.renderer.info
        log.warning(
            "tsuya worker %s: GL_RENDERER %s (%s)",
            self.name,
            info.get("GL_RENDERER") if isinstance(info, dict) else info,
            self.renderer.fingerprint,
        )
        threading.Thread(target=self._heartbeat, name="tsuya-heartbeat", daemon=True).start()
        reaper = start_reaper(self.settings, self.queue, self.stopping)
        blocking = bool(getattr(self.queue.storage, "blocking", False))
        code = 0
        try:
            while not self.stop_requested():
                try:
                    task = self.queue.dequeue()
                except Exception:
                    log.exception("reading the queue")
                    time.sleep(1.0)
                    continue
                if task is None:
                    if not blocking:
                        time.sleep(self.settings.poll_seconds)
                    continue
                try:
                    self.queue.execute(task)
                except Exception:
                    log.exception("task %s", task.id)
                finally:
                    self.queue.ack(task)
                if len(self.jobs_seen) >= self.settings.recycle_after:
                    log.warning(
                        "tsuya worker %s: recycled after %d jobs", self.name, len(self.jobs_seen)
                    )
                    code = 75
                    break
        finally:
            self.stopping.set()
            reaper.join(timeout=1)
            self.renderer.release()
        return code


def run_worker(settings: Settings) -> int:
    logging.basicConfig(
        level=logging.WARNING,
        format="%(asctime)s %(name)s %(levelname)s %(message)s",
        stream=sys.stderr,
    )
    Store(settings.db_path)
    return Worker(settings, make_queue(settings)).run()


# ================================================================ previews


class Previewer:
    """Synchronous one-frame renders in the API process, on one warm GL context of its own
    (a single thread owns it), cached on disk by the hash of their inputs."""

    def __init__(self, settings: Settings, store: Store):
        from concurrent.futures import ThreadPoolExecutor

        self.settings, self.store = settings, store
        self.pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="tsuya-preview")
        self.renderer = None
        self.live = None
        self.error: str | None = None
        self.cache = settings.storage / "previews"
        self.cache.mkdir(parents=True, exist_ok=True)
        self.pool.submit(self._start).result()

    def _start(self):
        from ..live import LiveRenderer
        from ..runner import Renderer

        try:
            self.renderer = Renderer()
            self.live = LiveRenderer(self.renderer, max_triangles=self.settings.max_triangles)
        except TsuyaError as e:
            self.error = str(e)

    def key(self, spec: dict, frame: int, fmt: str) -> str:
        fp = self.renderer.fingerprint if self.renderer else ""
        return digest({"spec": spec, "frame": frame, "format": fmt, "renderer": fp})

    def cached(self, key: str, fmt: str) -> Path | None:
        p = self.cache / f"{key}.{fmt}"
        return p if p.is_file() else None

    def render(self, data, frame: int, fmt: str) -> tuple[bytes, str, bool]:
        """(image bytes, etag, from cache)."""
        if fmt not in ("png", "webp"):
            raise SpecError("format", f"must be png or webp, got {fmt!r}")
        spec = canonical_spec(data)
        spec["outputs"] = {"name": "preview", "exr": None, "png": {"bits": 8}}
        key = self.key(spec, frame, fmt)
        hit = self.cached(key, fmt)
        if hit is not None:
            return hit.read_bytes(), key, True
        if self.renderer is None:
            raise Conflict("renderer", f"no GL context: {self.error}")
        from ..live import encode_png
        from ..sequence import frames as job_frames

        # Assets are linked under their content hashes into one folder, so a scene seen
        # before resolves to the same paths and its built renderer is reused (warm: one
        # draw and one readback per preview).
        job, _ = materialise(self.settings, self.store, spec, self.cache / "inputs")
        check_limits(self.settings, job, side=self.settings.preview_max_side)
        frames = job_frames(job.spec)
        if not 0 <= frame < len(frames):
            n = len(frames)
            raise SpecError(
                "frame", f"{frame} is not a frame index of the sequence's {n} frames (0-{n - 1})"
            )
        pixels, _ = self.pool.submit(self.live.frame, job, frames[frame]).result()
        data_out = encode_png(pixels, fmt)
        if self.settings.preview_cache_entries > 0:
            write_bytes(self.cache / f"{key}.{fmt}", data_out)
        return data_out, key, False

    def close(self):
        if self.renderer is not None:
            self.pool.submit(self.live.release).result()
            self.pool.submit(self.renderer.release).result()
        self.pool.shutdown()
