"""The whole scene saved: a zip that `tsuya render` takes as it is.

    NAME/job.json            the job: camera, light, sequence, every layer (keys inline)
    NAME/keys/LAYER.json     each layer's key file (for `tsuya keys`, other jobs)
    NAME/assets/...          the mesh (under its uploaded name) and the layers' images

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

from .jobspec import keyfile, scene_spec


def _safe(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]", "_", name).lstrip(".") or "file"


def asset_names(scene: dict) -> dict[str, str]:
    """Scene file name -> its path in the package (assets/...): the mesh under the name it
    was uploaded with, the images under the scene's names."""
    files = {scene["mesh"]}
    for lay in scene["layers"]:
        files |= {x for x in (lay.get("texture"), lay.get("background")) if x}
    out = {n: f"assets/{n}" for n in sorted(files)}
    given = (scene.get("files") or {}).get("mesh")
    if given:
        mine = f"assets/{_safe(Path(given).name)}"
        if mine not in out.values():
            out[scene["mesh"]] = mine
    return out


def build(folder: Path, scene: dict, state: dict, sequence: dict, name: str, exr: bool) -> bytes:
    """The zip of the page's state on `scene` (files in `folder`). Raises the spec's own
    errors (field and reason) when the job or a key file would not load."""
    from ..scene import build_scene
    from ..spec import load_job, load_keys

    state = {**state, "override": None}
    names = asset_names(scene)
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
