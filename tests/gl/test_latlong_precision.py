"""shaders/latlong.glsl's (u', v') against method.latlong in float64, on the GL at hand.

Mesa's acos is a polynomial off by up to 1.6e-4 rad (llvmpipe, measured), and acos of a
float near +-1 resolves no finer than 3e-4 rad: v' = acos(y) / pi moved the highlight's
edges along v' by up to 2/255 of a pixel's value on a checker (the held-out seam case).
to_latlong takes v' as atan2(|(x, z)|, y); the bound is float32's own (a few 1e-6 rad)
with a margin, and the directions include both poles and the u' = 0/1 seam.
"""

from __future__ import annotations

import numpy as np

from tsuya.gl.programs import preprocess
from tsuya.method.latlong import to_latlong

BOUND_RAD = 2e-5  # measured 3.4e-6 (llvmpipe, Mesa 22.3.6); the acos form measured 1.6e-4

MAIN = """
layout(local_size_x = 64) in;
layout(std430, binding = 0) readonly buffer Dirs { vec4 dirs[]; };
layout(std430, binding = 1) writeonly buffer Out { vec2 uv[]; };
void main() {
    uint i = gl_GlobalInvocationID.x;
    uv[i] = to_latlong(dirs[i].xyz);
}
"""


def _directions() -> np.ndarray:
    """(n, 3): random directions, rings within 1e-5 .. 0.1 rad of both poles, the seam."""
    rng = np.random.default_rng(7)
    d = rng.normal(size=(4096, 3))
    rings = []
    for pole in (1.0, -1.0):
        for ang in np.geomspace(1e-5, 0.1, 24):
            a = np.linspace(0, 2 * np.pi, 32, endpoint=False)
            rings.append(
                np.stack(
                    [
                        np.sin(ang) * np.cos(a),
                        np.full_like(a, pole * np.cos(ang)),
                        np.sin(ang) * np.sin(a),
                    ],
                    -1,
                )
            )
    y = np.linspace(-0.99, 0.99, 64)
    seam = np.stack([np.full_like(y, -1e-6), y, -np.sqrt(1 - y * y)], -1)  # u' = 0/1
    d = np.concatenate([d, *rings, seam])
    d = d[: len(d) // 64 * 64]
    return d / np.linalg.norm(d, axis=-1, keepdims=True)


def test_to_latlong_is_float32_exact(engine):
    ctx = engine.ctx
    src, _ = preprocess("latlong.glsl")
    cs = ctx.compute_shader(src + MAIN)
    d = _directions()
    d32 = d.astype(np.float32)
    buf = ctx.buffer(np.concatenate([d32, np.zeros((len(d), 1), np.float32)], -1).tobytes())
    out = ctx.buffer(reserve=len(d) * 8)
    try:
        buf.bind_to_storage_buffer(0)
        out.bind_to_storage_buffer(1)
        cs.run(len(d) // 64)
        got = np.frombuffer(out.read(), np.float32).reshape(-1, 2).astype(np.float64)
    finally:
        buf.release(), out.release(), cs.release()
    u, v = to_latlong(d32.astype(np.float64))
    du = got[:, 0] - u
    du -= np.round(du)  # the seam: 0 and 1 are one u'
    sin_p = np.hypot(d32[:, 0], d32[:, 2]).astype(np.float64)
    err_v = np.abs(got[:, 1] - v) * np.pi  # radians along v'
    err_u = np.abs(du) * 2 * np.pi * sin_p  # radians along u' (shrinks to 0 at a pole)
    assert np.isfinite(got).all()
    assert err_v.max() <= BOUND_RAD, f"v' off by {err_v.max():.2e} rad at {d[np.argmax(err_v)]}"
    assert err_u.max() <= BOUND_RAD, f"u' off by {err_u.max():.2e} rad at {d[np.argmax(err_u)]}"
