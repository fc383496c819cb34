// The lat-long environment of METHOD.md: highlight H over background B, filtered over the
// footprint of a pixel (frame pass, direct mode) or of a cube texel (cube_face.frag).
// Mirrors service/tsuya/method/latlong.py: H is clamped bilinear inside [0, 1]^2 and
// transparent outside. Image coordinates (s, t) have their origin at the top-left of the
// image as stored; textures were flipped on upload (GL row 0 = the image's bottom row),
// hence the `1 - t` below. MAX_ANISO, POLE_SPLIT and POLE_REACH come from tsuya.constants.

const float PI = 3.14159265358979323846;

// (u', v') of a direction: u' = 0.5 + atan2(x, z) / 2pi, v' = acos(y) / pi, the latter
// as atan2(|(x, z)|, y): Mesa's acos is a polynomial off by up to 1.6e-4 rad (llvmpipe,
// measured), which moved the texture's edges along v' by 2/255 of a pixel's value, and
// acos of a float near +-1 resolves angles no finer than 3e-4 rad at the poles.
vec2 to_latlong(vec3 d) {
    return vec2(0.5 + atan(d.x, d.z) / (2.0 * PI), atan(length(d.xz), d.y) / PI);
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
// left of x is F(x) below (the trapezoid's CDF), exact for straight edges. (No branches
// here nor below but selects: llvmpipe runs both sides of a branch.)
float cdf2(float x, vec2 w) {
    w = max(w, vec2(1e-3 * (w.x + w.y) + 1e-12));
    float p = 0.5 * (w.x + w.y);
    float q = 0.5 * abs(w.x - w.y);
    float xc = clamp(x, -p, p);
    vec3 r = max(vec3(xc + p, xc + q, xc - q), 0.0);
    r *= r;
    float f = clamp((r.x - r.y - r.z) / (2.0 * w.x * w.y), 0.0, 1.0);
    return x >= p ? 1.0 : f;
}

// Share of the footprint centred at x (widths w) inside [lo, hi].
float inside(float x, vec2 w, float lo, float hi) {
    return cdf2(hi - x, w) - cdf2(lo - x, w);
}

// (s, t) offset of a (u', v') offset d in H's frame (d / (w, h) unshaped). With
// FOOTPRINT_SHAPE the keys' rotation turns the footprint in the plane where u' and v'
// degrees are equal (method/latlong.py Environment.highlight_coords); shape is (cos, sin)
// of that rotation and the keys' opacity, vec4(1, 0, 1, 0) where nothing is keyed.
vec2 to_st(vec2 d, vec4 rect, vec4 shape) {
#ifdef FOOTPRINT_SHAPE
    mat2 turn = mat2(shape.x, shape.y, -shape.y, shape.x);  // [[c, -s], [s, c]]
    return turn * vec2(2.0 * d.x, d.y) / vec2(2.0 * rect.z, rect.w);
#else
    return d / rect.zw;
#endif
}

// H's coverage of the box footprint (edges gx, gy in u', v') centred at uv: H's footprint
// is [-w/2, w/2] in u' - u (periodic) and [0, 1] in t. Returns (coverage, s, t).
vec3 rect_cover(vec4 rect, vec4 shape, vec2 uv, vec2 gx, vec2 gy) {
    float du = uv.x - rect.x;
    du -= round(du);
    vec2 st = to_st(vec2(du, uv.y - rect.y), rect, shape) + 0.5;
#ifdef FOOTPRINT_SHAPE
    // a turned footprint: the box's edges in (s, t), H inside [0, 1]^2, times the opacity
    vec2 sx = abs(to_st(gx, rect, shape));
    vec2 sy = abs(to_st(gy, rect, shape));
    float cover = inside(st.x, vec2(sx.x, sy.x), 0.0, 1.0)
        * inside(st.y, vec2(sx.y, sy.y), 0.0, 1.0) * shape.z;
#else
    // a footprint a whole turn wide covers the fraction w of it
    vec2 wu = min(abs(vec2(gx.x, gy.x)), vec2(0.5));
    float hw = 0.5 * rect.z;
    float cu = inside(du, wu, -hw, hw) + inside(du, wu, 1.0 - hw, 1.0 + hw)
        + inside(du, wu, -1.0 - hw, -1.0 + hw);
    float cover = rect.z >= 1.0 ? 1.0 : min(cu, 1.0);
    cover *= inside(st.y, abs(vec2(gx.y, gy.y)) / rect.w, 0.0, 1.0);
#endif
    return vec3(cover, st);
}

// One box footprint (edges gx, gy in u', v') of Env centred at uv: H's coverage of the box
// times H filtered over the box, over B.
vec4 env_box(sampler2D hl, sampler2D bg, vec4 rect, vec4 shape, float bg_scale, vec2 uv,
             vec2 gx, vec2 gy) {
    vec3 c = rect_cover(rect, shape, uv, gx, gy);
    vec2 hx = to_st(gx, rect, shape);
    vec2 hy = to_st(gy, rect, shape);
    vec4 h = c.x * textureGrad(hl, vec2(c.y, 1.0 - c.z), vec2(hx.x, -hx.y), vec2(hy.x, -hy.y));
    vec4 b = textureGrad(bg, vec2(uv.x, 1.0 - uv.y), vec2(gx.x, -gx.y), vec2(gy.x, -gy.y));
    return h + (1.0 - h.a) * (b * bg_scale);
}

// One layer's environment at uv, filtered over the footprint J (columns: d(u', v')/dx and
// /dy, a pixel's or a texel's two edges). rect: highlight centre (u, v) and footprint
// (w, h) in lat-long units. A footprint longer than `tap` texels of H along an edge is
// split along that edge into boxes that long (at most MAX_ANISO boxes in all), each
// filtered by its own size: one mip level for the whole footprint blurs a long, thin
// footprint (near a pole, at grazing angles) across its short side, and trilinear
// filtering blurs more than the box the reference averages. The boxes follow the
// footprint's own edges, so a sheared footprint is split as it lies. A background image
// is split by its texels as well (its poles are the same problem); where H cannot be in
// the footprint, only the background's texels count.
vec4 env_eval(sampler2D hl, sampler2D bg, vec4 rect, vec4 shape, float bg_scale, vec2 uv,
              mat2 J, float tap) {
    vec2 size = vec2(textureSize(hl, 0));
    vec2 reach = abs(J[0]) + abs(J[1]);  // the footprint's extent in u', v'
    // H's half extent in u', v' (of its bounding box where the keys turn it)
    vec2 half_rect = vec2(0.5 * (abs(shape.x) * rect.z + abs(shape.y) * 0.5 * rect.w),
                          abs(shape.y) * rect.z + abs(shape.x) * 0.5 * rect.w);
    float du = uv.x - rect.x;
    du -= round(du);
    bool near = (rect.z >= 1.0 || abs(du) <= half_rect.x + reach.x)
        && abs(uv.y - rect.y) <= half_rect.y + reach.y;
    float nx = near ? ceil(length(to_st(J[0], rect, shape) * size) / tap) : 1.0;
    float ny = near ? ceil(length(to_st(J[1], rect, shape) * size) / tap) : 1.0;
    vec2 bg_texels = vec2(textureSize(bg, 0));
    bool bg_image = bg_scale > 0.0 && bg_texels.x * bg_texels.y > 1.0;
    nx = bg_image ? max(nx, ceil(length(J[0] * bg_texels) / tap)) : nx;
    ny = bg_image ? max(ny, ceil(length(J[1] * bg_texels) / tap)) : ny;
    const float SIDE = floor(sqrt(MAX_ANISO));
    bool over = nx * ny > MAX_ANISO;
    float cx = nx <= SIDE ? nx : (ny <= SIDE ? floor(MAX_ANISO / ny) : SIDE);
    float cy = nx <= SIDE ? floor(MAX_ANISO / nx) : (ny <= SIDE ? ny : SIDE);
    nx = max(over ? cx : nx, 1.0);
    ny = max(over ? cy : ny, 1.0);
    vec2 ex = J[0] / nx;  // one box's edges, in u', v'
    vec2 ey = J[1] / ny;
    vec4 acc = vec4(0.0);
    for (float j = 0.5 - 0.5 * ny; j < 0.5 * ny; j += 1.0)
        for (float i = 0.5 - 0.5 * nx; i < 0.5 * nx; i += 1.0)
            acc += env_box(hl, bg, rect, shape, bg_scale, uv + ex * i + ey * j, ex, ey);
    return acc / (nx * ny);
}

// Env over the footprint of direction d (edges dx, dy, any length) split into n x n parts
// in direction space, each filtered by env_eval with its own footprint in (u', v'). Near a
// pole u' turns up to a whole circle across the footprint, which one footprint linear in
// (u', v') cannot stand for: its parts, each its own linearisation, converge to it.
vec4 env_eval_parts(sampler2D hl, sampler2D bg, vec4 rect, vec4 shape, float bg_scale,
                    vec3 d, vec3 dx, vec3 dy, float tap, float n) {
    vec4 acc = vec4(0.0);
    for (float j = 0.5 - 0.5 * n; j < 0.5 * n; j += 1.0)
        for (float i = 0.5 - 0.5 * n; i < 0.5 * n; i += 1.0) {
            vec3 di = d + (i / n) * dx + (j / n) * dy;
            acc += env_eval(hl, bg, rect, shape, bg_scale, to_latlong(di),
                            latlong_jacobian(di, dx / n, dy / n), tap);
        }
    return acc / (n * n);
}

// The parts a side env_eval_parts takes for the footprint (d, dx, dy): POLE_SPLIT where a
// pole lies within POLE_REACH footprints of d and d is nearer it than the equator (a
// footprint stretched by a discontinuity of the normals is not split), else 1.
float pole_parts(vec3 d, vec3 dx, vec3 dy) {
    float rho = length(d.xz);
    bool near = rho < POLE_REACH * (length(dx) + length(dy)) && rho < abs(d.y);
    return near ? POLE_SPLIT : 1.0;
}
