"""Helpers of the hard-case suite: bench scenes (tsuya.bench.workloads) rendered through the
runner, measured against the float64 reference (tsuya.bench.measure)."""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np

from tsuya.bench import measure, workloads
from tsuya.io.images import read_pixels_raw


def sphere_spec(folder: Path, res=96, env=None, aa=None, frames=1, **kw) -> dict:
    return workloads.job_spec(
        folder,
        "sphere",
        res,
        env or {"mode": "cube", "face_size": 256},
        aa or {"mode": "none"},
        frames,
        level=5,
        **kw,
    )


def fixed_position(spec: dict, position, footprint=None, **layer) -> dict:
    """The spec's layer without keys, at a fixed (u, v)."""
    s = copy.deepcopy(spec)
    h = s["highlights"][0]
    h.pop("keys", None)
    h["position"] = list(position)
    if footprint is not None:
        h["footprint"] = list(footprint)
    h.update(layer)
    return s


def render_and_measure(engine, folder: Path, spec: dict, scene="sphere", ss=3) -> tuple[dict, dict]:
    r = measure.run_job(engine, folder, spec)
    return r, measure.errors(folder, r, scene, ss)


def exr_channels(path: Path, names) -> np.ndarray:
    px, info = read_pixels_raw(path)
    return np.stack([px[..., info["channels"].index(c)] for c in names], -1).astype(np.float64)


def all_finite(folder: Path, manifest: dict, out="out") -> bool:
    for rec in manifest["frames"]:
        for name in rec["files"].values():
            px, _ = read_pixels_raw(folder / out / name)
            if not np.isfinite(px).all():
                return False
    return True
