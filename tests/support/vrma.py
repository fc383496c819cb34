"""A small VRM Animation (.vrma) written by code, for tests that run without ../shared:
humanoid bone nodes (with rest rotations, as real files have), rotation channels, an
expression channel and a lookAt channel (VRMC_vrm_animation-1.0 README)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from tsuya.demo.glb import GlbBuilder


def write_vrma(
    path: Path,
    bones: dict[str, tuple[str | None, tuple, tuple]],
    rotations: dict[str, tuple[list[float], list]] | None = None,
    expressions: dict[str, tuple[list[float], list[float]]] | None = None,
    look: tuple[list[float], list] | None = None,
    hips: tuple[list[float], list] | None = None,
) -> Path:
    """bones: name -> (parent bone or None, translation, rest rotation [x, y, z, w]);
    rotations: bone -> (times, quaternions); expressions: name -> (times, weights);
    look: (times, quaternions) of the lookAt node; hips: (times, translations)."""
    g = GlbBuilder("tsuya test vrma")
    node = {}
    for b, (parent, t, q) in bones.items():
        node[b] = g.node(b, t, parent=node[parent] if parent else None)
        g.doc["nodes"][node[b]]["rotation"] = [float(x) for x in q]
    ext: dict = {
        "specVersion": "1.0",
        "humanoid": {"humanBones": {b: {"node": n} for b, n in node.items()}},
    }
    channels, samplers = [], []

    def channel(target: int, path_: str, times, values, kind: str):
        samplers.append(
            {
                "input": g.floats(np.asarray(times)[:, None], "SCALAR"),
                "output": g.floats(values, kind),
                "interpolation": "LINEAR",
            }
        )
        channels.append({"sampler": len(samplers) - 1, "target": {"node": target, "path": path_}})

    for b, (times, qs) in (rotations or {}).items():
        channel(node[b], "rotation", times, qs, "VEC4")
    if hips is not None:
        channel(node["hips"], "translation", hips[0], hips[1], "VEC3")
    preset = {}
    for name, (times, w) in (expressions or {}).items():
        n = g.node(name)
        preset[name] = {"node": n}
        channel(n, "translation", times, [[x, 0.0, 0.0] for x in w], "VEC3")
    if preset:
        ext["expressions"] = {"preset": preset}
    if look is not None:
        n = g.node("lookAt")
        ext["lookAt"] = {"node": n}
        channel(n, "rotation", look[0], look[1], "VEC4")
    g.doc["animations"] = [{"channels": channels, "samplers": samplers}]
    g.uses("VRMC_vrm_animation")
    g.doc["extensions"] = {"VRMC_vrm_animation": ext}
    for k in ("meshes", "materials"):
        g.doc.pop(k)
    g.write(path)
    return path
