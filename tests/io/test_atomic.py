"""io.atomic, the one writer: outputs keep the umask's normal mode (0644 under umask 022,
not mkstemp's 0600), nothing is left behind on failure, the old file survives."""

from __future__ import annotations

import json
import os
import stat

import numpy as np
import pytest

from tsuya.io import atomic, manifest
from tsuya.io.images import write_exr, write_png


@pytest.fixture(params=[0o022, 0o027, 0o002])
def umask(request):
    old = os.umask(request.param)
    yield request.param
    os.umask(old)


def mode(p) -> int:
    return stat.S_IMODE(os.stat(p).st_mode)


def test_every_writer_keeps_the_umask_mode(tmp_path, umask):
    want = 0o666 & ~umask
    atomic.write_bytes(tmp_path / "blob.bin", b"x")
    atomic.write_text(tmp_path / "note.txt", "ok")
    manifest.write(tmp_path, {"frames": []})
    write_png(tmp_path / "f.png", np.zeros((2, 2, 4), np.uint8))
    write_exr(tmp_path / "f.exr", np.zeros((2, 2, 3), np.float32), list("RGB"), ["half"] * 3)
    got = {p.name: mode(p) for p in tmp_path.iterdir()}
    assert got == dict.fromkeys(
        ["blob.bin", "note.txt", "manifest.json", "f.png", "f.exr"], want
    ), {k: oct(v) for k, v in got.items()}
    if umask == 0o022:
        assert want == 0o644


def test_rewrite_replaces_content_and_mode_follows_the_umask(tmp_path):
    p = tmp_path / "manifest.json"
    p.write_text("old")
    os.chmod(p, 0o600)  # an old file made by mkstemp
    old = os.umask(0o022)
    try:
        manifest.write(tmp_path, {"frames": [1]})
    finally:
        os.umask(old)
    assert json.loads(p.read_text()) == {"frames": [1]} and mode(p) == 0o644


def test_failure_leaves_the_old_file_and_no_temporary(tmp_path):
    p = tmp_path / "a.txt"
    p.write_text("old")
    with pytest.raises(RuntimeError), atomic.replacing(p) as tmp:
        tmp.write_text("half")
        raise RuntimeError("simulated")
    assert os.listdir(tmp_path) == ["a.txt"] and p.read_text() == "old"
    with pytest.raises(FileNotFoundError):
        atomic.write_bytes(tmp_path / "no" / "such" / "folder.bin", b"x")
    assert os.listdir(tmp_path) == ["a.txt"]


def test_temporary_name_is_hidden_beside_the_target_with_its_extension(tmp_path):
    seen = []
    with atomic.replacing(tmp_path / "shot.0001.exr") as tmp:
        seen.append(tmp)
        tmp.write_bytes(b"x")
    (tmp,) = seen
    assert tmp.parent == tmp_path
    assert tmp.name.startswith(".shot.0001.exr.") and tmp.suffix == ".exr"
    assert os.listdir(tmp_path) == ["shot.0001.exr"]
