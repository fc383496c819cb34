// The lat-long environment of METHOD.md: highlight H over background B, filtered over the
// footprint of a pixel (frame pass, direct mode) or of a cube texel (cube_face.frag).
// Mirrors service/tsuya/method/latlong.py: H is clamped bilinear inside [0, 1]^2 and
// transparent outside. Image coordinates (s, t) have their origin at the top-left of the
// image as stored; textures were flipped on upload (GL row 0 = the image's bottom row),
// hence the `1 - t` below. MAX_ANISO comes from tsuya.constants.

const float PI = 3.14159265358979323846;

// (u', v') of a direction: u' = 0.5 + atan2(x, z) / 2pi, v' = acos(y) / pi.
vec2 to_latlong(vec3 d) {
    d = normalize(d);
    return vec2(0.5 + atan(d.x, d.z) / (2.0 * PI), acos(clamp(d.y, -1.0, 1.0)) / PI);
}

// Derivatives of (u', v') from the derivatives dx, dy of the direction d (of any length),
// in closed form: the u' = 0/1 seam needs no wrapping and the poles get their true,
// stretched footprint (finite differences of atan and acos jump across both).
// Returns the columns d(u', v')/dx and d(u', v')/dy.
mat2 latlong_jacobian(vec3 d, vec3 dx, vec3 dy) {
    float len2 = dot(d, d);
    float rho2 = max(d.x * d.x + d.z * d.z, 1e-12 * len2);
    vec2 du = vec2(d.z * dx.x - d.x * dx.z, d.z * dy.x - d.x * dy.z) / (2.0 * PI * rho2);
    vec2 dv = vec2(d.y * dot(d, dx) - dx.y * len2, d.y * dot(d, dy) - dy.y * len2)
        / (PI * len2 * sqrt(rho2));
    return mat2(du.x, dv.x, du.y, dv.y);
}

// The pixel's footprint, a parallelogram with edges gx, gy, projects onto each axis of
// (u', v') as the sum of two uniform distributions of widths |gx| and |gy|: its share
// left of x is F(x) below (the trapezoid's CDF), exact for straight edges.
float cdf2(float x, vec2 w) {
    w = max(w, vec2(1e-3 * (w.x + w.y) + 1e-12));
    float p = 0.5 * (w.x + w.y);
    float q = 0.5 * abs(w.x - w.y);
    if (x >= p) return 1.0;
    if (x <= -p) return 0.0;
    vec3 r = max(vec3(x + p, x + q, x - q), 0.0);
    r *= r;
    return clamp((r.x - r.y - r.z) / (2.0 * w.x * w.y), 0.0, 1.0);
}

// Share of the footprint centred at x (widths w) inside [lo, hi].
float inside(float x, vec2 w, float lo, float hi) {
    return cdf2(hi - x, w) - cdf2(lo - x, w);
}

// One box footprint (edges gx, gy in u', v') of Env centred at uv: H's coverage of the box
// (its footprint is [-w/2, w/2] in u' - u, periodic, and [0, 1] in t) times H filtered
// over the box, over B.
vec4 env_box(sampler2D hl, sampler2D bg, vec4 rect, float bg_scale, vec2 uv, vec2 gx, vec2 gy) {
    float du = uv.x - rect.x;
    du -= round(du);
    vec2 st = vec2(du / rect.z + 0.5, (uv.y - rect.y) / rect.w + 0.5);
    // a footprint a whole turn wide covers the fraction w of it
    vec2 wu = min(abs(vec2(gx.x, gy.x)), vec2(0.5));
    float hw = 0.5 * rect.z;
    float cover = rect.z >= 1.0 ? 1.0 : min(inside(du, wu, -hw, hw)
        + inside(du, wu, 1.0 - hw, 1.0 + hw) + inside(du, wu, -1.0 - hw, -1.0 + hw), 1.0);
    cover *= inside(st.y, abs(vec2(gx.y, gy.y)) / rect.w, 0.0, 1.0);
    vec4 h = vec4(0.0);
    if (cover > 0.0) {
        vec2 hx = gx / rect.zw;
        vec2 hy = gy / rect.zw;
        h = cover * textureGrad(hl, vec2(st.x, 1.0 - st.y), vec2(hx.x, -hx.y), vec2(hy.x, -hy.y));
    }
    vec4 b = textureGrad(bg, vec2(uv.x, 1.0 - uv.y), vec2(gx.x, -gx.y), vec2(gy.x, -gy.y));
    return h + (1.0 - h.a) * (b * bg_scale);
}

// One layer's environment at uv, filtered over the footprint J (columns: d(u', v')/dx and
// /dy). rect: highlight centre (u, v) and footprint (w, h) in lat-long units. The footprint
// is split along its principal axes (in H's texels) into boxes about a texel across, at
// most MAX_ANISO of them, each filtered by its own size: one mip level for the whole
// footprint blurs a long, thin footprint (near a pole, at grazing angles) across its
// short axis, and trilinear filtering blurs more than the box the reference averages.
vec4 env_eval(sampler2D hl, sampler2D bg, vec4 rect, float bg_scale, vec2 uv, mat2 J) {
    vec2 texels = vec2(textureSize(hl, 0)) / rect.zw;  // H's texels per unit of u', v'
    vec2 a = J[0] * texels;
    vec2 b = J[1] * texels;
    // principal axes of the footprint in texels: eigenvectors of a a^T + b b^T
    float A = a.x * a.x + b.x * b.x;
    float B = a.x * a.y + b.x * b.y;
    float C = a.y * a.y + b.y * b.y;
    float lmax = 0.5 * (A + C + sqrt((A - C) * (A - C) + 4.0 * B * B));
    vec2 e1 = abs(B) > 1e-30 * (A + C) ? normalize(vec2(B, lmax - A))
        : (A >= C ? vec2(1.0, 0.0) : vec2(0.0, 1.0));
    vec2 e2 = vec2(-e1.y, e1.x);
    float len = abs(dot(a, e1)) + abs(dot(b, e1));
    float wid = abs(dot(a, e2)) + abs(dot(b, e2));
    float m = clamp(ceil(wid), 1.0, floor(sqrt(MAX_ANISO)));
    float n = clamp(ceil(len / max(wid / m, 1.0)), 1.0, floor(MAX_ANISO / m));
    if (n * m == 1.0) return env_box(hl, bg, rect, bg_scale, uv, J[0], J[1]);
    vec2 major = e1 * (len / n) / texels;  // one box along each axis, in u', v'
    vec2 minor = e2 * (wid / m) / texels;
    vec4 acc = vec4(0.0);
    for (float j = 0.5 - 0.5 * m; j < 0.5 * m; j += 1.0)
        for (float i = 0.5 - 0.5 * n; i < 0.5 * n; i += 1.0)
            acc += env_box(hl, bg, rect, bg_scale, uv + major * i + minor * j, major, minor);
    return acc / (n * m);
}
