"""Checks of uploaded files, before anything is stored: the kind of a file from its name,
a bounded copy, the format check by the renderer's own loaders, and zip archives of
multi-file meshes (an OBJ with its MTL and textures, a .gltf with its .bin and images).

A zip is refused, with the entry named, when an entry would land outside the folder it is
unpacked into (absolute names, `..`, links: "zip-slip"), when it would unpack to more than
`max_unpacked_bytes` or holds more than `max_zip_entries` entries (declared sizes are not
trusted: bytes are counted as they are unpacked), when it holds no mesh or several, and
when the mesh references a file (mtllib, map_Kd, a buffer or image uri) the zip lacks.
Error messages name the file as the user uploaded it, never a server path.
"""

from __future__ import annotations

import hashlib
import json
import re
import stat
import zipfile
from pathlib import Path, PurePosixPath
from urllib.parse import unquote

from ..errors import ImageError, MeshError, SpecError, TooLarge, TsuyaError, Unsupported
from ..spec import load_keys
from .images import read_image
from .meshes import load_mesh

MESH_EXT = ("obj", "ply", "stl", "off", "gltf", "glb", "vrm")
ARCHIVE_EXT = ("zip",)
IMAGE_EXT = ("png", "jpg", "jpeg", "exr", "tif", "tiff", "webp", "hdr", "tga", "bmp")
KEYS_EXT = ("json",)
CONTROL = re.compile(r"[\x00-\x1f\x7f]")


def asset_kind(filename: str | None, field: str = "file") -> tuple[str, str]:
    """(kind, ext) of an upload from its file name: kind is mesh, image or keys."""
    name = filename or ""
    if CONTROL.search(name):
        raise SpecError(field, "the file name contains a control character")
    ext = Path(name).suffix.lower().lstrip(".")
    if ext in MESH_EXT or ext in ARCHIVE_EXT:
        return "mesh", ext
    if ext in IMAGE_EXT:
        return "image", ext
    if ext in KEYS_EXT:
        return "keys", ext
    shown = f".{ext}" if ext else "no extension"
    raise Unsupported(
        field,
        f"unsupported format ({shown}) for {name!r}; meshes: "
        f"{', '.join(MESH_EXT)}, or a zip of a mesh and its files; images: "
        f"{', '.join(IMAGE_EXT)}; key files: json",
    )


def copy_limited(src, dst: Path, limit: int, field: str) -> tuple[str, int]:
    """Copy a binary stream to `dst`, hashing it: (sha256 hex, bytes). TooLarge past `limit`."""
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


def _scrub(e: TsuyaError, folder: Path, shown: str) -> TsuyaError:
    """The error with server paths under `folder` replaced by what the user uploaded."""
    reason = e.reason
    for p in sorted({str(folder.resolve()), str(folder)}, key=len, reverse=True):
        reason = reason.replace(p + "/", "").replace(p, shown)
    return type(e)(e.field, reason)


def check_file(
    path: Path, kind: str, settings, field: str, filename: str, root: Path | None = None
) -> None:
    """The format check, by the loaders the renderer itself uses; the error names `field`
    and the file as uploaded (`root`: the folder a zip was unpacked into)."""
    try:
        if kind == "mesh":
            load_mesh(path, field=field, max_triangles=settings.max_triangles)
        elif kind == "image":
            read_image(path, field=field, max_pixels=settings.max_image_pixels)
        else:
            load_keys(path, field)
    except TsuyaError as e:
        if root is not None:
            raise _scrub(e, root, filename) from None
        e = _scrub(e, path.parent, filename)
        raise type(e)(e.field, e.reason.replace(path.name, filename)) from None


def empty_error(kind: str, field: str, filename: str | None) -> TsuyaError:
    cls = MeshError if kind == "mesh" else ImageError if kind == "image" else SpecError
    return cls(field, f"{filename!r} is empty")


# ================================================================ zip archives


def _entry_name(info: zipfile.ZipInfo, shown: str, field: str) -> PurePosixPath | None:
    """The entry's relative path, or None for a folder; MeshError for one that escapes."""
    name = info.filename
    mode = info.external_attr >> 16
    bad = (
        CONTROL.search(name)
        or "\\" in name
        or name.startswith("/")
        or re.match(r"^[A-Za-z]:", name)
        or any(p == ".." for p in name.split("/"))
    )
    if bad:
        raise MeshError(field, f"{shown}: entry {name!r} would unpack outside the archive's folder")
    if stat.S_ISLNK(mode):
        raise MeshError(field, f"{shown}: entry {name!r} is a symbolic link; links are not taken")
    if info.flag_bits & 0x1:
        raise MeshError(field, f"{shown}: entry {name!r} is encrypted")
    if name.endswith("/"):
        return None
    p = PurePosixPath(name)
    if "__MACOSX" in p.parts or p.name.startswith("._"):  # macOS Finder's metadata
        return None
    return p


