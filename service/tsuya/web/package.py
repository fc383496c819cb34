"""The whole scene saved: a zip that `tsuya render` takes as it is.

    NAME/job.json            the job: camera, light, sequence, pose, every layer (keys inline)
    NAME/keys/LAYER.json     each layer's key file (for `tsuya keys`, other jobs)
    NAME/assets/...          the mesh and the images the layers use, under their own names
                             (as uploaded; a stock texture's own)

The job is written by `jobspec.scene_spec` (the code every preview runs through) and
checked before it is handed out: unpacked into a temporary folder, read back by
`spec.load_job` and `spec.load_keys` and resolved by `scene.build_scene` (masks, proxy
fits, textures), exactly as the CLI will read it; only the GPU upload is left.
"""

from __future__ import annotations

import json
import re
import shutil
import tempfile
import zipfile
from pathlib import Path

from .jobspec import keyfile, page_layers, scene_spec, texture_of


def _safe(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]", "_", name).lstrip(".") or "file"


def asset_names(scene: dict, state: dict) -> dict[str, str]:
    """Scene file name -> its path in the package (assets/...) of the files the page's
    state uses: the mesh under the name it was uploaded with, the textures its layers
    show under the names they came with (`textures`), their backgrounds; made unique."""
    given = {
        scene["mesh"]: (scene.get("files") or {}).get("mesh") or scene["mesh"],
        **{f: t.get("name") or f for f, t in (scene.get("textures") or {}).items()},
    }
    files = [scene["mesh"]]
    for j, (_, sl, pl) in enumerate(page_layers(scene, state)):
        files.append(texture_of(scene, pl, sl, f"highlights[{j}].texture"))
        if sl.get("background"):
            files.append(sl["background"])
            given.setdefault(sl["background"], (scene.get("files") or {}).get("background"))
    out: dict[str, str] = {}
    for f in dict.fromkeys(files):
        stem = Path(_safe(Path(given.get(f) or f).name))
        name, k = stem.name, 2
        while f"assets/{name}" in out.values():
            name, k = f"{stem.stem}_{k}{stem.suffix}", k + 1
        out[f] = f"assets/{name}"
    return out


def build(folder: Path, scene: dict, state: dict, sequence: dict, name: str, exr: bool) -> bytes:
    """The zip of the page's state on `scene` (files in `folder`). Raises the spec's own
    errors (field and reason) when the job or a key file would not load."""
    from ..scene import build_scene
    from ..spec import load_job, load_keys

    state = {**state, "override": None, "overrides": []}
    names = asset_names(scene, state)
    outputs: dict[str, object] = {
        "dir": "out",
        "name": name,
        "png": {"bits": 8},
        "exr": {"aovs": []} if exr else None,
    }
    spec = scene_spec(scene, state, sequence=sequence, name=name, outputs=outputs, paths=names)
    keyfiles = {
        h["name"]: keyfile(pl) for h, pl in zip(spec["highlights"], state.get("layers") or [])
    }
    with tempfile.TemporaryDirectory(prefix="tsuya-save-") as tmp:
        root = Path(tmp) / name
        (root / "assets").mkdir(parents=True)
        (root / "keys").mkdir()
        (root / "job.json").write_text(json.dumps(spec, indent=1) + "\n")
        for layer, kf in keyfiles.items():
            (root / "keys" / f"{layer}.json").write_text(json.dumps(kf, indent=1) + "\n")
        for src, dst in names.items():
            try:
                (root / dst).hardlink_to(folder / src)
            except OSError:
                shutil.copyfile(folder / src, root / dst)
        build_scene(load_job(root / "job.json"))  # as `tsuya render` reads and builds it
        for layer in keyfiles:
            load_keys(root / "keys" / f"{layer}.json", f"keys/{layer}.json")
        buf = Path(tmp) / "scene.zip"
        with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as z:
            for p in sorted(root.rglob("*")):
                if p.is_file():
                    z.write(p, p.relative_to(Path(tmp)).as_posix())
        return buf.read_bytes()
