// The frame pass: cel diffuse + highlight layers, per METHOD.md "Shading, per fragment".
// Defines (set by service/tsuya/gl/shade.py): NUM_LAYERS, NUM_PSEUDO, NUM_TARGETS,
// ENV_CUBE | ENV_DIRECT, PERSPECTIVE, MASK_FACES, MASK_TEXTURE, the material defines of
// cel.glsl (MAT_TEXTURE, BASE_VERTEX, CEL_LINEAR, SHADE_TEXTURE), ALPHA_MASK (some
// material cuts at u_cutoff), ALPHA_BLEND (some material blends: u_blend), the per-layer
// constant arrays LAYER_*, and the target index of each AOV asked for (TARGET_DIFFUSE,
// TARGET_HIGHLIGHT, TARGET_N, TARGET_NB, TARGET_Z), and TARGET_PNG when the PNG is encoded
// in this pass (no anti-aliasing, no blending).
// Proxies, footprint shape and lookup AOVs (each absent unless a job uses it):
// PROXY_CAPSULE with LAYER_CAPSULE (bool array), FOOTPRINT_SHAPE, LOOKUP_AOVS with
// TARGET_LOOKUP_k / LOOKUP_k (k < 3: a target and the vec4 of lk[] components it holds).
#include "latlong.glsl"
#include "color.glsl"
#include "cel.glsl"

in vec3 v_pos;
in vec3 v_normal;
#if defined(MAT_TEXTURE) || defined(MASK_TEXTURE)
in vec2 v_uv;
#endif
#ifdef BASE_VERTEX
in vec4 v_color;
#endif
#if NUM_PSEUDO > 0
in vec3 v_po[NUM_PSEUDO];
#endif

uniform mat3 u_view_rot;     // world -> view
uniform mat3 u_cam_rot;      // view -> world
uniform vec3 u_light;        // L in view space
#ifdef ALPHA_MASK
uniform float u_cutoff;      // this draw's material: cut where alpha < u_cutoff (-1: never)
#endif
#ifdef ALPHA_BLEND
uniform bool u_blend;        // this draw's material blends with its alpha
#endif

#if NUM_LAYERS > 0
uniform float u_gamma[NUM_LAYERS];
uniform float u_intensity[NUM_LAYERS];
const bool LAYER_IS_REFLECT[NUM_LAYERS] = LAYER_REFLECT;
const bool LAYER_IS_WORLD[NUM_LAYERS] = LAYER_WORLD;
const int LAYER_PSEUDO_SLOT[NUM_LAYERS] = LAYER_PSLOT;
#ifdef LAYER_ON
// Per face-mask class (gl/shade.py): the layers these faces carry; the others' lookups are
// compiled out (their face mask is 0 here: they would add nothing).
const bool LAYER_IS_ON[NUM_LAYERS] = LAYER_ON;
#define LAYER_ACTIVE(i) LAYER_IS_ON[i]
#else
#define LAYER_ACTIVE(i) true
#endif
#ifdef ENV_CUBE
uniform samplerCube u_cube[NUM_LAYERS];
#ifdef CUBE_TURN
// A cube drawn with its highlight at u = CUBE_U and opacity 1 (gl/envmap.py): the turn
// that takes a lookup into the cube's frame, the opacity and the constant background the
// fade goes toward (identity, 1 and any for a layer whose cube is drawn as placed).
uniform mat3 u_cube_turn[NUM_LAYERS];
uniform float u_cube_fade[NUM_LAYERS];
uniform vec4 u_cube_bg[NUM_LAYERS];
#endif
#else
uniform sampler2D u_hl[NUM_LAYERS];
uniform sampler2D u_bg[NUM_LAYERS];
uniform vec4 u_rect[NUM_LAYERS];
uniform float u_bg_scale[NUM_LAYERS];
#endif
#ifdef MASK_FACES
uniform uint u_mask_bits;   // bit i: the faces of this draw carry layer i
#endif
#ifdef MASK_TEXTURE
uniform sampler2D u_mask_tex[NUM_LAYERS];
#endif
// ---- proxies and footprint shape (method/proxies.py, method/latlong.py)
#ifdef PROXY_CAPSULE
const bool LAYER_IS_CAPSULE[NUM_LAYERS] = LAYER_CAPSULE;
uniform vec4 u_capsule[NUM_LAYERS];  // unit segment axis, segment length (v_po units)
#endif
#if defined(FOOTPRINT_SHAPE) && defined(ENV_DIRECT)
uniform vec4 u_shape[NUM_LAYERS];    // the keys' rotation (cos, sin) and opacity
#define LAYER_SHAPE(i) u_shape[i]
#else
#define LAYER_SHAPE(i) vec4(1.0, 0.0, 1.0, 0.0)
#endif

