// Renders one face of the dynamic cube map: Env at each texel's direction.
#include "latlong.glsl"

uniform int u_face;        // 0..5: +X, -X, +Y, -Y, +Z, -Z
uniform float u_size;      // face size in texels
uniform sampler2D u_hl;
uniform sampler2D u_bg;
uniform vec4 u_rect;
uniform vec4 u_pad;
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
    vec3 d = face_dir(u_face, gl_FragCoord.xy / u_size);
    vec2 uv = to_latlong(d);
    o_color = env_eval(u_hl, u_bg, u_rect, u_pad, u_bg_scale, uv, latlong_derivs(uv), u_shape);
}
