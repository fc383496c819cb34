"""What is in a mesh, for a user choosing masks without code (`tsuya inspect`).

`describe` lists the parts (mesh / primitive names, as masks' `parts` name them), the
materials (name, alpha mode, textures, MToon), the connected pieces (io/pieces.py: id,
face count, bounds, part, material: masks' `pieces`), the humanoid bones, the VRM
version and meta (rights a farm checks before it renders) and what a job can pose
(`avatar`: whether the file is skinned, its morph targets, its expressions and its
lookAt type; tsuya.posing), what a posed mesh was posed with, and, for the pieces asked
to be split, their regions (io/pieces.py: masks' `regions`). `text` formats it for a
terminal; the piece sheet is sheet.py.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from .io.expressions import morph_names, read_avatar
from .io.gltf import read_document
from .io.meshes import MeshData
from .io.pieces import Split
from .io.rig import read_rig
from .method.expressions import V0_PRESETS


def describe(mesh: MeshData, splits: Sequence[Split] = ()) -> dict:
    """A JSON-ready description of a loaded mesh (with the regions of `splits`,
    io.pieces.split_piece)."""
    materials, face_mat = mesh.material_table()
    counts = np.bincount(face_mat, minlength=len(materials))
    parts = []
    for name, idx in mesh.groups.items():
        mats = sorted({materials[int(i)].name for i in np.unique(face_mat[idx])})
        parts.append({"name": name, "faces": len(idx), "materials": mats})
    out = {
        "file": mesh.source,
        "vertices": len(mesh.positions),
        "faces": len(mesh.faces),
        "bounds": np.round(mesh.bounds(), 6).tolist(),
        "turn": mesh.turn,
        "vrm": None if mesh.vrm is None else {"version": mesh.vrm.version, "meta": mesh.vrm.meta},
        "parts": parts,
        "materials": [
            {**m.summary(mesh.textures), "faces": int(counts[i])} for i, m in enumerate(materials)
        ],
        "pieces": [p.summary() for p in mesh.pieces.pieces],
        "bones": {b: np.round(p, 6).tolist() for b, p in mesh.bones.items()},
        "avatar": avatar(mesh),
    }
    if mesh.posed is not None:
        out["pose"] = mesh.posed
    if splits:
        out["regions"] = [
            {
                "piece": sp.piece,
                "by": sp.by,
                **sp.settings,
                "regions": [r.summary() for r in sp.regions],
            }
            for sp in splits
        ]
    return out


def avatar(mesh: MeshData) -> dict | None:
    """What a job can pose in a glTF / VRM (None for other formats): skinned (how many
    joints), morph targets per mesh, expressions (name, preset or custom, and any
    problem with one), the lookAt type (bone / expression / None)."""
    if not mesh.sources:
        return None
    path = Path(mesh.source)
    doc = read_document(path, "gltf" if path.suffix.lower() == ".gltf" else "glb")
    rig = read_rig(doc)
    skins = {int(rig.node_skin[s.node]) for s in mesh.sources if rig.node_skin[s.node] >= 0}
    meshes = doc.list("meshes")
    morphs = {
        str(meshes[i].get("name", f"mesh {i}")): morph_names(doc, i)
        for i in sorted({s.mesh for s in mesh.sources})
        if morph_names(doc, i)
    }
    face = read_avatar(doc, mesh.vrm.version if mesh.vrm else None)
    return {
        "skinned": bool(skins),
        "joints": sum(len(rig.skins[k].joints) for k in skins),
        "morph_targets": morphs,
        "expressions": [
            {
                "name": n,
                "preset": e.preset,
                **({"problem": face.problems[n]} if n in face.problems else {}),
            }
            for n, e in face.expressions.items()
        ],
        "look_at": None if face.look_at is None else face.look_at.kind,
    }


def text(info: dict) -> str:
    """`describe`'s dict as lines for a terminal."""
    lines = [f"{info['file']}: {info['vertices']} vertices, {info['faces']} faces"]
    if info["turn"]:
        lines.append(f"turned {info['turn']:g} degrees about +Y to face +Z")
    v = info["vrm"]
    if v is not None:
        m = v["meta"]
        lines.append(
            f"VRM {v['version']}: {m.get('title')!r} by {', '.join(m.get('authors') or []) or '?'}"
        )
        for k in ("license", "commercial_use", "redistribution", "modification", "credit"):
            if m.get(k) is not None:
                lines.append(f"  {k}: {m[k]}")
    lines.append(f"parts ({len(info['parts'])}):")
    for p in info["parts"]:
        lines.append(f"  {p['name']}: {p['faces']} faces, material {', '.join(p['materials'])}")
    lines.append(f"materials ({len(info['materials'])}):")
    for m in info["materials"]:
        extra = [m["alpha_mode"] + (f" {m['alpha_cutoff']:g}" if "alpha_cutoff" in m else "")]
        extra.append("double sided" if m["double_sided"] else "single sided")
        if m["base_texture"]:
            extra.append(f"texture {m['base_texture']}")
        if m["unlit"]:
            extra.append("unlit")
        if "mtoon" in m:
            mt = m["mtoon"]
            extra.append(f"MToon {mt['version']}" + (", outline" if mt["outline"] else ""))
        lines.append(f"  {m['name']}: {m['faces']} faces, {', '.join(extra)}")
    lines.append(f"pieces ({len(info['pieces'])}): id faces part/material bounds-min bounds-max")
    for p in info["pieces"]:
        lo, hi = (" ".join(f"{x:.3f}" for x in c) for c in p["bounds"])
        lines.append(f"  {p['id']:>4} {p['faces']:>6} {p['part']}/{p['material']}  [{lo}] [{hi}]")
    for sp in info.get("regions", []):
        how = ", ".join(f"{k} {sp[k]:g}" for k in ("angle", "tolerance") if k in sp)
        lines.append(
            f"regions of piece {sp['piece']} by {sp['by']}{f' ({how})' if how else ''} "
            f"({len(sp['regions'])}): id faces bounds-min bounds-max"
        )
        for r in sp["regions"]:
            lo, hi = (" ".join(f"{x:.3f}" for x in c) for c in r["bounds"])
            lines.append(f"  {sp['piece']}.{r['id']:<4} {r['faces']:>6}  [{lo}] [{hi}]")
    if info["bones"]:
        lines.append(f"bones ({len(info['bones'])}): " + ", ".join(info["bones"]))
    a = info.get("avatar")
    if a is not None:
        lines.append(
            f"skinned: {'yes, ' + str(a['joints']) + ' joints' if a['skinned'] else 'no'}; "
            f"lookAt: {a['look_at'] or 'none'}"
        )
        for mesh, names in a["morph_targets"].items():
            lines.append(f"morph targets of {mesh} ({len(names)}): {', '.join(names)}")
        if a["expressions"]:
            v0 = (
                {v: k for k, v in V0_PRESETS.items()}
                if (info["vrm"] or {}).get("version") == "0.x"
                else {}
            )
            shown = [
                e["name"]
                + (f" ({v0[e['name']]})" if e["name"] in v0 and v0[e["name"]] != e["name"] else "")
                + ("" if e["preset"] else " (custom)")
                for e in a["expressions"]
            ]
            lines.append(f"expressions ({len(shown)}): {', '.join(shown)}")
            for e in a["expressions"]:
                if "problem" in e:
                    lines.append(f"  {e['name']}: unusable: {e['problem']}")
    if info.get("pose"):
        lines.append(f"posed: {json.dumps(info['pose'])}")
    return "\n".join(lines)
