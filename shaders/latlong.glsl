// The lat-long environment of METHOD.md: highlight H over background B.
// Mirrors service/tsuya/method/latlong.py. Image coordinates (s, t) have their origin at
// the top-left of the image as stored; textures were flipped on upload (GL row 0 = the
// image's bottom row), hence the `1 - t` below.

const float PI = 3.14159265358979323846;

// (u', v') of a direction: u' = 0.5 + atan2(x, z) / 2pi, v' = acos(y) / pi.
vec2 to_latlong(vec3 d) {
    d = normalize(d);
    return vec2(0.5 + atan(d.x, d.z) / (2.0 * PI), acos(clamp(d.y, -1.0, 1.0)) / PI);
}

// One layer's environment.
//   rect: highlight centre (u, v) and footprint (w, h) in lat-long units.
//   pad:  the highlight texture carries a transparent border; pad.xy scale and pad.zw
//         offset map unpadded (s, t) to padded texture coordinates.
//   duv:  screen derivatives of (u', v') (x in .xy, y in .zw), already wrapped across
//         the u' = 0/1 seam, so the seam picks no wrong mip level.
//   shape: (cos, sin) of the footprint's rotation and its opacity (keys); read only
//         with FOOTPRINT_SHAPE defined (callers pass vec4(1, 0, 1, 0) otherwise).
vec4 env_eval(sampler2D hl, sampler2D bg, vec4 rect, vec4 pad, float bg_scale, vec2 uv, vec4 duv,
              vec4 shape) {
    float du = uv.x - rect.x;
#ifdef FOOTPRINT_SHAPE
    // ---- shaped footprint (keys' rotation): method/latlong.py Environment.highlight_coords.
    // Offsets in the plane where u' and v' degrees are equal, turned into the texture frame.
    mat2 turn = mat2(shape.x, shape.y, -shape.y, shape.x);  // [[c, -s], [s, c]]
    vec2 span = vec2(2.0 * rect.z, rect.w);
    vec2 st = turn * vec2(2.0 * (du - round(du)), uv.y - rect.y) / span + 0.5;
    vec2 gx = turn * vec2(2.0 * duv.x, duv.y) / span * pad.xy;
    vec2 gy = turn * vec2(2.0 * duv.z, duv.w) / span * pad.xy;
    vec2 sp = st * pad.xy + pad.zw;
#else
    vec2 st = vec2((du - round(du)) / rect.z + 0.5, (uv.y - rect.y) / rect.w + 0.5);
    vec2 sp = st * pad.xy + pad.zw;
    vec2 gx = duv.xy / rect.zw * pad.xy;
    vec2 gy = duv.zw / rect.zw * pad.xy;
#endif
    vec4 h = textureGrad(hl, vec2(sp.x, 1.0 - sp.y), vec2(gx.x, -gx.y), vec2(gy.x, -gy.y));
    // Outside the padded texture H is transparent (clamp-to-edge would smear mip edges).
    vec2 inside = step(vec2(0.0), sp) * step(sp, vec2(1.0));
    h *= inside.x * inside.y;
#ifdef FOOTPRINT_SHAPE
    h *= shape.z;  // the keys' opacity
#endif
    vec4 b = textureGrad(bg, vec2(uv.x, 1.0 - uv.y), vec2(duv.x, -duv.y), vec2(duv.z, -duv.w));
    return h + (1.0 - h.a) * (b * bg_scale);
}

// Screen derivatives of lat-long coordinates, wrapped at the seam. Call in uniform
// control flow.
vec4 latlong_derivs(vec2 uv) {
    vec2 dx = dFdx(uv);
    vec2 dy = dFdy(uv);
    dx.x -= round(dx.x);
    dy.x -= round(dy.x);
    return vec4(dx, dy);
}
