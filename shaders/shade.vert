// The frame pass, vertex stage. Positions arrive relative to the camera target (formed in
// float64 on the CPU), pseudo-normal offsets (p - O) / r per layer likewise.
in vec3 in_pos;
in vec3 in_normal;
#if defined(MAT_TEXTURE) || defined(MASK_TEXTURE)
in vec2 in_uv;
out vec2 v_uv;
#endif
#ifdef BASE_VERTEX
in vec4 in_color;
out vec4 v_color;
#endif
#if NUM_PSEUDO > 0
in vec3 in_po0;
#endif
#if NUM_PSEUDO > 1
in vec3 in_po1;
#endif
#if NUM_PSEUDO > 2
in vec3 in_po2;
#endif
#if NUM_PSEUDO > 3
in vec3 in_po3;
#endif
#if NUM_PSEUDO > 0
out vec3 v_po[NUM_PSEUDO];
#endif

uniform mat4 u_modelview;   // target-relative world -> view
uniform mat4 u_proj;
uniform vec4 u_tile;        // the frame's clip coordinates to its tile's (gl/tiles.py): xy * s + o * w
uniform mat3 u_view_rot;    // world -> view rotation

out vec3 v_pos;
out vec3 v_normal;

void main() {
    vec4 p = u_modelview * vec4(in_pos, 1.0);
    v_pos = p.xyz;
    v_normal = u_view_rot * in_normal;
#if defined(MAT_TEXTURE) || defined(MASK_TEXTURE)
    v_uv = in_uv;
#endif
#ifdef BASE_VERTEX
    v_color = in_color;
#endif
#if NUM_PSEUDO > 0
    v_po[0] = in_po0;
#endif
#if NUM_PSEUDO > 1
    v_po[1] = in_po1;
#endif
#if NUM_PSEUDO > 2
    v_po[2] = in_po2;
#endif
#if NUM_PSEUDO > 3
    v_po[3] = in_po3;
#endif
    vec4 clip = u_proj * p;
    clip.xy = clip.xy * u_tile.xy + u_tile.zw * clip.w;
    gl_Position = clip;
}
