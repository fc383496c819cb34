"""Checks of uploaded files, before anything is stored: the kind of a file from its name,
a bounded copy, the format check by the renderer's own loaders, and zip archives of
multi-file meshes (an OBJ with its MTL and textures, a .gltf with its .bin and images).

An upload is checked in a folder of its own, its asset's folder (a zip unpacked there, a
lone file alone there), and a mesh's references (mtllib, map_Kd, a PLY's texture file, a
glTF buffer or image uri) are confined to it (`references.References`): one that leads
outside is refused before anything outside is read, one the upload lacks as missing.

A zip is refused, with the entry named, when an entry would land outside the folder it is
unpacked into (absolute names, `..`, links: "zip-slip"), when a name is both a file and a
folder of another entry, when it would unpack to more than `max_unpacked_bytes` or holds
more than `max_zip_entries` entries (declared sizes are not trusted: bytes are counted as
they are unpacked), when an entry is damaged or its header lies, and when it holds no mesh
or several. Error messages name the file as the user uploaded it, never a server path.
"""

from __future__ import annotations

import hashlib
import re
import stat
import zipfile
import zlib
from pathlib import Path, PurePosixPath

from ..errors import ImageError, MeshError, SpecError, TooLarge, TsuyaError, Unsupported
from ..spec import load_keys
from .atomic import is_temporary
from .images import read_image
from .meshes import load_mesh
from .references import References
from .vrma import read_vrma

LONE_HINT = " (upload a mesh with the files it names as one zip)"

MESH_EXT = ("obj", "ply", "stl", "off", "gltf", "glb", "vrm")
ARCHIVE_EXT = ("zip",)
IMAGE_EXT = ("png", "jpg", "jpeg", "exr", "tif", "tiff", "webp", "hdr", "tga", "bmp")
KEYS_EXT = ("json",)
ANIMATION_EXT = ("vrma",)
CONTROL = re.compile(r"[\x00-\x1f\x7f]")


def asset_kind(filename: str | None, field: str = "file") -> tuple[str, str]:
    """(kind, ext) of an upload from its file name: kind is mesh, image, keys or animation."""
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
    if ext in ANIMATION_EXT:
        return "animation", ext
    shown = f".{ext}" if ext else "no extension"
    raise Unsupported(
        field,
        f"unsupported format ({shown}) for {name!r}; meshes: "
        f"{', '.join(MESH_EXT)}, or a zip of a mesh and its files; images: "
        f"{', '.join(IMAGE_EXT)}; key files: json; animations: vrma",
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
    path: Path,
    kind: str,
    settings,
    field: str,
    filename: str,
    folder: Path | None = None,
    zipped: bool = False,
) -> None:
    """The format check, by the loaders the renderer itself uses; the error names `field`
    and the file as uploaded. `folder`: the asset's own folder, which a mesh's references
    may not leave: the zip's (`zipped`: `path` is its mesh, `filename` the zip's name) or
    the lone file's (it alone in there)."""
    lone = folder is not None and not zipped
    refs = References(
        path, root=folder, field=field, label=filename, lone=lone, hint=LONE_HINT if lone else ""
    )
    try:
        if kind == "mesh":
            load_mesh(path, field=field, max_triangles=settings.max_triangles, refs=refs)
        elif kind == "image":
            read_image(path, field=field, max_pixels=settings.max_image_pixels)
        elif kind == "animation":
            read_vrma(path, 0.0, field, refs)
        else:
            load_keys(path, field)
    except TsuyaError as e:
        e = _scrub(e, folder if folder is not None else path.parent, filename)
        if zipped:  # names relative to the zip's folder, as the user made it
            raise e from None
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
    if any(is_temporary(part) for part in name.split("/")):
        raise MeshError(
            field, f"{shown}: entry {name!r} has a name kept for the service's temporary files"
        )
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
    except (zipfile.BadZipFile, OSError, ValueError, NotImplementedError, EOFError):
        raise MeshError(field, f"{shown} is not a readable zip file") from None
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
        for p in entries:
            for parent in p.parents:
                if parent in entries:
                    raise MeshError(
                        field,
                        f"{shown}: entry {str(parent)!r} is a file and also a folder of {str(p)!r}",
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
            try:
                with z.open(info) as src, open(out, "wb") as fh:
                    while True:
                        block = src.read(1 << 20)
                        if not block:
                            break
                        total += len(block)
                        if total > limit:  # the declared sizes lied: a zip bomb
                            raise TooLarge(
                                field,
                                f"{shown}: entry {str(p)!r} unpacks past the limit of "
                                f"{limit} bytes",
                            )
                        fh.write(block)
            except (zipfile.BadZipFile, zlib.error, EOFError, NotImplementedError, ValueError):
                raise MeshError(
                    field,
                    f"{shown}: entry {str(p)!r} is damaged, or its header does not match its data",
                ) from None
    return meshes[0]
