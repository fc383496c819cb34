"""Tolerances and numeric limits, in one place (as trimesh keeps its `tol`).

Python imports these names; the shaders get the ones in `SHADER_DEFINES` as `#define`s
(gl/programs.py puts them at the top of every shader), so a threshold is written once.
This module imports nothing of ours: `method/` may use it and stay GL-free.
"""

from __future__ import annotations

# ---- pseudo normals (method/normals.py, shaders/shade.frag)
PSEUDO_MIN = 1e-6  # |p - O| / r below this has no direction: fall back to N
BLEND_MIN = 1e-3  # |gamma N* + (1 - gamma) N| below this has no direction: fall back to N

# ---- proxy shapes (method/proxies.py)
# A masked region is "nearly flat" when its smallest area-weighted spread (PCA standard
# deviation) is at most this fraction of the middle one: a disc gives 0, a spherical cap
# of half-angle 20 degrees about 0.10, a hemisphere 0.5, a closed sphere 1. Godette's
# irises measure 0.021.
PROXY_FLAT_RATIO = 0.1
# A flat region's proxy curves behind it: an eyeball (sphere) or cylinder of radius this
# many times the region's half extent, so its rim tilts by atan(1 / 2) = 26.6 degrees (a
# human iris spans about 30 degrees of its eyeball).
PROXY_FLAT_CURVE = 2.0
PROXY_AREA_REL = 1e-12  # a region whose area is below this times its extent squared has none
AXES_ORTHO_TOL = 1e-3  # given ellipsoid axes: |cos| between two of them at most this

# ---- angles and keys (method/angles.py, method/keys.py)
POLE_EPS = 1e-9  # |d.y| within this of 1 is a pole: ry is undefined there
ANGLE_EPS = 1e-9  # degrees: keys closer than this are at the same angle
VALUE_EPS = 1e-12  # keys at one angle whose values differ less than this merge
# Key `scale` factors (footprint w, h) are checked and clamped to this range: above zero,
# so a footprint never vanishes (s = du / w), and wide enough for any footprint (0 to 1]
# to reach the whole lat-long; the scaled footprint is then capped at 1 (one turn).
KEY_SCALE_RANGE = (1e-2, 1e2)

# ---- rotations (method/rotation.py)
SLERP_LINEAR = 1e-12  # quaternions with cos(angle) above 1 - this interpolate linearly
EULER_GIMBAL = 0.9999999  # |m[1][2]| at or above this is gimbal lock (three.js's Euler)

# ---- aimed keys and pins (tsuya/aim.py, method/aim.py)
# A surface point is seen where the first drawn surface on the eye's ray to it lies within
# this fraction of the mesh radius of it (the hit is recomputed in float64 on its face).
SEEN_REL = 1e-6
# A pinned highlight fades out as the surface at its point turns edge-on to the camera:
# full where |cos| between the model normal and the eye's ray is at least PIN_FADE[1],
# gone at PIN_FADE[0] (84 degrees) and below, a smoothstep between; a point seen that
# edge-on covers too little of a pixel for its highlight to land where it is.
PIN_FADE = (0.1, 0.3)

# ---- piece regions (io/pieces.py): the defaults of a mask's `regions`
REGION_ANGLE = 30.0  # by crease: neighbours join up to this angle between their normals
REGION_TOLERANCE = 0.1  # by color: ... where their linear base colours differ by this at most

# ---- half float (EXR, GL targets and textures)
HALF_MAX = 65504.0  # the largest finite half: values beyond are clamped, never Inf

# ---- geometry (io/meshes.py, method/reference.py)
NORMAL_MIN = 1e-12  # a stored or interpolated normal shorter than this is invalid
DIRECTION_MIN = 1e-300  # a vector at most this long has no direction (skinned normals)
AREA_MIN = 1e-300  # a face normal (|n| = 2 area) at or below this has no area
AREA_REL = 1e-12  # ... nor, for the bounds, one below this times its longest edge squared
VOLUME_REL = 1e-9  # a closed piece encloses volume above this times its bbox side cubed
# a triangle with |ab x ac|^2 at most this times |ab|^2 |ac|^2 (sin^2 of its angle at a)
# has no area: its closest point is searched on its edges (method/aim.py)
TRIANGLE_FLAT = 1e-24

# ---- camera (camera.py, gl/culling.py)
NEAR_MIN_REL = 1e-4  # the near plane stays at least this fraction of the distance away
CULL_NEAR_REL = 1e-6  # culling needs the bounding sphere this much beyond the near plane

# ---- framing (framing.py): meshes without humanoid bones
FRAME_HEAD_TOP = 0.15  # `head` frames the top 15 % of the height
FRAME_BUST_TOP = 0.30  # `bust` frames the top 30 %
FRAME_SHOULDER = 1.6  # `bust` is at least this times the shoulder (upper-arm) span wide
FRAME_HEAD_ROOM = 1.15  # a humanoid's `head`: this times half the head's longest side

# ---- materials (io/materials.py, shaders/shade.frag, method/reference.py)
RAMP_MIN = 1e-5  # a linear cel ramp narrower than this is a step (MToon's EPS_COL)

# ---- environment filtering (shaders/latlong.glsl)
MAX_ANISO = 16.0  # a footprint is split into at most this many boxes
TAP_TEXELS = 0.25  # ... each this long (texels of the highlight) along its edges: a pixel's
CUBE_TAP_TEXELS = 1.0  # ... and a cube texel's (bilinear filtering blurs it again anyway)
POLE_TEXELS = 3  # cube texels this close to a pole are averaged from parts (gl/envmap.py)
# A footprint (a pixel's in direct mode, a pole texel's in the cube) is split into
# POLE_SPLIT x POLE_SPLIT parts in direction space, each its own footprint in (u', v'),
# where a pole lies within POLE_REACH footprints of its centre (and nearer it than the
# equator): there u' turns too fast across it for one linear footprint (a glyph on the
# south pole, direct SSAA 4: 1.6/255 at the pole pixel in one footprint, 0.74 in parts)
POLE_SPLIT = 4.0
POLE_REACH = 3.0

# ---- automatic settings (quality/)
TOLERANCE = 3.0 / 255.0  # env.tolerance's default: p99.9 of a highlight's error, linear
# the largest p99.9 the error model is a bound for: it is fitted as a bound below this
# only, and a looser tolerance is taken as this (quality.choose)
TOLERANCE_CAP = 12.0 / 255.0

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
    "POLE_SPLIT": POLE_SPLIT,
    "POLE_REACH": POLE_REACH,
    "RAMP_MIN": RAMP_MIN,
}