def unpack_zip(path: Path, dest: Path, settings, field: str, shown: str) -> str:
    """Check and unpack the zip at `path` into `dest` (created); returns the mesh entry's
    relative path. Every refusal names the entry."""
    try:
        z = zipfile.ZipFile(path)
    except (zipfile.BadZipFile, OSError) as e:
        raise MeshError(field, f"{shown} is not a readable zip file ({e})") from None
    with z:
        infos = z.infolist()
        if len(infos) > settings.max_zip_entries:
            raise MeshError(
                field,
                f"{shown} holds {len(infos)} entries, over the limit of {settings.max_zip_entries}",
            )
        entries: dict[PurePosixPath, zipfile.ZipInfo] = {}
        for info in infos:
            p = _entry_name(info, shown, field)
            if p is not None:
                if p in entries:
                    raise MeshError(field, f"{shown}: entry {str(p)!r} is given twice")
                entries[p] = info
        declared = sum(i.file_size for i in entries.values())
        limit = settings.max_unpacked_bytes
        if declared > limit:
            raise TooLarge(
                field, f"{shown} unpacks to {declared} bytes, over the limit of {limit} bytes"
            )
        meshes = sorted(str(p) for p in entries if p.suffix.lower().lstrip(".") in MESH_EXT)
        if not meshes:
            raise MeshError(field, f"{shown} holds no mesh file ({', '.join(MESH_EXT)})")
        if len(meshes) > 1:
            raise MeshError(
                field, f"{shown} holds several mesh files ({', '.join(meshes)}); give it one"
            )
        dest.mkdir(parents=True, exist_ok=True)
        total = 0
        for p, info in entries.items():
            out = dest.joinpath(*p.parts)
            out.parent.mkdir(parents=True, exist_ok=True)
            with z.open(info) as src, open(out, "wb") as fh:
                while True:
                    block = src.read(1 << 20)
                    if not block:
                        break
                    total += len(block)
                    if total > limit:  # the declared sizes lied: a zip bomb
                        raise TooLarge(
                            field,
                            f"{shown}: entry {str(p)!r} unpacks past the limit of {limit} bytes",
                        )
                    fh.write(block)
    mesh = meshes[0]
    check_references(dest, mesh, field, shown)
    return mesh


def _obj_refs(folder: Path, rel: str) -> list[tuple[str, str]]:
    """(referenced file, by which file) for an OBJ: its MTL libraries and their maps."""
    out = []
    base = PurePosixPath(rel).parent
    for line in (folder / rel).read_text(errors="replace").splitlines():
        s = line.strip()
        if s.startswith("mtllib "):
            for name in s[7:].split():
                out.append((str(base / name), rel))
    for mtl, _ in list(out):
        p = folder / mtl
        if not p.is_file():
            continue
        mbase = PurePosixPath(mtl).parent
        for line in p.read_text(errors="replace").splitlines():
            s = line.strip().split()
            if (
                s
                and (
                    s[0].lower().startswith("map_")
                    or s[0].lower() in ("bump", "disp", "decal", "norm", "refl")
                )
                and len(s) > 1
            ):
                out.append((str(mbase / s[-1].replace("\\", "/")), mtl))
    return out


def _gltf_refs(folder: Path, rel: str) -> list[tuple[str, str]]:
    try:
        data = json.loads((folder / rel).read_text())
    except ValueError:
        return []  # the loader names the problem
    base = PurePosixPath(rel).parent
    out = []
    for key in ("buffers", "images"):
        for item in data.get(key) or []:
            uri = item.get("uri") if isinstance(item, dict) else None
            if isinstance(uri, str) and not uri.startswith("data:"):
                out.append((str(base / unquote(uri)), rel))
    return out


def check_references(folder: Path, mesh: str, field: str, shown: str) -> None:
    """MeshError naming the first file the mesh references that is not in `folder`, or
    that would resolve outside it."""
    ext = PurePosixPath(mesh).suffix.lower()
    refs = (
        _obj_refs(folder, mesh)
        if ext == ".obj"
        else _gltf_refs(folder, mesh)
        if ext == ".gltf"
        else []
    )
    root = folder.resolve()
    for ref, by in refs:
        p = (folder / ref).resolve()
        if root not in p.parents and p != root:
            raise MeshError(field, f"{shown}: {by} references {ref!r}, outside the archive")
        if not p.is_file():
            raise MeshError(
                field, f"{shown}: {by} references {ref!r}, which the upload does not hold"
            )
