// Renders one face of the dynamic cube map: Env at each texel's direction, filtered over
// the texel's footprint (latlong.glsl). FACE_PASS (gl/envmap.py draws each where it is
// needed): 0 one box per texel, 1 the footprint split into boxes, 2 the pole texels in
// POLE_SPLIT x POLE_SPLIT parts. CUBE_TAP_TEXELS comes from tsuya.constants.
#include "latlong.glsl"

uniform int u_face;        // 0..5: +X, -X, +Y, -Y, +Z, -Z
uniform float u_size;      // face size in texels
uniform sampler2D u_hl;
uniform sampler2D u_bg;
uniform vec4 u_rect;
uniform float u_bg_scale;
#ifdef FOOTPRINT_SHAPE
uniform vec4 u_shape;      // the keys' rotation (cos, sin) and opacity (latlong.glsl)
#else
const vec4 u_shape = vec4(1.0, 0.0, 1.0, 0.0);
#endif

out vec4 o_color;

// The OpenGL cube map convention (spec table 8.19), inverted: face + (s, t) -> direction.
vec3 face_dir(int face, vec2 st) {
    vec2 c = st * 2.0 - 1.0;
    if (face == 0) return vec3(1.0, -c.y, -c.x);
    if (face == 1) return vec3(-1.0, -c.y, c.x);
    if (face == 2) return vec3(c.x, 1.0, c.y);
    if (face == 3) return vec3(c.x, -1.0, -c.y);
    if (face == 4) return vec3(c.x, -c.y, 1.0);
    return vec3(-c.x, -c.y, -1.0);
}

void main() {
    // Framebuffer row 0 is copied to the face's row 0 (t = 0), so st = FragCoord / size.
    vec2 st = gl_FragCoord.xy / u_size;
    vec3 d = face_dir(u_face, st);
    // face_dir is affine in st: one texel's steps are exact differences
    vec3 dx = face_dir(u_face, st + vec2(1.0 / u_size, 0.0)) - d;
    vec3 dy = face_dir(u_face, st + vec2(0.0, 1.0 / u_size)) - d;
#if FACE_PASS == 0
    // most texels: one box (no loop: llvmpipe pays for a loop's bookkeeping even once)
    mat2 J = latlong_jacobian(d, dx, dy);
    o_color = env_box(u_hl, u_bg, u_rect, u_shape, u_bg_scale, to_latlong(d), J[0], J[1]);
#elif FACE_PASS == 1
    // where a texel is longer than CUBE_TAP_TEXELS of the highlight or the background
    o_color = env_eval(u_hl, u_bg, u_rect, u_shape, u_bg_scale, to_latlong(d),
                       latlong_jacobian(d, dx, dy), CUBE_TAP_TEXELS);
#else
    // the pole texels: a footprint linear in (u', v') cannot stand for a texel that u'
    // turns a whole circle in, so it is averaged from POLE_SPLIT x POLE_SPLIT parts
    o_color = env_eval_parts(u_hl, u_bg, u_rect, u_shape, u_bg_scale, d, dx, dy,
                             CUBE_TAP_TEXELS, POLE_SPLIT);
#endif
}
