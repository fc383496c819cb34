"""manifest.json: what a run made, merged with what earlier runs of the same job made.

Chunks of one job may render at once into one folder (a farm), or one after another
(`--frames`), or on different machines whose chunk manifests the service joins. Frame
records are keyed by frame number; a later record of a frame replaces an earlier one.
Each record carries the fingerprint of the renderer that made it, and `fingerprints`
lists them all (one entry when the whole sequence came from one renderer).
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
from collections.abc import Iterable
from pathlib import Path

from .atomic import write_bytes

NAME = "manifest.json"


def merge_frames(*runs: Iterable[dict]) -> list[dict]:
    """Frame records of several runs, one per frame number (the last run's wins), sorted."""
    by_frame = {r["frame"]: r for run in runs for r in run}
    return [by_frame[k] for k in sorted(by_frame)]


def fingerprints(manifest: dict) -> list[str]:
    """Every renderer fingerprint among the manifest's frames (its own when none has one)."""
    return sorted(
        {r["fingerprint"] for r in manifest["frames"] if r.get("fingerprint")}
        or {manifest["fingerprint"]}
    )


def merge(old: dict | None, new: dict) -> dict:
    """`new`, keeping the frames of `old` that it did not redo when both are of the same
    job. `new`'s frame records must carry their `fingerprint`."""
    if old is not None and old.get("job") == new["job"]:
        kept = [
            dict(r, fingerprint=r.get("fingerprint", old.get("fingerprint")))
            for r in old.get("frames", [])
        ]
        new = dict(new, frames=merge_frames(kept, new["frames"]))
    return dict(new, fingerprints=fingerprints(new))


def read(folder: Path) -> dict | None:
    """The folder's manifest, or None where there is none (or it is not JSON)."""
    try:
        return json.loads((Path(folder) / NAME).read_text())
    except (FileNotFoundError, ValueError):
        return None


def write(folder: Path, manifest: dict) -> None:
    """Write the folder's manifest atomically."""
    write_bytes(Path(folder) / NAME, json.dumps(manifest, indent=1).encode())


@contextlib.contextmanager
def folder_lock(folder: Path):
    """An exclusive flock on the output folder itself (no lock file is left behind)."""
    fd = os.open(folder, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)  # closing releases the lock


def update(folder: Path, new: dict, last_run: dict) -> dict:
    """Read-merge-write the folder's manifest under an exclusive lock on the folder, so
    no chunk rendering into it at the same time loses another's frames. Returns it."""
    with folder_lock(folder):
        manifest = merge(read(folder), new)
        manifest["last_run"] = last_run
        write(folder, manifest)
    return manifest
