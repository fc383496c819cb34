"""io.references: the one rule for the files a mesh names, at the loader. Anywhere (the CLI)
reads what the user's files name, wherever it is; confined (the service) reads only inside
the asset's folder, refuses the rest by name before opening anything, and cannot be
silenced by trimesh's loaders swallowing their resolver's errors."""

from __future__ import annotations

import os

import pytest

from tests.support import meshfiles
from tsuya.errors import MeshError
from tsuya.io.meshes import load_mesh
from tsuya.io.references import OUTSIDE, References


@pytest.fixture
def outside(tmp_path):
    p = tmp_path / "outside" / "tex.png"
    p.parent.mkdir()
    p.write_bytes(meshfiles.png_bytes((0, 0, 255, 255)))
    return p


@pytest.fixture
def asset(tmp_path):
    d = tmp_path / "asset"
    d.mkdir()
    return d


def _load(path, root=None):
    return load_mesh(path, refs=References(path, root=root, label=path.name, lone=True))


@pytest.mark.parametrize(
    "name, data",
    [
        ("img.gltf", lambda ref: meshfiles.gltf_triangle(image_uri=ref)),
        ("buf.gltf", lambda ref: meshfiles.gltf_triangle(buffer_uri=ref)),
        ("mat.obj", lambda ref: meshfiles.obj_with_mtllib(ref)),
        ("tex.ply", lambda ref: meshfiles.ply_with_texture(ref)),
    ],
)
def test_confined_refuses_every_loaders_outside_reference(asset, outside, name, data):
    ref = str(outside if not name.endswith(".obj") else outside.with_suffix(".mtl"))
    outside.with_suffix(".mtl").write_bytes(meshfiles.mtl_with_map(str(outside)))
    p = asset / name
    p.write_bytes(data(ref))
    with pytest.raises(MeshError) as e:
        _load(p, root=asset)
    assert e.value.reason == f"{name} references {ref!r}, {OUTSIDE}"


def test_the_refusal_does_not_look_outside(asset, tmp_path, monkeypatch):
    """Absolute, `..`, URLs, drive letters and percent-escaped `..` are refused from the name
    alone: nothing outside the folder is stat'ed or opened."""
    seen = []
    real_stat = os.stat

    def stat(path, *a, **kw):
        seen.append(str(path))
        return real_stat(path, *a, **kw)

    refs = References(asset / "m.gltf", root=asset)
    monkeypatch.setattr(os, "stat", stat)
    for ref in ("/etc/shadow", "../outside/tex.png", "file:///etc/x", "C:/x.png", "%2e%2e/x.png"):
        with pytest.raises(MeshError, match="outside the asset's own folder"):
            refs.read(ref)
    assert not [s for s in seen if not s.startswith(str(asset))], seen


def test_a_link_inside_that_leads_out_is_refused(asset, outside):
    (asset / "t.png").symlink_to(outside)
    p = asset / "m.gltf"
    p.write_bytes(meshfiles.gltf_triangle(image_uri="t.png"))
    with pytest.raises(MeshError, match=OUTSIDE):
        _load(p, root=asset)


def test_inside_references_and_data_uris_load(asset):
    png = meshfiles.png_bytes((0, 255, 0, 255))
    (asset / "sub").mkdir()
    (asset / "sub" / "t x.png").write_bytes(png)
    p = asset / "m.gltf"
    p.write_bytes(meshfiles.gltf_triangle(image_uri="sub/t%20x.png"))
    assert _load(p, root=asset).textures  # the texture was read
    p.write_bytes(meshfiles.gltf_triangle(image_uri=meshfiles.data_uri(png, "image/png")))
    assert _load(p, root=asset).textures
    p.write_bytes(meshfiles.gltf_triangle(image_uri="missing.png"))
    with pytest.raises(MeshError, match="which the upload does not hold"):
        _load(p, root=asset)


def test_anywhere_reads_the_users_files_wherever_they_are(asset, outside):
    p = asset / "m.gltf"
    p.write_bytes(meshfiles.gltf_triangle(image_uri=str(outside)))
    assert load_mesh(p).textures  # the CLI's rule: an absolute path is the user's own file
    obj = asset / "m.obj"
    obj.write_bytes(meshfiles.obj_with_mtllib("gone.mtl"))
    assert len(load_mesh(obj).faces) == 1  # a missing material file is skipped, as before
