"""Assets: uploaded files stored once by their sha256 in the shared storage, held by the
tokens that uploaded them. Another token sees nothing of them: it gets 404 for their
metadata, a fresh 201 when it uploads the same bytes, and "unknown asset" for the hash in
a spec. A zip asset (a mesh with its files) is also kept unpacked beside the zip.

    STORAGE/assets/ab/abcd....png          the bytes
    STORAGE/assets/ab/abcd....d/...        a zip's files, unpacked
    STORAGE/assets/tmp/                    uploads being checked
"""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

from ..errors import NotFound, SpecError
from ..io import atomic, uploads
from .store import Store


class Assets:
    def __init__(self, settings, store: Store):
        self.settings, self.store = settings, store
        self.root = settings.storage / "assets"
        self.tmp = self.root / "tmp"

    def path(self, sha: str, ext: str) -> Path:
        return self.root / sha[:2] / f"{sha}.{ext}"

    def unpacked(self, sha: str) -> Path:
        return self.root / sha[:2] / f"{sha}.d"

    # ------------------------------------------------------------ upload
    def ingest(self, owner: str, stream, filename: str | None, field: str = "file"):
        """Store an upload for `owner` after checking it: (asset row, created for them). It
        is checked in a folder of its own (`uploads`: a mesh may name only files in there)."""
        kind, ext = uploads.asset_kind(filename, field)
        self.tmp.mkdir(parents=True, exist_ok=True)
        work = Path(tempfile.mkdtemp(suffix=".d", dir=self.tmp))
        try:
            tmp = work / f"upload.{ext}"
            sha, size = uploads.copy_limited(stream, tmp, self.settings.max_upload_bytes, field)
            blob = self.store.blob(sha)
            entry = blob["entry"] if blob else None
            if blob is None:
                if size == 0:
                    raise uploads.empty_error(kind, field, filename)
                shown = filename or f"the {field}"
                final = self.path(sha, ext)
                final.parent.mkdir(parents=True, exist_ok=True)
                if ext in uploads.ARCHIVE_EXT:
                    unpack = work / "files"
                    entry = uploads.unpack_zip(tmp, unpack, self.settings, field, shown)
                    uploads.check_file(
                        unpack / entry, kind, self.settings, field, shown, unpack, zipped=True
                    )
                    if not self.unpacked(sha).is_dir():
                        os.replace(unpack, self.unpacked(sha))
                else:
                    uploads.check_file(tmp, kind, self.settings, field, shown, work)
                os.replace(tmp, final)
            created = self.store.own_asset(
                owner,
                sha,
                kind,
                ext,
                size,
                filename,
                entry,
                quota=self.settings.max_stored_bytes_per_token,
            )
            return self.store.asset(owner, sha), created
        finally:
            shutil.rmtree(work, ignore_errors=True)

    def get(self, owner: str, sha: str) -> dict:
        row = self.store.asset(owner, sha)
        if row is None:
            raise NotFound("asset", f"no asset 'sha256:{sha}'")
        return row

    def delete(self, owner: str, sha: str) -> None:
        """Let `owner` go of the asset (409 while a live job of theirs uses it); the bytes
        are removed once no token holds them (now, or by the sweeper)."""
        self.store.disown_asset(owner, sha)
        self.drop_unowned([sha])

    def drop_unowned(self, shas: list[str] | None = None) -> int:
        """Remove the files of blobs nobody holds; returns how many."""
        rows = (
            [b for b in (self.store.blob(s) for s in shas) if b]
            if shas is not None
            else self.store.unowned_blobs()
        )
        n = 0
        for b in rows:
            sha = b["sha256"]
            if self.store.drop_blob(sha):
                self.path(sha, b["ext"]).unlink(missing_ok=True)
                shutil.rmtree(self.unpacked(sha), ignore_errors=True)
                for p in self.settings.storage.glob(f"previews-inputs/*/{sha}*"):
                    shutil.rmtree(p, ignore_errors=True) if p.is_dir() else p.unlink(
                        missing_ok=True
                    )
                n += 1
        return n

    # ------------------------------------------------------------ use in a job
    def link(self, owner: str, sha: str, kind: str, field: str, folder: Path) -> str:
        """Link `owner`'s asset into `folder` (hard links; copies across file systems) and
        return its path relative to `folder`. SpecError for an unknown asset or a wrong kind."""
        row = self.store.asset(owner, sha)
        if row is None:
            raise SpecError(field, f"unknown asset sha256:{sha}; upload it to /v1/assets first")
        if row["kind"] != kind:
            raise SpecError(field, f"asset sha256:{sha} is a {row['kind']} file, not a {kind} file")
        if row["entry"]:  # a zip: its unpacked files, under a folder of its own
            src = self.unpacked(sha)
            for p in src.rglob("*"):
                if p.is_file():
                    _link(p, folder / sha / p.relative_to(src))
            return f"{sha}/{row['entry']}"
        name = f"{sha}.{row['ext']}"
        _link(self.path(sha, row["ext"]), folder / name)
        return name


def _link(src: Path, dst: Path) -> None:
    if dst.exists():
        return
    dst.parent.mkdir(parents=True, exist_ok=True)
    try:
        os.link(src, dst)
    except FileExistsError:
        pass
    except OSError:  # another file system: a copy, written atomically
        with atomic.replacing(dst) as tmp:
            shutil.copyfile(src, tmp)
