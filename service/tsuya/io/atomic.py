"""Atomic file writes, the one writer every output goes through.

A write goes to a hidden temporary file in the target's folder
(``.NAME.<pid>.<random>.tmp.<ext>``, keeping the extension so a writer that picks its
format by it still can), is fsynced, then renamed over the target, and the folder is
fsynced so the rename survives a crash. A reader sees the old file or the new one, never
half of one; on any failure the temporary file is removed and the target is untouched.

The temporary file is created like any other (``open`` with mode 0o666), so the
process's umask gives it its normal mode: 0644 under the usual umask 022, readable by
the host user, a web server or a farm reader of a bind mount. (``tempfile.mkstemp``
would make it 0600.)
"""

from __future__ import annotations

import errno
import os
import re
import secrets
import shutil
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

_TEMP = re.compile(r"^\..+\.[0-9]+\.[0-9a-f]{8}\.tmp(\.[^.]*)?$")


def temp_path(target: Path) -> Path:
    """A fresh hidden name beside `target`, with the same extension. Every temporary file
    and folder the service writes is named so (the sweeper finds them by `is_temporary`)."""
    return target.with_name(
        f".{target.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp{target.suffix}"
    )


def is_temporary(name: str) -> bool:
    """Whether `name` is one `temp_path` makes (a write a kill may have interrupted)."""
    return bool(_TEMP.match(name))


def _fsync(path: Path, flags: int = os.O_RDONLY) -> None:
    fd = os.open(path, flags)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


@contextmanager
def replacing(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path to write `path`'s new content to; on leaving the block
    without an error it is fsynced and renamed over `path`, else removed."""
    target = Path(path)
    tmp = temp_path(target)
    try:
        yield tmp
        _fsync(tmp)
        os.replace(tmp, target)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise
    try:  # make the rename durable; not fatal where a folder cannot be fsynced
        _fsync(target.parent)
    except OSError:
        pass


def move(src: str | Path, dst: str | Path) -> None:
    """Move `src` to `dst` atomically: a rename on one file system, else a copy to a
    temporary file beside `dst`, fsynced and renamed over it, and `src` removed."""
    try:
        os.replace(src, dst)
        return
    except OSError as e:
        if e.errno != errno.EXDEV:
            raise
    with replacing(dst) as tmp, open(tmp, "wb") as out, open(src, "rb") as inp:
        shutil.copyfileobj(inp, out, 1 << 20)
    os.unlink(src)


def write_bytes(path: str | Path, data: bytes) -> None:
    """Write `data` to `path` atomically, with the umask's normal mode."""
    with replacing(path) as tmp:
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)


def write_text(path: str | Path, text: str) -> None:
    """Write UTF-8 `text` to `path` atomically, with the umask's normal mode."""
    write_bytes(path, text.encode("utf-8"))
