// Anti-aliasing resolve and PNG encoding. Reads the frame pass's targets (multisample
// textures for MSAA, or SSAA x SSAA blocks of a larger texture), averages colour targets,
// takes data targets at the pixel's centre (an average of normals or depths across a
// silhouette means nothing: see `centre`), and writes the sRGB-encoded, straight-alpha
// PNG target. Defines: NUM_SRC, SRC_IS_DATA (bool array), SRC_KIND (int array: 0 colour,
// 1 unit vector with w = 1 where covered (N, Nb), 2 depth in x, > 0 where covered (Z),
// 3 other data, covered where not all 0), MSAA or SSAA (sample count or factor),
// RESOLVE_TARGETS (write the resolved targets), PNG_OUT. A frame shaded in tiles is
// resolved one tile at a time: its targets hold the tile whose first pixel is u_origin.
#include "color.glsl"

#if NUM_SRC > 0
const bool SRC_DATA[NUM_SRC] = SRC_IS_DATA;
const int SRC_KINDS[NUM_SRC] = SRC_KIND;
#ifdef MSAA
uniform sampler2DMS u_src[NUM_SRC];
#else
uniform sampler2D u_src[NUM_SRC];
#endif
#endif

#ifdef RESOLVE_TARGETS
layout(location = 0) out vec4 o_target[NUM_SRC];
#endif
#ifdef PNG_OUT
layout(location = PNG_LOCATION) out vec4 o_png;
#endif

#if defined(SSAA) && NUM_SRC > 0
const float ONE_SURFACE_COS = 0.99;  // unit vectors this close (about 8 degrees) are one surface
const float ONE_SURFACE_REL = 1e-4;  // depths this close to a plane (of the depth) are one surface

bool covered(int kind, vec4 s) {
    if (kind == 1) return s.w > 0.5;
    if (kind == 2) return s.x > 0.0;
    return any(notEqual(s, vec4(0.0)));
}

// A data target at the pixel's centre: the SSAA x SSAA block's central sample (an odd
// factor) or, for an even one, the mean of its four central samples where all four are
// covered and lie on one surface (N, Nb renormalised; Z), else the first covered of them,
// so that a partly covered pixel keeps its surface's value (0 only where none is).
vec4 centre(int j, ivec2 base) {
    const int c = SSAA / 2;
    if (SSAA % 2 == 1) return texelFetch(u_src[j], base + ivec2(c), 0);
    vec4 s[4];
    s[0] = texelFetch(u_src[j], base + ivec2(c, c), 0);  // the one sample taken before
    s[1] = texelFetch(u_src[j], base + ivec2(c - 1, c - 1), 0);
    s[2] = texelFetch(u_src[j], base + ivec2(c - 1, c), 0);
    s[3] = texelFetch(u_src[j], base + ivec2(c, c - 1), 0);
    int kind = SRC_KINDS[j];
    int first = -1;
    bool all4 = true;
    for (int i = 3; i >= 0; --i) {
        bool cov = covered(kind, s[i]);
        if (cov) first = i;
        all4 = all4 && cov;
    }
    if (first < 0) return vec4(0.0);
    if (all4 && kind == 1) {
        bool one = true;
        for (int i = 1; i < 4; ++i) one = one && dot(s[0].xyz, s[i].xyz) > ONE_SURFACE_COS;
        vec3 m = s[0].xyz + s[1].xyz + s[2].xyz + s[3].xyz;
        if (one) return vec4(normalize(m), 1.0);
    } else if (all4 && kind == 2) {
        // on one plane the two diagonals' sums agree (s0, s1 and s2, s3 are diagonals);
        // an occlusion edge between the samples breaks that, a steep slope does not
        float bend = abs((s[0].x + s[1].x) - (s[2].x + s[3].x));
        if (bend <= ONE_SURFACE_REL * s[0].x) return (s[0] + s[1] + s[2] + s[3]) * 0.25;
    }
    return s[first];
}
#endif

vec4 fetch(int j, ivec2 px) {
#if defined(MSAA)
    if (SRC_DATA[j]) return texelFetch(u_src[j], px, 0);
    vec4 acc = vec4(0.0);
    for (int k = 0; k < MSAA; ++k) acc += texelFetch(u_src[j], px, k);
    return acc / float(MSAA);
#elif defined(SSAA)
    ivec2 base = px * SSAA;
    if (SRC_DATA[j]) return centre(j, base);
    vec4 acc = vec4(0.0);
    for (int y = 0; y < SSAA; ++y)
        for (int x = 0; x < SSAA; ++x) acc += texelFetch(u_src[j], base + ivec2(x, y), 0);
    return acc / float(SSAA * SSAA);
#else
    return texelFetch(u_src[j], px, 0);
#endif
}

uniform ivec2 u_origin;  // the output pixel at the tile's first (gl/tiles.py)

void main() {
    ivec2 px = ivec2(gl_FragCoord.xy) - u_origin;
    vec4 beauty = fetch(0, px);
#ifdef RESOLVE_TARGETS
    o_target[0] = beauty;
    for (int j = 1; j < NUM_SRC; ++j) o_target[j] = fetch(j, px);
#endif
#ifdef PNG_OUT
    float a = clamp(beauty.a, 0.0, 1.0);
    vec3 straight = a > 0.0 ? beauty.rgb / a : vec3(0.0);
    o_png = vec4(srgb_encode(clamp(straight, 0.0, 1.0)), a);
#endif
}
