"""The files a mesh names: glTF buffers and images, OBJ material libraries and their maps,
PLY texture files, whatever trimesh's loaders ask their resolver for. Every loader reads
them through one `References` (ours directly, trimesh's through `References.resolver`), so
one rule holds for all of them.

Anywhere (`root=None`, the CLI and Python: a user's own files): a reference is a path
relative to the mesh's folder, or absolute, and may lead anywhere on this machine; a
missing material file is skipped as trimesh skips it.

Confined (`root`: an uploaded asset's own folder, the service): a reference must be a
`data:` URI or a relative path that stays inside `root`. One that does not (absolute, `..`
past the root, a URL or a drive letter, a link inside that leads out) is refused before
anything outside is opened, with the same message whether or not the file exists; one
inside `root` that is not there is refused as missing. trimesh's OBJ and glTF material
parsers swallow their resolver's errors, so the first refusal is also kept in `error`, and
the loader raises it once trimesh is done (`check`).
"""

from __future__ import annotations

import base64
import binascii
import posixpath
import re
from pathlib import Path
from urllib.parse import unquote, unquote_to_bytes

from ..errors import MeshError

OUTSIDE = "outside the asset's own folder"
MISSING = "which the upload does not hold"
_SCHEME = re.compile(r"^[A-Za-z][A-Za-z0-9+.-]*:")  # file:, http:, C: ...


class References:
    """How the files a mesh names are found and read.

    mesh: the mesh file (relative references start at its folder); root: None (anywhere)
    or the folder they must stay in; field: the input errors name; label: the upload as
    messages show it (a zip's name, or a lone file's own name); lone: the upload is this one
    file (messages name it, not its stored name); hint: added to a missing file's message.
    `uri`: references are URIs (glTF: percent-escapes are undone), else plain paths (OBJ,
    PLY)."""

    def __init__(
        self,
        mesh: Path,
        *,
        root: Path | None = None,
        field: str = "mesh.path",
        label: str | None = None,
        lone: bool = False,
        hint: str = "",
    ):
        self.mesh = Path(mesh)
        self.folder = self.mesh.parent
        self.root = None if root is None else Path(root).resolve()
        self.field, self.label, self.lone, self.hint = field, label, lone, hint
        self.uri = self.mesh.suffix.lower() in (".gltf", ".glb", ".vrm", ".vrma")
        self.error: MeshError | None = None
        self._by: str | None = None  # the material library being read (its maps name it)
        if self.root is not None:
            self._base = posixpath.normpath(self.folder.resolve().relative_to(self.root).as_posix())

    def _name(self, by: str | None) -> str:
        if by is not None:
            return by
        if self.lone and self.label:
            return self.label
        if self.root is not None:
            return posixpath.normpath(posixpath.join(self._base, self.mesh.name))
        return self.mesh.name

    def refuse(self, ref: str, why: str, by: str | None = None) -> MeshError:
        """The error for `ref` (kept as `error` if it is the first)."""
        msg = f"{self._name(by)} references {ref!r}, {why}"
        if self.label and not self.lone:
            msg = f"{self.label}: {msg}"
        e = MeshError(self.field, msg)
        if self.error is None:
            self.error = e
        return e

    def check(self) -> None:
        """Raise the first refusal, if a loader swallowed it."""
        if self.error is not None:
            raise self.error

    # ------------------------------------------------------------ resolving
    def path(self, ref: str, by: str | None = None) -> Path:
        """The file `ref` names. Confined: MeshError unless it is a file inside `root`,
        decided from the name alone for anything outside."""
        raw = (unquote(ref) if self.uri else ref).replace("\\", "/").strip()
        if self.root is None:
            for cand in (raw, raw.lstrip("/"), posixpath.basename(raw)):  # trimesh's order
                p = self.folder / cand
                if cand and p.is_file():
                    return p
            return self.folder / raw
        if not raw or "\0" in raw or raw.startswith("/") or _SCHEME.match(raw):
            raise self.refuse(ref, OUTSIDE, by)
        rel = posixpath.normpath(posixpath.join(self._base, raw))
        if rel == ".." or rel.startswith("../"):
            raise self.refuse(ref, OUTSIDE, by)
        try:
            real = (self.root / rel).resolve()
        except (OSError, RuntimeError):
            raise self.refuse(ref, OUTSIDE, by) from None
        if real != self.root and self.root not in real.parents:
            raise self.refuse(ref, OUTSIDE, by)
        if not real.is_file():
            raise self.refuse(ref, MISSING + self.hint, by)
        return real

    def read(self, ref: str, by: str | None = None) -> bytes:
        """The bytes `ref` names: a `data:` URI's, or a file's (see `path`)."""
        if ref.startswith("data:"):
            return self._data(ref, by)
        p = self.path(ref, by)
        try:
            return p.read_bytes()
        except OSError as e:
            raise self.refuse(ref, f"which cannot be read ({e.strerror})", by) from None

    def _data(self, ref: str, by: str | None) -> bytes:
        head, sep, body = ref.partition(",")
        try:
            if not sep:
                raise ValueError
            if head.endswith(";base64"):
                return base64.b64decode(body)
            return unquote_to_bytes(body)
        except (binascii.Error, ValueError):
            raise MeshError(self.field, f"{self._name(by)} has a broken data URI") from None

    # ------------------------------------------------------------ trimesh
    def resolver(self):
        """A trimesh resolver that reads through these references."""
        import trimesh

        refs = self

        class _Resolver(trimesh.resolvers.Resolver):
            def __init__(self):
                pass

            def get(self, name: str) -> bytes:
                by = refs._by if refs._by and not name.lower().endswith(".mtl") else None
                if refs.root is None and not name.startswith("data:"):
                    p = refs.path(name, by)
                    if not p.is_file():
                        raise FileNotFoundError(name)  # trimesh skips it, as it always did
                data = refs.read(name, by)
                if name.lower().endswith(".mtl"):
                    refs._by = _rel(refs, name)
                return data

            def write(self, name, data):
                raise MeshError(refs.field, "a mesh loader tried to write a file")

            def namespaced(self, namespace):
                return self

            def keys(self):
                return []

        return _Resolver()


def _rel(refs: References, name: str) -> str:
    """A material library's name as messages show it (relative to the root)."""
    raw = name.replace("\\", "/").strip()
    if refs.root is None:
        return posixpath.basename(raw)
    return posixpath.normpath(posixpath.join(refs._base, raw))
