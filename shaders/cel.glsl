// One material's base colour, alpha and cel diffuse (service/tsuya/method/material.py has
// the float64 version the reference evaluates). The uniforms are set per draw: every draw
// is one material. Defines: MAT_TEXTURE (a base texture is bound: its RGB multiplies the
// base where u_use_tex is 1, its alpha always multiplies the alpha), BASE_VERTEX (vertex
// colours exist: they multiply where u_use_vertex is 1), CEL_LINEAR (some material has
// MToon's linear ramp), SHADE_TEXTURE (some material has a shade texture).

uniform vec4 u_factor;        // base colour factor: linear RGB and alpha
uniform float u_use_tex;
uniform float u_use_vertex;
uniform float u_threshold;    // ramp centre in dot(N, L)
uniform float u_softness;     // ramp width
uniform vec3 u_lit;           // lit colour, times the base
uniform vec3 u_shade;         // shade colour
uniform int u_shade_mode;     // 0: shade * base, 1: shade alone, 2: shade * shade texture
#ifdef CEL_LINEAR
uniform bool u_linear;        // MToon's linearstep instead of the smoothstep
#endif
#ifdef MAT_TEXTURE
uniform sampler2D u_base_tex;
#endif
#ifdef SHADE_TEXTURE
uniform sampler2D u_shade_tex;
#endif

// Lit weight of t = dot(N, L) (Cel.weight).
float cel_weight(float t) {
#ifdef CEL_LINEAR
    float e0 = u_threshold - 0.5 * u_softness;
    if (u_linear)
        return u_softness > RAMP_MIN ? clamp((t - e0) / u_softness, 0.0, 1.0)
                                     : float(t > u_threshold);
#endif
    return u_softness > 0.0
        ? smoothstep(u_threshold - 0.5 * u_softness, u_threshold + 0.5 * u_softness, t)
        : float(t > u_threshold);
}

// Base colour (rgb) and alpha (a) at texture coordinate uv with vertex colour vcol.
vec4 material_base(vec2 uv, vec4 vcol) {
    vec4 b = u_factor;
#ifdef MAT_TEXTURE
    vec4 tex = texture(u_base_tex, uv);
    b.rgb *= mix(vec3(1.0), tex.rgb, u_use_tex);
    b.a *= tex.a;
#endif
#ifdef BASE_VERTEX
    b *= mix(vec4(1.0), vcol, u_use_vertex);
#endif
    return b;
}

// Cel diffuse: mix(shade term, lit * base, s).
vec3 cel_diffuse(float t, vec3 base, vec2 uv) {
    float s = cel_weight(t);
    if (u_shade_mode == 0) return mix(u_shade, u_lit, s) * base;
    vec3 shade = u_shade;
#ifdef SHADE_TEXTURE
    if (u_shade_mode == 2) shade *= texture(u_shade_tex, uv).rgb;
#endif
    return mix(shade, u_lit * base, s);
}
