"""Hypothesis strategies of hostile uploads: key files, glTF documents, OBJ and PLY meshes
and zips of them, each as (file name, bytes). They reach the loaders (an extension the
service takes, contents close to valid) and push on what the service must refuse cleanly:
deep nesting, references that leave the upload, name clashes, lying headers, bytes that
are not what their name says."""

from __future__ import annotations

import io
import json
import warnings
import zipfile

from hypothesis import strategies as st

from tests.support import meshfiles

JSON_LEAVES = (
    st.none()
    | st.booleans()
    | st.integers(-(2**40), 2**40)
    | st.floats(allow_nan=False, allow_infinity=False)
    | st.text(max_size=8)
)
JSON = st.recursive(
    JSON_LEAVES,
    lambda c: st.lists(c, max_size=4) | st.dictionaries(st.text(max_size=6), c, max_size=4),
    max_leaves=16,
)
DEEP = st.integers(30, 20_000).map(lambda n: b"[" * n + b"]" * n)
# what a mesh may name: data URIs, its own files, and everything that leaves the upload
URIS = st.one_of(
    st.just(meshfiles.data_uri(meshfiles.png_bytes(), "image/png")),
    st.sampled_from(
        [
            "t.png",
            "m.bin",
            "sub/t%20x.png",
            "/etc/passwd",
            "/etc/shadow",
            "../../assets/x.png",
            "..\\..\\x.png",
            "file:///etc/hostname",
            "http://127.0.0.1:1/x",
            "C:\\Users\\x.png",
            "data:broken",
            "",
            "%00",
        ]
    ),
    st.text(max_size=16),
)
ENTRY_NAMES = st.sampled_from(
    ["a", "a/m.obj", "m.obj", "m.mtl", "t.png", "m.gltf", "m.bin", "sub/t x.png", "a/", "x/../y",
     "/abs.obj", "__MACOSX/._m.obj", ".m.obj.12.abcdef12.tmp.obj", "m.ply", "M.OBJ"]
)  # fmt: skip


def _key_file(obj) -> bytes:
    return json.dumps(obj).encode()


KEY_FILES = st.one_of(
    JSON.map(_key_file),
    DEEP,
    st.builds(
        lambda keys, interp: _key_file(
            {"version": 1, "interpolation": interp, "keys": keys, "v_range": [0, 1]}
        ),
        st.lists(
            st.fixed_dictionaries(
                {
                    "view": st.fixed_dictionaries(
                        {"rx": st.floats(-90, 90), "ry": st.floats(-180, 180)}
                    ),
                    "light": st.fixed_dictionaries(
                        {"rx": st.floats(-90, 90), "ry": st.floats(-180, 180)}
                    ),
                    "u": st.floats(-2, 2),
                    "v": st.floats(-2, 2),
                }
            ),
            max_size=5,
        ),
        st.sampled_from(["smooth", "linear", "nearest", "bogus"]),
    ),
    st.binary(max_size=64),
)


def _gltf_mutant(doc: dict, path: list, value) -> bytes:
    """The glTF triangle with one value replaced (a path of keys and indices into it)."""
    d = doc
    for k in path[:-1]:
        d = d[k]
    d[path[-1]] = value
    return json.dumps(doc).encode()


GLTF_PATHS = [
    ["buffers", 0, "uri"],
    ["buffers", 0, "byteLength"],
    ["bufferViews", 0, "byteOffset"],
    ["accessors", 0, "count"],
    ["accessors", 2, "componentType"],
    ["meshes", 0, "primitives", 0, "indices"],
    ["nodes", 0, "mesh"],
    ["asset", "version"],
]
GLTFS = st.one_of(
    st.builds(lambda b, i: meshfiles.gltf_triangle(buffer_uri=b or None, image_uri=i), URIS, URIS),
    st.builds(
        lambda p, v: _gltf_mutant(json.loads(meshfiles.gltf_triangle(image_uri="t.png")), p, v),
        st.sampled_from(GLTF_PATHS),
        JSON,
    ),
    JSON.map(_key_file),
    DEEP,
)
OBJS = st.one_of(
    st.builds(meshfiles.obj_with_mtllib, URIS),
    st.binary(max_size=64).map(lambda b: b"v 0 0 0\nf 1 1 1\n" + b),
)
PLYS = st.builds(meshfiles.ply_with_texture, URIS)


def _zip(entries: list[tuple[str, bytes]], damage: int | None) -> bytes:
    buf = io.BytesIO()
    with warnings.catch_warnings():  # a name given twice is one of the cases
        warnings.simplefilter("ignore", UserWarning)
        with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as z:
            for name, data in entries:
                z.writestr(zipfile.ZipInfo(name), data)
    out = bytearray(buf.getvalue())
    if damage is not None and out:
        out[damage % len(out)] ^= 0xFF  # one byte flipped: a header, a length or the data
    return bytes(out)


ZIPS = st.one_of(
    st.builds(
        _zip,
        st.lists(
            st.tuples(
                ENTRY_NAMES,
                st.one_of(
                    GLTFS,
                    OBJS,
                    PLYS,
                    st.just(meshfiles.png_bytes()),
                    st.builds(lambda t: meshfiles.mtl_with_map(t), URIS),
                    st.binary(max_size=32),
                ),
            ),
            max_size=5,
        ),
        st.none() | st.integers(0, 10_000),
    ),
    st.integers(8, 2_000_000).map(lambda n: meshfiles.lying_zip(size=n)),
)

UPLOADS = st.one_of(
    KEY_FILES.map(lambda b: ("keys.json", b)),
    GLTFS.map(lambda b: ("mesh.gltf", b)),
    OBJS.map(lambda b: ("mesh.obj", b)),
    PLYS.map(lambda b: ("mesh.ply", b)),
    ZIPS.map(lambda b: ("mesh.zip", b)),
    st.tuples(
        st.sampled_from(["x.png", "x.glb", "x.vrm", "x.ply", "x.stl", "x", "x.exe"]),
        st.binary(max_size=128),
    ),
)
