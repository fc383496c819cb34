"""Tolerances and numeric limits, in one place (as trimesh keeps its `tol`).

Python imports these names; the shaders get the ones in `SHADER_DEFINES` as `#define`s
(gl/programs.py puts them at the top of every shader), so a threshold is written once.
This module imports nothing of ours: `method/` may use it and stay GL-free.
"""

from __future__ import annotations

# ---- pseudo normals (method/normals.py, shaders/shade.frag)
PSEUDO_MIN = 1e-6  # |p - O| / r below this has no direction: fall back to N
BLEND_MIN = 1e-3  # |gamma N* + (1 - gamma) N| below this has no direction: fall back to N

# ---- angles and keys (method/angles.py, method/keys.py)
POLE_EPS = 1e-9  # |d.y| within this of 1 is a pole: ry is undefined there
ANGLE_EPS = 1e-9  # degrees: keys closer than this are at the same angle
VALUE_EPS = 1e-12  # keys at one angle whose values differ less than this merge

# ---- half float (EXR, GL targets and textures)
HALF_MAX = 65504.0  # the largest finite half: values beyond are clamped, never Inf

# ---- geometry (io/meshes.py, method/reference.py)
NORMAL_MIN = 1e-12  # a stored or interpolated normal shorter than this is invalid
AREA_MIN = 1e-300  # a face normal (|n| = 2 area) at or below this has no area
AREA_REL = 1e-12  # ... nor, for the bounds, one below this times its longest edge squared
VOLUME_REL = 1e-9  # a closed piece encloses volume above this times its bbox side cubed
UV_SNAP = 1e-6  # UV ranges within this of an integer snap to it (atlas tiling)

# ---- camera (runner.py, gl/culling.py)
NEAR_MIN_REL = 1e-4  # the near plane stays at least this fraction of the distance away
CULL_NEAR_REL = 1e-6  # culling needs the bounding sphere this much beyond the near plane

# ---- environment filtering (shaders/latlong.glsl)
MAX_ANISO = 16.0  # a footprint is split into at most this many boxes
TAP_TEXELS = 0.25  # ... each this long (texels of the highlight) along its edges: a pixel's
CUBE_TAP_TEXELS = 1.0  # ... and a cube texel's (bilinear filtering blurs it again anyway)
POLE_TEXELS = 3  # cube texels this close to a pole are averaged from 4 x 4 parts (gl/envmap.py)

# ---- automatic settings (quality/)
TOLERANCE = 3.0 / 255.0  # env.tolerance's default: p99.9 of a highlight's error, linear

# ---- image compare (farm/compare.py, idiff's defaults)
COMPARE_FAIL = 1e-6
COMPARE_WARN = 1e-6

SHADER_DEFINES = {
    "PSEUDO_MIN": PSEUDO_MIN,
    "BLEND_MIN": BLEND_MIN,
    "HALF_MAX": HALF_MAX,
    "MAX_ANISO": MAX_ANISO,
    "TAP_TEXELS": TAP_TEXELS,
    "CUBE_TAP_TEXELS": CUBE_TAP_TEXELS,
}
