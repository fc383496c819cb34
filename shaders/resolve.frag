// Anti-aliasing resolve and PNG encoding. Reads the frame pass's targets (multisample
// textures for MSAA, or SSAA x SSAA blocks of a larger texture), averages colour targets,
// takes one sample of data targets (N, Nb, Z: an average of normals or depths across a
// silhouette means nothing), and writes the sRGB-encoded, straight-alpha PNG target.
// Defines: NUM_SRC, SRC_IS_DATA (bool array), MSAA or SSAA (sample count or factor),
// RESOLVE_TARGETS (write the resolved targets), PNG_OUT.
#include "color.glsl"

#if NUM_SRC > 0
const bool SRC_DATA[NUM_SRC] = SRC_IS_DATA;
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

vec4 fetch(int j, ivec2 px) {
#if defined(MSAA)
    if (SRC_DATA[j]) return texelFetch(u_src[j], px, 0);
    vec4 acc = vec4(0.0);
    for (int k = 0; k < MSAA; ++k) acc += texelFetch(u_src[j], px, k);
    return acc / float(MSAA);
#elif defined(SSAA)
    ivec2 base = px * SSAA;
    if (SRC_DATA[j]) return texelFetch(u_src[j], base + ivec2(SSAA / 2), 0);
    vec4 acc = vec4(0.0);
    for (int y = 0; y < SSAA; ++y)
        for (int x = 0; x < SSAA; ++x) acc += texelFetch(u_src[j], base + ivec2(x, y), 0);
    return acc / float(SSAA * SSAA);
#else
    return texelFetch(u_src[j], px, 0);
#endif
}

void main() {
    ivec2 px = ivec2(gl_FragCoord.xy);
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