// The layer's mask: its face bit (per draw) times its mask texture.
float layer_mask(int i) {
    float m = 1.0;
#ifdef MASK_FACES
    m *= float((u_mask_bits >> uint(i)) & 1u);
#endif
#ifdef MASK_TEXTURE
    m *= texture(u_mask_tex[i], v_uv).r;
#endif
    return m;
}
#endif

// PSEUDO_MIN (|p - O| / r below this has no direction) and BLEND_MIN (|gamma N* +
// (1 - gamma) N| below this has no direction) are defined from tsuya.constants.

layout(location = 0) out vec4 o_target[NUM_TARGETS];

void main() {
    vec3 p = v_pos;
#ifdef PERSPECTIVE
    vec3 I = normalize(p);
#else
    vec3 I = vec3(0.0, 0.0, -1.0);
#endif
    // Geometric normal from screen derivatives, turned toward the viewer.
    vec3 ng = cross(dFdx(p), dFdy(p));
    float ng_len = length(ng);
    ng = ng_len > 0.0 ? ng / ng_len : -I;
    if (dot(ng, I) > 0.0) ng = -ng;
    float n_len = length(v_normal);
    vec3 N = n_len > 0.0 ? v_normal / n_len : ng;
    // Two-sided: a normal pointing away from its visible face is flipped.
    if (dot(N, ng) < 0.0) N = -N;

    // Base colour, alpha and cel diffuse of this draw's material (cel.glsl).
#if defined(MAT_TEXTURE) || defined(MASK_TEXTURE)
    vec2 uv = v_uv;
#else
    vec2 uv = vec2(0.0);
#endif
#ifdef BASE_VERTEX
    vec4 base = material_base(uv, v_color);
#else
    vec4 base = material_base(uv, vec4(1.0));
#endif
    vec4 diffuse = vec4(cel_diffuse(dot(N, u_light), base.rgb, uv), 1.0);

    vec4 hl = vec4(0.0);
    vec3 nb0 = N;
#ifdef LOOKUP_AOVS
    vec3 lk[NUM_LAYERS];  // per layer: (u', v') of R, mask
#endif
#if NUM_LAYERS > 0
    for (int i = 0; i < NUM_LAYERS; ++i) {
        vec3 Nb = N;
        int slot = LAYER_PSEUDO_SLOT[i];
#if NUM_PSEUDO > 0
        if (slot >= 0) {
            vec3 po = v_po[slot];
#ifdef PROXY_CAPSULE
            // Capsule: v_po is p - a; less the closest point of the segment, per fragment.
            if (LAYER_IS_CAPSULE[i])
                po -= clamp(dot(po, u_capsule[i].xyz), 0.0, u_capsule[i].w) * u_capsule[i].xyz;
#endif
            float l2 = dot(po, po);
            if (l2 > PSEUDO_MIN * PSEUDO_MIN) {
                vec3 ns = u_view_rot * (po * inversesqrt(l2));
                vec3 b = u_gamma[i] * ns + (1.0 - u_gamma[i]) * N;
                float bl = length(b);
                if (bl > BLEND_MIN) Nb = b / bl;
            }
        }
#endif
        if (i == 0) nb0 = Nb;
        vec3 R = LAYER_IS_REFLECT[i] ? reflect(I, Nb) : Nb;
        if (LAYER_IS_WORLD[i]) R = u_cam_rot * R;
        float mask = layer_mask(i);
        float m = u_intensity[i] * mask;
#ifdef LOOKUP_AOVS
        lk[i] = vec3(to_latlong(R), mask);
#endif
        // Derivatives are taken here, in uniform control flow, so the lookup can be
        // skipped where the mask is zero (for face masks the branch is uniform per draw).
        vec3 dRx = dFdx(R);
        vec3 dRy = dFdy(R);
        vec4 h = vec4(0.0);
#ifdef ENV_CUBE
#ifdef CUBE_TURN
        if (LAYER_ACTIVE(i) && m > 0.0) {
            mat3 T = u_cube_turn[i];
            h = textureGrad(u_cube[i], T * R, T * dRx, T * dRy);
            float a = u_cube_fade[i];
            h = a == 1.0 ? h : u_cube_bg[i] + a * (h - u_cube_bg[i]);
        }
#else
        if (LAYER_ACTIVE(i) && m > 0.0) h = textureGrad(u_cube[i], R, dRx, dRy);
#endif
#else
        // the pixel's footprint in (u', v') from dR in closed form (exact at the seam), in
        // parts near a pole (latlong.glsl)
        if (LAYER_ACTIVE(i) && m > 0.0)
            h = env_eval_parts(u_hl[i], u_bg[i], u_rect[i], LAYER_SHAPE(i), u_bg_scale[i],
                               R, dRx, dRy, TAP_TEXELS, pole_parts(R, dRx, dRy));
#endif
        h *= m;
        h.a = min(h.a, 1.0);
        hl = premul_over(h, hl);
    }
#endif
#ifdef ALPHA_MASK
    // After every derivative above (they need the whole quad): glTF MASK.
    if (base.a < u_cutoff) discard;
#endif
    vec4 beauty = premul_over(hl, diffuse);
#ifdef ALPHA_BLEND
    // glTF BLEND: the surface, its highlight over its diffuse, goes over what is behind
    // with the base alpha (premultiplied; the blend state is ONE, ONE_MINUS_SRC_ALPHA).
    // Data targets get 0, which that blend leaves as they were.
    float a = u_blend ? clamp(base.a, 0.0, 1.0) : 1.0;
    beauty *= a;
    diffuse *= a;
    hl *= a;
    float data = u_blend ? 0.0 : 1.0;
#else
    const float data = 1.0;
#endif
    // Half-float targets hold at most HALF_MAX: clamp, so no Inf reaches an EXR.
    const vec4 HMAX = vec4(HALF_MAX);
    o_target[0] = clamp(beauty, -HMAX, HMAX);
#ifdef TARGET_DIFFUSE
    o_target[TARGET_DIFFUSE] = clamp(diffuse, -HMAX, HMAX);
#endif
#ifdef TARGET_HIGHLIGHT
    o_target[TARGET_HIGHLIGHT] = clamp(hl, -HMAX, HMAX);
#endif
#ifdef TARGET_N
    o_target[TARGET_N] = vec4(N, 1.0) * data;
#endif
#ifdef TARGET_NB
    o_target[TARGET_NB] = vec4(nb0, 1.0) * data;
#endif
#ifdef TARGET_Z
    o_target[TARGET_Z] = vec4(-p.z, 0.0, 0.0, 1.0) * data;
#endif
#ifdef TARGET_LOOKUP_0
    o_target[TARGET_LOOKUP_0] = LOOKUP_0 * data;
#endif
#ifdef TARGET_LOOKUP_1
    o_target[TARGET_LOOKUP_1] = LOOKUP_1 * data;
#endif
#ifdef TARGET_LOOKUP_2
    o_target[TARGET_LOOKUP_2] = LOOKUP_2 * data;
#endif
#ifdef TARGET_PNG
    // Without anti-aliasing a covered pixel has alpha 1, so premultiplied is straight:
    // the PNG is encoded here and the resolve pass is skipped.
    o_target[TARGET_PNG] = vec4(srgb_encode(clamp(beauty.rgb, 0.0, 1.0)), 1.0);
#endif
}
