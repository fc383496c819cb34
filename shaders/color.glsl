// Colour helpers: exact sRGB transfer functions (linear colour everywhere else).

vec3 srgb_encode(vec3 c) {
    c = max(c, vec3(0.0));
    return mix(c * 12.92, 1.055 * pow(c, vec3(1.0 / 2.4)) - 0.055, step(vec3(0.0031308), c));
}

vec4 premul_over(vec4 a, vec4 b) {
    return a + (1.0 - a.a) * b;
}
