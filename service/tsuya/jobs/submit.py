"""A job's life outside the workers: its spec made concrete (asset references linked into the
job's own folder and checked by `spec.parse_spec`), the job written to the table, cancelled,
deleted, and finalised (the chunk manifests merged) once every chunk is done.

    STORAGE/jobs/ID/input/    the spec's assets, linked
    STORAGE/jobs/ID/out/      frames, manifest.json, the animation
    STORAGE/jobs/ID/out/.chunk.IDX.ATTEMPT/
                              an attempt's frames and manifest part, moved there from the
                              worker's host before it finishes the chunk
    STORAGE/jobs/ID/parts/    one manifest per finished chunk

An attempt's outputs take their names in out/ and parts/ only once its `Store.finish` has
won (`promote`: renames, on out/'s own file system), so an attempt that lost its chunk
leaves nothing there.
"""

from __future__ import annotations

import hashlib
import io
import json
import logging
import re
import shutil
import uuid
from pathlib import Path

from ..errors import IdempotencyMismatch, NotFound, SpecError, TsuyaError
from ..io import manifest as manifest_io
from ..io.atomic import is_temporary, move, write_bytes
from ..io.uploads import CONTROL
from .assets import Assets
from .store import Store

log = logging.getLogger("tsuya.jobs")

SHA_RE = re.compile(r"^(?:sha256:)?([0-9a-f]{64})$")
ANIMATIONS = ("webp", "apng")


PART = "part.json"  # an attempt's manifest part, in its staged folder


def job_dir(settings, job_id: str) -> Path:
    return settings.storage / "jobs" / job_id


STAGED = ".chunk."  # the prefix of a staged attempt's folder in out/ (hidden)


def staged_dir(settings, job_id: str, idx: int, attempt: int) -> Path:
    """Where an attempt of a chunk puts its outputs before it finishes the chunk: hidden in
    the output folder, on its file system, so that promoting them is a rename."""
    return job_dir(settings, job_id) / "out" / f"{STAGED}{idx}.{attempt}"


def promote(settings, job_id: str, idx: int, attempt: int) -> None:
    """Move a finished attempt's staged frames into out/ and its manifest part into parts/
    (renames; a copy where parts/ is another file system). Idempotent: what another
    process moved is skipped."""
    stage = staged_dir(settings, job_id, idx, attempt)
    if not stage.is_dir():
        return
    folder = job_dir(settings, job_id)
    for p in sorted(stage.iterdir()):
        if is_temporary(p.name):
            continue
        dst = folder / "parts" / f"{idx}.json" if p.name == PART else folder / "out" / p.name
        try:
            move(p, dst)
        except FileNotFoundError:  # moved by another process, or the job was deleted
            pass
    shutil.rmtree(stage, ignore_errors=True)


def path_fields(data: dict):
    """(field, container, key, kind) of each file path in a raw spec dict."""
    if not isinstance(data, dict):
        return
    m = data.get("mesh")
    if isinstance(m, dict) and isinstance(m.get("path"), str):
        yield "mesh.path", m, "path", "mesh"
    pose = data.get("pose")
    if isinstance(pose, dict) and isinstance(pose.get("vrma"), str):
        yield "pose.vrma", pose, "vrma", "animation"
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
    for field, box, key, _kind in path_fields(data):
        v = box[key]
        if CONTROL.search(v):
            raise SpecError(field, "the path contains a control character")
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


def asset_refs(data: dict) -> list[str]:
    """The sha256 of every asset a canonical spec references."""
    return [m.group(1) for _f, box, key, _k in path_fields(data) if (m := SHA_RE.match(box[key]))]


def materialise(assets: Assets, owner: str, data: dict, folder: Path):
    """Link `owner`'s assets named by the spec into `folder`, rewrite the paths, and check
    the spec: -> (Job, spec dict). A path that is not an asset reference must name a file
    inside `folder` (the spec's own rules); no message shows the server's folder."""
    from ..spec import parse_spec

    folder.mkdir(parents=True, exist_ok=True)
    data = json.loads(json.dumps(data))
    for field, box, key, kind in path_fields(data):
        m = SHA_RE.match(box[key])
        if m:
            box[key] = assets.link(owner, m.group(1), kind, field, folder)
    try:
        job = parse_spec(data, folder)
    except TsuyaError as e:
        raise scrub(e, folder) from None
    except ValueError as e:  # a path the OS cannot take
        raise SpecError("spec", f"a path cannot be used ({e})") from None
    return job, data


