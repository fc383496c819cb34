"""Previews: one frame of a job spec rendered at once on the process's GL engine, bypassing
the queue. Cached on disk by the hash of its inputs and its owner (a token never sees
another's entries), the cache bounded by entries and bytes (least recently used go).
Identical previews in flight at once share one render (single flight): the first renders,
the others wait for its bytes (or its error).

Frames are numbered as the job's files are: from `outputs.first_frame` (1 by default);
no frame given means the first."""

from __future__ import annotations

import threading
from collections import OrderedDict
from concurrent.futures import Future
from dataclasses import dataclass
from pathlib import Path

from ..errors import SpecError, Unavailable
from ..io.atomic import is_temporary, write_bytes
from ..rendering.live import LiveRenderer, encode_png
from ..sequence import frames as job_frames
from .assets import Assets
from .submit import canonical_spec, check_limits, digest, materialise


class PreviewCache:
    """Encoded previews on disk, at most `max_entries` files and `max_bytes` bytes."""

    def __init__(self, folder: Path, max_entries: int, max_bytes: int):
        self.folder, self.max_entries, self.max_bytes = folder, max_entries, max_bytes
        folder.mkdir(parents=True, exist_ok=True)
        self._lock = threading.Lock()
        self._index: OrderedDict[str, int] = OrderedDict()
        files = [
            p
            for p in folder.iterdir()
            if p.is_file() and not p.name.startswith(".") and not is_temporary(p.name)
        ]
        for p in sorted(files, key=lambda p: p.stat().st_mtime):
            self._index[p.name] = p.stat().st_size
        self.bytes = sum(self._index.values())
        with self._lock:
            self._evict()

    def _evict(self) -> None:
        while self._index and (len(self._index) > self.max_entries or self.bytes > self.max_bytes):
            name, size = self._index.popitem(last=False)
            self.bytes -= size
            (self.folder / name).unlink(missing_ok=True)

    def get(self, name: str) -> bytes | None:
        with self._lock:
            if name not in self._index:
                return None
            self._index.move_to_end(name)
        try:
            return (self.folder / name).read_bytes()
        except OSError:
            return None

    def has(self, name: str) -> bool:
        with self._lock:
            return name in self._index

    def put(self, name: str, data: bytes) -> None:
        if self.max_entries == 0 or len(data) > self.max_bytes:
            return
        write_bytes(self.folder / name, data)
        with self._lock:
            if name in self._index:
                self.bytes -= self._index.pop(name)
            self._index[name] = len(data)
            self.bytes += len(data)
            self._evict()

    def __len__(self) -> int:
        return len(self._index)


@dataclass
class Preview:
    """A preview's answer: `data` (None: not modified), its ETag `key`, its format, and
    where it came from: `hit` (the cache), `miss` (rendered for this request), `shared`
    (rendered for an identical request in flight), `304`."""

    data: bytes | None
    key: str
    format: str
    cache: str


class Previews:
    """The previewer of a service process: `live` is its warm previewer on the process's
    GL engine (`rendering.live.LiveRenderer`; None: previews are off)."""

    def __init__(self, settings, assets: Assets, live: LiveRenderer | None):
        self.settings, self.assets, self.live = settings, assets, live
        self.engine = live.engine if live is not None else None
        self.cache = PreviewCache(
            settings.storage / "previews",
            settings.preview_cache_entries,
            settings.preview_cache_bytes,
        )
        self._lock = threading.Lock()
        self._inflight: dict[str, Future[bytes]] = {}

    def _key(self, owner: str, spec: dict, frame: int, fmt: str) -> str:
        fp = self.engine.fingerprint if self.engine is not None else ""
        return digest({"owner": owner, "spec": spec, "frame": frame, "format": fmt, "renderer": fp})

    def get(
        self, owner: str, spec: dict, frame: int | None, fmt: str, if_none_match: str | None = None
    ) -> Preview:
        """The preview of frame number `frame` (None: the first) of `owner`'s spec."""
        spec = canonical_spec(spec)
        given = spec.get("outputs")
        outs = given if isinstance(given, dict) else {}
        first = outs.get("first_frame", 1)
        spec["outputs"] = {"name": "preview", "exr": None, "png": {"bits": 8}, "first_frame": first}
        number = frame if frame is not None else first
        key = self._key(owner, spec, number, fmt)
        name = f"{key}.{fmt}"
        if if_none_match and key in if_none_match and self.cache.has(name):
            return Preview(None, key, fmt, "304")
        data = self.cache.get(name)
        if data is not None:
            return Preview(data, key, fmt, "hit")
        fut: Future[bytes] = Future()
        with self._lock:
            data = self.cache.get(name) if self.cache.has(name) else None
            other = self._inflight.get(name)
            if data is None and other is None:
                self._inflight[name] = fut
        if data is not None:
            return Preview(data, key, fmt, "hit")
        if other is not None:
            return Preview(other.result(), key, fmt, "shared")
        try:
            data = self._render(owner, spec, number, fmt)
            self.cache.put(name, data)
            fut.set_result(data)
        except BaseException as e:
            fut.set_exception(e)
            raise
        finally:
            with self._lock:
                self._inflight.pop(name, None)
        return Preview(data, key, fmt, "miss")

    def _render(self, owner: str, spec: dict, number: int, fmt: str) -> bytes:
        if self.live is None or self.engine is None or not self.engine.ready:
            raise Unavailable("renderer", "this server has no GL context; previews are off")
        # Assets are linked under their content hashes into the owner's folder, so a scene
        # seen before resolves to the same paths and its built renderer is reused (warm: one
        # draw and one readback per preview).
        folder = self.settings.storage / "previews-inputs" / owner.replace(":", "_")
        job, _ = materialise(self.assets, owner, spec, folder)
        check_limits(self.settings, job, side=self.settings.preview_max_side)
        frames = job_frames(job.spec)
        first, n = job.spec.outputs.first_frame, len(frames)
        if not first <= number < first + n:
            raise SpecError(
                "frame", f"{number} is not a frame of this sequence ({first}-{first + n - 1})"
            )
        f = frames[number - first]
        pixels, _ = self.live.frame(job, f)
        return encode_png(pixels, fmt)
