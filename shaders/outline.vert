// MToon's inverted hull, vertex stage: the mesh pushed out along its normals, drawn with
// its front faces culled (service/tsuya/method/outline.py has the float64 version the
// reference traces). Positions arrive relative to the camera target, normals in world.
// u_ol_mode: 0 world (offset = width * N, in mesh units); 1 screen, MToon 1.0 as
// three-vrm's mtoon.vert (offset = width * N * view depth / |P[1][1]|, then z nudged by
// 1e-6 w); 2 screen, MToon 0.x as UniVRM's MToon (clip.xy += width *
// normalize((P3 * N_view).xy) * min(w, max distance), x times height / width, times
// saturate(1 - |N_view.z|)).
in vec3 in_pos;
in vec3 in_normal;
#ifdef MAT_TEXTURE
in vec2 in_uv;
out vec2 v_uv;
#endif
#ifdef BASE_VERTEX
in vec4 in_color;
out vec4 v_color;
#endif

uniform mat4 u_modelview;
uniform mat4 u_proj;
uniform vec4 u_tile;          // the frame's clip coordinates to its tile's (gl/tiles.py)
uniform mat3 u_view_rot;
uniform int u_ol_mode;
uniform float u_ol_width;
uniform float u_ol_max_dist;
uniform float u_aspect_hw;    // image height / width

out vec3 v_pos;
out vec3 v_normal;

void main() {
    float nl = length(in_normal);
    vec3 n = nl > 0.0 ? in_normal / nl : vec3(0.0);
    vec3 p = in_pos;
    if (u_ol_mode == 0) {
        p += u_ol_width * n;
    } else if (u_ol_mode == 1) {
        float depth = -(u_modelview * vec4(in_pos, 1.0)).z;
        p += u_ol_width * n * (depth / abs(u_proj[1][1]));
    }
    vec4 vp = u_modelview * vec4(p, 1.0);
    vec4 clip = u_proj * vp;
    vec3 vn = u_view_rot * n;
    if (u_ol_mode == 2) {
        vec2 cn = (mat3(u_proj) * vn).xy;
        float cl = length(cn);
        if (cl > 0.0) {
            vec2 pn = cn / cl * min(clip.w, u_ol_max_dist);
            pn.x *= u_aspect_hw;
            clip.xy += u_ol_width * pn * clamp(1.0 - abs(vn.z), 0.0, 1.0);
        }
    } else if (u_ol_mode == 1) {
        clip.z += 1e-6 * clip.w;
    }
    v_pos = vp.xyz;
    v_normal = vn;
#ifdef MAT_TEXTURE
    v_uv = in_uv;
#endif
#ifdef BASE_VERTEX
    v_color = in_color;
#endif
    clip.xy = clip.xy * u_tile.xy + u_tile.zw * clip.w;
    gl_Position = clip;
}