def scrub(e: TsuyaError, folder: Path) -> TsuyaError:
    """`e` without the server's folder in its reason."""
    reason = e.reason
    for p in sorted({str(folder.resolve()), str(folder)}, key=len, reverse=True):
        reason = reason.replace(f" (looked in {p})", "").replace(f" {p}", "").replace(p + "/", "")
    return type(e)(e.field, reason)


def check_limits(settings, job, side: int | None = None) -> None:
    w, h = job.spec.resolution
    lim = side or settings.max_resolution
    if w > lim or h > lim:
        raise SpecError("resolution", f"{w}x{h} is over the limit of {lim} pixels per side")
    n = job.spec.frame_count()
    if n > settings.max_frames:
        raise SpecError("sequence.frames", f"{n} frames is over the limit of {settings.max_frames}")


def submit(
    settings,
    store: Store,
    assets: Assets,
    owner: str,
    data,
    *,
    names=None,
    idem_key: str | None = None,
    chunk_size: int | None = None,
    animation: str | None = None,
) -> tuple[dict, bool]:
    """Check a job and write it, queued, to the table: (job row, created). The dispatcher
    sends its chunks to the queue (so a POST while the queue is down is accepted and runs
    when the queue is back)."""
    spec = canonical_spec(data, names)
    cs = chunk_size or settings.chunk_size
    if not 1 <= cs <= 10_000:
        raise SpecError("chunk_size", f"must be 1-10000, got {cs}")
    if animation is not None and animation not in ANIMATIONS:
        raise SpecError("animation", f"must be one of {', '.join(ANIMATIONS)}, got {animation!r}")
    req_hash = digest({"spec": spec, "chunk_size": cs, "animation": animation})
    if idem_key is not None:
        if not 1 <= len(idem_key) <= 200 or CONTROL.search(idem_key):
            raise SpecError("Idempotency-Key", "must be 1-200 printable characters")
        old = store.job_by_idem(owner, idem_key)
        if old is not None:
            return _replay(old, req_hash), False
    job_id = uuid.uuid4().hex
    folder = job_dir(settings, job_id)
    try:
        job, mat = materialise(assets, owner, spec, folder / "input")
        check_limits(settings, job)
        n = job.spec.frame_count()
        chunks = [list(range(i, min(i + cs, n))) for i in range(0, n, cs)]
        (folder / "out").mkdir(parents=True, exist_ok=True)
        (folder / "parts").mkdir(parents=True, exist_ok=True)
        created = store.insert_job(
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
            asset_refs(spec),
            settings.max_active_jobs,
            settings.max_active_jobs_per_token,
        )
    except BaseException:
        shutil.rmtree(folder, ignore_errors=True)
        raise
    if not created:  # the same Idempotency-Key raced in
        shutil.rmtree(folder, ignore_errors=True)
        old = store.job_by_idem(owner, idem_key) if idem_key is not None else None
        return _replay(old, req_hash), False
    store.touch_assets(owner, asset_refs(spec))
    row = store.job(job_id)
    if row is None:  # deleted between the insert and this read
        raise NotFound("job", f"{job_id} was deleted as it was submitted")
    return row, True


def _replay(old: dict | None, req_hash: str) -> dict:
    if old is None or old["request_hash"] != req_hash:
        raise IdempotencyMismatch("Idempotency-Key", "already used with a different request body")
    return old


def delete(settings, store: Store, job_id: str) -> bool:
    """Forget an ended job and remove its folder."""
    if not store.delete_job(job_id):
        return False
    shutil.rmtree(job_dir(settings, job_id), ignore_errors=True)
    return True


# ================================================================ finalising


def finalize(settings, store: Store, job_id: str) -> bool:
    """If every chunk is done: merge the chunk manifests, make the animation, mark done.
    A failure here (a full disk) fails the job with the reason."""
    row = store.job(job_id)
    if row is None or row["state"] != "running" or row["chunks_done"] < row["chunks_total"]:
        return False
    try:
        _merge(settings, store, row)
    except OSError as e:
        store.fail_job(job_id, f"finalising: {e.strerror or type(e).__name__} writing the outputs")
        return False
    except (ValueError, KeyError) as e:  # a chunk manifest broken on disk
        store.fail_job(job_id, f"finalising: a chunk manifest is unreadable ({type(e).__name__})")
        return False
    return store.complete_job(job_id)


def _merge(settings, store: Store, row: dict) -> None:
    job_id = row["id"]
    chunks = store.chunks(job_id)
    for c in chunks:  # a worker that died between its finish and its promote
        promote(settings, job_id, c["idx"], c["attempt"])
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
