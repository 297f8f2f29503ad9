#version 330 core
uniform mat4 u_view;
uniform mat4 u_proj;
in vec3 in_pos;
in vec3 in_normal;
in vec4 in_paint;            // rest-face position (mm); w unused
out vec3 v_view_pos;
out vec3 v_view_normal;
out vec4 v_paint;

void main() {
    vec4 vp = u_view * vec4(in_pos, 1.0);
    v_view_pos = vp.xyz;
    v_view_normal = mat3(u_view) * in_normal;
    v_paint = in_paint;
    gl_Position = u_proj * vp;
}
