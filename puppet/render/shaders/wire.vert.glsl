#version 330 core
uniform mat4 u_view;
uniform mat4 u_proj;
uniform float u_bias;        // mm towards the camera, so an overlay sits on the skin
in vec3 in_pos;
in vec3 in_color;
out vec3 v_color;

void main() {
    v_color = in_color;
    vec4 vp = u_view * vec4(in_pos, 1.0);
    vp.xyz += normalize(-vp.xyz) * u_bias;
    gl_Position = u_proj * vp;
}
