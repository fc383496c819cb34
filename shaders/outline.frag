// MToon's inverted hull, fragment stage: the outline colour, mixed with the material's cel
// diffuse by the lighting mix (three-vrm mtoon.frag: col = outlineColor * mix(1, col,
// outlineLightingMixFactor)); alpha-cut like the surface. Every target is written: the
// colour ones get the outline, the data ones (N, Nb, Z) the hull's, others 0.
// Defines: those of shade.frag's targets and of cel.glsl, ALPHA_MASK.
#include "color.glsl"
#include "cel.glsl"

in vec3 v_pos;
in vec3 v_normal;
#ifdef MAT_TEXTURE
in vec2 v_uv;
#endif
#ifdef BASE_VERTEX
in vec4 v_color;
#endif

uniform vec3 u_light;        // L in view space
uniform vec3 u_ol_color;
uniform float u_ol_mix;
#ifdef ALPHA_MASK
uniform float u_cutoff;
#endif

layout(location = 0) out vec4 o_target[NUM_TARGETS];

void main() {
    float nl = length(v_normal);
    vec3 N = nl > 0.0 ? v_normal / nl : vec3(0.0, 0.0, 1.0);
#ifdef MAT_TEXTURE
    vec2 uv = v_uv;
#else
    vec2 uv = vec2(0.0);
#endif
#ifdef BASE_VERTEX
    vec4 base = material_base(uv, v_color);
#else
    vec4 base = material_base(uv, vec4(1.0));
#endif
#ifdef ALPHA_MASK
    if (base.a < u_cutoff) discard;
#endif
    vec3 col = u_ol_color * mix(vec3(1.0), cel_diffuse(dot(N, u_light), base.rgb, uv), u_ol_mix);
    const vec4 HMAX = vec4(HALF_MAX);
    vec4 c = clamp(vec4(col, 1.0), -HMAX, HMAX);
    for (int i = 0; i < NUM_TARGETS; ++i) o_target[i] = vec4(0.0);
    o_target[0] = c;
#ifdef TARGET_DIFFUSE
    o_target[TARGET_DIFFUSE] = c;
#endif
#ifdef TARGET_N
    o_target[TARGET_N] = vec4(N, 1.0);
#endif
#ifdef TARGET_NB
    o_target[TARGET_NB] = vec4(N, 1.0);
#endif
#ifdef TARGET_Z
    o_target[TARGET_Z] = vec4(-v_pos.z, 0.0, 0.0, 1.0);
#endif
#ifdef TARGET_PNG
    o_target[TARGET_PNG] = vec4(srgb_encode(clamp(c.rgb, 0.0, 1.0)), 1.0);
#endif
}
